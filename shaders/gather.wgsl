// Forces and torques per particle by gathering, then the second half kick (docs/PHYSICS.md §4;
// cpu::CpuEngine::step, cpu::gather). No float atomics: each particle starts from its own load
// (the pairs it owns, summed by pair_contacts in ascending partner id), adds exactly -force_on_i
// and torque_on_j of its partners below it, ascending, for the entries in contact only, then its
// wall slots in wall order: the CPU's order. Every sum has a fixed order, so runs repeat bit for
// bit, and the two sides of a contact get negated f32 values.

@compute @workgroup_size(WORKGROUP_SIZE)
fn gather_kick(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let p = linear_index(gid, nwg);
    if workgroup_halted(lix) {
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
    let own = own_load[p];
    var force = vec3_of(own.force);
    var torque = vec3_of(own.torque);
    let count = neighbour_count[p];
    let range = record_range[p];
    let first_owned = count - range.y;
    // The partners below p, the head of its list: each entry is the link to the partner's record
    // that the build stored in the list (pair_search.wgsl, list_link).
    for (var s = 0u; s < first_owned; s++) {
        let record = neighbours[p * NEIGHBOUR_CAPACITY + s];
        if record == NONE {
            continue;
        }
        let f = pair_force[record];
        if f.contact == 0.0 {
            continue;
        }
        force -= vec3_of(f.force_on_i);
        torque += vec3_of(f.torque_on_j);
    }
    // The wall slots in contact (walls.wgsl's mask), in slot order: wall order, then contact
    // order. A scene without walls never runs that kernel, and its masks stay 0 from the host.
    var mask = part.wall_mask;
    if mask != 0u {
        let first = range.z;
        while mask != 0u {
            let w = firstTrailingBit(mask);
            mask &= mask - 1u;
            let f = wall_force[first + w];
            force += vec3_of(f.force);
            torque += vec3_of(f.torque);
        }
    }
    part.force = vec4<f32>(force, 0.0);
    part.torque = vec4<f32>(torque, 0.0);
    if step_info.initial == 0u {
        let body = bodies[part.body];
        let half = 0.5 * params.gravity_dt.w;
        let velocity = part.velocity.xyz + half * (force * body.inertia_inv_mass.w + params.gravity_dt.xyz);
        let kicked = split_add(SplitVec(part.momentum.xyz, part.momentum_fine.xyz),
            half * quat_rotate_inverse(part.orientation, torque));
        let momentum = split_value(kicked);
        part.velocity = vec4<f32>(velocity, 0.0);
        part.momentum = vec4<f32>(kicked.coarse, 0.0);
        part.momentum_fine = vec4<f32>(kicked.fine, 0.0);
        if !(is_finite_vec3(part.offset.xyz) && is_finite_vec3(velocity) && is_finite_vec3(momentum)) {
            record_failure(step_info.step, p, CAUSE_NON_FINITE);
        }
    }
    particles[p] = part;
}
