// scale_bias.wgsl — src/ops/scale_bias.rs: c' = finish(c·SCALE + BIAS), one product and one
// rounding per component. Used for all three scale/bias stages of the pipeline.

struct ScaleBiasParams {
    /// width, height of the image, unused, unused.
    size: vec4<u32>,
    scale: vec4<K>,
    bias: vec4<K>,
}

@group(0) @binding(1) var<uniform> SB: ScaleBiasParams;
@group(0) @binding(2) var<storage, read_write> pixels: array<vec4<S>>;

@compute @workgroup_size(8, 8)
fn scale_bias(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= SB.size.x || id.y >= SB.size.y {
        return;
    }
    let i = id.y * SB.size.x + id.x;
    var px = pixels[i];
    for (var c = 0u; c < 4u; c++) {
        let w = ar_add_bias(ar_mac(ar_wide_zero(), px[c], SB.scale[c]), SB.bias[c]);
        px[c] = ar_finish(w, KIND_MATRIX);
    }
    pixels[i] = px;
}
