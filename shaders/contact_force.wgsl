// The contact law of docs/PHYSICS.md §3 (the paper's Table 1, signs fixed). Mirrors src/contact/law.rs
// function for function: stateless expressions over a parameter struct, in f32. Everything is
// relative to the centre of i; `lever_i`, `lever_j` are the contact point relative to each centre.

// mirrors contact::law::BodyMotion (walls: zero inverse mass and inertia, zero velocity). Two
// velocity sets, as on the CPU (see the doc comment there: explicit damping is only conditionally
// stable): the normal damping sees the velocity predicted to the end of the step, the tangential
// displacement increment, the tangential damping and the rolling friction the mid-step velocity.
struct BodyMotion {
    velocity: vec3<f32>,              // predicted to the end of the step (normal damping)
    angular_velocity: vec3<f32>,
    mid_velocity: vec3<f32>,          // after the first half kick (tangential terms, rolling)
    mid_angular_velocity: vec3<f32>,
    inverse_mass: f32,
    orientation: vec4<f32>,
    inverse_inertia: vec3<f32>,  // principal 1/I (body frame); the world tensor is R diag R^T
}

fn wall_motion() -> BodyMotion {
    return BodyMotion(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0), 0.0,
        vec4<f32>(0.0, 0.0, 0.0, 1.0), vec3<f32>(0.0));
}

// mirrors contact::law::hertz_contact_radius (Hertz 1882): a = sqrt(R* delta), shared by the
// elastic force and the damping.
fn hertz_contact_radius(reduced_radius: f32, normal_overlap: f32) -> f32 {
    return sqrt(reduced_radius * normal_overlap);
}

// mirrors contact::law::hertz_normal_force (Hertz 1882): (4/3) E* sqrt(R*) delta^(3/2) = (4/3) E* a delta.
fn hertz_normal_force(effective_modulus: f32, contact_radius: f32, normal_overlap: f32) -> f32 {
    return 4.0 / 3.0 * effective_modulus * contact_radius * normal_overlap;
}

// mirrors contact::law::normal_damping_coefficient (Tsuji et al. 1992): c_n sqrt(8 m E* a).
fn normal_damping_coefficient(normal_damping: f32, reduced_mass: f32, effective_modulus: f32, contact_radius: f32) -> f32 {
    return normal_damping * sqrt(8.0 * reduced_mass * effective_modulus * contact_radius);
}

// mirrors contact::law::tangential_slip_limit: mu_s (2 - nu)/(2 (1 - nu)) delta_n.
fn tangential_slip_limit(sliding_friction: f32, poisson_ratio: f32, normal_overlap: f32) -> f32 {
    return sliding_friction * (2.0 - poisson_ratio) / (2.0 * (1.0 - poisson_ratio)) * normal_overlap;
}

// mirrors contact::law::rotate_tangential_history: carried into the current tangent plane with
// its length kept (rescaled by sqrt(|h|^2 / |p|^2)), then v_t dt added.
fn rotate_tangential_history(history: vec3<f32>, normal: vec3<f32>, tangential_velocity: vec3<f32>, dt: f32) -> vec3<f32> {
    let projected = history - normal * dot(history, normal);
    let projected_squared = dot(projected, projected);
    var carried = vec3<f32>(0.0);
    if projected_squared > 0.0 {
        carried = projected * sqrt(dot(history, history) / projected_squared);
    }
    return carried + tangential_velocity * dt;
}

struct TangentialForce {
    force: vec3<f32>,
    history: vec3<f32>,
    sliding: bool,
}

// mirrors contact::law::mindlin_tangential_force: the Walton–Braun / Langston curve below the
// slip limit with its damping, Coulomb sliding with the history held at the limit beyond it. The
// total (spring plus damping) never exceeds the Coulomb limit mu_s |f_cn|: at contact onset the
// damping alone can be hundreds of times that, so the total is scaled back onto the limit and the
// contact counts as sliding (LIGGGHTS, EDEM).
fn mindlin_tangential_force(
    params: ContactParams,
    elastic_normal_force: f32,
    reduced_mass: f32,
    slip_limit: f32,
    history: vec3<f32>,
    tangential_velocity: vec3<f32>,
) -> TangentialForce {
    let mu = params.sliding_friction;
    if mu <= 0.0 || slip_limit <= 0.0 {
        return TangentialForce(vec3<f32>(0.0), vec3<f32>(0.0), false);
    }
    let coulomb = mu * elastic_normal_force;
    let inverse_slip_limit = 1.0 / slip_limit;
    let displacement = length(history);
    if displacement >= slip_limit {
        let direction = history / displacement;
        return TangentialForce(direction * coulomb, direction * slip_limit, true);
    }
    let remaining = 1.0 - displacement * inverse_slip_limit;
    let root = sqrt(remaining);
    var spring = vec3<f32>(0.0);
    if displacement > 0.0 {
        spring = history * (coulomb * (1.0 - remaining * root) / displacement);
    }
    let damping = params.tangential_damping
        * sqrt(6.0 * mu * reduced_mass * elastic_normal_force * root * inverse_slip_limit);
    let total = spring + tangential_velocity * damping;
    if dot(total, total) > coulomb * coulomb {
        return TangentialForce(total * (coulomb / length(total)), history, true);
    }
    return TangentialForce(total, history, false);
}

// w_hat . I^-1_world w_hat = (R^T w_hat) . diag(1/I) (R^T w_hat).
fn inverse_inertia_along(body: BodyMotion, axis: vec3<f32>) -> f32 {
    let b = quat_rotate_inverse(body.orientation, axis);
    return dot(b * body.inverse_inertia, b);
}

// mirrors contact::law::rolling_torque: -mu_r |f_n| w_hat with w_hat along the mid-step
// w_i - w_j; viscous below w_c = K mu_r |f_n| dt m_rot (K = ROLLING_REGULARISATION_CONTACTS,
// m_rot = w_hat.I_i^-1 w_hat + w_hat.I_j^-1 w_hat): -|w_rel|/(K dt m_rot) w_hat, continuous at
// w_c, so that even K contacts together cannot reverse a spin within one step.
fn rolling_torque(rolling_friction: f32, normal_force: f32, body_i: BodyMotion, body_j: BodyMotion, dt: f32) -> vec3<f32> {
    if rolling_friction <= 0.0 {
        return vec3<f32>(0.0);
    }
    let relative = body_i.mid_angular_velocity - body_j.mid_angular_velocity;
    let rate = length(relative);
    if rate == 0.0 {
        return vec3<f32>(0.0);
    }
    let axis = relative / rate;
    let mobility = inverse_inertia_along(body_i, axis) + inverse_inertia_along(body_j, axis);
    var size = rolling_friction * normal_force;
    if mobility > 0.0 {
        size = min(size, rate / (ROLLING_REGULARISATION_CONTACTS * dt * mobility));
    }
    return -axis * size;
}

// mirrors contact::law::ContactForce plus the new history.
struct ContactForceResult {
    force_on_i: vec3<f32>,
    torque_on_i: vec3<f32>,
    torque_on_j: vec3<f32>,
    normal_force_on_i: vec3<f32>,
    history: vec3<f32>,
    sliding: bool,
}

// mirrors contact::law::contact_force. `history_dt`: the time over which the tangential
// displacement accrues (dt, or 0 at the priming evaluation); `dt`: the time step, which sizes the
// rolling torque's viscous branch either way.
fn contact_force(
    geom: ContactGeom,
    params: ContactParams,
    body_i: BodyMotion,
    lever_i: vec3<f32>,
    body_j: BodyMotion,
    lever_j: vec3<f32>,
    history: vec3<f32>,
    history_dt: f32,
    dt: f32,
) -> ContactForceResult {
    let n = geom.normal_overlap.xyz;
    let overlap = geom.normal_overlap.w;
    let reduced = geom.point_radius.w;
    // Velocity of j relative to i at the contact: predicted for the normal part, mid-step for the
    // tangential part (see BodyMotion).
    let relative_velocity = body_j.velocity + cross(body_j.angular_velocity, lever_j)
        - body_i.velocity - cross(body_i.angular_velocity, lever_i);
    let normal_speed = dot(relative_velocity, n);
    let relative_mid = body_j.mid_velocity + cross(body_j.mid_angular_velocity, lever_j)
        - body_i.mid_velocity - cross(body_i.mid_angular_velocity, lever_i);
    let tangential_velocity = relative_mid - n * dot(relative_mid, n);
    let reduced_mass = 1.0 / (body_i.inverse_mass + body_j.inverse_mass);

    let contact_radius = hertz_contact_radius(reduced, overlap);
    let elastic = hertz_normal_force(params.effective_modulus, contact_radius, overlap);
    let damping = normal_damping_coefficient(params.normal_damping, reduced_mass, params.effective_modulus, contact_radius);
    // Along n, on i: elastic pushes i back, damping opposes approach; never attractive.
    let normal_component = min(-elastic + damping * normal_speed, 0.0);
    let normal_force = n * normal_component;

    let slip_limit = tangential_slip_limit(params.sliding_friction, params.poisson_ratio, overlap);
    let trial = rotate_tangential_history(history, n, tangential_velocity, history_dt);
    let tangential = mindlin_tangential_force(params, elastic, reduced_mass, slip_limit, trial, tangential_velocity);

    let force_on_i = normal_force + tangential.force;
    var rolling = vec3<f32>(0.0);
    if HAS_ROLLING {
        rolling = rolling_torque(params.rolling_friction, -normal_component, body_i, body_j, dt);
    }
    return ContactForceResult(
        force_on_i,
        cross(lever_i, force_on_i) + rolling,
        cross(lever_j, -force_on_i) - rolling,
        normal_force,
        tangential.history,
        tangential.sliding,
    );
}

// The motion of particle i as the law sees it (engine kernels: reads bindings.wgsl), as
// cpu::CpuEngine::predicted_motions: computed here from the particle's record as kick_drift left
// it, where gather_kick has not yet replaced last step's forces, rather than stored by
// kick_drift and read back (64 B per particle less to keep, and to write and read every step).
// At the priming evaluation the current velocities for both sets; otherwise the mid-step values
// and those predicted to the end of the step from last step's forces, v + dt/2 a_old,
// pi + dt/2 R^T tau_old. Angular velocities use the orientation after the drift, for both.
fn body_motion(i: u32) -> BodyMotion {
    let p = particles[i];
    let b = bodies[p.body];
    let half = 0.5 * params.gravity_dt.w;
    let inverse_mass = b.inertia_inv_mass.w;
    let inertia = b.inertia_inv_mass.xyz;
    var velocity = p.velocity.xyz;
    let current_momentum = split_value(SplitVec(p.momentum.xyz, p.momentum_fine.xyz));
    var momentum = current_momentum;
    if step_info.initial == 0u {
        velocity += half * (p.force.xyz * inverse_mass + params.gravity_dt.xyz);
        momentum += half * quat_rotate_inverse(p.orientation, p.torque.xyz);
    }
    return BodyMotion(velocity, quat_rotate(p.orientation, momentum / inertia), p.velocity.xyz,
        quat_rotate(p.orientation, current_momentum / inertia), inverse_mass, p.orientation, 1.0 / inertia);
}
