// Contact geometry shared by every shape variant (docs/PHYSICS.md §2-3): result helpers, the Hertz reduced
// radius, the sphere pair in closed form, flat walls and the plate face. Mirrors
// src/contact/mod.rs and the flat-wall parts of src/contact/walls.rs. Everything is relative to
// the centre of body i; anchored quantities (anchor.wgsl) carry the large distances.

// The geometry and the next warm start of a contact.
struct WallGeometry {
    geom: ContactGeom,
    warm: vec3<f32>,   // body-frame deepest point (zero: none)
    has_warm: bool,
}

// mirrors contact::ContactGeometry::none
fn contact_none(iterations: u32, converged: bool) -> ContactGeom {
    var g: ContactGeom;
    g.solve = vec4<u32>(iterations, select(0u, 1u, converged), 0u, 0u);
    return g;
}

fn contact_some(
    normal: vec3<f32>,
    overlap: f32,
    point: vec3<f32>,
    reduced: f32,
    deepest_i: vec3<f32>,
    deepest_j: vec3<f32>,
    iterations: u32,
    converged: bool,
    cold_start: bool,
    in_contact: bool,
) -> ContactGeom {
    return ContactGeom(
        vec4<f32>(normal, overlap),
        vec4<f32>(point, reduced),
        vec4<f32>(deepest_i, 0.0),
        vec4<f32>(deepest_j, 0.0),
        vec4<u32>(iterations, select(0u, 1u, converged), select(0u, 1u, cold_start), select(0u, 1u, in_contact)),
    );
}

fn in_contact(g: ContactGeom) -> bool {
    return g.solve.w != 0u;
}

// mirrors contact::OverlapDefinition::overlap
fn overlap_by_definition(deepest_i: vec3<f32>, deepest_j: vec3<f32>, normal: vec3<f32>) -> f32 {
    if OVERLAP_DEFINITION == OVERLAP_DEEPEST_DISTANCE {
        return length(deepest_i - deepest_j);
    }
    return dot(deepest_i - deepest_j, normal);
}

// mirrors contact::reduced_radius (Johnson, Contact Mechanics §4.1), grouped as on the CPU so
// that swapping i and j gives the same R*.
fn reduced_radius(ci: Curvature, cj: Curvature, normal: vec3<f32>) -> f32 {
    let sum = 0.5 * ((ci.k1 + ci.k2) + (cj.k1 + cj.k2));
    let di = ci.k1 - ci.k2;
    let dj = cj.k1 - cj.k2;
    var cos_2phi = 1.0;
    let pi = ci.dir1 - normal * dot(ci.dir1, normal);
    let pj = cj.dir1 - normal * dot(cj.dir1, normal);
    let denom = sqrt(dot(pi, pi) * dot(pj, pj));
    if denom > 0.0 {
        let c = dot(pi, pj) / denom;
        cos_2phi = 2.0 * c * c - 1.0;
    }
    let diff = 0.5 * sqrt(max((di * di + dj * dj) + 2.0 * (di * dj) * cos_2phi, 0.0));
    let a_prime = 0.5 * (sum - diff);
    let b_prime = 0.5 * (sum + diff);
    let product = a_prime * b_prime;
    if product > 0.0 {
        return 0.5 / sqrt(product);
    }
    return 1.0 / max(ci.k2, 1e-30);
}

fn sphere_curvature(radius: f32, normal: vec3<f32>) -> Curvature {
    let b = tangent_basis(normal);
    return Curvature(1.0 / radius, 1.0 / radius, b.t1, b.t2);
}

fn flat_curvature(normal: vec3<f32>) -> Curvature {
    let b = tangent_basis(normal);
    return Curvature(0.0, 0.0, b.t1, b.t2);
}

fn sphere_radius(body: Body) -> QScalar {
    return QScalar(body.radius_quanta, body.radius_rem);
}

// mirrors contact::sphere_pair: delta_n = r_i + r_j - |c_j - c_i| with the length from
// precise_length, R* = r_i r_j / (r_i + r_j).
fn sphere_pair(body_i: Body, body_j: Body, separation: QVec) -> ContactGeom {
    let d = qvec_value(separation);
    let distance = precise_length(separation);
    let overlap = qscalar_value(qscalar_sub(qscalar_add(sphere_radius(body_i), sphere_radius(body_j)), distance));
    let length_d = length(d);
    if !(overlap > 0.0) || length_d == 0.0 {
        return contact_none(0u, true);
    }
    let normal = d / length_d;
    let ri = body_i.semi_axes.x;
    let rj = body_j.semi_axes.x;
    let deepest_i = normal * ri;
    let deepest_j = d - normal * rj;
    return contact_some(normal, overlap, 0.5 * (deepest_i + deepest_j), ri * rj / (ri + rj),
        deepest_i, deepest_j, 0u, true, false, true);
}

// mirrors contact::walls::flat_wall_geometry
fn flat_wall_geometry(
    rot: mat3x3<f32>,
    semi_axes: vec3<f32>,
    deepest: vec3<f32>,
    wall_point: vec3<f32>,
    normal: vec3<f32>,
    overlap: f32,
    iterations: u32,
) -> ContactGeom {
    let curvature = principal_curvatures(rot, semi_axes, deepest);
    return contact_some(normal, overlap, 0.5 * (deepest + wall_point),
        reduced_radius(curvature, flat_curvature(normal), normal), deepest, wall_point,
        iterations, true, false, true);
}

// Overlap of the body's lowest point along -n below a plane at `height` (centre above plane).
// Spheres use their split radius, so delta = r - h keeps the anchored precision.
fn flat_overlap(body: Body, height: QScalar, n: vec3<f32>, support: vec3<f32>) -> f32 {
    if body.is_sphere != 0u {
        return qscalar_value(qscalar_sub(sphere_radius(body), height));
    }
    return -(f32(height.quanta) * QUANTUM + (height.rem + dot(n, support)));
}

// mirrors contact::walls::plane_contact: the deepest point is the support point along -n.
// `height` is the height of the centre above the plane along its normal n (out of the wall).
fn plane_geometry(body: Body, rot: mat3x3<f32>, height: QScalar, n: vec3<f32>) -> ContactGeom {
    if qscalar_value(height) >= body.semi_axes.w {
        return contact_none(0u, true);
    }
    let deepest = support_offset(rot, body.semi_axes.xyz, -n);
    let overlap = flat_overlap(body, height, n, deepest);
    if !(overlap > 0.0) {
        return contact_none(0u, true);
    }
    let wall_point = deepest + n * overlap;
    return flat_wall_geometry(rot, body.semi_axes.xyz, deepest, wall_point, -n, overlap, 0u);
}

// The face part of contact::walls::plate_contacts: the centre is above the plate, the lowest
// point lies below the plane at or beyond the orifice radius, and the plane reaches into the
// particle there. `radial` is the centre's offset
// from the plate centre perpendicular to n, anchored, so the orifice test keeps its precision.
fn plate_face_geometry(
    body: Body,
    rot: mat3x3<f32>,
    height: QScalar,
    n: vec3<f32>,
    radial: QVec,
    aligned_axis: u32,
    orifice: QScalar,
) -> ContactGeom {
    if !(qscalar_value(height) > 0.0) {
        return contact_none(0u, true);
    }
    let lowest = support_offset(rot, body.semi_axes.xyz, -n);
    let overlap = flat_overlap(body, height, n, lowest);
    if !(overlap > 0.0) {
        return contact_none(0u, true);
    }
    let lowest_radial = precise_length(qvec_add_small(radial, lowest - n * dot(n, lowest)));
    if !(qscalar_value(qscalar_sub(lowest_radial, orifice)) >= 0.0) {
        return contact_none(0u, true);
    }
    let wall_point = lowest + n * overlap;
    // The plane point above the lowest point must lie inside the particle: a tilted long
    // particle in the orifice may have its lower tip beneath the plate and touch nothing
    // (contact::walls::PLATE_FACE_REACH_TOLERANCE, the same 1e-3).
    let p = transpose(rot) * wall_point;
    let reached = dot(p * p, inverse_square_axes(body.semi_axes.xyz)) - 1.0 <= 1e-3;
    if qscalar_value(orifice) > 0.0 && !reached {
        return contact_none(0u, true);
    }
    return flat_wall_geometry(rot, body.semi_axes.xyz, lowest, wall_point, -n, overlap, 0u);
}

// Sphere inside a cylinder in closed form: the deepest point is r rho_hat, delta = rho + r - R.
// `rho` is the anchored distance of the centre from the axis, `rho_hat` the unit radial
// direction, `axis` the cylinder axis. (The CPU reference solves the general quadric; for a
// sphere both give this, tests/walls.rs checks it to 1e-12.)
fn sphere_cylinder_geometry(
    body: Body,
    rho: QScalar,
    rho_hat: vec3<f32>,
    axis: vec3<f32>,
    radius: QScalar,
    radius_f: f32,
) -> ContactGeom {
    let gap = qscalar_value(qscalar_sub(radius, rho));
    if gap >= body.semi_axes.w {
        return contact_none(0u, true);
    }
    let excess = qscalar_value(qscalar_sub(qscalar_add(rho, sphere_radius(body)), radius));
    if !(excess > 0.0) {
        return contact_none(0u, true);
    }
    let r = body.semi_axes.x;
    let deepest = rho_hat * r;
    let wall_point = deepest - rho_hat * excess;
    let hoop = cross(axis, rho_hat);
    let wall_curvature = Curvature(0.0, -1.0 / radius_f, axis, hoop);
    return contact_some(rho_hat, excess, 0.5 * (deepest + wall_point),
        reduced_radius(sphere_curvature(r, rho_hat), wall_curvature, rho_hat), deepest, wall_point,
        0u, true, false, true);
}

// Unit radial direction of an anchored radial offset (the first tangent when on the axis, as the
// CPU's atan2(0, 0) = 0 picks).
fn radial_direction(radial: QVec, axis: vec3<f32>) -> vec3<f32> {
    let v = qvec_value(radial);
    let len = length(v);
    if len > 0.0 {
        return v / len;
    }
    return tangent_basis(axis).t1;
}

// Up to two rim contacts of a particle with the orifice rim.
struct RimContacts {
    count: u32,
    first: ContactGeom,
    second: ContactGeom,
}

// The frame of the rim seen from the particle centre (world axes): the rim point at angle psi
// from the rim point nearest the centre's radial direction is
//   -h n + ((R - rho) - 2 R sin^2(psi/2)) rho_hat + R sin(psi) t_hat,
// every term small or precise, where the CPU's p(phi) = w + u cos phi + v sin phi cancels two
// vectors of the orifice's size.
struct RimFrame {
    n: vec3<f32>,         // plate normal (up)
    rho_hat: vec3<f32>,   // radial direction of the centre from the plate axis
    t_hat: vec3<f32>,     // n x rho_hat: direction of increasing angle
    height: f32,          // centre height above the plate (m)
    gap: f32,             // R - rho (m), precise
    rho: f32,             // distance of the centre from the axis (m)
    radius: f32,          // orifice radius R (m)
}

fn rim_point(frame: RimFrame, psi: f32) -> vec3<f32> {
    let s = sin(0.5 * psi);
    return -frame.height * frame.n + (frame.gap - 2.0 * frame.radius * s * s) * frame.rho_hat
        + frame.radius * sin(psi) * frame.t_hat;
}

fn rim_tangent(frame: RimFrame, psi: f32) -> vec3<f32> {
    return frame.radius * (-sin(psi) * frame.rho_hat + cos(psi) * frame.t_hat);
}

// The geometry of a pair and the warm starts of its two deepest points for the next step.
struct PairGeometry {
    geom: ContactGeom,
    warm_i: vec3<f32>,  // body-frame deepest point of i (zero: none)
    warm_j: vec3<f32>,
    has_warm: bool,
}
