//! Particle–wall contact geometry (docs/PHYSICS.md §3 "Walls", §5): a plane, the inside of a
//! vertical cylinder, and the flat bottom plate with its central orifice rim.
//!
//! Every wall contact reports its normal from the particle into the wall, the
//! particle's deepest point `deepest_i`, and the wall point `deepest_j` it is measured
//! against. Walls have zero curvature (plane, plate) or `-1/R` around the hoop
//! (cylinder) in the reduced radius. Mirrored by `shaders/walls.wgsl`.

use super::geometry::{deepest_point, Quadric, SolverSettings, WarmPoint};
use super::{reduced_radius, ContactGeometry, OverlapDefinition};
use crate::shape::{tangent_basis, Curvature, Ellipsoid, Pose};
use glam::DVec3;

/// An infinite plane; `normal` (unit) points out of the wall into the particles' side.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Plane {
    pub point: DVec3,
    pub normal: DVec3,
}

/// The inside of a cylinder: particles live at radial distance below `radius` from
/// the axis through `axis_point` along unit `axis`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cylinder {
    pub axis_point: DVec3,
    pub axis: DVec3,
    pub radius: f64,
}

/// A flat bottom plate through `center` with unit `normal` pointing up into the
/// hopper, pierced by a circular orifice of radius `orifice_radius` about `center`
/// (zero: closed). The plate has no thickness: its top face is the plane, its only
/// other feature is the sharp circular rim.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Plate {
    pub center: DVec3,
    pub normal: DVec3,
    pub orifice_radius: f64,
}

fn flat_curvature(normal: DVec3) -> Curvature {
    let (t1, t2) = tangent_basis(normal);
    Curvature {
        k1: 0.0,
        k2: 0.0,
        dir1: t1,
        dir2: t2,
    }
}

/// Geometry of a contact against a flat wall at the particle's deepest point
/// `deepest`, measured against the wall point `wall_point`, with the unit normal from
/// the particle into the wall. Shared by the plane, the plate face and the rim so all
/// three give bitwise the same answer where they meet.
fn flat_wall_geometry(
    shape: &Ellipsoid,
    pose: &Pose,
    deepest: DVec3,
    wall_point: DVec3,
    normal: DVec3,
    overlap: f64,
    iterations: u32,
) -> ContactGeometry {
    let curvature = shape.principal_curvatures(pose, deepest);
    ContactGeometry {
        in_contact: true,
        normal,
        overlap,
        point: 0.5 * (deepest + wall_point),
        deepest_i: deepest,
        deepest_j: wall_point,
        reduced_radius: reduced_radius(&curvature, &flat_curvature(normal), normal),
        iterations,
        converged: true,
        cold_start: false,
    }
}

/// Ellipsoid against a plane: the deepest point is the support point along
/// `-normal`, in closed form.
pub fn plane_contact(shape: &Ellipsoid, pose: &Pose, plane: &Plane) -> ContactGeometry {
    let height_of_center = (pose.center - plane.point).dot(plane.normal);
    if height_of_center >= shape.bounding_radius() {
        return ContactGeometry::none(0, true);
    }
    let deepest = shape.support_point(pose, -plane.normal);
    let height = (deepest - plane.point).dot(plane.normal);
    if height >= 0.0 {
        return ContactGeometry::none(0, true);
    }
    let wall_point = deepest - plane.normal * height;
    flat_wall_geometry(shape, pose, deepest, wall_point, -plane.normal, -height, 0)
}

/// Ellipsoid inside a cylinder: the deepest point is the surface point of largest
/// radial distance, from the deepest-point solver with the cylinder's potential
/// `1 - |P(x - a)|^2/R^2`. Returns the geometry and the next warm start.
pub fn cylinder_contact(
    shape: &Ellipsoid,
    pose: &Pose,
    cylinder: &Cylinder,
    warm: Option<WarmPoint>,
    overlap_definition: OverlapDefinition,
    settings: &SolverSettings,
) -> (ContactGeometry, Option<WarmPoint>) {
    let axis = cylinder.axis;
    let radial_of = |v: DVec3| v - axis * v.dot(axis);
    let center_radial = radial_of(pose.center - cylinder.axis_point);
    if center_radial.length() + shape.bounding_radius() <= cylinder.radius {
        return (ContactGeometry::none(0, true), None);
    }
    if shape.is_sphere() {
        return (
            sphere_in_cylinder(shape.semi_axes.x, pose, cylinder, center_radial),
            None,
        );
    }
    let rotation = pose.rotation();
    let potential =
        Quadric::cylinder_inside(cylinder.axis_point - pose.center, axis, cylinder.radius);
    let solved = deepest_point(shape, &rotation, &potential, warm, settings);
    let next_warm = WarmPoint {
        body_offset: rotation.transpose() * solved.offset,
        multiplier: solved.multiplier,
    };
    let deepest = pose.center + solved.offset;
    let radial = radial_of(deepest - cylinder.axis_point);
    let radius_at_point = radial.length();
    if !(solved.potential < 0.0) || radius_at_point <= cylinder.radius {
        let mut none = ContactGeometry::none(solved.iterations, solved.converged);
        none.cold_start = solved.cold_start;
        return (none, Some(next_warm));
    }
    let outward_radial = radial / radius_at_point;
    let wall_point = deepest - outward_radial * (radius_at_point - cylinder.radius);
    let outward_particle = shape.outward_normal(pose, deepest);
    // Mean of the particle's outward normal and the wall's inward normal (radial).
    let normal = (outward_particle + outward_radial).normalize();
    let overlap = overlap_definition.overlap(deepest, wall_point, normal);
    let particle_curvature = shape.principal_curvatures(pose, deepest);
    let hoop = axis.cross(outward_radial);
    let wall_curvature = Curvature {
        k1: 0.0,
        k2: -1.0 / cylinder.radius,
        dir1: axis,
        dir2: hoop,
    };
    (
        ContactGeometry {
            in_contact: overlap > 0.0,
            normal,
            overlap,
            point: 0.5 * (deepest + wall_point),
            deepest_i: deepest,
            deepest_j: wall_point,
            reduced_radius: reduced_radius(&particle_curvature, &wall_curvature, normal),
            iterations: solved.iterations,
            converged: solved.converged,
            cold_start: solved.cold_start,
        },
        Some(next_warm),
    )
}

/// Sphere inside a cylinder in closed form: the deepest point lies on the radial line
/// through the centre, `delta = |r_c| + r - R`.
fn sphere_in_cylinder(
    radius: f64,
    pose: &Pose,
    cylinder: &Cylinder,
    center_radial: DVec3,
) -> ContactGeometry {
    let rho = center_radial.length();
    let overlap = rho + radius - cylinder.radius;
    if overlap <= 0.0 || rho == 0.0 {
        return ContactGeometry::none(0, true);
    }
    let normal = center_radial / rho;
    let deepest = pose.center + normal * radius;
    let wall_point = deepest - normal * overlap;
    let sphere = Curvature {
        k1: 1.0 / radius,
        k2: 1.0 / radius,
        dir1: cylinder.axis,
        dir2: cylinder.axis.cross(normal),
    };
    let wall = Curvature {
        k1: 0.0,
        k2: -1.0 / cylinder.radius,
        dir1: cylinder.axis,
        dir2: cylinder.axis.cross(normal),
    };
    ContactGeometry {
        in_contact: true,
        normal,
        overlap,
        point: 0.5 * (deepest + wall_point),
        deepest_i: deepest,
        deepest_j: wall_point,
        reduced_radius: reduced_radius(&sphere, &wall, normal),
        iterations: 0,
        converged: true,
        cold_start: false,
    }
}

/// Which feature of the plate a contact touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlateFeature {
    Face,
    Rim,
}

/// One contact of a particle with the plate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateContact {
    pub feature: PlateFeature,
    pub geometry: ContactGeometry,
}

/// At most one face contact and two rim contacts (an ellipse footprint crosses the
/// rim circle in at most four points, so at most two arcs of the rim lie inside it).
pub const MAX_PLATE_CONTACTS: usize = 3;

/// How far outside the particle (in its shape function, `F = sum (p_k/a_k)^2 - 1`) the
/// face's wall point may lie and still count as reached: `F` of a point at depth `d`
/// inside is about `-2 d / a`, so 1e-3 is a depth tolerance of about `5e-4 a`, far
/// above f32 rounding (the WGSL twin uses the same value) and far below any real face
/// contact's overlap.
pub const PLATE_FACE_REACH_TOLERANCE: f64 = 1e-3;

/// Contacts of an ellipsoid with the bottom plate.
///
/// The plate region is the plane outside the orifice. A particle touches
/// - the face, when its centre is above the plate, its lowest point lies below the
///   plane at or beyond the orifice radius (the plane contact), and the plane point
///   straight above that lowest point lies inside the particle. Without the last
///   condition a long particle passing through the orifice near its edge, tilted so
///   that its lower tip is beneath the plate while its slice through the plane is still
///   inside the hole, would get the whole depth of that tip as a face overlap in one
///   step: the plate has no thickness, and that tip touches nothing;
/// - the rim, at each arc of the rim circle that lies inside the particle: the rim
///   point of largest depth (Euclidean distance to the particle surface) pushes along
///   the particle's normal at its nearest surface point. An arc counts only where that
///   normal leans outward (`n . r_hat > 0`), i.e. where moving onto the face would not
///   go deeper; otherwise the face contact already holds that part of the particle.
///
/// When the lowest point crosses the rim, the rim point of largest depth sits directly
/// above it, its nearest surface point is the lowest point, and its depth is the plane
/// overlap (for overlaps below the radius of curvature), so face and rim hand over with
/// the same overlap, normal, contact point and reduced radius: the force does not jump.
/// The rim uses the flat-wall reduced radius for that reason (docs/PHYSICS.md §3,
/// "Walls": the rim is a wall of zero curvature).
pub fn plate_contacts(shape: &Ellipsoid, pose: &Pose, plate: &Plate) -> Vec<PlateContact> {
    let mut contacts = Vec::new();
    for_each_plate_contact(shape, pose, plate, |c| contacts.push(c));
    contacts
}

/// [`plate_contacts`] without a list: calls `visit` for each contact (face first, then
/// the rim contacts in angular order), so the engines' per-step wall stage allocates
/// nothing for the common face contact.
pub fn for_each_plate_contact(
    shape: &Ellipsoid,
    pose: &Pose,
    plate: &Plate,
    mut visit: impl FnMut(PlateContact),
) {
    let height_of_center = (pose.center - plate.center).dot(plate.normal);
    let reach = shape.bounding_radius();
    if height_of_center.abs() >= reach {
        return;
    }
    let radial_of = |v: DVec3| v - plate.normal * v.dot(plate.normal);
    if height_of_center > 0.0 {
        let lowest = shape.support_point(pose, -plate.normal);
        let height = (lowest - plate.center).dot(plate.normal);
        let wall_point = lowest - plate.normal * height;
        if height < 0.0
            && radial_of(lowest - plate.center).length() >= plate.orifice_radius
            && (plate.orifice_radius == 0.0
                || shape.shape_function(pose, wall_point) <= PLATE_FACE_REACH_TOLERANCE)
        {
            visit(PlateContact {
                feature: PlateFeature::Face,
                geometry: flat_wall_geometry(
                    shape,
                    pose,
                    lowest,
                    wall_point,
                    -plate.normal,
                    -height,
                    0,
                ),
            });
        }
    }
    if plate.orifice_radius > 0.0 {
        rim_contacts(shape, pose, plate, |rim| {
            visit(PlateContact {
                feature: PlateFeature::Rim,
                geometry: rim,
            })
        });
    }
}

/// Signed depth of a body-frame point inside the ellipsoid (positive inside) and the
/// nearest surface point. The nearest point is `x_k = a_k^2 p_k / (a_k^2 + t)` with `t`
/// the root of `sum (a_k p_k / (a_k^2 + t))^2 = 1` on `t > -a_min^2`, where that
/// function decreases strictly (Eberly, "Distance from a point to an ellipse, an
/// ellipsoid, or a hyperellipsoid", 2013); safeguarded Newton on the bracket.
pub fn nearest_surface_point(semi_axes: DVec3, p: DVec3) -> (DVec3, f64, u32) {
    let a2 = semi_axes * semi_axes;
    let a_min2 = a2.min_element();
    let h = |t: f64| {
        let r = semi_axes * p / (a2 + DVec3::splat(t));
        r.length_squared() - 1.0
    };
    let inside = (p * p / a2).element_sum() < 1.0;
    let (mut lo, mut hi) = if inside {
        (-a_min2, 0.0)
    } else {
        (0.0, semi_axes.max_element() * p.length())
    };
    let mut t = if inside { 0.5 * lo } else { 0.5 * hi };
    let mut iterations = 0;
    for _ in 0..200 {
        iterations += 1;
        let value = h(t);
        if value > 0.0 {
            lo = t;
        } else {
            hi = t;
        }
        let r = semi_axes * p / (a2 + DVec3::splat(t));
        let slope = -2.0 * (r * r / (a2 + DVec3::splat(t))).element_sum();
        let newton = t - value / slope;
        let next = if newton > lo && newton < hi && newton.is_finite() {
            newton
        } else {
            0.5 * (lo + hi)
        };
        let done = (next - t).abs() <= 1e-15 * (a_min2 + t.abs()) || hi - lo <= 1e-16 * a_min2;
        t = next;
        if done {
            break;
        }
    }
    let mut x = a2 * p / (a2 + DVec3::splat(t));
    if inside && ((x * x / a2).element_sum() - 1.0).abs() > 1e-9 {
        x = medial_nearest_point(semi_axes, p);
    }
    let distance = (x - p).length();
    (x, if inside { distance } else { -distance }, iterations)
}

/// Hard case of [`nearest_surface_point`]: the point lies on the medial set of the
/// shortest axes (`p_k = 0` there) and the root function stays below zero at the pole
/// `t = -a_min^2`. The nearest point then keeps `t = -a_min^2` and takes its remaining
/// length along the shortest axes.
fn medial_nearest_point(semi_axes: DVec3, p: DVec3) -> DVec3 {
    let a2 = semi_axes * semi_axes;
    let a_min2 = a2.min_element();
    let mut x = DVec3::ZERO;
    let mut used = 0.0;
    let mut shortest = Vec::new();
    for k in 0..3 {
        if a2[k] > a_min2 {
            x[k] = a2[k] * p[k] / (a2[k] - a_min2);
            used += x[k] * x[k] / a2[k];
        } else {
            shortest.push(k);
        }
    }
    let spare = semi_axes[shortest[0]] * (1.0 - used).max(0.0).sqrt();
    let mut dir = DVec3::ZERO;
    for &k in &shortest {
        dir[k] = p[k];
    }
    if dir.length_squared() == 0.0 {
        dir[shortest[0]] = 1.0;
    }
    x + dir.normalize() * spare
}

/// Rim points remembered to drop duplicate contacts (two samples converging on one
/// point); a real rim has at most two arcs, so this is ample.
const RIM_SEEN: usize = 8;

/// The rim contacts (see [`plate_contacts`]), each passed to `visit`; allocates nothing.
fn rim_contacts(
    shape: &Ellipsoid,
    pose: &Pose,
    plate: &Plate,
    mut visit: impl FnMut(ContactGeometry),
) {
    let mut seen = [DVec3::ZERO; RIM_SEEN];
    let mut seen_count = 0;
    let radius = plate.orifice_radius;
    let (ex, ey) = tangent_basis(plate.normal);
    let offset = pose.center - plate.center;
    let axial = offset.dot(plate.normal);
    let radial = offset - plate.normal * axial;
    let rho = radial.length();
    let reach = shape.bounding_radius();
    // Angular window of the rim inside the bounding sphere:
    // |p(phi) - c|^2 <= r_b^2  <=>  cos(phi - phi_c) >= kappa.
    let kappa = if rho > 0.0 {
        (radius * radius + rho * rho + axial * axial - reach * reach) / (2.0 * radius * rho)
    } else if radius * radius + axial * axial < reach * reach {
        -2.0
    } else {
        2.0
    };
    if kappa >= 1.0 {
        return;
    }
    let phi_c = radial.dot(ey).atan2(radial.dot(ex));
    let half_width = if kappa <= -1.0 {
        std::f64::consts::PI
    } else {
        kappa.acos()
    };
    let inv_rot = pose.orientation.inverse();
    let w = inv_rot * (plate.center - pose.center);
    let u = inv_rot * ex * radius;
    let v = inv_rot * ey * radius;
    let inv_a2 = shape.inverse_square_axes();
    let rim_body = |phi: f64| w + u * phi.cos() + v * phi.sin();
    let potential = |phi: f64| {
        let p = rim_body(phi);
        (p * p * inv_a2).element_sum() - 1.0
    };
    let potential_slope = |phi: f64| {
        let p = rim_body(phi);
        let dp = -u * phi.sin() + v * phi.cos();
        2.0 * (p * dp * inv_a2).element_sum()
    };
    // Signed depth slope along the rim: d depth / d phi = -n(s) . dp/dphi.
    let depth_slope = |phi: f64| {
        let (s, _, _) = nearest_surface_point(shape.semi_axes, rim_body(phi));
        let n = (s * inv_a2).normalize();
        -n.dot(-u * phi.sin() + v * phi.cos())
    };
    const SAMPLES: usize = 48;
    let start = phi_c - half_width;
    let step = 2.0 * half_width / SAMPLES as f64;
    let samples: [f64; SAMPLES + 1] = std::array::from_fn(|k| potential(start + step * k as f64));
    let mut iterations = SAMPLES as u32 + 1;
    for k in 0..=SAMPLES {
        let left = if k == 0 {
            f64::INFINITY
        } else {
            samples[k - 1]
        };
        let right = if k == SAMPLES {
            f64::INFINITY
        } else {
            samples[k + 1]
        };
        if !(samples[k] <= left && samples[k] < right) {
            continue;
        }
        // Refine the local minimum of the potential, then climb to the depth maximum.
        let lo = start + step * (k as f64 - 1.0);
        let hi = start + step * (k as f64 + 1.0);
        let (phi_min, its) = bracketed_root(&potential_slope, lo, hi, 1e-14);
        iterations += its;
        if !(potential(phi_min) < 0.0) {
            continue;
        }
        // Bracket the depth slope's sign change outwards from the potential minimum.
        let mut left_phi = phi_min;
        let mut right_phi = phi_min;
        let mut widen = step * 0.25;
        for _ in 0..60 {
            if depth_slope(left_phi) > 0.0 {
                break;
            }
            left_phi -= widen;
            widen *= 1.5;
            iterations += 1;
        }
        widen = step * 0.25;
        for _ in 0..60 {
            if depth_slope(right_phi) < 0.0 {
                break;
            }
            right_phi += widen;
            widen *= 1.5;
            iterations += 1;
        }
        let (phi_star, its) = bracketed_root(&depth_slope, left_phi, right_phi, 1e-14);
        iterations += its;
        let p_body = rim_body(phi_star);
        let (s_body, depth, its) = nearest_surface_point(shape.semi_axes, p_body);
        iterations += its;
        if !(depth > 0.0) {
            continue;
        }
        let normal = pose.orientation * (s_body * inv_a2).normalize();
        let rim_point = pose.to_world(p_body);
        let rim_radial = {
            let r = rim_point - plate.center;
            (r - plate.normal * r.dot(plate.normal)).normalize()
        };
        if normal.dot(rim_radial) <= 0.0 {
            continue;
        }
        let deepest = pose.to_world(s_body);
        let mut geometry =
            flat_wall_geometry(shape, pose, deepest, rim_point, normal, depth, iterations);
        geometry.iterations = iterations;
        if seen[..seen_count]
            .iter()
            .all(|p| (*p - rim_point).length() > 1e-9 * reach)
        {
            if seen_count < RIM_SEEN {
                seen[seen_count] = rim_point;
                seen_count += 1;
            }
            visit(geometry);
        }
    }
}

/// Root of `f` on `[lo, hi]` where `f(lo)` and `f(hi)` differ in sign (or the endpoint
/// nearer zero when they do not), by the Illinois variant of regula falsi: superlinear
/// and never leaves the bracket.
fn bracketed_root(f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64, tolerance: f64) -> (f64, u32) {
    let mut f_lo = f(lo);
    let mut f_hi = f(hi);
    let mut iterations = 2;
    if f_lo == 0.0 {
        return (lo, iterations);
    }
    if f_hi == 0.0 || f_lo.signum() == f_hi.signum() {
        return (if f_lo.abs() < f_hi.abs() { lo } else { hi }, iterations);
    }
    let mut side = 0i8;
    let mut x = 0.5 * (lo + hi);
    for _ in 0..200 {
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
        if !(x > lo.min(hi) && x < lo.max(hi)) {
            x = 0.5 * (lo + hi);
        }
        let fx = f(x);
        iterations += 1;
        if fx == 0.0 || (hi - lo).abs() <= tolerance {
            break;
        }
        if fx.signum() == f_hi.signum() {
            hi = x;
            f_hi = fx;
            if side == -1 {
                f_lo *= 0.5;
            }
            side = -1;
        } else {
            lo = x;
            f_lo = fx;
            if side == 1 {
                f_hi *= 0.5;
            }
            side = 1;
        }
    }
    (x, iterations)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn nearest_point_on_sphere_and_ellipsoid() {
        let (x, d, _) = nearest_surface_point(DVec3::splat(2.0), DVec3::new(0.5, 0.0, 0.0));
        assert!((x - DVec3::new(2.0, 0.0, 0.0)).length() < 1e-14 && (d - 1.5).abs() < 1e-14);
        let axes = DVec3::new(3.0, 2.0, 1.0);
        let p = DVec3::new(0.7, -0.4, 0.3);
        let (x, d, _) = nearest_surface_point(axes, p);
        assert!(((x * x / (axes * axes)).element_sum() - 1.0).abs() < 1e-13);
        // The offset is along the surface normal, and no sampled surface point is nearer.
        let n = (x / (axes * axes)).normalize();
        assert!((x - p).normalize().cross(n).length() < 1e-10);
        let mut best = f64::INFINITY;
        for i in 0..300 {
            for j in 0..150 {
                let th = std::f64::consts::PI * (j as f64 + 0.5) / 150.0;
                let ph = 2.0 * std::f64::consts::PI * i as f64 / 300.0;
                let s = axes * DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                best = best.min((s - p).length());
            }
        }
        assert!(d <= best + 1e-12 && d > best - 1e-3);
        // Outside points get negative depth.
        let (_, d_out, _) = nearest_surface_point(axes, DVec3::new(0.0, 0.0, 1.5));
        assert!((d_out + 0.5).abs() < 1e-13);
    }

    #[test]
    fn plane_contact_of_tilted_ellipsoid() {
        let e = Ellipsoid::new(DVec3::new(0.003, 0.002, 0.001));
        let q = DQuat::from_rotation_y(0.4);
        let pose = Pose::new(DVec3::new(0.0, 0.0, 0.0012), q);
        let plane = Plane {
            point: DVec3::ZERO,
            normal: DVec3::Z,
        };
        let g = plane_contact(&e, &pose, &plane);
        // Support height of a tilted ellipsoid along z: sqrt(z^T S z).
        let s = e.support_matrix(&pose);
        let reach = (DVec3::Z.dot(s * DVec3::Z)).sqrt();
        assert!(g.in_contact);
        assert!((g.overlap - (reach - 0.0012)).abs() < 1e-16);
        assert!((g.normal + DVec3::Z).length() < 1e-15);
    }
}
