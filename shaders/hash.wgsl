// Spatial hashing (docs/PHYSICS.md §2 broad phase). Mirrors src/cpu/broadphase.rs: cell index per particle
// (positions outside the grid clamp onto its boundary cells; kick_drift parks a particle whose
// centre leaves the grid, so only a reach past the edge is clamped), a counting sort (counts here, the
// prefix scan in scan.wgsl, then the scatter) and a per-cell sort so that ids ascend within each
// cell exactly as CellList::build leaves them, whatever order the atomics ran in.

// mirrors cpu::broadphase::GridSpec::cell_coords (relative to the anchored grid origin).
fn cell_coords(anchor: vec3<i32>, offset: vec3<f32>) -> vec3<u32> {
    let rel = grid_relative(anchor, offset);
    var c = vec3<u32>(0u);
    for (var k = 0u; k < 3u; k++) {
        let top = f32(params.grid_dims[k] - 1u);
        if rel[k] >= 0.0 {
            c[k] = u32(min(floor(rel[k]), top));
        }
    }
    return c;
}

// mirrors cpu::broadphase::GridSpec::linear_index
fn linear_cell(c: vec3<u32>) -> u32 {
    return c.x + params.grid_dims.x * (c.y + params.grid_dims.y * c.z);
}

// Cell of each active particle and its arrival rank in that cell (NO_CELL when inactive).
// A non-finite offset (a particle that blew up: kick_drift leaves it for gather_kick to
// report with the step, the particle and the cause) gets NO_CELL too. cell_coords would keep
// a NaN in the grid only by IEEE comparison rules, which WGSL lets a driver assume away, and
// a garbage cell index would then write outside cell_counts (or, clamped, corrupt the scan
// the report reads). The test is on the bit pattern, which no such assumption can fold.
// Here the CPU twin differs on purpose: its NaN position stops the run before any hash.
@compute @workgroup_size(WORKGROUP_SIZE)
fn hash_count(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    if i >= params.n_particles || stop {
        return;
    }
    copy_out_pair_histories(i);
    let p = particles[i];
    if p.in_play == 0u || !is_finite_vec3(p.offset.xyz) {
        cell_rank[i] = vec2<u32>(NO_CELL, 0u);
        return;
    }
    let cell = linear_cell(cell_coords(p.anchor.xyz, p.offset.xyz));
    cell_rank[i] = vec2<u32>(cell, atomicAdd(&cell_counts[cell], 1u));
}

// The first half of a build's history carry (bindings.wgsl; list_link carries them in): particle
// i's pair records and warm starts, copied to the scratch at the same indices, so that no two
// particles' copies meet and list_link can find them through previous_range, whatever records
// the build gives out. hash_count is the build's first per-particle kernel, so every copy is made
// before any record is rewritten.
fn copy_out_pair_histories(i: u32) {
    let range = previous_range[i];
    if range.x + range.y > arrayLength(&pair_state) {
        return;
    }
    for (var t = range.x; t < range.x + range.y; t++) {
        let state = pair_state[t];
        pair_scratch[t] = state;
        // Only ellipsoid pairs set STATE_WARM (sphere scenes bind a placeholder warm_state).
        if (state.tag & STATE_WARM) != 0u {
            warm_scratch[t] = warm_state[t];
        }
    }
}

// Scatter into the cell ranges that the scan produced.
@compute @workgroup_size(WORKGROUP_SIZE)
fn hash_scatter(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    if i >= params.n_particles || stop {
        return;
    }
    let cr = cell_rank[i];
    if cr.x != NO_CELL {
        sorted_ids[cell_start[cr.x] + cr.y] = i;
    }
}

// Ids ascending within each cell (insertion sort: cells hold a handful of particles), and the
// counts cleared for the next step's hash_count.
@compute @workgroup_size(WORKGROUP_SIZE)
fn cell_sort(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let c = linear_index(gid, nwg);
    if c >= params.grid_dims.w || stop {
        return;
    }
    let start = cell_start[c];
    let end = cell_start[c + 1u];
    for (var k = start + 1u; k < end; k++) {
        let id = sorted_ids[k];
        var m = k;
        loop {
            if m <= start || sorted_ids[m - 1u] <= id {
                break;
            }
            sorted_ids[m] = sorted_ids[m - 1u];
            m -= 1u;
        }
        sorted_ids[m] = id;
    }
    atomicStore(&cell_counts[c], 0u);
}
