// color_table.wgsl — src/ops/color_table.rs, lookup: each component the table's format replaces
// indexes the table with its own value (round(clamp(c)·(W−1))); the entry, stored at table
// precision, is converted to the transfer format (the CPU converts all entries once at
// definition; the formula and the result are the same).

struct TableParams {
    /// width, height of the image, table width, unused.
    size: vec4<u32>,
    /// 1 for each component the table's format replaces.
    replaced: vec4<u32>,
}

@group(0) @binding(1) var<uniform> TABLE: TableParams;
@group(0) @binding(2) var<storage, read_write> pixels: array<vec4<S>>;
/// The entries as stored (table slot), expanded to RGBA positions.
@group(0) @binding(3) var<storage, read> entries: array<vec4<S>>;

@compute @workgroup_size(8, 8)
fn color_table(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= TABLE.size.x || id.y >= TABLE.size.y {
        return;
    }
    let i = id.y * TABLE.size.x + id.x;
    var px = pixels[i];
    for (var c = 0u; c < 4u; c++) {
        if TABLE.replaced[c] != 0u {
            let entry = entries[ar_index(px[c], TABLE.size.z)];
            px[c] = ar_convert(entry[c], SLOT_TABLE, SLOT_TRANSFER);
        }
    }
    pixels[i] = px;
}
