//! Batched point draws (issue 9): the CPU executor may run consecutive point draws into one
//! framebuffer together, band by band. That must change nothing a program can see — every
//! image, report and register equal to running each draw at its own instruction — and any
//! instruction that looks at pixels must see the draws before it.

use fixedpipe::lang::{CompileOptions, ParamValue, compile, compile_file};
use fixedpipe::precision::Profile;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::AnyMachine;
use std::path::Path;

fn run(profile: &str, prog: &Program, batch: bool) -> AnyMachine {
    let p = Profile::parse(profile).unwrap();
    let mut m = AnyMachine::new(&p);
    m.set_write_files(false);
    m.set_batch_draws(batch);
    let start = std::time::Instant::now();
    m.run(prog).unwrap_or_else(|e| panic!("{profile}: {e}"));
    let wall = start.elapsed().as_secs_f64();
    // Batches run between instructions are charged to their last draw; a batch run inside an
    // instruction to that instruction. Counted twice, the timings could exceed the run.
    let timed: f64 = m.timings().iter().map(|t| t.seconds).sum();
    assert!(
        timed <= wall,
        "{profile}: timings sum to {timed} s in a {wall} s run"
    );
    m
}

/// Every image (as stored values), every report: equal with and without batching. Returns
/// how many draws ran batched, so callers can check that the comparison meant something.
fn same_batched_or_not(what: &str, profile: &str, prog: &Program) -> u64 {
    let on = run(profile, prog, true);
    let off = run(profile, prog, false);
    assert_eq!(
        off.stats().batched_draws,
        0,
        "{what} {profile}: off means off"
    );
    let names = on.image_names();
    assert_eq!(names, off.image_names(), "{what} {profile}");
    for n in &names {
        let (a, b) = (on.host_image(n).unwrap(), off.host_image(n).unwrap());
        assert!(
            a == b,
            "{what} {profile}: image `{n}` differs when draws are batched"
        );
    }
    assert_eq!(on.reports(), off.reports(), "{what} {profile}: reports");
    on.stats().batched_draws
}

fn compile_program(file: &str, profile: &str, overrides: &[(&str, f64)]) -> Program {
    let p = Profile::parse(profile).unwrap();
    let opts = CompileOptions {
        overrides: overrides
            .iter()
            .map(|(k, v)| (k.to_string(), ParamValue::Num(*v)))
            .collect(),
        limits: p.limits,
        ..Default::default()
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("programs")
        .join(file);
    compile_file(&path, &opts).unwrap_or_else(|e| panic!("{file}: {e:?}"))
}

#[test]
fn caustics_is_the_same_batched_or_not() {
    // The thesis's program and its study variants (Stage 6 by blending and by the accumulation
    // buffer, Stages 1-4 fused), with and without the effects.
    let variants: &[(&str, &[(&str, f64)])] = &[
        ("default", &[]),
        ("accum_buffer", &[("accum_buffer", 1.0)]),
        ("fused", &[("fused", 1.0)]),
        (
            "effects",
            &[
                ("extinction", 0.8),
                ("diffusion", 0.004),
                ("splat_radius", 2.0),
            ],
        ),
    ];
    for profile in ["gl8", "gl12", "f32"] {
        for (name, set) in variants {
            let mut o = vec![("size", 64.0)];
            o.extend_from_slice(set);
            let prog = compile_program("caustics.pipe", profile, &o);
            let batched = same_batched_or_not(name, profile, &prog);
            if *name != "accum_buffer" {
                // Stage 6's passes are consecutive draws into `bottom`.
                assert!(
                    batched > 100,
                    "{name} {profile}: only {batched} draws batched"
                );
            }
        }
    }
}

#[test]
fn building_blocks_are_the_same_batched_or_not() {
    for file in [
        "compose_1d.pipe",
        "derivatives.pipe",
        "dot_product.pipe",
        "normals.pipe",
        "pixel_texture_2d.pipe",
        "signed_arithmetic.pipe",
    ] {
        for profile in ["gl8", "gl10", "f32", "ideal"] {
            let prog = compile_program(file, profile, &[]);
            same_batched_or_not(file, profile, &prog);
        }
    }
}

/// Instructions that read pixels while draws are pending: a pixel query in `set`, `report` and
/// `when`, a draw of the framebuffer into another image, a copy, and draws from the target
/// itself. Each reads a value that the draws before it changed and the draws after it change
/// again, so a read that missed the pending draws (or a draw run too early) gives another
/// report or image.
const READS: &str = r#"
image src = noise 16 12 seed 7
image fb = new 16 12 color 0.1 0.2 0.3 0.4
image other = new 16 12 color 0 0 0 0
target fb
blend_func src_alpha one_minus_src_alpha
enable blend
draw src
raster_pos 3 2
draw src
set a = pixel(fb, 4, 3, r)
report a = a
raster_pos -2 1
draw src
report b = pixel(fb, 4, 3, g) + pixel(fb, 0, 0, a)
raster_pos 1 1
draw src
when pixel(fb, 5, 5, b) > 0.5 {
  raster_pos 0 0
  draw src
}
raster_pos 2 0
draw src
target other
draw fb
target fb
raster_pos 0 0
draw src
raster_pos 1 1
draw src
copy 0 0 8 8
draw src
draw fb
report c = pixel(fb, 7, 7, r) + pixel(other, 7, 7, r)
"#;

#[test]
fn reads_see_the_draws_before_them() {
    for profile in ["gl8", "gl12", "f32"] {
        let p = Profile::parse(profile).unwrap();
        let opts = CompileOptions {
            limits: p.limits,
            ..Default::default()
        };
        let prog =
            compile(READS, Path::new("reads.pipe"), &opts).unwrap_or_else(|e| panic!("{e:?}"));
        let batched = same_batched_or_not("reads", profile, &prog);
        assert!(batched >= 4, "{profile}: {batched} draws batched");
        // The reads saw the draws: `a` is not the clear colour any more.
        let on = run(profile, &prog, true);
        let a = on.reports().iter().find(|(n, _)| n == "a").unwrap().1;
        assert!((a - 0.1).abs() > 1e-3, "{profile}: a = {a}");
    }
}
