// Particle pairs: narrow phase and contact law for every owned list entry (i < j). Mirrors the
// pair loop of cpu::CpuEngine::evaluate_contacts: the history of the pair (tangential
// displacement, both deepest points as warm starts) is in its record, updated in place; a build
// carried it there by partner id (pair_search.wgsl, list_link), and it counts only while both
// generations match; the pair's force is computed once and stored in the owner's record,
// so j later receives exactly -force_on_i (gather.wgsl). Records exist for owned entries only,
// in a range per particle (record_range) that the build allocated (pair_search.wgsl, list_alloc).
//
// The lists hold every partner within the skin (pair_search.wgsl); an entry whose bounding
// spheres do not overlap now, or whose partner has left play since the build, is treated exactly
// as an entry that a fresh search would not have found: no force, no history.
//
// One thread per particle walks its list: a thread per list slot would pay the (large, on
// software adapters dominant) entry cost of this kernel for every empty slot.

// The force record of a pair apart: all zero (`contact` 0, so gather_kick skips it).
fn apart() -> PairForce {
    let zero = packed3(vec3<f32>(0.0));
    return PairForce(zero, 0.0, zero, 0.0);
}

// What an owned pair adds to its owner's own load: its force and torque on i, when in contact.
struct OwnShare {
    force: vec3<f32>,
    torque: vec3<f32>,
    contact: bool,
}

fn no_share() -> OwnShare {
    return OwnShare(vec3<f32>(0.0), vec3<f32>(0.0), false);
}

// The contact of particle i with its partner j > i, whose record is `slot`: its force on i, when
// the pair touches.
fn owned_pair_contact(tally: ptr<function, SolveTally>, i: u32, slot: u32, j: u32, pi: Particle, body_i: Body,
    rot_i: mat3x3<f32>) -> OwnShare {
    let pj = particles[j];
    let body_j = bodies[pj.body];
    // History from the previous step, matched by partner id and both generations.
    var old = PairState(j, 0u, packed3(vec3<f32>(0.0)));
    let separation = qvec_difference(pi.anchor.xyz, pi.offset.xyz, pj.anchor.xyz, pj.offset.xyz);
    // The candidate test of a fresh search (the skin's pair_search test without the skin).
    let d = qvec_value(separation);
    let reach = body_i.semi_axes.w + body_j.semi_axes.w;
    if pj.in_play == 0u || !(dot(d, d) < reach * reach) {
        mark_apart(slot);
        return no_share();
    }
    let s = pair_state[slot];
    if (s.tag & STATE_VALID) != 0u && s.partner == j && tag_generations_match(s.tag, pi.generation, pj.generation) {
        old = s;
    }
    var warm_i = vec3<f32>(0.0);
    var warm_j = vec3<f32>(0.0);
    if PAIR_WARM_STARTS && (old.tag & STATE_WARM) != 0u {
        let warm = warm_state[slot];
        warm_i = vec3_of(warm.warm_i);
        warm_j = vec3_of(warm.warm_j);
    }

    let pair = pair_geometry(body_i, rot_i, body_j, quat_to_mat3(pj.orientation), separation, warm_i, warm_j,
        (old.tag & STATE_WARM) != 0u);
    let geom = pair.geom;
    record_solve(tally, geom);

    var tangential = vec3<f32>(0.0);
    var share = no_share();
    if in_contact(geom) {
        let overlap = geom.normal_overlap.w;
        if overlap > MAX_OVERLAP_FRACTION * min(body_i.min_semi_axis, body_j.min_semi_axis) {
            record_failure(step_info.step, i, CAUSE_OVERLAP);
        }
        let dt = params.gravity_dt.w;
        let history_dt = select(dt, 0.0, step_info.initial != 0u);
        let point = geom.point_radius.xyz;
        let f = contact_force(geom, params.particle_params, body_motion(i), point, body_motion(j),
            point - qvec_value(separation), vec3_of(old.tangential), history_dt, dt);
        tangential = f.history;
        pair_force[slot] = PairForce(packed3(f.force_on_i), overlap, packed3(f.torque_on_j), 1.0);
        share = OwnShare(f.force_on_i, f.torque_on_i, true);
        if PAIR_CONTACT_RECORDS {
            pair_contact[slot] = PairContact(packed3(point), packed3(geom.normal_overlap.xyz), geom.point_radius.w);
        }
        (*tally).contacts += 1u;
    } else {
        mark_force_apart(slot);
    }
    if in_contact(geom) || pair.has_warm {
        pair_state[slot] = PairState(j, pair_tag(STATE_VALID | select(0u, STATE_WARM, pair.has_warm), pi.generation, pj.generation),
            packed3(tangential));
        if PAIR_WARM_STARTS && pair.has_warm {
            warm_state[slot] = PairWarm(packed3(pair.warm_i), packed3(pair.warm_j));
        }
    } else {
        clear_history(slot);
    }
    return share;
}

// A record whose pair is apart this step: no force, no history. Most apart pairs were apart the
// step before, so each part is written only where it is not already so (a record's partner is
// always its pair's: the build's carry wrote it, and nothing else does). Whatever else a record
// marked apart holds (an earlier step's zeros, or a build's scratch: bindings.wgsl) is read by
// no one: every load whose `contact` is not 0 is rewritten here, so the gather (which skips 0)
// and the host (which reads 1) see only this step's loads, and a history counts only where its
// flags say valid.
fn mark_apart(slot: u32) {
    mark_force_apart(slot);
    clear_history(slot);
}

fn mark_force_apart(slot: u32) {
    if pair_force[slot].contact != 0.0 {
        pair_force[slot] = apart();
    }
}

fn clear_history(slot: u32) {
    if pair_state[slot].tag != 0u {
        pair_state[slot].tag = 0u;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn pair_contacts(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    var tally: SolveTally;
    if i < params.n_particles && !stop {
        particle_pair_contacts(&tally, i);
    }
    flush_workgroup_tally(tally, false, lix);
}

// The owned pairs of particle i, into its tally.
fn particle_pair_contacts(tally: ptr<function, SolveTally>, i: u32) {
    let base = i * NEIGHBOUR_CAPACITY;
    let range = record_range[i];
    if particles[i].in_play == 0u {
        // Left play since the build (the sink, Engine::remove): an empty list and no records, as
        // a fresh search gives it, so that its histories end; its records say "apart", so that
        // partners linked to them (gather.wgsl) add nothing until the next build. Its own load
        // is left as it is: gather_kick reads none for a particle out of play.
        for (var t = 0u; t < range.y && range.x + t < arrayLength(&pair_force); t++) {
            pair_force[range.x + t] = apart();
        }
        neighbour_count[i] = 0u;
        record_range[i].y = 0u;
        return;
    }
    // A range past the records would come only from an overflowing build, which stops the run.
    if range.y == 0u || range.x + range.y > arrayLength(&pair_state) {
        own_load[i] = OwnLoad(packed3(vec3<f32>(0.0)), packed3(vec3<f32>(0.0)));
        return;
    }
    // The owned partners are the tail of the sorted list; their records follow in that order.
    let first_owned = neighbour_count[i] - range.y;
    let pi = particles[i];
    let body_i = bodies[pi.body];
    let rot_i = quat_to_mat3(pi.orientation);
    // The owner's own sum, in record order (partner ids ascending), of the pairs in contact only.
    var force = vec3<f32>(0.0);
    var torque = vec3<f32>(0.0);
    for (var t = 0u; t < range.y; t++) {
        let j = neighbours[base + first_owned + t];
        let share = owned_pair_contact(tally, i, range.x + t, j, pi, body_i, rot_i);
        if share.contact {
            force += share.force;
            torque += share.torque;
        }
    }
    own_load[i] = OwnLoad(packed3(force), packed3(torque));
}
