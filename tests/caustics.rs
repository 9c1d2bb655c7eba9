//! The refraction program (`programs/caustics.pipe`) against its invariants and the physical
//! reference (docs/thesis.md): flat water, energy, the output range, the sampling estimator.

mod common;

use common::root;
use fixedpipe::cli::compile_for_scene;
use fixedpipe::precision::Profile;
use fixedpipe::reference::{self, Field};
use fixedpipe::scene::Scene;
use fixedpipe::vm::run::{AnyMachine, run_in_memory};
use std::path::Path;

fn scene(name: &str) -> Scene {
    Scene::load(&root().join("programs/scenes").join(name)).unwrap()
}

/// Runs caustics.pipe on a scene under a profile, with extra param overrides; returns E and the
/// range the run stored it at.
fn caustics(s: &Scene, profile: &str, extra: &[(&str, f64)]) -> (Field, f64) {
    let (e, m) = run_caustics(s, profile, extra);
    (e, m.register("e_out").unwrap())
}

/// The run behind [`caustics`] and [`caustics_reports`]: E decoded with the range the program
/// stored it at (it reports it; the save's encoding is the same), and the machine.
fn run_caustics(s: &Scene, profile: &str, extra: &[(&str, f64)]) -> (Field, AnyMachine) {
    run_program(&root().join("programs/caustics.pipe"), s, profile, extra)
}

/// [`run_caustics`] for a program file of the same outputs (a variant of caustics.pipe).
fn run_program(
    path: &Path,
    s: &Scene,
    profile: &str,
    extra: &[(&str, f64)],
) -> (Field, AnyMachine) {
    let p = Profile::parse(profile).unwrap();
    let prog = compile_for_scene(path, s, p.limits, extra).unwrap_or_else(|d| panic!("{d}"));
    let m = run_in_memory(&p, &prog).unwrap_or_else(|e| panic!("{e}"));
    let e_range = m.register("e_out").unwrap();
    let img = m.host_image("caustics").unwrap();
    let n = img.width as usize;
    assert_eq!(img.height as usize, n);
    let data = img.data.iter().map(|px| px[0] * e_range).collect();
    (Field { n, data }, m)
}

fn with(mut s: Scene, f: impl FnOnce(&mut Scene)) -> Scene {
    f(&mut s);
    s
}

#[test]
fn flat_water_gives_exactly_one_in_every_profile() {
    // The first output range is moved to one whose inverse is a framebuffer code, and the
    // c·T(c) table's own flat-water entry normalises the power: flat water stores the code of
    // 1/e_range and reads back exactly 1 in gl8, spec and ideal.
    for elevation in [90.0, 60.0, 25.0] {
        let s = with(scene("flat.toml"), |s| {
            s.grid.size = 48;
            s.light.elevation = elevation;
        });
        for profile in ["gl8", "gl10", "gl12", "gl16", "spec", "f32", "ideal"] {
            let (e, range) = caustics(&s, profile, &[]);
            let worst = e.data.iter().map(|e| (e - 1.0).abs()).fold(0.0, f64::max);
            // f32 computes k0·P in single precision: a few ulps of 1 (2 measured at 25°).
            // gl10/gl12/gl16 round the c·T(c) product and the blend at their own width, which
            // k0 (computed in f64 from the table's entry) does not see: within one output code.
            let tol = match profile {
                "f32" => 4.0 * f32::EPSILON as f64,
                "gl10" | "gl12" | "gl16" => {
                    range / ((1u64 << profile[2..].parse::<u32>().unwrap()) - 1) as f64
                }
                _ => 1e-12,
            };
            println!("{profile}, elevation {elevation}: max |E − 1| = {worst:e}");
            assert!(
                worst <= tol,
                "{profile}, elevation {elevation}: max |E − 1| = {worst} (range {range})"
            );
        }
    }
}

#[test]
fn energy_is_conserved_in_ideal() {
    // Fresnel off, κ = 0, a periodic domain: the mean of E is 1, with the program's own output
    // range (no caustic peak may be clipped).
    let s = with(Scene::default_pool(), |s| {
        s.grid.size = 96;
        s.effects.fresnel = false;
        s.effects.extinction = 0.0;
    });
    let (e, _) = caustics(&s, "ideal", &[]);
    let mean = e.mean();
    assert!((mean - 1.0).abs() < 1e-3, "mean E = {mean}");
    assert!(e.max() > 1.5, "the scene has caustics (max {})", e.max());
}

/// Runs caustics.pipe and returns E with the run's reports.
fn caustics_reports(
    s: &Scene,
    profile: &str,
    extra: &[(&str, f64)],
) -> (Field, Vec<(String, f64)>) {
    let (e, m) = run_caustics(s, profile, extra);
    (e, m.reports().to_vec())
}

fn last(reports: &[(String, f64)], name: &str) -> f64 {
    reports.iter().rev().find(|(n, _)| n == name).unwrap().1
}

#[test]
fn the_output_range_holds_the_peak_and_fixed_ranges_say_when_they_clip() {
    // The default pool at 64² peaks near 8× flat water. By default every profile stores E at
    // the smallest range ≥ max(peak, e_min) whose inverse is a code (255/m in 8-bit outputs), and
    // nothing saturates. Given a fixed range of 2, a float framebuffer still stores the image
    // at the peak's range (the same E, to f64 rounding); a fixed-point one keeps the range it
    // was given and reports that light was clipped.
    let s = with(Scene::default_pool(), |s| s.grid.size = 64);
    let (wide, rep_wide) = caustics_reports(&s, "ideal", &[]);
    assert!(wide.max() > 4.0, "the pool focuses: peak {}", wide.max());
    let e = last(&rep_wide, "e_range");
    let m = 255.0 / e;
    assert!(
        (m - m.round()).abs() < 1e-9,
        "1/e_range = {m}/255 is an 8-bit code"
    );
    assert!(e >= wide.max(), "range {e} below the peak {}", wide.max());
    let floor = wide.max().max(16.0); // e_min
    assert!(
        255.0 / (m.round() + 1.0) < floor,
        "range {e} is not the smallest code-aligned range above max(peak {}, e_min)",
        wide.max()
    );
    assert_eq!(last(&rep_wide, "saturated"), 0.0);
    let (low, rep) = caustics_reports(&s, "ideal", &[("e_range", 2.0)]);
    assert_eq!(last(&rep, "e_range"), e, "{rep:?}");
    assert_eq!(last(&rep, "saturated"), 0.0);
    let d = wide.max_abs_diff(&low);
    assert!(
        d < 1e-9 * wide.max(),
        "ideal: image at range 2 differs by {d}"
    );
    assert_eq!(last(&rep_wide, "clipped_energy"), 0.0);
    assert_eq!(
        last(&rep, "clipped_energy"),
        0.0,
        "a float floor never clips"
    );
    for profile in ["gl8", "gl12"] {
        let (img, r) = caustics_reports(&s, profile, &[]);
        assert_eq!(last(&r, "saturated"), 0.0, "{profile} default: {r:?}");
        assert_eq!(last(&r, "clipped_energy"), 0.0, "{profile} default: {r:?}");
        assert!(last(&r, "e_range") >= img.max(), "{profile}: {r:?}");
        let (_, r) = caustics_reports(&s, profile, &[("e_range", 2.0)]);
        assert_eq!(last(&r, "saturated"), 1.0, "{profile} at range 2: {r:?}");
        let e2 = last(&r, "e_range");
        assert!(e2 < 2.0 + 1e-9, "{profile}: {r:?}");
        // The fraction of the light above the fixed range, as the unclipped image of the
        // default run says (its own codes: within half a code of its range per cell).
        let above: f64 = img.data.iter().map(|v| (v - e2).max(0.0)).sum();
        let want = above / img.data.iter().sum::<f64>();
        let got = last(&r, "clipped_energy");
        assert!(
            want > 0.05 && (got - want).abs() < 0.004,
            "{profile}: clipped_energy {got}, the unclipped image says {want}"
        );
        // A floor summed in place (no accumulation buffer) keeps no record of what it cut.
        let (_, r) = caustics_reports(&s, profile, &[("e_range", 2.0), ("flush_rows", 0.0)]);
        assert_eq!(last(&r, "clipped_energy"), -1.0, "{profile}: {r:?}");
    }
}

#[test]
fn gl8_agrees_with_the_reference_on_the_hard_scenes() {
    // The 8-bit machine against f64 photon tracing on the hard scenes (their own grids, 48²
    // and 37²): Pearson r ≥ 0.97 wherever there are caustics to correlate. Measured: 0.9890
    // (odd) to 0.9995 (focus). The 256² scenes of programs/scenes reach 0.975 (the long-wave
    // sine, where 8-bit slopes limit: docs/thesis.md, "Where 8 bits hurt") to 0.998.
    let dir = root().join("programs/scenes/hard");
    let files = common::files_with_extension(&dir, "toml");
    let mut checked = 0;
    for f in files {
        let s = Scene::load(&f).unwrap();
        if s.grid.size > 64 {
            continue;
        }
        let reference = reference::reference(&s, 8).unwrap();
        let m = reference.mean();
        let sd = (reference.data.iter().map(|v| (v - m).powi(2)).sum::<f64>()
            / reference.data.len() as f64)
            .sqrt();
        if sd <= 0.02 {
            continue;
        }
        let (e, rep) = caustics_reports(&s, "gl8", &[]);
        let r = e.pearson(&reference);
        println!("{}: gl8 r = {r:.4}", f.display());
        assert_eq!(last(&rep, "saturated"), 0.0, "{}", f.display());
        assert!(r >= 0.97, "{}: gl8 r = {r}", f.display());
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} hard scenes have caustics");
}

/// The shipped scenes, at most 64² (the reference and the program scale as N² and N⁴).
fn shipped_scenes() -> Vec<(String, Scene)> {
    let mut out = Vec::new();
    for dir in ["programs/scenes", "programs/scenes/hard"] {
        for f in common::files_with_extension(&root().join(dir), "toml") {
            let mut s = Scene::load(&f).unwrap();
            s.grid.size = s.grid.size.min(64);
            let name = format!("{dir}/{}", f.file_name().unwrap().to_string_lossy());
            out.push((name, s));
        }
    }
    out
}

#[test]
fn every_shipped_scene_agrees_with_the_reference_and_clips_nothing() {
    // ideal against f64 photon tracing (8² photons per cell): the same total light (mean E
    // within 0.5 %), nothing saturated, and Pearson r ≥ R_MIN wherever the reference has
    // caustics to correlate (its standard deviation above 0.02; flat and calm water have none,
    // and there the pointwise error is bounded instead).
    // Measured at these sizes: 0.9935 on murky (64²), 0.9967 on hard/storm (48², slopes up to
    // 1.4), 0.9973-1.0000 elsewhere.
    const R_MIN: f64 = 0.99;
    let mut worst_r: f64 = 1.0;
    for (name, s) in shipped_scenes() {
        if s.effects.dispersion {
            continue; // dispersed_channels_match_the_reference (tests/effects.rs)
        }
        let (e, rep) = caustics_reports(&s, "ideal", &[]);
        let r = reference::reference(&s, 8).unwrap();
        assert_eq!(last(&rep, "saturated"), 0.0, "{name}: saturated");
        let (me, mr) = (e.mean(), r.mean());
        assert!(
            (me / mr - 1.0).abs() < 5e-3,
            "{name}: mean E {me} vs reference {mr}"
        );
        let sd =
            (r.data.iter().map(|v| (v - mr).powi(2)).sum::<f64>() / r.data.len() as f64).sqrt();
        if sd > 0.02 {
            let rho = e.pearson(&r);
            println!(
                "{name:<36} N {:>3}: r = {rho:.4}, mean {me:.4} / {mr:.4}, peak {:.2} / {:.2}",
                s.grid.size,
                e.max(),
                r.max()
            );
            worst_r = worst_r.min(rho);
            assert!(
                rho >= R_MIN,
                "{name}: Pearson(ideal program, reference) = {rho}"
            );
        } else {
            let d = e.max_abs_diff(&r);
            println!(
                "{name:<36} N {:>3}: sd {sd:.2e}, max |E − ref| = {d:.2e}",
                s.grid.size
            );
            assert!(d < 0.05, "{name}: max |E − ref| = {d}");
        }
    }
    println!("worst r = {worst_r:.4}");
}

/// The shipped program with its `samples` param replaced by `samples` (a list literal), written
/// to a temporary file that the caller removes.
fn with_samples(samples: &str, tag: &str) -> std::path::PathBuf {
    const SHIPPED: &str =
        "param samples = [[-0.375, -0.125], [0.125, -0.375], [0.375, 0.125], [-0.125, 0.375]]";
    let src = std::fs::read_to_string(root().join("programs/caustics.pipe")).unwrap();
    assert!(src.contains(SHIPPED), "the shipped sample pattern moved");
    let path = std::env::temp_dir().join(format!(
        "fixedpipe-samples-{tag}-{}.pipe",
        std::process::id()
    ));
    std::fs::write(
        &path,
        src.replace(SHIPPED, &format!("param samples = {samples}")),
    )
    .unwrap();
    path
}

#[test]
fn rotated_samples_remove_the_sampling_grid() {
    // The paraxial sine diverges light over half its period: one sample per cell with a
    // one-cell splat leaves gaps there (the dot pattern), the shipped four samples a cell fill
    // them. The error's power at the highest spatial frequencies (the cell-scale octave) must
    // fall to under a fifth of the single sample's, and r against the reference rise.
    let s = with(scene("sine1d.toml"), |s| s.grid.size = 64);
    let r = reference::reference(&s, 8).unwrap();
    let n = s.grid.size;
    let top_octave_power = |e: &Field| {
        // A 1D DFT of the error along x on every row (the sine varies in x only).
        let mut p = 0.0;
        for y in 0..n {
            let err: Vec<f64> = (0..n).map(|x| e.get(x, y) - r.get(x, y)).collect();
            for k in n / 4..=n / 2 {
                let (mut re, mut im) = (0.0, 0.0);
                for (x, v) in err.iter().enumerate() {
                    let a = 2.0 * std::f64::consts::PI * (k * x) as f64 / n as f64;
                    re += v * a.cos();
                    im -= v * a.sin();
                }
                p += re * re + im * im;
            }
        }
        p
    };
    let run_with = |s: &Scene, samples: &str, tag: &str| {
        let path = with_samples(samples, tag);
        let (e, _) = run_program(&path, s, "ideal", &[]);
        let _ = std::fs::remove_file(&path);
        e
    };
    let one = run_with(&s, "[[0, 0]]", "one");
    let (four, _) = caustics_reports(&s, "ideal", &[]);
    let (p1, p4) = (top_octave_power(&one), top_octave_power(&four));
    println!(
        "sine1d 64²: r one sample {:.4}, four {:.4}; top-octave error power {p1:.3e} → {p4:.3e} ({:.1} %)",
        one.pearson(&r),
        four.pearson(&r),
        100.0 * p4 / p1
    );
    assert!(p4 <= 0.2 * p1, "top-octave error power {p4} vs {p1}");
    assert!(four.pearson(&r) > one.pearson(&r));
    // Samples on a regular lattice alias against the one-cell splat wherever the light is
    // stretched: the diagonal pair (lattice spacing ½ on both axes) leaves hard/murky at r
    // 0.989, the rotated four (eight distinct positions on each axis) at 0.999.
    let m = scene("hard/murky.toml");
    let rm = reference::reference(&m, 8).unwrap();
    let pair = run_with(&m, "[[-0.25, -0.25], [0.25, 0.25]]", "pair");
    let (rotated, _) = caustics_reports(&m, "ideal", &[]);
    let (r2, r4) = (pair.pearson(&rm), rotated.pearson(&rm));
    println!("hard/murky: r diagonal pair {r2:.4}, rotated four {r4:.4}");
    assert!(r4 >= 0.995, "rotated four samples: r {r4}");
    assert!(r4 > r2 + 0.005, "rotated {r4} vs diagonal pair {r2}");
}

#[test]
fn gl8_keeps_the_light_within_its_rounding() {
    // gl8 sums the gather in the accumulation buffer, each group of passes drawn at the
    // framebuffer's full range, so no contribution rounds away: on the default pool at 64² its
    // mean E is within 2 % of ideal's (the rest is the flat-water normalisation of a rounding
    // tie, docs/thesis.md "Power"). Summed in the floor at a range of 64 (`flush_rows = 0`,
    // the thesis's formulation) each pass's P·K is a code or two and gl8 loses light (4.9 %
    // with four samples a cell, averaged in the buffer; over 3 % is asserted).
    // gl12 holds 16 times finer codes and loses far less.
    let s = with(Scene::default_pool(), |s| s.grid.size = 64);
    let (ideal, _) = caustics_reports(&s, "ideal", &[]);
    let (g8, r8) = caustics_reports(&s, "gl8", &[]);
    let (g12, _) = caustics_reports(&s, "gl12", &[]);
    let (m0, m8, m12) = (ideal.mean(), g8.mean(), g12.mean());
    println!(
        "mean E: ideal {m0:.4}, gl8 {m8:.4}, gl12 {m12:.4}; r gl8 {:.4}, gl12 {:.4}",
        g8.pearson(&ideal),
        g12.pearson(&ideal)
    );
    assert_eq!(last(&r8, "saturated"), 0.0);
    assert!((m8 / m0 - 1.0).abs() < 0.02, "gl8 mean {m8} vs ideal {m0}");
    let (floor_summed, _) = caustics_reports(&s, "gl8", &[("flush_rows", 0.0)]);
    let m_floor = floor_summed.mean();
    println!("gl8 summed in the floor: mean E {m_floor:.4}");
    assert!(
        m_floor / m0 < 0.97,
        "summing in the floor no longer loses light ({m_floor}): the comparison is moot"
    );
    assert!(
        (m12 / m0 - 1.0).abs() < (m8 / m0 - 1.0).abs(),
        "gl12 {m12} not closer than gl8 {m8}"
    );
    assert!(
        (m12 / m0 - 1.0).abs() < 0.01,
        "gl12 mean {m12} vs ideal {m0}"
    );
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
    let (e, _) = caustics(&s, "ideal", &[]);
    let r = reference::reference(&s, 8).unwrap();
    let rho = e.pearson(&r);
    println!("diffusion 0.02: Pearson(ideal program, reference) = {rho:.4}");
    assert!(rho >= 0.95, "Pearson {rho}");
    // The figure at zero diffusion, reported (sharp caustics magnify any sub-cell difference).
    let s0 = with(s.clone(), |s| s.effects.diffusion = 0.0);
    let (e0, _) = caustics(&s0, "ideal", &[]);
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
    let rms = a.rms_diff(&b);
    // The goal in the unit it was set in: LSBs of an 8-bit image of E/4 (4/255 in E), at most
    // 4 at 256² (21 before the gather summed in the accumulation buffer and the ranges were
    // measured). Measured here at 64²: 1.60, r 0.99961; at 256² (below) 6.1.
    let lsb4 = 4.0 / 255.0;
    println!(
        "gl8 vs ideal at 64²: RMS {rms:.4} in E = {:.2} LSB of E/4, {:.2} output LSB; r {:.5}",
        rms / lsb4,
        rms / (range / 255.0),
        a.pearson(&b)
    );
    assert!(
        rms <= 2.5 * lsb4,
        "gl8 vs ideal RMS {} LSB of E/4",
        rms / lsb4
    );
    assert!(
        a.pearson(&b) > 0.999,
        "gl8 and ideal disagree: Pearson {}",
        a.pearson(&b)
    );
    // The full-size pool, where the caustics are sharp (peak 52): the goal of 4 LSB is not met
    // there (measured 6.1); this bounds a regression.
    let s = Scene::default_pool();
    let (a, _) = caustics(&s, "gl8", &[]);
    let (b, _) = caustics(&s, "ideal", &[]);
    let rms256 = a.rms_diff(&b);
    println!(
        "gl8 vs ideal at 256²: RMS {:.2} LSB of E/4; r {:.5}",
        rms256 / lsb4,
        a.pearson(&b)
    );
    assert!(
        rms256 <= 7.0 * lsb4,
        "256²: RMS {} LSB of E/4",
        rms256 / lsb4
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
            stats(0, &built) + stats(0, &reused),
            "frame 2 reuses every {kind} as often as frame 1 used it"
        );
    }
    // The pixel-texture bindings too (and with them their per-code texel tables): each of the
    // two surface samples binds the same textures, so frame 1 makes them once and reuses them
    // for its second sample; frame 2 makes none.
    assert!(stats(0, "bindings_made") > 0);
    assert_eq!(stats(1, "bindings_made"), 0, "frame 2 made a binding");
    assert_eq!(
        stats(1, "bindings_reused"),
        stats(0, "bindings_made") + stats(0, "bindings_reused")
    );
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
