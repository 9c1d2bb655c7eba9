// convolution.wgsl — src/ops/convolution.rs: 1D, 2D and separable filters in correlation form
// with the three border modes. Entry points mirror the CPU's branches of `Filter::apply`:
// `convolution_full` (Taps::Full), and `separable_rows` then `separable_columns`
// (Taps::Separable: unrounded row sums, then one rounding per output component).

struct ConvolutionParams {
    /// Source width and height, output width and height.
    size: vec4<u32>,
    /// Filter width and height, border mode (0 REDUCE, 1 CONSTANT, 2 REPLICATE), rows of row
    /// sums the separable column pass reads (output height + filter height − 1).
    kernel: vec4<u32>,
    /// Source coordinate of tap (0,0) for output (0,0), and the filter centre (⌊W/2⌋, ⌊H/2⌋).
    origin: vec4<i32>,
    /// 1 for each component the filter's format convolves; the others are the centre pixel's.
    convolved: vec4<u32>,
    /// CONVOLUTION_BORDER_COLOR in the transfer format.
    border: vec4<S>,
}

const BORDER_REDUCE: u32 = 0u;
const BORDER_CONSTANT: u32 = 1u;

@group(0) @binding(1) var<uniform> CONV: ConvolutionParams;
@group(0) @binding(2) var<storage, read> src: array<vec4<S>>;
@group(0) @binding(3) var<storage, read_write> dst: array<vec4<S>>;
/// Full: taps[m·W + n] is F[n, m]. Separable: the W row taps, then the H column taps.
@group(0) @binding(4) var<storage, read> taps: array<vec4<K>>;
/// Separable only: unrounded row sums, (rows needed) × (output width), 4 components each.
@group(0) @binding(5) var<storage, read_write> row_sums: array<array<W, 4>>;

/// `Sampler::at`: a source pixel, or the border rule outside the image.
fn sample(x: i32, y: i32) -> vec4<S> {
    let w = i32(CONV.size.x);
    let h = i32(CONV.size.y);
    if x >= 0 && x < w && y >= 0 && y < h {
        return src[u32(y * w + x)];
    }
    if CONV.kernel.z == BORDER_CONSTANT {
        return CONV.border;
    }
    return src[u32(clamp(y, 0, h - 1) * w + clamp(x, 0, w - 1))];
}

@compute @workgroup_size(8, 8)
fn convolution_full(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= CONV.size.z || id.y >= CONV.size.w {
        return;
    }
    let i = i32(id.x);
    let j = i32(id.y);
    let ox = CONV.origin.x;
    let oy = CONV.origin.y;
    let centre = sample(i + ox + CONV.origin.z, j + oy + CONV.origin.w);
    let fw = i32(CONV.kernel.x);
    var acc = array<W, 4>(ar_wide_zero(), ar_wide_zero(), ar_wide_zero(), ar_wide_zero());
    for (var m = 0i; m < i32(CONV.kernel.y); m++) {
        for (var n = 0i; n < fw; n++) {
            let s = sample(i + ox + n, j + oy + m);
            let k = taps[u32(m * fw + n)];
            for (var c = 0u; c < 4u; c++) {
                acc[c] = ar_mac(acc[c], s[c], k[c]);
            }
        }
    }
    var out = centre;
    for (var c = 0u; c < 4u; c++) {
        if CONV.convolved[c] != 0u {
            out[c] = ar_finish(acc[c], KIND_KERNEL);
        }
    }
    dst[id.y * CONV.size.z + id.x] = out;
}

/// Pass 1: the row filter over every source row the column filter will read, unrounded.
@compute @workgroup_size(8, 8)
fn separable_rows(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= CONV.size.z || id.y >= CONV.kernel.w {
        return;
    }
    let y = i32(id.y) + CONV.origin.y;
    var acc = array<W, 4>(ar_wide_zero(), ar_wide_zero(), ar_wide_zero(), ar_wide_zero());
    for (var n = 0u; n < CONV.kernel.x; n++) {
        let s = sample(i32(id.x) + CONV.origin.x + i32(n), y);
        let k = taps[n];
        for (var c = 0u; c < 4u; c++) {
            acc[c] = ar_mac(acc[c], s[c], k[c]);
        }
    }
    row_sums[id.y * CONV.size.z + id.x] = acc;
}

/// Pass 2: the column filter over the row sums, rounded once (`Arith::finish_separable`).
@compute @workgroup_size(8, 8)
fn separable_columns(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= CONV.size.z || id.y >= CONV.size.w {
        return;
    }
    let i = i32(id.x);
    let j = i32(id.y);
    let centre = sample(i + CONV.origin.x + CONV.origin.z, j + CONV.origin.y + CONV.origin.w);
    var out = centre;
    for (var c = 0u; c < 4u; c++) {
        if CONV.convolved[c] == 0u {
            continue;
        }
        var acc = ar_sep_zero();
        for (var m = 0u; m < CONV.kernel.y; m++) {
            let w = row_sums[(id.y + m) * CONV.size.z + id.x][c];
            acc = ar_sep_mac(acc, w, taps[CONV.kernel.x + m][c]);
        }
        out[c] = ar_sep_finish(acc);
    }
    dst[id.y * CONV.size.z + id.x] = out;
}
