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

// The walls whose contact tests particle p (bounding radius `reach`) can pass before the next
// build, as wall_slot_count fields: Wall::slots for each, 0 for the others. The tests are those
// of walls.wgsl (a plane's height, a plate's |height|, a cylinder's gap below the reach) with
// the reach widened by the skin, which no particle crosses between builds (it moves less than
// half of it), and by 1e-3 of the reach against the f32 rounding of these distances, computed
// here by the same functions. The CPU's twin is cpu::neighbours::near_wall.
fn near_walls(p: Particle, reach: f32) -> u32 {
    let limit = reach + SKIN + 1e-3 * reach;
    var packed = 0u;
    for (var w = 0u; w < params.n_walls; w++) {
        let wall = walls[w];
        let to_centre = qvec_difference(wall.anchor.xyz, wall.anchor_rem.xyz, p.anchor.xyz, p.offset.xyz);
        var distance: f32;
        if wall.kind == WALL_CYLINDER {
            let rho = precise_length(qvec_perpendicular(to_centre, wall.direction.xyz, wall.aligned_axis));
            distance = qscalar_value(qscalar_sub(QScalar(wall.radius_quanta, wall.radius_rem), rho));
        } else {
            distance = qscalar_value(qvec_along(to_centre, wall.direction.xyz, wall.aligned_axis));
            if wall.kind == WALL_PLATE {
                distance = abs(distance);
            }
        }
        if distance < limit {
            packed |= wall.slots << (2u * w);
        }
    }
    return packed;
}

// Relative slack of the margin against the f32 rounding of the gap, here and in the step's test
// (geometry_ellipsoid.wgsl, separated_along_center_line: 8 eps of the distance), each a few
// eps of the lengths involved (docs/ENGINES.md "Orientation margin").
const MARGIN_SLACK: f32 = 64.0 * F32_EPSILON;

// An orientation this far from unit length keeps its pairs (the bound assumes rotations).
const UNIT_ORIENTATION: f32 = 1e-5;

// Mirrors cpu::neighbours::separated_beyond_margin: a pair with an ellipsoid that stays separated
// along its centre line until the next build, whatever the two bodies do within the skin
// trigger (integrate.wgsl counts rotation towards it), and that carries no history, is left out
// of both lists: every step would find it separated (no force, warm start kept, and it has
// none), so leaving it out changes no result. Computed for (lo, hi) = (min, max) of the ids, so
// that i's and j's lists agree bit for bit.
fn separated_beyond_margin(i: u32, pi: Particle, j: u32, pj: Particle) -> bool {
    let body_i = bodies[pi.body];
    let body_j = bodies[pj.body];
    if body_i.is_sphere != 0u && body_j.is_sphere != 0u {
        return false;
    }
    if i < j {
        return ordered_pair_separated_beyond_margin(i, pi, body_i, j, pj, body_j);
    }
    return ordered_pair_separated_beyond_margin(j, pj, body_j, i, pi, body_i);
}

// separated_beyond_margin for lo < hi. The gap is |s| - h_lo(u) - h_hi(u) with the support extents
// h = |diag(a) R^T u| of the step's test; the margin skin + (e_lo + e_hi) phi bounds what the
// bodies' travel, rotation and the centre line's turning phi <= asin(skin/|s|) can take off it
// (docs/ENGINES.md), with asin bounded above (ellipsoid.wgsl, asin_upper_bound).
fn ordered_pair_separated_beyond_margin(lo: u32, p_lo: Particle, body_lo: Body, hi: u32, p_hi: Particle,
    body_hi: Body) -> bool {
    if abs(dot(p_lo.orientation, p_lo.orientation) - 1.0) > UNIT_ORIENTATION
        || abs(dot(p_hi.orientation, p_hi.orientation) - 1.0) > UNIT_ORIENTATION {
        return false;
    }
    let s = qvec_value(qvec_difference(p_lo.anchor.xyz, p_lo.offset.xyz, p_hi.anchor.xyz, p_hi.offset.xyz));
    let distance = length(s);
    let x = SKIN / distance;
    if !(x < 0.5) {
        return false;
    }
    let u = s / distance;
    let extent_lo = length(body_lo.semi_axes.xyz * (transpose(quat_to_mat3(p_lo.orientation)) * u));
    let extent_hi = length(body_hi.semi_axes.xyz * (transpose(quat_to_mat3(p_hi.orientation)) * u));
    let gap = distance - extent_lo - extent_hi;
    let turning = asin_upper_bound(x);
    let margin = SKIN + (departure(body_lo.semi_axes.xyz) + departure(body_hi.semi_axes.xyz)) * turning
        + MARGIN_SLACK * (distance + extent_lo + extent_hi);
    if !(gap > margin) {
        return false;
    }
    return !carries_history(lo, hi);
}

// Whether the pair (lo, hi) left anything in lo's records at the step before this build (the
// scratch copy hash_count made, sorted by partner): a history or a warm start. An unreadable range
// counts as yes, which only keeps the pair.
fn carries_history(lo: u32, hi: u32) -> bool {
    let range = previous_range[lo];
    let end = range.x + range.y;
    if end > arrayLength(&pair_scratch) {
        return true;
    }
    var first = range.x;
    var last = end;
    while first < last {
        let middle = (first + last) / 2u;
        if pair_scratch[middle].partner < hi {
            first = middle + 1u;
        } else {
            last = middle;
        }
    }
    return first < end && pair_scratch[first].partner == hi
        && (pair_scratch[first].tag & (STATE_VALID | STATE_WARM)) != 0u;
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
        record_range[i] = vec4<u32>(0u);
        build_anchor[i] = vec4<i32>(0);
        return;
    }
    let dims = params.grid_dims.xyz;
    let c = vec3<i32>(vec3<u32>(cell % dims.x, (cell / dims.x) % dims.y, cell / (dims.x * dims.y)));
    let pi = particles[i];
    let reach_i = bodies[pi.body].semi_axes.w;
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
                    let reach = reach_i + bodies[pj.body].semi_axes.w + SKIN;
                    if dot(d, d) < reach * reach && !separated_beyond_margin(i, pi, j, pj) {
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
    // The owned partners (j > i) are the tail of the sorted list; list_alloc places their records
    // and the wall slots.
    record_range[i] = vec4<u32>(0u, owned, 0u, near_walls(pi, reach_i));
    build_anchor[i] = vec4<i32>(pi.anchor.xyz, 1);
    if bodies[pi.body].is_sphere == 0u {
        build_orientation[i] = pi.orientation;
    }
    if count > NEIGHBOUR_CAPACITY {
        atomicMax(&status.overflow_needed, count);
        let first = atomicMin(&status.overflow_step, step_info.step);
        if first >= step_info.step {
            atomicMin(&status.overflow_particle, i);
        }
    }
}

var<workgroup> records_base: u32;

// Record ranges and wall slots after a build: the owned counts of SCAN_WORKGROUP_SIZE consecutive
// particles are prefix-summed in the workgroup (scan.wgsl) and placed with one atomic allocation
// per workgroup, so that the records take the pairs' number, not the lists' capacity; the wall
// slots (near_walls) likewise. Workgroups allocate in whatever order they run, so ranges may
// differ between runs; nothing depends on where a range lies (histories are found by partner or
// by wall and contact point, sums run in list and wall order). The pools are sized for the mean,
// not for every list full (gpu::default_pair_records, gpu::wall_pool::default_wall_slots): a
// build that outgrows one is an overflow like a full list, which halts the kernels after this
// step and stops the run with what it needed; contact_pairs.wgsl and walls.wgsl skip every range
// past its pool.
@compute @workgroup_size(SCAN_WORKGROUP_SIZE)
fn list_alloc(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * SCAN_WORKGROUP_SIZE + lid.x;
    var owned = 0u;
    var slots = 0u;
    if i < params.n_particles {
        let range = record_range[i];
        owned = range.y;
        slots = wall_slot_offset(range.w, MAX_WALLS);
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
    let first_record = records_base + scan_shared[lid.x] - owned;
    // Every thread has read its records' sum before the scan of the wall slots reuses the array.
    workgroupBarrier();
    scan_shared[lid.x] = slots;
    workgroupBarrier();
    workgroup_inclusive_scan(lid.x);
    if lid.x == SCAN_WORKGROUP_SIZE - 1u {
        let first = atomicAdd(&status.wall_slots_used, scan_shared[lid.x]);
        records_base = first;
        let end = first + scan_shared[lid.x];
        atomicMax(&status.wall_slots_peak, end);
        if end > arrayLength(&wall_force) {
            atomicMax(&status.wall_slots_needed, end);
            atomicMin(&status.overflow_step, step_info.step);
        }
    }
    workgroupBarrier();
    if i < params.n_particles {
        record_range[i].x = first_record;
        record_range[i].z = records_base + scan_shared[lid.x] - slots;
    }
}

// The record of the pair (j, p), j < p, owned by j: p's place in j's owned entries (the tail of
// its sorted list, which list_link leaves as ids) by bisection, counted from the first of them;
// NONE when absent.
fn record_of(j: u32, p: u32) -> u32 {
    let count = neighbour_count[j];
    let range = record_range[j];
    var lo = count - range.y;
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
        return range.x + lo - (count - range.y);
    }
    return NONE;
}

// Each list entry's pair record, after the ranges are placed (list_alloc). An owned entry's is
// its place in i's own range, which gather_kick computes; a partner's (the head of the list, ids
// below i) is found in the owner's list and stored in place of the partner's id, which nothing
// reads after the build: gather_kick sums the list in order, and the pair kernels and the next
// build read only the owned tail, which stays ids (record_of reads only that). gather_kick then
// reads each pair's force with no search, and the list's links need no array of their own.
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
    for (var s = 0u; s < first_owned; s++) {
        neighbours[base + s] = record_of(neighbours[base + s], i);
    }
    carry_pair_histories(i, base + first_owned, range.xy);
}

// The second half of a build's history carry (hash.wgsl, copy_out_pair_histories): each owned
// record of i (`range`, its partners from `owned` in the list) takes the history that the pair
// had in i's previous range of the scratch, found by partner (both are sorted by partner), or
// none. Whether it still counts (both generations) is pair_contacts' test, as between builds.
fn carry_pair_histories(i: u32, owned: u32, range: vec2<u32>) {
    let previous = previous_range[i];
    if range.x + range.y > arrayLength(&pair_state) {
        return;
    }
    var at = previous.x;
    var end = previous.x + previous.y;
    if end > arrayLength(&pair_scratch) {
        // A previous range past the pool (only after an overflowing build): no history to
        // carry, but every new record still gets its partner.
        end = at;
    }
    for (var t = 0u; t < range.y; t++) {
        let j = neighbours[owned + t];
        while at < end && pair_scratch[at].partner < j {
            at++;
        }
        let slot = range.x + t;
        if at < end && pair_scratch[at].partner == j {
            let s = pair_scratch[at];
            pair_state[slot] = s;
            // Only ellipsoid pairs set STATE_WARM (hash.wgsl, copy_out_pair_histories).
            if (s.tag & STATE_WARM) != 0u {
                warm_state[slot] = warm_scratch[at];
            }
        } else {
            pair_state[slot] = PairState(j, 0u, packed3(vec3<f32>(0.0)));
        }
    }
}
