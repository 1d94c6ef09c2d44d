//! Wall contact geometry: cylinder inside (deepest point = largest radial distance),
//! and the flat bottom plate with its orifice rim (no contact over the hole; a force
//! that does not jump when a particle slides over the rim).

mod common;

use common::Rng;
use ellipdem::contact::geometry::SolverSettings;
use ellipdem::contact::walls::{cylinder_contact, plate_contacts, Cylinder, Plate, PlateFeature};
use ellipdem::contact::OverlapDefinition;
use ellipdem::shape::{Ellipsoid, Pose};
use glam::{DQuat, DVec3};

const REF: SolverSettings = SolverSettings::REFERENCE;

fn hopper_wall() -> Cylinder {
    Cylinder {
        axis_point: DVec3::ZERO,
        axis: DVec3::Z,
        radius: 0.15,
    }
}

#[test]
fn sphere_in_cylinder_matches_closed_form() {
    let cyl = hopper_wall();
    let r = 0.005;
    for overlap in [1e-9, 1e-6, 1e-4, 5e-4] {
        let c = DVec3::new(0.15 - r + overlap, 0.0, 0.3);
        let pose = Pose::new(c, DQuat::from_rotation_y(0.3));
        let (g, _) = cylinder_contact(
            &Ellipsoid::sphere(r),
            &pose,
            &cyl,
            None,
            OverlapDefinition::Projected,
            &REF,
        );
        assert!(g.in_contact);
        assert!(
            (g.overlap - overlap).abs() < 1e-12 * r,
            "{} vs {overlap}",
            g.overlap
        );
        assert!((g.normal - DVec3::X).length() < 1e-9);
        // Hertz with principal radii r (axial) and 1/(1/r - 1/R) (hoop).
        let expect = (r / (1.0 / r - 1.0 / 0.15)).sqrt();
        assert!((g.reduced_radius / expect - 1.0).abs() < 1e-10);
    }
}

/// Random ellipsoids poking out of the cylinder: the deepest point is the sampled
/// surface point of largest radial distance (to sampling resolution), and the
/// overlap equals its excess over the radius.
#[test]
fn cylinder_deepest_point_is_farthest_from_axis() {
    let mut rng = Rng(3);
    let cyl = hopper_wall();
    for _ in 0..200 {
        let axes = DVec3::new(
            rng.range(1e-3, 8e-3),
            rng.range(1e-3, 8e-3),
            rng.range(1e-3, 8e-3),
        );
        let shape = Ellipsoid::new(axes);
        let q = rng.rotation();
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let dir = DVec3::new(phi.cos(), phi.sin(), 0.0);
        let probe = Pose::new(DVec3::ZERO, q);
        let reach = shape.support_point(&probe, dir).dot(dir);
        let push = rng.range(1e-6, 0.05) * axes.min_element();
        let pose = Pose::new(dir * (0.15 - reach + push) + DVec3::Z * 0.2, q);
        let (g, _) = cylinder_contact(
            &shape,
            &pose,
            &cyl,
            None,
            OverlapDefinition::Projected,
            &REF,
        );
        assert!(g.in_contact && g.converged);
        let mut best = f64::MIN;
        for i in 0..200 {
            for j in 0..100 {
                let th = std::f64::consts::PI * (j as f64 + 0.5) / 100.0;
                let ph = std::f64::consts::TAU * i as f64 / 200.0;
                let s = pose.to_world(
                    axes * DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()),
                );
                best = best.max(s.truncate().length());
            }
        }
        let deepest_r = g.deepest_i.truncate().length();
        assert!(
            deepest_r >= best - 1e-15,
            "solver {deepest_r} below sampled {best}"
        );
        assert!(deepest_r - best < 2e-3 * axes.max_element());
        assert!((g.overlap - (deepest_r - 0.15)).abs() < 1e-12 * axes.max_element());
    }
}

fn plate(orifice_radius: f64) -> Plate {
    Plate {
        center: DVec3::ZERO,
        normal: DVec3::Z,
        orifice_radius,
    }
}

/// Hertz normal force vector (N) summed over all plate contacts (E* = 1e9).
fn plate_force(shape: &Ellipsoid, pose: &Pose, p: &Plate) -> (DVec3, usize) {
    let contacts = plate_contacts(shape, pose, p);
    let f = contacts
        .iter()
        .map(|c| {
            let g = &c.geometry;
            -g.normal * (4.0 / 3.0 * 1e9 * g.reduced_radius.sqrt() * g.overlap.powf(1.5))
        })
        .sum();
    (f, contacts.len())
}

#[test]
fn particle_over_the_hole_does_not_touch_the_plate() {
    let p = plate(0.02);
    let shape = Ellipsoid::spheroid(0.01, 2.0);
    // Lowest point 2 mm below the plate, well inside the hole.
    for q in [
        DQuat::IDENTITY,
        DQuat::from_rotation_x(1.0),
        DQuat::from_rotation_y(0.4),
    ] {
        let probe = Pose::new(DVec3::ZERO, q);
        let low = shape.support_point(&probe, -DVec3::Z).z;
        let pose = Pose::new(DVec3::new(0.003, -0.002, -low - 0.002), q);
        assert!(plate_contacts(&shape, &pose, &p).is_empty());
    }
    // Closed orifice: the same particle rests on the face.
    let closed = plate(0.0);
    let pose = Pose::new(
        DVec3::new(0.003, 0.0, shape.semi_axes.z - 1e-4),
        DQuat::IDENTITY,
    );
    let c = plate_contacts(&shape, &pose, &closed);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].feature, PlateFeature::Face);
}

/// A sphere at the rim: depth = r - distance from its centre to the rim circle,
/// normal along that line.
#[test]
fn sphere_on_rim_matches_closed_form() {
    let p = plate(0.02);
    let r = 0.005;
    for (rho, z) in [(0.018, 0.004), (0.017, 0.0025), (0.0195, 0.0049)] {
        let pose = Pose::new(DVec3::new(rho, 0.0, z), DQuat::IDENTITY);
        let contacts = plate_contacts(&Ellipsoid::sphere(r), &pose, &p);
        assert_eq!(contacts.len(), 1, "rho {rho} z {z}");
        let g = contacts[0].geometry;
        assert_eq!(contacts[0].feature, PlateFeature::Rim);
        let to_rim = DVec3::new(0.02 - rho, 0.0, -z);
        assert!(
            (g.overlap - (r - to_rim.length())).abs() < 1e-12,
            "{}",
            g.overlap
        );
        assert!((g.normal - to_rim.normalize()).length() < 1e-9);
    }
}

/// Sliding over the rim: at the point where the lowest point crosses the rim radius
/// the face contact hands over to the rim contact with the same force (relative jump
/// below 1e-6 across a 1e-11 m step), for a sphere and tilted spheroids.
#[test]
fn force_is_continuous_across_the_rim() {
    let p = plate(0.02);
    let mut rng = Rng(17);
    for case in 0..40 {
        let shape = if case == 0 {
            Ellipsoid::sphere(0.005)
        } else {
            Ellipsoid::spheroid(0.01, (rng.range(0.2f64.ln(), 5f64.ln())).exp())
        };
        let q = if case == 0 {
            DQuat::IDENTITY
        } else {
            rng.rotation()
        };
        let probe = Pose::new(DVec3::ZERO, q);
        let low = shape.support_point(&probe, -DVec3::Z);
        let depth = rng.range(1e-5, 0.03) * shape.semi_axes.min_element();
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let radial = DVec3::new(phi.cos(), phi.sin(), 0.0);
        // Centre placed so that the lowest point sits at radius s along `radial`.
        let at = |s: f64| {
            let lowest_xy = radial * s;
            Pose::new(
                DVec3::new(lowest_xy.x - low.x, lowest_xy.y - low.y, -low.z - depth),
                q,
            )
        };
        let eps = 1e-11;
        let (inside, _) = plate_force(&shape, &at(0.02 - eps), &p);
        let (outside, n_out) = plate_force(&shape, &at(0.02 + eps), &p);
        let (far, _) = plate_force(&shape, &at(0.03), &p);
        assert!(n_out >= 1);
        let scale = far.length();
        assert!(
            (inside - outside).length() <= 1e-6 * scale,
            "case {case}: rim {inside:?} vs face {outside:?} (face far out {far:?})"
        );
        // Over the hole far inside, nothing touches unless the particle reaches the rim.
        let (deep_in, _) = plate_force(&shape, &at(0.0), &p);
        assert!(deep_in.length() < 1e-9 * scale || shape.bounding_radius() > 0.018);
    }
}

/// A prolate particle lying tangentially just inside the rim with both ends over the
/// plate touches the rim at two points, symmetric about its middle.
#[test]
fn long_particle_across_the_rim_touches_twice() {
    let p = plate(0.02);
    let shape = Ellipsoid::new(DVec3::new(0.002, 0.002, 0.012));
    // Long axis along y, centre at x = 17.8 mm, lowest point 1 mm below the plate: the
    // slice through the plate spans x up to 19.53 mm at y = 0 (over the hole) and
    // reaches radius 20 mm only towards its ends (y ~ +-8 mm).
    let q = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    let pose = Pose::new(DVec3::new(0.0178, 0.0, 0.001), q);
    let contacts = plate_contacts(&shape, &pose, &p);
    let rims: Vec<_> = contacts
        .iter()
        .filter(|c| c.feature == PlateFeature::Rim)
        .collect();
    assert_eq!(rims.len(), 2, "{contacts:?}");
    let (a, b) = (rims[0].geometry, rims[1].geometry);
    assert!((a.overlap - b.overlap).abs() < 1e-12);
    assert!((a.point.y + b.point.y).abs() < 1e-9);
    assert!(contacts.iter().all(|c| c.feature != PlateFeature::Face));
}

/// An AR 3 prolate passing through the orifice near its edge, tilted 41 degrees, its
/// lower tip 4 mm beneath the plate while its slice through the plane is still inside
/// the hole (from an AR 3 hopper run that stopped as "unstable" with a 4 mm face
/// overlap appearing in one step). The plate has no thickness: moved outward in steps of
/// 1 um, the particle touches nothing until its slice reaches the rim, and then the rim
/// contact starts small, though the tip is beyond R0 all along. A particle resting on
/// the face with the same tilt keeps its face contact.
#[test]
fn tip_beneath_the_plate_through_the_hole_touches_nothing() {
    let p = plate(0.018);
    let shape = Ellipsoid::spheroid(0.006, 3.0);
    let axis = DVec3::new(0.610, -0.261, 0.748).normalize();
    let q = DQuat::from_rotation_arc(DVec3::Z, axis);
    let start = DVec3::new(-0.0146, 0.00095, 0.00083);
    let mut tip_beyond = 0;
    let mut first = None;
    for k in 0..2000 {
        let pose = Pose::new(start - DVec3::X * (k as f64 * 1e-6), q);
        let low = shape.support_point(&pose, -DVec3::Z);
        assert!(low.z < -0.003);
        let contacts = plate_contacts(&shape, &pose, &p);
        assert!(
            contacts.iter().all(|c| c.feature != PlateFeature::Face),
            "step {k}: {contacts:?}"
        );
        if let Some(c) = contacts.first() {
            first = Some((k, *c));
            break;
        }
        if low.truncate().length() > 0.018 {
            tip_beyond += 1;
        }
    }
    assert!(
        tip_beyond > 50,
        "the tip was beneath the plate beyond R0 for {tip_beyond} steps"
    );
    let (k, c) = first.expect("the rim is reached");
    assert_eq!(c.feature, PlateFeature::Rim, "step {k}: {c:?}");
    assert!(c.geometry.overlap < 1e-5, "step {k}: {c:?}");
    // The same tilt resting on the face, 0.1 mm deep: a face contact of that depth.
    let low0 = shape.support_point(&Pose::new(DVec3::ZERO, q), -DVec3::Z);
    let resting = Pose::new(DVec3::new(0.03 - low0.x, -low0.y, -low0.z - 1e-4), q);
    let c = plate_contacts(&shape, &resting, &p);
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].feature, PlateFeature::Face);
    assert!((c[0].geometry.overlap - 1e-4).abs() < 1e-12);
}
