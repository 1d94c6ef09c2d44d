// Pair search (docs/PHYSICS.md §2 broad phase), run only when list_rebuild.wgsl decides a build.
// Mirrors cpu::broadphase::CellList::for_each_neighbour_of with the skin: every active j != i
// whose bounding sphere comes within SKIN of that of i, into i's list of fixed capacity
// NEIGHBOUR_CAPACITY, sorted by partner id. Id order makes the lists, and every sum over them,
// independent of cells and storage order, so a list kept for many steps and one rebuilt every
// step give the same bits (docs/ENGINES.md, "GPU neighbour skin"). Lists hold partners on both
// sides: the lower id owns the pair's state and force (contact_pairs.wgsl), the higher id finds
// them in gather.wgsl. A list that would exceed its capacity is reported in the status buffer
// (the run then stops with an error naming the capacity); no candidate is ever dropped silently.

// Insertion sort of i's list by partner id (a few dozen entries, once per build).
fn sort_list(base: u32, count: u32) {
    for (var k = 1u; k < count; k++) {
        let id = neighbours[base + k];
        var m = k;
        loop {
            if m == 0u || neighbours[base + m - 1u] <= id {
                break;
            }
            neighbours[base + m] = neighbours[base + m - 1u];
            m -= 1u;
        }
        neighbours[base + m] = id;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn pair_search(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    if i >= params.n_particles || stop {
        return;
    }
    let cell = cell_rank[i].x;
    if cell == NO_CELL {
        neighbour_count[i] = 0u;
        record_range[i] = vec2<u32>(0u);
        build_anchor[i] = vec4<i32>(0);
        return;
    }
    let dims = params.grid_dims.xyz;
    let c = vec3<i32>(vec3<u32>(cell % dims.x, (cell / dims.x) % dims.y, cell / (dims.x * dims.y)));
    let pi = particles[i];
    let reach_i = bodies[i].semi_axes.w;
    var count = 0u;
    var owned = 0u;  // kept partners with a higher id
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let n = c + vec3<i32>(dx, dy, dz);
                if any(n < vec3<i32>(0)) || any(n >= vec3<i32>(dims)) {
                    continue;
                }
                let other = u32(n.x) + dims.x * (u32(n.y) + dims.y * u32(n.z));
                let end = cell_start[other + 1u];
                for (var k = cell_start[other]; k < end; k++) {
                    let j = sorted_ids[k];
                    if j == i {
                        continue;
                    }
                    let pj = particles[j];
                    // Symmetric in i and j bit for bit (negation is exact), so j's list holds i.
                    let d = qvec_value(qvec_difference(pi.anchor.xyz, pi.offset.xyz, pj.anchor.xyz, pj.offset.xyz));
                    let reach = reach_i + bodies[j].semi_axes.w + SKIN;
                    if dot(d, d) < reach * reach {
                        if count < NEIGHBOUR_CAPACITY {
                            neighbours[i * NEIGHBOUR_CAPACITY + count] = j;
                            owned += select(0u, 1u, j > i);
                        }
                        count += 1u;
                    }
                }
            }
        }
    }
    let kept = min(count, NEIGHBOUR_CAPACITY);
    neighbour_count[i] = kept;
    sort_list(i * NEIGHBOUR_CAPACITY, kept);
    // The owned partners (j > i) are the tail of the sorted list; list_alloc places their records.
    record_range[i] = vec2<u32>(0u, owned);
    build_anchor[i] = vec4<i32>(pi.anchor.xyz, 1);
    if count > NEIGHBOUR_CAPACITY {
        atomicMax(&status.overflow_needed, count);
        let first = atomicMin(&status.overflow_step, step_info.step);
        if first >= step_info.step {
            atomicMin(&status.overflow_particle, i);
        }
    }
}

var<workgroup> records_base: u32;

// Record ranges after a build: the owned counts of SCAN_WORKGROUP_SIZE consecutive particles are
// prefix-summed in the workgroup (scan.wgsl) and placed with one atomic allocation per workgroup,
// so that the records take the pairs' number, not the lists' capacity. Workgroups allocate in
// whatever order they run, so ranges may differ between runs; nothing depends on where a range
// lies (histories are found by partner, sums run in list order). The pool is sized for a dense
// packing's mean, not for every list full (gpu::default_pair_records): a build that outgrows it
// is an overflow like a full list, which halts the kernels after this step and stops the run with
// the records it needed; contact_pairs.wgsl skips every range past the pool.
@compute @workgroup_size(SCAN_WORKGROUP_SIZE)
fn list_alloc(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * SCAN_WORKGROUP_SIZE + lid.x;
    var owned = 0u;
    if i < params.n_particles {
        owned = record_range[i].y;
    }
    scan_shared[lid.x] = owned;
    workgroupBarrier();
    workgroup_inclusive_scan(lid.x);
    if lid.x == SCAN_WORKGROUP_SIZE - 1u {
        let first = atomicAdd(&status.records_used, scan_shared[lid.x]);
        records_base = first;
        let end = first + scan_shared[lid.x];
        atomicMax(&status.records_peak, end);
        if end > arrayLength(&pair_force) {
            atomicMax(&status.records_needed, end);
            atomicMin(&status.overflow_step, step_info.step);
        }
    }
    workgroupBarrier();
    if i < params.n_particles {
        record_range[i].x = records_base + scan_shared[lid.x] - owned;
    }
}

// The record of the pair (j, p), j < p, owned by j: p's place in j's sorted list by bisection,
// counted from j's first owned entry; NONE when absent.
fn record_of(j: u32, p: u32) -> u32 {
    let count = neighbour_count[j];
    var lo = 0u;
    var hi = count;
    let base = j * NEIGHBOUR_CAPACITY;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if neighbours[base + mid] < p {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    if lo < count && neighbours[base + lo] == p {
        let range = record_range[j];
        return range.x + lo - (count - range.y);
    }
    return NONE;
}

// Each list entry's pair record, after the ranges are placed (list_alloc): an owned entry's from
// i's own range, a partner's from its place in the owner's list. gather_kick then reads each
// pair's force with no search.
@compute @workgroup_size(WORKGROUP_SIZE)
fn list_link(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    if i >= params.n_particles || stop {
        return;
    }
    let count = neighbour_count[i];
    let range = record_range[i];
    let first_owned = count - range.y;
    let base = i * NEIGHBOUR_CAPACITY;
    for (var s = 0u; s < count; s++) {
        let j = neighbours[base + s];
        if j > i {
            pair_record[base + s] = range.x + s - first_owned;
        } else {
            pair_record[base + s] = record_of(j, i);
        }
    }
}
