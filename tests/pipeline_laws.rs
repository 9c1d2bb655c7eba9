//! Algebraic laws of the pipeline that must hold in every profile, as property tests,
//! plus an independent f64 implementation that `ideal` must agree with.

use fixedpipe::precision::Profile;
use fixedpipe::vm::expr::Expr;
use fixedpipe::vm::instr::*;
use fixedpipe::vm::run::{AnyMachine, run_in_memory};
use proptest::prelude::*;

fn lit(v: f64) -> Expr {
    Expr::Lit(v)
}
fn l4(v: [f64; 4]) -> [Expr; 4] {
    v.map(lit)
}
fn prog(instrs: Vec<Instr>) -> Program {
    fixedpipe::testing::program_of(instrs)
}

const PROFILES: &[&str] = &["gl8", "gl10", "gl12", "gl16", "spec", "f32", "ideal"];

/// An image given as a list of RGBA values in [0,1], defined through a 1-row texture-free path:
/// a constant-free way is to load it as a table-less "list" image — we build it with a
/// `Texture`-free trick: one `Image` per pixel would be slow, so images come from `Noise`.
fn src_image(w: u32, h: u32, seed: u64) -> Instr {
    Instr::Image {
        name: "src".into(),
        width: Box::new(lit(w as f64)),
        height: Box::new(lit(h as f64)),
        source: Box::new(ImageSource::Noise { seed }),
    }
}

fn fb(w: u32, h: u32) -> Vec<Instr> {
    vec![
        Instr::Image {
            name: "fb".into(),
            width: Box::new(lit(w as f64)),
            height: Box::new(lit(h as f64)),
            source: Box::new(ImageSource::Constant(l4([0.0; 4]))),
        },
        Instr::Target("fb".into()),
    ]
}

fn run(profile: &str, instrs: Vec<Instr>) -> AnyMachine {
    let p = Profile::parse(profile).unwrap();
    run_in_memory(&p, &prog(instrs)).unwrap_or_else(|e| panic!("{profile}: {e}"))
}

fn out(m: &AnyMachine) -> Vec<[f64; 4]> {
    m.host_image("fb").unwrap().data
}

/// Draws `src` with the given state instructions in between.
fn draw_with(profile: &str, w: u32, h: u32, seed: u64, state: Vec<Instr>) -> Vec<[f64; 4]> {
    let mut v = vec![src_image(w, h, seed)];
    v.extend(fb(w, h));
    v.extend(state);
    v.push(Instr::Draw {
        image: "src".into(),
    });
    out(&run(profile, v))
}

fn identity_matrix() -> [[Expr; 4]; 4] {
    let mut m: [[Expr; 4]; 4] = Default::default();
    for r in 0..4 {
        for c in 0..4 {
            m[r][c] = lit(if r == c { 1.0 } else { 0.0 });
        }
    }
    m
}

fn some4(v: [f64; 4]) -> [Option<Expr>; 4] {
    v.map(|x| Some(lit(x)))
}

fn table(name: &str, w: usize, f: impl Fn(f64) -> f64) -> Instr {
    let entries = (0..w)
        .map(|k| {
            let x = if w == 1 {
                0.0
            } else {
                k as f64 / (w - 1) as f64
            };
            vec![lit(f(x)), lit(f(x)), lit(f(x)), lit(f(x))]
        })
        .collect();
    Instr::Table {
        name: name.into(),
        width: Box::new(lit(w as f64)),
        format: Format::Rgba,
        body: Body::List(entries),
        scale: Box::new(l4([1.0; 4])),
        bias: Box::new(l4([0.0; 4])),
    }
}

fn kernel(name: &str, w: u32, h: u32, taps: &[f64]) -> Instr {
    Instr::Kernel {
        name: name.into(),
        width: Box::new(lit(w as f64)),
        height: Box::new(lit(h as f64)),
        format: Format::Luminance,
        body: Body::List(taps.iter().map(|&t| vec![lit(t)]).collect()),
        scale: Box::new(l4([1.0; 4])),
        bias: Box::new(l4([0.0; 4])),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]

    /// Disabled stages (with non-trivial state bound) and identity stages change nothing.
    #[test]
    fn disabled_and_identity_stages_change_nothing(w in 1u32..9, h in 1u32..9, seed in any::<u64>(), pi in 0..PROFILES.len()) {
        let p = PROFILES[pi];
        let plain = draw_with(p, w, h, seed, vec![]);
        let state = vec![
            // Identity scale/bias, identity matrix, post-stage identities.
            Instr::ScaleBias { stage: ScaleBiasStage::Transfer, scale: Box::new(some4([1.0; 4])), bias: Box::new(some4([0.0; 4])) },
            Instr::ScaleBias { stage: ScaleBiasStage::PostConvolution, scale: Box::new(some4([1.0; 4])), bias: Box::new(some4([0.0; 4])) },
            Instr::ColorMatrix(Box::new(identity_matrix())),
            // Non-identity tables and kernels bound but disabled.
            table("sq", 16, |x| x * x),
            Instr::BindTable { target: TableTarget::ColorTable, table: "sq".into() },
            Instr::BindTable { target: TableTarget::PostColorMatrix, table: "sq".into() },
            kernel("k", 3, 3, &[0.1; 9]),
            Instr::BindKernel { target: ConvTarget::Convolution2D, kernel: "k".into() },
            Instr::Enable(Cap::ColorTable, false),
            Instr::Enable(Cap::Convolution2D, false),
            // Histogram and minmax without sink observe only.
            Instr::HistogramParams { width: lit(8.0), sink: false },
            Instr::Enable(Cap::Histogram, true),
            Instr::Enable(Cap::Minmax, true),
            // Blending ONE, ZERO, ADD is the identity on the source.
            Instr::BlendFunc { src: BlendFactor::One, dst: BlendFactor::Zero },
            Instr::Enable(Cap::Blend, true),
        ];
        let with = draw_with(p, w, h, seed, state);
        prop_assert_eq!(plain, with);
    }

    /// A delta kernel is the identity in every border mode (REDUCE: on the shrunken window).
    #[test]
    fn delta_kernel_is_identity(w in 3u32..10, h in 3u32..10, seed in any::<u64>(), pi in 0..PROFILES.len(), kw in 1u32..4, kh in 1u32..4) {
        let p = PROFILES[pi];
        let (kw, kh) = (2 * kw - 1, 2 * kh - 1);
        let mut taps = vec![0.0; (kw * kh) as usize];
        taps[((kh / 2) * kw + kw / 2) as usize] = 1.0;
        let plain = draw_with(p, w, h, seed, vec![]);
        for mode in [BorderMode::Constant, BorderMode::Replicate, BorderMode::Reduce] {
            let state = vec![
                kernel("d", kw, kh, &taps),
                Instr::BindKernel { target: ConvTarget::Convolution2D, kernel: "d".into() },
                Instr::ConvolutionBorder { mode, color: Box::new(l4([0.3, 0.6, 0.9, 1.0])) },
                Instr::Enable(Cap::Convolution2D, true),
            ];
            let with = draw_with(p, w, h, seed, state);
            if mode == BorderMode::Reduce {
                // Output (i,j) = source (i + cx, j + cy), drawn at the raster position (0,0).
                let (ow, oh) = ((w + 1).saturating_sub(kw), (h + 1).saturating_sub(kh));
                if ow == 0 || oh == 0 { continue; }
                for j in 0..oh {
                    for i in 0..ow {
                        let o = with[(j * w + i) as usize];
                        let s = plain[((j + kh / 2) * w + i + kw / 2) as usize];
                        prop_assert_eq!(o, s, "{} reduce at ({},{})", p, i, j);
                    }
                }
            } else {
                prop_assert_eq!(&plain, &with, "{} {:?}", p, mode);
            }
        }
    }

    /// A separable filter equals the 2D filter of its outer product: exactly in `ideal` (up to
    /// f64 summation order, 1e-12) and within ½ LSB + the kernel's coefficient rounding in fixed
    /// profiles (the 2D filter's taps are rounded products; the separable one rounds only once).
    #[test]
    fn separable_equals_outer_product(w in 2u32..9, h in 2u32..9, seed in any::<u64>(), pi in 0..PROFILES.len(),
                                      row in prop::collection::vec(-0.5f64..0.5, 1..4), col in prop::collection::vec(-0.5f64..0.5, 1..4)) {
        let p = PROFILES[pi];
        let outer: Vec<f64> = col.iter().flat_map(|c| row.iter().map(move |r| r * c)).collect();
        let sep = Instr::Separable {
            name: "s".into(),
            width: Box::new(lit(row.len() as f64)),
            height: Box::new(lit(col.len() as f64)),
            format: Format::Rgba,
            row: Box::new(Body::List(row.iter().map(|&t| vec![lit(t); 4]).collect())),
            column: Box::new(Body::List(col.iter().map(|&t| vec![lit(t); 4]).collect())),
            scale: Box::new(l4([1.0; 4])),
            bias: Box::new(l4([0.0; 4])),
        };
        // Bias the image so negative taps do not clamp everything: post-convolution bias ½.
        let post = Instr::ScaleBias { stage: ScaleBiasStage::PostConvolution, scale: Box::new(some4([1.0; 4])), bias: Box::new(some4([0.5; 4])) };
        let a = draw_with(p, w, h, seed, vec![sep, Instr::BindKernel { target: ConvTarget::Separable2D, kernel: "s".into() },
            Instr::ConvolutionBorder { mode: BorderMode::Replicate, color: Box::new(l4([0.0; 4])) }, Instr::Enable(Cap::Separable2D, true), post.clone()]);
        let full = Instr::Kernel {
            name: "f".into(), width: Box::new(lit(row.len() as f64)), height: Box::new(lit(col.len() as f64)), format: Format::Rgba,
            body: Body::List(outer.iter().map(|&t| vec![lit(t); 4]).collect()), scale: Box::new(l4([1.0; 4])), bias: Box::new(l4([0.0; 4])),
        };
        let b = draw_with(p, w, h, seed, vec![full, Instr::BindKernel { target: ConvTarget::Convolution2D, kernel: "f".into() },
            Instr::ConvolutionBorder { mode: BorderMode::Replicate, color: Box::new(l4([0.0; 4])) }, Instr::Enable(Cap::Convolution2D, true), post]);
        let prof = Profile::parse(p).unwrap();
        let bound = match (prof.transfer, prof.kernel) {
            (fixedpipe::precision::Format::Unorm(n), fixedpipe::precision::CoefFormat::Fixed { frac_bits, .. }) => {
                // Two roundings of the convolution (½ LSB each) and the post-convolution stage
                // (½ LSB each), plus Σ|tap rounding| ≤ taps·2^−(F+1) times the largest input 1.
                let lsb = 1.0 / ((1u64 << n) - 1) as f64;
                2.0 * lsb + outer.len() as f64 * 0.5f64.powi(frac_bits as i32 + 1) + 1e-12
            }
            _ => {
                let fb_lsb = match prof.fb { fixedpipe::precision::Format::Unorm(n) => 1.0 / ((1u64 << n) - 1) as f64, _ => 0.0 };
                let eps = if prof.name == "ideal" { 1e-12 } else { 1e-5 };
                fb_lsb + eps
            }
        };
        for (x, y) in a.iter().zip(&b) {
            for c in 0..4 {
                prop_assert!((x[c] - y[c]).abs() <= bound, "{}: {} vs {} (bound {})", p, x[c], y[c], bound);
            }
        }
    }

    /// Every output value lies in [0,1] in every profile (GL's final clamp and clamped blending),
    /// whatever the state does in between.
    #[test]
    fn outputs_stay_in_unit_interval(w in 1u32..8, h in 1u32..8, seed in any::<u64>(), pi in 0..PROFILES.len(),
                                     s in -4.0f64..4.0, b in -2.0f64..2.0, m in prop::collection::vec(-3.0f64..3.0, 16)) {
        let p = PROFILES[pi];
        let mut cm: [[Expr; 4]; 4] = Default::default();
        for r in 0..4 { for c in 0..4 { cm[r][c] = lit(m[r * 4 + c]); } }
        let o = draw_with(p, w, h, seed, vec![
            Instr::ScaleBias { stage: ScaleBiasStage::Transfer, scale: Box::new(some4([s; 4])), bias: Box::new(some4([b; 4])) },
            Instr::ColorMatrix(Box::new(cm)),
            Instr::BlendFunc { src: BlendFactor::One, dst: BlendFactor::One },
            Instr::Enable(Cap::Blend, true),
        ]);
        prop_assert!(o.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
    }

    /// 1 thread and 2 threads give identical bytes, for a program using every stage.
    #[test]
    fn thread_count_does_not_change_output(w in 1u32..24, h in 1u32..24, seed in any::<u64>(), pi in 0..PROFILES.len()) {
        let p = PROFILES[pi];
        let instrs = || {
            let mut v = vec![src_image(w, h, seed)];
            v.extend(fb(w, h));
            v.extend([
                Instr::ScaleBias { stage: ScaleBiasStage::Transfer, scale: Box::new(some4([0.9; 4])), bias: Box::new(some4([0.05; 4])) },
                table("sq", 64, |x| x.sqrt()),
                Instr::BindTable { target: TableTarget::ColorTable, table: "sq".into() },
                Instr::Enable(Cap::ColorTable, true),
                kernel("k", 3, 3, &[0.05, 0.1, 0.05, 0.1, 0.4, 0.1, 0.05, 0.1, 0.05]),
                Instr::BindKernel { target: ConvTarget::Convolution2D, kernel: "k".into() },
                Instr::ConvolutionBorder { mode: BorderMode::Replicate, color: Box::new(l4([0.0; 4])) },
                Instr::Enable(Cap::Convolution2D, true),
                Instr::HistogramParams { width: lit(16.0), sink: false },
                Instr::Enable(Cap::Histogram, true),
                Instr::Enable(Cap::Minmax, true),
                Instr::BlendFunc { src: BlendFactor::SrcAlpha, dst: BlendFactor::OneMinusSrcAlpha },
                Instr::Enable(Cap::Blend, true),
                Instr::Draw { image: "src".into() },
                Instr::RasterPos { x: lit(1.0), y: lit(-1.0) },
                Instr::Draw { image: "src".into() },
                Instr::ClearAccum(Box::new(l4([0.0; 4]))),
                Instr::Accum { op: AccumOp::Accum, value: lit(0.5) },
                Instr::Accum { op: AccumOp::Return, value: lit(1.5) },
            ]);
            v
        };
        let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
        let a = pool(1).install(|| run(p, instrs()));
        let b = pool(2).install(|| run(p, instrs()));
        prop_assert_eq!(out(&a), out(&b));
        prop_assert_eq!(a.histogram(), b.histogram());
        prop_assert_eq!(a.minmax(), b.minmax());
    }
}

/// An identity ramp table of width 2ᴺ is the identity in unormN.
#[test]
fn identity_ramp_table_of_width_2_pow_n() {
    for n in [4u32, 8, 10, 12] {
        let p = format!(
            "gl8,transfer=unorm{n},table=unorm{n},fb=unorm{n},texcoord=unorm{n},texel=unorm{n}"
        );
        let w = 1usize << n;
        let plain = draw_with(&p, 64, 64, 7, vec![]);
        let with = draw_with(
            &p,
            64,
            64,
            7,
            vec![
                table("ramp", w, |x| x),
                Instr::BindTable {
                    target: TableTarget::ColorTable,
                    table: "ramp".into(),
                },
                Instr::Enable(Cap::ColorTable, true),
            ],
        );
        assert_eq!(plain, with, "unorm{n}");
        // And one entry short of 2ᴺ it is not: the comparison can fail.
        let short = draw_with(
            &p,
            64,
            64,
            7,
            vec![
                table("ramp", w - 1, |x| x),
                Instr::BindTable {
                    target: TableTarget::ColorTable,
                    table: "ramp".into(),
                },
                Instr::Enable(Cap::ColorTable, true),
            ],
        );
        assert_ne!(plain, short, "unorm{n}");
    }
}

/// An independent, straightforward f64 model of the transfer pipeline and a REPLACE store,
/// written from the spec without any of the VM's code, for `ideal` to agree with.
mod naive {
    pub struct State {
        pub scale: [f64; 4],
        pub bias: [f64; 4],
        pub table: Vec<f64>,
        pub kernel: (usize, usize, Vec<f64>),
        pub post_conv_bias: f64,
        pub matrix: [[f64; 4]; 4],
        pub post_cm_scale: f64,
        pub post_table: Vec<f64>,
    }
    fn lookup(t: &[f64], v: f64) -> f64 {
        let i = (v.clamp(0.0, 1.0) * (t.len() - 1) as f64 + 0.5).floor() as usize;
        t[i]
    }
    pub fn run(img: &[[f64; 4]], w: usize, h: usize, s: &State) -> Vec<[f64; 4]> {
        let a: Vec<[f64; 4]> = img
            .iter()
            .map(|p| {
                let mut q = [0.0; 4];
                for c in 0..4 {
                    q[c] = lookup(&s.table, p[c] * s.scale[c] + s.bias[c]);
                }
                q
            })
            .collect();
        let (kw, kh, k) = &s.kernel;
        let mut out = vec![[0.0; 4]; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = [0.0; 4];
                for m in 0..*kh {
                    for n in 0..*kw {
                        let sx =
                            (x as i64 + n as i64 - (kw / 2) as i64).clamp(0, w as i64 - 1) as usize;
                        let sy =
                            (y as i64 + m as i64 - (kh / 2) as i64).clamp(0, h as i64 - 1) as usize;
                        for c in 0..3 {
                            acc[c] += k[m * kw + n] * a[sy * w + sx][c];
                        }
                    }
                }
                acc[3] = a[y * w + x][3];
                let mut v = [0.0; 4];
                for c in 0..3 {
                    acc[c] += s.post_conv_bias;
                }
                for r in 0..4 {
                    v[r] = (0..4).map(|c| s.matrix[r][c] * acc[c]).sum::<f64>() * s.post_cm_scale;
                    v[r] = lookup(&s.post_table, v[r]).clamp(0.0, 1.0);
                }
                out[y * w + x] = v;
            }
        }
        out
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, .. ProptestConfig::default() })]
    #[test]
    fn ideal_agrees_with_a_naive_f64_pipeline(w in 1usize..8, h in 1usize..8, seed in any::<u64>(),
        scale in prop::array::uniform4(-2.0f64..2.0), bias in prop::array::uniform4(-1.0f64..1.0),
        tw in 1usize..40, kw in 1usize..4, kh in 1usize..4, taps in prop::collection::vec(-1.0f64..1.0, 9),
        pcb in -0.5f64..0.5, m in prop::collection::vec(-1.5f64..1.5, 16), pcms in 0.1f64..2.0, ptw in 1usize..20) {
        let kw = 2 * kw - 1;
        let kh = 2 * kh - 1;
        let k: Vec<f64> = (0..kw * kh).map(|i| taps[i % 9]).collect();
        let tf = |x: f64| (x * 3.0).sin() * 0.5 + 0.5;
        let tbl: Vec<f64> = (0..tw).map(|i| tf(if tw == 1 { 0.0 } else { i as f64 / (tw - 1) as f64 })).collect();
        let ptf = |x: f64| x * x;
        let ptbl: Vec<f64> = (0..ptw).map(|i| ptf(if ptw == 1 { 0.0 } else { i as f64 / (ptw - 1) as f64 })).collect();
        let mut mm = [[0.0; 4]; 4];
        let mut cm: [[Expr; 4]; 4] = Default::default();
        for r in 0..4 { for c in 0..4 { mm[r][c] = m[r * 4 + c]; cm[r][c] = lit(m[r * 4 + c]); } }
        let machine = {
            let mut v = vec![src_image(w as u32, h as u32, seed)];
            v.extend(fb(w as u32, h as u32));
            v.extend([
                Instr::ScaleBias { stage: ScaleBiasStage::Transfer, scale: Box::new(scale.map(|x| Some(lit(x)))), bias: Box::new(bias.map(|x| Some(lit(x)))) },
                table("t", tw, tf),
                Instr::BindTable { target: TableTarget::ColorTable, table: "t".into() },
                Instr::Enable(Cap::ColorTable, true),
                kernel("k", kw as u32, kh as u32, &k),
                Instr::BindKernel { target: ConvTarget::Convolution2D, kernel: "k".into() },
                Instr::ConvolutionBorder { mode: BorderMode::Replicate, color: Box::new(l4([0.0; 4])) },
                Instr::Enable(Cap::Convolution2D, true),
                Instr::ScaleBias { stage: ScaleBiasStage::PostConvolution, scale: Box::new([None, None, None, None]), bias: Box::new([Some(lit(pcb)), Some(lit(pcb)), Some(lit(pcb)), None]) },
                Instr::ColorMatrix(Box::new(cm)),
                Instr::ScaleBias { stage: ScaleBiasStage::PostColorMatrix, scale: Box::new(some4([pcms; 4])), bias: Box::new(some4([0.0; 4])) },
                table("p", ptw, ptf),
                Instr::BindTable { target: TableTarget::PostColorMatrix, table: "p".into() },
                Instr::Enable(Cap::PostColorMatrixColorTable, true),
                Instr::Draw { image: "src".into() },
            ]);
            run("ideal", v)
        };
        let src = run("ideal", vec![src_image(w as u32, h as u32, seed)]).host_image("src").unwrap().data;
        let st = naive::State { scale, bias, table: tbl, kernel: (kw, kh, k), post_conv_bias: pcb, matrix: mm, post_cm_scale: pcms, post_table: ptbl };
        let want = naive::run(&src, w, h, &st);
        let got = out(&machine);
        for (g, e) in got.iter().zip(&want) {
            for c in 0..4 {
                // Table indices are discontinuous: a 1e-15 difference in the summation order could
                // flip one, so compare exactly, which the VM's order (products summed tap by tap,
                // row by row) reproduces.
                prop_assert!((g[c] - e[c]).abs() < 1e-12, "{:?} vs {:?}", g, e);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, .. ProptestConfig::default() })]
    /// Culling pixels before transfer (when nothing can observe them) gives the same framebuffer
    /// as transferring everything and clipping fragments (minmax on forces the latter path).
    #[test]
    fn early_clipping_is_invisible(w in 1u32..9, h in 1u32..9, x in -10i64..10, y in -10i64..10, seed in any::<u64>(), pi in 0..PROFILES.len()) {
        let p = PROFILES[pi];
        let state = |observe: bool| {
            let mut v = vec![
                Instr::ScaleBias { stage: ScaleBiasStage::Transfer, scale: Box::new(some4([0.7; 4])), bias: Box::new(some4([0.1; 4])) },
                Instr::RasterPos { x: lit(x as f64), y: lit(y as f64) },
            ];
            if observe { v.push(Instr::Enable(Cap::Minmax, true)); }
            v
        };
        prop_assert_eq!(draw_with(p, w, h, seed, state(false)), draw_with(p, w, h, seed, state(true)));
    }
}

/// A cached table is reused when its definition cannot have changed, and rebuilt when it reads a
/// run-time value that did change (the cache must never serve stale contents).
#[test]
fn table_cache_reuses_constant_tables_and_rebuilds_changed_ones() {
    use fixedpipe::vm::expr::Query;
    let prog = |v: f64| {
        prog(vec![
            Instr::Let {
                name: "r".into(),
                value: lit(v),
            },
            table("constant", 8, |x| x),
            Instr::Table {
                name: "reads".into(),
                width: Box::new(lit(2.0)),
                format: Format::Luminance,
                body: Body::List(vec![
                    vec![Expr::Query(Query::Register("r".into()))],
                    vec![lit(1.0)],
                ]),
                scale: Box::new(l4([1.0; 4])),
                bias: Box::new(l4([0.0; 4])),
            },
        ])
    };
    let mut m = AnyMachine::new(&Profile::gl8());
    m.set_write_files(false);
    m.run(&prog(0.2)).unwrap();
    assert_eq!((m.stats().tables_built, m.stats().tables_reused), (2, 0));
    m.begin_frame();
    m.run(&prog(0.2)).unwrap();
    assert_eq!((m.stats().tables_built, m.stats().tables_reused), (0, 2));
    m.begin_frame();
    m.run(&prog(0.7)).unwrap();
    assert_eq!((m.stats().tables_built, m.stats().tables_reused), (1, 1));
}

#[test]
fn pixel_texture_bindings_are_shared_across_frames_and_renewed_with_their_texture() {
    // Binding the same texture the same way in a later frame shares the first binding's
    // tables; a redefined texture (another value of `v`) gets a binding of its own, and its
    // texels, not the old ones, reach the framebuffer.
    let src = "param v = 0.25\n\
        texture t = texture 1d 4 luminance { v }\n\
        image src = new 8 1 color 0.4 0 0 1\n\
        image fb = new 8 1 color 0 0 0 0\n\
        target fb\n\
        pixel_texture t replace nearest clamp_to_edge\n\
        enable pixel_texture\n\
        draw src\n";
    let prog = |v: f64| {
        let opts = fixedpipe::lang::CompileOptions {
            overrides: vec![("v".into(), fixedpipe::lang::ParamValue::Num(v))],
            ..Default::default()
        };
        fixedpipe::lang::compile(src, std::path::Path::new("bind.pipe"), &opts).unwrap()
    };
    let mut m = AnyMachine::new(&Profile::gl8());
    m.set_write_files(false);
    let mut frame = |v: f64| {
        m.begin_frame();
        m.run(&prog(v)).unwrap();
        let st = m.stats();
        let red = m.host_image("fb").unwrap().data[3][0];
        (st.bindings_made, st.bindings_reused, red)
    };
    let near = |a: f64, b: f64| (a - b).abs() <= 0.5 / 255.0;
    let (made, reused, red) = frame(0.25);
    assert_eq!((made, reused), (1, 0));
    assert!(near(red, 0.25), "{red}");
    let (made, reused, again) = frame(0.25);
    assert_eq!((made, reused), (0, 1), "frame 2 shares frame 1's binding");
    assert_eq!(again, red);
    let (made, reused, red) = frame(0.75);
    assert_eq!(
        (made, reused),
        (1, 0),
        "a redefined texture is bound afresh"
    );
    assert!(near(red, 0.75), "{red}");
}
