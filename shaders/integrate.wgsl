// Motion (docs/PHYSICS.md §4), first half of the step. Mirrors cpu::CpuEngine::step and src/cpu/integrate.rs:
// half kick of velocity and body angular momentum with last step's forces, drift of the anchored
// position, free rotation by the Dullweber–Leimkuhler–McLachlan splitting, sink parking, the
// neighbour skin check. The contact law's velocities (mid-step and predicted to the end of the
// step) follow from the record it leaves (contact_force.wgsl, body_motion).

struct RotationState {
    orientation: vec4<f32>,
    momentum: SplitVec,
}

// Half angles up to this take the series: at |x| = 1/16 the first omitted terms (x^7/7! of the
// sine, x^6/6! of the cosine) are below 1e-10 relative, far under one f32 ulp (6e-8). A step
// turns a particle by about 1e-3, so the library sin and cos are the rare exception.
const SERIES_HALF_ANGLE: f32 = 0.0625;

// (sin x, cos x) of a sub-rotation's half angle: the Taylor series (mirrors
// cpu::integrate::half_angle_sin_cos, with the terms f32 needs) or, beyond its range, the
// library's, and either way put back on the unit circle. WGSL promises sin and cos only to
// 2^-11 (real GPUs: about 1e-6); off the circle, the pair would rescale whatever it rotates.
fn half_angle_sin_cos(x: f32) -> vec2<f32> {
    var sc: vec2<f32>;
    if abs(x) > SERIES_HALF_ANGLE {
        sc = vec2<f32>(sin(x), cos(x));
    } else {
        let x2 = x * x;
        sc = vec2<f32>(x + x * x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0)), 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0)));
    }
    sc += vec2<f32>(TEST_TRIG_ERROR);
    return sc * inverseSqrt(dot(sc, sc));
}

// mirrors cpu::integrate::rotate_about_body_axis: exact flow of pi_k^2/(2 I_k) for time h. The
// body turns by theta = h pi_k / I_k: the quaternion by the half-angle pair (s2, c2), the momentum
// back by sin theta = 2 s2 c2 and the versine 1 - cos theta = 2 s2^2, applied as the change
// (s m_b - v m_a, -(s m_a + v m_b)) added to the split momentum. In f32, cos theta itself would
// round near 1 to 6e-8, an error of the same sign at every sub-rotation of a steady spin; the
// small v carries it to full relative precision instead, and the split momentum keeps the sum
// to 2^-40 where one f32 would round every change to 6e-8 (docs/ENGINES.md, "GPU rotation").
fn rotate_about_body_axis(orientation: vec4<f32>, split: SplitVec, inertia: vec3<f32>, axis: u32, h: f32) -> RotationState {
    let momentum = split_value(split);
    let theta = h * momentum[axis] / inertia[axis];
    let half_angle = half_angle_sin_cos(0.5 * theta);
    let s2 = half_angle.x;
    let c2 = half_angle.y;
    let s = 2.0 * s2 * c2;
    let v = 2.0 * s2 * s2;
    var change = vec3<f32>(0.0);
    let a = (axis + 1u) % 3u;
    let b = (axis + 2u) % 3u;
    change[a] = s * momentum[b] - v * momentum[a];
    change[b] = -(s * momentum[a] + v * momentum[b]);
    var q_axis = vec3<f32>(0.0);
    q_axis[axis] = s2;
    return RotationState(quat_mul(orientation, vec4<f32>(q_axis, c2)), split_add(split, change));
}

// mirrors cpu::integrate::free_rotation: R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2), renormalised.
fn free_rotation(orientation: vec4<f32>, momentum: SplitVec, inertia: vec3<f32>, dt: f32) -> RotationState {
    var r = rotate_about_body_axis(orientation, momentum, inertia, 0u, 0.5 * dt);
    r = rotate_about_body_axis(r.orientation, r.momentum, inertia, 1u, 0.5 * dt);
    r = rotate_about_body_axis(r.orientation, r.momentum, inertia, 2u, dt);
    r = rotate_about_body_axis(r.orientation, r.momentum, inertia, 1u, 0.5 * dt);
    r = rotate_about_body_axis(r.orientation, r.momentum, inertia, 0u, 0.5 * dt);
    return RotationState(normalize(r.orientation), r.momentum);
}

// A finite anchored centre outside the grid's cells, [0, dims) in each coordinate (the twin of
// cpu::broadphase::GridBox::is_outside, which compares f64 positions with the box's corners;
// hash.wgsl's cell_coords would clamp it).
fn outside_grid(anchor: vec3<i32>, offset: vec3<f32>) -> bool {
    let rel = grid_relative(anchor, offset);
    let dims = vec3<f32>(params.grid_dims.xyz);
    return any(rel < vec3<f32>(0.0)) || any(rel >= dims);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn kick_drift(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lix: u32,
) {
    let stop = workgroup_halted(lix);
    let i = linear_index(gid, nwg);
    var moved_far = false;
    if i < params.n_particles && !stop {
        moved_far = particle_kick_drift(i);
    }
    // Skin check (list_rebuild.wgsl): a particle past the trigger since the last build makes
    // this step rebuild the lists. The workgroup gathers its movers' votes in workgroup memory
    // and one thread sets the device flag, rather than every mover storing to that one word.
    if moved_far {
        atomicOr(&workgroup_rebuild_vote, 1u);
    }
    workgroupBarrier();
    if lix == 0u && atomicLoad(&workgroup_rebuild_vote) != 0u {
        atomicStore(&status.rebuild, 1u);
    }
}

var<workgroup> workgroup_rebuild_vote: atomic<u32>;

// Whether particle i has gone past the skin trigger since the last build. A sphere's criterion is
// its centre's travel. A body that is not a sphere adds its departure from a sphere, a_max - a_min,
// times the angle it has turned, theta = 2 asin |vec(q q_build^-1)| (asin bounded above,
// ellipsoid.wgsl; a turn past 60 degrees rebuilds at once), since the build leaves out pairs by
// their orientation (docs/ENGINES.md "Orientation margin"). The f32 rounding of theta, about 1e-7
// rad, is far inside the trigger's 0.1% of the half skin.
fn beyond_skin_trigger(i: u32, p: Particle, body: Body, moved: vec3<f32>) -> bool {
    if body.is_sphere != 0u {
        return dot(moved, moved) > SKIN_TRIGGER * SKIN_TRIGGER;
    }
    let b = build_orientation[i];
    let y = length(quat_mul(p.orientation, vec4<f32>(-b.xyz, b.w)).xyz);
    if !(y < 0.5) {
        return true;
    }
    let turned = 2.0 * asin_upper_bound(y);
    return length(moved) + departure(body.semi_axes.xyz) * turned > SKIN_TRIGGER;
}

// One particle's first half step; whether it moved past the skin trigger since the last build.
fn particle_kick_drift(i: u32) -> bool {
    var moved_far = false;
    // The record ranges carry over; a build this step replaces them (pair_search.wgsl).
    previous_range[i] = record_range[i];
    var p = particles[i];
    let body = bodies[p.body];
    let dt = params.gravity_dt.w;
    let half = 0.5 * dt;
    let gravity = params.gravity_dt.xyz;
    let inverse_mass = body.inertia_inv_mass.w;
    let inertia = body.inertia_inv_mass.xyz;
    if p.in_play != 0u && step_info.initial == 0u {
        let velocity = p.velocity.xyz + half * (p.force.xyz * inverse_mass + gravity);
        let drifted = QVec(p.anchor.xyz, p.offset.xyz + dt * velocity);
        if is_finite_vec3(drifted.rem) {
            let anchored = qvec_normalize(drifted);
            p.anchor = vec4<i32>(anchored.quanta, 0);
            p.offset = vec4<f32>(anchored.rem, 0.0);
        } else {
            // Left for gather_kick to report; converting a NaN to i32 would be undefined.
            p.offset = vec4<f32>(drifted.rem, 0.0);
        }
        p.velocity = vec4<f32>(velocity, 0.0);
        let kicked = split_add(SplitVec(p.momentum.xyz, p.momentum_fine.xyz),
            half * quat_rotate_inverse(p.orientation, p.torque.xyz));
        let turned = free_rotation(p.orientation, kicked, inertia, dt);
        p.orientation = turned.orientation;
        p.momentum = vec4<f32>(turned.momentum.coarse, 0.0);
        p.momentum_fine = vec4<f32>(turned.momentum.fine, 0.0);
        // Sink: a centre below the sink plane has discharged (exact anchored comparison). A
        // finite centre outside the grid has escaped (cpu::broadphase::GridSpec::is_outside):
        // parked the same way, so that no boundary cell of the hash collects particles. A
        // non-finite one stays for gather_kick to report as an instability.
        let below = qscalar_value(QScalar(p.anchor.z - params.sink_quanta, p.offset.z - params.sink_rem));
        var leaves = NONE;
        if params.has_sink != 0u && below < 0.0 {
            leaves = EVENT_DISCHARGED;
        } else if is_finite_vec3(p.offset.xyz) && outside_grid(p.anchor.xyz, p.offset.xyz) {
            leaves = EVENT_ESCAPED;
        }
        if leaves != NONE {
            p.in_play = 0u;
            p.force = vec4<f32>(0.0);
            p.torque = vec4<f32>(0.0);
            let index = atomicAdd(&discharge.count, 1u);
            if index < params.events_capacity {
                let step_lo = chunk.base_step_lo + step_info.step + 1u;
                let step_hi = chunk.base_step_hi + select(0u, 1u, step_lo < chunk.base_step_lo);
                discharge.events[index] = DischargeEvent(i, step_lo, step_hi, leaves);
            }
        }
        let moved = qvec_value(qvec_difference(build_anchor[i].xyz, vec3<f32>(0.0), p.anchor.xyz, p.offset.xyz));
        moved_far = !REBUILD_EVERY_STEP && p.in_play != 0u && beyond_skin_trigger(i, p, body, moved);
        particles[i] = p;
    }
    return moved_far;
}
