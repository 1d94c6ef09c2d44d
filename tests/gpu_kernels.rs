//! Per-kernel cross-checks of the WGSL engine (f32, lavapipe in CI) against the f64 CPU
//! reference. Integer stages (cells, sorted order, candidate lists) must match exactly, on inputs
//! that f32 and f64 represent identically; float stages within tolerances derived from f32
//! rounding, stated at each test. Odd particle counts throughout (no accidental power-of-two
//! alignment with workgroups).

mod common;
mod gpu_support;

use common::{material, pair_params};
use ellipdem::config::contact_cases::{CaseBody, CaseKind, ContactCase};
use ellipdem::contact::geometry::SolverSettings;
use ellipdem::contact::walls::{cylinder_contact, plane_contact, Cylinder, Plane};
use ellipdem::contact::{pair_contact, ContactGeometry, OverlapDefinition};
use ellipdem::cpu::broadphase::CellList;
use ellipdem::cpu::CpuEngine;
use ellipdem::engine::{Engine, EngineSetup, ParticleInit};
use ellipdem::gpu::probe::contact_geometries;
use ellipdem::gpu::{GpuEngine, GpuOptions};
use ellipdem::shape::{Ellipsoid, Pose};
use glam::{DQuat, DVec3};
use gpu_support::*;

/// f32 machine epsilon.
const EPS: f64 = f32::EPSILON as f64;

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

fn aspect(s: &Ellipsoid) -> f64 {
    s.semi_axes.max_element() / s.semi_axes.min_element()
}

/// Compares GPU and CPU geometry of one contact case with the f32 tolerances derived in
/// `contact_geometry_of_random_pairs`; returns the overlap error in units of eps x size.
fn check_geometry(
    label: &str,
    g: &ContactGeometry,
    r: &ContactGeometry,
    size: f64,
    ar: f64,
) -> Option<f64> {
    // Overlap: both deepest points are f32 offsets of about `size` from the centre of i, each
    // solved to a few ulp (Newton stops at the rounding floor): 8 eps x size. A contact flag may
    // differ only where the overlap itself is below that floor.
    let overlap_tol = 8.0 * EPS * size;
    if g.in_contact != r.in_contact {
        assert!(
            r.overlap.max(g.overlap) < overlap_tol,
            "{label}: contact flag cpu {} gpu {} with overlaps {} / {}",
            r.in_contact,
            g.in_contact,
            r.overlap,
            g.overlap
        );
        return None;
    }
    if !r.in_contact {
        return None;
    }
    assert!(
        (g.overlap - r.overlap).abs() <= overlap_tol,
        "{label}: overlap {} vs {} (tolerance {overlap_tol:e})",
        g.overlap,
        r.overlap
    );
    // Normal and R* come from gradients and curvatures at the deepest points: a position error of
    // 8 eps size turns them by up to that times the largest curvature, a_max/a_min^2, i.e.
    // 8 eps ar^2 (ar = a_max/a_min over both bodies).
    let turn_tol = 8.0 * EPS * ar * ar;
    assert!(
        angle(g.normal, r.normal) <= turn_tol,
        "{label}: normal off by {}",
        angle(g.normal, r.normal)
    );
    assert!(
        (g.reduced_radius / r.reduced_radius - 1.0).abs() <= turn_tol,
        "{label}: R* {} vs {}",
        g.reduced_radius,
        r.reduced_radius
    );
    assert!(
        (g.point - r.point).length() <= overlap_tol,
        "{label}: contact point off by {:e}",
        (g.point - r.point).length()
    );
    Some((g.overlap - r.overlap).abs() / (EPS * size))
}

fn summary(name: &str, mut errors: Vec<f64>) {
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    assert!(n > 0);
    eprintln!(
        "{name}: {n} contacts, overlap error in eps x size: median {:.2}, p99 {:.2}, max {:.2}",
        errors[n / 2],
        errors[n * 99 / 100],
        errors[n - 1]
    );
}

/// 1e4 random pairs, AR 0.2 to 5 (spheroids and triaxial ellipsoids), overlaps log-uniform from
/// 1e-6 to 5% of the minor axis, placed anywhere in a 0.3 m hopper: overlap within 8 eps x size
/// (the f32 floor of surface points relative to the centre of i; measured max about 6), normal
/// and R* within 8 eps ar^2, every solve converged; for both overlap definitions of docs/PHYSICS.md §2.
#[test]
fn contact_geometry_of_random_pairs() {
    let Some(ctx) = context() else { return };
    let mut rng = Rng(4);
    let mut cases = Vec::new();
    for k in 0..10_001 {
        let (si, sj) = if k % 2 == 0 {
            (random_spheroid(&mut rng), random_spheroid(&mut rng))
        } else {
            (random_ellipsoid(&mut rng), random_ellipsoid(&mut rng))
        };
        let minor = si.semi_axes.min_element().min(sj.semi_axes.min_element());
        let push = (rng.range(1e-6f64.ln(), 0.05f64.ln())).exp() * minor;
        let (pi, pj) = tangent_pair(&mut rng, &si, &sj, push);
        cases.push(ContactCase {
            id: serde_json::Value::from(k),
            body_i: CaseBody {
                shape: si,
                pose: pi,
            },
            kind: CaseKind::Pair(CaseBody {
                shape: sj,
                pose: pj,
            }),
        });
    }
    let settings = SolverSettings::REFERENCE;
    for definition in [
        OverlapDefinition::Projected,
        OverlapDefinition::DeepestDistance,
    ] {
        let gpu = contact_geometries(&ctx, &cases, definition, &settings, &GpuOptions::default())
            .unwrap();
        let mut errors = Vec::new();
        for (k, (c, g)) in cases.iter().zip(&gpu).enumerate() {
            let CaseKind::Pair(j) = &c.kind else {
                unreachable!()
            };
            let (r, _) = pair_contact(
                &c.body_i.shape,
                &c.body_i.pose,
                &j.shape,
                &j.pose,
                None,
                definition,
                &settings,
            );
            assert!(g.converged, "pair {k}: not converged");
            let size = c
                .body_i
                .shape
                .bounding_radius()
                .max(j.shape.bounding_radius());
            let ar = aspect(&c.body_i.shape).max(aspect(&j.shape));
            if let Some(e) = check_geometry(&format!("pair {k}"), g, &r, size, ar) {
                errors.push(e);
            }
        }
        assert!(
            errors.len() > 9_500,
            "most pairs are in contact: {}",
            errors.len()
        );
        summary(&format!("random pairs, {}", definition.name()), errors);
    }
}

/// Spheres take the closed form with anchored lengths and split radii (anchor.wgsl): their
/// overlap does not have the f32 floor of ellipsoids. 2001 pairs of 1-6 mm spheres anywhere in a
/// 0.3 m box, overlaps from 1e-10 to 1e-3 of the radius. Error budget: each coordinate's and
/// radius's remainder rounds to ulp(quantum/2) = 2^-25 quanta, about 2^-38 of the diameter;
/// `precise_length` adds about 1e-7 quanta; the final f32 sum adds eps x overlap. Tolerance
/// 4 (eps overlap + 2^-36 diameter): 6e-14 m for 2 mm spheres (measured max about 2 units).
#[test]
fn sphere_pairs_keep_anchored_precision() {
    let Some(ctx) = context() else { return };
    let mut rng = Rng(8);
    let mut cases = Vec::new();
    for k in 0..2001 {
        let (ri, rj) = (rng.range(1e-3, 6e-3), rng.range(1e-3, 6e-3));
        let overlap = (rng.range(1e-10f64.ln(), 1e-3f64.ln())).exp() * ri.min(rj);
        let ci = DVec3::new(
            rng.range(-0.15, 0.15),
            rng.range(-0.15, 0.15),
            rng.range(0.0, 0.3),
        );
        let cj = ci + rng.unit_vector() * (ri + rj - overlap);
        cases.push(ContactCase {
            id: serde_json::Value::from(k),
            body_i: CaseBody {
                shape: Ellipsoid::sphere(ri),
                pose: Pose::new(ci, DQuat::IDENTITY),
            },
            kind: CaseKind::Pair(CaseBody {
                shape: Ellipsoid::sphere(rj),
                pose: Pose::new(cj, DQuat::IDENTITY),
            }),
        });
    }
    let settings = SolverSettings::REFERENCE;
    let gpu = contact_geometries(
        &ctx,
        &cases,
        OverlapDefinition::Projected,
        &settings,
        &GpuOptions::default(),
    )
    .unwrap();
    let mut worst = 0.0f64;
    for (k, (c, g)) in cases.iter().zip(&gpu).enumerate() {
        let CaseKind::Pair(j) = &c.kind else {
            unreachable!()
        };
        let (r, _) = pair_contact(
            &c.body_i.shape,
            &c.body_i.pose,
            &j.shape,
            &j.pose,
            None,
            OverlapDefinition::Projected,
            &settings,
        );
        assert!(g.in_contact && r.in_contact, "pair {k}");
        let diameter = 2.0
            * c.body_i
                .shape
                .bounding_radius()
                .max(j.shape.bounding_radius());
        let tol = 4.0 * (EPS * r.overlap + diameter * 2f64.powi(-36));
        assert!(
            (g.overlap - r.overlap).abs() <= tol,
            "pair {k}: {} vs {}",
            g.overlap,
            r.overlap
        );
        worst = worst
            .max((g.overlap - r.overlap).abs() / (EPS * r.overlap + diameter * 2f64.powi(-36)));
    }
    eprintln!(
        "sphere pairs: worst overlap error in units of (eps overlap + 2^-36 diameter): {worst:.3}"
    );
}

/// Plane and cylinder walls of a 0.3 m hopper (floor z = 0, side wall R = 0.15 m): 2001 random
/// ellipsoids against each. The wall's distance comes from anchored arithmetic, so the
/// tolerances are those of pairs (8 eps x particle size), not the 1e-8 m an f32 coordinate of
/// 0.15 m would carry.
#[test]
fn contact_geometry_against_walls() {
    let Some(ctx) = context() else { return };
    let mut rng = Rng(6);
    let plane = Plane {
        point: DVec3::ZERO,
        normal: DVec3::Z,
    };
    let cylinder = Cylinder {
        axis_point: DVec3::ZERO,
        axis: DVec3::Z,
        radius: 0.15,
    };
    let mut cases = Vec::new();
    for k in 0..4002 {
        let shape = if k % 4 < 2 {
            random_spheroid(&mut rng)
        } else {
            random_ellipsoid(&mut rng)
        };
        let q = rng.rotation();
        let probe = Pose::new(DVec3::ZERO, q);
        let push = (rng.range(1e-6f64.ln(), 0.05f64.ln())).exp() * shape.semi_axes.min_element();
        let (pose, kind) = if k % 2 == 0 {
            let reach = -shape.support_point(&probe, -DVec3::Z).z;
            let c = DVec3::new(rng.range(-0.14, 0.14), rng.range(-0.14, 0.14), reach - push);
            (Pose::new(c, q), CaseKind::Plane(plane))
        } else {
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let dir = DVec3::new(phi.cos(), phi.sin(), 0.0);
            let reach = shape.support_point(&probe, dir).dot(dir);
            let c = dir * (0.15 - reach + push) + DVec3::Z * rng.range(0.0, 0.3);
            (Pose::new(c, q), CaseKind::Cylinder(cylinder))
        };
        cases.push(ContactCase {
            id: serde_json::Value::from(k),
            body_i: CaseBody { shape, pose },
            kind,
        });
    }
    let settings = SolverSettings::REFERENCE;
    let gpu = contact_geometries(
        &ctx,
        &cases,
        OverlapDefinition::Projected,
        &settings,
        &GpuOptions::default(),
    )
    .unwrap();
    let (mut planes, mut cylinders) = (Vec::new(), Vec::new());
    for (k, (c, g)) in cases.iter().zip(&gpu).enumerate() {
        let s = &c.body_i.shape;
        let (r, errors) = match &c.kind {
            CaseKind::Plane(p) => (plane_contact(s, &c.body_i.pose, p), &mut planes),
            CaseKind::Cylinder(cyl) => (
                cylinder_contact(
                    s,
                    &c.body_i.pose,
                    cyl,
                    None,
                    OverlapDefinition::Projected,
                    &settings,
                )
                .0,
                &mut cylinders,
            ),
            CaseKind::Pair(_) => unreachable!(),
        };
        assert!(g.converged, "wall case {k}: not converged");
        if let Some(e) = check_geometry(
            &format!("wall case {k}"),
            g,
            &r,
            s.bounding_radius(),
            aspect(s),
        ) {
            errors.push(e);
        }
    }
    summary("plane", planes);
    summary("cylinder", cylinders);
}

/// Walls whose direction is no coordinate axis take plain f32 for the distance from the wall's
/// reference point (anchor.wgsl): the tolerance is then 8 eps x (size + that distance), the
/// rounding of an f32 coordinate of the wall (here up to 0.25 m: 3e-8 m). A tilted plane through
/// a point 0.1 m away and a cylinder of radius 0.15 m with a tilted axis, 1001 cases each.
#[test]
fn contact_geometry_against_tilted_walls() {
    let Some(ctx) = context() else { return };
    let mut rng = Rng(16);
    let plane = Plane {
        point: DVec3::new(0.1, -0.05, 0.02),
        normal: DVec3::new(0.2, -0.1, 1.0).normalize(),
    };
    let axis = DVec3::new(0.1, 0.2, 1.0).normalize();
    let cylinder = Cylinder {
        axis_point: DVec3::new(0.01, 0.0, 0.0),
        axis,
        radius: 0.15,
    };
    let (e1, e2) = ellipdem::shape::tangent_basis(axis);
    let mut cases = Vec::new();
    for k in 0..2002 {
        let shape = random_spheroid(&mut rng);
        let q = rng.rotation();
        let probe = Pose::new(DVec3::ZERO, q);
        let push = (rng.range(1e-4f64.ln(), 0.05f64.ln())).exp() * shape.semi_axes.min_element();
        let (pose, kind) = if k % 2 == 0 {
            let reach = -shape.support_point(&probe, -plane.normal).dot(plane.normal);
            let (t1, t2) = ellipdem::shape::tangent_basis(plane.normal);
            let c = plane.point
                + t1 * rng.range(-0.1, 0.1)
                + t2 * rng.range(-0.1, 0.1)
                + plane.normal * (reach - push);
            (Pose::new(c, q), CaseKind::Plane(plane))
        } else {
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let dir = e1 * phi.cos() + e2 * phi.sin();
            let reach = shape.support_point(&probe, dir).dot(dir);
            let c = cylinder.axis_point + dir * (0.15 - reach + push) + axis * rng.range(0.0, 0.2);
            (Pose::new(c, q), CaseKind::Cylinder(cylinder))
        };
        cases.push(ContactCase {
            id: serde_json::Value::from(k),
            body_i: CaseBody { shape, pose },
            kind,
        });
    }
    let settings = SolverSettings::REFERENCE;
    let gpu = contact_geometries(
        &ctx,
        &cases,
        OverlapDefinition::Projected,
        &settings,
        &GpuOptions::default(),
    )
    .unwrap();
    let mut errors = Vec::new();
    for (k, (c, g)) in cases.iter().zip(&gpu).enumerate() {
        let s = &c.body_i.shape;
        let (r, reference) = match &c.kind {
            CaseKind::Plane(p) => (plane_contact(s, &c.body_i.pose, p), p.point),
            CaseKind::Cylinder(cyl) => (
                cylinder_contact(
                    s,
                    &c.body_i.pose,
                    cyl,
                    None,
                    OverlapDefinition::Projected,
                    &settings,
                )
                .0,
                cyl.axis_point,
            ),
            CaseKind::Pair(_) => unreachable!(),
        };
        assert!(g.converged, "tilted wall case {k}: not converged");
        let scale = s.bounding_radius() + (c.body_i.pose.center - reference).length();
        if let Some(e) = check_geometry(&format!("tilted wall case {k}"), g, &r, scale, aspect(s)) {
            errors.push(e);
        }
    }
    summary("tilted walls (in eps x (size + distance))", errors);
}

/// A scene of 2001 spheres on a dyadic lattice, where every quantity of the broad phase (cell
/// coordinates, squared distances, reaches) is exact in f32 and in f64, with radii, cells and the
/// grid origin powers of two: some particles outside the grid (parked as escaped by the step, so
/// in no cell, as the CPU engine parks them), most in a corner of it (dense, but still with empty
/// cells)
/// and some removed. E = 0, so nothing moves in the step that rebuilds the lists.
fn lattice_scene(rng: &mut Rng) -> EngineSetup {
    let m = material(0.0, 0.3);
    let unit = 2f64.powi(-14);
    let mut particles: Vec<ParticleInit> = Vec::new();
    while particles.len() < 2001 {
        // Radii k 2^-14 in [2^-9, 2^-8]; particle 0 has the largest, so cells are 2^-7.
        let r = if particles.is_empty() {
            2f64.powi(-8)
        } else {
            rng.range(32.0, 64.0).floor() * unit
        };
        let c = DVec3::new(
            (rng.range(-0.005, 0.09) / unit).round() * unit,
            (rng.range(-0.005, 0.09) / unit).round() * unit,
            (rng.range(-0.005, 0.09) / unit).round() * unit,
        );
        // Overlaps below 30% of the smaller radius (inside the contact model's range).
        let fits = particles.iter().all(|p| {
            let rp = p.shape.bounding_radius();
            (p.position - c).length() > r + rp - 0.3 * r.min(rp)
        });
        if fits {
            particles.push(common::sphere_at(r, 2500.0, c, DVec3::ZERO));
        }
    }
    EngineSetup {
        particles,
        walls: vec![],
        particle_params: pair_params(&m),
        gravity: DVec3::ZERO,
        dt: 1e-6,
        overlap: OverlapDefinition::Projected,
        solver: SolverSettings::REFERENCE,
        domain_min: DVec3::ZERO,
        domain_max: DVec3::splat(0.125),
        sink_height: None,
    }
}

/// Hashing and sort equal the CPU order exactly: the cell of every particle, the cell ranges,
/// the ids ascending within each cell; and, with no skin, the candidate lists hold exactly the
/// CPU's candidates, sorted by id, with removed particles in no cell and no list.
#[test]
fn hashing_sort_and_pair_lists_equal_the_cpu_exactly() {
    let Some(ctx) = context() else { return };
    let mut rng = Rng(12);
    let setup = lattice_scene(&mut rng);
    let mut gpu = GpuEngine::new(
        &setup,
        ctx,
        GpuOptions {
            neighbour_capacity: Some(64),
            // No skin: the lists are exactly the candidates of a fresh search.
            skin: Some(0.0),
            ..Default::default()
        },
    )
    .unwrap();
    let removed: Vec<u32> = (0..setup.particles.len() as u32)
        .filter(|k| k % 17 == 3)
        .collect();
    for &k in &removed {
        gpu.remove(k).unwrap();
    }
    gpu.advance(1).unwrap();
    let snapshot = gpu.snapshot().unwrap();
    let positions: Vec<DVec3> = setup.particles.iter().map(|p| p.position).collect();
    assert_eq!(
        snapshot.position, positions,
        "E = 0: nothing moved, positions are exact"
    );
    let grid = *gpu.grid();
    let outside: Vec<u32> = (0..positions.len() as u32)
        .filter(|&k| !removed.contains(&k) && grid.is_outside(positions[k as usize]))
        .collect();
    assert!(
        !outside.is_empty(),
        "the scene must have particles outside the grid"
    );
    let escaped: Vec<u32> = gpu
        .take_escaped()
        .unwrap()
        .iter()
        .map(|e| e.particle)
        .collect();
    assert_eq!(
        escaped, outside,
        "particles outside the grid are parked as escaped"
    );
    let active: Vec<bool> = (0..positions.len() as u32)
        .map(|k| !removed.contains(&k) && !outside.contains(&k))
        .collect();
    assert_eq!(grid.cell_size, 2f64.powi(-7));
    let cpu = CellList::build(&grid, &positions, &active);
    let lists = gpu.cell_list().unwrap();
    assert_eq!(lists.cell_of, cpu.cell_of, "cell of each particle");
    assert_eq!(lists.cell_start, cpu.cell_start, "cell ranges");
    assert_eq!(
        lists.sorted, cpu.sorted,
        "ids sorted by cell, ascending within cells"
    );
    let radii: Vec<f64> = setup
        .particles
        .iter()
        .map(|p| p.shape.bounding_radius())
        .collect();
    let neighbours = gpu.neighbour_lists().unwrap();
    let mut candidates = 0;
    for i in 0..positions.len() {
        let mut expected = Vec::new();
        if active[i] {
            cpu.for_each_neighbour_of(&grid, i, &positions, &radii, |j| expected.push(j as u32));
        }
        // The GPU keeps each list sorted by partner id (pair_search.wgsl).
        expected.sort_unstable();
        candidates += expected.len();
        assert_eq!(neighbours[i], expected, "candidates of particle {i}");
    }
    assert!(
        candidates > 1000,
        "the scene must have candidate pairs: {candidates}"
    );
    assert!(
        cpu.cell_of
            .iter()
            .filter(|&&c| c == ellipdem::cpu::broadphase::NO_CELL)
            .count()
            == removed.len() + outside.len()
    );
}

/// A dense random packing of spheroids (`dense_packing`) compressed by the CPU reference for
/// 300 steps: the setup that starts from the compressed state.
fn compressed_packing(seed: u64, dims: [usize; 3]) -> EngineSetup {
    let (loose, _) = dense_packing(seed, dims, 0.2, 1e8);
    let mut compress = CpuEngine::new(&loose).unwrap();
    compress.advance(300).unwrap();
    let state = compress.snapshot().unwrap();
    let mut setup = loose;
    for (i, p) in setup.particles.iter_mut().enumerate() {
        p.position = state.position[i];
        p.velocity = state.velocity[i];
        p.orientation = state.orientation[i];
        p.angular_velocity = state.angular_velocity[i];
    }
    setup
}

/// The orientation margin of the GPU build (pair_search.wgsl, docs/ENGINES.md "Orientation
/// margin") against the rule recomputed here in f64, on a compressed packing of randomly oriented
/// spheroids (AR 0.6 to 1.6) at its first build, where no pair carries history: every list entry
/// is a bounding-sphere candidate; a candidate whose centre-line gap is below the margin by more
/// than 1e-4 of the distance is in both lists, and one above it by as much is in neither. The
/// band covers the f32 rounding of the build's gap and margin (64 eps of the lengths, 1e-5).
#[test]
fn the_build_leaves_out_pairs_separated_beyond_the_orientation_margin() {
    let Some(ctx) = context() else { return };
    let setup = compressed_packing(41, [5, 5, 4]);
    let skin = ellipdem::cpu::default_skin(&setup);
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    gpu.prime_forces().unwrap();
    let lists = gpu.neighbour_lists().unwrap();
    let state = gpu.snapshot().unwrap();
    let n = setup.particles.len();
    let (mut kept, mut left_out, mut banded) = (0, 0, 0);
    for (i, list) in lists.iter().enumerate() {
        for j in 0..n {
            if i == j {
                continue;
            }
            let (si, sj) = (&setup.particles[i].shape, &setup.particles[j].shape);
            let s = state.position[j] - state.position[i];
            let listed = list.contains(&(j as u32));
            if s.length() >= si.bounding_radius() + sj.bounding_radius() + skin {
                assert!(!listed, "({i}, {j}) is not a bounding-sphere candidate");
                continue;
            }
            let distance = s.length();
            let u = s / distance;
            let extent = |k: usize, shape: &Ellipsoid| {
                shape.support_extent(state.orientation[k].inverse() * u)
            };
            let gap = distance - extent(i, si) - extent(j, sj);
            let x = skin / distance;
            let margin = if x < 0.5 {
                skin + (si.departure() + sj.departure()) * x / (1.0 - x * x).sqrt()
            } else {
                f64::INFINITY
            };
            if gap < margin - 1e-4 * distance {
                assert!(
                    listed,
                    "({i}, {j}): gap {gap:e} below the margin {margin:e}, left out"
                );
                kept += 1;
            } else if gap > margin + 1e-4 * distance {
                assert!(
                    !listed,
                    "({i}, {j}): gap {gap:e} beyond the margin {margin:e}, kept"
                );
                left_out += 1;
            } else {
                banded += 1;
            }
        }
    }
    eprintln!("{kept} list entries kept, {left_out} left out, {banded} within the band");
    assert!(
        kept > 200 && left_out > 50,
        "{kept} kept, {left_out} left out"
    );
}

/// One step of forces and torques on a dense random packing of 75 spheroids (friction, damping,
/// rolling friction, normal-offset torques), per particle. The packing is compressed by the CPU
/// reference first; both engines then start from that state (fresh histories on both) and are
/// compared at t = 0, after 1 step (tangential springs loaded) and after 20.
/// Tolerance, per contact c of the CPU's list with overlap delta_c, force f_c and lever l_c:
/// the overlap is good to 8 eps x size (see contact_geometry_of_random_pairs), so the Hertz force
/// to 1.5 x 8 eps size / delta_c relative, and the normal turns by up to 8 eps ar^2; summed over
/// the contacts of a particle, |dF_i| <= sum_c |f_c| (12 eps size/delta_c + 8 eps ar^2) + 1e-6
/// sum |f_c| for the f32 sums and velocities, and |dT_i| the same bound times |l_c| plus
/// |f_c| 8 eps size for the lever. After 20 steps the trajectories themselves have separated
/// by f32 rounding (see tests/gpu_trajectories.rs), so the bound is taken 10x wider.
#[test]
fn one_step_forces_and_torques_on_a_dense_packing() {
    let Some(ctx) = context() else { return };
    let setup = compressed_packing(21, [5, 5, 3]);
    let mut cpu = CpuEngine::new(&setup).unwrap();
    let mut gpu = GpuEngine::new(&setup, ctx, GpuOptions::default()).unwrap();
    // The forces of the initial state (the first step would compute them before moving).
    cpu.prime_forces().unwrap();
    gpu.prime_forces().unwrap();
    let mut contacts_seen = 0;
    for (steps, widen) in [(0u64, 1.0), (1, 1.0), (19, 10.0)] {
        cpu.advance(steps).unwrap();
        gpu.advance(steps).unwrap();
        let (force, torque) = gpu.contact_forces().unwrap();
        let loads = cpu.pair_loads().unwrap();
        contacts_seen = contacts_seen.max(loads.len());
        let n = setup.particles.len();
        let (mut f_bound, mut t_bound) = (vec![0.0; n], vec![0.0; n]);
        let mut worst = 0.0f64;
        for l in &loads {
            let (si, sj) = (
                &setup.particles[l.i as usize].shape,
                &setup.particles[l.j as usize].shape,
            );
            let size = si.bounding_radius().max(sj.bounding_radius());
            let ar = aspect(si).max(aspect(sj));
            let f = l.force_on_i.length();
            let rel = 12.0 * EPS * size / l.overlap + 8.0 * EPS * ar * ar + 1e-6;
            for (k, lever) in [
                (l.i, l.point - cpu.state().position[l.i as usize]),
                (l.j, l.point - cpu.state().position[l.j as usize]),
            ] {
                f_bound[k as usize] += f * rel;
                t_bound[k as usize] += f * (rel * lever.length() + 8.0 * EPS * size);
            }
        }
        for i in 0..n {
            let df = (force[i] - cpu.contact_force_on(i)).length();
            let dt = (torque[i] - cpu.contact_torque_on(i)).length();
            assert!(
                df <= widen * f_bound[i] + 1e-30,
                "step {}: particle {i} force off by {df:e} (bound {:e})",
                cpu.step_count(),
                widen * f_bound[i]
            );
            assert!(
                dt <= widen * t_bound[i] + 1e-30,
                "step {}: particle {i} torque off by {dt:e} (bound {:e})",
                cpu.step_count(),
                widen * t_bound[i]
            );
            if f_bound[i] > 0.0 {
                worst = worst.max(df / f_bound[i]);
            }
        }
        eprintln!(
            "step {}: {} contacts, worst force error {worst:.3} of its bound",
            cpu.step_count(),
            loads.len()
        );
    }
    assert!(
        contacts_seen > 40,
        "the packing must be dense: {contacts_seen} contacts"
    );
}

/// The pair loads observers read (contact point, normal, overlap, force), pair by pair against
/// the CPU's, on a primed packing: spheres, whose point and normal the host derives from the
/// read-back centres and radii (a sphere scene keeps no contact records on the device), and
/// spheroids, whose records hold the f32 solve's. Tolerances: a sphere's centres are the CPU's to
/// the f32 remainder of an anchored position (2^-24 of a quantum), so its point must agree to
/// 1e-9 of the size and its normal to 1e-7; a spheroid's point and normal carry the solve's f32
/// rounding, 8 eps ar^2 (contact_geometry_of_random_pairs), taken here as 1e-5 of the size and
/// 1e-5 rad. The overlap is good to 8 eps x size (as there), and the Hertz force to 1.5 times
/// that over the overlap, plus 1e-5 for the f32 law.
#[test]
fn pair_loads_match_the_cpu() {
    let Some(ctx) = context() else { return };
    let spheroids = compressed_packing(33, [5, 4, 3]);
    // Spheres on a jittered cubic lattice, pressed together by 2e-3 of the diameter, so that
    // each touches its six lattice neighbours.
    let mut spheres = spheroids.clone();
    let radius = 0.002;
    let mut rng = Rng(7);
    for (k, p) in spheres.particles.iter_mut().enumerate() {
        let (x, y, z) = (k % 5, (k / 5) % 4, k / 20);
        let jitter = DVec3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        );
        p.shape = Ellipsoid::sphere(radius);
        p.position = DVec3::new(x as f64, y as f64, z as f64) * (2.0 * radius * (1.0 - 2e-3))
            + jitter * 1e-4 * radius;
    }
    for (name, setup, point_tol, normal_tol, touching) in [
        ("spheres", spheres, 1e-9, 1e-7, 120),
        ("spheroids", spheroids, 1e-5, 1e-5, 40),
    ] {
        let mut cpu = CpuEngine::new(&setup).unwrap();
        let mut gpu = GpuEngine::new(&setup, ctx.clone(), GpuOptions::default()).unwrap();
        cpu.prime_forces().unwrap();
        gpu.prime_forces().unwrap();
        let key = |l: &ellipdem::engine::PairLoad| (l.i, l.j);
        let mut c = cpu.pair_loads().unwrap();
        let mut g = gpu.pair_loads().unwrap();
        c.sort_by_key(key);
        g.sort_by_key(key);
        assert_eq!(
            c.iter().map(key).collect::<Vec<_>>(),
            g.iter().map(key).collect::<Vec<_>>(),
            "{name}: the same pairs touch"
        );
        assert!(c.len() >= touching, "{name}: {} contacts", c.len());
        let (mut worst_point, mut worst_normal) = (0.0f64, 0.0f64);
        for (c, g) in c.iter().zip(&g) {
            let size = setup.particles[c.i as usize].shape.bounding_radius();
            let point = (g.point - c.point).length() / size;
            let normal = angle(g.normal, c.normal);
            worst_point = worst_point.max(point);
            worst_normal = worst_normal.max(normal);
            assert!(
                point <= point_tol,
                "{name} {:?}: point off by {point:e} of the size",
                key(c)
            );
            assert!(
                normal <= normal_tol,
                "{name} {:?}: normal off by {normal:e} rad",
                key(c)
            );
            let overlap_tol = 8.0 * EPS * size;
            assert!(
                (g.overlap - c.overlap).abs() <= overlap_tol,
                "{name} {:?}: overlap {} vs {}",
                key(c),
                g.overlap,
                c.overlap
            );
            let force = (g.force_on_i - c.force_on_i).length() / c.force_on_i.length();
            let force_tol = 1.5 * overlap_tol / c.overlap + 1e-5;
            assert!(
                force <= force_tol,
                "{name} {:?}: force off by {force:e}",
                key(c)
            );
        }
        eprintln!(
            "{name}: {} contacts, worst point {worst_point:.2e} of the size, worst normal \
             {worst_normal:.2e} rad",
            c.len()
        );
    }
}

/// 121 ellipsoids (AR 0.3 to 3, 4 mm) at rest in a 0.3 m hopper (cylinder R = 0.15 m, plate at
/// z = 0 with a rim at 8 cm radius): half straddling the rim, a quarter on the plate face, a
/// quarter dipping into the side wall. `orifice` is the plate's orifice radius (0: closed).
fn wall_scene(orifice: f64) -> EngineSetup {
    use ellipdem::contact::walls::Plate;
    use ellipdem::engine::{Wall, WallSpec};
    let mut rng = Rng(31);
    let m = rough_material(1e8);
    let wall_params = ellipdem::contact::material::wall_pair_params(&m, &m);
    let plate = Plate {
        center: DVec3::ZERO,
        normal: DVec3::Z,
        orifice_radius: orifice,
    };
    let cylinder = Cylinder {
        axis_point: DVec3::ZERO,
        axis: DVec3::Z,
        radius: 0.15,
    };
    let walls = vec![
        WallSpec {
            wall: Wall::Cylinder(cylinder),
            params: wall_params,
        },
        WallSpec {
            wall: Wall::Plate(plate),
            params: wall_params,
        },
    ];
    let mut particles = Vec::new();
    while particles.len() < 121 {
        let k = particles.len();
        let shape = Ellipsoid::spheroid(0.004, (rng.range(0.3f64.ln(), 3f64.ln())).exp());
        let q = rng.rotation();
        let probe = Pose::new(DVec3::ZERO, q);
        let push = (rng.range(1e-5f64.ln(), 0.05f64.ln())).exp() * shape.semi_axes.min_element();
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let dir = DVec3::new(phi.cos(), phi.sin(), 0.0);
        let position = if k % 4 == 3 {
            let reach = shape.support_point(&probe, dir).dot(dir);
            dir * (0.15 - reach + push) + DVec3::Z * rng.range(0.05, 0.3)
        } else {
            let lowest = shape.support_point(&probe, -DVec3::Z);
            // Rim cases: the lowest point within the footprint's size (about sqrt(a push)) of the
            // rim, on either side; face cases: well out on the plate.
            let radial = if k % 4 < 2 {
                0.08 + rng.range(-2.0, 2.0) * (shape.semi_axes.max_element() * push).sqrt()
            } else {
                rng.range(0.09, 0.14)
            };
            dir * radial - DVec3::new(lowest.x, lowest.y, 0.0) + DVec3::Z * (-lowest.z - push)
        };
        // Keep the particles apart (these tests are about walls).
        if particles.iter().all(|p: &ParticleInit| {
            (p.position - position).length() > p.shape.bounding_radius() + shape.bounding_radius()
        }) {
            particles.push(ParticleInit {
                shape,
                density: 2500.0,
                position,
                orientation: q,
                velocity: DVec3::ZERO,
                angular_velocity: DVec3::ZERO,
            });
        }
    }
    let mut scene = gpu_support::setup(particles, &m, walls, DVec3::ZERO, 1e-6);
    scene.domain_min = DVec3::new(-0.16, -0.16, -0.01);
    scene.domain_max = DVec3::new(0.16, 0.16, 0.31);
    scene
}

/// Counts of wall contacts by feature.
#[derive(Debug, Default)]
struct WallContactKinds {
    faces: usize,
    rims: usize,
    sides: usize,
    planes: usize,
}

/// The GPU's wall loads are the CPU's, contact for contact: same particle, wall and count; point
/// and normal within the geometry tolerances (8 eps x size, 8 eps ar^2); force within
/// 12 eps size/delta + 8 eps ar^2 relative (1.5 x the overlap error plus the R* error), with
/// delta the CPU's overlap of that contact, recomputed from the CPU's state and walls.
fn check_wall_loads(
    cpu: &mut CpuEngine,
    gpu: &mut GpuEngine,
    scene: &EngineSetup,
) -> WallContactKinds {
    use ellipdem::contact::walls::{plate_contacts, PlateFeature};
    use ellipdem::engine::Wall;
    let expected = cpu.wall_loads().unwrap();
    let got = gpu.wall_loads().unwrap();
    let key = |l: &ellipdem::engine::WallLoad| (l.particle, l.wall);
    let mut cpu_keys: Vec<_> = expected.iter().map(key).collect();
    let mut gpu_keys: Vec<_> = got.iter().map(key).collect();
    cpu_keys.sort();
    gpu_keys.sort();
    assert_eq!(
        gpu_keys, cpu_keys,
        "which particles touch which walls, how often"
    );
    let mut kinds = WallContactKinds::default();
    let mut worst_point = 0.0f64;
    for e in &expected {
        let i = e.particle as usize;
        let shape = scene.particles[i].shape;
        let pose = Pose::new(cpu.state().position[i], cpu.state().orientation[i]);
        let geometry = match &cpu.state().walls[e.wall as usize].wall {
            Wall::Plate(plate) => {
                let found = plate_contacts(&shape, &pose, plate);
                let c = found
                    .iter()
                    .min_by(|a, b| {
                        (a.geometry.point - e.point)
                            .length()
                            .total_cmp(&(b.geometry.point - e.point).length())
                    })
                    .unwrap();
                if c.feature == PlateFeature::Rim {
                    kinds.rims += 1
                } else {
                    kinds.faces += 1
                }
                c.geometry
            }
            Wall::Cylinder(cylinder) => {
                kinds.sides += 1;
                cylinder_contact(
                    &shape,
                    &pose,
                    cylinder,
                    None,
                    OverlapDefinition::Projected,
                    &SolverSettings::REFERENCE,
                )
                .0
            }
            Wall::Plane(plane) => {
                kinds.planes += 1;
                plane_contact(&shape, &pose, plane)
            }
        };
        let g = got
            .iter()
            .filter(|l| key(l) == key(e))
            .min_by(|a, b| {
                (a.point - e.point)
                    .length()
                    .total_cmp(&(b.point - e.point).length())
            })
            .unwrap();
        let size = shape.bounding_radius();
        let ar = aspect(&shape);
        let label = format!("particle {} wall {}", e.particle, e.wall);
        assert!(
            (g.point - e.point).length() <= 8.0 * EPS * size,
            "{label}: point off by {:e}",
            (g.point - e.point).length()
        );
        worst_point = worst_point.max((g.point - e.point).length() / (EPS * size));
        assert!(
            angle(g.normal, e.normal) <= 8.0 * EPS * ar * ar,
            "{label}: normal off by {:e}",
            angle(g.normal, e.normal)
        );
        let rel = 12.0 * EPS * size / geometry.overlap + 8.0 * EPS * ar * ar;
        assert!(
            (g.force - e.force).length() <= rel * e.force.length(),
            "{label}: force {:?} vs {:?}",
            g.force,
            e.force
        );
    }
    eprintln!("wall contacts: {kinds:?}; worst point error {worst_point:.2} eps x size");
    kinds
}

/// The bottom plate with its orifice rim and the side wall through the engine's wall kernel, at
/// t = 0 (pure Hertz: no velocity, no history): face contacts, one or two rim contacts, side wall.
#[test]
fn wall_contacts_match_the_cpu() {
    let Some(ctx) = context() else { return };
    let scene = wall_scene(0.08);
    let mut cpu = CpuEngine::new(&scene).unwrap();
    let mut gpu = GpuEngine::new(&scene, ctx, GpuOptions::default()).unwrap();
    cpu.prime_forces().unwrap();
    gpu.prime_forces().unwrap();
    let kinds = check_wall_loads(&mut cpu, &mut gpu, &scene);
    assert!(
        kinds.rims > 20 && kinds.faces > 20 && kinds.sides > 20,
        "{kinds:?}"
    );
}

/// AR 3 prolates passing through the orifice near its edge with their lower tips 4 mm
/// beneath the plate, beyond R0, while their slices through the plane are still inside the
/// hole (tests/walls.rs has the single case): the plate has no thickness, so neither engine
/// sees a face contact there, at six azimuths.
#[test]
fn tips_beneath_the_plate_match_the_cpu() {
    use ellipdem::contact::walls::Plate;
    use ellipdem::engine::{Wall, WallSpec};
    let Some(ctx) = context() else { return };
    let m = rough_material(1e8);
    let plate = Plate {
        center: DVec3::ZERO,
        normal: DVec3::Z,
        orifice_radius: 0.018,
    };
    let walls = vec![WallSpec {
        wall: Wall::Plate(plate),
        params: ellipdem::contact::material::wall_pair_params(&m, &m),
    }];
    let shape = Ellipsoid::spheroid(0.006, 3.0);
    let tilt = DQuat::from_rotation_arc(DVec3::Z, DVec3::new(0.610, -0.261, 0.748).normalize());
    let particles: Vec<ParticleInit> = (0..6)
        .map(|k| {
            let turn = DQuat::from_rotation_z(k as f64 * std::f64::consts::FRAC_PI_3);
            ParticleInit {
                shape,
                density: 2500.0,
                position: turn * DVec3::new(-0.0147, 0.00095, 0.00083),
                orientation: turn * tilt,
                velocity: DVec3::ZERO,
                angular_velocity: DVec3::ZERO,
            }
        })
        .collect();
    let mut scene = gpu_support::setup(particles, &m, walls, DVec3::ZERO, 1e-6);
    scene.domain_min = DVec3::new(-0.03, -0.03, -0.01);
    scene.domain_max = DVec3::new(0.03, 0.03, 0.02);
    for p in &scene.particles {
        let low = p
            .shape
            .support_point(&Pose::new(p.position, p.orientation), -DVec3::Z);
        assert!(low.z < -0.003 && low.truncate().length() > 0.018, "{low:?}");
    }
    let mut cpu = CpuEngine::new(&scene).unwrap();
    let mut gpu = GpuEngine::new(&scene, ctx, GpuOptions::default()).unwrap();
    cpu.prime_forces().unwrap();
    gpu.prime_forces().unwrap();
    let kinds = check_wall_loads(&mut cpu, &mut gpu, &scene);
    assert_eq!(kinds.faces, 0, "{kinds:?}");
}

/// Walls replaced between steps (Engine::set_wall): opening the orifice of a closed plate (same
/// kind: the wall record changes) and then turning the plate into a plane (another kind: new
/// contact slots and pipelines) give the CPU's wall loads at the next step.
#[test]
fn walls_replaced_between_steps_match_the_cpu() {
    use ellipdem::contact::walls::Plate;
    use ellipdem::engine::Wall;
    let Some(ctx) = context() else { return };
    let scene = wall_scene(0.0);
    let mut cpu = CpuEngine::new(&scene).unwrap();
    let mut gpu = GpuEngine::new(&scene, ctx, GpuOptions::default()).unwrap();
    cpu.prime_forces().unwrap();
    gpu.prime_forces().unwrap();
    let closed = check_wall_loads(&mut cpu, &mut gpu, &scene);
    assert_eq!(closed.rims, 0, "a closed plate has no rim");
    let open = Wall::Plate(Plate {
        center: DVec3::ZERO,
        normal: DVec3::Z,
        orifice_radius: 0.08,
    });
    cpu.set_wall(1, open).unwrap();
    gpu.set_wall(1, open).unwrap();
    cpu.advance(1).unwrap();
    gpu.advance(1).unwrap();
    let opened = check_wall_loads(&mut cpu, &mut gpu, &scene);
    assert!(
        opened.rims > 20 && opened.faces < closed.faces,
        "{opened:?} after {closed:?}"
    );
    let floor = Wall::Plane(Plane {
        point: DVec3::ZERO,
        normal: DVec3::Z,
    });
    cpu.set_wall(1, floor).unwrap();
    gpu.set_wall(1, floor).unwrap();
    assert!(!gpu.specialization().has_plate && gpu.specialization().has_plane);
    cpu.advance(1).unwrap();
    gpu.advance(1).unwrap();
    let plane = check_wall_loads(&mut cpu, &mut gpu, &scene);
    assert!(plane.planes > 40 && plane.rims == 0, "{plane:?}");
}

/// The precision self-test that every device passes before use (src/gpu/precision.rs): the
/// engine's own anchored-position functions come out exact on this adapter, and a drift with an
/// infinite or NaN force is seen as non-finite.
#[test]
fn the_precision_self_test_passes_on_this_adapter() {
    let Some(ctx) = context() else { return };
    let outputs = ellipdem::gpu::precision::run_probe(&ctx).unwrap();
    eprintln!("precision probe: {outputs:x?}");
    assert_eq!(outputs.verdict(), Ok(()));
}
