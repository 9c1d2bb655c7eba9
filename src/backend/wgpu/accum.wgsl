// accum.wgsl — src/ops/accum.rs: one glAccum operation between the framebuffer and the
// accumulation buffer. LOAD A = v·C; ACCUM A += v·C; ADD A += v; MULT A ·= v; RETURN
// C = clamp(v·A) through the colour mask.

struct AccumParams {
    /// width, height, operation (OP_*, also the pipeline constant ACCUM_OP), unused.
    size: vec4<u32>,
    /// 1 for each component the colour mask lets through (RETURN only).
    mask: vec4<u32>,
    /// x: the operand as a matrix coefficient.
    value: vec4<K>,
    /// x: the operand as an accumulation-buffer constant (ADD).
    constant: vec4<A>,
}

const OP_LOAD: u32 = 0u;
const OP_ACCUM: u32 = 1u;
const OP_ADD: u32 = 2u;
const OP_MULT: u32 = 3u;
const OP_RETURN: u32 = 4u;

/// The operation (OP_*), as a pipeline constant so that each variant holds only its own code.
override ACCUM_OP: u32 = 0u;

@group(0) @binding(1) var<uniform> ACC: AccumParams;
@group(0) @binding(2) var<storage, read_write> acc: array<vec4<A>>;
@group(0) @binding(3) var<storage, read_write> fb: array<vec4<S>>;

@compute @workgroup_size(8, 8)
fn accum(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= ACC.size.x || id.y >= ACC.size.y {
        return;
    }
    let i = id.y * ACC.size.x + id.x;
    let op = ACCUM_OP;
    let v = ACC.value.x;
    var a = acc[i];
    var c = fb[i];
    for (var k = 0u; k < 4u; k++) {
        switch op {
            case OP_LOAD: { a[k] = ar_accum_scaled(c[k], v); }
            case OP_ACCUM: { a[k] = ar_accum_add(a[k], ar_accum_scaled(c[k], v)); }
            case OP_ADD: { a[k] = ar_accum_add(a[k], ACC.constant.x); }
            case OP_MULT: { a[k] = ar_accum_mul(a[k], v); }
            default: {
                if ACC.mask[k] != 0u {
                    c[k] = ar_accum_return(a[k], v);
                }
            }
        }
    }
    if op == OP_RETURN {
        fb[i] = c;
    } else {
        acc[i] = a;
    }
}
