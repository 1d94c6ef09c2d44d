// Exclusive prefix sum of the cell counts into cell_start (the middle of the counting sort in
// hash.wgsl; CellList::build's `counts` loop). Three dispatches: per-block totals, a scan of the
// block totals in one workgroup, and the per-block scan with its offset. A block is
// SCAN_WORKGROUP_SIZE threads x 4 counts. The scan covers cells + 1 entries (the last count is
// always 0), so cell_start[cells] is the number of active particles.

const SCAN_ITEMS: u32 = 4u;

var<workgroup> scan_shared: array<u32, SCAN_WORKGROUP_SIZE>;

fn scan_length() -> u32 {
    return params.grid_dims.w + 1u;
}

// Inclusive Hillis–Steele scan of scan_shared (must be reached by the whole workgroup).
fn workgroup_inclusive_scan(lid: u32) {
    for (var offset = 1u; offset < SCAN_WORKGROUP_SIZE; offset *= 2u) {
        var add = 0u;
        if lid >= offset {
            add = scan_shared[lid - offset];
        }
        workgroupBarrier();
        scan_shared[lid] += add;
        workgroupBarrier();
    }
}

@compute @workgroup_size(SCAN_WORKGROUP_SIZE)
fn scan_reduce(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let base = (wid.x * SCAN_WORKGROUP_SIZE + lid.x) * SCAN_ITEMS;
    let m = scan_length();
    var sum = 0u;
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        if base + k < m {
            sum += atomicLoad(&cell_counts[base + k]);
        }
    }
    scan_shared[lid.x] = sum;
    workgroupBarrier();
    workgroup_inclusive_scan(lid.x);
    // After a failure (bindings.wgsl `halted`) only the stores are skipped: the barriers above
    // must be reached by the whole workgroup.
    let stop = workgroup_halted(lid.x);
    if lid.x == SCAN_WORKGROUP_SIZE - 1u && !stop {
        block_sums[wid.x] = scan_shared[lid.x];
    }
}

@compute @workgroup_size(SCAN_WORKGROUP_SIZE)
fn scan_block_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    let blocks = params.scan_blocks;
    let per = (blocks + SCAN_WORKGROUP_SIZE - 1u) / SCAN_WORKGROUP_SIZE;
    let first = lid.x * per;
    let last = min(first + per, blocks);
    var local_sum = 0u;
    for (var k = first; k < last; k++) {
        local_sum += block_sums[k];
    }
    scan_shared[lid.x] = local_sum;
    workgroupBarrier();
    workgroup_inclusive_scan(lid.x);
    var running = scan_shared[lid.x] - local_sum;
    if workgroup_halted(lid.x) {
        return;
    }
    for (var k = first; k < last; k++) {
        let b = block_sums[k];
        block_sums[k] = running;
        running += b;
    }
}

@compute @workgroup_size(SCAN_WORKGROUP_SIZE)
fn scan_apply(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let base = (wid.x * SCAN_WORKGROUP_SIZE + lid.x) * SCAN_ITEMS;
    let m = scan_length();
    var values: array<u32, 4>;
    var sum = 0u;
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        var v = 0u;
        if base + k < m {
            v = atomicLoad(&cell_counts[base + k]);
        }
        values[k] = v;
        sum += v;
    }
    scan_shared[lid.x] = sum;
    workgroupBarrier();
    workgroup_inclusive_scan(lid.x);
    var running = block_sums[wid.x] + scan_shared[lid.x] - sum;
    if workgroup_halted(lid.x) {
        return;
    }
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        if base + k < m {
            cell_start[base + k] = running;
        }
        running += values[k];
    }
}
