// histogram.wgsl — src/ops/histogram.rs (histogram and minmax, the last stages of pixel
// transfer) and the final conversion that follows them (backend/cpu.rs `run_transfer`).
// Counts are integer atomic sums and extremes integer atomic min/max of order-preserving keys,
// so the result does not depend on the order the GPU visits pixels in.

struct HistogramParams {
    /// width, height of the image, histogram width, flags (1: histogram, 2: minmax).
    size: vec4<u32>,
}

@group(0) @binding(1) var<uniform> HIST: HistogramParams;
@group(0) @binding(2) var<storage, read_write> pixels: array<vec4<S>>;
/// counts[bin·4 + component].
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;
/// Keys of the minimum (0..4) and maximum (4..8) of each component.
@group(0) @binding(4) var<storage, read_write> extremes: array<atomic<u32>, 8>;

@compute @workgroup_size(8, 8)
fn histogram_minmax(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= HIST.size.x || id.y >= HIST.size.y {
        return;
    }
    let px = pixels[id.y * HIST.size.x + id.x];
    for (var c = 0u; c < 4u; c++) {
        if (HIST.size.w & 1u) != 0u {
            atomicAdd(&counts[ar_index(px[c], HIST.size.z) * 4u + c], 1u);
        }
        if (HIST.size.w & 2u) != 0u && !ar_minmax_skips(px[c]) {
            let key = ar_order_key(px[c]);
            atomicMin(&extremes[c], key);
            atomicMax(&extremes[4u + c], key);
        }
    }
}

/// GL's final conversion: clamp to [0,1] (only dispatched when the transfer format does not
/// clamp after every stage).
@compute @workgroup_size(8, 8)
fn final_clamp(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= HIST.size.x || id.y >= HIST.size.y {
        return;
    }
    let i = id.y * HIST.size.x + id.x;
    let px = pixels[i];
    pixels[i] = vec4<S>(ar_clamp_unit(px.x), ar_clamp_unit(px.y), ar_clamp_unit(px.z), ar_clamp_unit(px.w));
}
