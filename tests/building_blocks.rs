//! The building blocks of the thesis's chapter 3 — one program each in `programs/` — run in every
//! precision preset and checked against the same mathematics done here, independently, in f64.
//!
//! Conventions.
//! - Every output is decoded with the encoding its `save` declares (physical = scale·stored +
//!   bias), and an error is measured in 8-bit steps of that stored encoding:
//!   err_LSB = |decoded − expected| / (|scale|/255).
//! - `ideal` (f64 everywhere, no rounding) must agree within IDEAL_TOL, or within the stated
//!   interpolation bound where the block approximates a function by a table or texture.
//! - `gl8` (every intermediate 8-bit, clamped; s8.12 coefficients) must agree within a bound
//!   derived from its rounding steps, stated at each test. The other presets round every step at
//!   least as finely as gl8 (glN: N-bit values, s8.(N+4) coefficients; spec: f32 with an 8-bit
//!   framebuffer and texels; f32), so the gl8 bound holds for them too, and is asserted for them
//!   — except for chained colour tables, where a finer value can pick a different entry (see
//!   `chained_tables_compose`, which derives its own bound for them).
//! - Each test also asserts that gl8's error is not zero where rounding must show, and that the
//!   result actually varies, so a program that computes a constant or bypasses the 8-bit
//!   machine's rounding fails.
//!
//! Rounding facts used (docs/pipeline.md): a stored value is rounded to the nearest code, error
//! ≤ ½ LSB; an s8.12 coefficient k is stored as K̃ with |K̃ − k| ≤ 2⁻¹³; a convolution, matrix or
//! blend result is one exact sum rounded once (½ LSB); a LINEAR texture coordinate is rounded to
//! 2⁻⁸ of a texel (≤ 2⁻⁹ texel), its weights are then exact and the filtered value is rounded once.

use std::path::{Path, PathBuf};
use std::process::Command;

use fixedpipe::image::HostImage;
use fixedpipe::lang::{CompileOptions, ParamValue, compile_file, params_of};
use fixedpipe::precision::{PRESETS, Profile};
use fixedpipe::vm::run::{AnyMachine, run_in_memory};

const PROGRAMS: &[&str] = &[
    "derivatives.pipe",
    "normals.pipe",
    "dot_product.pipe",
    "signed_arithmetic.pipe",
    "compose_1d.pipe",
    "pixel_texture_2d.pipe",
];

/// One 8-bit step.
const LSB: f64 = 1.0 / 255.0;
/// `ideal` computes each output in a handful of f64 operations on values of order 1, so its
/// rounding error is of order 1e-15; 1e-12 leaves a factor of 1000.
const IDEAL_TOL: f64 = 1e-12;
/// Half the quantum of gl8's s8.12 coefficients: |K̃ − k| ≤ 2⁻¹³.
const COEF_ERR: f64 = 1.0 / 8192.0;
/// Slack for comparing a measured error with a derived bound (f64 noise in the test itself).
const SLACK: f64 = 1e-9;

fn program_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("programs")
        .join(name)
}

fn run(program: &str, preset: &str) -> AnyMachine {
    let profile = Profile::preset(preset).unwrap();
    let compiled = compile_file(
        &program_path(program),
        &CompileOptions {
            limits: profile.limits,
            ..Default::default()
        },
    )
    .unwrap_or_else(|d| panic!("{program} does not compile:\n{d}"));
    run_in_memory(&profile, &compiled).unwrap_or_else(|e| panic!("{program} under {preset}: {e}"))
}

/// A saved result: the stored image and its declared encoding.
struct Output {
    img: HostImage,
    scale: f64,
    bias: f64,
}

impl Output {
    fn get(m: &AnyMachine, image: &str, file: &str) -> Output {
        let s = m
            .saved()
            .iter()
            .find(|s| s.image == image)
            .unwrap_or_else(|| panic!("`{image}` is not saved"));
        assert_eq!(
            s.path,
            Path::new(file),
            "`{image}` is saved under another name"
        );
        Output {
            img: m.host_image(image).unwrap(),
            scale: s.scale,
            bias: s.bias,
        }
    }
    fn stored(&self, x: u32, y: u32, c: usize) -> f64 {
        self.img.at(x, y)[c]
    }
    fn value(&self, x: u32, y: u32, c: usize) -> f64 {
        self.scale * self.stored(x, y, c) + self.bias
    }
    /// The error against a physical value, in 8-bit steps of the stored encoding.
    fn err(&self, x: u32, y: u32, c: usize, expected: f64) -> f64 {
        (self.value(x, y, c) - expected).abs() / (self.scale.abs() * LSB)
    }
}

/// Largest error and where it was.
#[derive(Default)]
struct MaxErr {
    max: f64,
    at: (u32, u32, usize),
}

impl MaxErr {
    fn add(&mut self, e: f64, x: u32, y: u32, c: usize) {
        assert!(e.is_finite(), "non-finite error at ({x}, {y}) channel {c}");
        if e > self.max {
            self.max = e;
            self.at = (x, y, c);
        }
    }
    /// Asserts the bound: `ideal` within `ideal` (in LSB), every other preset within `rest`.
    fn check(&self, what: &str, preset: &str, ideal: f64, rest: f64) {
        let bound = if preset == "ideal" { ideal } else { rest };
        eprintln!(
            "{what:<28} {preset:<6} max error {:.3e} LSB  (bound {:.3e})",
            self.max, bound
        );
        assert!(
            self.max <= bound + SLACK,
            "{what} under {preset}: error {} LSB at {:?} exceeds the bound {} LSB",
            self.max,
            self.at,
            bound
        );
    }
}

fn params(program: &str) -> Vec<(String, ParamValue)> {
    let path = program_path(program);
    let src = std::fs::read_to_string(&path).unwrap();
    params_of(&src, &path, &CompileOptions::default()).unwrap_or_else(|d| panic!("{program}:\n{d}"))
}

fn param(program: &str, name: &str) -> ParamValue {
    params(program)
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("{program} has no param `{name}`"))
        .1
}

fn num(program: &str, name: &str) -> f64 {
    match param(program, name) {
        ParamValue::Num(v) => v,
        v => panic!("param `{name}` of {program} is {v}, not a number"),
    }
}

/// A list of lists of numbers, e.g. the waves [[A, m, n, phase], …].
fn rows(program: &str, name: &str) -> Vec<Vec<f64>> {
    let ParamValue::List(items) = param(program, name) else {
        panic!("param `{name}` of {program} is not a list")
    };
    items
        .into_iter()
        .map(|it| match it {
            ParamValue::List(v) => v
                .into_iter()
                .map(|x| match x {
                    ParamValue::Num(x) => x,
                    _ => panic!("nested list in `{name}`"),
                })
                .collect(),
            ParamValue::Num(_) => panic!("`{name}` must be a list of lists"),
        })
        .collect()
}

fn assert_varies(what: &str, values: impl Iterator<Item = f64>, at_least: f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    assert!(
        hi - lo >= at_least,
        "{what}: the result spans only [{lo}, {hi}]; expected a range of at least {at_least}"
    );
}

// ------------------------------------------------------------------------------------------------
// Every shipped building block passes `fixedpipe check`.

#[test]
fn every_program_passes_check() {
    for p in PROGRAMS {
        let out = Command::new(env!("CARGO_BIN_EXE_fixedpipe"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg("check")
            .arg(Path::new("programs").join(p))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "fixedpipe check programs/{p} exited with {:?}:\n{}{}",
            out.status.code(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

// ------------------------------------------------------------------------------------------------
// §3.2.2 derivatives and §3.2.3 normals share the height field and the slope pass.

/// The height field the `waves` generator samples: h at cell centres ((i + ½)/N, (j + ½)/N) of
/// the unit domain, h = Σ A sin(2π(m x + n y) + φ) (time 0).
struct Heights {
    n: usize,
    h: Vec<f64>,
    hmax: f64,
    /// Σ |A|·|k|: a bound on |∇h|, hence on both central differences.
    grad_max: f64,
}

impl Heights {
    fn new(waves: &[Vec<f64>], n: usize) -> Heights {
        let tau = 2.0 * std::f64::consts::PI;
        let mut h = vec![0.0; n * n];
        for j in 0..n {
            for i in 0..n {
                let (x, y) = ((i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64);
                h[j * n + i] = waves
                    .iter()
                    .map(|w| w[0] * (tau * (w[1] * x + w[2] * y) + w[3]).sin())
                    .sum();
            }
        }
        let hmax = waves.iter().map(|w| w[0].abs()).sum();
        let grad_max = waves
            .iter()
            .map(|w| w[0].abs() * tau * (w[1] * w[1] + w[2] * w[2]).sqrt())
            .sum();
        Heights {
            n,
            h,
            hmax,
            grad_max,
        }
    }
    /// Periodic central differences (h[x+1] − h[x−1])/(2Δ), Δ = 1/N.
    fn slopes(&self, i: usize, j: usize) -> (f64, f64) {
        let n = self.n;
        let at = |i: usize, j: usize| self.h[(j % n) * n + i % n];
        let half_inv_cell = n as f64 / 2.0;
        (
            (at(i + 1, j) - at(i + n - 1, j)) * half_inv_cell,
            (at(i, j + 1) - at(i, j + n - 1)) * half_inv_cell,
        )
    }
}

/// gl8 error of the slope pass, in steps of the slope encoding s = 0.5 + D/(2·smax).
///
/// The pass stores h as H = 0.5 + h/(4 hmax) (input rounding: ≤ ½ LSB each), then
/// R = round(H₀ + K̃(H₊ − H₋)) and out = round(2R − 2H₀ + 0.5). The centre tap 1 and the matrix
/// entries 2, −2, 0.5 are exact in s8.12, so H₀ cancels exactly and
///   out = 0.5 + 2K̃(H₊ − H₋) + 2ρ₁ + ρ₂,   |ρ₁|, |ρ₂| ≤ ½ LSB,
/// against the exact 0.5 + 2k(h₊ − h₋)/(4 hmax) = 0.5 + D/(2 smax). The error is
///   ≤ 2k·(½ + ½) + 2·|K̃ − k|·|H₊ − H₋| + 2·½ + ½  ≤  2k + 1.5 + 2⁻¹³·255 LSB,
/// with 2k = hmax/(Δ·smax), the gain from height steps to slope steps (|H₊ − H₋| ≤ ½ since
/// H ∈ [¼, ¾]). The other presets round the same steps more finely (spec: only the 8-bit heights
/// and the 8-bit result), so the bound holds for them too.
fn slope_bound_gl8(hmax: f64, n: usize, smax: f64) -> f64 {
    hmax * n as f64 / smax + 1.5 + 255.0 * COEF_ERR
}

#[test]
fn derivatives_are_central_differences() {
    let prog = "derivatives.pipe";
    let n = num(prog, "size") as usize;
    let hf = Heights::new(&rows(prog, "waves"), n);
    let smax = num(prog, "margin") * hf.grad_max;
    let bound = slope_bound_gl8(hf.hmax, n, smax);
    for &preset in PRESETS {
        let m = run(prog, preset);
        let out = Output::get(&m, "slopes", "derivatives.png");
        // The declared encoding is slope = 2·smax·stored − smax.
        assert!(
            (out.scale - 2.0 * smax).abs() < 1e-12 && (out.bias + smax).abs() < 1e-12,
            "encoding {} {}",
            out.scale,
            out.bias
        );
        assert_eq!((out.img.width, out.img.height), (n as u32, n as u32));
        let mut e = MaxErr::default();
        for j in 0..n {
            for i in 0..n {
                let (dx, dy) = hf.slopes(i, j);
                let (x, y) = (i as u32, j as u32);
                e.add(out.err(x, y, 0, dx), x, y, 0);
                e.add(out.err(x, y, 1, dy), x, y, 1);
                e.add(out.err(x, y, 2, 0.0), x, y, 2);
            }
        }
        e.check("derivatives (Dx, Dy)", preset, IDEAL_TOL / LSB, bound);
        if preset == "gl8" {
            // 8-bit heights amplified by the gain 2k cannot give exact slopes.
            assert!(
                e.max > 0.5,
                "gl8 slopes are suspiciously exact ({} LSB)",
                e.max
            );
        }
        assert_varies(
            "Dx",
            (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, 0)),
            smax,
        );
        assert_varies(
            "Dy",
            (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, 1)),
            smax,
        );
    }
}

/// n = (−a, −b, 1)/√(1 + a² + b²) for slopes (a, b).
fn unit_normal(a: f64, b: f64) -> [f64; 3] {
    let r = (1.0 + a * a + b * b).sqrt();
    [-a / r, -b / r, 1.0 / r]
}

#[test]
fn normals_are_normalised_slopes() {
    let prog = "normals.pipe";
    let n = num(prog, "size") as usize;
    let lut = num(prog, "lut");
    let hf = Heights::new(&rows(prog, "waves"), n);
    let smax = num(prog, "margin") * hf.grad_max;
    // The program's slopes (exact in ideal) must fall between the outer texel centres.
    assert!(hf.grad_max <= smax * (1.0 - 1.0 / lut));

    // Interpolation bound. The texture holds g(s, t) = n_e((2s − 1)smax, (2t − 1)smax),
    // n_e = 0.5 + n/2, at texel centres 1/lut apart; bilinear interpolation is off by at most
    // (1/lut)²/8·(‖g_ss‖ + ‖g_tt‖) with g_ss = 2smax²·n_aa. For n = (−a, −b, 1)/r,
    // r = √(1 + a² + b²): |∂²(a/r)/∂a²| = 3|a|(1 + b²)/r⁵ ≤ 3, |∂²(a/r)/∂b²| = |a||3b² − r²|/r⁵ ≤ 2,
    // |∂²(1/r)/∂a²| = |3a² − r²|/r⁵ ≤ 2; so ‖n_aa‖ + ‖n_bb‖ ≤ 5 for every component and
    //   I = 5·smax²/(4·lut²).
    let interp = 5.0 * smax * smax / (4.0 * lut * lut);
    // Lipschitz constant of g (and of its bilinear interpolant, clamped or not) in s and t
    // together: smax·(‖n_a‖ + ‖n_b‖) with |∂(a/r)/∂a| = (1 + b²)/r³ ≤ 1, |∂(a/r)/∂b| = |ab|/r³ ≤ ½,
    // |∂(1/r)/∂a| = |a|/r³ ≤ ½: at most 1.5·smax per unit of s.
    let lip = 1.5 * smax;
    // gl8 lookup alone (from the stored slopes): the coordinate rounded to 2⁻⁹ texel per axis,
    // the texels rounded (½ LSB, kept by the convex weights), the result rounded (½ LSB).
    let lookup_gl8 = lip * 255.0 / (512.0 * lut) + 1.0 + interp / LSB;
    // gl8 end to end: the slope error (slope_bound_gl8 steps of s) through the Lipschitz constant.
    let e2e_gl8 = lip * slope_bound_gl8(hf.hmax, n, smax) + lookup_gl8;

    for &preset in PRESETS {
        let m = run(prog, preset);
        let out = Output::get(&m, "normals", "normals.png");
        assert!((out.scale - 2.0).abs() < 1e-15 && (out.bias + 1.0).abs() < 1e-15);
        let slopes = m.host_image("slopes").unwrap();
        let (lo, hi) = (0.5 / lut, 1.0 - 0.5 / lut);
        let mut e2e = MaxErr::default();
        let mut lookup = MaxErr::default();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as u32, j as u32);
                let (dx, dy) = hf.slopes(i, j);
                let exact = unit_normal(dx, dy);
                // The same lookup from the slopes this run stored (clamped to the texel centres,
                // as CLAMP_TO_EDGE holds the edge texel beyond them).
                let s = slopes.at(x, y);
                let dec = |v: f64| (2.0 * v.clamp(lo, hi) - 1.0) * smax;
                let from_stored = unit_normal(dec(s[0]), dec(s[1]));
                for c in 0..3 {
                    e2e.add(out.err(x, y, c, exact[c]), x, y, c);
                    lookup.add(out.err(x, y, c, from_stored[c]), x, y, c);
                }
            }
        }
        e2e.check("normals (end to end)", preset, interp / LSB, e2e_gl8);
        lookup.check("normals (lookup only)", preset, interp / LSB, lookup_gl8);
        if preset == "gl8" {
            assert!(
                e2e.max > 0.5,
                "gl8 normals are suspiciously exact ({} LSB)",
                e2e.max
            );
        }
        if preset == "ideal" {
            // The lookup must really interpolate: it is not exact, yet within its bound.
            assert!(e2e.max > 0.0);
        }
        assert_varies(
            "nx",
            (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, 0)),
            0.5,
        );
        assert_varies(
            "nz",
            (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, 2)),
            0.05,
        );
    }
}

// ------------------------------------------------------------------------------------------------
// §3.2.4 dot products

#[test]
fn dot_products_by_the_colour_matrix() {
    let prog = "dot_product.pipe";
    let n = num(prog, "size") as usize;
    let tilt = num(prog, "tilt");
    let deg = std::f64::consts::PI / 180.0;
    let lights: Vec<[f64; 3]> = rows(prog, "lights")
        .iter()
        .map(|l| {
            let (e, a) = (l[0] * deg, l[1] * deg);
            [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()]
        })
        .collect();
    assert_eq!(lights.len(), 3);
    // Reference: L̂ₖ·N for the normals the run stored (decoded n = 2·stored − 1), clamped to
    // [−1, 1] as the encoded result 0.5 + c/2 is clamped to [0, 1].
    // gl8: the row Σ lᵢ·n_eᵢ + (0.5 − Σlᵢ/2)·A is one exact sum of four products with
    // coefficients off by ≤ 2⁻¹³ each (inputs ≤ 1), rounded once:
    //   ≤ ½ + 4·2⁻¹³·255 ≈ 0.625 LSB.
    let bound_gl8 = 0.5 + 4.0 * COEF_ERR * 255.0;
    for &preset in PRESETS {
        let m = run(prog, preset);
        let out = Output::get(&m, "shading", "dot_product.png");
        assert!((out.scale - 2.0).abs() < 1e-15 && (out.bias + 1.0).abs() < 1e-15);
        let normals = m.host_image("normals").unwrap();
        let mut e = MaxErr::default();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as u32, j as u32);
                let p = normals.at(x, y);
                let nv = [2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0, 2.0 * p[2] - 1.0];
                if preset == "ideal" {
                    // The input is the cap's texel (i, j): NEAREST at coordinate i/(N−1) of an
                    // N-texel texture picks texel i; and it is a unit vector.
                    let (u, v) = ((i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64);
                    let (a, b) = (tilt * (2.0 * u - 1.0), tilt * (2.0 * v - 1.0));
                    let want = [a, b, (1.0 - a * a - b * b).sqrt()];
                    for c in 0..3 {
                        assert!(
                            (nv[c] - want[c]).abs() < IDEAL_TOL,
                            "input normal at ({i}, {j})"
                        );
                    }
                }
                for (c, l) in lights.iter().enumerate() {
                    let dot = (l[0] * nv[0] + l[1] * nv[1] + l[2] * nv[2]).clamp(-1.0, 1.0);
                    e.add(out.err(x, y, c, dot), x, y, c);
                }
            }
        }
        e.check("dot products L.N", preset, IDEAL_TOL / LSB, bound_gl8);
        if preset == "gl8" {
            assert!(
                e.max > 0.25,
                "gl8 dot products are suspiciously exact ({} LSB)",
                e.max
            );
        }
        for c in 0..3 {
            assert_varies(
                "L.N",
                (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, c)),
                0.3,
            );
        }
    }
}

// ------------------------------------------------------------------------------------------------
// §3.2.5 signed arithmetic on values encoded 0.5 + v/2

#[test]
fn signed_sums_and_products() {
    let prog = "signed_arithmetic.pipe";
    let n = num(prog, "size") as usize;
    // Reference: a = 2x − 1, b = 2y − 1 with x = i/(N−1), y = j/(N−1) (the ramps), exactly.
    // gl8 (input a' = x, b' = y stored with ε ≤ ½ LSB each):
    //   sum, difference: round((a' ± b')/2 [+ ½]) — coefficients ±½, ½ exact —
    //     ≤ ½(½ + ½) + ½ = 1 LSB;
    //   product: P = round(a'·b') by the blend (½ LSB), then round(2P − a' − b' + 1): with
    //     A = a' + εa, B = b' + εb, 2AB − A − B − (2a'b' − a' − b') = εa(2b' − 1) + εb(2a' − 1) + 2εaεb,
    //     so ≤ 2·½ + (½ + ½) + 2·(½·½)/255 + ½ ≈ 2.502 LSB.
    let sum_gl8 = 1.0;
    let prod_gl8 = 2.5 + 0.5 / 255.0;
    for &preset in PRESETS {
        let m = run(prog, preset);
        let sum = Output::get(&m, "sum", "sum.png");
        let prod = Output::get(&m, "product", "product.png");
        assert!((sum.scale - 4.0).abs() < 1e-15 && (sum.bias + 2.0).abs() < 1e-15);
        assert!((prod.scale - 2.0).abs() < 1e-15 && (prod.bias + 1.0).abs() < 1e-15);
        let (mut es, mut ep) = (MaxErr::default(), MaxErr::default());
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as u32, j as u32);
                let a = 2.0 * i as f64 / (n - 1) as f64 - 1.0;
                let b = 2.0 * j as f64 / (n - 1) as f64 - 1.0;
                es.add(sum.err(x, y, 0, a + b), x, y, 0);
                es.add(sum.err(x, y, 1, a - b), x, y, 1);
                es.add(sum.err(x, y, 2, 0.0), x, y, 2);
                for c in 0..3 {
                    ep.add(prod.err(x, y, c, a * b), x, y, c);
                }
            }
        }
        es.check("a + b, a - b (matrix)", preset, IDEAL_TOL / LSB, sum_gl8);
        ep.check("a * b (blend + matrix)", preset, IDEAL_TOL / LSB, prod_gl8);
        if preset == "gl8" {
            assert!(
                es.max > 0.25 && ep.max > 0.5,
                "gl8 arithmetic is suspiciously exact ({} / {} LSB)",
                es.max,
                ep.max
            );
        }
        assert_varies(
            "a+b",
            (0..n * n).map(|k| sum.value((k % n) as u32, (k / n) as u32, 0)),
            3.9,
        );
        assert_varies(
            "a*b",
            (0..n * n).map(|k| prod.value((k % n) as u32, (k / n) as u32, 0)),
            1.9,
        );
    }
}

// ------------------------------------------------------------------------------------------------
// §3.2.6 compositions of 1D functions by chained colour tables

#[test]
fn chained_tables_compose() {
    let prog = "compose_1d.pipe";
    type F = fn(f64) -> f64;
    // The three table functions, their Lipschitz constants on [0,1], and their widths.
    let fs: [(F, f64, f64); 3] = [
        (|x| x * x, 2.0, num(prog, "wf")),
        (
            |y| (std::f64::consts::PI * y / 2.0).sin(),
            std::f64::consts::PI / 2.0,
            num(prog, "wg"),
        ),
        (|z| 3.0 * z * z - 2.0 * z * z * z, 1.5, num(prog, "wh")),
    ];
    // GL's table lookup: entry k holds t(k/(W − 1)); v picks k = round(clamp(v)·(W − 1)).
    // `tie` records how close any index argument came to a rounding tie.
    let lookup = |t: F, w: f64, v: f64, tie: &mut f64| -> f64 {
        let a = v.clamp(0.0, 1.0) * (w - 1.0);
        *tie = tie.min(((a - a.floor()) - 0.5).abs());
        t((a + 0.5).floor() / (w - 1.0))
    };
    let width = 256u32;
    let xs: Vec<f64> = (0..width).map(|i| i as f64 / (width - 1) as f64).collect();
    let mut tie = f64::INFINITY;
    let discrete: Vec<f64> = xs
        .iter()
        .map(|&x| fs.iter().fold(x, |v, &(t, _, w)| lookup(t, w, v, &mut tie)))
        .collect();
    let continuous: Vec<f64> = xs
        .iter()
        .map(|&x| fs.iter().fold(x, |v, &(t, _, _)| t(v)))
        .collect();
    // No index argument is within 1e-9 of a tie, so f64 noise (~1e-16) cannot change an index and
    // the ideal run must reproduce `discrete` to IDEAL_TOL.
    assert!(
        tie > 1e-9,
        "an index lands {tie} from a rounding tie: pick other functions or widths"
    );

    // Table width bounds the accuracy: a lookup is off by at most L/(2(W − 1)) from its function,
    // and each later function passes an earlier error on multiplied by its Lipschitz constant:
    //   |H∘G∘F − h∘g∘f| ≤ Lh·(Lg·δf + δg) + δh,  δ = L/(2(W − 1)),
    // with δf = 0 here because the input x = i/255 lies on the grid of a 256-entry table.
    let delta = |&(_, l, w): &(F, f64, f64)| l / (2.0 * (w - 1.0));
    let df = if fs[0].2 == 256.0 { 0.0 } else { delta(&fs[0]) };
    let width_bound = fs[2].1 * (fs[1].1 * df + delta(&fs[1])) + delta(&fs[2]);

    // gl8: the widths satisfy 255/(W − 1) odd (checked here), so an 8-bit-rounded value selects
    // exactly the entry its exact value selects (round(255v) cannot cross the tie at an odd
    // multiple of ½, and at a tie both round up); the entries differ from the exact ones by ≤ ½ LSB
    // and the table and transfer formats are both 8-bit, so only the last entry's rounding remains:
    //   ≤ ½ LSB.
    // Other presets store finer entries but their index can flip by one near a tie, which costs
    // at most one table step L/(W − 1); with r = ½ LSB for each rounding (entries, final store):
    //   ≤ Lh·(Lg·r + Lg/(Wg − 1) + r) + Lh/(Wh − 1) + 2r.
    for &(_, _, w) in &fs {
        let d = 255.0 / (w - 1.0);
        assert!(
            d.fract() == 0.0 && d % 2.0 == 1.0,
            "table width {w}: 255/(W − 1) must be an odd integer"
        );
    }
    let r = 0.5 * LSB;
    let (lg, wg, lh, wh) = (fs[1].1, fs[1].2, fs[2].1, fs[2].2);
    let other_bound = (lh * (lg * r + lg / (wg - 1.0) + r) + lh / (wh - 1.0) + 2.0 * r) / LSB;

    for &preset in PRESETS {
        let m = run(prog, preset);
        let out = Output::get(&m, "out", "compose_1d.png");
        assert_eq!((out.img.width, out.img.height), (width, 1));
        assert!((out.scale - 1.0).abs() < 1e-15 && out.bias.abs() < 1e-15);
        let mut e = MaxErr::default();
        let mut ec = MaxErr::default();
        for i in 0..width {
            for c in 0..3 {
                e.add(out.err(i, 0, c, discrete[i as usize]), i, 0, c);
                ec.add(out.err(i, 0, c, continuous[i as usize]), i, 0, c);
            }
        }
        let bound = if preset == "gl8" { 0.5 } else { other_bound };
        e.check(
            "tables vs table composition",
            preset,
            IDEAL_TOL / LSB,
            bound,
        );
        if preset == "ideal" {
            ec.check("tables vs h(g(f(x)))", preset, width_bound / LSB, 0.0);
            // The widths are visible: the composition is not the continuous one.
            assert!(
                ec.max > 1.0,
                "the table widths should show ({} LSB)",
                ec.max
            );
            let distinct = {
                let mut v: Vec<u64> = (0..width).map(|i| out.stored(i, 0, 0).to_bits()).collect();
                v.sort();
                v.dedup();
                v.len()
            };
            assert!(
                distinct <= wh as usize,
                "at most {wh} distinct outputs, got {distinct}"
            );
        }
        if preset == "gl8" {
            assert!(
                e.max > 0.1,
                "gl8 table entries are suspiciously exact ({} LSB)",
                e.max
            );
        }
        assert_varies("h(g(f(x)))", (0..width).map(|i| out.value(i, 0, 0)), 0.99);
    }
}

// ------------------------------------------------------------------------------------------------
// §3.1.5 a function of two variables by SGIX pixel texture

#[test]
fn pixel_texture_evaluates_a_2d_function() {
    let prog = "pixel_texture_2d.pipe";
    let n = num(prog, "size") as usize;
    let t = num(prog, "tex");
    let pi = std::f64::consts::PI;
    let f = |x: f64, y: f64| 0.5 + 0.5 * (pi * x).sin() * (pi * y).cos();
    // ideal: the lookup is the bilinear interpolant of f on a grid of spacing 1/(T − 1), off by
    // at most (‖f_xx‖ + ‖f_yy‖)/(8(T − 1)²) = (π²/2 + π²/2)/(8(T − 1)²).
    let interp = pi * pi / (8.0 * (t - 1.0) * (t - 1.0));
    // gl8. Per coordinate s = x·(T − 1)/T + 1/(2T): the ramp's rounding ½ LSB (times (T−1)/T),
    // the scale and bias coefficients 2⁻¹³ each, the scale/bias result ½ LSB, and the texture
    // coordinate rounded to 2⁻⁹ texel = 2⁻⁹/T:
    //   e_s ≤ ½·LSB·(T − 1)/T + 2·2⁻¹³ + ½·LSB + 2⁻⁹/T.
    // A coordinate error moves the interpolant by at most (‖g_s‖ + ‖g_t‖)·e_s, with
    // g(s, t) = f(x(s), y(t)) and ‖f_x‖ = ‖f_y‖ = π/2, dx/ds = T/(T − 1). Then the texels (½ LSB,
    // kept by the convex weights) and the result (½ LSB) are rounded:
    //   ≤ π·T/(T − 1)·e_s + I + 1 LSB.
    let e_s = 0.5 * LSB * (t - 1.0) / t + 2.0 * COEF_ERR + 0.5 * LSB + 1.0 / (512.0 * t);
    let bound_gl8 = (pi * t / (t - 1.0) * e_s + interp) / LSB + 1.0;
    for &preset in PRESETS {
        let m = run(prog, preset);
        let out = Output::get(&m, "result", "pixel_texture_2d.png");
        assert!((out.scale - 1.0).abs() < 1e-15 && out.bias.abs() < 1e-15);
        let mut e = MaxErr::default();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as u32, j as u32);
                let want = f(i as f64 / (n - 1) as f64, j as f64 / (n - 1) as f64);
                for c in 0..3 {
                    e.add(out.err(x, y, c, want), x, y, c);
                }
            }
        }
        e.check("f(x,y) by pixel texture", preset, interp / LSB, bound_gl8);
        if preset == "ideal" {
            // It interpolates (not exact) but stays within the bound.
            assert!(e.max > 0.0);
        }
        if preset == "gl8" {
            assert!(
                e.max > 0.5,
                "gl8 lookup is suspiciously exact ({} LSB)",
                e.max
            );
        }
        assert_varies(
            "f(x,y)",
            (0..n * n).map(|k| out.value((k % n) as u32, (k / n) as u32, 0)),
            0.9,
        );
    }
}
