//! Number formats: the arithmetic every stage is written in.
//!
//! Each imaging stage (`crate::ops`) is written once, generically, against the [`Arith`] trait.
//! Two implementations exist, like a low- and a high-precision raster pipeline:
//!
//! * [`Fixed`] — the integer path, used when every format of the profile is fixed point. A sample
//!   is an integer *code*; a unorm-N value v is stored as q = round(v·(2ᴺ−1)). Coefficients
//!   (`sI.F`) are integers K = round(k·2^F). Each operation (`fixed.rs`) is one integer formula
//!   with one rounding step, so the WGSL backend can reproduce it bit for bit.
//! * [`Float<F>`] — f32 or f64. Formats that are unorm in a float profile are emulated by clamping
//!   and rounding to the same grid, in float arithmetic.
//!
//! Rounding (integer path): `rdiv(n, d) = ⌊(2n + d) / 2d⌋` (nearest, ties toward +∞) or `⌊n/d⌋`
//! (truncate), and `rshift(x, f) = ⌊(x + 2^(f−1)) / 2^f⌋` or `⌊x / 2^f⌋`. Table and histogram
//! indices always round to nearest, as GL specifies.
//!
//! The two paths live in their own files: `fixed.rs` (the integer path, its span loops and
//! strength-reduced divisions), `float.rs` (the float path and the float limits) and, on x86-64,
//! `x86.rs` (the AVX2 builds of the integer span loops). This module holds what both share: the
//! trait, the slots and coefficient kinds, the clamp tally, the switch between the AVX2 and the
//! scalar kernels, and the helpers the trait's default methods are defined by.

use crate::precision::Profile;
use std::fmt::Debug;

mod fixed;
mod float;
#[cfg(target_arch = "x86_64")]
mod x86;

pub use fixed::{Fixed, FixedParams};
pub use float::{
    FLOAT_COEF_LIMIT, FLOAT_PIXEL_LIMIT, Float, FloatParams, Real, check_float_pixel, floor64,
};

/// 0: not yet decided; 1: the AVX2 kernels run; 2: the scalar ones.
#[cfg(target_arch = "x86_64")]
static SIMD: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// Whether the AVX2 kernels run: the CPU has AVX2 and the environment does not say
/// `FIXEDPIPE_SIMD=scalar`. Both paths give the same bits; the variable lets a test run (and CI
/// leg) take the scalar paths, which an AVX2 machine otherwise runs only as the tails of spans.
#[cfg(target_arch = "x86_64")]
#[inline]
fn use_avx2() -> bool {
    use std::sync::atomic::Ordering;
    match SIMD.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            let on = std::arch::is_x86_feature_detected!("avx2")
                && std::env::var("FIXEDPIPE_SIMD").map_or(true, |v| v != "scalar");
            SIMD.store(if on { 1 } else { 2 }, Ordering::Relaxed);
            on
        }
    }
}

/// Tests: take the scalar kernels (`true`), or detect again (`false`). Never turns AVX2 on by
/// itself, so a CPU without it stays on the scalar paths.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) fn force_scalar(scalar: bool) {
    SIMD.store(
        if scalar { 2 } else { 0 },
        std::sync::atomic::Ordering::Relaxed,
    );
}

/// Where a colour value is stored; each place has its own format in a profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Slot {
    /// Between pixel-transfer stages, and fragment colours until they reach the framebuffer.
    Transfer,
    /// Colour-table entries.
    Table,
    /// Stored texels.
    Texel,
    /// The framebuffer.
    Fb,
}

/// The places a value can be cut to its format's range, as [`ClampCounts`] counts them: the
/// four [`Slot`]s (a value stored in a clamping format: a stage's result in the transfer format,
/// a table entry or texel defined outside [0,1], a fragment stored in the framebuffer), then the
/// clamps GL applies whatever the formats are.
pub const CLAMP_SITES: [&str; 8] = [
    "transfer",
    "table",
    "texel",
    "framebuffer",
    "texture coordinate",
    "table index",
    "accumulation buffer",
    "final",
];
const SITE_TEXCOORD: usize = 4;
const SITE_INDEX: usize = 5;
const SITE_ACCUM: usize = 6;
const SITE_FINAL: usize = 7;

/// How many values were clamped at each of [`CLAMP_SITES`]: a value counts when the exact
/// result of its operation lies outside the range its store keeps ([0,1]; [−1,1] in the
/// accumulation buffer), so clamping is told apart from rounding. Counted by a [`Float`]
/// arithmetic that was asked to ([`Float::count_clamps`]); an integer profile is counted in its
/// f64 emulation (`AnyMachine::counting_clamps`), which clamps where its formats do.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClampCounts(pub [u64; 8]);

impl ClampCounts {
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
    /// The counts since `earlier` (a snapshot of the same counter).
    pub fn since(&self, earlier: &ClampCounts) -> ClampCounts {
        ClampCounts(std::array::from_fn(|i| self.0[i] - earlier.0[i]))
    }
    pub fn add(&mut self, other: &ClampCounts) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }
    /// The non-zero sites with their counts, in [`CLAMP_SITES`] order.
    pub fn sites(&self) -> Vec<(&'static str, u64)> {
        CLAMP_SITES
            .iter()
            .zip(self.0)
            .filter(|(_, n)| *n > 0)
            .map(|(s, n)| (*s, n))
            .collect()
    }
    /// `1234 (transfer 1200, final 34)`, or `0`.
    pub fn describe(&self) -> String {
        let sites = self.sites();
        if sites.is_empty() {
            return "0".into();
        }
        let parts: Vec<String> = sites.iter().map(|(s, n)| format!("{s} {n}")).collect();
        format!("{} ({})", self.total(), parts.join(", "))
    }
}

impl serde::Serialize for ClampCounts {
    /// `{"total": N, "transfer": n, …}` with the non-zero sites only.
    fn serialize<Se: serde::Serializer>(&self, se: Se) -> Result<Se::Ok, Se::Error> {
        use serde::ser::SerializeMap;
        let sites = self.sites();
        let mut m = se.serialize_map(Some(sites.len() + 1))?;
        m.serialize_entry("total", &self.total())?;
        for (s, n) in sites {
            m.serialize_entry(s, &n)?;
        }
        m.end()
    }
}

/// The shared tally behind [`ClampCounts`] (threads of one draw add to it).
#[derive(Debug, Default)]
pub struct ClampCounter([std::sync::atomic::AtomicU64; 8]);

impl ClampCounter {
    #[inline]
    fn hit(&self, site: usize) {
        self.0[site].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    pub fn counts(&self) -> ClampCounts {
        ClampCounts(std::array::from_fn(|i| {
            self.0[i].load(std::sync::atomic::Ordering::Relaxed)
        }))
    }
}

/// Which coefficient format a value is stored in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CoefKind {
    Kernel,
    /// Colour matrix, scale/bias, accum operands.
    Matrix,
}

/// The arithmetic of one precision profile.
pub trait Arith: Sync + Send + Sized + 'static {
    /// A colour component as stored.
    type S: Copy + Send + Sync + Default + PartialEq + Debug + 'static;
    /// A coefficient in its format.
    type K: Copy + Send + Sync + Debug + PartialEq + 'static;
    /// A wide sum of products S·K (the convolution / matrix accumulator), not yet rounded.
    type W: Copy + Send + Sync + Debug;
    /// An accumulation-buffer value, in [−1, 1].
    type A: Copy + Send + Sync + Default + PartialEq + Debug + 'static;
    /// A LINEAR filter weight for the upper texel of an axis.
    type Wt: Copy + Send + Sync + Debug;

    fn new(p: &Profile) -> Self;

    /// Stores a host value in a slot (clamping to [0,1] where the slot's format clamps).
    fn store(&self, v: f64, slot: Slot) -> Self::S;
    /// Stores float pixel data (a float image file, inline pixels, the convolution border
    /// colour) as GL takes it: not clamped where the slot's format does not clamp (f32, f64:
    /// the value in that format), clamped and rounded as [`Arith::store`] where it does
    /// (unorm). The caller checks that `v` is finite and within ±[`FLOAT_PIXEL_LIMIT`].
    fn store_float(&self, v: f64, slot: Slot) -> Self::S;
    /// The value a stored sample represents.
    fn value(&self, s: Self::S, slot: Slot) -> f64;
    /// Moves a sample between slots (re-rounding to the destination's grid).
    fn convert(&self, s: Self::S, from: Slot, to: Slot) -> Self::S;
    /// True when [`Arith::convert`] from `from` to `to` returns every sample unchanged (the
    /// two formats are the same grid), so callers may skip it.
    fn convert_is_identity(&self, from: Slot, to: Slot) -> bool;
    /// 1.0 in a slot.
    fn one(&self, slot: Slot) -> Self::S;
    /// True when the transfer format clamps after every stage (unorm): the final clamp is a no-op.
    fn transfer_clamps(&self) -> bool;
    /// Clamps a transfer sample to [0,1] — GL's final conversion (a no-op in unorm formats).
    fn clamp_unit(&self, s: Self::S) -> Self::S;
    /// What this arithmetic has clamped so far, when it counts ([`Float::count_clamps`]).
    fn clamp_counts(&self) -> Option<ClampCounts> {
        None
    }

    /// A coefficient in its format. Values outside the format's range are an error naming it.
    fn coef(&self, v: f64, kind: CoefKind) -> Result<Self::K, String>;
    fn coef_value(&self, k: Self::K, kind: CoefKind) -> f64;

    fn wide_zero(&self) -> Self::W;
    /// w + s·k (s a transfer sample).
    fn mac(&self, w: Self::W, s: Self::S, k: Self::K) -> Self::W;
    /// `acc[i][c] = mac(acc[i][c], line[i][c], k[c])` for every pixel of a span: one tap of a
    /// convolution over a row's interior. The same products and sums as [`Arith::mac`]; an
    /// arithmetic may run them in a faster loop.
    #[inline]
    fn mac_span(&self, acc: &mut [[Self::W; 4]], line: &[[Self::S; 4]], k: [Self::K; 4]) {
        for (a, s) in acc.iter_mut().zip(line) {
            for c in 0..4 {
                a[c] = self.mac(a[c], s[c], k[c]);
            }
        }
    }
    /// The colour matrix over a span of transfer samples: output component r of each pixel
    /// is `finish(Σ_c mac(·, px[c], m[r][c]), Matrix)`, each component one sum of four products
    /// rounded once (GL 1.2.1 §3.6.5). An arithmetic may run it in a faster loop; the samples
    /// are these.
    #[inline]
    fn matrix_span(&self, m: &[[Self::K; 4]; 4], span: &mut [[Self::S; 4]]) {
        for px in span {
            let src = *px;
            for r in 0..4 {
                let mut w = self.wide_zero();
                for c in 0..4 {
                    w = self.mac(w, src[c], m[r][c]);
                }
                px[r] = self.finish(w, CoefKind::Matrix);
            }
        }
    }
    /// w + b, with b a coefficient taken as a transfer value (a bias).
    fn add_bias(&self, w: Self::W, b: Self::K) -> Self::W;
    /// Rounds a sum of products with coefficients of `kind` back to a transfer sample: the
    /// transfer format's clamp and rounding, the one place a stage's result is stored.
    fn finish(&self, w: Self::W, kind: CoefKind) -> Self::S;
    /// [`Arith::finish`] over a span: `out[i][c]` is `finish(acc[i][c], kind)` for the
    /// components in `conv` and `keep[i][c]` for the others (a convolution row's interior,
    /// where unconvolved components come from the source under the filter centre). The same
    /// samples; an arithmetic may run it in a faster loop.
    #[inline]
    fn finish_span(
        &self,
        acc: &[[Self::W; 4]],
        keep: &[[Self::S; 4]],
        out: &mut [[Self::S; 4]],
        conv: [bool; 4],
        kind: CoefKind,
    ) {
        for ((o, a), k) in out.iter_mut().zip(acc).zip(keep) {
            for c in 0..4 {
                o[c] = if conv[c] {
                    self.finish(a[c], kind)
                } else {
                    k[c]
                };
            }
        }
    }
    /// A full kernel's outputs over the interior of a row, where every tap reads inside the
    /// source: `out[i][c] = finish(Σ_m Σ_n mac(·, lines[m][i + n][c], taps[m·fw + n][c]),
    /// Kernel)` for the components in `conv` (taps in that order) and `keep[i][c]` for the
    /// others. `lines[m]` holds `out.len() + fw − 1` pixels. Returns false, leaving `out`
    /// alone, where the arithmetic has no faster loop for these taps than the caller's.
    #[allow(clippy::too_many_arguments)]
    fn conv_span(
        &self,
        _lines: &[&[[Self::S; 4]]],
        _taps: &[[Self::K; 4]],
        _fw: usize,
        _keep: &[[Self::S; 4]],
        _out: &mut [[Self::S; 4]],
        _conv: [bool; 4],
    ) -> bool {
        false
    }
    /// First pass of a separable filter over a row's interior: `out[i][c] += Σ_n mac(·,
    /// line[i + n][c], taps[n][c])`, the taps in order (`line` holds `out.len() + taps.len()
    /// − 1` pixels). An arithmetic may run it in a faster loop with the same sums.
    fn row_sums(&self, line: &[[Self::S; 4]], taps: &[[Self::K; 4]], out: &mut [[Self::W; 4]]) {
        row_sums_tap_by_tap(self, line, taps, out)
    }
    /// Second pass of a separable filter: Σ wᵢ·kᵢ over unrounded row sums, rounded once.
    fn finish_separable(&self, rows: &[Self::W], column: &[Self::K]) -> Self::S;
    /// A bound on |w| for every component of every row sum of the row filter `row` over
    /// transfer samples (what [`Arith::finish_separable_row`] may rely on); `u64::MAX` where
    /// an arithmetic has none to give.
    fn separable_sum_bound(&self, _row: &[[Self::K; 4]]) -> [u64; 4] {
        [u64::MAX; 4]
    }
    /// [`Arith::finish_separable`] for a row of outputs: `out[i][c]` from the row sums
    /// `rows[m][i][c]` and `column[m][c]`, for the components in `conv` (the rest untouched).
    /// The caller promises |rows[m][i][c]| ≤ `bound[c]` ([`Arith::separable_sum_bound`]). An
    /// arithmetic may sum tap by tap over the row, giving the same samples.
    fn finish_separable_row(
        &self,
        rows: &[&[[Self::W; 4]]],
        column: &[[Self::K; 4]],
        out: &mut [[Self::S; 4]],
        conv: [bool; 4],
        _bound: [u64; 4],
    ) {
        for c in (0..4).filter(|&c| conv[c]) {
            separable_row_per_pixel(self, rows, column, out, c);
        }
    }

    /// round(clamp(v,0,1)·(width−1)): the GL colour-table / histogram index of a transfer sample.
    fn index(&self, s: Self::S, width: usize) -> usize;

    /// The number of distinct transfer samples when they are integer codes (2ᴺ for unormN), so
    /// that a per-component function of a sample can be tabulated once and looked up by
    /// [`Arith::code`] — exact by construction, since the table holds the function's own
    /// results. `None` for float samples.
    fn transfer_codes(&self) -> Option<usize>;
    /// [`Arith::transfer_codes`] for the samples of any slot (a source image may be stored in
    /// the framebuffer slot): [`Arith::code`] maps them to `0..slot_codes(slot)`.
    fn slot_codes(&self, slot: Slot) -> Option<usize>;
    /// The steps C of a slot's store grid — 2ᴺ − 1 for unormN, whether integer or emulated in
    /// a float profile — or None for a float store (no grid).
    fn slot_steps(&self, slot: Slot) -> Option<f64>;
    /// The code of a transfer sample, in `0..transfer_codes()`. Only called when
    /// [`Arith::transfer_codes`] is `Some`.
    fn code(&self, s: Self::S) -> usize;
    /// The transfer sample with code `k` (the inverse of [`Arith::code`]).
    fn from_code(&self, k: usize) -> Self::S;

    /// a·b of two transfer samples (texture MODULATE).
    fn mul(&self, a: Self::S, b: Self::S) -> Self::S;
    /// min(a + b, 1) of two transfer samples (texture ADD).
    fn add_sat(&self, a: Self::S, b: Self::S) -> Self::S;

    /// Texture addressing on one axis of `size` texels from a transfer sample used as a
    /// coordinate (first rounded to the texcoord format): NEAREST gives (i, i, 0); LINEAR gives
    /// the two texels and the weight of the second.
    fn tex_axis(&self, s: Self::S, size: u32, linear: bool, repeat: bool) -> (u32, u32, Self::Wt);
    /// The weight of an unused axis.
    fn wide_weight_zero(&self) -> Self::Wt;
    /// Filters 2^dims texels (texel slot; index bit a set = upper texel on axis a) with the axis
    /// weights, rounding once, to a transfer sample.
    fn tex_filter(&self, t: &[Self::S], w: &[Self::Wt]) -> Self::S;
    /// [`Arith::tex_filter`] of each wanted component of the texels `corners` (the others come
    /// back unspecified and must not be used). The same samples; an arithmetic may share the
    /// corners' weights between the components.
    #[inline]
    fn tex_filter_corners(
        &self,
        corners: &[[Self::S; 4]],
        w: &[Self::Wt],
        wanted: [bool; 4],
    ) -> [Self::S; 4] {
        let mut out = corners[0];
        let mut t = [corners[0][0]; 8];
        for (c, o) in out.iter_mut().enumerate() {
            if wanted[c] {
                for (tk, corner) in t.iter_mut().zip(corners) {
                    *tk = corner[c];
                }
                *o = self.tex_filter(&t[..corners.len()], w);
            }
        }
        out
    }

    /// The blend factor 1 − f in the framebuffer slot.
    fn one_minus(&self, f: Self::S) -> Self::S;
    fn min(&self, a: Self::S, b: Self::S) -> Self::S;
    fn max(&self, a: Self::S, b: Self::S) -> Self::S;
    /// clamp(s·fs ± d·fd) in the framebuffer slot, rounded once (`subtract`: s·fs − d·fd).
    fn blend_sum(
        &self,
        s: Self::S,
        fs: Self::S,
        d: Self::S,
        fd: Self::S,
        subtract: bool,
    ) -> Self::S;

    /// [`Arith::blend_sum`] of runs of samples: `out[i] = blend_sum(s[i], fs[i], d[i], fd[i],
    /// subtract)` (the same formula; implementations may only make it faster).
    fn blend_sum_span(
        &self,
        s: &[Self::S],
        fs: &[Self::S],
        d: &[Self::S],
        fd: &[Self::S],
        subtract: bool,
        out: &mut [Self::S],
    ) {
        blend_sum_each(self, s, fs, d, fd, subtract, out)
    }

    /// The accumulation-buffer value of v·c (c a framebuffer sample, v a matrix coefficient).
    fn accum_scaled(&self, c: Self::S, v: Self::K) -> Self::A;
    /// The accumulation-buffer representation of the constant v (clamped to [−1,1]).
    fn accum_const(&self, v: f64) -> Self::A;
    /// a + b, clamped to [−1, 1].
    fn accum_add(&self, a: Self::A, b: Self::A) -> Self::A;
    /// a·v, clamped to [−1, 1].
    fn accum_mul(&self, a: Self::A, v: Self::K) -> Self::A;
    /// clamp(v·a, 0, 1) as a framebuffer sample (glAccum RETURN).
    fn accum_return(&self, a: Self::A, v: Self::K) -> Self::S;
    fn accum_value(&self, a: Self::A) -> f64;
}

/// [`Arith::row_sums`] as its definition: one [`Arith::mac_span`] per tap, in order.
fn row_sums_tap_by_tap<Ar: Arith>(
    ar: &Ar,
    line: &[[Ar::S; 4]],
    taps: &[[Ar::K; 4]],
    out: &mut [[Ar::W; 4]],
) {
    for (n, k) in taps.iter().enumerate() {
        ar.mac_span(out, &line[n..n + out.len()], *k);
    }
}

/// [`Arith::blend_sum_span`] as its definition: one [`Arith::blend_sum`] per sample.
fn blend_sum_each<Ar: Arith>(
    ar: &Ar,
    s: &[Ar::S],
    fs: &[Ar::S],
    d: &[Ar::S],
    fd: &[Ar::S],
    subtract: bool,
    out: &mut [Ar::S],
) {
    for ((((o, &s), &fs), &d), &fd) in out.iter_mut().zip(s).zip(fs).zip(d).zip(fd) {
        *o = ar.blend_sum(s, fs, d, fd, subtract);
    }
}

/// Component `c` of a row of separable outputs, one [`Arith::finish_separable`] per pixel.
fn separable_row_per_pixel<Ar: Arith>(
    ar: &Ar,
    rows: &[&[[Ar::W; 4]]],
    column: &[[Ar::K; 4]],
    out: &mut [[Ar::S; 4]],
    c: usize,
) {
    let k: Vec<Ar::K> = column.iter().map(|k| k[c]).collect();
    let mut w = Vec::with_capacity(rows.len());
    for (i, o) in out.iter_mut().enumerate() {
        w.clear();
        w.extend(rows.iter().map(|r| r[i][c]));
        o[c] = ar.finish_separable(&w, &k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_counts_describe_their_sites() {
        let mut c = ClampCounts::default();
        assert_eq!(c.describe(), "0");
        c.0[Slot::Transfer as usize] = 1200;
        c.0[SITE_FINAL] = 34;
        assert_eq!(c.describe(), "1234 (transfer 1200, final 34)");
        assert_eq!(
            serde_json::to_value(c).unwrap(),
            serde_json::json!({"total": 1234, "transfer": 1200, "final": 34})
        );
    }
}
