// Shape variant for scenes with ellipsoids: the deepest-point solver (deepest_point.wgsl) for
// pairs and the cylinder, the sampled rim search (rim.wgsl); sphere pairs and spheres in a
// cylinder still take the closed forms, as on the CPU.

// mirrors contact::separated_along_center_line: the support extents of both bodies along the
// centre line, |diag(a) R^T u|, do not reach each other, so the plane normal to u separates them.
// Exact-or-conservative (docs/PHYSICS.md §2) in f32 too: the sum must fall short of the distance by more than
// the rounding of the extents and of the f32 separation (8 eps of the distance), so a pair that
// touches within rounding still goes to the solver. (The CPU tests the same inequality times |d|,
// on d itself; here the unit vector keeps the margin's scale plain.)
fn separated_along_center_line(axes_i: vec3<f32>, rot_i: mat3x3<f32>, axes_j: vec3<f32>, rot_j: mat3x3<f32>, d: vec3<f32>) -> bool {
    let distance = length(d);
    if distance == 0.0 {
        return false;
    }
    let u = d / distance;
    let extent_i = length(axes_i * (transpose(rot_i) * u));
    let extent_j = length(axes_j * (transpose(rot_j) * u));
    return extent_i + extent_j < distance * (1.0 - 8.0 * F32_EPSILON);
}

// Ellipsoid pairs carry their deepest points as warm starts (warm_state), and keep where they
// touch (pair_contact) for observers and error reports: their point and normal come from the
// solve, which the host cannot redo bit for bit.
const PAIR_WARM_STARTS: bool = true;
const PAIR_CONTACT_RECORDS: bool = true;

// mirrors contact::pair_contact (the sphere shortcut, the centre-line prefilter) and
// contact::ellipsoid_pair. Each deepest point is solved relative to its own body's centre, as on
// the CPU. `has_warm`: warm_i and warm_j hold last step's points; a pair the prefilter rejects
// keeps them unchanged, as the CPU passes its warm start through.
fn pair_geometry(
    body_i: Body,
    rot_i: mat3x3<f32>,
    body_j: Body,
    rot_j: mat3x3<f32>,
    separation: QVec,
    warm_i: vec3<f32>,
    warm_j: vec3<f32>,
    has_warm: bool,
) -> PairGeometry {
    if body_i.is_sphere != 0u && body_j.is_sphere != 0u {
        return PairGeometry(sphere_pair(body_i, body_j, separation), vec3<f32>(0.0), vec3<f32>(0.0), false);
    }
    let d = qvec_value(separation);
    let axes_i = body_i.semi_axes.xyz;
    let axes_j = body_j.semi_axes.xyz;
    if separated_along_center_line(axes_i, rot_i, axes_j, rot_j, d) {
        return PairGeometry(contact_none(0u, true), warm_i, warm_j, has_warm);
    }
    let shape_i = shape_matrix(rot_i, axes_i);
    let shape_j = shape_matrix(rot_j, axes_j);
    let point_i = deepest_point(axes_i, rot_i, quadric_ellipsoid(shape_j, d), warm_i);
    let next_i = transpose(rot_i) * point_i.offset;
    if !(point_i.potential < 0.0) {
        // mirrors contact::placed_ellipsoid_pair: no point of i lies inside j, so the bodies do
        // not overlap; j's solve is left out and its warm start kept (zero without one: cold).
        var none = contact_none(point_i.iterations, point_i.converged);
        none.solve.z = select(0u, 1u, point_i.cold_start);
        return PairGeometry(none, next_i, warm_j, true);
    }
    let point_j = deepest_point(axes_j, rot_j, quadric_ellipsoid(shape_i, -d), warm_j);
    let next_j = transpose(rot_j) * point_j.offset;
    let iterations = point_i.iterations + point_j.iterations;
    let converged = point_i.converged && point_j.converged;
    // Contact iff the deepest point of each lies inside the other (docs/PHYSICS.md §2).
    if !(point_i.potential < 0.0 && point_j.potential < 0.0) {
        var none = contact_none(iterations, converged);
        none.solve.z = select(0u, 1u, point_i.cold_start || point_j.cold_start);
        return PairGeometry(none, next_i, next_j, true);
    }
    let deepest_i = point_i.offset;
    let deepest_j = d + point_j.offset;
    let surface_i = surface_point(shape_i, point_i.offset);
    let surface_j = surface_point(shape_j, point_j.offset);
    // Mean of i's outward normal at C_i and j's inward normal at C_j (never C_i - C_j).
    let normal = normalize(surface_i.outward - surface_j.outward);
    // C_i - C_j (world) as (C_i - d) - C_j: along the normal both subtractions are of nearly equal
    // numbers, hence exact (Sterbenz), where C_i - (d + C_j) would round at the particle's size;
    // minus what the f32 separation d rounded away (the points were solved for the rounded d,
    // and moving j by e changes the overlap by -e.n to first order).
    let gap = (deepest_i - d) - point_j.offset - qvec_rounding(separation);
    var overlap = dot(gap, normal);
    if OVERLAP_DEFINITION == OVERLAP_DEEPEST_DISTANCE {
        overlap = length(gap);
    }
    let reduced = pair_reduced_radius(shape_i, surface_i, shape_j, surface_j, normal);
    let geom = contact_some(normal, overlap, 0.5 * (deepest_i + deepest_j),
        reduced, deepest_i, deepest_j, iterations, converged,
        point_i.cold_start || point_j.cold_start, overlap > 0.0);
    return PairGeometry(geom, next_i, next_j, true);
}

// mirrors contact::SurfacePoint: a body's unit outward normal at its deepest point x and
// 1/|Q x| (grad F = 2 Q x), computed once for the pair's normal and its R*.
struct SurfacePoint {
    outward: vec3<f32>,
    inverse_gradient: f32,
}

// mirrors contact::SurfacePoint::at
fn surface_point(q: mat3x3<f32>, offset: vec3<f32>) -> SurfacePoint {
    let gradient = q * offset;
    let inverse_gradient = 1.0 / length(gradient);
    return SurfacePoint(gradient * inverse_gradient, inverse_gradient);
}

// mirrors contact::pair_reduced_radius: R* = 1/sqrt(det(K_i + K_j)) on the contact plane, the basis
// from the normal's sign-free direction (docs/PHYSICS.md §2).
fn pair_reduced_radius(
    shape_i: mat3x3<f32>,
    surface_i: SurfacePoint,
    shape_j: mat3x3<f32>,
    surface_j: SurfacePoint,
    normal: vec3<f32>,
) -> f32 {
    let basis = tangent_basis(normal * select(-1.0, 1.0, normal.z >= 0.0));
    let k = shape_operator_on(shape_i, surface_i, basis) + shape_operator_on(shape_j, surface_j, basis);
    let determinant = k.x * k.z - k.y * k.y;
    if determinant > 0.0 {
        return 1.0 / sqrt(determinant);
    }
    return 2.0 / max(k.x + k.z, 1e-30);
}

// One body's shape operator K_ab = w_a . Q w_b / |Q x| (as (K_11, K_12, K_22)), on the basis
// projected onto the body's own tangent plane, w = (I - m m^T) t: mirrors
// contact::SurfacePoint::shape_operator.
fn shape_operator_on(q: mat3x3<f32>, surface: SurfacePoint, basis: TangentBasis) -> vec3<f32> {
    let m = surface.outward;
    let w1 = basis.t1 - m * dot(m, basis.t1);
    let w2 = basis.t2 - m * dot(m, basis.t2);
    let q1 = q * w1;
    let q2 = q * w2;
    return vec3<f32>(dot(w1, q1), dot(w1, q2), dot(w2, q2)) * surface.inverse_gradient;
}

// mirrors contact::walls::cylinder_contact. The quadric 1 - |P(x - a)|^2/R^2 is rewritten around
// the particle centre with the radial offset rho rho_hat of the centre from the axis:
//   G(x) = (R^2 - rho^2)/R^2 - 2 rho/R^2 rho_hat.x - x^T P x / R^2,
// whose constant (R - rho)(R + rho)/R^2 comes from the precise gap R - rho (anchor.wgsl); the
// excess |radial| - R at the solved point is (|P x|^2 + 2 rho rho_hat.x - (R^2 - rho^2)) / (|radial| + R).
fn cylinder_geometry(
    body: Body,
    rot: mat3x3<f32>,
    rho: QScalar,
    rho_hat: vec3<f32>,
    axis: vec3<f32>,
    radius: QScalar,
    radius_f: f32,
    warm: vec3<f32>,
) -> WallGeometry {
    if body.is_sphere != 0u {
        return WallGeometry(sphere_cylinder_geometry(body, rho, rho_hat, axis, radius, radius_f), vec3<f32>(0.0), false);
    }
    let gap = qscalar_value(qscalar_sub(radius, rho));
    if gap >= body.semi_axes.w {
        return WallGeometry(contact_none(0u, true), vec3<f32>(0.0), false);
    }
    let rho_f = qscalar_value(rho);
    let inv_r2 = 1.0 / (radius_f * radius_f);
    let projector = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0)) - outer3(axis, axis);
    let r2_minus_rho2 = gap * (radius_f + rho_f);
    let potential = quadric_general(projector * (-inv_r2), rho_hat * (-rho_f * inv_r2), r2_minus_rho2 * inv_r2);
    let axes = body.semi_axes.xyz;
    let solved = deepest_point(axes, rot, potential, warm);
    let next_warm = transpose(rot) * solved.offset;
    let x = solved.offset;
    let px = x - axis * dot(axis, x);
    let radial = px + rho_f * rho_hat;
    let radius_at_point = length(radial);
    let square_excess = dot(px, px) + 2.0 * rho_f * dot(rho_hat, x) - r2_minus_rho2;
    let excess = square_excess / (radius_at_point + radius_f);
    if !(-square_excess * inv_r2 < 0.0) || !(excess > 0.0) {
        var none = contact_none(solved.iterations, solved.converged);
        none.solve.z = select(0u, 1u, solved.cold_start);
        return WallGeometry(none, next_warm, true);
    }
    let outward_radial = radial / radius_at_point;
    let wall_point = x - outward_radial * excess;
    let normal = normalize(outward_normal(rot, axes, x) + outward_radial);
    let overlap = overlap_by_definition(x, wall_point, normal);
    let hoop = cross(axis, outward_radial);
    let wall_curvature = Curvature(0.0, -1.0 / radius_f, axis, hoop);
    let geom = contact_some(normal, overlap, 0.5 * (x + wall_point),
        reduced_radius(principal_curvatures(rot, axes, x), wall_curvature, normal), x, wall_point,
        solved.iterations, solved.converged, solved.cold_start, overlap > 0.0);
    return WallGeometry(geom, next_warm, true);
}

fn rim_contacts(body: Body, rot: mat3x3<f32>, frame: RimFrame) -> RimContacts {
    return sampled_rim_contacts(body, rot, frame);
}
