// float.wgsl — `Float<f32>` of src/arith/float.rs in WGSL: the f32 path, operation for operation.
//
// The second implementation of the `ar_*` interface (fixed.wgsl is the first). The CPU computes
// in f32 with IEEE round-to-nearest-even and never fuses a multiply into an add; Vulkan rounds
// f32 add and multiply correctly too, but lets a compiler contract a·b + c into one fma. So
// every product that feeds an addition goes through `nofuse`, an XOR with a uniform zero the
// compiler cannot see through. Discrete decisions the CPU makes in f64 (table and histogram
// indices, texture addressing) are computed exactly in integers (wide.wgsl), so the same texel
// and table entry are chosen.

alias S = f32;
alias K = f32;
alias W = f32;
alias A = f32;
alias Wt = f32;
alias SepAcc = f32;

struct ArithParams {
    /// Per slot (transfer, table, texel, framebuffer): 1 when storing clamps to [0,1].
    slot_clamp: vec4<u32>,
    /// Per slot: 1 when the slot is an emulated unorm (rounded to the grid below).
    slot_has_grid: vec4<u32>,
    /// Per slot: the grid 2ᴺ−1 and 1/(2ᴺ−1) (computed in f32 on the host, as the CPU does).
    slot_grid: vec4<f32>,
    slot_inv_grid: vec4<f32>,
    /// Texcoord, LINEAR weight and accumulation-buffer grids: has (1/0) …
    has_grid: vec4<u32>,
    /// … the grid (2ᴺ−1, 2^B, 2^(N−1)−1) …
    grid: vec4<f32>,
    /// … and its inverse.
    inv_grid: vec4<f32>,
    /// y: always 0 (see `nofuse`); x, z, w unused.
    flags: vec4<u32>,
}

@group(0) @binding(0) var<uniform> AR: ArithParams;

/// The profile's rounding: true to nearest (⌊x + ½⌋), false to truncate (a pipeline constant,
/// as in fixed.wgsl).
override NEAREST: bool = true;

/// Declared for the same pipeline constants as fixed.wgsl; the f32 path does not use it.
override TEX_FILTER_IN_64_BITS: bool = false;

const SLOT_TRANSFER: u32 = 0u;
const SLOT_TABLE: u32 = 1u;
const SLOT_TEXEL: u32 = 2u;
const SLOT_FB: u32 = 3u;
const KIND_KERNEL: u32 = 0u;
const KIND_MATRIX: u32 = 1u;
const GRID_TEXCOORD: u32 = 0u;
const GRID_WEIGHT: u32 = 1u;
const GRID_ACCUM: u32 = 2u;

/// The value of x, computed so that it cannot be fused with the operation that uses it.
fn nofuse(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) ^ AR.flags.y);
}

/// Float::round.
fn f_round(x: f32) -> f32 {
    if NEAREST {
        return floor(x + 0.5);
    }
    return floor(x);
}

/// x is NaN, decided on the bits: a GLSL compiler may assume that NaN does not occur and fold
/// `x != x` (or an ordered comparison's NaN case) away; integer operations it cannot.
fn is_nan(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u;
}

/// Float::clamp01 (NaN passes through, as in Rust).
fn clamp01(x: f32) -> f32 {
    if is_nan(x) {
        return x;
    }
    if x < 0.0 {
        return 0.0;
    }
    if x > 1.0 {
        return 1.0;
    }
    return x;
}

/// Float::put with an explicit slot description.
fn f_put(x: f32, clamps: bool, has_grid: bool, m: f32, inv: f32) -> f32 {
    var y = x;
    if clamps {
        y = clamp01(y);
    }
    if has_grid {
        y = f_round(nofuse(y * m)) * inv;
    }
    return y;
}

fn put_slot(x: f32, slot: u32) -> f32 {
    return f_put(x, AR.slot_clamp[slot] != 0u, AR.slot_has_grid[slot] != 0u, AR.slot_grid[slot], AR.slot_inv_grid[slot]);
}

// ---- storing -----------------------------------------------------------------------------------

fn ar_convert(s: S, from_slot: u32, to_slot: u32) -> S {
    return put_slot(s, to_slot);
}

fn ar_one(slot: u32) -> S {
    return 1.0;
}

fn ar_clamp_unit(s: S) -> S {
    return clamp01(s);
}

// ---- sums of products --------------------------------------------------------------------------

fn ar_wide_zero() -> W {
    return 0.0;
}

fn ar_mac(w: W, s: S, k: K) -> W {
    return w + nofuse(s * k);
}

fn ar_add_bias(w: W, b: K) -> W {
    return w + b;
}

fn ar_finish(w: W, kind: u32) -> S {
    return put_slot(w, SLOT_TRANSFER);
}

fn ar_sep_zero() -> SepAcc {
    return 0.0;
}

fn ar_sep_mac(acc: SepAcc, w: W, k: K) -> SepAcc {
    return acc + nofuse(w * k);
}

fn ar_sep_finish(acc: SepAcc) -> S {
    return put_slot(acc, SLOT_TRANSFER);
}

// ---- exact helpers for decisions the CPU makes in f64 -------------------------------------------

/// An f32 x > 0 as m·2^e with m an integer below 2^24 (subnormals included).
struct Split {
    m: u32,
    e: i32,
}

fn split_f32(x: f32) -> Split {
    let bits = bitcast<u32>(x);
    let exp = i32((bits >> 23u) & 0xffu);
    let frac = bits & 0x7fffffu;
    if exp == 0 {
        return Split(frac, -149);
    }
    return Split(frac | 0x800000u, exp - 150);
}

/// The f32 nearest to n (ties to even), for n < 2^63 — one correctly rounded conversion.
fn u64_to_f32(n: I64) -> f32 {
    if n.y == 0u && n.x == 0u {
        return 0.0;
    }
    let len = select(firstLeadingBit(n.x) + 1u, firstLeadingBit(n.y) + 33u, n.y != 0u);
    if len <= 24u {
        return f32(n.x);
    }
    let shift = len - 24u;
    var mant = i64_shr(n, shift).x;
    let rest = i64_sub(n, i64_shl(I64(mant, 0u), shift));
    let half = i64_shl(I64(1u, 0u), shift - 1u);
    if i64_lt(half, rest) || (all(rest == half) && (mant & 1u) == 1u) {
        mant = mant + 1u;
    }
    return ldexp(f32(mant), i32(shift));
}

/// Float::index: ⌊clamp(s,0,1)·(W−1) + ½⌋ (the CPU's f64 product and sum are exact or cannot
/// change the floor, see docs/gpu.md), as ⌊(2·m·(W−1) + 2^−e) / 2^(1−e)⌋ in integers.
fn ar_index(s: S, width: u32) -> u32 {
    // NaN clamps to NaN, and Rust's `NaN as usize` is 0.
    if is_nan(s) || s <= 0.0 {
        return 0u;
    }
    if s >= 1.0 {
        return width - 1u;
    }
    let p = split_f32(s);
    let k = u32(1 - p.e);
    if k > 62u {
        return 0u;
    }
    let twice = i64_shl(u32_mul_wide(p.m, width - 1u), 1u);
    let num = i64_add(twice, i64_shl(I64(1u, 0u), k - 1u));
    return i64_shr(num, k).x;
}

// ---- texture -----------------------------------------------------------------------------------

fn ar_mul(a: S, b: S) -> S {
    return put_slot(a * b, SLOT_TRANSFER);
}

fn ar_add_sat(a: S, b: S) -> S {
    let x = a + b;
    return put_slot(select(x, 1.0, x > 1.0), SLOT_TRANSFER);
}

struct TexAxis {
    i0: u32,
    i1: u32,
    w: Wt,
}

/// Float::tex_axis. c = put(s) in the texcoord format (always clamped), u = c·size in f64 on
/// the CPU; here u·2^−e = m·size is an integer (< 2^38), so NEAREST ⌊u⌋ and LINEAR ⌊u − ½⌋ are
/// exact shifts, and α = (u − ½) − i₀ is rounded once to f32. (The CPU's f64 u − ½ is exact for
/// c ≥ 2^−15; below that α may differ in its last bit — docs/gpu.md.)
fn ar_tex_axis(s: S, size: u32, linear: bool, repeat: bool) -> TexAxis {
    let c = f_put(s, true, AR.has_grid[GRID_TEXCOORD] != 0u, AR.grid[GRID_TEXCOORD], AR.inv_grid[GRID_TEXCOORD]);
    let n = i32(size);
    var i0 = 0i;
    var alpha = 0.0;
    if is_nan(c) {
        // NaN: Rust's `NaN as i64` is 0 and the weight stays NaN.
        i0 = 0;
        alpha = c;
    } else if c == 0.0 {
        i0 = select(0, -1, linear);
        alpha = select(0.0, 0.5, linear);
    } else {
        let p = split_f32(c);
        let u = u32_mul_wide(p.m, size);
        let k = u32(-p.e);
        if !linear {
            if k < 64u {
                i0 = bitcast<i32>(i64_shr(u, k).x);
            }
        } else if k + 1u <= 62u {
            // v = (u − ½)·2^(k+1) = 2·m·size − 2^k.
            let v = i64_sub(i64_shl(u, 1u), i64_shl(I64(1u, 0u), k));
            i0 = bitcast<i32>(i64_shr(v, k + 1u).x);
            let f = i64_sub(v, i64_shl(i64_from_i32(i0), k + 1u));
            alpha = ldexp(u64_to_f32(f), -i32(k + 1u));
        } else {
            // c < 2^−38: u − ½ is −½ to within 2^−24.
            i0 = -1;
            alpha = 0.5 + ldexp(u64_to_f32(u), -i32(k));
        }
    }
    if linear {
        if AR.has_grid[GRID_WEIGHT] != 0u {
            alpha = floor(nofuse(alpha * AR.grid[GRID_WEIGHT])) * AR.inv_grid[GRID_WEIGHT];
        }
        return TexAxis(wrap_index(i0, n, repeat), wrap_index(i0 + 1, n, repeat), alpha);
    }
    let i = wrap_index(i0, n, repeat);
    return TexAxis(i, i, 0.0);
}

/// Float::tex_filter: Σ tₖ·Π(w or 1 − w), in the CPU's order, then put in the transfer slot.
fn ar_tex_filter(t: array<S, 8>, w: array<Wt, 3>, dims: u32) -> S {
    var sum = 0.0;
    for (var k = 0u; k < (1u << dims); k++) {
        var p = t[k];
        for (var a = 0u; a < dims; a++) {
            p = p * select(1.0 - w[a], w[a], ((k >> a) & 1u) == 1u);
        }
        sum = sum + nofuse(p);
    }
    return put_slot(sum, SLOT_TRANSFER);
}

// ---- blending ----------------------------------------------------------------------------------

fn ar_one_minus(f: S) -> S {
    return 1.0 - f;
}

fn ar_min(a: S, b: S) -> S {
    return select(a, b, b < a);
}

fn ar_max(a: S, b: S) -> S {
    return select(a, b, b > a);
}

/// Float::blend_sum: clamp(s·fs ± d·fd) put in the framebuffer slot.
fn ar_blend_sum(s: S, fs: S, d: S, fd: S, subtract: bool) -> S {
    let a = nofuse(s * fs);
    let b = nofuse(d * fd);
    let x = select(a + b, a - b, subtract);
    return put_slot(clamp01(x), SLOT_FB);
}

// ---- accumulation buffer -----------------------------------------------------------------------

/// Float::accum_put: clamp to [−1, 1], then the sN grid if there is one.
fn accum_put(x: f32) -> f32 {
    var y = x;
    if y < -1.0 {
        y = -1.0;
    } else if y > 1.0 {
        y = 1.0;
    }
    if AR.has_grid[GRID_ACCUM] != 0u {
        y = f_round(nofuse(y * AR.grid[GRID_ACCUM])) * AR.inv_grid[GRID_ACCUM];
    }
    return y;
}

fn ar_accum_scaled(c: S, v: K) -> A {
    return accum_put(c * v);
}

fn ar_accum_add(a: A, b: A) -> A {
    return accum_put(a + b);
}

fn ar_accum_mul(a: A, v: K) -> A {
    return accum_put(a * v);
}

fn ar_accum_return(a: A, v: K) -> S {
    return put_slot(clamp01(a * v), SLOT_FB);
}

// ---- minmax ------------------------------------------------------------------------------------

/// An unsigned key that orders like the f32 value (−0 just below +0).
fn ar_order_key(s: S) -> u32 {
    let b = bitcast<u32>(s);
    return select(b ^ 0x80000000u, ~b, (b >> 31u) == 1u);
}

/// f64::min and f64::max ignore NaN, so minmax skips it.
fn ar_minmax_skips(s: S) -> bool {
    return is_nan(s);
}
