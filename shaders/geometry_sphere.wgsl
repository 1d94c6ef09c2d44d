// Shape variant for scenes of spheres only (docs/PHYSICS.md §2: "a sphere-only scene never runs the Newton
// solver"). Defines the same three functions as geometry_ellipsoid.wgsl in closed form; the
// pipelines of such a scene are assembled from this file instead, so they contain no deepest-point
// code at all (tests/shaders_validate.rs checks the naga modules).

// Sphere pairs carry no warm starts: the pipelines never touch warm_state.
const PAIR_WARM_STARTS: bool = false;

// Nor do they keep where they touch: a sphere pair's point and normal follow from the two centres
// and radii, which the host reads back anyway (GpuEngine::pair_loads), so a sphere scene binds a
// placeholder pair_contact that its pipelines never write (docs/ENGINES.md "GPU pair records").
const PAIR_CONTACT_RECORDS: bool = false;

// mirrors contact::pair_contact for two spheres (contact::sphere_pair).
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
    return PairGeometry(sphere_pair(body_i, body_j, separation), vec3<f32>(0.0), vec3<f32>(0.0), false);
}

// mirrors contact::walls::cylinder_contact for a sphere.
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
    return WallGeometry(sphere_cylinder_geometry(body, rho, rho_hat, axis, radius, radius_f), vec3<f32>(0.0), false);
}

// mirrors contact::walls::rim_contacts for a sphere: the rim point of largest depth is the rim
// point nearest the centre (psi = 0); it pushes along the line to the centre, and counts where
// that line leans outward (R - rho > 0), i.e. where the plate face does not hold the particle.
fn rim_contacts(body: Body, rot: mat3x3<f32>, frame: RimFrame) -> RimContacts {
    var out: RimContacts;
    out.count = 0u;
    let to_rim = rim_point(frame, 0.0);
    let distance = length(to_rim);
    let depth = body.semi_axes.x - distance;
    if !(depth > 0.0) || !(frame.gap > 0.0) {
        return out;
    }
    let normal = to_rim / distance;
    out.first = flat_wall_geometry(rot, body.semi_axes.xyz, normal * body.semi_axes.x, to_rim, normal, depth, 0u);
    out.count = 1u;
    return out;
}
