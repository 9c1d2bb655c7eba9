//! The CPU executor's shortcuts for point draws (docs/performance.md) must change nothing a program
//! can see — every image and report equal with each shortcut on and off:
//! * batching: consecutive point draws into one framebuffer run together, band by band, and
//!   any instruction that looks at pixels must see the draws before it;
//! * skipping no-op fragments: source tiles whose fragments cannot change the framebuffer
//!   (`backend::cull`) are not computed.

use fixedpipe::lang::{CompileOptions, ParamValue, compile, compile_file};
use fixedpipe::precision::Profile;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::machine::Stats;
use fixedpipe::vm::run::AnyMachine;
use std::path::Path;

/// A shortcut to compare a program's run with and without.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Shortcut {
    Batching,
    SkippingNoops,
}

fn run(profile: &str, prog: &Program, off: Option<Shortcut>) -> AnyMachine {
    let p = Profile::parse(profile).unwrap();
    let mut m = AnyMachine::new(&p);
    m.set_write_files(false);
    m.set_batch_draws(off != Some(Shortcut::Batching));
    m.set_skip_noops(off != Some(Shortcut::SkippingNoops));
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

/// Every image (as stored values), every report: equal with every shortcut and with one of
/// them off. Returns the stats with all on, so callers can check that the comparison meant
/// something (draws were batched, fragments skipped).
fn same_either_way(what: &str, profile: &str, prog: &Program, shortcut: Shortcut) -> Stats {
    let on = run(profile, prog, None);
    let off = run(profile, prog, Some(shortcut));
    let off_stats = off.stats();
    let off_count = match shortcut {
        Shortcut::Batching => off_stats.batched_draws,
        Shortcut::SkippingNoops => off_stats.skipped_fragments,
    };
    assert_eq!(off_count, 0, "{what} {profile}: off means off");
    let names = on.image_names();
    assert_eq!(names, off.image_names(), "{what} {profile}");
    for n in &names {
        let (a, b) = (on.host_image(n).unwrap(), off.host_image(n).unwrap());
        assert!(
            a == b,
            "{what} {profile}: image `{n}` differs with {shortcut:?} off"
        );
    }
    assert_eq!(on.reports(), off.reports(), "{what} {profile}: reports");
    on.stats().clone()
}

fn same_batched_or_not(what: &str, profile: &str, prog: &Program) -> u64 {
    same_either_way(what, profile, prog, Shortcut::Batching).batched_draws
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
    // The program as shipped (four surface samples; in fixed point the gather flushed into the
    // accumulation buffer every 8 offsets, so Stage 6 is hundreds of short batches of one
    // unchanged source, whose code index the CPU executor keeps from batch to batch while the
    // source stays the same — and the second sample's source is a new image of the same size),
    // flushed every 2 offsets, summed in the floor (the thesis's way), its study variant (Stages
    // 1-4 fused), with and without the effects.
    let variants: &[(&str, &[(&str, f64)])] = &[
        ("default", &[]),
        ("flush 2", &[("flush_rows", 2.0)]),
        ("no flush", &[("flush_rows", 0.0)]),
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
            {
                // Stage 6's passes are consecutive draws into `bottom`.
                assert!(
                    batched > 100,
                    "{name} {profile}: only {batched} draws batched"
                );
            }
            let stats = same_either_way(name, profile, &prog, Shortcut::SkippingNoops);
            let (skipped, drawn) = (stats.skipped_fragments, stats.pixels_transferred);
            if profile == "f32" {
                // Float samples have no codes to test: every fragment is computed.
                assert_eq!(skipped, 0, "{name} {profile}");
            } else if profile == "gl8" {
                // Each of Stage 6's passes adds a splat weight that is 0 wherever the
                // displacement does not reach its offset, and some source tiles hold only such
                // cells. How many depends on the grid: 23% of the
                // fragments drawn at this size (more at larger grids, where a pass's offset is reached by a
                // smaller share of the cells). In gl12 the
                // test reads 4096-entry tables per draw, more than this grid's passes draw,
                // so it is not built here.
                assert!(
                    skipped > 0,
                    "{name} {profile}: {skipped} of {drawn} skipped"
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
            same_either_way(file, profile, &prog, Shortcut::SkippingNoops);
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
        let on = run(profile, &prog, None);
        let a = on.reports().iter().find(|(n, _)| n == "a").unwrap().1;
        assert!((a - 0.1).abs() > 1e-3, "{profile}: a = {a}");
    }
}

/// Draws with accumulation-buffer operations and clears of their framebuffer among them (the
/// pattern of a gather flushed into the buffer every few passes): each runs in its place, band
/// by band with the draws, and the whole sequence is one batch.
const ACCUMULATES: &str = r#"
image src = new 16 12 color 0.2 0.4 0.6 1
image fb = new 16 12 color 0 0 0 0
target fb
clear_accum 0 0 0 0
blend_func one one
enable blend
draw src
accum accum 0.5
clear 0 0 0 0
raster_pos 3 2
draw src
raster_pos -2 5
draw src
accum accum 0.25
color_mask 1 0 1 1
clear 0.1 0.1 0.1 0.1
raster_pos 1 -1
draw src
accum load 0.75
draw src
accum mult 1.5
accum add -0.0625
accum return 2
raster_pos 0 0
draw src
"#;

#[test]
fn accumulation_and_clears_run_in_their_place_among_batched_draws() {
    for profile in ["gl8", "gl12", "f32"] {
        let p = Profile::parse(profile).unwrap();
        let opts = CompileOptions {
            limits: p.limits,
            ..Default::default()
        };
        let prog = compile(ACCUMULATES, Path::new("accumulates.pipe"), &opts)
            .unwrap_or_else(|e| panic!("{e:?}"));
        let stats = same_either_way("accumulates", profile, &prog, Shortcut::Batching);
        assert_eq!(stats.batched_draws, 6, "{profile}: {stats:?}");
        assert_eq!(stats.batches, 1, "{profile}: one batch with its operations");
        // Not vacuous: an operation one draw later changes the image, so one run out of its
        // place in the batch would be seen.
        let moved = ACCUMULATES.replacen(
            "accum accum 0.25\ncolor_mask 1 0 1 1\nclear 0.1 0.1 0.1 0.1\nraster_pos 1 -1\ndraw src\n",
            "color_mask 1 0 1 1\nraster_pos 1 -1\ndraw src\naccum accum 0.25\nclear 0.1 0.1 0.1 0.1\n",
            1,
        );
        assert_ne!(moved, ACCUMULATES);
        let moved = compile(&moved, Path::new("moved.pipe"), &opts).unwrap();
        let (a, b) = (run(profile, &prog, None), run(profile, &moved, None));
        assert!(
            a.host_image("fb") != b.host_image("fb"),
            "{profile}: moving the operations changes nothing"
        );
    }
}
