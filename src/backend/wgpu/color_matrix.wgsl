// color_matrix.wgsl — src/ops/color_matrix.rs: (R,G,B,A)ᵀ ← M·(R,G,B,A)ᵀ, each output component
// one sum of four products in the wide accumulator, rounded once.

struct MatrixParams {
    /// width, height of the image, unused, unused.
    size: vec4<u32>,
    /// Row r produces output component r.
    rows: array<vec4<K>, 4>,
}

@group(0) @binding(1) var<uniform> CM: MatrixParams;
@group(0) @binding(2) var<storage, read_write> pixels: array<vec4<S>>;

@compute @workgroup_size(8, 8)
fn color_matrix(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= CM.size.x || id.y >= CM.size.y {
        return;
    }
    let i = id.y * CM.size.x + id.x;
    let src = pixels[i];
    var px = src;
    for (var r = 0u; r < 4u; r++) {
        var w = ar_wide_zero();
        for (var c = 0u; c < 4u; c++) {
            w = ar_mac(w, src[c], CM.rows[r][c]);
        }
        px[r] = ar_finish(w, KIND_MATRIX);
    }
    pixels[i] = px;
}
