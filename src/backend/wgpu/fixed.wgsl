// fixed.wgsl — `Fixed` of src/arith/fixed.rs in WGSL: the integer path, formula for formula.
//
// Every stage shader is written once against the `ar_*` functions and the S/K/W/A/Wt aliases
// below, exactly as every src/ops/*.rs stage is written once against the `Arith` trait; this file
// and float.wgsl are the two implementations. Each function names the Rust function it mirrors.
// Wide intermediate values use wide.wgsl (I64, I128), which is prepended to this file.
//
// Widths (the bounds that make the narrower forms exact are checked on the Rust side, see
// src/backend/wgpu/arith.rs and docs/gpu.md):
//   S  = i32  a code, 0 ≤ q ≤ M ≤ 2^16 − 1;
//   K  = i32  a coefficient; profiles allow at most 31 bits with sign, |K| ≤ 2^30;
//   W  = I64  Rust's i64 sum of products;
//   A  = i32  an accumulation-buffer code, |a| ≤ 2^31 − 1;
//   Wt = u32  a LINEAR weight, 0 ≤ α < 2^B ≤ 2^16.

alias S = i32;
alias K = i32;
alias W = I64;
alias A = i32;
alias Wt = u32;
/// The second-pass accumulator of a separable filter (Rust: i128).
alias SepAcc = I128;

struct ArithParams {
    /// Largest code of each slot: transfer, table, texel, framebuffer.
    max: vec4<u32>,
    texcoord_max: u32,
    kernel_frac: u32,
    matrix_frac: u32,
    weight_bits: u32,
    accum_max: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    /// The maxima as `Divisor`s: the four slots (DIV_*), then texcoord, then the accumulation
    /// buffer's.
    divisors: array<Divisor, 6>,
}

@group(0) @binding(0) var<uniform> AR: ArithParams;

/// The profile's rounding: true to nearest (ties toward +∞), false to truncate. A pipeline
/// constant rather than a uniform, so that each pipeline holds only the branch it takes (a
/// software rasteriser such as lavapipe runs both sides of a branch under a mask).
override NEAREST: bool = true;

/// True when this draw's tex_filter provably fits 64 bits: log₂(M_x + 1) + dims·B +
/// log₂(M_t + 1) + 2 ≤ 62 (decided on the host per draw, `GpuArith::tex_filter_fits_64`).
override TEX_FILTER_IN_64_BITS: bool = false;

const SLOT_TRANSFER: u32 = 0u;
const SLOT_TABLE: u32 = 1u;
const SLOT_TEXEL: u32 = 2u;
const SLOT_FB: u32 = 3u;
const DIV_TEXCOORD: u32 = 4u;
const DIV_ACCUM: u32 = 5u;
const KIND_KERNEL: u32 = 0u;
const KIND_MATRIX: u32 = 1u;

fn ar_frac(kind: u32) -> u32 {
    return select(AR.matrix_frac, AR.kernel_frac, kind == KIND_KERNEL);
}

fn ar_tmax() -> i32 {
    return i32(AR.max[SLOT_TRANSFER]);
}

// ---- rounding ----------------------------------------------------------------------------------

/// Fixed::rdiv for 0 ≤ n < 2^32 and 0 < d < 2^31. Nearest: ⌊(2n + d) / 2d⌋ = q + [2r ≥ d] where
/// n = q·d + r (0 ≤ (2r + d)/2d < 3/2), which needs no 33-bit intermediate.
fn rdiv_u32(n: u32, v: Divisor) -> u32 {
    let d = v.x;
    let q = div_u32(n, v);
    let r = n - q * d;
    if NEAREST && 2u * r >= d {
        return q + 1u;
    }
    return q;
}

/// Fixed::rdiv / rdiv128 with d = m·2^s (m > 0): nearest ⌊(2n + d) / 2d⌋, truncate ⌊n / d⌋,
/// computed as ⌊⌊x / 2^k⌋ / m⌋ = ⌊x / (m·2^k)⌋ (true for all integers x and positive m, 2^k).
fn rdiv_wide(n: I128, m: Divisor, s: u32) -> I128 {
    if NEAREST {
        let twice_plus_d = i128_add(i128_shl(n, 1u), i128_shl(i128_from_u32(m.x), s));
        return i128_div_floor_u32(i128_shr(twice_plus_d, s + 1u), m);
    }
    return i128_div_floor_u32(i128_shr(n, s), m);
}

/// rdiv_wide in 64 bits, for a divisor m < 2^16 and |2n| + m·2^s < 2^63 (the caller's bound).
fn rdiv64(n: I64, m: Divisor, s: u32) -> I64 {
    if NEAREST {
        let twice_plus_d = i64_add(i64_shl(n, 1u), i64_shl(I64(m.x, 0u), s));
        return i64_div_floor_small(i64_shr(twice_plus_d, s + 1u), m);
    }
    return i64_div_floor_small(i64_shr(n, s), m);
}

/// rdiv_wide for an m < 2^16 whose shifted numerator (2n + m·2^s) >> (s + 1), or n >> s, is
/// known to be below 2^63: the shift in 128 bits, the division in 64.
fn rdiv_wide_small_quotient(n: I128, m: Divisor, s: u32) -> I64 {
    var x: I128;
    if NEAREST {
        x = i128_shr(i128_add(i128_shl(n, 1u), i128_shl(i128_from_u32(m.x), s)), s + 1u);
    } else {
        x = i128_shr(n, s);
    }
    return i64_div_floor_small(x.xy, m);
}

/// Fixed::rshift on an i64: nearest (x + 2^(f−1)) >> f, truncate x >> f.
fn rshift64(x: I64, f: u32) -> I64 {
    if f == 0u {
        return x;
    }
    if NEAREST {
        return i64_shr(i64_add(x, i64_shl(I64(1u, 0u), f - 1u)), f);
    }
    return i64_shr(x, f);
}

/// Fixed::rshift128.
fn rshift128(x: I128, f: u32) -> I128 {
    if f == 0u {
        return x;
    }
    if NEAREST {
        return i128_shr(i128_add(x, i128_shl(I128(1u, 0u, 0u, 0u), f - 1u)), f);
    }
    return i128_shr(x, f);
}

// ---- storing -----------------------------------------------------------------------------------

/// Fixed::convert: q' = rdiv(q·M_to, M_from); q·M_to < 2^32.
fn ar_convert(s: S, from_slot: u32, to_slot: u32) -> S {
    let mf = AR.max[from_slot];
    let mt = AR.max[to_slot];
    if mf == mt {
        return s;
    }
    return i32(rdiv_u32(u32(s) * mt, AR.divisors[from_slot]));
}

fn ar_one(slot: u32) -> S {
    return i32(AR.max[slot]);
}

/// Fixed::clamp_unit: a unorm transfer format has clamped already.
fn ar_clamp_unit(s: S) -> S {
    return s;
}

// ---- sums of products --------------------------------------------------------------------------

fn ar_wide_zero() -> W {
    return I64(0u, 0u);
}

/// Fixed::mac: w + s·k (units 1/(M_t·2^F)).
fn ar_mac(w: W, s: S, k: K) -> W {
    return i64_add(w, i64_mul_i32(s, k));
}

/// Fixed::add_bias: w + b·M_t.
fn ar_add_bias(w: W, b: K) -> W {
    return i64_add(w, i64_mul_i32(b, ar_tmax()));
}

/// Fixed::finish: clamp(rshift(w, F), 0, M_t).
fn ar_finish(w: W, kind: u32) -> S {
    return i64_clamp_i32(rshift64(w, ar_frac(kind)), 0, ar_tmax());
}

fn ar_sep_zero() -> SepAcc {
    return I128(0u);
}

/// One term of Fixed::finish_separable: sum + w·k in 128 bits.
fn ar_sep_mac(acc: SepAcc, w: W, k: K) -> SepAcc {
    return i128_add(acc, i128_mul(i128_from_i64(w), i128_from_i32(k)));
}

/// The end of Fixed::finish_separable: clamp(rshift(Σ wᵢ·kᵢ, 2F), 0, M_t).
fn ar_sep_finish(acc: SepAcc) -> S {
    return i128_clamp_i32(rshift128(acc, 2u * AR.kernel_frac), 0, ar_tmax());
}

// ---- tables ------------------------------------------------------------------------------------

/// Fixed::index: ⌊(2q(W−1) + M) / 2M⌋, always to nearest (GL), with q(W−1) < 2^32.
fn ar_index(s: S, width: u32) -> u32 {
    let m = AR.max[SLOT_TRANSFER];
    let n = u32(s) * (width - 1u);
    let q = div_u32(n, AR.divisors[SLOT_TRANSFER]);
    let r = n - q * m;
    return q + select(0u, 1u, 2u * r >= m);
}

// ---- texture -----------------------------------------------------------------------------------

/// Fixed::mul: rdiv(a·b, M_t); a·b < 2^32.
fn ar_mul(a: S, b: S) -> S {
    return i32(rdiv_u32(u32(a) * u32(b), AR.divisors[SLOT_TRANSFER]));
}

/// Fixed::add_sat: clamp(a + b, 0, M_t).
fn ar_add_sat(a: S, b: S) -> S {
    return clamp(a + b, 0, ar_tmax());
}

struct TexAxis {
    i0: u32,
    i1: u32,
    w: Wt,
}

/// Fixed::tex_axis. c = rdiv(q·M_c, M_t); u = rdiv(c·size·2^B, M_c) in units of 2^−B texels
/// (texture sides ≤ 2^14: c·size < 2^30, u < 2^46, in 64 bits). NEAREST i = ⌊u / 2^B⌋; LINEAR
/// u' = u − 2^(B−1), i₀ = ⌊u' / 2^B⌋ (fits i32), α = u' mod 2^B (the low B bits).
fn ar_tex_axis(s: S, size: u32, linear: bool, repeat: bool) -> TexAxis {
    let b = AR.weight_bits;
    var c = u32(s);
    if AR.texcoord_max != AR.max[SLOT_TRANSFER] {
        // (rdiv(q·M, M) = q, so equal formats skip the division.)
        c = rdiv_u32(u32(s) * AR.texcoord_max, AR.divisors[SLOT_TRANSFER]);
    }
    let u = rdiv64(i64_shl(I64(c * size, 0u), b), AR.divisors[DIV_TEXCOORD], 0u);
    let n = i32(size);
    if linear {
        let u1 = i64_sub(u, I64(1u << (b - 1u), 0u));
        let i0 = bitcast<i32>(i64_shr(u1, b).x);
        let alpha = u1.x & ((1u << b) - 1u);
        return TexAxis(wrap_index(i0, n, repeat), wrap_index(i0 + 1, n, repeat), alpha);
    }
    let i = wrap_index(bitcast<i32>(i64_shr(u, b).x), n, repeat);
    return TexAxis(i, i, 0u);
}

/// Fixed::tex_filter over the first 2^dims texels `t` (texel codes; bit a of the index selects
/// the upper texel on axis a) with axis weights `w`: Σ tₖ·Π(α or 2^B − α), then
/// rdiv(Σ·M_t, M_x·2^(dims·B)) clamped to [0, M_t]. The weights of each axis sum to 2^B, so
/// Σ ≤ M_x·2^(dims·B) < 2^64: the sum is exact in unsigned 64 bits (each partial product too),
/// Σ·M_t < 2^80 takes 128, and the shifted quotient (≤ 2·M_t·M_x) fits 64 again.
fn ar_tex_filter(t: array<S, 8>, w: array<Wt, 3>, dims: u32) -> S {
    let b = AR.weight_bits;
    let one = 1u << b;
    var sum = I64(0u, 0u);
    for (var k = 0u; k < (1u << dims); k++) {
        var p = I64(u32(t[k]), 0u);
        for (var a = 0u; a < dims; a++) {
            let wa = select(one - w[a], w[a], ((k >> a) & 1u) == 1u);
            p = u64_mul_u32(p, wa);
        }
        sum = i64_add(sum, p);
    }
    if TEX_FILTER_IN_64_BITS {
        // Σ·M_t and 2·Σ·M_t + M_x·2^(dims·B) stay below 2^63.
        let num = u64_mul_u32(sum, AR.max[SLOT_TRANSFER]);
        return i64_clamp_i32(rdiv64(num, AR.divisors[SLOT_TEXEL], b * dims), 0, ar_tmax());
    }
    let num = i128_mul(I128(sum.x, sum.y, 0u, 0u), i128_from_u32(AR.max[SLOT_TRANSFER]));
    let q = rdiv_wide_small_quotient(num, AR.divisors[SLOT_TEXEL], b * dims);
    return i64_clamp_i32(q, 0, ar_tmax());
}

// ---- blending ----------------------------------------------------------------------------------

/// Fixed::one_minus: M_f − f.
fn ar_one_minus(f: S) -> S {
    return i32(AR.max[SLOT_FB]) - f;
}

fn ar_min(a: S, b: S) -> S {
    return min(a, b);
}

fn ar_max(a: S, b: S) -> S {
    return max(a, b);
}

/// Fixed::blend_sum: min(rdiv(max(s·fs ± d·fd, 0), M_f), M_f); each product < 2^32, the sum
/// < 2^33.
fn ar_blend_sum(s: S, fs: S, d: S, fd: S, subtract: bool) -> S {
    let m = AR.max[SLOT_FB];
    let a = u32_mul_wide(u32(s), u32(fs));
    let b = u32_mul_wide(u32(d), u32(fd));
    var x = select(i64_add(a, b), i64_sub(a, b), subtract);
    if i64_is_neg(x) {
        x = I64(0u, 0u);
    }
    return i64_clamp_i32(rdiv64(x, AR.divisors[SLOT_FB], 0u), 0, i32(m));
}

// ---- accumulation buffer -----------------------------------------------------------------------

fn ar_accum_max() -> i32 {
    return i32(AR.accum_max);
}

/// Fixed::accum_scaled: rdiv128(K·c·M_a, M_f·2^F) clamped to ±M_a.
fn ar_accum_scaled(c: S, v: K) -> A {
    let n = i128_mul(i128_from_i64(i64_mul_i32(v, c)), i128_from_u32(AR.accum_max));
    let x = rdiv_wide(n, AR.divisors[SLOT_FB], AR.matrix_frac);
    return i128_clamp_i32(x, -ar_accum_max(), ar_accum_max());
}

/// Fixed::accum_add: clamp(a + b, −M_a, M_a) in 64 bits.
fn ar_accum_add(a: A, b: A) -> A {
    return i64_clamp_i32(i64_add(i64_from_i32(a), i64_from_i32(b)), -ar_accum_max(), ar_accum_max());
}

/// Fixed::accum_mul: clamp(rshift(a·K, F), −M_a, M_a); |a·K| < 2^61.
fn ar_accum_mul(a: A, v: K) -> A {
    return i64_clamp_i32(rshift64(i64_mul_i32(a, v), AR.matrix_frac), -ar_accum_max(), ar_accum_max());
}

/// Fixed::accum_return: clamp(rdiv128(K·a·M_f, M_a·2^F), 0, M_f).
fn ar_accum_return(a: A, v: K) -> S {
    let n = i128_mul(i128_from_i64(i64_mul_i32(v, a)), i128_from_u32(AR.max[SLOT_FB]));
    let x = rdiv_wide(n, AR.divisors[DIV_ACCUM], AR.matrix_frac);
    return i128_clamp_i32(x, 0, i32(AR.max[SLOT_FB]));
}

// ---- minmax ------------------------------------------------------------------------------------

/// An unsigned key that orders like the value (codes are non-negative already).
fn ar_order_key(s: S) -> u32 {
    return u32(s);
}

/// Whether minmax skips this sample (only NaN does, in the float path).
fn ar_minmax_skips(s: S) -> bool {
    return false;
}
