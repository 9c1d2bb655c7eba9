//! The integer path: [`Fixed`], the arithmetic of profiles whose every format is fixed point
//! (the module above states its rounding rules), with its strength-reduced divisions
//! ([`PosDiv`]), the span loops of its fast paths and [`FixedParams`] for backends that
//! re-implement it. The AVX2 builds of the span loops are in `x86.rs`.
//!
//! Over 800 lines: one arithmetic's formulas stay together (`impl Arith for Fixed` is one
//! block), so each integer formula is readable beside its siblings and beside its tests.

use super::{Arith, CoefKind, Slot, blend_sum_each, row_sums_tap_by_tap, separable_row_per_pixel};
#[cfg(target_arch = "x86_64")]
use super::{
    use_avx2,
    x86::{
        column_sums_avx2, conv_span_avx2, finish_span_avx2, mac_span_avx2, matrix_span_avx2,
        matrix_span_i32_avx2, row_sums_avx2,
    },
};
use crate::precision::{AccumFormat, CoefFormat, Format, Profile, Rounding};
use strength_reduce::StrengthReducedU64;

/// Integer arithmetic for profiles whose every format is fixed point.
#[derive(Clone, Debug)]
pub struct Fixed {
    /// Largest code (2ᴺ−1) of each slot, indexed by `Slot as usize`.
    max: [i64; 4],
    texcoord_max: i64,
    kernel_frac: u32,
    kernel_range: (i64, i64),
    matrix_frac: u32,
    matrix_range: (i64, i64),
    weight_bits: u32,
    /// Largest accumulation-buffer code, 2^(N−1) − 1.
    accum_max: i64,
    nearest: bool,
    /// The divisors of the hot formulas (the rounding divisor of `rdiv` by M_t, M_f and M_c),
    /// precomputed for multiply-and-shift division. Exact: only a speed-up of `rdiv` on
    /// non-negative numerators (see [`Fixed::rdiv_by`]).
    div_t: PosDiv,
    div_f: PosDiv,
    div_c: PosDiv,
    /// 2·M_t, for table indices (which always round to nearest).
    div_index: StrengthReducedU64,
    /// The accumulation formulas' products fit 64 bits (every profile but s32 buffers with
    /// wide framebuffers): they are computed in i64, the same formula without the 128-bit cost.
    accum_fits_i64: bool,
}

/// rdiv(n, d) for n ≥ 0 with the divisor d (or 2d when rounding to nearest) strength-reduced:
/// `StrengthReducedU64` computes ⌊n/d⌋ exactly by a 128-bit multiply and shift; numerators
/// below 2³¹ (every blend and texture-modulate product up to 14-bit framebuffers) take one
/// 64-bit multiply and shift instead.
#[derive(Clone, Copy, Debug)]
struct PosDiv {
    d: i64,
    by: StrengthReducedU64,
    /// ⌈2^shift / D⌉ for the divisor D and shift = 31 + ⌈log₂ D⌉: then ⌊n·m / 2^shift⌋ = ⌊n/D⌋
    /// for every n < 2³¹ (Granlund and Montgomery 1994, theorem 4.2: m·D − 2^shift < D ≤
    /// 2^(shift−31)), and m ≤ 2³², so n·m < 2⁶³ never overflows.
    m: u64,
    shift: u32,
}

impl PosDiv {
    /// The numerators below this take the 64-bit path.
    const SMALL: u64 = 1 << 31;

    fn new(d: i64, nearest: bool) -> Self {
        let divisor = if nearest { 2 * d } else { d } as u64;
        let shift = 31 + u64::BITS - (divisor - 1).leading_zeros();
        PosDiv {
            d,
            by: StrengthReducedU64::new(divisor),
            m: (1u128 << shift).div_ceil(divisor as u128) as u64,
            shift,
        }
    }

    /// ⌊n/D⌋.
    #[inline]
    fn div(&self, n: u64) -> u64 {
        if n < Self::SMALL {
            (n * self.m) >> self.shift
        } else {
            n / self.by
        }
    }
}

fn unorm_max(f: Format) -> i64 {
    match f {
        Format::Unorm(n) => (1i64 << n) - 1,
        _ => panic!("Fixed arithmetic needs a unorm format, got {f}"),
    }
}

fn fixed_parts(f: CoefFormat) -> (u32, (i64, i64)) {
    match f {
        CoefFormat::Fixed {
            int_bits,
            frac_bits,
        } => {
            let lim = 1i64 << (int_bits + frac_bits);
            (frac_bits, (-lim, lim - 1))
        }
        _ => panic!("Fixed arithmetic needs fixed-point coefficients, got {f}"),
    }
}

/// `acc[i][c] += line[i][c] · k[c]`, products of a `u16` code (widened to `i32`) and an `i32`
/// coefficient summed in `i64` ([`Fixed::mac`]).
#[inline(always)]
pub(super) fn mac_span_u16(acc: &mut [[i64; 4]], line: &[[u16; 4]], k: [i32; 4]) {
    for (a, s) in acc.iter_mut().zip(line) {
        for c in 0..4 {
            a[c] += s[c] as i32 as i64 * k[c] as i64;
        }
    }
}

/// `acc[i][c] += rows[m][lo + i][c] · ks[m][c]` over the column taps m: the second pass of a
/// separable filter for 64 outputs. `narrow`: every sum and tap fits `i32`, so the products
/// are of the low 32 bits (what AVX2's `vpmuldq` multiplies), the same integers.
fn column_sums(
    rows: &[&[[i64; 4]]],
    ks: &[[i64; 4]],
    lo: usize,
    acc: &mut [[i64; 4]],
    narrow: bool,
) {
    if narrow {
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe { column_sums_avx2(rows, ks, lo, acc) };
            return;
        }
        column_sums_loop::<true>(rows, ks, lo, acc)
    } else {
        column_sums_loop::<false>(rows, ks, lo, acc)
    }
}

/// [`column_sums`]'s loop: `NARROW`, each product is of the low 32 bits of a sum and a tap.
#[inline(always)]
pub(super) fn column_sums_loop<const NARROW: bool>(
    rows: &[&[[i64; 4]]],
    ks: &[[i64; 4]],
    lo: usize,
    acc: &mut [[i64; 4]],
) {
    for (r, k) in rows.iter().zip(ks) {
        for (a, w) in acc.iter_mut().zip(&r[lo..]) {
            for c in 0..4 {
                a[c] += if NARROW {
                    (w[c] as i32 as i64) * (k[c] as i32 as i64)
                } else {
                    w[c] * k[c]
                };
            }
        }
    }
}

/// clamp(rshift(w, F), 0, M) without a branch or an arithmetic shift, so that loops of it
/// vectorise ([`Fixed::shift_to_code`] gives the constants): with b the rounding bias
/// (2^(F−1) to nearest, 0 truncating), clamp(⌊(w + b)/2^F⌋, 0, M) = min(⌊max(w + b, 0)/2^F⌋, M),
/// since a negative w + b gives a negative quotient, clamped to 0 either way, and for w + b ≥ 0
/// the arithmetic shift is the logical one. |w| < 2^62 (the sums' bound), so w + b does not
/// overflow.
#[derive(Clone, Copy)]
pub(super) struct ShiftToCode {
    pub(super) bias: i64,
    pub(super) f: u32,
    pub(super) m: u64,
}

impl ShiftToCode {
    #[inline(always)]
    fn apply(self, w: i64) -> u16 {
        (((w + self.bias).max(0) as u64 >> self.f).min(self.m)) as u16
    }
}

/// [`Fixed::finish_span`]'s loop.
#[inline(always)]
pub(super) fn finish_span_u16(
    acc: &[[i64; 4]],
    keep: &[[u16; 4]],
    out: &mut [[u16; 4]],
    conv: [bool; 4],
    to_code: ShiftToCode,
) {
    for ((o, a), k) in out.iter_mut().zip(acc).zip(keep) {
        for c in 0..4 {
            let q = to_code.apply(a[c]);
            o[c] = if conv[c] { q } else { k[c] };
        }
    }
}

/// The weight of corner `k` of a linear filter (bit a of k set: the upper texel on axis a):
/// Π over the axes of wₐ or one − wₐ.
#[inline(always)]
fn corner_weight(k: usize, w: &[i64], one: i64) -> i64 {
    w.iter()
        .enumerate()
        .map(|(a, &wa)| if k >> a & 1 == 1 { wa } else { one - wa })
        .product()
}

/// [`Fixed::matrix_span`]'s loop.
#[inline(always)]
pub(super) fn matrix_span_u16(m: &[[i32; 4]; 4], span: &mut [[u16; 4]], to_code: ShiftToCode) {
    for px in span {
        let s = px.map(|c| c as i32 as i64);
        for (r, row) in m.iter().enumerate() {
            let w: i64 = (0..4).map(|c| s[c] * row[c] as i64).sum();
            px[r] = to_code.apply(w);
        }
    }
}

/// [`Fixed::conv_span`]'s loop: two adjacent outputs at a time, their 8 sums in 32-bit lanes
/// (`taps` holds each tap's four coefficients repeated twice), every tap of the kernel added
/// before one rounding, instead of a pass over a row of wide sums per tap. The caller
/// guarantees that no sum leaves i32.
#[inline(always)]
pub(super) fn conv_span_i32(
    lines: &[&[[u16; 4]]],
    taps: &[[i32; 8]],
    fw: usize,
    keep: &[[u16; 4]],
    out: &mut [[u16; 4]],
    conv: [bool; 4],
    to_code: ShiftToCode,
) {
    let (bias, f, top) = (to_code.bias as i32, to_code.f, to_code.m as i32);
    let flat: Vec<&[u16]> = lines.iter().map(|l| l.as_flattened()).collect();
    for (i, (out, keep)) in out.chunks_mut(2).zip(keep.chunks(2)).enumerate() {
        let lanes = 4 * out.len();
        let mut acc = [0i32; 8];
        for (line, row) in flat.iter().zip(taps.chunks_exact(fw)) {
            for (t, k) in row.iter().enumerate() {
                let s = &line[4 * (2 * i + t)..][..lanes];
                for l in 0..lanes {
                    acc[l] += s[l] as i32 * k[l];
                }
            }
        }
        for (p, (o, kept)) in out.iter_mut().zip(keep).enumerate() {
            for c in 0..4 {
                o[c] = if conv[c] {
                    ((acc[4 * p + c] + bias).max(0) >> f).min(top) as u16
                } else {
                    kept[c]
                };
            }
        }
    }
}

/// [`matrix_span_u16`] in 32-bit lanes, for matrices whose every row sum of |products| with
/// the rounding bias stays below 2³¹ ([`Fixed::matrix_span`] checks): the same sums, twice as
/// many per vector.
#[inline(always)]
pub(super) fn matrix_span_i32(m: &[[i32; 4]; 4], span: &mut [[u16; 4]], to_code: ShiftToCode) {
    let (bias, f, top) = (to_code.bias as i32, to_code.f, to_code.m as i32);
    for px in span {
        let s = px.map(|c| c as i32);
        for (r, row) in m.iter().enumerate() {
            let w: i32 = (0..4).map(|c| s[c] * row[c]).sum();
            px[r] = ((w + bias).max(0) >> f).min(top) as u16;
        }
    }
}

/// The constants of a fixed-point profile's arithmetic, for backends that re-implement the integer
/// formulas (the wgpu backend): read-only, so every formula stays defined in this file alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FixedParams {
    /// Largest code (2ᴺ−1) of each slot, indexed by `Slot as usize`.
    pub max: [i64; 4],
    pub texcoord_max: i64,
    pub kernel_frac: u32,
    pub kernel_range: (i64, i64),
    pub matrix_frac: u32,
    pub matrix_range: (i64, i64),
    pub weight_bits: u32,
    /// Largest accumulation-buffer code, 2^(N−1) − 1.
    pub accum_max: i64,
    /// Round to nearest (ties toward +∞); false: truncate.
    pub nearest: bool,
}

impl Fixed {
    /// The profile constants the formulas below use.
    pub fn params(&self) -> FixedParams {
        FixedParams {
            max: self.max,
            texcoord_max: self.texcoord_max,
            kernel_frac: self.kernel_frac,
            kernel_range: self.kernel_range,
            matrix_frac: self.matrix_frac,
            matrix_range: self.matrix_range,
            weight_bits: self.weight_bits,
            accum_max: self.accum_max,
            nearest: self.nearest,
        }
    }
}

impl Fixed {
    /// ⌊n/d⌋ rounded by the profile's rule; d > 0.
    #[inline]
    pub fn rdiv(&self, n: i64, d: i64) -> i64 {
        if self.nearest {
            (2 * n + d).div_euclid(2 * d)
        } else {
            n.div_euclid(d)
        }
    }
    /// x / 2^f rounded by the profile's rule (arithmetic shift: floor).
    #[inline]
    pub fn rshift(&self, x: i64, f: u32) -> i64 {
        if f == 0 {
            x
        } else if self.nearest {
            (x + (1i64 << (f - 1))) >> f
        } else {
            x >> f
        }
    }
    /// A 64-bit texel sum Σ tₖ·Wₖ (units of 2^(−shift) of a texel code) to a transfer code:
    /// rdiv(sum·M_t, M_x·2^shift), clamped. When M_x = M_t it is rshift(sum, shift), the
    /// fractions being equal ((2·sum·M + M·2^s) / (2·M·2^s) = (2·sum + 2^s) / 2^(s+1)).
    #[inline]
    fn texel_sum_to_code(&self, sum: i64, shift: u32) -> u16 {
        let mx = self.max[Slot::Texel as usize];
        let q = if mx == self.tmax() {
            self.rshift(sum, shift)
        } else {
            self.rdiv(sum * self.tmax(), mx << shift)
        };
        q.clamp(0, self.tmax()) as u16
    }

    /// [`Arith::tex_filter`] in 128 bits, for weights too wide for the 64-bit form (kept out of
    /// line so that the common path inlines).
    #[cold]
    #[inline(never)]
    fn tex_filter_wide(&self, t: &[u16], w: &[i64]) -> u16 {
        let b = self.weight_bits;
        let one = 1i64 << b;
        let shift = b * w.len() as u32;
        let mut sum: i128 = 0;
        for (k, &tk) in t.iter().enumerate() {
            let mut p = tk as i128;
            for (a, &wa) in w.iter().enumerate() {
                p *= if k >> a & 1 == 1 { wa } else { one - wa } as i128;
            }
            sum += p;
        }
        // Convert texel code → transfer code in the same rounding: rdiv(sum·M_t, M_x·2^shift).
        let num = sum * self.tmax() as i128;
        let den = (self.max[Slot::Texel as usize] as i128) << shift;
        let q = if self.nearest {
            (2 * num + den).div_euclid(2 * den)
        } else {
            num.div_euclid(den)
        };
        q.clamp(0, self.tmax() as i128) as u16
    }

    /// rdiv(n, d) for n ≥ 0 and a precomputed d: the same value as [`Fixed::rdiv`] (for n ≥ 0
    /// `div_euclid` is plain floor division, which the strength-reduced divisor computes).
    #[inline]
    fn rdiv_by(&self, n: i64, d: PosDiv) -> i64 {
        debug_assert!(n >= 0);
        if self.nearest {
            d.div((2 * n + d.d) as u64) as i64
        } else {
            d.div(n as u64) as i64
        }
    }
    #[inline]
    fn rdiv128(&self, n: i128, d: i128) -> i128 {
        if self.nearest {
            (2 * n + d).div_euclid(2 * d)
        } else {
            n.div_euclid(d)
        }
    }
    #[inline]
    fn rshift128(&self, x: i128, f: u32) -> i128 {
        if f == 0 {
            x
        } else if self.nearest {
            (x + (1i128 << (f - 1))) >> f
        } else {
            x >> f
        }
    }
    fn frac(&self, kind: CoefKind) -> u32 {
        match kind {
            CoefKind::Kernel => self.kernel_frac,
            CoefKind::Matrix => self.matrix_frac,
        }
    }
    #[inline]
    fn tmax(&self) -> i64 {
        self.max[Slot::Transfer as usize]
    }
    /// The constants of clamp(rshift(·, f), 0, M_t) in the form [`ShiftToCode`] computes.
    fn shift_to_code(&self, f: u32) -> ShiftToCode {
        ShiftToCode {
            bias: if self.nearest && f > 0 {
                1 << (f - 1)
            } else {
                0
            },
            f,
            m: self.tmax() as u64,
        }
    }
    #[inline]
    fn clamp_t(&self, x: i64) -> u16 {
        x.clamp(0, self.tmax()) as u16
    }
}

impl Arith for Fixed {
    type S = u16;
    type K = i64;
    type W = i64;
    type A = i32;
    type Wt = i64;

    fn new(p: &Profile) -> Self {
        let (kernel_frac, kernel_range) = fixed_parts(p.kernel);
        let (matrix_frac, matrix_range) = fixed_parts(p.matrix);
        let accum_max = match p.accum {
            AccumFormat::Snorm(n) => (1i64 << (n - 1)) - 1,
            _ => panic!("Fixed arithmetic needs an sN accumulation buffer"),
        };
        Fixed {
            max: [
                unorm_max(p.transfer),
                unorm_max(p.table),
                unorm_max(p.texel),
                unorm_max(p.fb),
            ],
            texcoord_max: unorm_max(p.texcoord),
            kernel_frac,
            kernel_range,
            matrix_frac,
            matrix_range,
            weight_bits: p.weight_bits.expect("fixed profiles have weight bits"),
            accum_max,
            nearest: p.rounding == Rounding::Nearest,
            div_t: PosDiv::new(unorm_max(p.transfer), p.rounding == Rounding::Nearest),
            div_f: PosDiv::new(unorm_max(p.fb), p.rounding == Rounding::Nearest),
            div_c: PosDiv::new(unorm_max(p.texcoord), p.rounding == Rounding::Nearest),
            div_index: StrengthReducedU64::new(2 * unorm_max(p.transfer) as u64),
            accum_fits_i64: {
                // |K·c·M_a| and |K·a·M_f| with |K| ≤ 2^(I+F), c ≤ M_f, |a| ≤ M_a; rdiv doubles
                // the numerator and adds the divisor (M_f·2^F or M_a·2^F).
                let k = matrix_range
                    .1
                    .unsigned_abs()
                    .max(matrix_range.0.unsigned_abs()) as u128;
                let (mf, ma) = (unorm_max(p.fb) as u128, accum_max as u128);
                let n = 2 * k * mf * ma + (mf.max(ma) << (matrix_frac + 1));
                n < 1u128 << 62
            },
        }
    }

    fn store(&self, v: f64, slot: Slot) -> u16 {
        let m = self.max[slot as usize] as f64;
        let x = v.clamp(0.0, 1.0) * m;
        // Host-side conversion (inputs, table and texture contents): same rule as the integer
        // formulas, applied to the exact f64 product. x ≥ 0, so the cast's truncation is the
        // floor (without a call to libm's floor, which baseline x86-64 has no instruction for).
        (if self.nearest { x + 0.5 } else { x }) as u16
    }
    fn store_float(&self, v: f64, slot: Slot) -> u16 {
        // Every integer format is unorm: it clamps.
        self.store(v, slot)
    }
    fn value(&self, s: u16, slot: Slot) -> f64 {
        s as f64 / self.max[slot as usize] as f64
    }
    /// q' = rdiv(q·M_to, M_from).
    fn convert(&self, s: u16, from: Slot, to: Slot) -> u16 {
        let (mf, mt) = (self.max[from as usize], self.max[to as usize]);
        if mf == mt {
            s
        } else {
            self.rdiv(s as i64 * mt, mf) as u16
        }
    }
    fn convert_is_identity(&self, from: Slot, to: Slot) -> bool {
        self.max[from as usize] == self.max[to as usize]
    }
    fn one(&self, slot: Slot) -> u16 {
        self.max[slot as usize] as u16
    }
    fn transfer_clamps(&self) -> bool {
        true
    }
    fn clamp_unit(&self, s: u16) -> u16 {
        s
    }

    /// K = round(k·2^F), in [−2^(I+F), 2^(I+F) − 1].
    fn coef(&self, v: f64, kind: CoefKind) -> Result<i64, String> {
        let f = self.frac(kind);
        let (lo, hi) = match kind {
            CoefKind::Kernel => self.kernel_range,
            CoefKind::Matrix => self.matrix_range,
        };
        let x = v * (1u64 << f) as f64;
        let k = if self.nearest {
            (x + 0.5).floor()
        } else {
            x.floor()
        };
        if !(lo as f64..=hi as f64).contains(&k) {
            return Err(format!(
                "{v} is outside the {} coefficient range [{}, {}]",
                if kind == CoefKind::Kernel {
                    "kernel"
                } else {
                    "matrix/scale/bias"
                },
                lo as f64 / (1u64 << f) as f64,
                hi as f64 / (1u64 << f) as f64
            ));
        }
        Ok(k as i64)
    }
    fn coef_value(&self, k: i64, kind: CoefKind) -> f64 {
        k as f64 / (1u64 << self.frac(kind)) as f64
    }

    fn wide_zero(&self) -> i64 {
        0
    }
    /// Units: 1/(M_t·2^F).
    #[inline]
    fn mac(&self, w: i64, s: u16, k: i64) -> i64 {
        w + s as i64 * k
    }
    /// [`Fixed::mac`] over a span. A coefficient has at most 31 bits (the profile's check), so
    /// each product is of a code widened to `i32` and an `i32` — what a 32×32→64 vector
    /// multiply computes exactly — and
    /// the loop runs on AVX2 where the CPU has it (the same integers either way).
    #[inline]
    fn mac_span(&self, acc: &mut [[i64; 4]], line: &[[u16; 4]], k: [i64; 4]) {
        debug_assert!(k.iter().all(|&k| i32::try_from(k).is_ok()));
        let k = k.map(|k| k as i32);
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe { mac_span_avx2(acc, line, k) };
            return;
        }
        mac_span_u16(acc, line, k);
    }
    /// [`Arith::matrix_span`]: products of a code widened to `i32` and a coefficient of at
    /// most 31 bits (the profile's check), as [`Fixed::mac_span`], each sum rounded by
    /// [`ShiftToCode`] (the branch-free [`Fixed::finish`]), on AVX2 where the CPU has it.
    #[inline]
    fn matrix_span(&self, m: &[[i64; 4]; 4], span: &mut [[u16; 4]]) {
        debug_assert!(m.iter().flatten().all(|&k| i32::try_from(k).is_ok()));
        let m = m.map(|row| row.map(|k| k as i32));
        let to_code = self.shift_to_code(self.frac(CoefKind::Matrix));
        // |Σ c·k| + bias over codes c ≤ M_t: whether every sum fits 32 bits.
        let small = m
            .iter()
            .map(|row| row.iter().map(|&k| k.unsigned_abs() as u64).sum::<u64>())
            .max()
            .is_some_and(|k| k * self.tmax() as u64 + to_code.bias as u64 <= i32::MAX as u64);
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe {
                if small {
                    matrix_span_i32_avx2(&m, span, to_code)
                } else {
                    matrix_span_avx2(&m, span, to_code)
                }
            };
            return;
        }
        if small {
            matrix_span_i32(&m, span, to_code)
        } else {
            matrix_span_u16(&m, span, to_code)
        }
    }
    #[inline]
    fn add_bias(&self, w: i64, b: i64) -> i64 {
        w + b * self.tmax()
    }
    /// q = clamp(rshift(w, F), 0, M_t).
    #[inline]
    fn finish(&self, w: i64, kind: CoefKind) -> u16 {
        self.clamp_t(self.rshift(w, self.frac(kind)))
    }
    /// [`Fixed::finish`] over a span in the branch-free form of [`ShiftToCode`], so that the
    /// loop vectorises.
    #[inline]
    fn finish_span(
        &self,
        acc: &[[i64; 4]],
        keep: &[[u16; 4]],
        out: &mut [[u16; 4]],
        conv: [bool; 4],
        kind: CoefKind,
    ) {
        let to_code = self.shift_to_code(self.frac(kind));
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe { finish_span_avx2(acc, keep, out, conv, to_code) };
            return;
        }
        finish_span_u16(acc, keep, out, conv, to_code);
    }
    /// q = clamp(rshift(Σ wᵢ·kᵢ, 2F), 0, M_t), in 128-bit so that no profile can overflow.
    fn finish_separable(&self, rows: &[i64], column: &[i64]) -> u16 {
        let sum: i128 = rows
            .iter()
            .zip(column)
            .map(|(&w, &k)| w as i128 * k as i128)
            .sum();
        let r = self.rshift128(sum, 2 * self.kernel_frac);
        r.clamp(0, self.tmax() as i128) as u16
    }

    /// A row sum of transfer samples s ∈ [0, M_t] lies in [−M_t·Σk⁻, M_t·Σk⁺] (the negative
    /// and the positive taps' magnitudes summed): |w| ≤ M_t·max(Σk⁺, Σk⁻) per component.
    fn separable_sum_bound(&self, row: &[[i64; 4]]) -> [u64; 4] {
        [0, 1, 2, 3].map(|c| {
            let side = |pick: fn(i64) -> bool| -> u128 {
                row.iter()
                    .filter(|k| pick(k[c]))
                    .map(|k| k[c].unsigned_abs() as u128)
                    .sum()
            };
            let ksum = side(|k| k > 0).max(side(|k| k < 0));
            u64::try_from(ksum * self.tmax() as u128).unwrap_or(u64::MAX)
        })
    }

    /// [`Fixed::finish_separable`] tap by tap in 64 bits for the components whose bound proves
    /// no sum needs more: |Σ wᵢ·kᵢ| ≤ bound·Σ|k| < 2⁶² (then the rounding add cannot overflow
    /// either, and integer sums are exact in any order, so the samples equal the 128-bit
    /// formula's); the others per pixel in 128 bits. The four components run together, 64
    /// outputs at a time, and when every such sum and tap also fits 32 bits each product is
    /// of two `i32`s (a 32×32→64 vector multiply; AVX2 where the CPU has it).
    /// [`Arith::conv_span`] in 32-bit sums when, for every convolved component, the taps'
    /// |coefficients| times the largest code, plus the rounding bias, fit i32 (a 15×15 box
    /// kernel at gl8 sums to about 2²⁰): the same products, summed exactly, rounded once.
    fn conv_span(
        &self,
        lines: &[&[[u16; 4]]],
        taps: &[[i64; 4]],
        fw: usize,
        keep: &[[u16; 4]],
        out: &mut [[u16; 4]],
        conv: [bool; 4],
    ) -> bool {
        let to_code = self.shift_to_code(self.kernel_frac);
        let fits = (0..4).filter(|&c| conv[c]).all(|c| {
            let k: u64 = taps.iter().map(|k| k[c].unsigned_abs()).sum();
            k.checked_mul(self.tmax() as u64)
                .is_some_and(|w| w + to_code.bias as u64 <= i32::MAX as u64)
        });
        if !fits {
            return false;
        }
        // Unconvolved components' taps are 0: their lanes sum to 0, and `keep` fills them.
        let k32 = |k: &[i64; 4]| [0, 1, 2, 3].map(|c| if conv[c] { k[c] as i32 } else { 0 });
        let taps: Vec<[i32; 8]> = taps
            .iter()
            .map(|k| {
                let k = k32(k);
                std::array::from_fn(|l| k[l % 4])
            })
            .collect();
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe { conv_span_avx2(lines, &taps, fw, keep, out, conv, to_code) };
            return true;
        }
        conv_span_i32(lines, &taps, fw, keep, out, conv, to_code);
        true
    }

    /// [`Arith::row_sums`] on AVX2: four outputs a step, their sums in registers across the
    /// taps (one `vpmuldq` of a zero-extended code by a tap of at most 31 bits per tap and
    /// output) instead of a pass over the row of sums per tap. Integer sums are exact, so the
    /// order of the additions does not matter.
    fn row_sums(&self, line: &[[u16; 4]], taps: &[[i64; 4]], out: &mut [[i64; 4]]) {
        #[cfg(target_arch = "x86_64")]
        if use_avx2() {
            debug_assert!(taps.iter().flatten().all(|&k| i32::try_from(k).is_ok()));
            // SAFETY: the CPU has AVX2 (`use_avx2` checks it).
            unsafe { row_sums_avx2(line, taps, out) };
            return;
        }
        row_sums_tap_by_tap(self, line, taps, out)
    }

    fn finish_separable_row(
        &self,
        rows: &[&[[i64; 4]]],
        column: &[[i64; 4]],
        out: &mut [[u16; 4]],
        conv: [bool; 4],
        bound: [u64; 4],
    ) {
        let f = 2 * self.kernel_frac;
        let fast = [0, 1, 2, 3].map(|c| {
            let ksum: u128 = column.iter().map(|k| k[c].unsigned_abs() as u128).sum();
            conv[c] && (bound[c] as u128) * ksum < 1 << 62
        });
        for c in (0..4).filter(|&c| conv[c] && !fast[c]) {
            separable_row_per_pixel(self, rows, column, out, c);
        }
        if !fast.contains(&true) {
            return;
        }
        // The other components' taps are 0, so their lanes sum to 0 whatever their sums hold.
        let ks: Vec<[i64; 4]> = column
            .iter()
            .map(|k| [0, 1, 2, 3].map(|c| if fast[c] { k[c] } else { 0 }))
            .collect();
        let narrow = (0..4)
            .filter(|&c| fast[c])
            .all(|c| bound[c] < 1 << 31 && ks.iter().all(|k| i32::try_from(k[c]).is_ok()));
        let to_code = self.shift_to_code(f);
        for lo in (0..out.len()).step_by(64) {
            let hi = (lo + 64).min(out.len());
            let mut acc = [[0i64; 4]; 64];
            let acc = &mut acc[..hi - lo];
            column_sums(rows, &ks, lo, acc, narrow);
            for (o, a) in out[lo..hi].iter_mut().zip(acc.iter()) {
                for c in 0..4 {
                    if fast[c] {
                        o[c] = to_code.apply(a[c]);
                    }
                }
            }
        }
    }

    /// i = ⌊(2q(W−1) + M) / 2M⌋ = round(q/M·(W−1)), ties up.
    #[inline]
    fn index(&self, s: u16, width: usize) -> usize {
        let m = self.tmax();
        ((2 * s as i64 * (width as i64 - 1) + m) as u64 / self.div_index) as usize
    }

    fn transfer_codes(&self) -> Option<usize> {
        Some(self.tmax() as usize + 1)
    }
    fn slot_codes(&self, slot: Slot) -> Option<usize> {
        Some(self.max[slot as usize] as usize + 1)
    }
    fn slot_steps(&self, slot: Slot) -> Option<f64> {
        Some(self.max[slot as usize] as f64)
    }
    #[inline]
    fn code(&self, s: u16) -> usize {
        s as usize
    }
    #[inline]
    fn from_code(&self, k: usize) -> u16 {
        k as u16
    }

    /// rdiv(a·b, M_t).
    #[inline]
    fn mul(&self, a: u16, b: u16) -> u16 {
        self.rdiv_by(a as i64 * b as i64, self.div_t) as u16
    }
    fn add_sat(&self, a: u16, b: u16) -> u16 {
        self.clamp_t(a as i64 + b as i64)
    }

    /// The coordinate is first re-rounded to the texcoord grid: c = rdiv(q·M_c, M_t). Then in
    /// units of 2^−B texels (B weight bits): u = rdiv(c·size·2^B, M_c).
    /// NEAREST: i = ⌊u / 2^B⌋. LINEAR: u' = u − 2^(B−1), i0 = ⌊u' / 2^B⌋, α = u' mod 2^B.
    /// Then CLAMP_TO_EDGE clamps indices to [0, size−1]; REPEAT wraps them modulo size.
    fn tex_axis(&self, s: u16, size: u32, linear: bool, repeat: bool) -> (u32, u32, i64) {
        let b = self.weight_bits;
        let c = self.rdiv_by(s as i64 * self.texcoord_max, self.div_t);
        let u = self.rdiv_by(c * size as i64 * (1i64 << b), self.div_c);
        let n = size as i64;
        let wrap = |i: i64| -> u32 {
            if repeat {
                i.rem_euclid(n) as u32
            } else {
                i.clamp(0, n - 1) as u32
            }
        };
        if linear {
            let u = u - (1i64 << (b - 1));
            let i0 = u >> b;
            let alpha = u & ((1i64 << b) - 1);
            (wrap(i0), wrap(i0 + 1), alpha)
        } else {
            let i = wrap(u >> b);
            (i, i, 0)
        }
    }
    fn wide_weight_zero(&self) -> i64 {
        0
    }
    /// Σ tₖ·Π(axis weights) in units of 2^(−dims·B) of a texel code, rounded once, then converted
    /// to the transfer slot by rdiv(·, M_texel) after multiplying by M_t.
    #[inline]
    fn tex_filter(&self, t: &[u16], w: &[i64]) -> u16 {
        let b = self.weight_bits;
        let one = 1i64 << b;
        let shift = b * w.len() as u32;
        // The same formula in 64 bits when it provably fits: Σ t·Πw ≤ 2^16·2^shift, times
        // M_t ≤ 2^16, times 2 for the rounding: 2^(33 + shift) ≤ 2^62.
        if shift <= 29 {
            let sum: i64 = match (t, w) {
                // Trilinear (a 3D texture: Stage 4 of caustics.pipe) written out: the corner
                // weights' products shared, the same exact integer sum as the loop below.
                (&[t0, t1, t2, t3, t4, t5, t6, t7], &[w0, w1, w2]) => {
                    let (a0, a1, a2) = (one - w0, one - w1, one - w2);
                    let (y0z0, y1z0, y0z1, y1z1) = (a1 * a2, w1 * a2, a1 * w2, w1 * w2);
                    let t = |x: u16| x as i64;
                    (t(t0) * a0 + t(t1) * w0) * y0z0
                        + (t(t2) * a0 + t(t3) * w0) * y1z0
                        + (t(t4) * a0 + t(t5) * w0) * y0z1
                        + (t(t6) * a0 + t(t7) * w0) * y1z1
                }
                _ => t
                    .iter()
                    .enumerate()
                    .map(|(k, &tk)| tk as i64 * corner_weight(k, w, one))
                    .sum(),
            };
            return self.texel_sum_to_code(sum, shift);
        }
        self.tex_filter_wide(t, w)
    }
    /// [`Fixed::tex_filter`]'s 64-bit sum with each corner's weight Π(axis weights) made once
    /// for every component: Σₖ tₖ·Wₖ is the same exact integer as the per-component forms.
    #[inline]
    fn tex_filter_corners(&self, corners: &[[u16; 4]], w: &[i64], wanted: [bool; 4]) -> [u16; 4] {
        let b = self.weight_bits;
        let shift = b * w.len() as u32;
        debug_assert!(corners.len() == 1 << w.len() && corners.len() <= 8);
        let mut out = corners[0];
        if shift > 29 {
            let mut t = [0u16; 8];
            for c in (0..4).filter(|&c| wanted[c]) {
                for (tk, k) in t.iter_mut().zip(corners) {
                    *tk = k[c];
                }
                out[c] = self.tex_filter_wide(&t[..corners.len()], w);
            }
            return out;
        }
        let one = 1i64 << b;
        let mut sum = [0i64; 4];
        for (k, corner) in corners.iter().enumerate() {
            let wk = corner_weight(k, w, one);
            for c in 0..4 {
                sum[c] += corner[c] as i64 * wk;
            }
        }
        for c in (0..4).filter(|&c| wanted[c]) {
            out[c] = self.texel_sum_to_code(sum[c], shift);
        }
        out
    }

    fn one_minus(&self, f: u16) -> u16 {
        self.max[Slot::Fb as usize] as u16 - f
    }
    fn min(&self, a: u16, b: u16) -> u16 {
        a.min(b)
    }
    fn max(&self, a: u16, b: u16) -> u16 {
        a.max(b)
    }
    /// clamp(rdiv(s·fs ± d·fd, M_f), 0, M_f).
    fn blend_sum(&self, s: u16, fs: u16, d: u16, fd: u16, subtract: bool) -> u16 {
        let m = self.max[Slot::Fb as usize];
        if fs as i64 == m && fd as i64 == m {
            // ONE, ONE: s·M ± d·M is a multiple of M, so the rounded quotient is exactly s ± d
            // under either rounding rule (the same value, without the division).
            let (s, d) = (s as i64, d as i64);
            let x = if subtract { s - d } else { s + d };
            return x.clamp(0, m) as u16;
        }
        let (a, b) = (s as i64 * fs as i64, d as i64 * fd as i64);
        let x = if subtract { a - b } else { a + b };
        self.rdiv_by(x.max(0), self.div_f).min(m) as u16
    }

    /// While 4·M_f² + 2·M_f < 2³¹ (framebuffers of up to 14 bits), every numerator of the
    /// rounded quotient fits [`PosDiv`]'s 64-bit path: the run is written as one loop of
    /// 32-bit products and one 32×32→64 multiply per sample, with the rounding and the
    /// equation chosen outside it, which the compiler turns into vector code.
    fn blend_sum_span(
        &self,
        s: &[u16],
        fs: &[u16],
        d: &[u16],
        fd: &[u16],
        subtract: bool,
        out: &mut [u16],
    ) {
        let m = self.max[Slot::Fb as usize];
        if 4 * m * m + 2 * m >= PosDiv::SMALL as i64 {
            return blend_sum_each(self, s, fs, d, fd, subtract, out);
        }
        let div = self.div_f;
        let (bias, mul, shift, m) = (
            if self.nearest { div.d as u32 } else { 0 },
            // m < 2³² for every divisor but 1 (see PosDiv), so the product is a 32×32→64 one.
            u32::try_from(div.m).expect("a framebuffer divisor above 1"),
            div.shift,
            m as u32,
        );
        // ⌊num/D⌋ with num = 2x + M (nearest) or x (truncate): the same numerator as
        // `rdiv_by`, whose divisor D is 2M or M.
        let twice = if self.nearest { 2 } else { 1 };
        let run = |sub: bool, out: &mut [u16]| {
            for ((((o, &s), &fs), &d), &fd) in out.iter_mut().zip(s).zip(fs).zip(d).zip(fd) {
                let (a, b) = (s as u32 * fs as u32, d as u32 * fd as u32);
                let x = if sub { a.saturating_sub(b) } else { a + b };
                let q = ((twice * x + bias) as u64 * mul as u64) >> shift;
                *o = (q as u32).min(m) as u16;
            }
        };
        if subtract {
            run(true, out)
        } else {
            run(false, out)
        }
    }

    /// rdiv(K·c·M_a, 2^F·M_f), clamped to ±M_a (in 128 bits: s32 buffers overflow 64).
    fn accum_scaled(&self, c: u16, v: i64) -> i32 {
        if self.accum_fits_i64 {
            let m = self.max[Slot::Fb as usize];
            let x = self.rdiv(v * c as i64 * self.accum_max, m << self.matrix_frac);
            return x.clamp(-self.accum_max, self.accum_max) as i32;
        }
        let m = self.max[Slot::Fb as usize] as i128;
        let x = self.rdiv128(
            v as i128 * c as i128 * self.accum_max as i128,
            m << self.matrix_frac,
        );
        x.clamp(-self.accum_max as i128, self.accum_max as i128) as i32
    }
    fn accum_const(&self, v: f64) -> i32 {
        let x = v.clamp(-1.0, 1.0) * self.accum_max as f64;
        (if self.nearest {
            (x + 0.5).floor()
        } else {
            x.floor()
        }) as i32
    }
    fn accum_add(&self, a: i32, b: i32) -> i32 {
        (a as i64 + b as i64).clamp(-self.accum_max, self.accum_max) as i32
    }
    /// rshift(a·K, F), clamped.
    fn accum_mul(&self, a: i32, v: i64) -> i32 {
        self.rshift(a as i64 * v, self.matrix_frac)
            .clamp(-self.accum_max, self.accum_max) as i32
    }
    /// clamp(rdiv(K·a·M_f, 2^F·M_a), 0, M_f).
    fn accum_return(&self, a: i32, v: i64) -> u16 {
        if self.accum_fits_i64 {
            let m = self.max[Slot::Fb as usize];
            let x = self.rdiv(v * a as i64 * m, self.accum_max << self.matrix_frac);
            return x.clamp(0, m) as u16;
        }
        let m = self.max[Slot::Fb as usize] as i128;
        let x = self.rdiv128(
            v as i128 * a as i128 * m,
            (self.accum_max as i128) << self.matrix_frac,
        );
        x.clamp(0, m) as u16
    }
    fn accum_value(&self, a: i32) -> f64 {
        a as f64 / self.accum_max as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arith::Float;

    fn gl8() -> Fixed {
        Fixed::new(&Profile::gl8())
    }

    /// [`PosDiv::div`] is ⌊n/D⌋ for the divisor of every unorm width under both roundings:
    /// every numerator below 2²⁰, those next to each multiple of D up to 2³², those next to
    /// the 64-bit path's bound, and random ones of up to 40 bits.
    #[test]
    fn strength_reduced_division_is_exact() {
        let mut rng = xorshift(0x5eed);
        for bits in 1..=16u32 {
            for nearest in [false, true] {
                let m = (1i64 << bits) - 1;
                let div = PosDiv::new(m, nearest);
                let d = if nearest { 2 * m } else { m } as u64;
                let check = |n: u64| assert_eq!(div.div(n), n / d, "{n} / {d}");
                (0..1 << 20).for_each(check);
                let mut k = d;
                while k < 1 << 32 {
                    (k - 1..=k + 1).for_each(check);
                    k += d * (1 + k / (d << 12));
                }
                (PosDiv::SMALL - 3..PosDiv::SMALL + 3).for_each(check);
                for _ in 0..100_000 {
                    check(rng() >> 24);
                }
            }
        }
    }

    /// [`Arith::blend_sum_span`] (its 32-bit loop up to 14-bit framebuffers) is
    /// [`Arith::blend_sum`] of each sample, at the widths either side of the loop's bound,
    /// under both roundings, adding and subtracting, the ends of the range included.
    #[test]
    fn blend_sum_span_is_blend_sum() {
        let mut rng = xorshift(77);
        for profile in [
            "gl8",
            "gl8,round=truncate",
            "gl12",
            "fb=unorm14",
            "fb=unorm14,round=truncate",
            "fb=unorm15",
            "gl16",
        ] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let m = ar.max[Slot::Fb as usize] as u64;
            let mut pick = || match rng() % 8 {
                0 => 0,
                1 => m as u16,
                2 => (m - 1) as u16,
                _ => (rng() % (m + 1)) as u16,
            };
            let n = 4096;
            let runs: Vec<Vec<u16>> = (0..4).map(|_| (0..n).map(|_| pick()).collect()).collect();
            for subtract in [false, true] {
                let mut out = vec![0; n];
                ar.blend_sum_span(&runs[0], &runs[1], &runs[2], &runs[3], subtract, &mut out);
                for i in 0..n {
                    let (s, fs, d, fd) = (runs[0][i], runs[1][i], runs[2][i], runs[3][i]);
                    assert_eq!(
                        out[i],
                        ar.blend_sum(s, fs, d, fd, subtract),
                        "{profile}: {s}·{fs} ± {d}·{fd}"
                    );
                }
            }
        }
    }

    /// A xorshift64 generator: the same operands on every run and platform.
    fn xorshift(mut seed: u64) -> impl FnMut() -> u64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        }
    }

    /// Filtering every component of the corners at once gives `tex_filter`'s sample of each:
    /// 1, 2 and 3 axes, weights from 0 to one, texel formats wider and narrower than the
    /// transfer's, truncating and to nearest, and the unwanted components left alone.
    #[test]
    fn tex_filter_corners_equals_tex_filter_per_component() {
        let mut next = xorshift(0xD1B5_4A32_D192_ED03);
        for profile in [
            "gl8",
            "gl12,round=truncate",
            "transfer=unorm10,texel=unorm6,weight=5",
            "gl16,weight=9",
        ] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let one = 1i64 << ar.weight_bits;
            let xmax = ar.max[Slot::Texel as usize] as u64;
            for trial in 0..300 {
                let dims = 1 + trial % 3;
                let corners: Vec<[u16; 4]> = (0..1 << dims)
                    .map(|_| [0; 4].map(|_| (next() % (xmax + 1)) as u16))
                    .collect();
                let w: Vec<i64> = (0..dims)
                    .map(|_| match next() % 4 {
                        0 => 0,
                        1 => one,
                        _ => (next() % (one as u64 + 1)) as i64,
                    })
                    .collect();
                let wanted = [0; 4].map(|_| next() % 3 != 0);
                let got = ar.tex_filter_corners(&corners, &w, wanted);
                for c in 0..4 {
                    let t: Vec<u16> = corners.iter().map(|k| k[c]).collect();
                    if wanted[c] {
                        assert_eq!(
                            got[c],
                            ar.tex_filter(&t, &w),
                            "{profile} {corners:?} {w:?} component {c}"
                        );
                    }
                }
            }
        }
    }

    /// The fixed-point colour matrix over a span gives the samples of the formula — each
    /// component `finish(Σ mac, Matrix)` — for matrices of every sign and size the profile
    /// holds (sums below 0, above the largest code, on ties) and every code.
    #[test]
    fn matrix_span_equals_mac_and_finish() {
        let mut next = xorshift(0x2545_F491_4F6C_DD1D);
        for profile in ["gl8", "gl12,round=truncate", "gl16", "gl10,matrix=s4.1"] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let (lo, hi) = ar.matrix_range;
            let unit = 1i64 << ar.frac(CoefKind::Matrix);
            let span: Vec<[u16; 4]> = (0..300)
                .map(|i| [0; 4].map(|_| (next() % (ar.tmax() as u64 + 1)) as u16 | (i == 0) as u16))
                .collect();
            for trial in 0..40 {
                let m: [[i64; 4]; 4] = [[0; 4]; 4].map(|row| {
                    row.map(|_| match trial % 3 {
                        // Anywhere in the range, near ±1, or a small fraction (ties).
                        0 => lo + (next() % (hi - lo + 1) as u64) as i64,
                        1 => {
                            (unit + (next() % 5) as i64 - 2).clamp(lo, hi)
                                * if next() % 2 == 0 { 1 } else { -1 }
                        }
                        _ => ((next() % 9) as i64 - 4).clamp(lo, hi),
                    })
                });
                let mut got = span.clone();
                ar.matrix_span(&m, &mut got);
                for (p, g) in span.iter().zip(&got) {
                    for r in 0..4 {
                        let w = (0..4).fold(ar.wide_zero(), |w, c| ar.mac(w, p[c], m[r][c]));
                        assert_eq!(
                            g[r],
                            ar.finish(w, CoefKind::Matrix),
                            "{profile} {m:?} {p:?} row {r}"
                        );
                    }
                }
            }
        }
    }

    /// Either side of the bound below which the matrix sums run in 32 bits: a row whose
    /// |coefficients| sum to the most that fits and one more, over the largest codes (and
    /// over codes that make the sum negative), gives the formula's samples.
    #[test]
    fn matrix_span_either_side_of_the_32_bit_bound() {
        for profile in ["gl16", "gl16,round=truncate", "gl12,matrix=s8.12"] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let (top, hi) = (ar.tmax(), ar.matrix_range.1);
            let bias = ar.shift_to_code(ar.frac(CoefKind::Matrix)).bias;
            let fits = (i32::MAX as i64 - bias) / top;
            assert!(fits < 4 * hi, "{profile}: the bound is out of the range");
            for total in [fits, fits + 1] {
                let k = [0, 1, 2, 3].map(|j| (total / 4 + (j < total % 4) as i64).min(hi));
                assert_eq!(k.iter().sum::<i64>(), total);
                for sign in [1, -1] {
                    let m = [k.map(|k| k * sign), [0, 0, 0, hi], [hi, 0, 0, 0], [0; 4]];
                    let span = vec![[top as u16; 4], [top as u16, 1, 0, 7]];
                    let mut got = span.clone();
                    ar.matrix_span(&m, &mut got);
                    for (p, g) in span.iter().zip(&got) {
                        for r in 0..4 {
                            let w = (0..4).fold(ar.wide_zero(), |w, c| ar.mac(w, p[c], m[r][c]));
                            let want = ar.finish(w, CoefKind::Matrix);
                            assert_eq!(g[r], want, "{profile} Σ|k| = {total} {p:?} row {r}");
                        }
                    }
                }
            }
        }
    }

    /// The span form of the rounding at the end of a convolution gives `finish`'s samples one
    /// by one: to nearest and truncating, kernel and matrix fractions, sums that round to
    /// ties, sums far below 0 and above the largest code, and the kept components.
    #[test]
    fn finish_span_equals_finish() {
        let mut next = xorshift(0x9E37_79B9_7F4A_7C15);
        for profile in [
            "gl8",
            "gl12,round=truncate",
            "gl16,kernel=s14.16",
            "gl10,kernel=s8.1,matrix=s4.1",
        ] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            for kind in [CoefKind::Kernel, CoefKind::Matrix] {
                let f = ar.frac(kind);
                let unit = (ar.tmax() << f) as u64;
                let acc: Vec<[i64; 4]> = (0..200)
                    .map(|i| {
                        [0; 4].map(|_| match i % 4 {
                            // Around the codes, ties included (k·2^F ± 2^(F−1)).
                            0 => {
                                ((next() % (unit + 3)) as i64 - 1) & !((1i64 << f >> 1) - 1).max(0)
                            }
                            1 => (next() % (2 * unit + 2)) as i64 - unit as i64 / 2,
                            2 => (next() >> 2) as i64 - (1i64 << 61),
                            _ => (next() % 7) as i64 - 3,
                        })
                    })
                    .collect();
                let keep: Vec<[u16; 4]> = (0..200).map(|_| [0; 4].map(|_| next() as u16)).collect();
                for conv in [[true; 4], [true, false, true, false], [false; 4]] {
                    let mut out = vec![[0u16; 4]; acc.len()];
                    ar.finish_span(&acc, &keep, &mut out, conv, kind);
                    for i in 0..acc.len() {
                        for c in 0..4 {
                            let want = if conv[c] {
                                ar.finish(acc[i][c], kind)
                            } else {
                                keep[i][c]
                            };
                            assert_eq!(out[i][c], want, "{profile} {kind:?} {} c{c}", acc[i][c]);
                        }
                    }
                }
            }
        }
    }

    /// The span form of the convolution's multiply-add (AVX2 where the CPU has it) gives the
    /// integers of `mac` one by one, up to the largest coefficients (31 bits) and samples.
    #[test]
    fn mac_span_equals_mac() {
        let ar = Fixed::new(&Profile::parse("gl16,kernel=s14.16").unwrap());
        let mut next = xorshift(0x2545_F491_4F6C_DD1D);
        for len in [0usize, 1, 3, 8, 61] {
            let line: Vec<[u16; 4]> = (0..len)
                .map(|_| [0; 4].map(|_| (next() % 65536) as u16))
                .collect();
            let start: Vec<[i64; 4]> = (0..len)
                .map(|_| [0; 4].map(|_| (next() >> 20) as i64 - (1 << 43)))
                .collect();
            let extremes = [i32::MIN as i64 + 1, i32::MAX as i64, -1, 0];
            let random = [0; 4].map(|_| (next() as i32) as i64);
            for k in [extremes, random] {
                let mut span = start.clone();
                ar.mac_span(&mut span, &line, k);
                for i in 0..len {
                    for c in 0..4 {
                        assert_eq!(
                            span[i][c],
                            ar.mac(start[i][c], line[i][c], k[c]),
                            "{len} {k:?}"
                        );
                    }
                }
            }
        }
    }

    /// The row form of a separable filter's second pass equals the 128-bit per-pixel formula,
    /// on its 64-bit path (sums that fit) and its fallback (row sums near the 64-bit limit).
    #[test]
    fn separable_row_equals_the_per_pixel_formula() {
        for profile in ["gl8", "gl16,kernel=s14.16", "gl12,round=truncate"] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let mut next = xorshift(0x9E37_79B9_7F4A_7C15);
            // In range: row sums up to M·2^F and column taps summing to at most 2^F, so that
            // outputs fall inside [0, M] and the rounding shows; then row sums near 2^62,
            // which take the 128-bit fallback.
            let (m, f) = (ar.tmax(), ar.kernel_frac);
            for (huge, taps, len) in [(false, 3usize, 70usize), (false, 15, 9), (true, 2, 5)] {
                let rows: Vec<Vec<[i64; 4]>> = (0..taps)
                    .map(|_| {
                        (0..len)
                            .map(|_| {
                                [0; 4].map(|_| match huge {
                                    false => (next() % ((m << f) as u64 + 1)) as i64,
                                    true => (next() >> 2) as i64 - (1 << 61),
                                })
                            })
                            .collect()
                    })
                    .collect();
                let column: Vec<[i64; 4]> = (0..taps)
                    .map(|_| [0; 4].map(|_| (next() % ((1u64 << f) / taps as u64 + 1)) as i64))
                    .collect();
                let refs: Vec<&[[i64; 4]]> = rows.iter().map(|r| r.as_slice()).collect();
                let conv = [true, false, true, true];
                let mut out = vec![[7u16; 4]; len];
                // The sums' own largest magnitude: the tightest bound a caller may promise.
                let bound = [0, 1, 2, 3].map(|c| {
                    rows.iter()
                        .flatten()
                        .map(|w| w[c].unsigned_abs())
                        .max()
                        .unwrap_or(0)
                });
                ar.finish_separable_row(&refs, &column, &mut out, conv, bound);
                for i in 0..len {
                    for c in 0..4 {
                        let want = if conv[c] {
                            let w: Vec<i64> = rows.iter().map(|r| r[i][c]).collect();
                            let k: Vec<i64> = column.iter().map(|k| k[c]).collect();
                            ar.finish_separable(&w, &k)
                        } else {
                            7
                        };
                        assert_eq!(out[i][c], want, "{profile} huge {huge}, pixel {i} c {c}");
                    }
                }
            }
        }
    }

    /// The bound a separable filter's second pass relies on holds for every row of transfer
    /// samples and is reached by the worst one (M_t under the positive taps, 0 under the
    /// negative ones), so it is neither broken nor loose.
    #[test]
    fn separable_sum_bound_is_the_largest_row_sum() {
        let mut next = xorshift(0xD1B5_4A32_D192_ED03);
        for profile in ["gl8", "gl16,kernel=s14.16"] {
            let ar = Fixed::new(&Profile::parse(profile).unwrap());
            let (lo, hi) = ar.kernel_range;
            for taps in [1usize, 3, 15] {
                let row: Vec<[i64; 4]> = (0..taps)
                    .map(|_| [0; 4].map(|_| lo + (next() % (hi - lo + 1) as u64) as i64))
                    .collect();
                let bound = ar.separable_sum_bound(&row);
                let m = ar.tmax();
                for c in 0..4 {
                    let sum = |s: &dyn Fn(i64) -> i64| -> u64 {
                        row.iter()
                            .map(|k| s(k[c]) * k[c])
                            .sum::<i64>()
                            .unsigned_abs()
                    };
                    let worst = sum(&|k| if k > 0 { m } else { 0 })
                        .max(sum(&|k| if k < 0 { m } else { 0 }));
                    assert_eq!(bound[c], worst, "{profile} taps {taps} c {c}");
                    for _ in 0..50 {
                        let s: Vec<i64> = (0..taps)
                            .map(|_| (next() % (m as u64 + 1)) as i64)
                            .collect();
                        let random: i64 = row.iter().zip(&s).map(|(k, s)| s * k[c]).sum();
                        assert!(random.unsigned_abs() <= bound[c]);
                    }
                }
            }
        }
    }

    /// The strength-reduced divisions, the per-code shortcuts and the M_x = M_t filter shortcut
    /// give exactly the documented formulas, written here with plain `rdiv` (random operands,
    /// every fixed profile shape: widths 7–16, both roundings, texel ≠ transfer).
    #[test]
    fn fast_formulas_equal_the_plain_ones() {
        let profiles = [
            "gl8",
            "gl10",
            "gl12",
            "gl16",
            "gl12,round=truncate",
            "transfer=unorm10,table=unorm12,fb=unorm8,accum=s16,kernel=s4.12",
            "transfer=unorm12,table=unorm7,texcoord=unorm9,texel=unorm16,fb=unorm16,weight=6,kernel=s6.20,matrix=s3.13,accum=s32,round=truncate",
        ];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |m: i64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % (m as u64 + 1)) as i64
        };
        for name in profiles {
            let f = Fixed::new(&Profile::parse(name).unwrap());
            let (mt, mf, mx, mc) = (f.max[0], f.max[3], f.max[2], f.texcoord_max);
            for _ in 0..20_000 {
                let (a, b) = (next(mt) as u16, next(mt) as u16);
                assert_eq!(
                    f.mul(a, b) as i64,
                    f.rdiv(a as i64 * b as i64, mt),
                    "{name}"
                );
                let (s, fs, d, fd) = (next(mf), next(mf), next(mf), next(mf));
                // Random factors, and ONE/ONE, which takes the division-free path.
                for (sub, fs, fd) in [
                    (false, fs, fd),
                    (true, fs, fd),
                    (false, mf, mf),
                    (true, mf, mf),
                ] {
                    let x = if sub {
                        s * fs - d * fd
                    } else {
                        s * fs + d * fd
                    };
                    let want = f.rdiv(x.max(0), mf).min(mf);
                    assert_eq!(
                        f.blend_sum(s as u16, fs as u16, d as u16, fd as u16, sub) as i64,
                        want
                    );
                }
                let width = 1 + next(5000) as usize;
                let want =
                    ((2 * a as i64 * (width as i64 - 1) + mt) as f64 / (2 * mt) as f64).floor();
                assert_eq!(f.index(a, width), want as usize, "{name} index");
                let size = 1 + next(300) as u32;
                let bits = f.weight_bits;
                let c = f.rdiv(a as i64 * mc, mt);
                let u = f.rdiv(c * size as i64 * (1 << bits), mc);
                let (i0, i1, w) = f.tex_axis(a, size, true, false);
                let u0 = u - (1 << (bits - 1));
                let lo = (u0 >> bits).clamp(0, size as i64 - 1) as u32;
                let hi = ((u0 >> bits) + 1).clamp(0, size as i64 - 1) as u32;
                assert_eq!(
                    (i0, i1, w),
                    (lo, hi, u0 & ((1 << bits) - 1)),
                    "{name} tex_axis"
                );
                let t = [
                    next(mx) as u16,
                    next(mx) as u16,
                    next(mx) as u16,
                    next(mx) as u16,
                ];
                let wts = [next((1 << bits) - 1), next((1 << bits) - 1)];
                let one = 1i64 << bits;
                let sum = t[0] as i64 * (one - wts[0]) * (one - wts[1])
                    + t[1] as i64 * wts[0] * (one - wts[1])
                    + t[2] as i64 * (one - wts[0]) * wts[1]
                    + t[3] as i64 * wts[0] * wts[1];
                let want = f.rdiv128(sum as i128 * mt as i128, (mx as i128) << (2 * bits));
                assert_eq!(
                    f.tex_filter(&t, &wts) as i128,
                    want.clamp(0, mt as i128),
                    "{name} filter"
                );
                // Accumulation: the 64-bit form (where the bound allows it) is the 128-bit one.
                let (ma, (klo, khi)) = (f.accum_max, f.matrix_range);
                let v = klo + next(khi - klo);
                let acc = next(2 * ma) - ma;
                let want = f.rdiv128(
                    v as i128 * s as i128 * ma as i128,
                    (mf as i128) << f.matrix_frac,
                );
                assert_eq!(
                    f.accum_scaled(s as u16, v) as i128,
                    want.clamp(-ma as i128, ma as i128)
                );
                let want = f.rdiv128(
                    v as i128 * acc as i128 * mf as i128,
                    (ma as i128) << f.matrix_frac,
                );
                assert_eq!(
                    f.accum_return(acc as i32, v) as i128,
                    want.clamp(0, mf as i128)
                );
            }
        }
    }

    #[test]
    fn rounding_rules() {
        let f = gl8();
        assert_eq!(f.rdiv(5, 2), 3); // 2.5 → 3 (ties up)
        assert_eq!(f.rdiv(-5, 2), -2); // −2.5 → −2 (ties toward +∞)
        assert_eq!(f.rdiv(7, 3), 2);
        assert_eq!(f.rshift(0x180, 8), 2); // 1.5 → 2
        assert_eq!(f.rshift(-0x180, 8), -1); // −1.5 → −1
        let t = Fixed::new(&Profile::parse("gl8,round=truncate").unwrap());
        assert_eq!(t.rdiv(5, 2), 2);
        assert_eq!(t.rshift(0x1ff, 8), 1);
    }

    #[test]
    fn table_index_matches_gl_rounding() {
        let f = gl8();
        // width 2: index = round(q/255); 127 → 0, 128 → 1.
        assert_eq!(f.index(127, 2), 0);
        assert_eq!(f.index(128, 2), 1);
        // width 1: always 0.
        assert_eq!(f.index(255, 1), 0);
        // width 256: identity.
        for q in 0..=255 {
            assert_eq!(f.index(q, 256), q as usize);
        }
        // width 16: round(q·15/255) = round(q/17).
        assert_eq!(f.index(8, 16), 0);
        assert_eq!(f.index(9, 16), 1); // 9/17 = 0.53
        assert_eq!(f.index(255, 16), 15);
    }

    #[test]
    fn scale_bias_formula() {
        let f = gl8();
        // 0.5·q + 0.25 with q = 100: 50 + 63.75 = 113.75 → 114.
        let k = f.coef(0.5, CoefKind::Matrix).unwrap();
        let b = f.coef(0.25, CoefKind::Matrix).unwrap();
        let w = f.add_bias(f.mac(0, 100, k), b);
        assert_eq!(f.finish(w, CoefKind::Matrix), 114);
        // Negative results clamp to 0, large to 255.
        let m1 = f.coef(-1.0, CoefKind::Matrix).unwrap();
        assert_eq!(f.finish(f.mac(0, 100, m1), CoefKind::Matrix), 0);
        let two = f.coef(2.0, CoefKind::Matrix).unwrap();
        assert_eq!(f.finish(f.mac(0, 200, two), CoefKind::Matrix), 255);
    }

    #[test]
    fn coefficient_range_is_enforced() {
        let f = gl8();
        // gl8 coefficients are s8.12: [−256, 256 − 2^−12].
        assert!(f.coef(255.9, CoefKind::Kernel).is_ok());
        assert!(f.coef(256.0, CoefKind::Kernel).is_err());
        assert!(f.coef(-256.0, CoefKind::Kernel).is_ok());
        assert!(f.coef(-256.001, CoefKind::Kernel).is_err());
        let i: Float<f64> = Float::new(&Profile::ideal());
        assert!(i.coef(1e7, CoefKind::Kernel).is_err());
        assert!(i.coef(f64::NAN, CoefKind::Kernel).is_err());
    }

    #[test]
    fn convert_between_widths() {
        let p = Profile::parse("gl8,fb=unorm12").unwrap();
        let f = Fixed::new(&p);
        assert_eq!(f.convert(255, Slot::Transfer, Slot::Fb), 4095);
        assert_eq!(f.convert(1, Slot::Transfer, Slot::Fb), 16); // 4095/255 = 16.06
        assert_eq!(f.convert(4095, Slot::Fb, Slot::Transfer), 255);
        assert_eq!(f.convert(8, Slot::Fb, Slot::Transfer), 0); // 0.498 → 0
        assert_eq!(f.convert(9, Slot::Fb, Slot::Transfer), 1);
    }

    #[test]
    fn texture_addressing_nearest_and_linear() {
        let f = gl8();
        // 4 texels, coordinate 1.0 → NEAREST clamps to the last texel, REPEAT wraps to 0.
        assert_eq!(f.tex_axis(255, 4, false, false).0, 3);
        assert_eq!(f.tex_axis(255, 4, false, true).0, 0);
        assert_eq!(f.tex_axis(0, 4, false, false).0, 0);
        // LINEAR near the centre of texel 1: q = 96 is 0.37647, u = rdiv(96·4·256, 255) = 386
        // (1.5078 texels), minus half a texel: 258 → i0 = 1, α = 2/256.
        let (i0, i1, a) = f.tex_axis(96, 4, true, false);
        assert_eq!((i0, i1, a), (1, 2, 2));
        // q = 128: u = rdiv(128·1024, 255) = 514, minus 128: 386 → i0 = 1, α = 130.
        let (i0, i1, a) = f.tex_axis(128, 4, true, false);
        assert_eq!((i0, i1), (1, 2));
        assert_eq!(a, 130);
        // Filtering 0 and 255 with weight 128/256 gives 127.5 → 128.
        assert_eq!(f.tex_filter(&[0, 255], &[128]), 128);
    }

    #[test]
    fn tex_filter_64_bit_path_equals_the_128_bit_formula() {
        // The i64 fast path must give exactly rdiv(M_t·Σ t·Πw, M_x·2^(dB)) computed in i128.
        for profile in ["gl8", "gl10", "gl8,texel=unorm16"] {
            let f = Fixed::new(&Profile::parse(profile).unwrap());
            let b = f.weight_bits;
            let mut seed = 12345u64;
            let mut next = |m: i64| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 33) as i64) % m
            };
            for dims in 1..=3usize {
                for _ in 0..2000 {
                    let t: Vec<u16> = (0..1 << dims)
                        .map(|_| next(f.max[Slot::Texel as usize] + 1) as u16)
                        .collect();
                    let w: Vec<i64> = (0..dims).map(|_| next(1 << b)).collect();
                    let mut sum: i128 = 0;
                    for (k, &tk) in t.iter().enumerate() {
                        let mut p = tk as i128;
                        for (a, &wa) in w.iter().enumerate() {
                            p *= if k >> a & 1 == 1 { wa } else { (1 << b) - wa } as i128;
                        }
                        sum += p;
                    }
                    let num = sum * f.tmax() as i128;
                    let den = (f.max[Slot::Texel as usize] as i128) << (b * dims as u32);
                    let want =
                        ((2 * num + den).div_euclid(2 * den)).clamp(0, f.tmax() as i128) as u16;
                    assert_eq!(f.tex_filter(&t, &w), want, "{profile} dims {dims}");
                }
            }
        }
    }

    #[test]
    fn blend_and_accum_formulas() {
        let f = gl8();
        // src 200·(255−100)/255 + dst 50·100/255 → (31000 + 5000)/255 = 141.18 → 141.
        assert_eq!(f.blend_sum(200, 155, 50, 100, false), 141);
        assert_eq!(f.blend_sum(50, 255, 200, 255, true), 0);
        // accum: load 1.0·128 → 128/255·32767 = 16447.6 → 16448.
        let one = f.coef(1.0, CoefKind::Matrix).unwrap();
        assert_eq!(f.accum_scaled(128, one), 16448);
        let neg = f.coef(-0.5, CoefKind::Matrix).unwrap();
        let a = f.accum_scaled(255, neg);
        // −0.5·32767 = −16383.5: ties go toward +∞, so −16383.
        assert_eq!(a, -16383);
    }
}
