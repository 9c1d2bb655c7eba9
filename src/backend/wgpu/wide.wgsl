// wide.wgsl — 64- and 128-bit integers for WGSL, which has only 32-bit ones.
//
// The integer formulas of src/arith/fixed.rs are written in Rust i64 and i128. This file gives the
// shaders the same numbers:
//   I64  = vec2<u32>: x is the low word, y the high word, two's complement;
//   I128 = vec4<u32>: x is the lowest word, w the highest, two's complement.
// Addition, negation and multiplication wrap modulo 2^64 / 2^128 exactly like Rust's wrapping
// arithmetic; every formula keeps its values inside the range the CPU computes in (the bounds
// are listed in docs/gpu.md), so no result ever depends on the wrap. Shifts are arithmetic
// (floor), division is floor division by a positive 32-bit divisor — the three operations rdiv
// and rshift are made of.

alias I64 = vec2<u32>;
alias I128 = vec4<u32>;
/// A divisor 0 < d < 2^31 with the constants of Granlund & Montgomery's division by an
/// invariant integer (PLDI 1994, figure 4.1), computed on the host (`arith::divisor`):
/// x = d, y = m = ⌊2^32·(2^l − d)/d⌋ + 1, z = l = ⌈log₂ d⌉. Then for every u32 n,
/// ⌊n/d⌋ = (t + ((n − t) >> min(l, 1))) >> max(l − 1, 0) with t = ⌊m·n / 2^32⌋ — two
/// multiplications instead of a division, which GPUs (and lavapipe) lack in hardware.
alias Divisor = vec4<u32>;

struct DivMod {
    q: I128,
    r: u32,
}

// ---- 64 bits -----------------------------------------------------------------------------------

fn i64_from_i32(v: i32) -> I64 {
    return I64(bitcast<u32>(v), select(0u, 0xffffffffu, v < 0));
}

fn i64_add(a: I64, b: I64) -> I64 {
    let lo = a.x + b.x;
    return I64(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

fn i64_neg(a: I64) -> I64 {
    return i64_add(~a, I64(1u, 0u));
}

fn i64_sub(a: I64, b: I64) -> I64 {
    return i64_add(a, i64_neg(b));
}

fn i64_is_neg(a: I64) -> bool {
    return (a.y >> 31u) == 1u;
}

/// a < b, both signed.
fn i64_lt(a: I64, b: I64) -> bool {
    let ah = bitcast<i32>(a.y);
    let bh = bitcast<i32>(b.y);
    return ah < bh || (ah == bh && a.x < b.x);
}

/// The full 64-bit product of two unsigned 32-bit numbers, from four 16×16-bit products.
fn u32_mul_wide(a: u32, b: u32) -> I64 {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    // The two middle products sum to at most 2^33: keep the carry.
    let mid = p01 + p10;
    let mid_carry = select(0u, 0x10000u, mid < p01);
    let lo = p00 + (mid << 16u);
    let lo_carry = select(0u, 1u, lo < p00);
    return I64(lo, p11 + (mid >> 16u) + mid_carry + lo_carry);
}

/// |v| as an unsigned number (|i32::MIN| = 2^31 fits).
fn abs_u32(v: i32) -> u32 {
    return select(bitcast<u32>(v), 0u - bitcast<u32>(v), v < 0);
}

/// The exact product of two signed 32-bit numbers (Rust: `a as i64 * b as i64`).
fn i64_mul_i32(a: i32, b: i32) -> I64 {
    let p = u32_mul_wide(abs_u32(a), abs_u32(b));
    return select(p, i64_neg(p), (a < 0) != (b < 0));
}

/// a >> n (arithmetic, i.e. ⌊a / 2^n⌋), n in 0..=63.
fn i64_shr(a: I64, n: u32) -> I64 {
    let sign = select(0u, 0xffffffffu, i64_is_neg(a));
    if n == 0u {
        return a;
    }
    if n < 32u {
        return I64((a.x >> n) | (a.y << (32u - n)), bitcast<u32>(bitcast<i32>(a.y) >> n));
    }
    return I64(bitcast<u32>(bitcast<i32>(a.y) >> (n - 32u)), sign);
}

/// a << n, n in 0..=63.
fn i64_shl(a: I64, n: u32) -> I64 {
    if n == 0u {
        return a;
    }
    if n < 32u {
        return I64(a.x << n, (a.y << n) | (a.x >> (32u - n)));
    }
    return I64(0u, a.x << (n - 32u));
}

/// ⌊n / d⌋ for any u32 n (see `Divisor`).
fn div_u32(n: u32, v: Divisor) -> u32 {
    let t = u32_mul_wide(v.y, n).y;
    return (t + ((n - t) >> min(v.z, 1u))) >> (max(v.z, 1u) - 1u);
}

/// The low 64 bits of a·b for unsigned a (Rust: `a.wrapping_mul(b as u64)`).
fn u64_mul_u32(a: I64, b: u32) -> I64 {
    let lo = u32_mul_wide(a.x, b);
    return I64(lo.x, a.y * b + lo.y);
}

/// n = q·d + r with 0 ≤ r < d, for n taken as unsigned and 0 < d < 2^16: long division in 16-bit
/// digits, each step exact in u32 (r·2^16 + digit < 2^32). Returns (q.x, q.y, r).
fn u64_divmod_small(n: I64, v: Divisor) -> vec3<u32> {
    let d = v.x;
    var q = I64(0u, 0u);
    var r = 0u;
    for (var k = 1i; k >= 0i; k--) {
        let w = n[u32(k)];
        let hi = (r << 16u) | (w >> 16u);
        let qh = div_u32(hi, v);
        r = hi - qh * d;
        let lo = (r << 16u) | (w & 0xffffu);
        let ql = div_u32(lo, v);
        r = lo - ql * d;
        q[u32(k)] = (qh << 16u) | ql;
    }
    return vec3<u32>(q.x, q.y, r);
}

/// ⌊n / d⌋ for signed n and 0 < d < 2^16.
fn i64_div_floor_small(n: I64, v: Divisor) -> I64 {
    if v.x == 1u {
        return n;
    }
    if !i64_is_neg(n) {
        return u64_divmod_small(n, v).xy;
    }
    // ⌊−x / d⌋ = −⌈x / d⌉.
    let m = u64_divmod_small(i64_neg(n), v);
    var q = m.xy;
    if m.z != 0u {
        q = i64_add(q, I64(1u, 0u));
    }
    return i64_neg(q);
}

/// clamp(a, lo, hi) as an i32 (Rust: `a.clamp(lo, hi) as i32`).
fn i64_clamp_i32(a: I64, lo: i32, hi: i32) -> i32 {
    if i64_lt(a, i64_from_i32(lo)) {
        return lo;
    }
    if i64_lt(i64_from_i32(hi), a) {
        return hi;
    }
    return bitcast<i32>(a.x);
}

// ---- 128 bits ----------------------------------------------------------------------------------

fn i128_from_i64(a: I64) -> I128 {
    let s = select(0u, 0xffffffffu, i64_is_neg(a));
    return I128(a.x, a.y, s, s);
}

fn i128_from_i32(v: i32) -> I128 {
    return i128_from_i64(i64_from_i32(v));
}

fn i128_from_u32(v: u32) -> I128 {
    return I128(v, 0u, 0u, 0u);
}

fn i128_is_neg(a: I128) -> bool {
    return (a.w >> 31u) == 1u;
}

fn i128_add(a: I128, b: I128) -> I128 {
    var r = I128(0u);
    var carry = 0u;
    for (var i = 0u; i < 4u; i++) {
        let s = a[i] + b[i];
        let c1 = select(0u, 1u, s < a[i]);
        let t = s + carry;
        let c2 = select(0u, 1u, t < s);
        r[i] = t;
        carry = c1 + c2;
    }
    return r;
}

fn i128_neg(a: I128) -> I128 {
    return i128_add(~a, I128(1u, 0u, 0u, 0u));
}

/// The low 128 bits of a·b (the same for signed and unsigned operands): schoolbook on 32-bit
/// words, where each step r + a·b + carry < 2^64 fits one 64-bit addition.
fn i128_mul(a: I128, b: I128) -> I128 {
    var r = I128(0u);
    for (var i = 0u; i < 4u; i++) {
        var carry = 0u;
        for (var j = 0u; i + j < 4u; j++) {
            var t = u32_mul_wide(a[i], b[j]);
            t = i64_add(t, I64(r[i + j], 0u));
            t = i64_add(t, I64(carry, 0u));
            r[i + j] = t.x;
            carry = t.y;
        }
    }
    return r;
}

/// Word `k` of `a` for shifts, with `fill` beyond the top word.
fn i128_word(a: I128, k: u32, fill: u32) -> u32 {
    if k < 4u {
        return a[k];
    }
    return fill;
}

/// a >> n (arithmetic, ⌊a / 2^n⌋), n in 0..=127.
fn i128_shr(a: I128, n: u32) -> I128 {
    let fill = select(0u, 0xffffffffu, i128_is_neg(a));
    let words = n / 32u;
    let bits = n % 32u;
    var r = I128(0u);
    for (var i = 0u; i < 4u; i++) {
        let lo = i128_word(a, i + words, fill);
        let hi = i128_word(a, i + words + 1u, fill);
        r[i] = (lo >> bits) | select(0u, hi << ((32u - bits) & 31u), bits != 0u);
    }
    return r;
}

/// a << n, n in 0..=127.
fn i128_shl(a: I128, n: u32) -> I128 {
    let words = n / 32u;
    let bits = n % 32u;
    var r = I128(0u);
    for (var i = 0u; i < 4u; i++) {
        if i < words {
            continue;
        }
        let hi = a[i - words];
        var lo = 0u;
        if i > words {
            lo = a[i - words - 1u];
        }
        r[i] = (hi << bits) | select(0u, lo >> ((32u - bits) & 31u), bits != 0u);
    }
    return r;
}

/// Number of significant bits of `a` taken as unsigned (0 for 0).
fn u128_bit_length(a: I128) -> u32 {
    for (var k = 3i; k >= 0i; k--) {
        let w = a[u32(k)];
        if w != 0u {
            return u32(k) * 32u + firstLeadingBit(w) + 1u;
        }
    }
    return 0u;
}

/// n = q·d + r with 0 ≤ r < d, for n taken as unsigned and 0 < d < 2^31.
fn u128_divmod_u32(n: I128, v: Divisor) -> DivMod {
    let d = v.x;
    var q = I128(0u);
    var r = 0u;
    if d < 0x10000u {
        // Long division in 16-bit digits: r < d < 2^16, so r·2^16 + digit fits 32 bits and each
        // digit is one exact u32 division.
        for (var k = 3i; k >= 0i; k--) {
            let w = n[u32(k)];
            let hi = (r << 16u) | (w >> 16u);
            let qh = div_u32(hi, v);
            r = hi - qh * d;
            let lo = (r << 16u) | (w & 0xffffu);
            let ql = div_u32(lo, v);
            r = lo - ql * d;
            q[u32(k)] = (qh << 16u) | ql;
        }
        return DivMod(q, r);
    }
    // Any other divisor: restoring binary long division, one quotient bit per step, from the
    // numerator's top bit. 2r + bit may need 33 bits; `carry` holds the 33rd, and then the
    // wrapped difference is the true one (2r + bit − d < d < 2^32).
    for (var i = u128_bit_length(n); i > 0u; i--) {
        let b = i - 1u;
        let bit = (n[b / 32u] >> (b % 32u)) & 1u;
        let carry = (r >> 31u) == 1u;
        r = (r << 1u) | bit;
        if carry || r >= d {
            r = r - d;
            q[b / 32u] = q[b / 32u] | (1u << (b % 32u));
        }
    }
    return DivMod(q, r);
}

/// ⌊n / d⌋ for signed n and 0 < d < 2^31 (Rust: `n.div_euclid(d)`, which is floor for d > 0).
fn i128_div_floor_u32(n: I128, v: Divisor) -> I128 {
    if v.x == 1u {
        return n;
    }
    if !i128_is_neg(n) {
        return u128_divmod_u32(n, v).q;
    }
    // ⌊−x / d⌋ = −⌈x / d⌉.
    let m = u128_divmod_u32(i128_neg(n), v);
    var q = m.q;
    if m.r != 0u {
        q = i128_add(q, I128(1u, 0u, 0u, 0u));
    }
    return i128_neg(q);
}

/// a < b, both signed.
fn i128_lt(a: I128, b: I128) -> bool {
    let na = i128_is_neg(a);
    let nb = i128_is_neg(b);
    if na != nb {
        return na;
    }
    for (var k = 3i; k >= 0i; k--) {
        let i = u32(k);
        if a[i] != b[i] {
            return a[i] < b[i];
        }
    }
    return false;
}

/// clamp(a, lo, hi) as an i32.
fn i128_clamp_i32(a: I128, lo: i32, hi: i32) -> i32 {
    if i128_lt(a, i128_from_i32(lo)) {
        return lo;
    }
    if i128_lt(i128_from_i32(hi), a) {
        return hi;
    }
    return bitcast<i32>(a.x);
}

// ---- texel indices -----------------------------------------------------------------------------

/// i mod n rounded toward −∞ (Rust: `i.rem_euclid(n)`), 0 ≤ result < n, for n > 0. Written
/// with unsigned `%` only: WGSL's signed `%` truncates, but naga translates it to GLSL's `%`,
/// which is undefined for negative operands (Mesa's llvmpipe computes it as an unsigned
/// remainder: −1 % 34 gave 17, not −1), so a REPEAT index below 0 would pick the wrong texel.
fn floor_mod(i: i32, n: u32) -> u32 {
    if i < 0 {
        // −i − 1 ≥ 0 even for i32::MIN; (−i − 1) mod n counts back from n − 1.
        return n - 1u - (bitcast<u32>(-(i + 1)) % n);
    }
    return bitcast<u32>(i) % n;
}

/// The texel index on an axis of n texels: REPEAT wraps, CLAMP_TO_EDGE clamps to [0, n − 1]
/// (the `wrap` closure of `Fixed::tex_axis` and `Float::tex_axis`).
fn wrap_index(i: i32, n: i32, repeat: bool) -> u32 {
    if repeat {
        return floor_mod(i, u32(n));
    }
    return u32(clamp(i, 0, n - 1));
}
