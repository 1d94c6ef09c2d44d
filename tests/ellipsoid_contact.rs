//! Contact geometry of ellipsoid pairs (docs/PHYSICS.md §2): sphere special
//! case, swap symmetry, rigid-motion invariance, analytic coaxial overlaps from 1e-6
//! to 10% of the minor axis, and 1e5 random pairs with AR 0.2–5.

mod common;

use common::Rng;
use ellipdem::contact::geometry::{warm_multiplier, Quadric, SolverSettings, WarmPoint};
use ellipdem::contact::{
    ellipsoid_pair, lagrange_residual, pair_contact, pair_deepest_points, reduced_radius,
    sphere_pair, ContactGeometry, OverlapDefinition,
};
use ellipdem::shape::{Ellipsoid, Pose};
use glam::{DQuat, DVec3};

const REF: SolverSettings = SolverSettings::REFERENCE;

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

#[test]
fn ellipsoid_path_on_spheres_equals_sphere_formula() {
    let mut rng = Rng(1);
    for _ in 0..200 {
        let (ri, rj) = (rng.range(1e-3, 5e-3), rng.range(1e-3, 5e-3));
        let dir = rng.unit_vector();
        let overlap = rng.range(1e-6, 0.1) * ri.min(rj);
        let pi = Pose::new(DVec3::new(0.1, -0.2, 0.3), rng.rotation());
        let pj = Pose::new(pi.center + dir * (ri + rj - overlap), rng.rotation());
        let (si, sj) = (Ellipsoid::sphere(ri), Ellipsoid::sphere(rj));
        let exact = sphere_pair(ri, &pi, rj, &pj);
        for def in [
            OverlapDefinition::Projected,
            OverlapDefinition::DeepestDistance,
        ] {
            let (g, _) = ellipsoid_pair(&si, &pi, &sj, &pj, None, def, &REF);
            assert!(g.in_contact && g.converged);
            assert!(
                (g.overlap - exact.overlap).abs() < 1e-10 * ri.max(rj),
                "{def:?}"
            );
            assert!(angle(g.normal, exact.normal) < 1e-8);
            assert!((g.point - exact.point).length() < 1e-10 * ri.max(rj));
            assert!((g.reduced_radius / exact.reduced_radius - 1.0).abs() < 1e-10);
        }
    }
}

fn random_spheroid(rng: &mut Rng) -> Ellipsoid {
    let ar = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    Ellipsoid::spheroid(rng.range(2e-3, 1.2e-2), ar)
}

fn random_ellipsoid(rng: &mut Rng) -> Ellipsoid {
    // Triaxial with every ratio between 0.2 and 5 of the first axis.
    let a = rng.range(1e-3, 6e-3);
    let r1 = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    let r2 = (rng.range(0.2f64.ln(), 5f64.ln())).exp();
    let max = 1f64.max(r1).max(r2);
    let min = 1f64.min(r1).min(r2);
    if max / min > 5.0 {
        return Ellipsoid::new(DVec3::new(a, a * r1.sqrt(), a / r2.sqrt().max(1.0)));
    }
    Ellipsoid::new(DVec3::new(a, a * r1, a * r2))
}

/// Two bodies touching at a random surface point of `i` with common normal `n`,
/// then pushed together by `push` along `n`.
fn tangent_pair(rng: &mut Rng, si: &Ellipsoid, sj: &Ellipsoid, push: f64) -> (Pose, Pose) {
    let pi = Pose::new(
        DVec3::new(
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
            rng.range(0.0, 0.3),
        ),
        rng.rotation(),
    );
    let n = rng.unit_vector();
    let touch_i = si.support_point(&pi, n);
    let qj = rng.rotation();
    let offset_j = sj.support_point(&Pose::new(DVec3::ZERO, qj), -n);
    let pj = Pose::new(touch_i - offset_j - n * push, qj);
    (pi, pj)
}

/// Two random triaxial bodies touching (`tangent_pair`), pushed together by a random
/// fraction from `min_push` to 5% of the smaller minor semi-axis; with that fraction.
fn pushed_triaxial_pair(rng: &mut Rng, min_push: f64) -> (Ellipsoid, Ellipsoid, Pose, Pose, f64) {
    let (si, sj) = (random_ellipsoid(rng), random_ellipsoid(rng));
    let minor = si.semi_axes.min_element().min(sj.semi_axes.min_element());
    let fraction = rng.range(min_push, 0.05);
    let (pi, pj) = tangent_pair(rng, &si, &sj, fraction * minor);
    (si, sj, pi, pj, fraction)
}

/// Coaxial pairs with a principal axis along the centre line: the deepest points are
/// the axis tips, so delta = a_i + a_j - d exactly, the normal is the axis and the
/// contact point is the midpoint of the tips, for overlaps from 1e-6 to 10% of the
/// minor axis. Gates: overlap and contact point within 1e-10 of the particle size,
/// normal within 1e-8 rad, under a random rigid motion of the whole pair.
#[test]
fn coaxial_pairs_match_closed_form_across_overlap_range() {
    let mut rng = Rng(7);
    for _ in 0..300 {
        let si = random_ellipsoid(&mut rng);
        let sj = random_ellipsoid(&mut rng);
        // Both turned about the x axis by a random angle: x stays a principal axis.
        let (qi, qj) = (
            DQuat::from_rotation_x(rng.range(0.0, std::f64::consts::TAU)),
            DQuat::from_rotation_x(rng.range(0.0, std::f64::consts::TAU)),
        );
        let minor = si.semi_axes.min_element().min(sj.semi_axes.min_element());
        let size = si.bounding_radius().max(sj.bounding_radius());
        let motion = rng.rotation();
        let shift = DVec3::new(
            rng.range(-0.2, 0.2),
            rng.range(-0.2, 0.2),
            rng.range(0.0, 0.4),
        );
        let reduced_radius = coaxial_reduced_radius(&si, qi, &sj, qj);
        for frac in [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 5e-2, 0.1] {
            let delta = frac * minor;
            let d = si.semi_axes.x + sj.semi_axes.x - delta;
            let pi = Pose::new(shift, motion * qi);
            let pj = Pose::new(shift + motion * (DVec3::X * d), motion * qj);
            for def in [
                OverlapDefinition::Projected,
                OverlapDefinition::DeepestDistance,
            ] {
                let (g, _) = pair_contact(&si, &pi, &sj, &pj, None, def, &REF);
                assert!(g.in_contact && g.converged, "frac {frac}");
                assert!(
                    (g.overlap - delta).abs() < 1e-10 * size,
                    "frac {frac}: {} vs {delta}",
                    g.overlap
                );
                assert!(angle(g.normal, motion * DVec3::X) < 1e-8, "frac {frac}");
                let tip_i = shift + motion * (DVec3::X * si.semi_axes.x);
                let tip_j = shift + motion * (DVec3::X * (d - sj.semi_axes.x));
                assert!(
                    (g.point - 0.5 * (tip_i + tip_j)).length() < 1e-10 * size,
                    "frac {frac}"
                );
                // The tip's curvatures are the closed form's exactly; 1e-9 leaves the
                // solver's last-place noise in the deepest points ample room.
                assert!(
                    (g.reduced_radius / reduced_radius - 1.0).abs() < 1e-9,
                    "frac {frac}: {} vs {reduced_radius}",
                    g.reduced_radius
                );
            }
        }
    }
}

/// Hertz `R*` of two ellipsoids touching at their x tips, each turned about x by its
/// quaternion: at a tip the curvatures along the body's y and z axes are `a_x/a_y^2`
/// and `a_x/a_z^2` (Johnson, Contact Mechanics §4.1); turned into the common y-z plane
/// and summed, `R* = 1/sqrt(det K)`.
fn coaxial_reduced_radius(si: &Ellipsoid, qi: DQuat, sj: &Ellipsoid, qj: DQuat) -> f64 {
    let tensor = |s: &Ellipsoid, q: DQuat| {
        let a = s.semi_axes;
        let (p, r) = (a.x / (a.y * a.y), a.x / (a.z * a.z));
        // The body's y axis in the world's y-z plane.
        let y = q * DVec3::Y;
        let (c, sn) = (y.y, y.z);
        [
            p * c * c + r * sn * sn,
            (p - r) * c * sn,
            p * sn * sn + r * c * c,
        ]
    };
    let (ki, kj) = (tensor(si, qi), tensor(sj, qj));
    let k = [ki[0] + kj[0], ki[1] + kj[1], ki[2] + kj[2]];
    1.0 / (k[0] * k[2] - k[1] * k[1]).sqrt()
}

/// The pair's `R*` (`pair_reduced_radius`, from the shape operators on the contact
/// plane) agrees with Johnson's form from each body's principal curvatures at its own
/// deepest point and the angle between them (`reduced_radius`), an independent route
/// through two eigen-decompositions, on 20 000 random triaxial pairs. At an overlap the
/// bodies' tangent planes tilt from the contact plane, and the two forms answer the
/// tilt differently at second order: the gate is `1e-9 + 0.5 (delta/a_min)^2` relative
/// (measured: at most `0.24 (delta/a_min)^2`, and 2.4e-10 below `delta = 1e-4 a_min`).
#[test]
fn pair_reduced_radius_equals_johnsons_principal_curvature_form() {
    let mut rng = Rng(17);
    for _ in 0..20_000 {
        let (si, sj, pi, pj, push_fraction) = pushed_triaxial_pair(&mut rng, 1e-6);
        let (g, _) = pair_contact(&si, &pi, &sj, &pj, None, OverlapDefinition::Projected, &REF);
        assert!(g.in_contact && g.converged);
        let ci = si.principal_curvatures(&pi, g.deepest_i);
        let cj = sj.principal_curvatures(&pj, g.deepest_j);
        let johnson = reduced_radius(&ci, &cj, g.normal);
        let gate = 1e-9 + 0.5 * push_fraction.powi(2);
        assert!(
            (g.reduced_radius / johnson - 1.0).abs() < gate,
            "{} vs {johnson} at a push of {push_fraction:e} of the minor axis",
            g.reduced_radius
        );
    }
}

#[test]
fn swapping_bodies_flips_normal_keeps_overlap() {
    let mut rng = Rng(11);
    for _ in 0..2000 {
        let (si, sj) = (random_spheroid(&mut rng), random_spheroid(&mut rng));
        let push =
            rng.range(1e-6, 0.05) * si.semi_axes.min_element().min(sj.semi_axes.min_element());
        let (pi, pj) = tangent_pair(&mut rng, &si, &sj, push);
        let (a, _) = pair_contact(&si, &pi, &sj, &pj, None, OverlapDefinition::Projected, &REF);
        let (b, _) = pair_contact(&sj, &pj, &si, &pi, None, OverlapDefinition::Projected, &REF);
        assert!(a.in_contact && b.in_contact);
        // Each deepest point is solved relative to its own centre with exactly negated
        // offsets, so the mirror is bitwise.
        assert_eq!(a.overlap, b.overlap);
        assert_eq!(a.normal, -b.normal);
        assert_eq!(a.deepest_i, b.deepest_j);
        assert_eq!(a.reduced_radius, b.reduced_radius);
    }
}

#[test]
fn rigid_motion_of_both_bodies_changes_nothing() {
    let mut rng = Rng(13);
    for _ in 0..2000 {
        let (si, sj, pi, pj, _) = pushed_triaxial_pair(&mut rng, 1e-5);
        let rot = rng.rotation();
        let shift = rng.unit_vector() * rng.range(0.0, 0.3);
        let moved = |p: &Pose| Pose::new(rot * p.center + shift, rot * p.orientation);
        let (a, _) = pair_contact(&si, &pi, &sj, &pj, None, OverlapDefinition::Projected, &REF);
        let (b, _) = pair_contact(
            &si,
            &moved(&pi),
            &sj,
            &moved(&pj),
            None,
            OverlapDefinition::Projected,
            &REF,
        );
        let size = si.bounding_radius().max(sj.bounding_radius());
        assert!(a.in_contact && b.in_contact);
        // Rounding of positions ~0.3 m in f64 is ~6e-17 m; 1e-10 of a 1e-3 m body is ample.
        assert!((a.overlap - b.overlap).abs() < 1e-10 * size);
        assert!(angle(rot * a.normal, b.normal) < 1e-8);
        assert!((rot * a.point + shift - b.point).length() < 1e-10 * size);
        assert!((a.reduced_radius / b.reduced_radius - 1.0).abs() < 1e-8);
    }
}

struct Stats {
    solves: u64,
    iterations: u64,
    max_iterations: u32,
    histogram: [u64; 8],
}

/// 1e5 random pairs, AR 0.2 to 5 (spheroids and triaxial), overlaps log-uniform from
/// 1e-6 to 5% of the minor axis: every solve converges, the Lagrange condition holds
/// at both deepest points (gradients antiparallel to 1e-9 rad), each deepest point
/// lies on its surface and inside the other body, and a warm start from a perturbed
/// point lands on the same answer: with a perturbed multiplier (the CPU's warm start) and
/// with the multiplier estimated at the point (`warm_multiplier`, the GPU's). Prints
/// iteration statistics.
#[test]
fn hundred_thousand_random_pairs_converge() {
    let mut rng = Rng(2026);
    let mut cold = Stats {
        solves: 0,
        iterations: 0,
        max_iterations: 0,
        histogram: [0; 8],
    };
    let mut warm_stats = Stats {
        solves: 0,
        iterations: 0,
        max_iterations: 0,
        histogram: [0; 8],
    };
    let mut estimated_stats = Stats {
        solves: 0,
        iterations: 0,
        max_iterations: 0,
        histogram: [0; 8],
    };
    let record = |s: &mut Stats, it: u32| {
        s.solves += 1;
        s.iterations += it as u64;
        s.max_iterations = s.max_iterations.max(it);
        s.histogram[(it as usize / 4).min(7)] += 1;
    };
    for k in 0..100_000 {
        let (si, sj) = if k % 2 == 0 {
            (random_spheroid(&mut rng), random_spheroid(&mut rng))
        } else {
            (random_ellipsoid(&mut rng), random_ellipsoid(&mut rng))
        };
        let minor = si.semi_axes.min_element().min(sj.semi_axes.min_element());
        let push = (rng.range(1e-6f64.ln(), 0.05f64.ln())).exp() * minor;
        let (pi, pj) = tangent_pair(&mut rng, &si, &sj, push);
        let (a, b) = pair_deepest_points(&si, &pi, &sj, &pj, None, &REF);
        for (p, shape, pose, other_shape, other_pose) in
            [(a, &si, &pi, &sj, &pj), (b, &sj, &pj, &si, &pi)]
        {
            assert!(p.converged && p.multiplier > 0.0, "pair {k}: {p:?}");
            record(&mut cold, p.iterations);
            let q_other = Quadric::ellipsoid(
                other_shape.shape_matrix(other_pose),
                other_pose.center - pose.center,
            );
            let residual = lagrange_residual(&shape.shape_matrix(pose), &q_other, p.offset);
            assert!(residual < 1e-9, "pair {k}: Lagrange residual {residual}");
            let on_surface = shape.shape_function(pose, pose.center + p.offset);
            assert!(on_surface.abs() < 1e-12, "pair {k}: F_i = {on_surface}");
            assert!(
                p.potential < 0.0,
                "pair {k}: deepest point not inside the other body"
            );
        }
        // Warm start from the answer perturbed by 1% of the body size, rotated into body frames.
        let perturb = |p: &ellipdem::contact::geometry::DeepestPoint,
                       pose: &Pose,
                       shape: &Ellipsoid,
                       rng: &mut Rng| {
            ellipdem::contact::geometry::WarmPoint {
                body_offset: pose.orientation.inverse()
                    * (p.offset + rng.unit_vector() * 0.01 * shape.bounding_radius()),
                multiplier: p.multiplier * rng.range(0.8, 1.2),
            }
        };
        let warm = ellipdem::contact::PairWarmStart {
            i: perturb(&a, &pi, &si, &mut rng),
            j: perturb(&b, &pj, &sj, &mut rng),
        };
        let (wa, wb) = pair_deepest_points(&si, &pi, &sj, &pj, Some(warm), &REF);
        for (w, c, size) in [(wa, a, si.bounding_radius()), (wb, b, sj.bounding_radius())] {
            record(&mut warm_stats, w.iterations);
            assert!(w.converged);
            assert!(
                (w.offset - c.offset).length() < 1e-10 * size,
                "pair {k}: warm and cold disagree"
            );
        }
        // The same points, each multiplier estimated where Newton starts.
        let estimated =
            |w: WarmPoint, shape: &Ellipsoid, pose: &Pose, other: (&Ellipsoid, &Pose)| {
                let quadric =
                    Quadric::ellipsoid(other.0.shape_matrix(other.1), other.1.center - pose.center);
                let start = pose.orientation * w.body_offset;
                WarmPoint {
                    multiplier: warm_multiplier(&shape.shape_matrix(pose), &quadric, start),
                    ..w
                }
            };
        let at_points = ellipdem::contact::PairWarmStart {
            i: estimated(warm.i, &si, &pi, (&sj, &pj)),
            j: estimated(warm.j, &sj, &pj, (&si, &pi)),
        };
        let (ea, eb) = pair_deepest_points(&si, &pi, &sj, &pj, Some(at_points), &REF);
        for (w, c, size) in [(ea, a, si.bounding_radius()), (eb, b, sj.bounding_radius())] {
            record(&mut estimated_stats, w.iterations);
            assert!(w.converged);
            assert!(
                (w.offset - c.offset).length() < 1e-10 * size,
                "pair {k}: warm (estimated multiplier) and cold disagree"
            );
        }
        // At the answer itself the estimate is the solved multiplier.
        for (p, shape, pose, other) in [(a, &si, &pi, (&sj, &pj)), (b, &sj, &pj, (&si, &pi))] {
            let at = WarmPoint {
                body_offset: pose.orientation.inverse() * p.offset,
                multiplier: 0.0,
            };
            let m = estimated(at, shape, pose, other).multiplier;
            assert!(
                (m - p.multiplier).abs() <= 1e-8 * p.multiplier,
                "pair {k}: estimate {m} against the solved multiplier {}",
                p.multiplier
            );
        }
    }
    for (name, s) in [
        ("cold (secular + Newton polish)", &cold),
        ("warm (Newton, 1% perturbed start)", &warm_stats),
        (
            "warm (Newton, 1% perturbed point, multiplier estimated there)",
            &estimated_stats,
        ),
    ] {
        eprintln!(
            "{name}: {} solves, mean {:.2} iterations, max {}, histogram by 4s {:?}",
            s.solves,
            s.iterations as f64 / s.solves as f64,
            s.max_iterations,
            s.histogram
        );
    }
}

/// Bodies far apart report no contact without solving; bodies whose bounding spheres
/// overlap but surfaces do not report no contact.
#[test]
fn separated_bodies_are_not_in_contact() {
    let mut rng = Rng(5);
    for _ in 0..2000 {
        let (si, sj) = (random_ellipsoid(&mut rng), random_ellipsoid(&mut rng));
        let gap = rng.range(1e-6, 0.5) * si.semi_axes.min_element();
        let (pi, pj) = tangent_pair(&mut rng, &si, &sj, -gap);
        let (g, _): (ContactGeometry, _) =
            pair_contact(&si, &pi, &sj, &pj, None, OverlapDefinition::Projected, &REF);
        assert!(!g.in_contact, "gap {gap}: {g:?}");
    }
}

/// Random pairs of spheroids and triaxial ellipsoids placed with a centre-line gap just
/// beyond `factor` times the orientation margin (docs/ENGINES.md, "Orientation
/// margin"), then moved as far as the skin criterion allows: each body's centre travels
/// `t` (towards the other or in a random direction) and it turns by `theta` about a
/// random axis, with `t + (a_max - a_min) theta = skin/2`. Returns the pairs tried and
/// how many the step's own centre-line test no longer finds separated.
fn margin_violations(factor: f64, trials: usize) -> (usize, usize) {
    use ellipdem::contact::PlacedEllipsoid;
    use ellipdem::contact::{center_line_gap, separated_along_center_line, BodyMatrices};
    use ellipdem::cpu::neighbours::orientation_margin;
    let mut rng = Rng(29);
    let (mut tried, mut violated) = (0, 0);
    for _ in 0..trials {
        let shape = |rng: &mut Rng| {
            let d = rng.range(2e-3, 6e-3);
            match (rng.next() * 3.0) as u32 {
                0 => Ellipsoid::spheroid(d, rng.range(1.2, 4.0)),
                1 => Ellipsoid::spheroid(d, rng.range(0.25, 0.8)),
                _ => Ellipsoid::new(DVec3::new(
                    0.5 * d,
                    rng.range(0.3, 0.9) * d,
                    rng.range(0.2, 1.2) * d,
                )),
            }
        };
        let (si, sj) = (shape(&mut rng), shape(&mut rng));
        let excess = |s: &Ellipsoid| s.bounding_radius() - s.semi_axes.min_element();
        let skin = rng.range(0.05, 0.4) * si.equivalent_diameter();
        let (qi, qj) = (rng.rotation(), rng.rotation());
        let u = rng.unit_vector();
        let pi = Pose::new(DVec3::ZERO, qi);
        // The distance at which the gap is `factor` times the margin, plus a little.
        let extent = |s: &Ellipsoid, q: DQuat| s.support_extent(q.inverse() * u);
        let h = extent(&si, qi) + extent(&sj, qj);
        let mut d = h + skin;
        for _ in 0..20 {
            let m = orientation_margin(skin, excess(&si), excess(&sj), d).unwrap_or(f64::MAX);
            d = h + factor * m * (1.0 + 1e-6) + 1e-9 * skin;
        }
        let pj = Pose::new(u * d, qj);
        let (distance, gap) = center_line_gap(&si, &pi, &sj, &pj);
        let Some(m) = orientation_margin(skin, excess(&si), excess(&sj), distance) else {
            continue;
        };
        if gap <= factor * m {
            continue;
        }
        tried += 1;
        let moved = |rng: &mut Rng, s: &Ellipsoid, pose: &Pose, towards: DVec3| {
            let share = rng.next();
            let travel = share * 0.5 * skin;
            let direction = if rng.next() < 0.5 {
                towards
            } else {
                rng.unit_vector()
            };
            let e = excess(s);
            let theta = if e > 0.0 {
                (1.0 - share) * 0.5 * skin / e
            } else {
                0.0
            };
            let turn = DQuat::from_axis_angle(rng.unit_vector(), theta.min(std::f64::consts::PI));
            Pose::new(
                pose.center + direction * travel,
                (turn * pose.orientation).normalize(),
            )
        };
        let (ni, nj) = (moved(&mut rng, &si, &pi, u), moved(&mut rng, &sj, &pj, -u));
        let (mi, mj) = (BodyMatrices::new(&si, &ni), BodyMatrices::new(&sj, &nj));
        let placed = |s, p: &Pose, m| PlacedEllipsoid {
            shape: s,
            center: p.center,
            matrices: m,
        };
        if !separated_along_center_line(&placed(&si, &ni, &mi), &placed(&sj, &nj, &mj)) {
            violated += 1;
        }
    }
    (tried, violated)
}

/// A pair the lists leave out stays separated along its centre line under every motion
/// the skin criterion allows: none of 20 000 pairs placed just beyond the margin loses
/// it. The check can fail, and the bound is not loose: the same motions break 4 in
/// 20 000 pairs at 0.75 of the margin, 917 at half and 6 549 at a quarter.
#[test]
fn orientation_margin_keeps_left_out_pairs_separated() {
    let (tried, violated) = margin_violations(1.0, 20_000);
    assert!(tried > 15_000, "only {tried} pairs beyond the margin");
    assert_eq!(
        violated, 0,
        "{violated} of {tried} pairs lost their separation"
    );
    let (tried, violated) = margin_violations(0.25, 20_000);
    assert!(
        violated > tried / 100,
        "a quarter margin broke only {violated} of {tried}: the motions are too mild to test"
    );
}
