// blend.wgsl — src/ops/blend.rs: blending with the imaging subset's equations, factors and
// constant colour, and the colour mask. Source and destination are framebuffer samples.
// Functions only: rasterize.wgsl calls them per fragment.

struct BlendParams {
    /// Enabled (1/0), equation (EQ_*), source factor, destination factor (FACTOR_*).
    mode: vec4<u32>,
    /// BLEND_COLOR in the framebuffer format.
    constant: vec4<S>,
    /// x: 0 stored in the framebuffer slot, y: 1 in the framebuffer slot.
    zero_one: vec4<S>,
}

const EQ_ADD: u32 = 0u;
const EQ_SUBTRACT: u32 = 1u;
const EQ_REVERSE_SUBTRACT: u32 = 2u;
const EQ_MIN: u32 = 3u;
const EQ_MAX: u32 = 4u;

const FACTOR_ZERO: u32 = 0u;
const FACTOR_ONE: u32 = 1u;
const FACTOR_SRC_COLOR: u32 = 2u;
const FACTOR_ONE_MINUS_SRC_COLOR: u32 = 3u;
const FACTOR_DST_COLOR: u32 = 4u;
const FACTOR_ONE_MINUS_DST_COLOR: u32 = 5u;
const FACTOR_SRC_ALPHA: u32 = 6u;
const FACTOR_ONE_MINUS_SRC_ALPHA: u32 = 7u;
const FACTOR_DST_ALPHA: u32 = 8u;
const FACTOR_ONE_MINUS_DST_ALPHA: u32 = 9u;
const FACTOR_CONSTANT_COLOR: u32 = 10u;
const FACTOR_ONE_MINUS_CONSTANT_COLOR: u32 = 11u;
const FACTOR_CONSTANT_ALPHA: u32 = 12u;
const FACTOR_ONE_MINUS_CONSTANT_ALPHA: u32 = 13u;
const FACTOR_SRC_ALPHA_SATURATE: u32 = 14u;

/// `Blend::factor` for component c.
fn blend_factor(b: BlendParams, f: u32, c: u32, s: vec4<S>, d: vec4<S>) -> S {
    let k = b.constant;
    switch f {
        case FACTOR_ZERO: { return b.zero_one.x; }
        case FACTOR_ONE: { return b.zero_one.y; }
        case FACTOR_SRC_COLOR: { return s[c]; }
        case FACTOR_ONE_MINUS_SRC_COLOR: { return ar_one_minus(s[c]); }
        case FACTOR_DST_COLOR: { return d[c]; }
        case FACTOR_ONE_MINUS_DST_COLOR: { return ar_one_minus(d[c]); }
        case FACTOR_SRC_ALPHA: { return s.w; }
        case FACTOR_ONE_MINUS_SRC_ALPHA: { return ar_one_minus(s.w); }
        case FACTOR_DST_ALPHA: { return d.w; }
        case FACTOR_ONE_MINUS_DST_ALPHA: { return ar_one_minus(d.w); }
        case FACTOR_CONSTANT_COLOR: { return k[c]; }
        case FACTOR_ONE_MINUS_CONSTANT_COLOR: { return ar_one_minus(k[c]); }
        case FACTOR_CONSTANT_ALPHA: { return k.w; }
        case FACTOR_ONE_MINUS_CONSTANT_ALPHA: { return ar_one_minus(k.w); }
        default: {
            // SRC_ALPHA_SATURATE: (f, f, f, 1) with f = min(As, 1 − Ad).
            if c < 3u {
                return ar_min(s.w, ar_one_minus(d.w));
            }
            return b.zero_one.y;
        }
    }
}

/// `Blend::apply`: MIN and MAX ignore the factors (EXT_blend_minmax).
fn blend_apply(b: BlendParams, s: vec4<S>, d: vec4<S>) -> vec4<S> {
    var out = d;
    // The equation is rasterize.wgsl's pipeline constant (also in b.mode.y).
    let eq = BLEND_EQUATION;
    for (var c = 0u; c < 4u; c++) {
        if eq == EQ_MIN {
            out[c] = ar_min(s[c], d[c]);
        } else if eq == EQ_MAX {
            out[c] = ar_max(s[c], d[c]);
        } else {
            let fs = blend_factor(b, b.mode.z, c, s, d);
            let fd = blend_factor(b, b.mode.w, c, s, d);
            if eq == EQ_ADD {
                out[c] = ar_blend_sum(s[c], fs, d[c], fd, false);
            } else if eq == EQ_SUBTRACT {
                out[c] = ar_blend_sum(s[c], fs, d[c], fd, true);
            } else {
                out[c] = ar_blend_sum(d[c], fd, s[c], fs, true);
            }
        }
    }
    return out;
}

/// `masked_store`: masked components keep the framebuffer value. One scalar select per
/// component: naga writes a select on a boolean vector as GLSL's `mix(a, b, bvec4)`, which for
/// integer vectors needs GLSL 4.50 or EXT_shader_integer_mix (absent from OpenGL ES 3.1).
fn masked_store(dst: vec4<S>, value: vec4<S>, mask: vec4<u32>) -> vec4<S> {
    var out = dst;
    for (var c = 0u; c < 4u; c++) {
        out[c] = select(dst[c], value[c], mask[c] != 0u);
    }
    return out;
}
