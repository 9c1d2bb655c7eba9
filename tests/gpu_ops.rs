//! The wgpu backend against the CPU reference.
//!
//! * every op, in gl8, gl10, gl12, gl16 and three custom fixed-point profiles: 0 LSB difference
//!   on random images;
//! * the same ops in f32 profiles: within `F32_TOLERANCE` on all four channels (the measured
//!   figure is printed and recorded in docs/gpu.md);
//! * random small programs (proptest): identical bytes in fixed-point profiles;
//! * the comparator finds one altered value in any channel, and names the instruction.
//!
//! Programs are built from `vm::instr` values directly. Tests that need a GPU adapter print
//! `SKIPPED gpu_ops::<test>: <reason>` when there is none and return — unless
//! `FIXEDPIPE_REQUIRE_GPU=1`, where that fails (tests/gpu_common/mod.rs).

#![cfg(feature = "gpu")]

use fixedpipe::backend::wgpu::{Fault, WgpuExecutor};
use fixedpipe::crosscheck::{
    CrossOptions, CrossReport, F32_TOLERANCE, compare_machines, crosscheck, crosscheck_with,
};
use fixedpipe::precision::Profile;
use fixedpipe::vm::expr::Expr;
use fixedpipe::vm::instr::*;
use fixedpipe::vm::run::{AnyMachine, gpu_machine, run_in_memory};
use proptest::prelude::*;
use std::io::Write;

// ---- the adapter ---------------------------------------------------------------------------

mod gpu_common;

fn have_gpu() -> bool {
    gpu_common::have_gpu("gpu_ops")
}

macro_rules! require_gpu {
    () => {
        if !have_gpu() {
            return;
        }
    };
}

// ---- building programs ---------------------------------------------------------------------

fn lit(v: f64) -> Expr {
    Expr::Lit(v)
}
fn l4(v: [f64; 4]) -> [Expr; 4] {
    v.map(lit)
}
fn some4(v: [f64; 4]) -> [Option<Expr>; 4] {
    v.map(|x| Some(lit(x)))
}
fn prog(instrs: Vec<Instr>) -> Program {
    Program {
        inputs: Vec::new(),
        instrs: instrs
            .into_iter()
            .enumerate()
            .map(|(k, instr)| Located {
                instr,
                span: Span {
                    line: k as u32 + 1,
                    ..Span::default()
                },
                stage: None,
            })
            .collect(),
    }
}

/// splitmix64: the test's own deterministic random numbers.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn pick<T: Copy>(&mut self, v: &[T]) -> T {
        v[self.below(v.len())]
    }
}

const FORMATS: [Format; 6] = [
    Format::Rgba,
    Format::Rgb,
    Format::Alpha,
    Format::Luminance,
    Format::LuminanceAlpha,
    Format::Intensity,
];

fn noise(name: &str, w: u32, h: u32, seed: u64) -> Instr {
    Instr::Image {
        name: name.into(),
        width: Box::new(lit(w as f64)),
        height: Box::new(lit(h as f64)),
        source: Box::new(ImageSource::Noise { seed }),
    }
}

/// A noise source `src` and a noise framebuffer `fb` (so that blending sees real destinations).
fn scene(w: u32, h: u32, seed: u64) -> Vec<Instr> {
    vec![
        noise("src", w, h, seed),
        noise("fb", w, h, seed ^ 0x5555),
        Instr::Target("fb".into()),
    ]
}

fn entries(rng: &mut Rng, n: usize, comps: usize, lo: f64, hi: f64) -> Vec<Vec<Expr>> {
    (0..n)
        .map(|_| (0..comps).map(|_| lit(rng.range(lo, hi))).collect())
        .collect()
}

fn table(rng: &mut Rng, name: &str, width: usize, format: Format) -> Instr {
    Instr::Table {
        name: name.into(),
        width: Box::new(lit(width as f64)),
        format,
        body: Body::List(entries(rng, width, format.components(), -0.2, 1.2)),
        scale: Box::new(l4([
            rng.range(0.5, 1.5),
            rng.range(0.5, 1.5),
            1.0,
            rng.range(0.5, 1.5),
        ])),
        bias: Box::new(l4([rng.range(-0.1, 0.1), 0.0, rng.range(-0.1, 0.1), 0.0])),
    }
}

/// PIXEL_MAP for component `c` with `n` random entries in [−0.2, 1.2] (clamped when defined).
fn pixel_map(rng: &mut Rng, c: usize, n: usize) -> Instr {
    Instr::PixelMap {
        target: PixelMapTarget::of(c),
        width: Box::new(lit(n as f64)),
        body: Body::List(entries(rng, n, 1, -0.2, 1.2)),
    }
}

/// Taps in [−lim, lim], with a filter scale/bias that keeps them in the kernel format.
fn kernel(rng: &mut Rng, name: &str, w: u32, h: u32, format: Format, lim: f64) -> Instr {
    Instr::Kernel {
        name: name.into(),
        width: Box::new(lit(w as f64)),
        height: Box::new(lit(h as f64)),
        format,
        body: Body::List(entries(
            rng,
            (w * h) as usize,
            format.components(),
            -lim,
            lim,
        )),
        scale: Box::new(l4([rng.range(0.5, 1.0); 4])),
        bias: Box::new(l4([rng.range(-0.05, 0.05); 4])),
    }
}

fn separable(rng: &mut Rng, name: &str, w: u32, h: u32, format: Format, lim: f64) -> Instr {
    let n = format.components();
    Instr::Separable {
        name: name.into(),
        width: Box::new(lit(w as f64)),
        height: Box::new(lit(h as f64)),
        format,
        row: Box::new(Body::List(entries(rng, w as usize, n, -lim, lim))),
        column: Box::new(Body::List(entries(rng, h as usize, n, -lim, lim))),
        scale: Box::new(l4([rng.range(0.5, 1.0); 4])),
        bias: Box::new(l4([0.0; 4])),
    }
}

fn texture(rng: &mut Rng, name: &str, dims: u8, size: [u32; 3], format: Format) -> Instr {
    let n = (size[0] * size[1] * size[2]) as usize;
    Instr::Texture {
        name: name.into(),
        size: Box::new(size.map(|s| lit(s as f64))),
        dims,
        format,
        body: Body::List(entries(rng, n, format.components(), 0.0, 1.0)),
    }
}

fn matrix(rng: &mut Rng, lim: f64) -> Instr {
    let mut m: [[Expr; 4]; 4] = Default::default();
    for row in m.iter_mut() {
        for e in row.iter_mut() {
            *e = lit(rng.range(-lim, lim));
        }
    }
    Instr::ColorMatrix(Box::new(m))
}

fn scale_bias(rng: &mut Rng, stage: ScaleBiasStage) -> Instr {
    let s = [0; 4].map(|_| rng.range(-2.0, 2.0));
    let b = [0; 4].map(|_| rng.range(-1.0, 1.0));
    Instr::ScaleBias {
        stage,
        scale: Box::new(some4(s)),
        bias: Box::new(some4(b)),
    }
}

const FACTORS: [BlendFactor; 15] = BlendFactor::ALL;
const EQUATIONS: [BlendEq; 5] = BlendEq::ALL;

/// One program per op (or small group of ops), each on random images. `lim` bounds kernel and
/// matrix coefficients (s4.F formats hold [−16, 16)).
fn op_programs(seed: u64) -> Vec<(String, Vec<Instr>)> {
    let mut rng = Rng(seed);
    let mut out: Vec<(String, Vec<Instr>)> = Vec::new();
    let (w, h) = (13u32, 9u32);
    let mut case = |name: String, state: Vec<Instr>, rng: &mut Rng| {
        let mut v = scene(w, h, rng.next());
        v.extend(state);
        v.push(Instr::Draw {
            image: "src".into(),
        });
        out.push((name, v));
    };

    case("draw".into(), vec![], &mut rng);
    case(
        "scale_bias".into(),
        vec![scale_bias(&mut rng, ScaleBiasStage::Transfer)],
        &mut rng,
    );
    for format in FORMATS {
        for width in [1usize, 2, 17, 256] {
            let t = table(&mut rng, "t", width, format);
            case(
                format!("color_table {format:?} {width}"),
                vec![
                    scale_bias(&mut rng, ScaleBiasStage::Transfer),
                    t,
                    Instr::BindTable {
                        target: TableTarget::ColorTable,
                        table: "t".into(),
                    },
                    Instr::Enable(Cap::ColorTable, true),
                ],
                &mut rng,
            );
        }
    }
    // Float pixel data outside [0,1] (kept in f32 profiles, clamped by unorm ones) through
    // scale/bias, a colour table and a 3×3 convolution with a constant border outside [0,1].
    {
        let px = (0..w * h)
            .map(|_| (0..4).map(|_| lit(rng.range(-0.5, 1.5))).collect())
            .collect();
        let mut v = vec![Instr::Image {
            name: "src".into(),
            width: Box::new(lit(w as f64)),
            height: Box::new(lit(h as f64)),
            source: Box::new(ImageSource::Pixels {
                format: Format::Rgba,
                entries: px,
            }),
        }];
        v.extend([
            scale_bias(&mut rng, ScaleBiasStage::Transfer),
            table(&mut rng, "t", 64, Format::Rgb),
            Instr::BindTable {
                target: TableTarget::ColorTable,
                table: "t".into(),
            },
            Instr::Enable(Cap::ColorTable, true),
            kernel(&mut rng, "k", 3, 3, Format::Rgba, 1.0),
            Instr::BindKernel {
                target: ConvTarget::Convolution2D,
                kernel: "k".into(),
            },
            Instr::ConvolutionParameter {
                target: ConvTarget::Convolution2D,
                mode: Some(BorderMode::Constant),
                color: Some(Box::new(l4([1.5, -0.5, 0.25, 2.0]))),
            },
            Instr::Enable(Cap::Convolution2D, true),
        ]);
        case("float pixels and border outside [0,1]".into(), v, &mut rng);
    }
    // Pixel maps of sizes 1, 2, 3, 256 and the default max_table (4096), one size per
    // component, after a scale/bias; with a colour table after them; one component's map
    // left at its initial (size 1, entry 0).
    for (k, sizes) in [[1usize, 2, 3, 256], [4096, 256, 2, 1], [17, 4096, 1, 2]]
        .into_iter()
        .enumerate()
    {
        let mut state = vec![scale_bias(&mut rng, ScaleBiasStage::Transfer)];
        for (c, n) in sizes.into_iter().enumerate() {
            if k == 2 && c == 3 {
                continue;
            }
            state.push(pixel_map(&mut rng, c, n));
        }
        state.push(Instr::MapColor(true));
        if k == 1 {
            state.push(table(&mut rng, "t", 33, Format::Rgba));
            state.push(Instr::BindTable {
                target: TableTarget::ColorTable,
                table: "t".into(),
            });
            state.push(Instr::Enable(Cap::ColorTable, true));
        }
        case(format!("pixel maps {sizes:?}"), state, &mut rng);
    }
    for mode in [
        BorderMode::Reduce,
        BorderMode::Constant,
        BorderMode::Replicate,
    ] {
        for (kw, kh) in [(3, 3), (5, 3), (1, 7), (4, 2)] {
            let format = rng.pick(&FORMATS);
            let border = ConvolutionBorderColor::random(&mut rng);
            case(
                format!("convolution_2d {kw}×{kh} {format:?} {mode:?}"),
                vec![
                    kernel(&mut rng, "k", kw, kh, format, 1.5),
                    Instr::BindKernel {
                        target: ConvTarget::Convolution2D,
                        kernel: "k".into(),
                    },
                    Instr::ConvolutionBorder {
                        mode,
                        color: Box::new(l4(border)),
                    },
                    Instr::Enable(Cap::Convolution2D, true),
                    scale_bias(&mut rng, ScaleBiasStage::PostConvolution),
                ],
                &mut rng,
            );
            let format = rng.pick(&FORMATS);
            case(
                format!("separable_2d {kw}×{kh} {format:?} {mode:?}"),
                vec![
                    separable(&mut rng, "s", kw, kh, format, 2.0),
                    Instr::BindKernel {
                        target: ConvTarget::Separable2D,
                        kernel: "s".into(),
                    },
                    Instr::ConvolutionBorder {
                        mode,
                        color: Box::new(l4(border)),
                    },
                    Instr::Enable(Cap::Separable2D, true),
                    Instr::ScaleBias {
                        stage: ScaleBiasStage::PostConvolution,
                        scale: Box::new(some4([1.0; 4])),
                        bias: Box::new(some4([0.5; 4])),
                    },
                ],
                &mut rng,
            );
        }
    }
    let t1 = table(&mut rng, "t1", 33, Format::Rgba);
    let t2 = table(&mut rng, "t2", 64, Format::LuminanceAlpha);
    case(
        "post-convolution and post-colour-matrix stages".into(),
        vec![
            kernel(&mut rng, "k", 3, 3, Format::Rgba, 0.5),
            Instr::BindKernel {
                target: ConvTarget::Convolution2D,
                kernel: "k".into(),
            },
            Instr::ConvolutionBorder {
                mode: BorderMode::Replicate,
                color: Box::new(l4([0.0; 4])),
            },
            Instr::Enable(Cap::Convolution2D, true),
            scale_bias(&mut rng, ScaleBiasStage::PostConvolution),
            t1,
            Instr::BindTable {
                target: TableTarget::PostConvolution,
                table: "t1".into(),
            },
            Instr::Enable(Cap::PostConvolutionColorTable, true),
            matrix(&mut rng, 2.0),
            scale_bias(&mut rng, ScaleBiasStage::PostColorMatrix),
            t2,
            Instr::BindTable {
                target: TableTarget::PostColorMatrix,
                table: "t2".into(),
            },
            Instr::Enable(Cap::PostColorMatrixColorTable, true),
        ],
        &mut rng,
    );
    case("color_matrix".into(), vec![matrix(&mut rng, 3.0)], &mut rng);
    for (width, sink) in [(1.0, false), (7.0, false), (256.0, true)] {
        case(
            format!("histogram {width} sink {sink}, minmax"),
            vec![
                scale_bias(&mut rng, ScaleBiasStage::Transfer),
                Instr::HistogramParams {
                    width: lit(width),
                    sink,
                },
                Instr::Enable(Cap::Histogram, true),
                Instr::MinmaxParams { sink: false },
                Instr::Enable(Cap::Minmax, true),
            ],
            &mut rng,
        );
    }
    for dims in 1..=3u8 {
        for filter in [TexFilter::Nearest, TexFilter::Linear] {
            for wrap in [Wrap::ClampToEdge, Wrap::Repeat] {
                for env in [TexEnv::Replace, TexEnv::Modulate, TexEnv::Add] {
                    let format = rng.pick(&FORMATS);
                    let size = match dims {
                        1 => [1 + rng.below(40) as u32, 1, 1],
                        2 => [1 + rng.below(9) as u32, 1 + rng.below(9) as u32, 1],
                        _ => [
                            1 + rng.below(5) as u32,
                            1 + rng.below(5) as u32,
                            1 + rng.below(5) as u32,
                        ],
                    };
                    case(
                        format!(
                            "pixel_texture {dims}d {filter:?} {wrap:?} {env:?} {format:?} {size:?}"
                        ),
                        vec![
                            texture(&mut rng, "tex", dims, size, format),
                            Instr::PixelTexture {
                                texture: "tex".into(),
                                env,
                                filter,
                                wrap,
                            },
                            Instr::Enable(Cap::PixelTexture, true),
                        ],
                        &mut rng,
                    );
                }
            }
        }
    }
    // Blending: every factor as source and as destination under each factor-using equation,
    // then MIN and MAX; each with a random constant colour.
    for eq in EQUATIONS {
        let pairs: Vec<(BlendFactor, BlendFactor)> = if matches!(eq, BlendEq::Min | BlendEq::Max) {
            vec![(BlendFactor::One, BlendFactor::One)]
        } else {
            let dsts: Vec<BlendFactor> = FACTORS
                .iter()
                .copied()
                .filter(|f| *f != BlendFactor::SrcAlphaSaturate)
                .collect();
            let mut v: Vec<_> = FACTORS
                .iter()
                .enumerate()
                .map(|(k, &s)| (s, dsts[(k * 5 + 3) % dsts.len()]))
                .collect();
            v.extend(
                dsts.iter()
                    .enumerate()
                    .map(|(k, &d)| (FACTORS[(k * 7 + 2) % FACTORS.len()], d)),
            );
            v
        };
        for (src, dst) in pairs {
            let c = [0; 4].map(|_| rng.unit());
            case(
                format!("blend {eq:?} {src:?} {dst:?}"),
                vec![
                    Instr::BlendFunc { src, dst },
                    Instr::BlendEquation(eq),
                    Instr::BlendColor(Box::new(l4(c))),
                    Instr::Enable(Cap::Blend, true),
                ],
                &mut rng,
            );
        }
    }
    for mask in [
        [true, false, true, false],
        [false, true, false, true],
        [false, false, false, true],
    ] {
        case(
            format!("color_mask {mask:?}"),
            vec![
                Instr::ColorMask(mask),
                Instr::Clear(Box::new(l4([0.2, 0.4, 0.6, 0.8]))),
            ],
            &mut rng,
        );
    }
    for (x, y) in [
        (0, 0),
        (3, -2),
        (-5, 4),
        (11, 7),
        (-13, 0),
        (13, 9),
        (-100, -100),
    ] {
        case(
            format!("raster_pos {x},{y}"),
            vec![Instr::RasterPos {
                x: lit(x as f64),
                y: lit(y as f64),
            }],
            &mut rng,
        );
    }
    // Copy and read through transfer stages; texture_from with CONVOLUTION_1D.
    let mut v = scene(w, h, rng.next());
    v.extend([
        Instr::Draw {
            image: "src".into(),
        },
        scale_bias(&mut rng, ScaleBiasStage::Transfer),
        matrix(&mut rng, 1.5),
        Instr::RasterPos {
            x: lit(4.0),
            y: lit(-1.0),
        },
        Instr::Copy {
            x: Box::new(lit(-2.0)),
            y: Box::new(lit(1.0)),
            width: Box::new(lit(9.0)),
            height: Box::new(lit(6.0)),
        },
        Instr::Read {
            x: Box::new(lit(1.0)),
            y: Box::new(lit(2.0)),
            width: Box::new(lit(8.0)),
            height: Box::new(lit(5.0)),
            into: "readback".into(),
        },
    ]);
    out.push(("copy and read".into(), v));
    let mut v = scene(w, h, rng.next());
    v.extend([
        noise("row", 29, 1, rng.next()),
        kernel(&mut rng, "k1", 5, 1, Format::Rgba, 1.0),
        Instr::BindKernel {
            target: ConvTarget::Convolution1D,
            kernel: "k1".into(),
        },
        // Every target replicates; then 1D alone gets a constant border, outside [0,1] (kept
        // in float profiles, clamped by a unorm transfer format).
        Instr::ConvolutionBorder {
            mode: BorderMode::Replicate,
            color: Box::new(l4([0.1, 0.9, 0.5, 1.0])),
        },
        Instr::ConvolutionParameter {
            target: ConvTarget::Convolution1D,
            mode: Some(BorderMode::Constant),
            color: Some(Box::new(l4([1.4, -0.3, 0.5, 1.0]))),
        },
        Instr::Enable(Cap::Convolution1D, true),
        Instr::TextureFromImage {
            name: "lut".into(),
            image: "row".into(),
            dims: 1,
        },
        Instr::ReadTexture {
            texture: "lut".into(),
            into: "lut_back".into(),
        },
        Instr::Enable(Cap::Convolution1D, false),
        Instr::PixelTexture {
            texture: "lut".into(),
            env: TexEnv::Replace,
            filter: TexFilter::Linear,
            wrap: Wrap::ClampToEdge,
        },
        Instr::Enable(Cap::PixelTexture, true),
        Instr::Draw {
            image: "src".into(),
        },
    ]);
    out.push(("convolution_1d through texture_from".into(), v));
    // Accumulation buffer: every operation, negative values, the mask on RETURN.
    let mut v = scene(w, h, rng.next());
    v.extend([
        Instr::ClearAccum(Box::new(l4([0.1, -0.2, 0.3, -0.4]))),
        Instr::Accum {
            op: AccumOp::Accum,
            value: lit(rng.range(-1.0, 1.0)),
        },
        Instr::Draw {
            image: "src".into(),
        },
        Instr::Accum {
            op: AccumOp::Accum,
            value: lit(rng.range(-2.0, 2.0)),
        },
        Instr::Accum {
            op: AccumOp::Add,
            value: lit(rng.range(-0.5, 0.5)),
        },
        Instr::Accum {
            op: AccumOp::Mult,
            value: lit(rng.range(-3.0, 3.0)),
        },
        Instr::Accum {
            op: AccumOp::Return,
            value: lit(rng.range(0.5, 4.0)),
        },
        Instr::Accum {
            op: AccumOp::Load,
            value: lit(rng.range(-1.0, 1.0)),
        },
        Instr::Accum {
            op: AccumOp::Mult,
            value: lit(-1.0),
        },
        Instr::ColorMask([true, false, true, true]),
        Instr::Accum {
            op: AccumOp::Return,
            value: lit(-2.0),
        },
        Instr::Accum {
            op: AccumOp::Return,
            value: lit(rng.range(1.0, 8.0)),
        },
    ]);
    out.push(("accum".into(), v));
    out
}

/// A random border colour.
struct ConvolutionBorderColor;
impl ConvolutionBorderColor {
    fn random(rng: &mut Rng) -> [f64; 4] {
        [0; 4].map(|_| rng.unit())
    }
}

/// The fixed-point profiles every op must match exactly in.
const FIXED_PROFILES: &[&str] = &[
    "gl8",
    "gl10",
    "gl12",
    "gl16",
    "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
    "gl12,round=truncate",
    // Every slot a different width; truncation; a 32-bit accumulation buffer; 6 weight bits.
    "transfer=unorm12,table=unorm7,texcoord=unorm9,texel=unorm16,fb=unorm16,weight=6,kernel=s6.20,matrix=s3.13,accum=s32,round=truncate",
];

/// The f32-path profiles the tolerance is measured in.
const FLOAT_PROFILES: &[&str] = &[
    "f32",
    "spec",
    "f32,texcoord=unorm10,weight=8,fb=unorm12,accum=s24,round=truncate",
];

fn check(profile: &str, name: &str, instrs: Vec<Instr>) -> CrossReport {
    let p = Profile::parse(profile).unwrap();
    let r = crosscheck(&p, &prog(instrs)).unwrap_or_else(|e| panic!("{profile} {name}: {e}"));
    assert!(
        r.cpu_error.is_none(),
        "{profile} {name}: CPU error {:?}",
        r.cpu_error
    );
    r
}

fn describe(r: &CrossReport) -> String {
    serde_json::to_string_pretty(&(
        &r.images.iter().filter(|c| !c.agree).collect::<Vec<_>>(),
        &r.divergence,
        &r.gpu_error,
    ))
    .unwrap()
}

#[test]
fn every_op_is_bit_exact_in_fixed_profiles() {
    require_gpu!();
    for profile in FIXED_PROFILES {
        for (name, instrs) in op_programs(0xF1CED) {
            let r = check(profile, &name, instrs);
            assert!(r.agree, "{profile} / {name}: GPU ≠ CPU\n{}", describe(&r));
            assert!(r.images.iter().all(|c| c.max_lsb == 0.0));
        }
    }
}

#[test]
fn f32_path_is_within_the_documented_tolerance() {
    require_gpu!();
    let mut worst = [0.0f64; 4];
    let mut differing = 0u64;
    let mut total = 0u64;
    for profile in FLOAT_PROFILES {
        for (name, instrs) in op_programs(0xF10A7) {
            let p = Profile::parse(profile).unwrap();
            let program = prog(instrs);
            // Measure per channel with tolerance 0, then hold it to the documented tolerance.
            let cpu = run_in_memory(&p, &program).unwrap();
            let mut gpu = gpu_machine(&p).unwrap();
            gpu.set_write_files(false);
            gpu.run(&program)
                .unwrap_or_else(|e| panic!("{profile} {name}: {e}"));
            for name in cpu.image_names() {
                let (c, g) = (
                    cpu.host_image(&name).unwrap(),
                    gpu.host_image(&name).unwrap(),
                );
                for (a, b) in c.data.iter().zip(&g.data) {
                    total += 1;
                    let mut d = false;
                    for ch in 0..4 {
                        let e = (a[ch] - b[ch]).abs();
                        worst[ch] = worst[ch].max(e);
                        d |= e > 0.0;
                    }
                    differing += d as u64;
                }
            }
            let r = crosscheck(&p, &program).unwrap();
            assert!(
                r.agree,
                "{profile} / {name}: beyond the f32 tolerance\n{}",
                describe(&r)
            );
        }
    }
    let _ = writeln!(
        std::io::stderr(),
        "gpu_ops: f32 path, max |GPU − CPU| per channel (value units): {worst:?}; {differing} of {total} pixels differ at all; tolerance {F32_TOLERANCE:e}"
    );
    assert!(worst.iter().all(|&w| w <= F32_TOLERANCE));
}

// ---- random programs -----------------------------------------------------------------------

/// A random small program: random state (scale/bias, tables of random widths and formats,
/// kernels of random sizes, formats and border modes, matrices, pixel textures, blend modes,
/// masks, raster positions including off-screen), draws, copies, reads and accum sequences.
fn random_program(seed: u64) -> Vec<Instr> {
    let mut rng = Rng(seed);
    let (fw, fh) = (1 + rng.below(20) as u32, 1 + rng.below(16) as u32);
    let mut v = vec![
        noise("fb", fw, fh, rng.next()),
        noise(
            "a",
            1 + rng.below(18) as u32,
            1 + rng.below(14) as u32,
            rng.next(),
        ),
        noise(
            "b",
            1 + rng.below(12) as u32,
            1 + rng.below(12) as u32,
            rng.next(),
        ),
        Instr::Target("fb".into()),
        Instr::ClearAccum(Box::new(l4([0; 4].map(|_| rng.range(-1.0, 1.0))))),
    ];
    let steps = 4 + rng.below(16);
    let mut reads = 0;
    for _ in 0..steps {
        match rng.below(19) {
            0 => {
                let stage = rng.pick(&[
                    ScaleBiasStage::Transfer,
                    ScaleBiasStage::PostConvolution,
                    ScaleBiasStage::PostColorMatrix,
                ]);
                v.push(scale_bias(&mut rng, stage));
            }
            1 => {
                let target = rng.pick(&[
                    TableTarget::ColorTable,
                    TableTarget::PostConvolution,
                    TableTarget::PostColorMatrix,
                ]);
                let cap = match target {
                    TableTarget::ColorTable => Cap::ColorTable,
                    TableTarget::PostConvolution => Cap::PostConvolutionColorTable,
                    TableTarget::PostColorMatrix => Cap::PostColorMatrixColorTable,
                };
                let width = rng.pick(&[1usize, 2, 3, 16, 100, 1024]);
                let format = rng.pick(&FORMATS);
                v.push(table(&mut rng, "t", width, format));
                v.push(Instr::BindTable {
                    target,
                    table: "t".into(),
                });
                v.push(Instr::Enable(cap, rng.below(4) != 0));
            }
            2 => {
                let (kw, kh) = (1 + rng.below(5) as u32, 1 + rng.below(5) as u32);
                let format = rng.pick(&FORMATS);
                if rng.below(2) == 0 {
                    v.push(kernel(&mut rng, "k", kw, kh, format, 2.0));
                    v.push(Instr::BindKernel {
                        target: ConvTarget::Convolution2D,
                        kernel: "k".into(),
                    });
                    v.push(Instr::Enable(Cap::Convolution2D, rng.below(3) != 0));
                } else {
                    v.push(separable(&mut rng, "s", kw, kh, format, 2.0));
                    v.push(Instr::BindKernel {
                        target: ConvTarget::Separable2D,
                        kernel: "s".into(),
                    });
                    v.push(Instr::Enable(Cap::Separable2D, rng.below(3) != 0));
                }
                let mode = rng.pick(&[
                    BorderMode::Reduce,
                    BorderMode::Constant,
                    BorderMode::Replicate,
                ]);
                v.push(Instr::ConvolutionBorder {
                    mode,
                    color: Box::new(l4([0; 4].map(|_| rng.unit()))),
                });
            }
            3 => v.push(matrix(&mut rng, 2.5)),
            4 => {
                let dims = 1 + rng.below(3) as u8;
                let size = [
                    1 + rng.below(7) as u32,
                    if dims > 1 { 1 + rng.below(7) as u32 } else { 1 },
                    if dims > 2 { 1 + rng.below(4) as u32 } else { 1 },
                ];
                let format = rng.pick(&FORMATS);
                v.push(texture(&mut rng, "tex", dims, size, format));
                v.push(Instr::PixelTexture {
                    texture: "tex".into(),
                    env: rng.pick(&[TexEnv::Replace, TexEnv::Modulate, TexEnv::Add]),
                    filter: rng.pick(&[TexFilter::Nearest, TexFilter::Linear]),
                    wrap: rng.pick(&[Wrap::ClampToEdge, Wrap::Repeat]),
                });
                v.push(Instr::Enable(Cap::PixelTexture, rng.below(3) != 0));
            }
            5 => {
                let src = rng.pick(&FACTORS);
                let dst = rng.pick(&FACTORS[..14]);
                v.push(Instr::BlendFunc { src, dst });
                v.push(Instr::BlendEquation(rng.pick(&EQUATIONS)));
                v.push(Instr::BlendColor(Box::new(l4([0; 4].map(|_| rng.unit())))));
                v.push(Instr::Enable(Cap::Blend, rng.below(3) != 0));
            }
            6 => v.push(Instr::ColorMask([0; 4].map(|_| rng.below(4) != 0))),
            7 => v.push(Instr::RasterPos {
                x: lit(rng.range(-25.0, 25.0).round()),
                y: lit(rng.range(-20.0, 20.0).round()),
            }),
            8 | 9 | 16 => v.push(Instr::Draw {
                image: rng.pick(&["a", "b"]).into(),
            }),
            10 => v.push(Instr::Copy {
                x: Box::new(lit(rng.range(-5.0, fw as f64).round())),
                y: Box::new(lit(rng.range(-5.0, fh as f64).round())),
                width: Box::new(lit(rng.below(15) as f64)),
                height: Box::new(lit(rng.below(15) as f64)),
            }),
            11 => {
                let (x, y) = (rng.below(fw as usize), rng.below(fh as usize));
                let (w, h) = (
                    1 + rng.below(fw as usize - x),
                    1 + rng.below(fh as usize - y),
                );
                reads += 1;
                v.push(Instr::Read {
                    x: Box::new(lit(x as f64)),
                    y: Box::new(lit(y as f64)),
                    width: Box::new(lit(w as f64)),
                    height: Box::new(lit(h as f64)),
                    into: format!("read{reads}"),
                });
            }
            12 | 13 => {
                let op = rng.pick(&[
                    AccumOp::Load,
                    AccumOp::Accum,
                    AccumOp::Add,
                    AccumOp::Mult,
                    AccumOp::Return,
                ]);
                v.push(Instr::Accum {
                    op,
                    value: lit(rng.range(-3.0, 3.0)),
                });
            }
            14 => {
                v.push(Instr::HistogramParams {
                    width: lit(1.0 + rng.below(64) as f64),
                    sink: rng.below(4) == 0,
                });
                v.push(Instr::Enable(Cap::Histogram, rng.below(2) == 0));
                v.push(Instr::Enable(Cap::Minmax, rng.below(2) == 0));
            }
            15 => v.push(Instr::Clear(Box::new(l4([0; 4].map(|_| rng.unit()))))),
            18 => {
                let c = rng.below(4);
                let n = rng.pick(&[1usize, 2, 3, 64, 256]);
                v.push(pixel_map(&mut rng, c, n));
                v.push(Instr::MapColor(rng.below(3) != 0));
            }
            17 => {
                for cap in [
                    Cap::ColorTable,
                    Cap::Convolution2D,
                    Cap::Separable2D,
                    Cap::PixelTexture,
                    Cap::Blend,
                    Cap::Histogram,
                ] {
                    if rng.below(2) == 0 {
                        v.push(Instr::Enable(cap, false));
                    }
                }
            }
            _ => unreachable!(),
        }
    }
    v.push(Instr::Draw { image: "a".into() });
    v
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 48,
        failure_persistence: Some(Box::new(proptest::test_runner::FileFailurePersistence::WithSource("proptest-regressions"))),
        .. ProptestConfig::default()
    })]

    #[test]
    fn random_programs_are_bit_exact_in_fixed_profiles(seed in any::<u64>(), pi in 0..FIXED_PROFILES.len()) {
        if !have_gpu() {
            return Ok(());
        }
        let profile = FIXED_PROFILES[pi];
        let p = Profile::parse(profile).unwrap();
        let instrs = random_program(seed);
        let r = crosscheck(&p, &prog(instrs.clone())).unwrap();
        prop_assert!(r.agree, "{} seed {}: {}\n{:#?}", profile, seed, describe(&r), instrs);
    }

    #[test]
    fn random_programs_are_within_tolerance_in_f32_profiles(seed in any::<u64>(), pi in 0..FLOAT_PROFILES.len()) {
        if !have_gpu() {
            return Ok(());
        }
        let profile = FLOAT_PROFILES[pi];
        let p = Profile::parse(profile).unwrap();
        let instrs = random_program(seed);
        let r = crosscheck(&p, &prog(instrs.clone())).unwrap();
        prop_assert!(r.agree, "{} seed {}: {}\n{:#?}", profile, seed, describe(&r), instrs);
    }
}

// ---- the comparator itself -------------------------------------------------------------------

/// One altered value in any channel of any pixel is found, with the instruction that made it.
#[test]
fn crosscheck_finds_one_altered_value_in_each_channel() {
    require_gpu!();
    for profile in ["gl8", "gl16", "f32"] {
        let p = Profile::parse(profile).unwrap();
        let mut rng = Rng(99);
        let mut instrs = scene(9, 7, 5);
        instrs.push(scale_bias(&mut rng, ScaleBiasStage::Transfer)); // 3
        instrs.push(Instr::Draw {
            image: "src".into(),
        }); // 4: calls 0 (transfer) and 1 (rasterize)
        instrs.push(Instr::RasterPos {
            x: lit(3.0),
            y: lit(2.0),
        }); // 5
        instrs.push(Instr::Draw {
            image: "src".into(),
        }); // 6: calls 2 and 3, covering x ≥ 3, y ≥ 2
        let program = prog(instrs);
        let clean = crosscheck(&p, &program).unwrap();
        assert!(clean.agree, "{profile}: {}", describe(&clean));
        for channel in 0..4 {
            // Call 3: the second draw's fragments; pixel 9·2 + 4 = (4, 2).
            let fault = Fault {
                call: 3,
                pixel: 22,
                channel,
            };
            let r = crosscheck_with(
                &p,
                &program,
                &CrossOptions {
                    fault: Some(fault),
                    ..CrossOptions::default()
                },
            )
            .unwrap();
            assert!(
                !r.agree,
                "{profile} channel {channel}: the altered value was not found"
            );
            let fb = r.images.iter().find(|c| c.image == "fb").unwrap();
            assert_eq!(fb.differing_pixels, 1, "{profile} channel {channel}");
            let first = fb.first_difference.as_ref().unwrap();
            assert_eq!((first.x, first.y), (4, 2));
            for c in 0..4 {
                assert_eq!(
                    first.cpu[c] != first.gpu[c],
                    c == channel,
                    "{profile}: {first:?}"
                );
            }
            let d = r.divergence.as_ref().expect("a divergence");
            let text = r.summary();
            assert!(
                text.contains("DIFFER") && text.contains("after instruction 6 (line 7, draw)"),
                "{text}"
            );
            assert_eq!(
                (d.index, d.line, d.instruction, d.image.as_str()),
                (6, 7, "draw", "fb"),
                "{profile}"
            );
            assert!(fb.max_lsb > 0.0);
            if profile.starts_with("gl") {
                assert_eq!(fb.max_codes, Some(1.0));
            }
        }
        // A fault in the first draw's transfer output, at a pixel the second draw leaves alone,
        // shows up after instruction 4.
        let r = crosscheck_with(
            &p,
            &program,
            &CrossOptions {
                fault: Some(Fault {
                    call: 0,
                    pixel: 0,
                    channel: 2,
                }),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.divergence.as_ref().map(|d| d.index), Some(4), "{profile}");
    }
}

/// The comparison of two machines finds a perturbed value in any channel (no GPU needed).
#[test]
fn compare_machines_finds_a_perturbed_copy() {
    let p = Profile::gl8();
    let program = prog({
        let mut v = scene(6, 5, 3);
        v.push(Instr::Draw {
            image: "src".into(),
        });
        v
    });
    let reference = run_in_memory(&p, &program).unwrap();
    for channel in 0..4 {
        for pixel in [0usize, 17, 29] {
            let mut other = run_in_memory(&p, &program).unwrap();
            if let AnyMachine::Fixed(m) = &mut other {
                let v = &mut m.images.get_mut("fb").unwrap().data[pixel][channel];
                *v = if *v > 0 { *v - 1 } else { *v + 1 };
            }
            let checks = compare_machines(&reference, &other, 0.0);
            let fb = checks.iter().find(|c| c.image == "fb").unwrap();
            assert!(
                !fb.agree && fb.differing_pixels == 1,
                "channel {channel} pixel {pixel}"
            );
            let f = fb.first_difference.as_ref().unwrap();
            assert_eq!((f.x as usize, f.y as usize), (pixel % 6, pixel / 6));
            assert_eq!(fb.max_codes, Some(1.0));
            assert!(checks.iter().filter(|c| c.image != "fb").all(|c| c.agree));
        }
    }
}

#[test]
fn f64_profiles_are_refused_with_a_reason() {
    let e = gpu_machine(&Profile::ideal())
        .err()
        .expect("ideal must be refused");
    assert!(e.contains("f64") && e.contains("CPU"), "{e}");
    let e = crosscheck(&Profile::ideal(), &prog(vec![])).unwrap_err();
    assert!(e.contains("f64"), "{e}");
}

/// Names the adapter the other tests here run on, and holds it to `WGPU_BACKEND` when that is set
/// (CI runs this file once on Vulkan and once on GL).
#[test]
fn the_adapter_is_on_the_backend_asked_for() {
    require_gpu!();
    let r = WgpuExecutor::new().unwrap().adapter_report();
    let _ = writeln!(
        std::io::stderr(),
        "gpu_ops: adapter {} ({}, {}, driver {}; backend chosen by {})",
        r.name,
        r.backend,
        r.device_type,
        r.driver,
        r.chosen_by
    );
    if let Ok(want) = std::env::var("WGPU_BACKEND") {
        let names = |b: &str| -> &'static str {
            match b.trim() {
                "vulkan" | "vk" => "vulkan",
                "opengl" | "gles" | "gl" => "gl",
                "metal" | "mtl" => "metal",
                "dx12" | "d3d12" => "dx12",
                _ => "?",
            }
        };
        assert!(
            want.to_lowercase()
                .split(',')
                .any(|b| names(b) == r.backend),
            "WGPU_BACKEND={want} but the adapter is on {}",
            r.backend
        );
    }
}

/// The wide integers of wide.wgsl against Rust's i64/i128, on cases pixel tests rarely reach.
#[test]
fn wide_integers_match_rust_on_the_device() {
    require_gpu!();
    WgpuExecutor::new()
        .unwrap()
        .selftest(20_000, 0x5EED)
        .unwrap();
}

#[test]
fn shaders_validate_without_a_gpu() {
    fixedpipe::backend::wgpu::shaders::validate_all().unwrap();
}

// ---- larger images and timings ---------------------------------------------------------------

/// A 512² draw through most of the pipeline, on both backends: equal, and timed (printed).
#[test]
fn draw_512_squared_matches_and_is_timed() {
    require_gpu!();
    let mut rng = Rng(512);
    let mut v = scene(512, 512, 7);
    v.extend([
        scale_bias(&mut rng, ScaleBiasStage::Transfer),
        table(&mut rng, "t", 256, Format::Rgba),
        Instr::BindTable {
            target: TableTarget::ColorTable,
            table: "t".into(),
        },
        Instr::Enable(Cap::ColorTable, true),
        kernel(&mut rng, "k", 3, 3, Format::Rgba, 0.5),
        Instr::BindKernel {
            target: ConvTarget::Convolution2D,
            kernel: "k".into(),
        },
        Instr::ConvolutionBorder {
            mode: BorderMode::Replicate,
            color: Box::new(l4([0.0; 4])),
        },
        Instr::Enable(Cap::Convolution2D, true),
        matrix(&mut rng, 1.0),
        Instr::BlendFunc {
            src: BlendFactor::SrcAlpha,
            dst: BlendFactor::OneMinusSrcAlpha,
        },
        Instr::Enable(Cap::Blend, true),
    ]);
    for _ in 0..4 {
        v.push(Instr::Draw {
            image: "src".into(),
        });
    }
    let adapter = WgpuExecutor::new().unwrap().adapter_info();
    for profile in ["gl8", "gl16", "f32"] {
        let r = check(profile, "512²", v.clone());
        assert!(r.agree, "{profile}: {}", describe(&r));
        // The first GPU run includes compiling the shaders; time a second, warm one.
        let r = check(profile, "512²", v.clone());
        let _ = writeln!(
            std::io::stderr(),
            "gpu_ops: 512² draw ({profile}, scale/bias → table → 3×3 convolution → matrix → blend), per draw: CPU {:.1} ms, GPU {:.1} ms on {adapter}",
            r.cpu_seconds * 1e3 / 4.0,
            r.gpu_seconds * 1e3 / 4.0
        );
    }
}

/// Kernels at the size limit, big textures and wide tables, where the wide arithmetic matters.
#[test]
fn limits_of_sizes_are_bit_exact() {
    require_gpu!();
    let mut rng = Rng(31);
    for profile in [
        "gl8",
        "gl16",
        "transfer=unorm12,table=unorm7,texcoord=unorm9,texel=unorm16,fb=unorm16,weight=6,kernel=s6.20,matrix=s3.13,accum=s32,round=truncate",
    ] {
        let cases: Vec<Vec<Instr>> = vec![
            vec![
                kernel(&mut rng, "k", 31, 3, Format::Rgba, 0.1),
                Instr::BindKernel {
                    target: ConvTarget::Convolution2D,
                    kernel: "k".into(),
                },
                Instr::ConvolutionBorder {
                    mode: BorderMode::Replicate,
                    color: Box::new(l4([0.0; 4])),
                },
                Instr::Enable(Cap::Convolution2D, true),
                Instr::ScaleBias {
                    stage: ScaleBiasStage::PostConvolution,
                    scale: Box::new(some4([1.0; 4])),
                    bias: Box::new(some4([0.5; 4])),
                },
            ],
            vec![
                separable(&mut rng, "s", 31, 31, Format::Rgba, 1.0),
                Instr::BindKernel {
                    target: ConvTarget::Separable2D,
                    kernel: "s".into(),
                },
                Instr::ConvolutionBorder {
                    mode: BorderMode::Constant,
                    color: Box::new(l4([0.3; 4])),
                },
                Instr::Enable(Cap::Separable2D, true),
                Instr::ScaleBias {
                    stage: ScaleBiasStage::PostConvolution,
                    scale: Box::new(some4([0.01; 4])),
                    bias: Box::new(some4([0.5; 4])),
                },
            ],
            vec![
                texture(&mut rng, "tex", 1, [4096, 1, 1], Format::Rgba),
                Instr::PixelTexture {
                    texture: "tex".into(),
                    env: TexEnv::Modulate,
                    filter: TexFilter::Linear,
                    wrap: Wrap::Repeat,
                },
                Instr::Enable(Cap::PixelTexture, true),
            ],
            vec![
                texture(&mut rng, "tex", 2, [300, 200, 1], Format::LuminanceAlpha),
                Instr::PixelTexture {
                    texture: "tex".into(),
                    env: TexEnv::Replace,
                    filter: TexFilter::Linear,
                    wrap: Wrap::ClampToEdge,
                },
                Instr::Enable(Cap::PixelTexture, true),
            ],
            vec![
                texture(&mut rng, "tex", 3, [40, 30, 20], Format::Rgb),
                Instr::PixelTexture {
                    texture: "tex".into(),
                    env: TexEnv::Add,
                    filter: TexFilter::Linear,
                    wrap: Wrap::Repeat,
                },
                Instr::Enable(Cap::PixelTexture, true),
            ],
            vec![
                table(&mut rng, "t", 4096, Format::Intensity),
                Instr::BindTable {
                    target: TableTarget::ColorTable,
                    table: "t".into(),
                },
                Instr::Enable(Cap::ColorTable, true),
                Instr::HistogramParams {
                    width: lit(4096.0),
                    sink: false,
                },
                Instr::Enable(Cap::Histogram, true),
            ],
        ];
        for (k, state) in cases.into_iter().enumerate() {
            let mut v = scene(64, 48, rng.next());
            v.extend(state);
            v.push(Instr::Draw {
                image: "src".into(),
            });
            let r = check(profile, &format!("case {k}"), v);
            assert!(r.agree, "{profile} case {k}: {}", describe(&r));
        }
    }
}
