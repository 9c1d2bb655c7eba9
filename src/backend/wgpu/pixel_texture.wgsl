// pixel_texture.wgsl — src/ops/pixel_texture.rs: SGIX_pixel_texture. The fragment's R, G, B
// become s, t, r; a 1D/2D/3D lookup (NEAREST or LINEAR, CLAMP_TO_EDGE or REPEAT); then the
// texture environment. Functions only: rasterize.wgsl calls them per fragment.

struct TextureParams {
    /// Texture width, height, depth (1 for unused axes), dimensions (1, 2, 3).
    size: vec4<u32>,
    /// Base format (FORMAT_*), environment (ENV_*), 1 for LINEAR (also the pipeline constant
    /// TEXTURE_LINEAR), 1 for REPEAT.
    mode: vec4<u32>,
}

const FORMAT_RGBA: u32 = 0u;
const FORMAT_RGB: u32 = 1u;
const FORMAT_ALPHA: u32 = 2u;
const FORMAT_LUMINANCE: u32 = 3u;
const FORMAT_LUMINANCE_ALPHA: u32 = 4u;
const FORMAT_INTENSITY: u32 = 5u;
const ENV_REPLACE: u32 = 0u;
const ENV_MODULATE: u32 = 1u;
const ENV_ADD: u32 = 2u;

/// Texels at texel precision, expanded to RGBA positions, s fastest.
@group(0) @binding(4) var<storage, read> texels: array<vec4<S>>;

/// `Texture::sample`: the filtered texel for a fragment colour, in the transfer slot.
fn texture_sample(tex: TextureParams, px: vec4<S>) -> vec4<S> {
    // Dimensions and filter are rasterize.wgsl's pipeline constants.
    let linear = TEXTURE_LINEAR;
    let repeat = tex.mode.w != 0u;
    let d = TEXTURE_DIMS;
    var lo = vec3<u32>(0u);
    var hi = vec3<u32>(0u);
    var w = array<Wt, 3>();
    for (var a = 0u; a < d; a++) {
        let axis = ar_tex_axis(px[a], tex.size[a], linear, repeat);
        lo[a] = axis.i0;
        hi[a] = axis.i1;
        w[a] = axis.w;
    }
    var out = vec4<S>();
    if linear {
        let n = 1u << d;
        var idx = array<u32, 8>();
        for (var k = 0u; k < n; k++) {
            let x = select(lo.x, hi.x, (k & 1u) != 0u);
            let y = select(select(lo.y, hi.y, (k & 2u) != 0u), 0u, d < 2u);
            let z = select(select(lo.z, hi.z, (k & 4u) != 0u), 0u, d < 3u);
            idx[k] = (z * tex.size.y + y) * tex.size.x + x;
        }
        for (var c = 0u; c < 4u; c++) {
            var t = array<S, 8>();
            for (var k = 0u; k < n; k++) {
                t[k] = texels[idx[k]][c];
            }
            out[c] = ar_tex_filter(t, w, d);
        }
    } else {
        let y = select(lo.y, 0u, d < 2u);
        let z = select(lo.z, 0u, d < 3u);
        let texel = texels[(z * tex.size.y + y) * tex.size.x + lo.x];
        for (var c = 0u; c < 4u; c++) {
            var t = array<S, 8>();
            t[0] = texel[c];
            out[c] = ar_tex_filter(t, w, 0u);
        }
    }
    return out;
}

/// `combine`: the texture environment (GL 1.2.1 table 3.22; ADD from EXT_texture_env_add).
fn texture_combine(env: u32, format: u32, frag: vec4<S>, tex: vec4<S>) -> vec4<S> {
    // Which parts of the fragment a texture of this base format provides (`provides`).
    let color = format == FORMAT_RGB || format == FORMAT_LUMINANCE || format == FORMAT_RGBA
        || format == FORMAT_LUMINANCE_ALPHA || format == FORMAT_INTENSITY;
    let alpha = format == FORMAT_ALPHA || format == FORMAT_RGBA || format == FORMAT_LUMINANCE_ALPHA
        || format == FORMAT_INTENSITY;
    var out = frag;
    for (var c = 0u; c < 4u; c++) {
        let has = select(alpha, color, c < 3u);
        if !has {
            continue;
        }
        if env == ENV_REPLACE {
            out[c] = tex[c];
        } else if env == ENV_MODULATE {
            out[c] = ar_mul(frag[c], tex[c]);
        } else if c < 3u || format == FORMAT_INTENSITY {
            out[c] = ar_add_sat(frag[c], tex[c]);
        } else {
            out[c] = ar_mul(frag[c], tex[c]);
        }
    }
    return out;
}
