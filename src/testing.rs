//! Proptest strategies for property-testing pipeline programs (cargo feature `testing`).
//!
//! fixedpipe tests itself with these; a user can test their own programs the same way:
//! random **images** ([`host_image`], [`image_source`], [`image_instr`]), random **pipeline
//! state** ([`scale_bias`], [`color_matrix`], [`table`], [`state`]), random **whole programs**
//! ([`program`]) and random **physically valid scenes** ([`scene`] within [`SceneRanges`]), plus
//! [`run_scene`] to run a program on a scene in memory. docs/testing.md has a walk-through.
//!
//! Enable it in your `Cargo.toml` as `fixedpipe = { …, features = ["testing"] }` (fixedpipe's
//! own tests get it through a dev-dependency on itself).
//!
//! ```
//! use fixedpipe::precision::Profile;
//! use fixedpipe::testing::{program, ProgramRanges};
//! use fixedpipe::vm::run::run_in_memory;
//! use proptest::prelude::*;
//! use proptest::test_runner::{Config, TestRunner};
//!
//! // Law: whatever the state, a draw leaves every framebuffer value finite and in [0, 1].
//! let mut runner = TestRunner::new(Config { cases: 16, failure_persistence: None, ..Config::default() });
//! runner
//!     .run(&program(ProgramRanges::default()), |prog| {
//!         let m = run_in_memory(&Profile::parse("gl8").unwrap(), &prog).unwrap();
//!         let fb = m.host_image("fb").unwrap();
//!         prop_assert!(fb.data.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
//!         Ok(())
//!     })
//!     .unwrap();
//! ```

use crate::image::HostImage;
use crate::lang::compile_for_scene;
use crate::precision::Profile;
use crate::scene::{Effects, Grid, Light, Scene, Time, Water, Wave};
use crate::vm::expr::Expr;
use crate::vm::instr::{
    BlendEq, BlendFactor, Body, Format, ImageSource, Instr, Located, Program, ScaleBiasStage,
    TableTarget,
};
use crate::vm::run::{AnyMachine, run_in_memory};
use proptest::prelude::*;
use std::ops::RangeInclusive;
use std::path::Path;

fn lit(v: f64) -> Expr {
    Expr::Lit(v)
}

/// Wraps instructions into a [`Program`] (spans empty, no stage labels).
pub fn program_of(instrs: Vec<Instr>) -> Program {
    Program {
        inputs: Vec::new(),
        instrs: instrs
            .into_iter()
            .map(|instr| Located {
                instr,
                span: Default::default(),
                stage: None,
            })
            .collect(),
    }
}

// ---- images ------------------------------------------------------------------------------

/// A host image of 1..=`max_side` × 1..=`max_side` pixels, every component in [0, 1].
///
/// ```
/// use fixedpipe::testing::host_image;
/// use proptest::strategy::{Strategy, ValueTree};
/// use proptest::test_runner::TestRunner;
///
/// let img = host_image(8).new_tree(&mut TestRunner::deterministic()).unwrap().current();
/// assert!(img.width <= 8 && img.data.len() == (img.width * img.height) as usize);
/// ```
pub fn host_image(max_side: u32) -> impl Strategy<Value = HostImage> {
    (1..=max_side.max(1), 1..=max_side.max(1)).prop_flat_map(|(w, h)| {
        prop::collection::vec(prop::array::uniform4(0.0..=1.0f64), (w * h) as usize).prop_map(
            move |data| HostImage {
                width: w,
                height: h,
                data,
            },
        )
    })
}

/// How an image is filled: a constant colour, a ramp, seeded noise or waves (whole or split) —
/// the sources a program can create without files.
pub fn image_source() -> impl Strategy<Value = ImageSource> {
    prop_oneof![
        prop::array::uniform4(0.0..=1.0f64).prop_map(|c| ImageSource::Constant(c.map(lit))),
        Just(ImageSource::RampX),
        Just(ImageSource::RampY),
        any::<u64>().prop_map(|seed| ImageSource::Noise { seed }),
        (
            0.0..=1.0f64,
            0.0..4.0f64,
            prop::collection::vec((-0.1..0.1f64, -3i32..4, -3i32..4, 0.0..6.3f64), 0..3),
            prop_oneof![
                Just(crate::vm::instr::WaveSplit::Whole),
                Just(crate::vm::instr::WaveSplit::Hi),
                Just(crate::vm::instr::WaveSplit::Lo)
            ],
        )
            .prop_map(|(offset, scale, waves, split)| ImageSource::Waves {
                extent: lit(1.0),
                time: lit(0.0),
                scale: lit(scale),
                offset: lit(offset),
                split,
                waves: waves
                    .into_iter()
                    .map(|(a, m, n, p)| crate::vm::instr::Wave {
                        amplitude: lit(a),
                        m: lit(m as f64),
                        n: lit(n as f64),
                        phase: lit(p),
                    })
                    .collect(),
            }),
    ]
}

/// An instruction creating image `name` of the given size from a random [`image_source`].
pub fn image_instr(name: &str, width: u32, height: u32) -> impl Strategy<Value = Instr> {
    let name = name.to_string();
    image_source().prop_map(move |source| Instr::Image {
        name: name.clone(),
        width: Box::new(lit(width as f64)),
        height: Box::new(lit(height as f64)),
        source: Box::new(source),
    })
}

// ---- pipeline state ----------------------------------------------------------------------

/// A scale/bias setting of one of the three scale/bias stages: scales in [−2, 2], biases in
/// [−1, 1], every component set.
pub fn scale_bias() -> impl Strategy<Value = Instr> {
    (
        prop_oneof![
            Just(ScaleBiasStage::Transfer),
            Just(ScaleBiasStage::PostConvolution),
            Just(ScaleBiasStage::PostColorMatrix),
        ],
        prop::array::uniform4(-2.0..=2.0f64),
        prop::array::uniform4(-1.0..=1.0f64),
    )
        .prop_map(|(stage, s, b)| Instr::ScaleBias {
            stage,
            scale: Box::new(s.map(|v| Some(lit(v)))),
            bias: Box::new(b.map(|v| Some(lit(v)))),
        })
}

/// A colour matrix with coefficients in [−lim, lim] (the glN coefficient formats s8.F hold
/// [−256, 256); keep `lim` below that for fixed-point profiles).
pub fn color_matrix(lim: f64) -> impl Strategy<Value = Instr> {
    prop::array::uniform4(prop::array::uniform4(-lim..=lim))
        .prop_map(|m| Instr::ColorMatrix(Box::new(m.map(|row| row.map(lit)))))
}

/// A colour-table definition named `name`: width in `widths` (include 1 and 2 — the hard
/// cases), RGBA entries in [−0.2, 1.2] (definition clamps them), random table scale/bias.
pub fn table(name: &str, widths: RangeInclusive<usize>) -> impl Strategy<Value = Instr> {
    let name = name.to_string();
    widths
        .prop_flat_map(|w| {
            (
                Just(w),
                prop::collection::vec(prop::collection::vec(-0.2..=1.2f64, 4), w),
                prop::array::uniform4(0.5..=1.5f64),
                prop::array::uniform4(-0.1..=0.1f64),
            )
        })
        .prop_map(move |(w, entries, s, b)| Instr::Table {
            name: name.clone(),
            width: Box::new(lit(w as f64)),
            format: Format::Rgba,
            body: Body::List(
                entries
                    .into_iter()
                    .map(|e| e.into_iter().map(lit).collect())
                    .collect(),
            ),
            scale: Box::new(s.map(lit)),
            bias: Box::new(b.map(lit)),
        })
}

const FACTORS: [BlendFactor; 15] = BlendFactor::ALL;
const EQUATIONS: [BlendEq; 5] = BlendEq::ALL;

/// Pipeline state: a sequence of 0..=`max_len` state settings — scale/bias, colour matrix,
/// a colour table bound and enabled on a random target, blending with random factors and
/// equation, a colour mask. Every instruction is valid on its own; table names are `t0`, `t1` ….
pub fn state(max_len: usize) -> impl Strategy<Value = Vec<Instr>> {
    let one = prop_oneof![
        scale_bias().prop_map(|i| vec![i]),
        color_matrix(2.0).prop_map(|i| vec![i]),
        (
            table("t", 1..=64),
            prop_oneof![
                Just(TableTarget::ColorTable),
                Just(TableTarget::PostConvolution),
                Just(TableTarget::PostColorMatrix),
            ],
        )
            .prop_map(|(t, target)| {
                let cap = match target {
                    TableTarget::ColorTable => crate::vm::instr::Cap::ColorTable,
                    TableTarget::PostConvolution => {
                        crate::vm::instr::Cap::PostConvolutionColorTable
                    }
                    TableTarget::PostColorMatrix => {
                        crate::vm::instr::Cap::PostColorMatrixColorTable
                    }
                };
                vec![
                    t,
                    Instr::BindTable {
                        target,
                        table: "t".into(),
                    },
                    Instr::Enable(cap, true),
                ]
            }),
        (
            0..FACTORS.len(),
            // SRC_ALPHA_SATURATE (the last factor) is a source factor only.
            0..FACTORS.len() - 1,
            0..EQUATIONS.len(),
            prop::array::uniform4(0.0..=1.0f64)
        )
            .prop_map(|(s, d, e, c)| vec![
                Instr::BlendFunc {
                    src: FACTORS[s],
                    dst: FACTORS[d],
                },
                Instr::BlendEquation(EQUATIONS[e]),
                Instr::BlendColor(Box::new(c.map(lit))),
                Instr::Enable(crate::vm::instr::Cap::Blend, true),
            ]),
        prop::array::uniform4(any::<bool>()).prop_map(|m| vec![Instr::ColorMask(m)]),
    ];
    prop::collection::vec(one, 0..=max_len).prop_map(|v| v.into_iter().flatten().collect())
}

/// Ranges for [`program`].
#[derive(Clone, Debug)]
pub struct ProgramRanges {
    /// Largest image side.
    pub max_side: u32,
    /// Most state settings before each draw.
    pub max_state: usize,
    /// Most draws.
    pub max_draws: usize,
}

impl Default for ProgramRanges {
    fn default() -> Self {
        ProgramRanges {
            max_side: 12,
            max_state: 4,
            max_draws: 3,
        }
    }
}

/// A whole program that runs without error under every profile: a source image `src` and a
/// framebuffer `fb` (random sources, same random size), then 1..=`max_draws` rounds of random
/// [`state`] followed by `draw src` at a random raster position (partly off the framebuffer,
/// so clipping is exercised).
pub fn program(r: ProgramRanges) -> impl Strategy<Value = Program> {
    (1..=r.max_side.max(1), 1..=r.max_side.max(1)).prop_flat_map(move |(w, h)| {
        let round = (
            state(r.max_state),
            -(w as i32)..=(w as i32),
            -(h as i32)..=(h as i32),
        );
        (
            image_instr("src", w, h),
            image_instr("fb", w, h),
            prop::collection::vec(round, 1..=r.max_draws.max(1)),
        )
            .prop_map(|(src, fb, rounds)| {
                let mut v = vec![src, fb, Instr::Target("fb".into())];
                for (state, x, y) in rounds {
                    v.extend(state);
                    v.push(Instr::RasterPos {
                        x: lit(x as f64),
                        y: lit(y as f64),
                    });
                    v.push(Instr::Draw {
                        image: "src".into(),
                    });
                }
                program_of(v)
            })
    })
}

// ---- physically valid scenes --------------------------------------------------------------

/// The ranges [`scene`] draws from. Every scene it makes passes [`Scene::validate`].
#[derive(Clone, Debug)]
pub struct SceneRanges {
    /// Grid side N.
    pub size: RangeInclusive<usize>,
    /// Number of waves (0 gives flat water).
    pub waves: RangeInclusive<usize>,
    /// Largest |m|, |n| of a wave (also kept below N/2, and |(m, n)| ≤ N/6: at least 6 cells a
    /// wavelength).
    pub max_wave_number: i32,
    /// The slope bound Σ|A||k| is drawn from [0, max_slope].
    pub max_slope: f64,
    /// Depth d (it is also kept above Σ|A|).
    pub depth: RangeInclusive<f64>,
    /// Sun elevation, degrees.
    pub elevation: RangeInclusive<f64>,
    /// Fresnel on or off: `None` draws both.
    pub fresnel: Option<bool>,
    /// Extinction κ per world unit.
    pub extinction: RangeInclusive<f64>,
    /// Diffusion β; drawn values are capped so that the output's Gaussian fits a 31-tap kernel
    /// (σ = β·s0/Δ ≤ 5 cells).
    pub diffusion: RangeInclusive<f64>,
}

impl Default for SceneRanges {
    /// Lively but well-behaved pools: 24²–40², up to 4 waves of wave number ≤ 6 (and ≥ 6 cells a wavelength), slopes up to
    /// 0.3, depth 0.1–1, sun 30°–90°, any Fresnel, κ ≤ 2, β ≤ 0.02.
    fn default() -> Self {
        SceneRanges {
            size: 24..=40,
            waves: 0..=4,
            max_wave_number: 6,
            max_slope: 0.3,
            depth: 0.1..=1.0,
            elevation: 30.0..=90.0,
            fresnel: None,
            extinction: 0.0..=2.0,
            diffusion: 0.0..=0.02,
        }
    }
}

/// A random physically valid scene within `r` (extent 1, ior 1.333, t = 0, no dispersion).
///
/// Waves get random wave numbers and phases and relative amplitudes, then are scaled so that
/// Σ|A||k| equals a slope bound drawn from [0, max_slope].
///
/// ```
/// use fixedpipe::testing::{scene, SceneRanges};
/// use proptest::strategy::{Strategy, ValueTree};
/// use proptest::test_runner::TestRunner;
///
/// let mut runner = TestRunner::deterministic();
/// for _ in 0..20 {
///     let s = scene(SceneRanges::default()).new_tree(&mut runner).unwrap().current();
///     s.validate().unwrap();
///     assert!(s.max_slope() <= 0.3 + 1e-12);
/// }
/// ```
pub fn scene(r: SceneRanges) -> impl Strategy<Value = Scene> {
    let k = r.max_wave_number.max(1);
    let wave = (-k..=k, -k..=k, 0.1..=1.0f64, 0.0..std::f64::consts::TAU);
    let fresnel = match r.fresnel {
        Some(f) => Just(f).boxed(),
        None => any::<bool>().boxed(),
    };
    (
        r.size.clone(),
        prop::collection::vec(wave, r.waves.clone()),
        0.0..=r.max_slope,
        r.depth.clone(),
        r.elevation.clone(),
        0.0..360.0f64,
        fresnel,
        r.extinction.clone(),
        r.diffusion.clone(),
    )
        .prop_map(
            |(size, raw, slope, depth, elevation, azimuth, fresnel, extinction, diffusion)| {
                let lim = ((size as i32 - 1) / 2).max(0);
                let mut waves: Vec<Wave> = raw
                    .into_iter()
                    .map(|(m, n, a, phase)| {
                        let (m, n) = (m.clamp(-lim, lim), n.clamp(-lim, lim));
                        // At least 6 cells a wavelength: a local slope stencil cannot resolve
                        // shorter waves (the 5-tap one returns 0.82 of a wave's slope at 3.8
                        // cells, and the caustics it predicts decorrelate from the reference).
                        let most = size as f64 / 6.0;
                        let norm = ((m * m + n * n) as f64).sqrt();
                        let (m, n) = if norm > most {
                            let f = most / norm;
                            ((m as f64 * f) as i32, (n as f64 * f) as i32)
                        } else {
                            (m, n)
                        };
                        let (m, n) = if m == 0 && n == 0 {
                            (1.min(lim), 0)
                        } else {
                            (m, n)
                        };
                        Wave {
                            amplitude: a,
                            m,
                            n,
                            phase,
                        }
                    })
                    .filter(|w| w.m != 0 || w.n != 0)
                    .collect();
                let sum: f64 = waves.iter().map(|w| w.amplitude * w.k_norm(1.0)).sum();
                for w in &mut waves {
                    w.amplitude *= if sum > 0.0 { slope / sum } else { 0.0 };
                }
                let amp: f64 = waves.iter().map(|w| w.amplitude.abs()).sum();
                let depth = depth.max(2.0 * amp + 1e-3);
                // σ = β·s0/Δ with s0 = d/cos θt0; keep σ ≤ 5 cells (2⌈3σ⌉ + 1 ≤ 31 taps).
                let eta = 1.0 / 1.333;
                let ct0 = (1.0 - eta * eta * (1.0 - elevation.to_radians().sin().powi(2))).sqrt();
                let s0 = depth / ct0;
                let diffusion = diffusion.min(5.0 / size as f64 / s0);
                Scene {
                    grid: Grid { size, extent: 1.0 },
                    water: Water {
                        depth,
                        waves,
                        ..Water::default()
                    },
                    light: Light {
                        elevation,
                        azimuth,
                        intensity: 1.0,
                    },
                    effects: Effects {
                        fresnel,
                        extinction,
                        diffusion,
                        dispersion: false,
                    },
                    time: Time::default(),
                }
            },
        )
        .prop_filter("valid scene", |s| s.validate().is_ok())
}

/// Compiles the program at `path` with a scene bound to its params (those it declares) plus
/// `extra` overrides, and runs it in memory under `profile`. Errors come back as text
/// (file:line:col for the program, the message for a run-time error).
pub fn run_scene(
    path: &Path,
    s: &Scene,
    profile: &str,
    extra: &[(&str, f64)],
) -> Result<AnyMachine, String> {
    let p = Profile::parse(profile).map_err(|e| e.to_string())?;
    let prog = compile_for_scene(path, s, p.limits, extra).map_err(|d| d.to_string())?;
    run_in_memory(&p, &prog).map_err(|e| e.to_string())
}
