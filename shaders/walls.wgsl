// Particle–wall contacts (docs/PHYSICS.md §3 "Walls", §5), one thread per particle. Mirrors the wall loop of
// cpu::CpuEngine::evaluate_contacts with contact::walls: a plane, the inside of a cylinder, the
// bottom plate (face contact plus up to two rim contacts). A particle has contact slots only for
// the walls it was near at the last build (record_range.zw, pair_search.wgsl; docs/ENGINES.md, "GPU
// wall slots"): Wall::slots of them for each, consecutive in wall order. A contact takes its
// tangential history from the previous step's contact of the same wall nearest to it within the
// bounding radius, as on the CPU, so history survives the face-to-rim handover, a change of the
// wall (set_wall) and a build that moves the slots. HAS_PLANE / HAS_CYLINDER / HAS_PLATE are
// override constants: the kinds a scene lacks compile away.

fn empty_wall_state() -> WallState {
    return WallState(packed3(vec3<f32>(0.0)), packed3(vec3<f32>(0.0)), packed3(vec3<f32>(0.0)), 0u, 0u);
}

fn empty_wall_force() -> WallForce {
    let zero = packed3(vec3<f32>(0.0));
    return WallForce(zero, 0.0, zero, zero, 0.0, zero, 0.0);
}

const_assert SLOTS_PER_WALL == 3u; // the wall loop's s0..s2
struct WallOutcome {
    state: WallState,
    touches: bool,
}

// Contact law of one wall contact, its force written to wall slot `slot`; returns the contact's
// new history for that slot and whether it touches (the gather's wall_mask bit). The wall's
// previous contacts are the `previous.y` slots of wall_prev from `previous.x`. `centre` is the
// particle centre relative to the grid origin.
fn finish_wall_contact(
    tally: ptr<function, SolveTally>,
    i: u32,
    p: Particle,
    body: Body,
    wall: Wall,
    slot: u32,
    previous_slots: vec2<u32>,
    geom: ContactGeom,
    warm: vec3<f32>,
    has_warm: bool,
    centre: vec3<f32>,
) -> WallOutcome {
    let point = geom.point_radius.xyz;
    // The contact point relative to the grid origin, for matching (f32 is ample: matches are
    // decided against the bounding radius).
    let wall_point = centre + point;
    var tangential = vec3<f32>(0.0);
    var force = empty_wall_force();
    if in_contact(geom) {
        let overlap = geom.normal_overlap.w;
        if overlap > MAX_OVERLAP_FRACTION * body.min_semi_axis {
            record_failure(step_info.step, i, CAUSE_OVERLAP);
        }
        var previous = vec3<f32>(0.0);
        var best = body.semi_axes.w;
        for (var t = previous_slots.x; t < previous_slots.x + previous_slots.y; t++) {
            let s = wall_prev[t];
            if (s.flags & STATE_VALID) != 0u && s.generation == p.generation {
                let d = length(vec3_of(s.point) - wall_point);
                if d < best {
                    best = d;
                    previous = vec3_of(s.tangential);
                }
            }
        }
        let dt = params.gravity_dt.w;
        let history_dt = select(dt, 0.0, step_info.initial != 0u);
        let f = contact_force(geom, wall.params, body_motion(i), point, wall_motion(), vec3<f32>(0.0), previous,
            history_dt, dt);
        tangential = f.history;
        force = WallForce(packed3(f.force_on_i), overlap, packed3(f.torque_on_i), packed3(point), 1.0,
            packed3(geom.normal_overlap.xyz), geom.point_radius.w);
        (*tally).contacts += 1u;
    }
    var state = empty_wall_state();
    if in_contact(geom) || has_warm {
        state = WallState(packed3(warm), packed3(tangential), packed3(wall_point), STATE_VALID | select(0u, STATE_WARM, has_warm),
            p.generation);
    }
    wall_force[slot] = force;
    return WallOutcome(state, in_contact(geom));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn wall_contacts(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    var tally: SolveTally;
    if i < params.n_particles && !stop {
        particle_wall_contacts(&tally, i);
    }
    flush_workgroup_tally(tally, true, lix);
}

// The wall contacts of particle i, into its tally.
fn particle_wall_contacts(tally: ptr<function, SolveTally>, i: u32) {
    let range = record_range[i];
    let first = range.z;
    let total = wall_slot_offset(range.w, MAX_WALLS);
    if total == 0u {
        // Near no wall at the build (most particles): nothing to test, no slot to clear, and
        // the record is not read, only its mask cleared (what the walls' loop would leave).
        particles[i].wall_mask = 0u;
        return;
    }
    let previous = previous_range[i];
    // A range past the pool would come only from an overflowing build, which stops the run.
    if first + total > arrayLength(&wall_force) {
        particles[i].wall_mask = 0u;
        return;
    }
    // Every slot starts empty; only the flags are written (gather.wgsl and the host read a
    // slot's force only where `contact` marks one, the history search only valid states).
    for (var s = 0u; s < total; s++) {
        wall_force[first + s].contact = 0.0;
    }
    let p = particles[i];
    if p.in_play == 0u {
        for (var s = 0u; s < total; s++) {
            wall_cur[first + s].flags = 0u;
        }
        particles[i].wall_mask = 0u;
        return;
    }
    var mask = 0u;
    let body = bodies[p.body];
    let rot = quat_to_mat3(p.orientation);
    let centre = qvec_value(qvec_difference(params.grid_origin.xyz, params.grid_origin_rem.xyz, p.anchor.xyz, p.offset.xyz));
    // Where wall w's slots start in this step's range and in the previous step's.
    var slot = 0u;
    var previous_slot = previous.z;
    for (var w = 0u; w < params.n_walls; w++) {
        let slots = wall_slot_count(range.w, w);
        let old = vec2<u32>(previous_slot, wall_slot_count(previous.w, w));
        previous_slot += old.y;
        if slots == 0u {
            // Not near it at the build, so out of its reach until the next build: the wall's
            // tests would find no contact and keep no history (pair_search.wgsl, near_walls).
            continue;
        }
        let wall = walls[w];
        let direction = wall.direction.xyz;
        let to_centre = qvec_difference(wall.anchor.xyz, wall.anchor_rem.xyz, p.anchor.xyz, p.offset.xyz);
        // The wall's contacts in slot order (at most SLOTS_PER_WALL), then the law for each at one
        // call site: the law is compiled once instead of once per wall feature, which keeps the
        // kernel small (a software adapter pays for a kernel's size in every invocation: 28% of
        // this kernel's time on the steady sphere scene). Three variables rather than an array:
        // dynamically indexed local arrays cost more than they save there.
        var g0: ContactGeom;
        var g1: ContactGeom;
        var g2: ContactGeom;
        var count = 0u;
        var warm = vec3<f32>(0.0);
        var has_warm = false;
        if HAS_PLANE && wall.kind == WALL_PLANE {
            let height = qvec_along(to_centre, direction, wall.aligned_axis);
            g0 = plane_geometry(body, rot, height, direction);
            count = 1u;
        }
        if HAS_CYLINDER && wall.kind == WALL_CYLINDER {
            let radial = qvec_perpendicular(to_centre, direction, wall.aligned_axis);
            let rho = precise_length(radial);
            if old.y > 0u {
                let state = wall_prev[old.x];
                if (state.flags & STATE_WARM) != 0u && state.generation == p.generation {
                    warm = vec3_of(state.warm);
                }
            }
            let wg = cylinder_geometry(body, rot, rho, radial_direction(radial, direction), direction,
                QScalar(wall.radius_quanta, wall.radius_rem), wall.radius, warm);
            // Only the cylinder is solved by Newton: planes and the plate face have closed forms and
            // the rim bracketed root finding, which stay out of the Newton statistics (as on the CPU).
            record_solve(tally, wg.geom);
            g0 = wg.geom;
            warm = wg.warm;
            has_warm = wg.has_warm;
            count = 1u;
        }
        if HAS_PLATE && wall.kind == WALL_PLATE {
            let height = qvec_along(to_centre, direction, wall.aligned_axis);
            let h = qscalar_value(height);
            if abs(h) < body.semi_axes.w {
                let radial = qvec_perpendicular(to_centre, direction, wall.aligned_axis);
                let orifice = QScalar(wall.radius_quanta, wall.radius_rem);
                let face = plate_face_geometry(body, rot, height, direction, radial, wall.aligned_axis, orifice);
                var rims: RimContacts;
                if wall.radius > 0.0 {
                    let rho = precise_length(radial);
                    let rho_hat = radial_direction(radial, direction);
                    let frame = RimFrame(direction, rho_hat, cross(direction, rho_hat), h,
                        qscalar_value(qscalar_sub(orifice, rho)), qscalar_value(rho), wall.radius);
                    rims = rim_contacts(body, rot, frame);
                }
                if in_contact(face) {
                    g0 = face;
                    g1 = rims.first;
                    g2 = rims.second;
                    count = 1u + rims.count;
                } else {
                    g0 = rims.first;
                    g1 = rims.second;
                    count = rims.count;
                }
            }
        }
        // The new histories wait in s0..s2, written after the loop; a slot without a contact this
        // step gets only its flags cleared. The kinds change only with a build (set_wall), so a
        // wall's contacts never outnumber its slots; the min keeps every write in the range.
        var s0: WallState;
        var s1: WallState;
        var s2: WallState;
        count = min(count, slots);
        for (var c = 0u; c < count; c++) {
            var g = g0;
            if c == 1u {
                g = g1;
            } else if c == 2u {
                g = g2;
            }
            let outcome = finish_wall_contact(tally, i, p, body, wall, first + slot + c, old, g, warm, has_warm,
                centre);
            if c == 0u {
                s0 = outcome.state;
            } else if c == 1u {
                s1 = outcome.state;
            } else {
                s2 = outcome.state;
            }
            if outcome.touches {
                mask |= 1u << (slot + c);
            }
        }
        let at = first + slot;
        if count > 0u {
            wall_cur[at] = s0;
        } else {
            wall_cur[at].flags = 0u;
        }
        if count > 1u {
            wall_cur[at + 1u] = s1;
        } else if slots > 1u {
            wall_cur[at + 1u].flags = 0u;
        }
        if count > 2u {
            wall_cur[at + 2u] = s2;
        } else if slots > 2u {
            wall_cur[at + 2u].flags = 0u;
        }
        slot += slots;
    }
    // The slots in contact, for the gather: it then reads no empty slot's force.
    particles[i].wall_mask = mask;
}
