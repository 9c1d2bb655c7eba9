//! Property tests of `programs/caustics.pipe` over random physically valid scenes
//! (docs/stability.md, "Random scenes"), built on `fixedpipe::testing` — the same strategies a
//! user gets with the `testing` feature.
//! (Plain `cargo test` enables the feature through fixedpipe's dev-dependency on itself.)
//!
//! Scenes come from `SceneRanges::default()` (24²–40², up to 4 waves, slopes ≤ 0.3, depth
//! 0.1–1, sun 30°–90°, Fresnel on or off, κ ≤ 2, β ≤ 0.02) unless a property says otherwise.
//! Print the figures with `cargo test --release --no-default-features --test scene_properties
//! -- --nocapture`.

use fixedpipe::lang::CompileOptions;
use fixedpipe::lang::compile_for_scene;
use fixedpipe::precision::Profile;
use fixedpipe::testing::{ProgramRanges, SceneRanges, program as random_program, run_scene, scene};
use fixedpipe::vm::expr::Expr;
use fixedpipe::vm::instr::{Instr, Program};
use fixedpipe::vm::run::AnyMachine;
use fixedpipe::vm::run::run_in_memory;
use proptest::prelude::*;
use std::path::PathBuf;

fn program() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("programs/caustics.pipe")
}

/// The output encoding: stored = E / e, e the range the run reports (`e_range`); at the
/// program's default first range a gl8 step is 63.75/255 in E.
const E_RANGE: f64 = 63.75;
const LSB8: f64 = E_RANGE / 255.0;

fn irradiance(m: &AnyMachine) -> Vec<f64> {
    let e_range = m
        .reports()
        .iter()
        .rev()
        .find(|(n, _)| n == "e_range")
        .unwrap()
        .1;
    m.host_image("caustics")
        .unwrap()
        .data
        .iter()
        .map(|px| px[0] * e_range)
        .collect()
}

fn report(m: &AnyMachine, name: &str) -> f64 {
    m.reports().iter().find(|(n, _)| n == name).unwrap().1
}

/// Every image the machine holds, intermediates included: finite and in [0, 1].
fn all_finite_and_bounded(m: &AnyMachine) -> Result<(), TestCaseError> {
    for name in m.image_names() {
        let img = m.host_image(&name).unwrap();
        for v in img.data.iter().flatten() {
            prop_assert!(
                v.is_finite() && (0.0..=1.0).contains(v),
                "image `{}` holds {}",
                name,
                v
            );
        }
    }
    for (name, v) in m.reports() {
        prop_assert!(v.is_finite(), "report {} = {}", name, v);
    }
    Ok(())
}

/// The stated bound on gl8's mean absolute error against ideal (in E units), the same as in
/// tests/hard_cases.rs (`gl8_mean_error_bound`, derived there): the slope code and the Stage 4
/// displacement code of step q cells (`rho_step`) move each photon's displacement by ≤ q per
/// axis and its bilinear weights by ≤ 4q in total (L1 over its 4 cells), so the mean over the
/// frame is ≤ 4q·mean(E); the 8-bit power, splat-factor and framebuffer roundings add
/// ≤ 10 LSB·max(1, mean E).
fn gl8_mean_error_bound(q: f64, mean_e: f64) -> f64 {
    4.0 * q * mean_e + 10.0 * LSB8 * mean_e.max(1.0)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10, failure_persistence: None, ..ProptestConfig::default() })]

    /// gl8 and ideal: no NaN or infinity in any image, every value in [0, 1], the output E in
    /// [0, e_range], and gl8's error against ideal within the stated bound.
    #[test]
    fn random_scenes_stay_finite_bounded_and_close_to_ideal(s in scene(SceneRanges::default())) {
        let ideal = run_scene(&program(), &s, "ideal", &[]).map_err(TestCaseError::fail)?;
        let gl8 = run_scene(&program(), &s, "gl8", &[]).map_err(TestCaseError::fail)?;
        all_finite_and_bounded(&ideal)?;
        all_finite_and_bounded(&gl8)?;
        let (a, b) = (irradiance(&gl8), irradiance(&ideal));
        prop_assert!(a.iter().chain(&b).all(|e| e.is_finite() && *e >= 0.0));
        let mean_e = b.iter().sum::<f64>() / b.len() as f64;
        let mae = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64;
        let bound = gl8_mean_error_bound(report(&ideal, "rho_step"), mean_e);
        println!(
            "N {:>2}, {} waves, slope ≤ {:.3}, d {:.2}, e {:4.1}°: gl8 mean |error| {:.2} LSB (bound {:.2})",
            s.grid.size, s.water.waves.len(), s.max_slope() + 0.0, s.water.depth, s.light.elevation,
            mae / LSB8, bound / LSB8
        );
        prop_assert!(mae <= bound, "gl8 mean |error| {} > bound {}", mae, bound);
    }

    /// Energy conservation in ideal: with Fresnel off and κ = 0 on the periodic domain, the
    /// mean of E is 1. The entering power per unit horizontal area is L0·(sin e − ℓx·hx − ℓy·hy),
    /// whose mean over the periodic domain is L0 sin e = E_flat (central-difference slopes sum
    /// to exactly 0 on a periodic grid); the splat kernel and the diffusion Gaussian are
    /// normalised, and the wrapped draws lose nothing. What is left is the LINEAR interpolation
    /// of the Stage 1 and Stage 4 textures (257² and 33³ texels over ±smax): the area factor
    /// √(1+|∇h|²) is convex, so interpolation overestimates it by at most Δ²/8·max f'' with
    /// Δ = 2·smax/32 ≤ 0.019, i.e. ≤ 5e-5; the tolerance is 1e-3. The float framebuffer's range is
    /// a bound on the peak, so nothing clips (slopes ≤ 0.3 and sun ≥ 30° keep every facet lit).
    #[test]
    fn energy_is_conserved_in_ideal(s in scene(SceneRanges {
        fresnel: Some(false),
        extinction: 0.0..=0.0,
        ..SceneRanges::default()
    })) {
        let m = run_scene(&program(), &s, "ideal", &[]).map_err(TestCaseError::fail)?;
        all_finite_and_bounded(&m)?;
        let e = irradiance(&m);
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        println!(
            "N {:>2}, {} waves, slope ≤ {:.3}, d {:.2}, e {:4.1}°, β {:.4}: mean E − 1 = {:+.2e}",
            s.grid.size, s.water.waves.len(), s.max_slope() + 0.0, s.water.depth, s.light.elevation,
            s.effects.diffusion, mean - 1.0
        );
        prop_assert!((mean - 1.0).abs() <= 1e-3, "mean E = {}", mean);
    }

    /// The program in ideal against the f64 photon-tracing reference (8² photons per cell) on
    /// scenes a user might write, within the default ranges (24²–40², up to 4 waves of at least
    /// 6 cells a wavelength, slopes ≤ 0.3, sun 30°–90°, any Fresnel, extinction and diffusion):
    /// nothing saturates, the same light arrives (mean E within 0.5 %), and where the reference
    /// has caustics to correlate (standard deviation of E above 0.02) Pearson r ≥ 0.985.
    /// Measured over 60 scenes (`PROPTEST_CASES=60`, 46 with caustics): minimum 0.9902, 10th
    /// percentile 0.9959, median 0.9987, mean E within 0.03 %; the goal is r ≥ 0.99, and the
    /// bound leaves room for the draws a run has not seen. Waves of under 6 cells were drawn
    /// before and gave r down to 0.55 (a wave of 3.8 cells: the 5-tap stencil returns 0.82 of
    /// its slope); the ranges exclude them now.
    #[test]
    fn random_scenes_agree_with_the_reference(s in scene(SceneRanges::default())) {
        let m = run_scene(&program(), &s, "ideal", &[]).map_err(TestCaseError::fail)?;
        prop_assert_eq!(report(&m, "saturated"), 0.0);
        let e = irradiance(&m);
        let r = fixedpipe::reference::reference(&s, 8).map_err(|x| TestCaseError::fail(x.to_string()))?;
        let n = e.len() as f64;
        let (me, mr) = (e.iter().sum::<f64>() / n, r.mean());
        let sd = (r.data.iter().map(|v| (v - mr).powi(2)).sum::<f64>() / n).sqrt();
        let f = fixedpipe::reference::Field { n: s.grid.size, data: e };
        let rho = if sd > 0.02 { f.pearson(&r) } else { 1.0 };
        println!(
            "N {:>2}, {} waves, slope ≤ {:.3}, d {:.2}, e {:4.1}°, κ {:.2}, β {:.4}: mean {:.4} / {:.4}, sd {:.3}, r {:.4}",
            s.grid.size, s.water.waves.len(), s.max_slope() + 0.0, s.water.depth, s.light.elevation,
            s.effects.extinction, s.effects.diffusion, me, mr, sd, rho
        );
        prop_assert!((me / mr - 1.0).abs() <= 5e-3, "mean E {} vs reference {}", me, mr);
        prop_assert!(rho >= 0.985, "Pearson(ideal program, reference) = {}", rho);
    }

    /// Random whole programs (random images, state and clipped draws) under gl8, gl12 and
    /// ideal: every image finite and in [0, 1], and the same bits on 1 and 2 threads.
    #[test]
    fn random_programs_are_finite_and_thread_independent(prog in random_program(ProgramRanges::default())) {
        for name in ["gl8", "gl12", "ideal"] {
            let p = Profile::parse(name).unwrap();
            let run = |threads: usize| {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
                    .install(|| run_in_memory(&p, &prog))
            };
            let (one, two) = (run(1).map_err(|e| TestCaseError::fail(e.to_string()))?, run(2).map_err(|e| TestCaseError::fail(e.to_string()))?);
            all_finite_and_bounded(&one)?;
            for img in one.image_names() {
                let (a, b) = (one.host_image(&img).unwrap(), two.host_image(&img).unwrap());
                prop_assert!(a.data.iter().flatten().zip(b.data.iter().flatten()).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{}: image `{}` differs between 1 and 2 threads", name, img);
            }
        }
    }

}

proptest! {
    // Compile-only (no run): cheap, so more cases.
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// The displacement encoding of programs/caustics.pipe (`encoded_x_min` … `encoded_y_max`,
    /// reported by the program as constants) covers every displacement the Stage 4 texture can be
    /// asked for: each axis of the residual ρ of the refraction by vector Snell's law (including
    /// back-facing facets, which the texture also holds), sampled densely over the slopes that
    /// can occur — |∇h| ≤ Σ|A||k| with |h_x| ≤ Σ|A||k_x| and |h_y| ≤ Σ|A||k_y| (121 radii × 720
    /// directions of the disc, clamped to the box) — at both extreme heights. Steep and grazing
    /// scenes on small grids (the range in cells scales with N; small N keeps the window
    /// compilable).
    #[test]
    fn the_displacement_encoding_covers_every_slope_that_can_occur(s in scene(SceneRanges {
        size: 8..=24,
        max_slope: 1.6,
        depth: 0.05..=1.0,
        elevation: 8.0..=90.0,
        extinction: 0.0..=0.0,
        diffusion: 0.0..=0.0,
        ..SceneRanges::default()
    })) {
        let prog = compile_caustics(&s).map_err(TestCaseError::fail)?;
        let constant = |key: &str| prog.instrs.iter().find_map(|li| match &li.instr {
            Instr::Report { name, value: Expr::Lit(v) } if name == key => Some(*v),
            _ => None,
        }).unwrap_or_else(|| panic!("the program reports {key} as a constant"));
        let enc = [
            [constant("encoded_x_min"), constant("encoded_x_max")],
            [constant("encoded_y_min"), constant("encoded_y_max")],
        ];
        let dense = dense_displacement_range(&s);
        println!(
            "N {:>2}, slope ≤ {:.3}, d {:.2}, e {:4.1}°: dense ρx [{:.3}, {:.3}], ρy [{:.3}, {:.3}]; encoded [{:.3}, {:.3}], [{:.3}, {:.3}]",
            s.grid.size, s.max_slope() + 0.0, s.water.depth, s.light.elevation,
            dense[0][0], dense[0][1], dense[1][0], dense[1][1], enc[0][0], enc[0][1], enc[1][0], enc[1][1]
        );
        for axis in 0..2 {
            prop_assert!(enc[axis][0] < dense[axis][0] && dense[axis][1] < enc[axis][1],
                "axis {}: dense range {:?} not inside the encoding {:?}", axis, dense[axis], enc[axis]);
        }
    }
}

fn compile_caustics(s: &fixedpipe::scene::Scene) -> Result<Program, String> {
    compile_for_scene(&program(), s, CompileOptions::default().limits, &[])
        .map_err(|d| d.to_string())
}

/// [[min ρx, max ρx], [min ρy, max ρy]] in cells over the slopes that can occur (|∇h| ≤ smax,
/// |h_x| ≤ Σ|A||k_x|, |h_y| ≤ Σ|A||k_y|) and h = ±hmax, ρ = (d + h)·t_h/(−t_z)/Δ − round(shift),
/// with t̂ = ηℓ + (ηc − √(1 − η²(1 − c²)))·n̂ (vector Snell's law) for every normal, lit or not.
fn dense_displacement_range(s: &fixedpipe::scene::Scene) -> [[f64; 2]; 2] {
    let l = s.light_dir();
    let eta = 1.0 / s.water.ior;
    let cell = s.cell();
    let hmax: f64 = s
        .water
        .waves
        .iter()
        .map(|w| w.amplitude.abs())
        .sum::<f64>()
        .max(1e-9);
    let smax: f64 = s
        .water
        .waves
        .iter()
        .map(|w| w.amplitude.abs() * w.k_norm(s.grid.extent))
        .sum::<f64>()
        .max(1e-6);
    let tau_l = std::f64::consts::TAU / s.grid.extent;
    // Σ|A|·|k_x| and Σ|A|·|k_y|: the component bounds.
    let bound = |k: fn(&fixedpipe::scene::Wave) -> i32| -> f64 {
        s.water
            .waves
            .iter()
            .map(|w| w.amplitude.abs() * tau_l * (k(w) as f64).abs())
            .sum()
    };
    let (sxb, syb) = (bound(|w| w.m), bound(|w| w.n));
    let dir = |hx: f64, hy: f64| {
        let r = (1.0 + hx * hx + hy * hy).sqrt();
        let n = [-hx / r, -hy / r, 1.0 / r];
        let c = -(l[0] * n[0] + l[1] * n[1] + l[2] * n[2]);
        let b = eta * c - (1.0 - eta * eta * (1.0 - c * c)).sqrt();
        [
            eta * l[0] + b * n[0],
            eta * l[1] + b * n[1],
            eta * l[2] + b * n[2],
        ]
    };
    let t0 = dir(0.0, 0.0);
    let d = s.water.depth;
    let shift = [
        (d * t0[0] / -t0[2] / cell).round(),
        (d * t0[1] / -t0[2] / cell).round(),
    ];
    let mut range = [[f64::INFINITY, f64::NEG_INFINITY]; 2];
    for i in 0..=120 {
        let g = smax * (i as f64 / 120.0).sqrt();
        for j in 0..720 {
            let th = std::f64::consts::TAU * j as f64 / 720.0;
            let t = dir(
                (g * th.cos()).clamp(-sxb, sxb),
                (g * th.sin()).clamp(-syb, syb),
            );
            for h in [-hmax, hmax] {
                let k = (d + h) / -t[2] / cell;
                for axis in 0..2 {
                    let rho = k * t[axis] - shift[axis];
                    range[axis][0] = range[axis][0].min(rho);
                    range[axis][1] = range[axis][1].max(rho);
                }
            }
        }
    }
    range
}
