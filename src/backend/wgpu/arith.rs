//! The two arithmetics the GPU runs, seen from the host: how a profile's constants become the
//! `ArithParams` uniform of fixed.wgsl / float.wgsl, how coefficients become the shaders' `K`, and
//! the bounds under which the shaders' narrower types are exact (checked here, before dispatch).

use super::shaders::ArithKind;
use crate::arith::{Arith, Fixed, FixedParams, Float, Slot};
use bytemuck::Pod;

/// An arithmetic with a WGSL implementation. The shaders hold every sample in a 32-bit word
/// (WGSL has no 16-bit integers): integer codes, stored as `u16` on the CPU, are widened on the
/// way up and checked on the way down ([`GpuArith::sample_word`], [`GpuArith::word_sample`]);
/// f32 samples and accumulation-buffer values (`A`, i32 or f32) go as they are.
pub trait GpuArith: Arith<S: Pod, A: Pod> {
    const KIND: ArithKind;
    /// A sample as the shaders' word: a code zero-extended, an f32 as its bits.
    fn sample_word(s: Self::S) -> u32;
    /// The sample a shader's word holds; an error for a word no sample has (a code above
    /// 2¹⁶ − 1), which only a faulty shader could produce.
    fn word_sample(w: u32) -> Result<Self::S, String>;
    /// Bytes of one wide sum `W` in a storage buffer (an I64 or an f32).
    const WIDE_BYTES: u64;
    /// The `ArithParams` uniform, as 32-bit words.
    fn params_words(&self) -> Result<Vec<u32>, String>;
    /// The profile rounds to nearest (the shaders' `NEAREST` pipeline constant); else truncates.
    fn nearest(&self) -> bool;
    /// Whether fixed.wgsl's `tex_filter` over `dims` axes fits 64 bits (its
    /// `TEX_FILTER_IN_64_BITS` constant).
    fn tex_filter_fits_64(&self, dims: u32) -> bool;
    /// A coefficient as the shader's `K` (one 32-bit word).
    fn coef_word(&self, k: Self::K) -> Result<u32, String>;
    /// The (min, max) values of one component from the shader's order keys.
    fn minmax_values(&self, min_key: u32, max_key: u32) -> (f64, f64);
    /// A value one step away in `slot` (fault injection, to test the comparator).
    fn nudge(&self, s: Self::S, slot: Slot) -> Self::S;
    fn nudge_accum(&self, a: Self::A) -> Self::A;
}

/// The `Divisor` of wide.wgsl for 0 < d < 2^31: (d, m, l, 0) with l = ⌈log₂ d⌉ and
/// m = ⌊2^32·(2^l − d)/d⌋ + 1 (Granlund & Montgomery's division by an invariant integer).
pub fn divisor(d: u32) -> [u32; 4] {
    assert!(d > 0 && d < 1 << 31, "divisor {d} out of range");
    let l = if d == 1 {
        0
    } else {
        32 - (d - 1).leading_zeros()
    };
    let m = ((1u64 << 32) * ((1u64 << l) - d as u64)) / d as u64 + 1;
    [d, m as u32, l, 0]
}

/// A 4-byte plain value as a uniform word.
pub fn word<T: Pod>(v: T) -> u32 {
    bytemuck::cast(v)
}

/// The bounds that let fixed.wgsl compute some of src/arith/fixed.rs's i64 products in u32 and
/// hold coefficients in i32 (docs/gpu.md lists them):
/// * every unorm format has at most 16 bits, so q·M < 2^32 for codes q and maxima M;
/// * LINEAR weights have at most 16 bits (α < 2^16);
/// * the accumulation buffer has at most 32 bits (M_a < 2^31);
/// * coefficients have at most 31 bits with sign (profiles enforce it), |K| ≤ 2^30.
pub fn check_fixed_bounds(p: &FixedParams) -> Result<(), String> {
    let m16 = (1i64 << 16) - 1;
    if p.max
        .iter()
        .chain([&p.texcoord_max])
        .any(|&m| !(1..=m16).contains(&m))
    {
        return Err(format!(
            "the wgpu backend needs unorm formats of 1 to 16 bits (maxima {:?}, texcoord {})",
            p.max, p.texcoord_max
        ));
    }
    if !(1..=16).contains(&p.weight_bits) {
        return Err(format!(
            "the wgpu backend needs 1 to 16 LINEAR weight bits, not {}",
            p.weight_bits
        ));
    }
    if !(1..=(1i64 << 31) - 1).contains(&p.accum_max) {
        return Err(format!(
            "the wgpu backend needs an accumulation buffer of at most 32 bits (largest code {})",
            p.accum_max
        ));
    }
    for (what, (lo, hi)) in [("kernel", p.kernel_range), ("matrix", p.matrix_range)] {
        if lo < -(1i64 << 30) || hi >= 1i64 << 30 {
            return Err(format!(
                "the wgpu backend needs {what} coefficients of at most 31 bits with sign"
            ));
        }
    }
    if p.kernel_frac > 31 || p.matrix_frac > 31 {
        return Err("the wgpu backend needs at most 31 fraction bits".into());
    }
    Ok(())
}

impl GpuArith for Fixed {
    const KIND: ArithKind = ArithKind::Fixed;
    const WIDE_BYTES: u64 = 8;

    fn sample_word(s: u16) -> u32 {
        s as u32
    }
    fn word_sample(w: u32) -> Result<u16, String> {
        u16::try_from(w)
            .map_err(|_| format!("the GPU returned the sample word {w:#x}, above any code"))
    }

    /// fixed.wgsl `ArithParams`: max (4), texcoord_max, kernel_frac, matrix_frac, weight_bits,
    /// accum_max, 3 words of padding, then the six divisors (the four slot maxima, texcoord,
    /// accumulation buffer).
    fn params_words(&self) -> Result<Vec<u32>, String> {
        let p = self.params();
        check_fixed_bounds(&p)?;
        let mut w: Vec<u32> = p.max.iter().map(|&m| m as u32).collect();
        w.extend([
            p.texcoord_max as u32,
            p.kernel_frac,
            p.matrix_frac,
            p.weight_bits,
            p.accum_max as u32,
            0,
            0,
            0,
        ]);
        for m in p.max.iter().chain([&p.texcoord_max, &p.accum_max]) {
            w.extend(divisor(*m as u32));
        }
        Ok(w)
    }
    fn nearest(&self) -> bool {
        self.params().nearest
    }
    fn tex_filter_fits_64(&self, dims: u32) -> bool {
        let p = self.params();
        let bits = |m: i64| 64 - (m as u64).leading_zeros();
        bits(p.max[Slot::Texel as usize])
            + dims * p.weight_bits
            + bits(p.max[Slot::Transfer as usize])
            + 2
            <= 62
    }
    fn coef_word(&self, k: i64) -> Result<u32, String> {
        i32::try_from(k)
            .map(word)
            .map_err(|_| format!("coefficient code {k} does not fit the GPU's 32 bits"))
    }
    fn minmax_values(&self, min_key: u32, max_key: u32) -> (f64, f64) {
        (
            self.value(min_key as u16, Slot::Transfer),
            self.value(max_key as u16, Slot::Transfer),
        )
    }
    fn nudge(&self, s: u16, slot: Slot) -> u16 {
        if s > 0 {
            s - 1
        } else {
            (s + 1).min(self.one(slot))
        }
    }
    fn nudge_accum(&self, a: i32) -> i32 {
        if a > 0 { a - 1 } else { a + 1 }
    }
}

/// float.wgsl's order key back to the f32 it came from.
fn unkey(key: u32) -> f32 {
    f32::from_bits(if key & 0x8000_0000 != 0 {
        key ^ 0x8000_0000
    } else {
        !key
    })
}

impl GpuArith for Float<f32> {
    const KIND: ArithKind = ArithKind::Float;
    const WIDE_BYTES: u64 = 4;

    fn sample_word(s: f32) -> u32 {
        s.to_bits()
    }
    fn word_sample(w: u32) -> Result<f32, String> {
        Ok(f32::from_bits(w))
    }

    /// float.wgsl `ArithParams`: slot_clamp, slot_has_grid, slot_grid, slot_inv_grid, has_grid,
    /// grid, inv_grid (texcoord, weight, accum), flags (unused, the opaque zero). Inverses are
    /// `1.0f32 / m`, exactly what the CPU multiplies by.
    fn params_words(&self) -> Result<Vec<u32>, String> {
        let p = self.params();
        let inv = |g: Option<f32>| g.map_or(0.0, |m| 1.0f32 / m);
        let mut w = Vec::with_capacity(32);
        w.extend(p.slot_clamp.map(|c| c as u32));
        w.extend(p.slot_grid.map(|g| g.is_some() as u32));
        w.extend(p.slot_grid.map(|g| word(g.unwrap_or(0.0))));
        w.extend(p.slot_grid.map(|g| word(inv(g))));
        let extra = [p.texcoord_grid, p.weight_grid, p.accum_grid, None];
        w.extend(extra.map(|g| g.is_some() as u32));
        w.extend(extra.map(|g| word(g.unwrap_or(0.0))));
        w.extend(extra.map(|g| word(inv(g))));
        w.extend([0, 0, 0, 0]);
        Ok(w)
    }
    fn nearest(&self) -> bool {
        self.params().nearest
    }
    fn tex_filter_fits_64(&self, _dims: u32) -> bool {
        false
    }
    fn coef_word(&self, k: f32) -> Result<u32, String> {
        Ok(word(k))
    }
    fn minmax_values(&self, min_key: u32, max_key: u32) -> (f64, f64) {
        // The initial keys (no sample seen) are u32::MAX and 0, which no f32 other than a NaN
        // (skipped by the shader) maps to.
        let min = if min_key == u32::MAX {
            f64::INFINITY
        } else {
            unkey(min_key) as f64
        };
        let max = if max_key == 0 {
            f64::NEG_INFINITY
        } else {
            unkey(max_key) as f64
        };
        (min, max)
    }
    fn nudge(&self, s: f32, _slot: Slot) -> f32 {
        if s >= 0.5 {
            s - 1.0 / 255.0
        } else {
            s + 1.0 / 255.0
        }
    }
    fn nudge_accum(&self, a: f32) -> f32 {
        if a >= 0.0 {
            a - 1.0 / 255.0
        } else {
            a + 1.0 / 255.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::precision::Profile;

    #[test]
    fn float_order_keys_round_trip() {
        let key = |s: f32| {
            let b = s.to_bits();
            if b >> 31 == 1 { !b } else { b ^ 0x8000_0000 }
        };
        let vals = [
            -3.5f32,
            -1.0,
            -0.0,
            0.0,
            1e-30,
            0.25,
            1.0,
            7.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for w in vals.windows(2) {
            assert!(key(w[0]) <= key(w[1]) || w[1] == f32::NEG_INFINITY, "{w:?}");
        }
        for v in vals {
            assert_eq!(unkey(key(v)).to_bits(), v.to_bits());
        }
    }

    /// The division-free quotient of wide.wgsl `div_u32`, in Rust, for every divisor shape.
    #[test]
    fn invariant_division_is_exact() {
        let div = |n: u32, v: [u32; 4]| -> u32 {
            let t = ((v[1] as u64 * n as u64) >> 32) as u32;
            (t + ((n - t) >> v[2].min(1))) >> (v[2].max(1) - 1)
        };
        let mut ds: Vec<u32> = (1..=1030).collect();
        ds.extend([
            255,
            1023,
            4095,
            65535,
            65536,
            65537,
            1 << 30,
            (1 << 30) + 1,
            (1 << 31) - 1,
        ]);
        for &d in &ds {
            let v = divisor(d);
            for n in [
                0u32,
                1,
                d - 1,
                d,
                d + 1,
                12345,
                0x7fff_ffff,
                0x8000_0000,
                u32::MAX - 1,
                u32::MAX,
                d.wrapping_mul(7919),
            ] {
                assert_eq!(div(n, v), n / d, "{n} / {d}");
            }
            for k in 0..64u32 {
                let n = (k.wrapping_mul(0x9E37_79B9)) ^ (d << (k % 16));
                assert_eq!(div(n, v), n / d, "{n} / {d}");
            }
        }
    }

    #[test]
    fn presets_fit_the_gpu_bounds() {
        for name in ["gl8", "gl10", "gl12", "gl16"] {
            let f = Fixed::new(&Profile::parse(name).unwrap());
            assert!(f.params_words().is_ok(), "{name}");
        }
        let f: Float<f32> = Float::new(&Profile::parse("f32").unwrap());
        assert_eq!(f.params_words().unwrap().len(), 32);
    }
}
