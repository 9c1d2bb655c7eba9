//! Physics checks of the f64 photon-tracing reference (`fixedpipe::reference`, whose module
//! documentation states the model) and the shipped scenes.

use fixedpipe::reference::{
    Field, focal_depth, paraxial_sine, paraxial_sine_bottom, physics, reference, reference_for_ior,
    reference_rgb, trace_photon,
};
use fixedpipe::scene::{Scene, SceneError, Wave};
use std::path::PathBuf;

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("programs/scenes")
}

fn load(name: &str) -> Scene {
    Scene::load(scenes_dir().join(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn wave(amplitude: f64, m: i32, n: i32, phase: f64) -> Wave {
    Wave {
        amplitude,
        m,
        n,
        phase,
    }
}

/// A gentle three-wave scene, below focus at `depth_fraction` of the focal bound.
fn gentle(n: usize, depth_fraction: f64) -> Scene {
    let mut s = Scene::default();
    s.grid.size = n;
    s.water.waves = vec![
        wave(0.004, 2, 1, 0.3),
        wave(0.003, -1, 3, 1.1),
        wave(0.002, 3, -2, 2.0),
    ];
    s.water.depth = depth_fraction / ((1.0 - 1.0 / s.water.ior) * s.max_curvature());
    s
}

#[test]
fn flat_water_is_exactly_one_everywhere() {
    let mut cases = 0;
    for &(size, elevation, azimuth, depth) in &[
        (64, 60.0, 0.0, 0.25),
        (37, 25.0, 30.0, 0.4),
        (64, 90.0, 0.0, 0.25),
        // Flat-water shift d·tan θt ≈ 3.3 L: the light wraps around the domain three times.
        (48, 10.0, 200.0, 3.0),
    ] {
        for fresnel in [false, true] {
            for extinction in [0.0, 2.0] {
                for diffusion in [0.0, 0.05] {
                    let mut s = Scene::default();
                    s.grid.size = size;
                    s.water.depth = depth;
                    s.light.elevation = elevation;
                    s.light.azimuth = azimuth;
                    s.light.intensity = 0.8;
                    s.effects.fresnel = fresnel;
                    s.effects.extinction = extinction;
                    s.effects.diffusion = diffusion;
                    if cases % 2 == 1 {
                        // Waves of amplitude 0 are flat water too.
                        s.water.waves = vec![wave(0.0, 3, 1, 0.5)];
                    }
                    let f = reference(&s, 3).unwrap();
                    let worst = f.data.iter().map(|v| (v - 1.0).abs()).fold(0.0, f64::max);
                    assert!(
                        worst < 1e-12,
                        "flat water off by {worst:e}: size {size} e {elevation} fresnel \
                         {fresnel} kappa {extinction} beta {diffusion}"
                    );
                    cases += 1;
                }
            }
        }
    }
    assert_eq!(cases, 32);
}

#[test]
fn energy_is_conserved_on_a_periodic_domain() {
    // Fresnel off, κ = 0: mean E = 1, also past focus (the default pool) and with diffusion.
    for &(elevation, azimuth, diffusion) in &[
        (90.0, 0.0, 0.0),
        (60.0, 0.0, 0.0),
        (35.0, 123.0, 0.0),
        (50.0, 250.0, 0.03),
    ] {
        let mut s = Scene::default_pool();
        s.grid.size = 64;
        s.effects.fresnel = false;
        s.light.elevation = elevation;
        s.light.azimuth = azimuth;
        s.effects.diffusion = diffusion;
        let (f, stats) = reference_for_ior(&s, 2, s.water.ior).unwrap();
        assert_eq!(stats.skipped, 0);
        let mean = f.mean();
        assert!(
            (mean - 1.0).abs() < 1e-6,
            "mean E = {mean} at elevation {elevation}"
        );
        // Not trivially flat: the pool has caustics.
        assert!(f.max() > 1.5, "max {}", f.max());
    }
}

#[test]
fn paraxial_sine_at_half_the_focal_depth() {
    let s = load("sine1d.toml");
    assert_eq!(s.grid.size, 256);
    let f = focal_depth(&s);
    assert!(
        (s.water.depth - f / 2.0).abs() < 1e-9 * f,
        "sine1d.toml: depth {} is not f/2 = {}",
        s.water.depth,
        f / 2.0
    );
    let e = reference(&s, 8).unwrap();
    let n = e.n;
    let cell = s.cell();
    let mut worst = 0.0f64;
    let mut naive_worst = 0.0f64;
    for iy in 0..n {
        for ix in 0..n {
            let x = (ix as f64 + 0.5) * cell;
            let want = paraxial_sine_bottom(&s, x);
            let got = e.get(ix, iy);
            worst = worst.max((got / want - 1.0).abs());
            naive_worst = naive_worst.max((got / paraxial_sine(&s, x) - 1.0).abs());
        }
    }
    println!("paraxial: max rel err {worst:.3e}, naive {naive_worst:.3}");
    assert!(
        worst < 0.03,
        "max relative error vs paraxial formula {worst}"
    );
    // The formula is in terms of the surface point: read at the bottom point it is far off.
    assert!(naive_worst > 0.2, "naive {naive_worst}");
    // Peak under the crest, where sin(kx + φ) = 1 and the peak is 1/(1 − d/f) = 2.
    let w = s.water.waves[0].term(s.grid.extent, s.time.t);
    let crest = ((std::f64::consts::FRAC_PI_2 - w.phase0) / w.kx).rem_euclid(s.grid.extent);
    for iy in [0, n / 3, n - 1] {
        let row = &e.data[iy * n..(iy + 1) * n];
        let ix = (0..n).fold(0, |b, i| if row[i] > row[b] { i } else { b });
        let xc = (ix as f64 + 0.5) * cell;
        let d = (xc - crest).rem_euclid(s.grid.extent);
        let d = d.min(s.grid.extent - d);
        assert!(d <= cell, "peak at {xc}, crest at {crest}");
        assert!((row[ix] - 2.0).abs() < 0.03, "peak {}", row[ix]);
    }
}

/// Solves F(q) = p (mod L) for the surface point q whose light lands at p, by Newton with a
/// finite-difference Jacobian of the photon map; returns (q, det DF(q)).
fn preimage(s: &Scene, p: [f64; 2], start: [f64; 2]) -> ([f64; 2], f64) {
    let l = s.grid.extent;
    let ior = s.water.ior;
    let land = |q: [f64; 2]| trace_photon(s, ior, q[0], q[1]).unwrap().landing;
    let jac = |q: [f64; 2]| {
        let e = 1e-6;
        let (a, b) = (land([q[0] + e, q[1]]), land([q[0] - e, q[1]]));
        let (c, d) = (land([q[0], q[1] + e]), land([q[0], q[1] - e]));
        [
            [(a[0] - b[0]) / (2.0 * e), (c[0] - d[0]) / (2.0 * e)],
            [(a[1] - b[1]) / (2.0 * e), (c[1] - d[1]) / (2.0 * e)],
        ]
    };
    let wrap = |v: f64| v - l * (v / l).round();
    let mut q = start;
    for _ in 0..50 {
        let f = land(q);
        let r = [wrap(f[0] - p[0]), wrap(f[1] - p[1])];
        if r[0].abs() + r[1].abs() < 1e-13 {
            break;
        }
        let j = jac(q);
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        q[0] -= (j[1][1] * r[0] - j[0][1] * r[1]) / det;
        q[1] -= (-j[1][0] * r[0] + j[0][0] * r[1]) / det;
    }
    let j = jac(q);
    (q, j[0][0] * j[1][1] - j[0][1] * j[1][0])
}

#[test]
fn agrees_with_the_jacobian_formula_below_focus() {
    // Below focus the photon map F is a bijection and the sharp bottom irradiance is
    // E(p) = P(q) / (E_flat |det DF(q)|) with F(q) = p. The reference is E averaged with the
    // one-cell tent around each cell centre (plus photon-sampling error), so compare with that
    // average, integrated on a 4× finer grid: an independent check of deposit, sampling and
    // normalisation, with oblique light, Fresnel and extinction on. The photon-sampling error
    // (aliasing of the regular photon lattice against the tent) falls as 1/p²: 0.77 % at p = 8,
    // 0.18 % at p = 16.
    let mut s = gentle(64, 0.45);
    s.light.elevation = 45.0;
    s.light.azimuth = 30.0;
    s.effects.extinction = 1.0;
    let ior = s.water.ior;
    let n = s.grid.size;
    let e = reference(&s, 16).unwrap();
    let e_flat = physics::flat_irradiance(&s, ior);
    let t0 = physics::flat_refracted(&s, ior);
    let shift = [
        s.water.depth * t0[0] / -t0[2],
        s.water.depth * t0[1] / -t0[2],
    ];
    let cell = s.cell();
    let q = 4;
    let m = n * q;
    let mut sharp = vec![0.0; m * m];
    let mut min_det = f64::INFINITY;
    for iy in 0..m {
        for ix in 0..m {
            let p = [
                (0.5 + ix as f64 / q as f64) * cell,
                (0.5 + iy as f64 / q as f64) * cell,
            ];
            let (src, det) = preimage(&s, p, [p[0] - shift[0], p[1] - shift[1]]);
            min_det = min_det.min(det);
            let ph = trace_photon(&s, ior, src[0], src[1]).unwrap();
            let d = [ph.landing[0] - p[0], ph.landing[1] - p[1]];
            let off = |v: f64| (v - s.grid.extent * (v / s.grid.extent).round()).abs();
            assert!(off(d[0]) + off(d[1]) < 1e-10, "Newton did not converge");
            sharp[iy * m + ix] = ph.irradiance / e_flat / det;
        }
    }
    assert!(min_det > 0.2, "below focus: min det {min_det}");
    let tent: Vec<f64> = (1 - q as i64..q as i64)
        .map(|j| (1.0 - j.abs() as f64 / q as f64) / q as f64)
        .collect();
    let mut want = Field::zeros(n);
    let mut at_centre = Field::zeros(n);
    for iy in 0..n {
        for ix in 0..n {
            let mut acc = 0.0;
            for (b, wb) in tent.iter().enumerate() {
                let fy = (iy * q + m + b + 1 - q) % m;
                for (a, wa) in tent.iter().enumerate() {
                    let fx = (ix * q + m + a + 1 - q) % m;
                    acc += wa * wb * sharp[fy * m + fx];
                }
            }
            want.data[iy * n + ix] = acc;
            at_centre.data[iy * n + ix] = sharp[iy * q * m + ix * q];
        }
    }
    let rel = |a: &Field, b: &Field| {
        a.data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x / y - 1.0).abs())
            .fold(0.0, f64::max)
    };
    let worst = rel(&e, &want);
    println!(
        "vs tent-averaged Jacobian: max rel err {worst:.2e}; vs sharp {:.2e}",
        rel(&e, &at_centre)
    );
    assert!(e.max() > 2.0 && e.min() < 0.8, "some contrast");
    assert!(
        worst < 0.004,
        "max relative error vs tent-averaged Jacobian formula {worst}"
    );
    // The sharp value at the cell centre differs by the tent's smoothing of the peaks.
    let smoothing = rel(&e, &at_centre);
    assert!(
        smoothing < 0.05,
        "vs sharp value at cell centres {smoothing}"
    );
    assert!(e.pearson(&at_centre) > 0.999);
}

#[test]
fn bit_identical_on_any_thread_count() {
    let mut s = Scene::default_pool();
    s.grid.size = 64;
    s.effects.extinction = 1.0;
    s.effects.diffusion = 0.02;
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| reference(&s, 3).unwrap())
    };
    let bits = |f: &Field| f.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let one = bits(&run(1));
    assert_eq!(one, bits(&run(2)));
    assert_eq!(one, bits(&run(3)));
}

#[test]
fn diffusion_blurs_without_losing_energy() {
    let mut s = Scene::default_pool();
    s.grid.size = 64;
    s.effects.fresnel = false;
    let sharp = reference(&s, 2).unwrap();
    s.effects.diffusion = 0.05;
    let (blurred, stats) = reference_for_ior(&s, 2, s.water.ior).unwrap();
    assert!(stats.max_sigma > 0.03 * s.cell());
    assert!((blurred.mean() - 1.0).abs() < 1e-9);
    assert!(blurred.max() < sharp.max());
    assert!(blurred.min() > sharp.min());
    assert!(blurred.pearson(&sharp) > 0.5);
}

#[test]
fn dispersion_gives_one_field_per_ior() {
    let mut s = gentle(48, 0.5);
    s.effects.fresnel = false;
    let [r, g, b] = reference_rgb(&s, 2).unwrap();
    assert_eq!(r, g);
    assert_eq!(g, b);
    assert_eq!(r, reference(&s, 2).unwrap());
    s.effects.dispersion = true;
    let [r, g, b] = reference_rgb(&s, 2).unwrap();
    // Below focus a larger ior bends more and gives more contrast.
    let spread = |f: &Field| {
        let m = f.mean();
        f.data.iter().map(|v| (v - m).powi(2)).sum::<f64>()
    };
    assert!(spread(&r) < spread(&g) && spread(&g) < spread(&b));
    for f in [&r, &g, &b] {
        assert!((f.mean() - 1.0).abs() < 1e-9);
    }
    assert_eq!(g, reference_for_ior(&s, 2, s.water.ior_g).unwrap().0);
}

#[test]
fn shipped_scenes_parse_and_validate() {
    let mut names: Vec<String> = std::fs::read_dir(scenes_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    for want in [
        "calm.toml",
        "deep.toml",
        "default.toml",
        "dispersion.toml",
        "flat.toml",
        "grazing.toml",
        "murky.toml",
        "sine1d.toml",
        "storm.toml",
    ] {
        assert!(names.iter().any(|n| n == want), "missing {want}");
    }
    for name in &names {
        let text = std::fs::read_to_string(scenes_dir().join(name)).unwrap();
        assert!(text.starts_with('#'), "{name} must start with a comment");
        load(name).validate().unwrap();
    }
    assert_eq!(load("default.toml"), Scene::default_pool());
    assert!(load("flat.toml").is_flat());
    let sine = load("sine1d.toml");
    assert_eq!(sine.water.waves.len(), 1);
    assert_eq!((sine.water.waves[0].m, sine.water.waves[0].n), (1, 0));
    assert_eq!(sine.light.elevation, 90.0);
    assert!(!sine.effects.fresnel && sine.effects.extinction == 0.0);
    assert_eq!(load("grazing.toml").light.elevation, 10.0);
    let murky = load("murky.toml");
    assert!(murky.effects.extinction > 0.0 && murky.effects.diffusion > 0.0);
    assert!(load("dispersion.toml").effects.dispersion);
    assert!(load("storm.toml").max_slope() >= 1.0);
    assert!(load("calm.toml").max_slope() < 0.01);
    assert!(load("deep.toml").water.depth >= 1.0);
}

#[test]
fn scene_file_errors_name_the_file_and_field() {
    let dir = std::env::temp_dir().join(format!("fixedpipe-scene-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, "[grid]\nsize = 64\n\n[light]\nelevaton = 45.0\n").unwrap();
    let err = Scene::load(&typo).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SceneError::Parse { .. }));
    assert!(
        msg.contains("typo.toml") && msg.contains("elevaton"),
        "{msg}"
    );
    assert!(msg.contains("line 5"), "{msg}");

    let range = dir.join("range.toml");
    std::fs::write(&range, "[water]\nior = 0.9\n").unwrap();
    let err = Scene::load(&range).unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.field(), Some("water.ior"));
    assert!(msg.contains("range.toml") && msg.contains("0.9"), "{msg}");

    let wrong_type = dir.join("type.toml");
    std::fs::write(&wrong_type, "[grid]\nsize = \"big\"\n").unwrap();
    let msg = Scene::load(&wrong_type).unwrap_err().to_string();
    assert!(msg.contains("type.toml") && msg.contains("line 2"), "{msg}");

    let missing = Scene::load(dir.join("nope.toml")).unwrap_err();
    assert!(matches!(missing, SceneError::Io { .. }));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Figures for the report: `cargo test --no-default-features --test reference_physics --
/// --ignored --nocapture`.
#[test]
#[ignore]
fn measure_figures() {
    use std::time::Instant;
    for name in [
        "default.toml",
        "calm.toml",
        "storm.toml",
        "grazing.toml",
        "deep.toml",
        "murky.toml",
        "dispersion.toml",
        "sine1d.toml",
    ] {
        let s = load(name);
        for &(n, p) in &[(128, 4), (256, 4)] {
            let mut s = s.clone();
            s.grid.size = n;
            let t = Instant::now();
            let (f, st) = reference_for_ior(&s, p, s.water.ior).unwrap();
            let dt = t.elapsed().as_secs_f64();
            println!(
                "{name:16} N={n:3} p={p}: {dt:6.3} s  mean {:.6} min {:.3} max {:.3} \
                 skipped {} residual {:.1} cells sigma {:.2} cells",
                f.mean(),
                f.min(),
                f.max(),
                st.skipped,
                st.max_residual_shift / s.cell(),
                st.max_sigma / s.cell()
            );
        }
    }
    let mut s = Scene::default_pool();
    s.effects.fresnel = false;
    let f = reference(&s, 4).unwrap();
    println!(
        "default pool, fresnel off: mean E - 1 = {:e}",
        f.mean() - 1.0
    );
    let f8 = reference(&s, 8).unwrap();
    println!(
        "default pool p=4 vs p=8: pearson {:.6}, max diff {:.4}",
        f.pearson(&f8),
        f.max_abs_diff(&f8)
    );
}
