// rasterize.wgsl — backend/cpu.rs `rasterize`: the per-fragment operations of one draw or copy,
// fused: source pixel → pixel texture (pixel_texture.wgsl) → conversion to the framebuffer
// format → blend (blend.wgsl) → colour mask. The host clips the source to the framebuffer at
// the raster position and passes only the framebuffer rectangle the fragments cover.

struct FragmentParams {
    /// The covered framebuffer rectangle: width and height; the source width; unused.
    rect: vec4<u32>,
    /// The source pixel under the rectangle's (0,0): x, y; unused, unused.
    offset: vec4<u32>,
    /// Unused (the shape of the draw is in the pipeline constants below).
    flags: vec4<u32>,
    /// 1 for each component the colour mask lets through.
    mask: vec4<u32>,
    texture: TextureParams,
    blend: BlendParams,
}

/// The shape of this draw's fragment operations, as pipeline constants so that each variant
/// is compiled with only the code it runs: pixel-texture dimensions (0: no pixel texture), its
/// filter, and the blend equation (EQ_*, or NO_BLEND).
override TEXTURE_DIMS: u32 = 0u;
override TEXTURE_LINEAR: bool = false;
override BLEND_EQUATION: u32 = 5u;
const NO_BLEND: u32 = 5u;

@group(0) @binding(1) var<uniform> FRAG: FragmentParams;
@group(0) @binding(2) var<storage, read> src: array<vec4<S>>;
/// The covered rectangle of the framebuffer, row by row, read and written in place.
@group(0) @binding(3) var<storage, read_write> fb: array<vec4<S>>;

@compute @workgroup_size(8, 8)
fn rasterize(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= FRAG.rect.x || id.y >= FRAG.rect.y {
        return;
    }
    var px = src[(FRAG.offset.y + id.y) * FRAG.rect.z + FRAG.offset.x + id.x];
    if TEXTURE_DIMS != 0u {
        let t = texture_sample(FRAG.texture, px);
        px = texture_combine(FRAG.texture.mode.y, FRAG.texture.mode.x, px, t);
    }
    let s = vec4<S>(
        ar_convert(px.x, SLOT_TRANSFER, SLOT_FB),
        ar_convert(px.y, SLOT_TRANSFER, SLOT_FB),
        ar_convert(px.z, SLOT_TRANSFER, SLOT_FB),
        ar_convert(px.w, SLOT_TRANSFER, SLOT_FB),
    );
    let i = id.y * FRAG.rect.x + id.x;
    let d = fb[i];
    var out = s;
    if BLEND_EQUATION != NO_BLEND {
        out = blend_apply(FRAG.blend, s, d);
    }
    fb[i] = masked_store(d, out, FRAG.mask);
}
