//! Simulate only the effects a scene calls for (docs/effects.md): an effect that is off, or at its
//! neutral value, emits none of its instructions and gives the output of the effect on at that
//! neutral value; the gather pass count follows the scene; animation frames rebuild nothing;
//! dispersion gives per-channel caustics that agree with the physical reference.
//!
//! "On at a neutral value" is `force_effects = 1` in `programs/caustics.pipe`: the program then
//! emits extinction's e^{−κ(s − s_min)} factor at κ = 0, diffusion's Gaussian pass at β = 0 (σ = 0,
//! a one-tap kernel of weight 1) and three colour channels with equal iors. That is the honest
//! comparison: the same instructions the effect adds when it is on, evaluated where the effect
//! does nothing, against the program without them.

mod common;

use common::root;
use fixedpipe::image::HostImage;
use fixedpipe::lang::compile_for_scene;
use fixedpipe::lang::print_program;
use fixedpipe::precision::Profile;
use fixedpipe::reference::{self, Field};
use fixedpipe::scene::Scene;
use fixedpipe::vm::explain::summarize;
use fixedpipe::vm::instr::{Cap, Instr, Program};
use fixedpipe::vm::run::AnyMachine;

fn scene(name: &str) -> Scene {
    Scene::load(root().join("programs/scenes").join(name)).unwrap()
}

fn with(mut s: Scene, f: impl FnOnce(&mut Scene)) -> Scene {
    f(&mut s);
    s
}

/// caustics.pipe compiled for a scene under a profile, with extra overrides (they win).
fn program(s: &Scene, profile: &str, extra: &[(&str, f64)]) -> Program {
    let p = Profile::parse(profile).unwrap();
    compile_for_scene(&root().join("programs/caustics.pipe"), s, p.limits, extra)
        .unwrap_or_else(|d| panic!("{d}"))
}

fn machine(profile: &str) -> AnyMachine {
    let mut m = AnyMachine::new(&Profile::parse(profile).unwrap());
    m.set_write_files(false);
    m
}

/// Runs the program; returns the caustics image (values as stored) and the machine.
fn run(prog: &Program, profile: &str) -> (HostImage, AnyMachine) {
    let mut m = machine(profile);
    m.set_explain(true);
    m.run(prog).unwrap_or_else(|e| panic!("{e}"));
    (m.host_image("caustics").unwrap(), m)
}

/// Largest difference between two images over R, G, B, in 8-bit output LSBs.
fn max_lsb(a: &HostImage, b: &HostImage) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height));
    a.data
        .iter()
        .zip(&b.data)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs() * 255.0))
        .fold(0.0, f64::max)
}

/// The instructions with their stage labels, without spans (which differ with the source).
fn body(p: &Program) -> Vec<(Instr, Option<String>)> {
    p.instrs
        .iter()
        .map(|l| (l.instr.clone(), l.stage.as_deref().map(str::to_string)))
        .collect()
}

fn resource_name(i: &Instr) -> Option<&str> {
    match i {
        Instr::Image { name, .. }
        | Instr::Table { name, .. }
        | Instr::Kernel { name, .. }
        | Instr::Separable { name, .. }
        | Instr::Texture { name, .. } => Some(name),
        _ => None,
    }
}

// ---- what each effect emits -------------------------------------------------------------------

/// Fresnel: the transmittance table and its binding at the post-colour-matrix table.
fn fresnel_instrs(p: &Program) -> usize {
    p.instrs
        .iter()
        .filter(|l| match &l.instr {
            Instr::Table { name, .. } => name.starts_with("transmit"),
            Instr::BindTable { .. } => {
                matches!(&l.instr, Instr::BindTable { table, .. } if table.starts_with("transmit"))
            }
            Instr::Enable(Cap::PostColorMatrixColorTable, _) => true,
            _ => false,
        })
        .count()
}

/// Extinction: the e^{−κ(s − s_min)} factor, which only the refraction texture carries.
fn extinction_instrs(p: &Program) -> usize {
    p.instrs
        .iter()
        .filter(|l| matches!(l.instr, Instr::Texture { .. }))
        .filter(|l| {
            let one = Program {
                instrs: vec![(*l).clone()],
                inputs: Vec::new(),
            };
            print_program(&one).contains("exp(")
        })
        .count()
}

/// Diffusion: the Gaussian separable filter, its binding and its padding image. (Stage 1's slope
/// stencil is a separable filter too, so the filter is recognised by its name.)
fn diffusion_instrs(p: &Program) -> usize {
    p.instrs
        .iter()
        .filter(|l| match &l.instr {
            Instr::Separable { name, .. } => name.starts_with("gauss"),
            Instr::BindKernel { kernel, .. } => kernel.starts_with("gauss"),
            i => resource_name(i) == Some("fpad"),
        })
        .count()
}

/// Dispersion: the per-channel resources (`transmit_r`, `refract_g`, `bottom_b`, …).
fn dispersion_instrs(p: &Program) -> usize {
    p.instrs
        .iter()
        .filter(|l| {
            resource_name(&l.instr)
                .is_some_and(|n| ["_r", "_g", "_b"].iter().any(|s| n.ends_with(s)))
        })
        .count()
}

const N: usize = 32;

fn small(s: Scene) -> Scene {
    with(s, |s| s.grid.size = N)
}

#[test]
fn an_effect_that_is_off_emits_none_of_its_instructions() {
    let pool = small(Scene::default_pool());
    // Fresnel (no neutral value: it is on or off).
    let off = program(
        &with(pool.clone(), |s| s.effects.fresnel = false),
        "gl8",
        &[],
    );
    let on = program(&pool, "gl8", &[]);
    assert_eq!(fresnel_instrs(&off), 0);
    assert!(fresnel_instrs(&on) >= 3, "table, binding and enable");
    // Extinction: κ = 0 emits nothing; κ > 0, or forced on at κ = 0, emits the factor.
    assert_eq!(extinction_instrs(&on), 0);
    let kappa = program(
        &with(pool.clone(), |s| s.effects.extinction = 1.5),
        "gl8",
        &[],
    );
    assert_eq!(extinction_instrs(&kappa), 1);
    assert_eq!(
        extinction_instrs(&program(&pool, "gl8", &[("force_effects", 1.0)])),
        1
    );
    // Diffusion: β = 0 emits nothing.
    assert_eq!(diffusion_instrs(&on), 0);
    let beta = program(
        &with(pool.clone(), |s| s.effects.diffusion = 0.01),
        "gl8",
        &[],
    );
    assert!(diffusion_instrs(&beta) >= 3);
    // Dispersion: off, and on with equal iors (neutral), emit no per-channel resource.
    assert_eq!(dispersion_instrs(&on), 0);
    let neutral = with(pool.clone(), |s| {
        s.effects.dispersion = true;
        (s.water.ior_r, s.water.ior_g, s.water.ior_b) = (1.34, 1.34, 1.34);
    });
    let neutral_prog = program(&neutral, "gl8", &[]);
    assert_eq!(dispersion_instrs(&neutral_prog), 0);
    // … and is exactly the grey program at that ior.
    let grey = program(&with(pool.clone(), |s| s.water.ior = 1.34), "gl8", &[]);
    assert!(
        body(&neutral_prog) == body(&grey),
        "neutral dispersion ≠ grey at the same ior"
    );
    let disp = program(&small(scene("dispersion.toml")), "gl8", &[]);
    // Three channels × (transmit, refract, bottom).
    assert!(
        dispersion_instrs(&disp) >= 9,
        "{}",
        dispersion_instrs(&disp)
    );
    // A neutral value is the same program as the effect off: κ = 0 and β = 0 are the defaults,
    // so the only check left is that off costs strictly fewer instructions than forced on.
    let forced = program(&neutral, "gl8", &[("force_effects", 1.0)]);
    assert!(forced.instrs.len() > neutral_prog.instrs.len());
}

#[test]
fn off_equals_on_at_a_neutral_value() {
    // Dispersion on with equal iors, extinction at κ = 0 and diffusion at β = 0, forced on,
    // against all three off. Bounds, per effect:
    //  - extinction: e^{−0·x} = 1 exactly and x·1/bmax = x/bmax in f64, so the refraction
    //    texture's texels are the same numbers: no difference at all;
    //  - dispersion: each channel runs the grey channel's instructions with the same ior, and the
    //    composition writes A into one component through the same matrix: no difference;
    //  - diffusion: one extra pass through a one-tap kernel of weight 1 (after a copy into the
    //    padding image); a profile's kernel and convolution arithmetic may round that product
    //    once: at most 1 LSB of the 8-bit output.
    for profile in ["gl8", "ideal"] {
        let neutral = with(small(Scene::default_pool()), |s| {
            s.effects.dispersion = true;
            (s.water.ior_r, s.water.ior_g, s.water.ior_b) = (1.335, 1.335, 1.335);
        });
        let (off, _) = run(&program(&neutral, profile, &[]), profile);
        let forced = program(&neutral, profile, &[("force_effects", 1.0)]);
        assert!(dispersion_instrs(&forced) > 0 && extinction_instrs(&forced) > 0);
        assert!(diffusion_instrs(&forced) > 0);
        let (on, _) = run(&forced, profile);
        let d = max_lsb(&off, &on);
        println!("{profile}: off vs forced on at neutral: max {d:.3} LSB");
        assert!(d <= 1.0 + 1e-9, "{profile}: {d} LSB");
        // Without the diffusion pass the two must agree exactly: check extinction and
        // dispersion on their own by forcing with diffusion really on in both.
        let beta = with(neutral.clone(), |s| s.effects.diffusion = 0.01);
        let (off, _) = run(&program(&beta, profile, &[]), profile);
        let (on, _) = run(&program(&beta, profile, &[("force_effects", 1.0)]), profile);
        assert_eq!(
            max_lsb(&off, &on),
            0.0,
            "{profile}: extinction at κ = 0 and dispersion with equal iors change the output"
        );
    }
}

#[test]
fn each_dispersed_channel_is_the_grey_program_at_its_ior() {
    // At one output range (a measured range is the brightest channel's, which a grey run of
    // one channel does not see), each channel is the grey program at its ior, bit for bit.
    let s = with(scene("dispersion.toml"), |s| s.grid.size = 48);
    let fixed = [("e_range", 64.0)];
    let (rgb, _) = run(&program(&s, "gl8", &fixed), "gl8");
    let iors = [s.water.ior_r, s.water.ior_g, s.water.ior_b];
    for (c, ior) in iors.into_iter().enumerate() {
        let grey = with(s.clone(), |s| {
            s.effects.dispersion = false;
            s.water.ior = ior;
        });
        let (g, _) = run(&program(&grey, "gl8", &fixed), "gl8");
        let same = rgb.data.iter().zip(&g.data).all(|(p, q)| p[c] == q[0]);
        assert!(
            same,
            "channel {c} differs from the grey program at ior {ior}"
        );
    }
    // The channels differ: the caustics are coloured.
    let differ = rgb.data.iter().filter(|p| p[0] != p[2]).count();
    assert!(differ > 0, "red and blue are identical");
    println!(
        "dispersion 48²: {differ} of {} pixels have R ≠ B",
        rgb.data.len()
    );
}

#[test]
fn dispersed_channels_match_the_reference() {
    // As tests/caustics.rs: ideal against f64 photon tracing with a diffusion spread of about a
    // cell (σ = β·s ≈ 0.02 · 0.75 · 64 ≈ 1 cell), which the sharp-limit aliasing of both methods
    // needs to be comparable cell for cell; p = 8 photons per cell (≈ 1 % aliasing, reference.rs).
    let s = with(scene("dispersion.toml"), |s| {
        s.grid.size = 64;
        s.effects.diffusion = 0.02;
    });
    let (img, m) = run(&program(&s, "ideal", &[]), "ideal");
    let e_range = m.register("e_out").unwrap();
    let refs = reference::reference_rgb(&s, 8).unwrap();
    for (c, r) in refs.iter().enumerate() {
        let e = Field {
            n: 64,
            data: img.data.iter().map(|p| p[c] * e_range).collect(),
        };
        let rho = e.pearson(r);
        let rms = e.rms_diff(r);
        println!(
            "channel {c}: Pearson {rho:.4}, RMS {rms:.4} (E units), mean {:.4}",
            e.mean()
        );
        assert!(rho >= 0.95, "channel {c}: Pearson {rho}");
    }
}

#[test]
fn a_calm_scene_runs_fewer_gather_passes_than_a_stormy_one() {
    // storm.toml at 256² has a 74-cell window (hundreds of thousands of instructions); the
    // same waves over a 0.2-deep pool on a 32² grid keep it small. Calm water at the same grid
    // and depth: the residual displacement is a fraction of a cell, so the culled window leaves
    // only the passes of the one or two offsets around 0.
    let gather = |s: &Scene| {
        let prog = program(s, "gl8", &[]);
        let (_, m) = run(&prog, "gl8");
        let sum = summarize(&prog, m.explain());
        let st = sum.stage("Stage 6: gather").unwrap().clone();
        assert_eq!(
            sum.stages
                .iter()
                .map(|s| s.passes_run + s.passes_culled)
                .sum::<u64>(),
            m.stats().draws,
            "the summary accounts for every draw"
        );
        st
    };
    let at = |name| {
        with(scene(name), |s| {
            s.grid.size = 32;
            s.water.depth = 0.2;
        })
    };
    let calm = gather(&at("calm.toml"));
    let storm = gather(&at("storm.toml"));
    println!(
        "gather passes run: calm {}, storm {} (skipped by `when`: {}, {})",
        calm.passes_run, storm.passes_run, calm.passes_skipped, storm.passes_skipped
    );
    assert!(calm.passes_run > 0);
    assert!(calm.passes_run < storm.passes_run);
    assert!(calm.when_true < storm.when_true);
}

#[test]
fn frame_two_rebuilds_no_table_that_frame_one_built_with_every_effect() {
    // Dispersion with extinction and diffusion on: per-channel tables, textures and kernels.
    let s = with(scene("dispersion.toml"), |s| {
        s.grid.size = 24;
        s.effects.extinction = 1.5;
        s.effects.diffusion = 0.01;
    });
    let mut m = machine("gl8");
    m.set_explain(true);
    let mut built = Vec::new();
    for f in 0..2 {
        let t = f as f64 / s.time.fps;
        let prog = program(&s, "gl8", &[("t", t)]);
        m.begin_frame();
        m.run(&prog).unwrap();
        let sum = summarize(&prog, m.explain());
        let st = m.stats().clone();
        if f == 0 {
            assert!(st.tables_built >= 4 && st.textures_built >= 5 && st.kernels_built >= 4);
            built = sum.stages.iter().flat_map(|s| s.built.clone()).collect();
            assert!(built.iter().any(|b| b.contains("refract_b")), "{built:?}");
        } else {
            assert_eq!(
                (st.tables_built, st.textures_built, st.kernels_built),
                (0, 0, 0),
                "frame 2 rebuilt: {:?}",
                sum.stages
                    .iter()
                    .flat_map(|s| s.built.clone())
                    .collect::<Vec<_>>()
            );
            let reused = st.tables_reused + st.textures_reused + st.kernels_reused;
            assert_eq!(
                reused as usize,
                built.len(),
                "frame 2 reuses what frame 1 built"
            );
        }
    }
}

#[test]
fn run_explain_prints_per_stage_and_per_pass() {
    let out = std::env::temp_dir().join(format!("fixedpipe-explain-{}.png", std::process::id()));
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
        .args([
            "run",
            "programs/caustics.pipe",
            "--set",
            "size=24",
            "--explain",
            "--out",
        ])
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8(output.stdout).unwrap();
    for want in [
        "Stage 0: tables and kernels:",
        "built: table transmit: built",
        "Stage 6: gather:",
        "skipped by `when`",
        "dropped",
        "when blocks (passes):",
        "skipped (condition false)",
        "ran (condition true)",
    ] {
        assert!(text.contains(want), "`{want}` missing from:\n{text}");
    }
    // The summary is per stage, not per instruction: far fewer lines than instructions run.
    let lines = text.lines().filter(|l| l.starts_with('[')).count();
    assert_eq!(
        lines, 0,
        "--explain (summary) printed the per-instruction log"
    );
    let _ = std::fs::remove_file(&out);
}
