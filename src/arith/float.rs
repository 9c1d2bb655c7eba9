//! The float path: [`Float<F>`], the arithmetic (in f32 or f64, the [`Real`] types) of every
//! profile that is not all fixed point, emulating its unorm stores by clamping and rounding to
//! their grids; the float limits ([`FLOAT_COEF_LIMIT`], [`FLOAT_PIXEL_LIMIT`]); and
//! [`FloatParams`] for backends that re-implement it.

use super::{
    Arith, ClampCounter, ClampCounts, CoefKind, SITE_ACCUM, SITE_FINAL, SITE_INDEX, SITE_TEXCOORD,
    Slot,
};
use crate::precision::{AccumFormat, CoefFormat, Format, Profile, Rounding};
use std::fmt::Debug;

/// The float types the float path computes in.
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + PartialEq
    + PartialOrd
    + Debug
    + 'static
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn floor(self) -> Self;
}
impl Real for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn floor(self) -> f32 {
        // |x| < 2^23 is below f32's integer threshold; larger values (and NaN) are integral.
        if !(self.abs() < 8_388_608.0) {
            return self;
        }
        let t = self as i32 as f32;
        (if t > self { t - 1.0 } else { t }).copysign(self)
    }
}
impl Real for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    fn from_f64(v: f64) -> f64 {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    #[inline]
    fn floor(self) -> f64 {
        floor64(self)
    }
}

/// ⌊x⌋, bit-identical to `f64::floor` but without its libm call (x86-64's baseline has no
/// rounding instruction, and the float path floors on every unorm store and texture address):
/// truncate through i64 and step down below a negative non-integer. Magnitudes ≥ 2^52 (and NaN,
/// ±∞) are integral already; `copysign` keeps the sign of zero (⌊−0⌋ = −0, ⌊−0.5⌋ = −1).
#[inline]
pub fn floor64(x: f64) -> f64 {
    if !(x.abs() < 4_503_599_627_370_496.0) {
        return x;
    }
    let t = x as i64 as f64;
    (if t > x { t - 1.0 } else { t }).copysign(x)
}

/// How a float-path slot stores values: clamped or not, and on which grid.
#[derive(Clone, Copy, Debug)]
struct FloatSlot<F> {
    clamp: bool,
    /// 2ᴺ−1 for an emulated unorm format.
    grid: Option<F>,
}

/// Float arithmetic (f32 or f64) for every profile that is not all fixed point.
#[derive(Clone, Debug)]
pub struct Float<F> {
    slots: [FloatSlot<F>; 4],
    texcoord: FloatSlot<F>,
    /// 2^F and the range, for coefficient formats that are fixed point in a float profile.
    kernel: Option<(f64, f64, f64)>,
    matrix: Option<(f64, f64, f64)>,
    weight_grid: Option<F>,
    /// 2^(N−1) − 1 for an emulated sN accumulation buffer.
    accum_grid: Option<F>,
    nearest: bool,
    /// Set by [`Float::count_clamps`]: every clamp below is tallied here.
    counter: Option<std::sync::Arc<ClampCounter>>,
}

fn float_slot<F: Real>(f: Format) -> FloatSlot<F> {
    match f {
        Format::Unorm(n) => FloatSlot {
            clamp: true,
            grid: Some(F::from_f64(((1u64 << n) - 1) as f64)),
        },
        // In a float transfer format nothing clamps between stages: GL clamps only at colour
        // table indexing, histogram indexing and final conversion.
        Format::F32 | Format::F64 => FloatSlot {
            clamp: false,
            grid: None,
        },
    }
}

/// Largest magnitude a float coefficient may have, so that no sum can overflow to infinity.
pub const FLOAT_COEF_LIMIT: f64 = 1.0e6;

/// The largest magnitude of a float pixel value (float image files, inline pixels, the
/// convolution border colour): values of this size keep every later sum far from the f32
/// range, so no stage can overflow to infinity.
pub const FLOAT_PIXEL_LIMIT: f64 = 1.0e6;

/// Checks a float pixel value against [`FLOAT_PIXEL_LIMIT`] (and for NaN and infinity).
pub fn check_float_pixel(v: f64) -> Result<(), String> {
    if v.is_finite() && v.abs() <= FLOAT_PIXEL_LIMIT {
        Ok(())
    } else {
        Err(format!(
            "{v} is not a float pixel value (finite, at most {FLOAT_PIXEL_LIMIT:e} in magnitude)"
        ))
    }
}

/// The constants of a float profile's arithmetic, for backends that re-implement it (the wgpu
/// backend): read-only, so every formula stays defined in this file alone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloatParams<F> {
    /// Whether each slot (indexed by `Slot as usize`) clamps to [0,1] when a value is stored.
    pub slot_clamp: [bool; 4],
    /// 2ᴺ−1 for a slot whose format is an emulated unorm.
    pub slot_grid: [Option<F>; 4],
    /// The texcoord format's grid (texture coordinates are always clamped).
    pub texcoord_grid: Option<F>,
    /// 2^B for LINEAR weights of B bits.
    pub weight_grid: Option<F>,
    /// 2^(N−1) − 1 for an emulated sN accumulation buffer.
    pub accum_grid: Option<F>,
    pub nearest: bool,
}

impl<F: Real> Float<F> {
    /// From now on, tally every value this arithmetic clamps ([`Arith::clamp_counts`]). Clones
    /// share the tally.
    pub fn count_clamps(&mut self) {
        self.counter = Some(Default::default());
    }
    /// The profile constants the formulas below use.
    pub fn params(&self) -> FloatParams<F> {
        FloatParams {
            slot_clamp: self.slots.map(|s| s.clamp),
            slot_grid: self.slots.map(|s| s.grid),
            texcoord_grid: self.texcoord.grid,
            weight_grid: self.weight_grid,
            accum_grid: self.accum_grid,
            nearest: self.nearest,
        }
    }
}

impl<F: Real> Float<F> {
    #[inline]
    fn round(&self, x: F) -> F {
        if self.nearest {
            (x + F::from_f64(0.5)).floor()
        } else {
            x.floor()
        }
    }
    #[inline]
    fn clamp01(x: F) -> F {
        if x < F::ZERO {
            F::ZERO
        } else if x > F::ONE {
            F::ONE
        } else {
            x
        }
    }
    /// [`Float::clamp01`], tallied at `site` when the arithmetic counts clamps.
    #[inline]
    fn clamp01_at(&self, x: F, site: usize) -> F {
        if let Some(c) = &self.counter
            && (x < F::ZERO || x > F::ONE)
        {
            c.hit(site);
        }
        Self::clamp01(x)
    }
    /// Stores `x` in a slot's format: clamped where the format clamps (tallied at `site`), on
    /// its grid where it has one.
    #[inline]
    fn put(&self, x: F, s: FloatSlot<F>, site: usize) -> F {
        let x = if s.clamp { self.clamp01_at(x, site) } else { x };
        match s.grid {
            Some(m) => self.round(x * m) * (F::ONE / m),
            None => x,
        }
    }
    #[inline]
    fn slot(&self, s: Slot) -> FloatSlot<F> {
        self.slots[s as usize]
    }
}

impl<F: Real> Arith for Float<F> {
    type S = F;
    type K = F;
    type W = F;
    type A = F;
    type Wt = F;

    fn new(p: &Profile) -> Self {
        let coef = |c: CoefFormat| match c {
            CoefFormat::Fixed {
                int_bits,
                frac_bits,
            } => {
                let scale = (1u64 << frac_bits) as f64;
                let lim = (1u64 << (int_bits + frac_bits)) as f64;
                Some((scale, -lim, lim - 1.0))
            }
            _ => None,
        };
        Float {
            slots: [
                float_slot(p.transfer),
                float_slot(p.table),
                float_slot(p.texel),
                float_slot(p.fb),
            ],
            texcoord: float_slot(p.texcoord),
            kernel: coef(p.kernel),
            matrix: coef(p.matrix),
            weight_grid: p.weight_bits.map(|b| F::from_f64((1u64 << b) as f64)),
            accum_grid: match p.accum {
                AccumFormat::Snorm(n) => Some(F::from_f64(((1u64 << (n - 1)) - 1) as f64)),
                _ => None,
            },
            nearest: p.rounding == Rounding::Nearest,
            counter: None,
        }
    }

    fn store(&self, v: f64, slot: Slot) -> F {
        // Host values entering the pipeline are in [0,1] (images, tables and texels are clamped
        // at definition, as GL clamps them).
        self.put(
            F::from_f64(v),
            FloatSlot {
                clamp: true,
                grid: self.slot(slot).grid,
            },
            slot as usize,
        )
    }
    fn store_float(&self, v: f64, slot: Slot) -> F {
        self.put(F::from_f64(v), self.slot(slot), slot as usize)
    }
    fn value(&self, s: F, _slot: Slot) -> f64 {
        s.to_f64()
    }
    /// Re-rounds to the destination's grid; between slots of one format the value moves
    /// unchanged, as in the integer path (in a run of one profile it is already on that grid, so
    /// this changes nothing; in a precision study's mixed run it keeps a stage from re-rounding
    /// an exact input it did not produce).
    fn convert(&self, s: F, from: Slot, to: Slot) -> F {
        let (f, t) = (self.slot(from), self.slot(to));
        if f.clamp == t.clamp && f.grid == t.grid {
            return s;
        }
        self.put(s, t, to as usize)
    }
    fn convert_is_identity(&self, from: Slot, to: Slot) -> bool {
        let (f, t) = (self.slot(from), self.slot(to));
        (f.clamp == t.clamp && f.grid == t.grid) || (!t.clamp && t.grid.is_none())
    }
    fn one(&self, _slot: Slot) -> F {
        F::ONE
    }
    fn transfer_clamps(&self) -> bool {
        self.slots[Slot::Transfer as usize].clamp
    }
    fn clamp_unit(&self, s: F) -> F {
        self.clamp01_at(s, SITE_FINAL)
    }
    fn clamp_counts(&self) -> Option<ClampCounts> {
        self.counter.as_ref().map(|c| c.counts())
    }

    fn coef(&self, v: f64, kind: CoefKind) -> Result<F, String> {
        let fmt = match kind {
            CoefKind::Kernel => self.kernel,
            CoefKind::Matrix => self.matrix,
        };
        match fmt {
            Some((scale, lo, hi)) => {
                let k = if self.nearest {
                    floor64(v * scale + 0.5)
                } else {
                    floor64(v * scale)
                };
                if !(lo..=hi).contains(&k) {
                    return Err(format!(
                        "{v} is outside the coefficient range [{}, {}]",
                        lo / scale,
                        hi / scale
                    ));
                }
                Ok(F::from_f64(k / scale))
            }
            None => {
                if !(v.abs() <= FLOAT_COEF_LIMIT) {
                    return Err(format!(
                        "{v} is larger than the float coefficient limit {FLOAT_COEF_LIMIT:e}"
                    ));
                }
                Ok(F::from_f64(v))
            }
        }
    }
    fn coef_value(&self, k: F, _kind: CoefKind) -> f64 {
        k.to_f64()
    }

    fn wide_zero(&self) -> F {
        F::ZERO
    }
    #[inline]
    fn mac(&self, w: F, s: F, k: F) -> F {
        w + s * k
    }
    #[inline]
    fn add_bias(&self, w: F, b: F) -> F {
        w + b
    }
    #[inline]
    fn finish(&self, w: F, _kind: CoefKind) -> F {
        self.put(w, self.slot(Slot::Transfer), Slot::Transfer as usize)
    }
    fn finish_separable(&self, rows: &[F], column: &[F]) -> F {
        let mut sum = F::ZERO;
        for (&w, &k) in rows.iter().zip(column) {
            sum = sum + w * k;
        }
        self.put(sum, self.slot(Slot::Transfer), Slot::Transfer as usize)
    }

    #[inline]
    fn index(&self, s: F, width: usize) -> usize {
        let x = self.clamp01_at(s, SITE_INDEX).to_f64() * (width - 1) as f64;
        (floor64(x + 0.5) as usize).min(width - 1)
    }

    fn transfer_codes(&self) -> Option<usize> {
        None
    }
    fn slot_codes(&self, _: Slot) -> Option<usize> {
        None
    }
    fn slot_steps(&self, slot: Slot) -> Option<f64> {
        self.slots[slot as usize].grid.map(|g| g.to_f64())
    }
    fn code(&self, _: F) -> usize {
        unreachable!("float samples have no codes (transfer_codes() is None)")
    }
    fn from_code(&self, _: usize) -> F {
        unreachable!("float samples have no codes (transfer_codes() is None)")
    }

    fn mul(&self, a: F, b: F) -> F {
        self.put(a * b, self.slot(Slot::Transfer), Slot::Transfer as usize)
    }
    fn add_sat(&self, a: F, b: F) -> F {
        // Saturating: the sum is clamped at 1 whatever the format (a, b ≥ 0).
        let x = self.clamp01_at(a + b, Slot::Transfer as usize);
        self.put(x, self.slot(Slot::Transfer), Slot::Transfer as usize)
    }

    fn tex_axis(&self, s: F, size: u32, linear: bool, repeat: bool) -> (u32, u32, F) {
        let c = self
            .put(
                s,
                FloatSlot {
                    clamp: true,
                    ..self.texcoord
                },
                SITE_TEXCOORD,
            )
            .to_f64();
        let n = size as i64;
        let wrap = |i: i64| -> u32 {
            if repeat {
                i.rem_euclid(n) as u32
            } else {
                i.clamp(0, n - 1) as u32
            }
        };
        let u = c * size as f64;
        if linear {
            let u = u - 0.5;
            let i0 = floor64(u);
            let mut alpha = F::from_f64(u - i0);
            if let Some(g) = self.weight_grid {
                alpha = (alpha * g).floor() * (F::ONE / g);
            }
            (wrap(i0 as i64), wrap(i0 as i64 + 1), alpha)
        } else {
            let i = wrap(floor64(u) as i64);
            (i, i, F::ZERO)
        }
    }
    fn wide_weight_zero(&self) -> F {
        F::ZERO
    }
    fn tex_filter(&self, t: &[F], w: &[F]) -> F {
        let mut sum = F::ZERO;
        for (k, &tk) in t.iter().enumerate() {
            let mut p = tk;
            for (a, &wa) in w.iter().enumerate() {
                p = p * if k >> a & 1 == 1 { wa } else { F::ONE - wa };
            }
            sum = sum + p;
        }
        self.put(sum, self.slot(Slot::Transfer), Slot::Transfer as usize)
    }

    fn one_minus(&self, f: F) -> F {
        F::ONE - f
    }
    fn min(&self, a: F, b: F) -> F {
        if b < a { b } else { a }
    }
    fn max(&self, a: F, b: F) -> F {
        if b > a { b } else { a }
    }
    fn blend_sum(&self, s: F, fs: F, d: F, fd: F, subtract: bool) -> F {
        let x = if subtract {
            s * fs - d * fd
        } else {
            s * fs + d * fd
        };
        // Blending results are clamped to [0,1] in every profile (GL §4.1.6).
        self.put(
            self.clamp01_at(x, Slot::Fb as usize),
            self.slot(Slot::Fb),
            Slot::Fb as usize,
        )
    }

    fn accum_scaled(&self, c: F, v: F) -> F {
        self.accum_put(c * v)
    }
    fn accum_const(&self, v: f64) -> F {
        self.accum_put(F::from_f64(v))
    }
    fn accum_add(&self, a: F, b: F) -> F {
        self.accum_put(a + b)
    }
    fn accum_mul(&self, a: F, v: F) -> F {
        self.accum_put(a * v)
    }
    fn accum_return(&self, a: F, v: F) -> F {
        self.put(
            self.clamp01_at(a * v, Slot::Fb as usize),
            self.slot(Slot::Fb),
            Slot::Fb as usize,
        )
    }
    fn accum_value(&self, a: F) -> f64 {
        a.to_f64()
    }
}

impl<F: Real> Float<F> {
    /// Accumulation-buffer values are kept in [−1, 1] (GL leaves overflow undefined; clamping is
    /// the choice documented in docs/pipeline.md) and on the sN grid when the format is sN.
    fn accum_put(&self, x: F) -> F {
        if let Some(c) = &self.counter
            && (x < F::from_f64(-1.0) || x > F::ONE)
        {
            c.hit(SITE_ACCUM);
        }
        let x = if x < F::from_f64(-1.0) {
            F::from_f64(-1.0)
        } else if x > F::ONE {
            F::ONE
        } else {
            x
        };
        match self.accum_grid {
            Some(m) => self.round(x * m) * (F::ONE / m),
            None => x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The libm-free floors are bit-identical to std's, signs of zero and specials included.
    #[test]
    fn floors_equal_std_floor_bit_for_bit() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut specials64: Vec<f64> = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            0.999_999_999_999_9,
            -1e-300,
            1e-300,
            f64::MIN_POSITIVE,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_497.0,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for _ in 0..200_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let v = f64::from_bits(seed);
            specials64.push(v);
            specials64.push((seed % 20_000) as f64 / 97.0 - 100.0);
        }
        for &v in &specials64 {
            assert_eq!(floor64(v).to_bits(), v.floor().to_bits(), "{v:e}");
            let w = v as f32;
            let (a, b) = (<f32 as Real>::floor(w), w.floor());
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{w:e}"
            );
        }
    }

    /// A counting arithmetic counts a value exactly when its exact result leaves the range its
    /// store keeps, at the site it was cut, and returns the same samples as one that does not
    /// count. gl8 (emulated) clamps every transfer result; ideal clamps only where GL does
    /// (table index, final conversion, blending, the accumulation buffer).
    #[test]
    fn counted_clamps_are_the_values_outside_the_stores_range() {
        use proptest::prelude::*;
        let mut runner = proptest::test_runner::TestRunner::default();
        for p in [
            Profile::gl8(),
            Profile::ideal(),
            Profile::parse("f32").unwrap(),
        ] {
            let plain = Float::<f64>::new(&p);
            let mut counting = plain.clone();
            counting.count_clamps();
            assert_eq!(plain.clamp_counts(), None);
            assert_eq!(counting.clamp_counts(), Some(ClampCounts::default()));
            let transfer_clamps = plain.transfer_clamps();
            runner
                .run(&proptest::collection::vec(-2.0f64..3.0, 1..40), |xs| {
                    let before = counting.clamp_counts().unwrap();
                    let mut want = ClampCounts::default();
                    let out = |v: f64| !(0.0..=1.0).contains(&v);
                    for &x in &xs {
                        // A stage's result, the final clamp, a table index, a blend, accum.
                        prop_assert_eq!(
                            counting.finish(x, CoefKind::Matrix).to_bits(),
                            plain.finish(x, CoefKind::Matrix).to_bits()
                        );
                        want.0[Slot::Transfer as usize] += (transfer_clamps && out(x)) as u64;
                        prop_assert_eq!(counting.clamp_unit(x), plain.clamp_unit(x));
                        want.0[SITE_FINAL] += out(x) as u64;
                        prop_assert_eq!(counting.index(x, 16), plain.index(x, 16));
                        want.0[SITE_INDEX] += out(x) as u64;
                        prop_assert_eq!(
                            counting.blend_sum(x, 1.0, 0.25, 1.0, false),
                            plain.blend_sum(x, 1.0, 0.25, 1.0, false)
                        );
                        want.0[Slot::Fb as usize] += out(x + 0.25) as u64;
                        prop_assert_eq!(counting.accum_const(x), plain.accum_const(x));
                        want.0[SITE_ACCUM] += !(-1.0..=1.0).contains(&x) as u64;
                    }
                    prop_assert_eq!(counting.clamp_counts().unwrap().since(&before), want);
                    Ok(())
                })
                .unwrap_or_else(|e| panic!("{}: {e}", p.name));
        }
    }
}
