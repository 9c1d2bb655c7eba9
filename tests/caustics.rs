//! The refraction program (`programs/caustics.pipe`) against the invariants of BRIEF §8 and the
//! physical reference (issue 4).

use fixedpipe::cli::compile_for_scene;
use fixedpipe::precision::Profile;
use fixedpipe::reference::{self, Field};
use fixedpipe::scene::Scene;
use fixedpipe::vm::run::{AnyMachine, run_in_memory};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scene(name: &str) -> Scene {
    Scene::load(&root().join("programs/scenes").join(name)).unwrap()
}

/// Runs caustics.pipe on a scene under a profile, with extra param overrides; returns E.
fn caustics(s: &Scene, profile: &str, extra: &[(&str, f64)]) -> (Field, f64) {
    let p = Profile::parse(profile).unwrap();
    let e_range = extra
        .iter()
        .find(|(n, _)| *n == "e_range")
        .map_or(4.0, |x| x.1);
    let prog = compile_for_scene(&root().join("programs/caustics.pipe"), s, p.limits, extra)
        .unwrap_or_else(|d| panic!("{d}"));
    let m = run_in_memory(&p, &prog).unwrap_or_else(|e| panic!("{e}"));
    let img = m.host_image("caustics").unwrap();
    let n = img.width as usize;
    assert_eq!(img.height as usize, n);
    let data = img.data.iter().map(|px| px[0] * e_range).collect();
    (Field { n, data }, e_range)
}

fn with(mut s: Scene, f: impl FnOnce(&mut Scene)) -> Scene {
    f(&mut s);
    s
}

#[test]
fn flat_water_gives_one_everywhere() {
    for elevation in [90.0, 60.0, 25.0] {
        let s = with(scene("flat.toml"), |s| {
            s.grid.size = 48;
            s.light.elevation = elevation;
        });
        let (ideal, _) = caustics(&s, "ideal", &[]);
        let worst = ideal
            .data
            .iter()
            .map(|e| (e - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12,
            "ideal, elevation {elevation}: max |E − 1| = {worst}"
        );
        let (gl8, range) = caustics(&s, "gl8", &[]);
        let lsb = range / 255.0;
        let worst = gl8.data.iter().map(|e| (e - 1.0).abs()).fold(0.0, f64::max);
        assert!(
            worst <= lsb + 1e-12,
            "gl8, elevation {elevation}: max |E − 1| = {worst} > 1 LSB ({lsb})"
        );
    }
}

#[test]
fn energy_is_conserved_in_ideal() {
    // Fresnel off, κ = 0, a periodic domain: the mean of E is 1. A wide output range keeps the
    // caustic peaks from saturating the (clamped) framebuffer.
    let s = with(Scene::default_pool(), |s| {
        s.grid.size = 96;
        s.effects.fresnel = false;
        s.effects.extinction = 0.0;
    });
    let (e, _) = caustics(&s, "ideal", &[("e_range", 256.0)]);
    let mean = e.mean();
    assert!((mean - 1.0).abs() < 0.01, "mean E = {mean}");
    assert!(e.max() > 1.5, "the scene has caustics (max {})", e.max());
}

#[test]
fn paraxial_sine_at_half_the_focal_depth() {
    let s = scene("sine1d.toml");
    // One photon per cell aliases against a one-cell splat where the light diverges (E < 1
    // here); a three-cell tent (splat_radius = 3) removes most of it — see docs/thesis.md.
    let (e, _) = caustics(&s, "ideal", &[("splat_radius", 3.0)]);
    let n = e.n;
    let cell = s.grid.extent / n as f64;
    let mut worst: f64 = 0.0;
    for ix in 0..n {
        let x = (ix as f64 + 0.5) * cell;
        let want = reference::paraxial_sine_bottom(&s, x);
        for iy in [0, n / 2, n - 1] {
            worst = worst.max((e.get(ix, iy) / want - 1.0).abs());
        }
    }
    assert!(
        worst < 0.10,
        "program vs paraxial formula: max relative error {worst}"
    );
    // The peak sits under the crest: sin(kx + φ) = 1 at x = L/4 for m = 1, φ = 0.
    let (px, _) = e.argmax();
    let crest = (0.25 * n as f64 - 0.5).round() as i64;
    let d = (px as i64 - crest)
        .rem_euclid(n as i64)
        .min((crest - px as i64).rem_euclid(n as i64));
    assert!(d <= 1, "peak at cell {px}, crest at {crest}");
    println!("paraxial: max relative error {worst:.4}, peak at {px} (crest {crest})");
}

#[test]
fn matches_the_reference_when_diffusion_spreads_a_cell() {
    // σ = β·s ≈ 0.02 · 0.75 · 128 ≈ 1.9 cells.
    let s = with(Scene::default_pool(), |s| {
        s.grid.size = 128;
        s.effects.diffusion = 0.02;
    });
    let (e, _) = caustics(&s, "ideal", &[("e_range", 256.0)]);
    let r = reference::reference(&s, 8).unwrap();
    let rho = e.pearson(&r);
    println!("diffusion 0.02: Pearson(ideal program, reference) = {rho:.4}");
    assert!(rho >= 0.95, "Pearson {rho}");
    // The figure at zero diffusion, reported (sharp caustics magnify any sub-cell difference).
    let s0 = with(s.clone(), |s| s.effects.diffusion = 0.0);
    let (e0, _) = caustics(&s0, "ideal", &[("e_range", 256.0)]);
    let r0 = reference::reference(&s0, 8).unwrap();
    println!(
        "diffusion 0: Pearson(ideal program, reference) = {:.4}",
        e0.pearson(&r0)
    );
}

#[test]
fn gl8_stays_close_to_ideal_on_the_default_pool() {
    let s = with(Scene::default_pool(), |s| s.grid.size = 64);
    let (a, range) = caustics(&s, "gl8", &[]);
    let (b, _) = caustics(&s, "ideal", &[]);
    assert!(
        a.data
            .iter()
            .all(|v| v.is_finite() && (0.0..=range).contains(v))
    );
    let rms = (a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        / a.data.len() as f64)
        .sqrt();
    println!(
        "gl8 vs ideal at 64²: RMS {rms:.4} (in E units), {:.2} output LSB",
        rms / (range / 255.0)
    );
    assert!(
        a.pearson(&b) > 0.9,
        "gl8 and ideal disagree: Pearson {}",
        a.pearson(&b)
    );
}

#[test]
fn the_program_runs_from_the_command_line() {
    let out = std::env::temp_dir().join(format!("fixedpipe-caustics-{}.png", std::process::id()));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
        .args(["run", "programs/caustics.pipe", "--set", "size=32", "--out"])
        .arg(&out)
        .current_dir(root())
        .status()
        .unwrap();
    assert!(status.success());
    assert!(Path::new(&out).exists());
    let _ = std::fs::remove_file(&out);
}

#[test]
fn frame_two_rebuilds_nothing_stage_0_built() {
    // Two frames of an animation: the time moves the waves (an input), but no Stage 0 table,
    // kernel or texture depends on it, so frame 2 reuses all of them.
    let out = std::env::temp_dir().join(format!("fixedpipe-anim-{}.gif", std::process::id()));
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
        .args([
            "run",
            "programs/caustics.pipe",
            "--set",
            "size=24",
            "--frames",
            "2",
            "--json",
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
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let stats = |f: usize, k: &str| v["frames"][f]["stats"][k].as_u64().unwrap();
    for kind in ["tables", "kernels", "textures"] {
        let built = format!("{kind}_built");
        let reused = format!("{kind}_reused");
        assert!(stats(0, &built) > 0, "frame 1 builds its {kind}");
        assert_eq!(stats(1, &built), 0, "frame 2 rebuilt {kind}");
        assert_eq!(
            stats(1, &reused),
            stats(0, &built),
            "frame 2 reuses every {kind}"
        );
    }
    // The pixel-texture bindings too (and with them their per-code texel tables).
    assert!(stats(0, "bindings_made") > 0);
    assert_eq!(stats(1, "bindings_made"), 0, "frame 2 made a binding");
    assert_eq!(stats(1, "bindings_reused"), stats(0, "bindings_made"));
    assert!(out.exists());
    let _ = std::fs::remove_file(&out);
}

#[test]
fn one_compiled_program_animates_as_compiling_each_frame_does() {
    // `t` is an input: a run of the compiled program with `t` set gives the pixels of the
    // program compiled at that `t` (what `run --frames` relies on to compile once).
    let s = with(Scene::default_pool(), |s| s.grid.size = 32);
    let path = root().join("programs/caustics.pipe");
    for profile in ["gl8", "f32"] {
        let p = Profile::parse(profile).unwrap();
        let at = |t: f64| compile_for_scene(&path, &s, p.limits, &[("t", t)]).unwrap();
        let image = |m: &AnyMachine| m.host_image("caustics").unwrap();
        let compiled_at = |t: f64| image(&run_in_memory(&p, &at(t)).unwrap());
        let once = at(0.0);
        let mut m = AnyMachine::new(&p);
        m.set_write_files(false);
        m.run(&once).unwrap();
        assert_eq!(image(&m), compiled_at(0.0), "{profile}");
        for t in [0.4, 1.25] {
            m.begin_frame();
            m.set_input("t", t);
            m.run(&once).unwrap();
            let want = compiled_at(t);
            assert_ne!(
                want,
                compiled_at(0.0),
                "{profile}: the waves move by t = {t}"
            );
            assert_eq!(image(&m), want, "{profile} at t = {t}");
        }
        // An input the program does not declare is refused, by name.
        m.set_input("tide", 1.0);
        let e = m.run(&once).unwrap_err().to_string();
        assert!(e.contains("`tide`") && e.contains("its inputs: t"), "{e}");
    }
}
