// selftest.wgsl — runs the wide.wgsl operations (and fixed.wgsl's rdiv_wide) on a list of
// cases so that the host can compare every result with Rust's i64/i128 arithmetic
// (selftest.rs). Pixel tests rarely reach some corners — a remainder exactly equal to the
// divisor, carries across every word — so the library is also tested on its own.

struct Case {
    a: vec4<u32>,
    b: vec4<u32>,
    /// x: shift; y, z, w unused.
    p: vec4<u32>,
    /// The divisor (d < 2^31) and d mod 2^16 (or 1), as `Divisor`s.
    d: Divisor,
    d16: Divisor,
}

struct Outcome {
    mul: vec4<u32>,
    div: vec4<u32>,
    shr: vec4<u32>,
    shl: vec4<u32>,
    add: vec4<u32>,
    /// rdiv_wide(a >> 24, d, shift mod 64).
    rdiv: vec4<u32>,
    /// i64_mul_i32(a.x, b.x) (x, y); i64_shr(a.xy, shift mod 64) (z, w).
    wide64: vec4<u32>,
    /// x: a < b; y: i128_clamp_i32(a, −b.x, b.x) with b.x taken as a positive i32;
    /// z, w: u32_mul_wide(a.x, b.x).
    small: vec4<u32>,
    /// With d16 = d mod 2^16 (or 1): i64_div_floor_small(a.xy, d16) (x, y) and
    /// u64_mul_u32(a.xy, b.x) (z, w).
    div64: vec4<u32>,
    /// div_u32(a.x, d), div_u32(a.y, d16), floor_mod(a.x, d) and floor_mod(b.x, d16) with a.x
    /// and b.x taken as i32.
    div32: vec4<u32>,
}

@group(0) @binding(1) var<uniform> COUNT: vec4<u32>;
@group(0) @binding(2) var<storage, read> cases: array<Case>;
@group(0) @binding(3) var<storage, read_write> outcomes: array<Outcome>;

@compute @workgroup_size(8, 8)
fn wide_selftest(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.y * COUNT.y + id.x;
    if id.x >= COUNT.y || i >= COUNT.x {
        return;
    }
    let c = cases[i];
    let d = c.d;
    let s = c.p.x;
    var o: Outcome;
    o.mul = i128_mul(c.a, c.b);
    o.div = i128_div_floor_u32(c.a, d);
    o.shr = i128_shr(c.a, s);
    o.shl = i128_shl(c.a, s);
    o.add = i128_add(c.a, c.b);
    o.rdiv = rdiv_wide(i128_shr(c.a, 24u), d, s % 64u);
    let m = i64_mul_i32(bitcast<i32>(c.a.x), bitcast<i32>(c.b.x));
    let r = i64_shr(c.a.xy, s % 64u);
    o.wide64 = vec4<u32>(m.x, m.y, r.x, r.y);
    let lim = bitcast<i32>(c.b.x & 0x7fffffffu);
    let w = u32_mul_wide(c.a.x, c.b.x);
    o.small = vec4<u32>(select(0u, 1u, i128_lt(c.a, c.b)), bitcast<u32>(i128_clamp_i32(c.a, -lim, lim)), w.x, w.y);
    let q64 = i64_div_floor_small(c.a.xy, c.d16);
    let p64 = u64_mul_u32(c.a.xy, c.b.x);
    o.div64 = vec4<u32>(q64.x, q64.y, p64.x, p64.y);
    o.div32 = vec4<u32>(div_u32(c.a.x, c.d), div_u32(c.a.y, c.d16),
        floor_mod(bitcast<i32>(c.a.x), c.d.x), floor_mod(bitcast<i32>(c.b.x), c.d16.x));
    outcomes[i] = o;
}
