//! The fast paths of the CPU executor against the plain formulas they replace: the fused
//! point draw against transfer + rasterize, the per-code tables against the arithmetic.
use super::*;
use crate::arith::{Fixed, Float};
use crate::ops::BaseFormat;
use crate::ops::blend::masked_store;
use crate::ops::blend::{Blend, BlendState};
use crate::ops::color_table::ColorTable;
use crate::ops::gl::{BlendEq, BlendFactor, TexEnv, TexFilter, Wrap};
use crate::ops::pixel_texture::{AxisTables, Texture};
use crate::ops::scale_bias::ScaleBiasState;
use crate::pipeline::draw::PixelTexture;
use crate::pipeline::{Purpose, TransferState};
use crate::precision::{Arithmetic, Profile};
use proptest::prelude::*;
use std::sync::Arc;

/// Every slot width, both roundings, texel ≠ transfer ≠ framebuffer formats.
const PROFILES: &[&str] = &[
    "gl8",
    "gl10",
    "gl12",
    "gl16",
    "gl12,round=truncate",
    "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
    "transfer=unorm12,table=unorm7,texcoord=unorm9,texel=unorm16,fb=unorm16,weight=6,kernel=s6.20,matrix=s3.13,accum=s32,round=truncate",
    "f32",
    "ideal",
];

const FACTORS: [BlendFactor; 15] = BlendFactor::ALL;

#[derive(Clone, Debug)]
struct Case {
    seed: Vec<f64>,
    sb: ([f64; 4], [f64; 4]),
    matrix: Option<[[f64; 4]; 4]>,
    table: Option<(usize, u8)>,
    texture: Option<(u8, u8, bool, bool)>,
    blend: Option<(usize, usize, u8)>,
    mask: [bool; 4],
    pos: (i64, i64),
    src_in_fb: bool,
}

fn case() -> impl Strategy<Value = Case> {
    (
        prop::collection::vec(0.0f64..1.0, 64),
        (
            prop::array::uniform4(-2.0f64..2.0),
            prop::array::uniform4(-1.0f64..1.0),
        ),
        prop::option::of(prop::array::uniform4(prop::array::uniform4(-1.5f64..1.5))),
        prop::option::of((1usize..40, 0u8..3)),
        prop::option::of((1u8..4, 0u8..3, any::<bool>(), any::<bool>())),
        prop::option::of((0..FACTORS.len(), 0..FACTORS.len() - 1, 0u8..5)),
        prop::array::uniform4(any::<bool>()),
        (-9i64..9, -9i64..9),
        any::<bool>(),
    )
        .prop_map(
            |(seed, sb, matrix, table, texture, blend, mask, pos, src_in_fb)| Case {
                seed,
                sb,
                matrix,
                table,
                texture,
                blend,
                mask,
                pos,
                src_in_fb,
            },
        )
}

fn value(c: &Case, k: usize) -> f64 {
    c.seed[k % c.seed.len()]
}

/// The framebuffer a case draws into (6×6, from the case's values).
fn case_fb<Ar: Arith>(ar: &Ar, c: &Case) -> Image<Ar::S> {
    let mut fb = Image::filled(6, 6, Slot::Fb, [Ar::S::default(); 4]);
    for (i, px) in fb.data.iter_mut().enumerate() {
        *px = [0, 1, 2, 3].map(|k| ar.store(value(c, 7 * i + k + 3), Slot::Fb));
    }
    fb
}

/// Fused point draw == transfer of the clipped source + rasterize, bit for bit.
fn check<Ar: Arith>(ar: &Ar, c: &Case) {
    let Some((src, t, frag)) = case_draw(ar, c) else {
        return; // a coefficient outside this profile's range: nothing to compare
    };
    let fb = case_fb(ar, c);
    let mut fused = fb.clone();
    draw_point(ar, &t, &frag, &src, c.pos.0, c.pos.1, &mut fused);
    let mut plain = fb.clone();
    let r = run_transfer(ar, &t, src.to_slot(ar, Slot::Transfer));
    rasterize(ar, &frag, &r.image, c.pos.0, c.pos.1, &mut plain);
    assert_eq!(fused, plain, "{c:?}");
    // The per-code tables (transfer and pixel texture), forced on and off.
    for tables in [Tables::Always, Tables::Never] {
        let mut out = fb.clone();
        let sc = Shortcuts {
            tables,
            skip: Skip::TilesAndPixels,
        };
        draw_point_with(ar, &t, &frag, &src, c.pos.0, c.pos.1, &mut out, sc);
        assert_eq!(out, plain, "{tables:?} {c:?}");
    }
    // And both against the fragment operations written without any shortcut: every
    // component sampled, combined and blended, then masked.
    let mut naive = fb.clone();
    for y in 0..r.image.height as i64 {
        for x in 0..r.image.width as i64 {
            let (fx, fy) = (x + c.pos.0, y + c.pos.1);
            if fx < 0 || fy < 0 || fx >= naive.width as i64 || fy >= naive.height as i64 {
                continue;
            }
            let mut px = r.image.at(x as u32, y as u32);
            if let Some(pt) = &frag.pixel_texture {
                let t = pt.texture.sample(ar, &px, pt.filter, pt.wrap);
                px = crate::ops::pixel_texture::combine(ar, pt.env, pt.texture.format, px, t);
            }
            let s = px.map(|v| ar.convert(v, Slot::Transfer, Slot::Fb));
            let d = &mut naive.data[(fy * 6 + fx) as usize];
            let out = match &frag.blend {
                Some(b) => b.apply(ar, &s, d),
                None => s,
            };
            masked_store(d, out, frag.mask);
        }
    }
    assert_eq!(fused, naive, "{c:?}");
}

/// A batch of draws (each its own source, transfer, fragment state and position) into one
/// framebuffer == the same draws one after another, bit for bit, with every table choice.
fn check_batch<Ar: Arith>(ar: &Ar, cases: &[Case]) {
    // Each case with its draw (cases whose coefficients the profile cannot hold drop out).
    let draws: Vec<_> = cases
        .iter()
        .filter_map(|c| case_draw(ar, c).map(|d| (d, c)))
        .collect();
    let fb = case_fb(ar, &cases[0]);
    let mut one_by_one = fb.clone();
    for ((src, t, frag), c) in &draws {
        draw_point(ar, t, frag, src, c.pos.0, c.pos.1, &mut one_by_one);
    }
    let batch: Vec<PointDraw<Ar>> = draws
        .iter()
        .map(|((src, t, frag), c)| PointDraw {
            t,
            frag,
            src,
            x0: c.pos.0,
            y0: c.pos.1,
        })
        .collect();
    for tables in [Tables::WhenTheyPay, Tables::Always, Tables::Never] {
        for skip in [Skip::TilesAndPixels, Skip::Indexed] {
            let mut out = fb.clone();
            draw_points_with(ar, &batch, &mut out, Shortcuts { tables, skip });
            assert_eq!(out, one_by_one, "{tables:?} {skip:?} {cases:?}");
        }
    }
    // In bands of one and of two rows, run in parallel, with the index forced.
    for band in [6, 12] {
        let mut out = fb.clone();
        let sc = Shortcuts {
            tables: Tables::Always,
            skip: Skip::Indexed,
        };
        draw_points_in_bands(
            ar,
            &batch,
            &[],
            &mut out,
            None,
            sc,
            Banding::AtLeast(band),
            None,
        )
        .unwrap();
        assert_eq!(out, one_by_one, "bands of {band} pixels {cases:?}");
    }
    // Each draw three times in a row with one state, clipped differently (as a gather pass
    // draws), so that the first two share their tables — the third reads its source in
    // the other format, which needs tables of its own: the same as one draw after another.
    let other: Vec<Image<Ar::S>> = draws
        .iter()
        .map(|((src, _, _), _)| {
            let to = if src.slot == Slot::Fb {
                Slot::Transfer
            } else {
                Slot::Fb
            };
            src.to_slot(ar, to)
        })
        .collect();
    let mut one_by_one = fb.clone();
    let mut repeated = Vec::new();
    for (((src, t, frag), c), other) in draws.iter().zip(&other) {
        for (dx, dy, src) in [(0, 0, src), (3, -2, src), (-5, 4, other)] {
            let (x0, y0) = (c.pos.0 + dx, c.pos.1 + dy);
            draw_point(ar, t, frag, src, x0, y0, &mut one_by_one);
            repeated.push(PointDraw {
                t,
                frag,
                src,
                x0,
                y0,
            });
        }
    }
    for tables in [Tables::WhenTheyPay, Tables::Always] {
        let mut out = fb.clone();
        let sc = Shortcuts {
            tables,
            skip: Skip::TilesAndPixels,
        };
        draw_points_with(ar, &repeated, &mut out, sc);
        assert_eq!(out, one_by_one, "repeated draws, {tables:?} {cases:?}");
    }
}

/// A case's draw: its source image, compiled transfer and fragment state (`None` when a
/// coefficient is outside the profile's range).
#[allow(clippy::type_complexity)]
fn case_draw<Ar: Arith>(ar: &Ar, c: &Case) -> Option<(Image<Ar::S>, Transfer<Ar>, Fragment<Ar>)> {
    let (w, h) = (7u32, 5u32);
    let slot = if c.src_in_fb {
        Slot::Fb
    } else {
        Slot::Transfer
    };
    let mut src = Image::filled(w, h, slot, [Ar::S::default(); 4]);
    for (i, px) in src.data.iter_mut().enumerate() {
        *px = [0, 1, 2, 3].map(|k| ar.store(value(c, 4 * i + k), slot));
    }
    let mut st = TransferState::<Ar>::default();
    st.scale_bias = ScaleBiasState {
        scale: c.sb.0,
        bias: c.sb.1,
    };
    if let Some(m) = c.matrix {
        st.color_matrix = m;
    }
    if let Some((width, fmt)) = c.table {
        let format = [BaseFormat::Rgba, BaseFormat::Luminance, BaseFormat::Alpha][fmt as usize];
        let entries: Vec<Vec<f64>> = (0..width)
            .map(|k| {
                (0..format.components())
                    .map(|j| value(c, 3 * k + j))
                    .collect()
            })
            .collect();
        let t = ColorTable::define(ar, format, &entries, [1.0; 4], [0.0; 4]).unwrap();
        st.tables[1] = Some(Arc::new(t));
        st.table_enabled[1] = true;
    }
    let t = Transfer::compile(ar, &st, Purpose::Draw).ok()?;
    let pixel_texture = c.texture.map(|(dims, env, linear, repeat)| {
        let size = [
            3u32,
            if dims > 1 { 4 } else { 1 },
            if dims > 2 { 2 } else { 1 },
        ];
        let n = (size[0] * size[1] * size[2]) as usize;
        let entries: Vec<Vec<f64>> = (0..n)
            .map(|k| (0..4).map(|j| value(c, 5 * k + j + 1)).collect())
            .collect();
        let tex = Texture::define(ar, dims, size, BaseFormat::Rgba, &entries).unwrap();
        binding(ar, tex, env as usize, linear, repeat)
    });
    let blend = c.blend.map(|(s, d, eq)| {
        Blend::prepare(
            ar,
            &BlendState {
                src: FACTORS[s],
                // SRC_ALPHA_SATURATE is a source factor only (the last entry).
                dst: FACTORS[d],
                equation: BlendEq::ALL[eq as usize],
                color: [0.3, 0.6, 0.9, 0.45],
            },
        )
    });
    let frag = Fragment {
        pixel_texture,
        blend,
        mask: c.mask,
    };
    Some((src, t, frag))
}

/// A pixel-texture binding of a test case: environment REPLACE, MODULATE or ADD by index,
/// LINEAR or NEAREST, REPEAT or CLAMP_TO_EDGE.
pub(crate) fn binding<Ar: Arith>(
    ar: &Ar,
    tex: Texture<Ar>,
    env: usize,
    linear: bool,
    repeat: bool,
) -> PixelTexture<Ar> {
    PixelTexture::new(
        ar,
        Arc::new(tex),
        [TexEnv::Replace, TexEnv::Modulate, TexEnv::Add][env],
        if linear {
            TexFilter::Linear
        } else {
            TexFilter::Nearest
        },
        if repeat {
            Wrap::Repeat
        } else {
            Wrap::ClampToEdge
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn a_batch_of_draws_is_the_draws_in_turn(
        cases in prop::collection::vec(case(), 1..5),
        p in 0..PROFILES.len(),
    ) {
        let profile = Profile::parse(PROFILES[p]).unwrap();
        match profile.arithmetic() {
            Arithmetic::Integer => check_batch(&Fixed::new(&profile), &cases),
            Arithmetic::F64 => check_batch(&Float::<f64>::new(&profile), &cases),
            Arithmetic::F32 => check_batch(&Float::<f32>::new(&profile), &cases),
        }
    }

    #[test]
    fn fused_point_draw_is_transfer_then_rasterize(c in case(), p in 0..PROFILES.len()) {
        let profile = Profile::parse(PROFILES[p]).unwrap();
        match profile.arithmetic() {
            Arithmetic::Integer => check(&Fixed::new(&profile), &c),
            Arithmetic::F64 => check(&Float::<f64>::new(&profile), &c),
            Arithmetic::F32 => check(&Float::<f32>::new(&profile), &c),
        }
    }
}

/// A pixel texture's code table holds the filter's result for every code combination (2D
/// at 8 bits, 1D at 12 and 16), and a transfer's [`PointLut`] the stage list's result for
/// every source code, with and without a colour matrix between the runs of stages.
#[test]
fn code_tables_equal_the_per_pixel_path_for_every_code() {
    for (name, dims) in [
        ("gl8", 2u8),
        ("gl8", 1),
        ("gl12", 1),
        ("gl16", 1),
        ("gl10", 2),
    ] {
        // 2D at 10 bits would take 2^20 entries: above CODE_TABLE_MAX, so there is none.
        let too_big = name == "gl10";
        let ar = Fixed::new(&Profile::parse(name).unwrap());
        let size = [5u32, if dims > 1 { 3 } else { 1 }, 1];
        let n = (size[0] * size[1]) as usize;
        let texels: Vec<Vec<f64>> = (0..n)
            .map(|k| {
                (0..4)
                    .map(|j| ((k * 7 + j * 3) as f64 * 0.13) % 1.0)
                    .collect()
            })
            .collect();
        let tex = Arc::new(Texture::define(&ar, dims, size, BaseFormat::Rgba, &texels).unwrap());
        for (filter, wrap) in [
            (TexFilter::Linear, Wrap::ClampToEdge),
            (TexFilter::Linear, Wrap::Repeat),
            (TexFilter::Nearest, Wrap::ClampToEdge),
        ] {
            let pt = PixelTexture::new(&ar, tex.clone(), TexEnv::Replace, filter, wrap);
            let Some(table) = pt.code_table(&ar, 0, true) else {
                assert!(too_big, "{name} {dims}D has no code table");
                continue;
            };
            assert!(!too_big);
            let codes = ar.transfer_codes().unwrap();
            let t_codes = if dims > 1 { codes } else { 1 };
            for t in 0..t_codes {
                for s in 0..codes {
                    let px = [s as u16, t as u16, 0, 0];
                    let want = tex.sample(&ar, &px, filter, wrap);
                    let mut got = [[0; 4]];
                    table.lookup_span(&ar, &[px], &mut got, [true; 4]);
                    assert_eq!(got[0], want, "{name} {dims}D ({s}, {t})");
                }
            }
        }
    }
    // The transfer tables: scale/bias and a table, then a matrix and a post-matrix table;
    // without the table, blue's scale/bias is the identity (no plane of its own: the
    // identity plane stands in for it).
    for name in [
        "gl8",
        "gl12",
        "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
    ] {
        let ar = Fixed::new(&Profile::parse(name).unwrap());
        let entries: Vec<Vec<f64>> = (0..37).map(|k| vec![(k as f64 * 0.37) % 1.0]).collect();
        let table = Arc::new(
            ColorTable::define(&ar, BaseFormat::Luminance, &entries, [1.0; 4], [0.0; 4]).unwrap(),
        );
        for (with_matrix, with_table) in [(false, true), (true, true), (false, false)] {
            let mut st = TransferState::<Fixed>::default();
            st.scale_bias = ScaleBiasState {
                scale: [1.3, 0.7, 1.0, 2.0],
                bias: [-0.1, 0.2, 0.0, -0.5],
            };
            st.tables[0] = with_table.then(|| table.clone());
            st.table_enabled[0] = with_table;
            if with_matrix {
                st.color_matrix = [
                    [0.5, 0.25, 0.0, 0.1],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.3, 0.3, 0.3, 0.0],
                    [0.0, 0.0, -1.0, 1.0],
                ];
                st.tables[2] = Some(table.clone());
                st.table_enabled[2] = true;
            }
            let t = Transfer::compile(&ar, &st, Purpose::Draw).unwrap();
            for from in [Slot::Fb, Slot::Transfer] {
                let lut = PointLut::build(&ar, &t, from, [true; 4]).unwrap();
                let codes = ar.slot_codes(from).unwrap();
                for k in 0..codes {
                    // Every component a different code, so that mixing shows.
                    let px: [u16; 4] = [0, 1, 2, 3].map(|j| ((k + 37 * j) % codes) as u16);
                    let mut want = px.map(|c| ar.convert(c, from, Slot::Transfer));
                    for s in t.before_conv.iter().chain(&t.after_conv) {
                        s.apply(&ar, &mut want);
                    }
                    let mut got = [px];
                    lut.apply_from(&ar, &[px], &mut got);
                    assert_eq!(
                        got[0], want,
                        "{name} matrix={with_matrix} table={with_table} {from:?} code {k}"
                    );
                }
            }
        }
    }
}

/// The per-code tables hold the arithmetic's own results for every code.
#[test]
fn code_tables_equal_the_formulas_for_every_code() {
    for name in &PROFILES[..7] {
        let ar = Fixed::new(&Profile::parse(name).unwrap());
        let n = ar.transfer_codes().unwrap();
        let entries: Vec<Vec<f64>> = (0..37).map(|k| vec![(k as f64 * 0.37) % 1.0]).collect();
        let table =
            ColorTable::define(&ar, BaseFormat::Intensity, &entries, [1.0; 4], [0.0; 4]).unwrap();
        let size = [5u32, 3, 7];
        let texels: Vec<Vec<f64>> = (0..105).map(|k| vec![(k as f64 * 0.11) % 1.0]).collect();
        let tex = Arc::new(Texture::define(&ar, 3, size, BaseFormat::Luminance, &texels).unwrap());
        for (filter, wrap) in [
            (TexFilter::Linear, Wrap::ClampToEdge),
            (TexFilter::Linear, Wrap::Repeat),
            (TexFilter::Nearest, Wrap::Repeat),
        ] {
            let tables = AxisTables::build(&ar, &tex, filter, wrap).unwrap();
            let linear = filter == TexFilter::Linear;
            let repeat = wrap == Wrap::Repeat;
            for k in (0..n).step_by(1 + n / 5000) {
                let q = ar.from_code(k);
                let px = [q, ar.from_code(n - 1 - k), q, q];
                let a = tables.address(&ar, &px);
                for axis in 0..3 {
                    assert_eq!(a[axis], ar.tex_axis(px[axis], size[axis], linear, repeat));
                }
            }
        }
        for k in (0..n).step_by(1 + n / 5000) {
            let q = ar.from_code(k);
            let mut px = [q; 4];
            table.apply(&ar, &mut px);
            assert_eq!(px[0], table.lookup[ar.index(q, 37)][0], "{name} code {k}");
        }
    }
}
