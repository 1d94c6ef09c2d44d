// Forces and torques per particle by gathering, then the second half kick (docs/PHYSICS.md §4;
// cpu::CpuEngine::step). No float atomics: each particle sums its own list in list order (partner
// ids ascending), taking +force_on_i from the slots it owns and exactly -force_on_i (and
// torque_on_j) from its partners' slots, for the entries in contact only, then its wall slots in
// wall order. Every sum has a fixed order, so runs repeat bit for bit, and the two sides of a
// contact get negated f32 values.

// The record of the pair (j, p), j < p, owned by j: p's place in j's list (sorted by id,
// pair_search.wgsl) by bisection, counted from j's first owned entry; NONE when absent (j left
// play since the build and emptied its list, contact_pairs.wgsl).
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

@compute @workgroup_size(WORKGROUP_SIZE)
fn gather_kick(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_index(gid, nwg);
    if halted() {
        return;
    }
    if p == 0u {
        // The next step counts its contacts from zero (this step's counters are complete).
        atomicStore(&status.pair_contacts[(step_info.step + 1u) & 1u], 0u);
        atomicStore(&status.wall_contacts[(step_info.step + 1u) & 1u], 0u);
    }
    if p >= params.n_particles {
        return;
    }
    var part = particles[p];
    if part.in_play == 0u {
        particles[p].force = vec4<f32>(0.0);
        particles[p].torque = vec4<f32>(0.0);
        return;
    }
    var force = vec3<f32>(0.0);
    var torque = vec3<f32>(0.0);
    let count = neighbour_count[p];
    // p's records follow its owned partners, the tail of its list (contact_pairs.wgsl).
    let own = record_range[p];
    let first_owned = count - own.y;
    for (var s = 0u; s < count; s++) {
        let j = neighbours[p * NEIGHBOUR_CAPACITY + s];
        if j > p {
            let f = pair_force[own.x + s - first_owned];
            if f.torque_on_i.w != 0.0 {
                force += f.force_on_i.xyz;
                torque += f.torque_on_i.xyz;
            }
        } else {
            let t = record_of(j, p);
            if t != NONE {
                let f = pair_force[t];
                if f.torque_on_i.w != 0.0 {
                    force -= f.force_on_i.xyz;
                    torque += f.torque_on_j.xyz;
                }
            }
        }
    }
    for (var w = 0u; w < WALL_SLOTS; w++) {
        let at = p * WALL_SLOTS + w;
        if wall_force[at].lever.w != 0.0 {
            let f = wall_force[at];
            force += f.force.xyz;
            torque += f.torque.xyz;
        }
    }
    part.force = vec4<f32>(force, 0.0);
    part.torque = vec4<f32>(torque, 0.0);
    if step_info.initial == 0u {
        let body = bodies[p];
        let half = 0.5 * params.gravity_dt.w;
        let velocity = part.velocity.xyz + half * (force * body.inertia_inv_mass.w + params.gravity_dt.xyz);
        let momentum = part.momentum.xyz + half * quat_rotate_inverse(part.orientation, torque);
        part.velocity = vec4<f32>(velocity, 0.0);
        part.momentum = vec4<f32>(momentum, 0.0);
        if !(is_finite_vec3(part.offset.xyz) && is_finite_vec3(velocity) && is_finite_vec3(momentum)) {
            record_failure(step_info.step, p, CAUSE_NON_FINITE);
        }
    }
    particles[p] = part;
}
