//! The hard cases of docs/stability.md (grazing light, steep waves, deep water, calm water, the
//! focal depth, heavy extinction, tiny and odd grids, wide kernels): every scene in `programs/scenes/hard/` through
//! `programs/caustics.pipe` under gl8, gl12 and ideal, plus the VM-level cases (tables of width
//! 1 and 2, a kernel at the size limit, constant images) as small programs.
//!
//! For every case: no NaN or infinity in any image the machine holds (intermediates included) or
//! in any reported scalar; every stored value in [0, 1]; the same bytes on 1 and 2 threads; the
//! error against ideal printed and held to a stated bound; RMS error not growing from gl8 to gl12
//! beyond a stated noise bound. docs/stability.md quotes the figures this prints
//! (`cargo test --release --no-default-features --test hard_cases -- --nocapture`).

mod common;

use common::root;
use fixedpipe::lang::compile_for_scene;
use fixedpipe::lang::{CompileOptions, compile};
use fixedpipe::precision::Profile;
use fixedpipe::scene::Scene;
use fixedpipe::vm::instr::Program;
use fixedpipe::vm::run::{AnyMachine, run_in_memory};
use std::collections::BTreeMap;
use std::path::Path;

/// The caustics program's gl8 output step in E: its first output range, `e_range` = 64, moved to
/// the nearest range whose inverse is an 8-bit code (255/4 = 63.75), over 255 codes. The images
/// themselves are decoded with the range each run reports (`e_range`).
const E_RANGE: f64 = 63.75;
/// One 8-bit output LSB, in units of E.
const LSB8: f64 = E_RANGE / 255.0;
/// Noise allowed on "RMS error does not grow from gl8 to gl12": a quarter of an 8-bit output
/// LSB. gl8's error includes the 8-bit output rounding (RMS 1/√12 ≈ 0.29 LSB for a uniform
/// rounding error), which gl12 does not have, so a genuine gain is at least that big wherever
/// the output is not constant; a quarter LSB absorbs the case where both are exactly on a level.
const NOISE: f64 = 0.25 * LSB8;

/// Everything a run leaves behind that the checks read.
struct Outcome {
    /// Every image the machine holds at the end, by name: (width, height, RGBA values).
    images: BTreeMap<String, (u32, u32, Vec<[f64; 4]>)>,
    reports: BTreeMap<String, f64>,
}

fn collect(m: &AnyMachine) -> Outcome {
    let images = m
        .image_names()
        .into_iter()
        .map(|n| {
            let img = m.host_image(&n).unwrap();
            (n, (img.width, img.height, img.data))
        })
        .collect();
    let reports = m.reports().iter().cloned().collect();
    Outcome { images, reports }
}

/// Runs a program on a rayon pool of `threads` threads (the CPU backend parallelises there).
fn run_on(threads: usize, profile: &Profile, prog: &Program) -> Outcome {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| collect(&run_in_memory(profile, prog).unwrap_or_else(|e| panic!("{e}"))))
}

/// The checks every case must pass whatever the profile: finite, stored values in [0, 1].
fn check_finite_and_bounded(case: &str, profile: &str, o: &Outcome) {
    for (name, (_, _, data)) in &o.images {
        for (k, px) in data.iter().enumerate() {
            for v in px {
                assert!(
                    v.is_finite() && (0.0..=1.0).contains(v),
                    "{case}/{profile}: image `{name}` pixel {k} holds {v}"
                );
            }
        }
    }
    for (name, v) in &o.reports {
        assert!(v.is_finite(), "{case}/{profile}: report {name} = {v}");
    }
}

/// Runs `prog` under `profile` on 1 and 2 threads, asserts identical images (every value,
/// intermediates included), and returns the outcome.
fn run_checked(case: &str, profile: &str, prog: &Program) -> Outcome {
    let p = Profile::parse(profile).unwrap();
    let one = run_on(1, &p, prog);
    let two = run_on(2, &p, prog);
    for (name, (w, h, a)) in &one.images {
        let (w2, h2, b) = &two.images[name];
        assert!(
            (w, h) == (w2, h2)
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| x.map(f64::to_bits) == y.map(f64::to_bits)),
            "{case}/{profile}: image `{name}` differs between 1 and 2 threads"
        );
    }
    check_finite_and_bounded(case, profile, &one);
    one
}

/// Compiles caustics.pipe for a scene under a profile's limits, with extra overrides.
fn caustics_program(s: &Scene, profile: &str, extra: &[(&str, f64)]) -> Program {
    try_caustics_program(s, profile, extra).unwrap_or_else(|d| panic!("{d}"))
}

fn try_caustics_program(
    s: &Scene,
    profile: &str,
    extra: &[(&str, f64)],
) -> Result<Program, fixedpipe::lang::Diagnostics> {
    let p = Profile::parse(profile).unwrap();
    compile_for_scene(&root().join("programs/caustics.pipe"), s, p.limits, extra)
}

/// E at every cell (from the grey output image `caustics`).
fn irradiance(o: &Outcome) -> Vec<f64> {
    o.images["caustics"]
        .2
        .iter()
        .map(|px| px[0] * o.reports["e_range"])
        .collect()
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The figures of one hard scene under the three profiles.
struct Figures {
    ideal: Vec<f64>,
    gl8: Vec<f64>,
    gl12: Vec<f64>,
    /// The Stage 4 displacement code's step (cells), as the program reports it (`rho_step`).
    rho_step: f64,
}

/// Runs a scene under ideal, gl8 and gl12 with every per-run check, asserts that Stage 5's
/// measured displacement never reached the ends of the Stage 4 encoding (`encoded_x_min` …
/// `encoded_y_max`: that would mean clamped, lost light), prints the errors against ideal and checks that RMS error does not
/// grow from gl8 to gl12.
fn hard_scene(name: &str, extra: &[(&str, f64)]) -> Figures {
    let s = Scene::load(&root().join("programs/scenes/hard").join(name))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut out = Vec::new();
    let mut rho_step = 0.0;
    for profile in ["ideal", "gl8", "gl12"] {
        let o = run_checked(name, profile, &caustics_program(&s, profile, extra));
        let r = |k: &str| o.reports[k];
        rho_step = r("rho_step");
        for axis in ["x", "y"] {
            let (lo, hi) = (
                r(&format!("encoded_{axis}_min")),
                r(&format!("encoded_{axis}_max")),
            );
            let (a, b) = (
                r(&format!("residual_{axis}_min")),
                r(&format!("residual_{axis}_max")),
            );
            assert!(
                lo + 1e-9 < a && b < hi - 1e-9,
                "{name}/{profile}: residual {axis} [{a}, {b}] reaches the encoding's ends [{lo}, {hi}]"
            );
        }
        out.push(irradiance(&o));
    }
    let (gl12, gl8, ideal) = (out.pop().unwrap(), out.pop().unwrap(), out.pop().unwrap());
    let (rms8, rms12) = (rms(&gl8, &ideal), rms(&gl12, &ideal));
    println!(
        "{name:<17} gl8 vs ideal: RMS {:6.3} LSB, max {:6.2} LSB | gl12 vs ideal: RMS {:6.3} LSB, max {:6.2} LSB | ideal E in [{:.3}, {:.3}]",
        rms8 / LSB8,
        max_abs(&gl8, &ideal) / LSB8,
        rms12 / LSB8,
        max_abs(&gl12, &ideal) / LSB8,
        ideal.iter().cloned().fold(f64::INFINITY, f64::min),
        ideal.iter().cloned().fold(0.0, f64::max),
    );
    assert!(
        rms12 <= rms8 + NOISE,
        "{name}: RMS error grows from gl8 ({}) to gl12 ({})",
        rms8 / LSB8,
        rms12 / LSB8
    );
    Figures {
        ideal,
        gl8,
        gl12,
        rho_step,
    }
}

/// The stated bound on gl8's mean absolute error against ideal, in E units, for a frame whose
/// ideal mean is `mean_e` and whose Stage 4 displacement code has a step of `q` cells.
///
/// Derivation. A photon deposits P·w on the (up to) 4 cells of its bilinear splat, w the tent
/// weights of its displacement. gl8 rounds the displacement twice at 8 bits: the slope code it is
/// looked up from (each slope component spans its bound, as the displacement spans its range
/// over those slopes, so half a slope code moves it by about half a displacement code) and the
/// Stage 4 displacement code itself (step q, error ≤ q/2; Stage 5 keeps it): ≤ q per axis. The
/// tent weights are 1-Lipschitz per axis and their x-derivatives summed over the 4 cells are 2
/// in magnitude, so the photon's weights move by ≤ 2q + 2q = 4q in L1. Summed over all photons
/// and divided by the N² cells, that is ≤ 4q·mean(P) = 4q·mean(E) (the splat conserves power,
/// so mean P = mean E). The 8-bit codes of
/// the power (c·T table, blend product, Stage 5 scale), of the splat factors and product texture
/// coordinates, and the framebuffer rounding of each pass that adds to a cell (≈ 4 per cell on
/// average, one per photon corner) add ≤ 10 output LSB per unit of mean E.
fn gl8_mean_error_bound(q: f64, mean_e: f64) -> f64 {
    4.0 * q * mean_e + 10.0 * LSB8 * mean_e.max(1.0)
}

fn mean(a: &[f64]) -> f64 {
    a.iter().sum::<f64>() / a.len() as f64
}

fn mean_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
}

/// Asserts the stated gl8 bound (and the same bound for gl12) and prints it.
fn check_gl8_bound(name: &str, f: &Figures) {
    let bound = gl8_mean_error_bound(f.rho_step, mean(&f.ideal));
    let (m8, m12) = (mean_abs(&f.gl8, &f.ideal), mean_abs(&f.gl12, &f.ideal));
    println!(
        "{name:<17} mean |error|: gl8 {:.3} LSB, gl12 {:.3} LSB; stated gl8 bound {:.2} LSB (rho_step {:.3})",
        m8 / LSB8,
        m12 / LSB8,
        bound / LSB8,
        f.rho_step
    );
    assert!(m8 <= bound, "{name}: gl8 mean |error| {m8} > bound {bound}");
    assert!(
        m12 <= bound,
        "{name}: gl12 mean |error| {m12} > bound {bound}"
    );
}

#[test]
fn scenes_with_waves_stay_stable() {
    // Every hard scene with waves; the constant-image, calm and focus scenes have their own tests.
    for name in [
        "grazing.toml",
        "storm.toml",
        "deep.toml",
        "murky.toml",
        "sharp.toml",
        "tiny.toml",
        "odd.toml",
        "large.toml",
        "wide_kernel.toml",
    ] {
        let f = hard_scene(name, &[]);
        check_gl8_bound(name, &f);
    }
}

#[test]
fn sub_lsb_waves_give_flat_light() {
    // Amplitude 2e-7: physically |E − 1| ≲ 1e-5 (the scene's comment), far below one output LSB.
    let f = hard_scene("calm.toml", &[]);
    for (profile, e) in [("ideal", &f.ideal), ("gl8", &f.gl8), ("gl12", &f.gl12)] {
        let worst = e.iter().map(|v| (v - 1.0).abs()).fold(0.0, f64::max);
        println!("calm/{profile}: max |E − 1| = {:.4} LSB", worst / LSB8);
        assert!(
            worst <= LSB8 + 1e-12,
            "calm/{profile}: max |E − 1| = {worst} > 1 LSB ({LSB8})"
        );
    }
}

#[test]
fn constant_images_give_exactly_flat_light() {
    // No waves: every image is constant and minmax measures an empty range.
    let f = hard_scene("flat.toml", &[]);
    let worst = |e: &[f64]| e.iter().map(|v| (v - 1.0).abs()).fold(0.0, f64::max);
    assert!(worst(&f.ideal) < 1e-12, "ideal: {}", worst(&f.ideal));
    assert!(worst(&f.gl8) <= LSB8 + 1e-12, "gl8: {}", worst(&f.gl8));
    assert!(worst(&f.gl12) <= LSB8 + 1e-12, "gl12: {}", worst(&f.gl12));
}

#[test]
fn the_focal_depth_stays_finite_and_is_not_clipped() {
    // In the sharp limit E = 1/(1 − sin kx) → ∞ under the crest; sampled, the peak is finite
    // (the reference's is 7.1 at 48²), inside the output range (nothing saturates), and gl8
    // stays near ideal.
    let f = hard_scene("focus.toml", &[]);
    let peak = f.ideal.iter().cloned().fold(0.0, f64::max);
    assert!(
        (4.0..E_RANGE).contains(&peak),
        "the focus concentrates the light: ideal peak E = {peak}"
    );
    check_gl8_bound("focus.toml", &f);
}

#[test]
fn tables_of_width_2_in_the_program_stay_stable() {
    // The program's own tables and textures at their smallest: a 2-entry c·T(c) table, 2×2
    // normal and 2×2×2 refraction textures, a 3-entry splat table (the smallest odd width with an
    // entry on the centre). The physics is coarse, but nothing may break.
    hard_scene(
        "sharp.toml",
        &[
            ("ctable", 2.0),
            ("lut", 2.0),
            ("lut3", 2.0),
            ("splat_width", 3.0),
        ],
    );
}

// ---- VM-level hard cases: small programs ---------------------------------------------------

fn program(src: &str) -> Program {
    compile(src, Path::new("hard_case.pipe"), &CompileOptions::default())
        .unwrap_or_else(|d| panic!("{d}"))
}

/// Runs a program under the three profiles (with the 1-vs-2-thread and bounds checks) and
/// returns channel R of image `out` per profile.
fn vm_case(case: &str, src: &str) -> [Vec<f64>; 3] {
    let prog = program(src);
    ["ideal", "gl8", "gl12"].map(|p| {
        run_checked(case, p, &prog).images["out"]
            .2
            .iter()
            .map(|px| px[0])
            .collect()
    })
}

#[test]
fn colour_tables_of_width_1_and_2() {
    // Width 1: every index is round(clamp(c)·0) = 0, so the output is the one entry (0.3) for
    // every input. Width 2: index round(c) picks entry 0 (0.2) below ½ and entry 1 (0.9) above.
    // Exact in ideal; in glN the entries are stored at N bits, so the error is at most half an
    // N-bit step of the entry plus half an N-bit step of the framebuffer: 1/(2^N − 1).
    for (width, entries) in [(1usize, vec![0.3]), (2, vec![0.2, 0.9])] {
        let list: Vec<String> = entries.iter().map(|e| e.to_string()).collect();
        let src = format!(
            "table t = table {width} luminance [{}]\nimage ramp = ramp_x 256 1\nimage out = new 256 1 color 0 0 0 1\ntarget out\ncolor_table color_table t\nenable color_table\ndraw ramp\n",
            list.join(", ")
        );
        let [ideal, gl8, gl12] = vm_case(&format!("table width {width}"), &src);
        for (k, v) in ideal.iter().enumerate() {
            let x = k as f64 / 255.0;
            let want = entries[(x * (width - 1) as f64).round() as usize];
            assert!(
                (v - want).abs() < 1e-12,
                "width {width}, x {x}: {v} ≠ {want}"
            );
        }
        for (bits, got) in [(8, &gl8), (12, &gl12)] {
            let bound = 1.0 / ((1u32 << bits) - 1) as f64;
            let err = max_abs(got, &ideal);
            println!("table width {width}: gl{bits} vs ideal max {err:.2e} (bound {bound:.2e})");
            assert!(err <= bound + 1e-12, "width {width}, gl{bits}: {err}");
        }
    }
}

#[test]
fn a_kernel_at_the_size_limit_on_a_constant_image() {
    // A 31×31 box filter (31 = the profiles' max_kernel) of taps 1/961 on a constant image c =
    // 0.6 with REPLICATE border: ideal gives exactly c. In glN the taps are stored in s8.(N+4),
    // and all 961 round the same way, so the output is c·961·round(2^F/961)/2^F (F = N + 4),
    // stored at N bits: error |961·round(2^F/961)/2^F − 1|·c + ½ LSB. That is 0.0615·c (gl8,
    // 9.4 LSB) and 0.0028·c (gl12, 0.43 gl8-LSB): the error shrinks with precision.
    let c = 0.6;
    let src = format!(
        "kernel box = kernel 31 31 rgba {{ 1 / 961, 1 / 961, 1 / 961, 1 / 961 }}\nimage src = new 40 24 color {c} {c} {c} 1\nimage out = new 40 24 color 0 0 0 1\ntarget out\nconvolution_filter convolution_2d box\nconvolution_border replicate_border\nenable convolution_2d\ndraw src\n"
    );
    let [ideal, gl8, gl12] = vm_case("31×31 kernel", &src);
    assert!(ideal.iter().all(|v| (v - c).abs() < 1e-12));
    let mut errs = Vec::new();
    for (n, got) in [(8u32, &gl8), (12, &gl12)] {
        let f = (n + 4) as i32;
        let tap = (2f64.powi(f) / 961.0).round() / 2f64.powi(f);
        let bound = (961.0 * tap - 1.0).abs() * c + 0.5 / ((1u32 << n) - 1) as f64;
        let err = max_abs(got, &ideal);
        println!("31×31 kernel: gl{n} vs ideal max {err:.5} (bound {bound:.5})");
        assert!(err <= bound + 1e-12, "gl{n}: {err} > {bound}");
        errs.push(rms(got, &ideal));
    }
    assert!(
        errs[1] <= errs[0],
        "RMS error grows from gl8 to gl12: {errs:?}"
    );
}

#[test]
fn constant_images_through_every_stage() {
    // A constant image through scale/bias, a colour table, a 3×3 kernel summing to 1, the colour
    // matrix and a histogram/minmax: ideal is exact (0.25 → 0.5·0.25 + 0.25 = 0.375 → table
    // x² ⇒ index round(0.375·255)/255 = 96/255 → (96/255)², kernel and matrix identities);
    // glN within 2 N-bit steps of it (the table entry and the output are rounded once each,
    // each costing ≤ ½ step; the identity kernel taps 1/9 cost ≤ 9·2^-(F+1)·v < ½ step).
    let src = "table sq = table 256 luminance { x * x }\nkernel k = kernel 3 3 rgba { 1 / 9, 1 / 9, 1 / 9, 1 / 9 }\nimage src = new 17 9 color 0.25 0.25 0.25 1\nimage out = new 17 9 color 0 0 0 1\ntarget out\npixel_transfer scale 0.5 0.5 0.5 1 bias 0.25 0.25 0.25 0\ncolor_table color_table sq\nenable color_table\nconvolution_filter convolution_2d k\nconvolution_border replicate_border\nenable convolution_2d\ncolor_matrix [1 0 0 0  0 1 0 0  0 0 1 0  0 0 0 1]\nminmax\nenable minmax\ndraw src\n";
    let [ideal, gl8, gl12] = vm_case("constant image", src);
    let want = (96.0f64 / 255.0).powi(2);
    for v in &ideal {
        assert!((v - want).abs() < 1e-12, "ideal {v} ≠ {want}");
    }
    for (n, got) in [(8u32, &gl8), (12, &gl12)] {
        let step = 1.0 / ((1u32 << n) - 1) as f64;
        let err = max_abs(got, &ideal);
        println!(
            "constant image: gl{n} vs ideal max {err:.2e} ({:.2} steps)",
            err / step
        );
        assert!(err <= 2.0 * step, "gl{n}: {err}");
        let first = got[0];
        assert!(got.iter().all(|v| *v == first), "gl{n}: not constant");
    }
}

#[test]
fn tables_of_width_1_in_the_program_are_clear_errors() {
    // A width-1 c·T(c) table is one constant (every c reads entry 0) and a splat table without a
    // centre entry weighs nothing: the program refuses both at the param's assert, with a place.
    let s = Scene::load(root().join("programs/scenes/hard/sharp.toml")).unwrap();
    for (param, value, says) in [
        ("ctable", 1.0, "ctable must be at least 2"),
        ("splat_width", 1.0, "splat_width must be odd"),
        ("splat_width", 4.0, "splat_width must be odd"),
    ] {
        let err = try_caustics_program(&s, "gl8", &[(param, value)])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(says) && err.contains("caustics.pipe:"),
            "{param} = {value}: {err}"
        );
    }
}
