//! Field averaging and flow zones on synthetic snapshots: mass
//! conservation of the solid-fraction field, its local accuracy, velocity and
//! orientation averages with known answers, coordination from pair loads, and the
//! stagnant-zone angle, its seeding at the bottom corner and the mixed region of
//! constructed fields.

mod common;

use common::Rng;
use ellipdem::analysis::fields::{FieldParams, Fields, FlowFields, Grid};
use ellipdem::analysis::zones::{corner_seeds, flow_zones, ZoneSettings};
use ellipdem::analysis::{Observation, Observer, Stage};
use ellipdem::engine::{PairLoad, Snapshot};
use ellipdem::shape::Ellipsoid;
use glam::{DQuat, DVec3};
use std::f64::consts::PI;

const R: f64 = 0.03;

fn params(shape: Ellipsoid) -> FieldParams {
    FieldParams {
        hopper_radius: R,
        orifice_radius: 0.01,
        shape,
        measure_from: 0.0,
        sample_every: 0.0,
        empty_floor: None,
        bin_size: 0.5 * shape.equivalent_diameter(),
        zones: ZoneSettings::default(),
    }
}

fn observation<'a>(
    stage: Stage,
    t: f64,
    s: &'a Snapshot,
    pairs: Option<&'a [PairLoad]>,
) -> Observation<'a> {
    Observation {
        stage,
        time: t,
        discharge_time: (stage == Stage::Discharge).then_some(t),
        snapshot: s,
        wall_loads: None,
        pair_loads: pairs,
    }
}

/// Random ellipsoids with centres inside the cylinder (they may overlap: the
/// averager does not care), random orientations and velocities.
fn random_snapshot(rng: &mut Rng, shape: &Ellipsoid, n: usize, height: f64) -> Snapshot {
    let mut s = Snapshot::default();
    let reach = shape.bounding_radius();
    for _ in 0..n {
        let r = (R - reach) * rng.next().sqrt();
        let phi = 2.0 * PI * rng.next();
        s.position.push(DVec3::new(
            r * phi.cos(),
            r * phi.sin(),
            rng.range(reach, height),
        ));
        s.orientation.push(rng.rotation());
        s.velocity.push(DVec3::new(
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
            rng.range(-0.5, 0.0),
        ));
        s.angular_velocity.push(DVec3::ZERO);
        s.active.push(true);
    }
    s
}

/// The integral of the time-averaged solid-fraction field over the bins equals the
/// mean volume of the particles counted. Exact by construction of the coarse
/// graining (each particle's volume is split over its sample points and every point
/// lands in some bin), so the tolerance is round-off: 1e-12 relative for ~1e5
/// additions of similar magnitude. A wrong bin volume or a lost point breaks it.
#[test]
fn solid_fraction_integral_equals_particle_volume() {
    let shape = Ellipsoid::spheroid(0.004, 2.0);
    let mut rng = Rng(7);
    let settled = random_snapshot(&mut rng, &shape, 400, 0.05);
    let mut f = FlowFields::new(params(shape));
    f.observe(&observation(Stage::Settled, 0.0, &settled, None));
    let grid = f.grid().unwrap();
    assert!(grid.top() > 0.05, "grid top {} below the bed", grid.top());
    let mut counted = 0.0;
    for k in 0..6 {
        let mut s = random_snapshot(&mut rng, &shape, 400, 0.05);
        // Some particles leave (inactive) and some sit below the plate: not counted.
        for i in 0..40 {
            s.active[i + 10 * k] = false;
        }
        for i in 300..310 {
            s.position[i].z = -0.003;
        }
        counted += (0..400)
            .filter(|&i| s.active[i] && s.position[i].z >= 0.0)
            .count() as f64;
        f.observe(&observation(
            Stage::Discharge,
            0.01 * (k + 1) as f64,
            &s,
            None,
        ));
    }
    let fields = f.fields().unwrap();
    assert_eq!(fields.samples, 6);
    let expected = counted / 6.0 * shape.volume();
    assert!(
        (fields.particle_volume / expected - 1.0).abs() < 1e-12,
        "{} vs {expected}",
        fields.particle_volume
    );
    let integral = fields.integrated_volume();
    assert!(
        (integral / expected - 1.0).abs() < 1e-12,
        "integral {integral} vs particle volume {expected}"
    );
    // The settled field conserves too.
    let settled_integral: f64 = (0..grid.n_z)
        .flat_map(|iz| (0..grid.n_r).map(move |ir| (ir, iz)))
        .map(|(ir, iz)| fields.solid_fraction_settled[grid.index(ir, iz)] * grid.bin_volume(ir))
        .sum();
    assert!((settled_integral / (400.0 * shape.volume()) - 1.0).abs() < 1e-12);
}

fn lattice(
    d: f64,
    layers: usize,
    velocity: impl Fn(DVec3) -> DVec3,
    orientation: DQuat,
) -> Snapshot {
    let mut s = Snapshot::default();
    let n = (2.0 * R / d) as i32 + 2;
    for iz in 0..layers {
        for iy in -n..=n {
            for ix in -n..=n {
                let p = DVec3::new(ix as f64 * d, iy as f64 * d, (iz as f64 + 0.5) * d);
                if p.truncate().length() < R - 0.5 * d {
                    s.position.push(p);
                    s.velocity.push(velocity(p));
                    s.orientation.push(orientation);
                    s.angular_velocity.push(DVec3::ZERO);
                    s.active.push(true);
                }
            }
        }
    }
    s
}

/// Solid fraction of the lattice of [`lattice`] in bin `(ir, iz)`, by fine
/// quadrature over the bin in (r, theta, z): the independent reference.
fn exact_lattice_fraction(g: &Grid, ir: usize, iz: usize, d: f64, layers: usize) -> f64 {
    let inside = |q: DVec3| {
        let site = DVec3::new(
            (q.x / d).round() * d,
            (q.y / d).round() * d,
            ((q.z / d - 0.5).round() + 0.5) * d,
        );
        let layer = (site.z / d - 0.5).round();
        layer >= 0.0
            && layer < layers as f64
            && site.truncate().length() < R - 0.5 * d
            && (q - site).length_squared() < 0.25 * d * d
    };
    let (r1, z1) = (ir as f64 * g.dr, iz as f64 * g.dz);
    let (nr, nz) = (12, 12);
    let nt = ((2.0 * PI * (r1 + g.dr)) / (0.05 * d)).ceil() as usize;
    let (mut hit, mut total) = (0.0, 0.0);
    for a in 0..nr {
        let r = r1 + (a as f64 + 0.5) * g.dr / nr as f64;
        for c in 0..nz {
            let z = z1 + (c as f64 + 0.5) * g.dz / nz as f64;
            for b in 0..nt {
                let t = (b as f64 + 0.5) * 2.0 * PI / nt as f64;
                total += r;
                if inside(DVec3::new(r * t.cos(), r * t.sin(), z)) {
                    hit += r;
                }
            }
        }
    }
    hit / total
}

/// Local accuracy of the coarse-graining on a simple cubic lattice of touching
/// spheres (pi/6 overall): every bin of half a diameter against an independent fine
/// quadrature of the same lattice, for axis-aligned spheres (bin edges through the
/// particle centres: the worst case for a structured point set) and for randomly
/// oriented ones (as in a real bed). With 180 low-discrepancy points per particle a
/// bin edge through a particle splits its volume to about 1/180^(2/3) ~ 3% of the
/// particle, and a bin holds parts of several particles: each bin within 0.03 of the
/// reference solid fraction (0.05 in the two innermost rings), and the bins of the
/// interior together within 1% of pi/6.
#[test]
fn lattice_solid_fraction_matches_an_independent_quadrature() {
    let d = 0.004;
    let layers = 8;
    let shape = Ellipsoid::sphere(0.5 * d);
    let mut rng = Rng(11);
    for random in [false, true] {
        let mut s = lattice(d, layers, |_| DVec3::new(0.0, 0.0, -0.2), DQuat::IDENTITY);
        if random {
            for q in s.orientation.iter_mut() {
                *q = rng.rotation();
            }
        }
        let mut f = FlowFields::new(params(shape));
        f.observe(&observation(Stage::Settled, 0.0, &s, None));
        f.observe(&observation(Stage::Discharge, 0.01, &s, None));
        let fields = f.fields().unwrap();
        let g = fields.grid;
        let (mut sum, mut vol, mut worst) = (0.0, 0.0, 0.0f64);
        for iz in 0..2 * layers {
            for ir in 0..g.n_r {
                let phi = fields.solid_fraction[g.index(ir, iz)];
                let exact = exact_lattice_fraction(&g, ir, iz, d, layers);
                // The two innermost rings hold parts of only a few particles, so the cut
                // errors do not average there: 0.05 for them.
                let tolerance = if ir < 2 { 0.05 } else { 0.03 };
                worst = worst.max((phi - exact).abs() / tolerance);
                if g.r_center(ir) < R - 1.5 * d && ir >= 4 && iz >= 2 && iz + 2 < 2 * layers {
                    sum += phi * g.bin_volume(ir);
                    vol += g.bin_volume(ir);
                }
            }
        }
        assert!(
            worst < 1.0,
            "random orientations {random}: worst bin at {worst} of its tolerance"
        );
        let mean = sum / vol;
        assert!(
            (mean / (PI / 6.0) - 1.0).abs() < 0.01,
            "mean interior solid fraction {mean}"
        );
        // Uniform downward motion: the mean velocity is exact in every occupied bin,
        // the speed equals it and there is no granular temperature.
        for k in 0..g.len() {
            if fields.solid_fraction[k] > 0.0 {
                assert!((fields.velocity_z[k] + 0.2).abs() < 1e-12);
                assert!(fields.velocity_r[k].abs() < 1e-12);
                assert!((fields.speed[k] - 0.2).abs() < 1e-12);
                assert!(fields.granular_temperature[k] < 1e-12);
            }
        }
    }
}

/// A radial expansion v = alpha (x, y, 0) gives u_r = alpha r: the bin's
/// mass-weighted mean of alpha r lies within alpha dr / 2 of alpha r_centre.
#[test]
fn radial_velocity_of_an_expansion() {
    let d = 0.004;
    let alpha = 2.0;
    let s = lattice(d, 6, |p| alpha * DVec3::new(p.x, p.y, 0.0), DQuat::IDENTITY);
    let mut f = FlowFields::new(params(Ellipsoid::sphere(0.5 * d)));
    f.observe(&observation(Stage::Settled, 0.0, &s, None));
    f.observe(&observation(Stage::Discharge, 0.01, &s, None));
    let fields = f.fields().unwrap();
    let g = fields.grid;
    for iz in 1..5 {
        for ir in 1..g.n_r - 1 {
            let k = g.index(ir, iz);
            let u = fields.velocity_r[k];
            // Points carry their particle's velocity, alpha r_particle: within a
            // particle radius of the point's own r.
            assert!(
                (u - alpha * g.r_center(ir)).abs() < alpha * (0.5 * g.dr + 0.5 * d),
                "bin ({ir}, {iz}): u_r {u} vs {}",
                alpha * g.r_center(ir)
            );
            // No vertical motion; the azimuthal component is only the projection of
            // each particle's radial velocity on the e_theta of its off-centre points.
            assert!(fields.velocity_z[k].abs() < 1e-12);
            assert!(
                fields.velocity_theta[k].abs() < 0.05 * u.abs(),
                "u_theta {}",
                fields.velocity_theta[k]
            );
        }
    }
}

/// Orientation order: axes along the (downward) flow give P2 = 1, axes across it
/// -1/2, random axes about 0 (|P2| < 0.1 for ~2000 particles per sample and 20
/// samples: the standard deviation of P2 per particle is 0.3).
#[test]
fn orientation_order_against_the_flow_direction() {
    let d = 0.004;
    let shape = Ellipsoid::spheroid(d, 2.0);
    let down = |_: DVec3| DVec3::new(0.0, 0.0, -0.3);
    let along = lattice(d, 6, down, DQuat::IDENTITY);
    let across = lattice(d, 6, down, DQuat::from_rotation_y(0.5 * PI));
    for (snap, expected_flow, expected_vertical) in [(&along, 1.0, 1.0), (&across, -0.5, -0.5)] {
        let mut f = FlowFields::new(params(shape));
        f.observe(&observation(Stage::Settled, 0.0, snap, None));
        f.observe(&observation(Stage::Discharge, 0.01, snap, None));
        let fields = f.fields().unwrap();
        for k in 0..fields.grid.len() {
            if fields.solid_fraction[k] > 0.0 {
                assert!(
                    (fields.p2_flow[k] - expected_flow).abs() < 1e-9,
                    "{}",
                    fields.p2_flow[k]
                );
                assert!((fields.p2_vertical[k] - expected_vertical).abs() < 1e-9);
            }
        }
    }
    let mut rng = Rng(3);
    let mut f = FlowFields::new(params(shape));
    let base = lattice(d, 6, down, DQuat::IDENTITY);
    f.observe(&observation(Stage::Settled, 0.0, &base, None));
    for k in 0..20 {
        let mut s = base.clone();
        for q in s.orientation.iter_mut() {
            *q = rng.rotation();
        }
        f.observe(&observation(
            Stage::Discharge,
            0.01 * (k + 1) as f64,
            &s,
            None,
        ));
    }
    let fields = f.fields().unwrap();
    let (mut sum, mut w) = (0.0, 0.0);
    for k in 0..fields.grid.len() {
        if fields.solid_fraction[k] > 0.0 {
            let m = fields.solid_fraction[k] * fields.grid.bin_volume(k % fields.grid.n_r);
            sum += m * fields.p2_flow[k];
            w += m;
        }
    }
    assert!((sum / w).abs() < 0.1, "random orientations: P2 {}", sum / w);
    // Spheres carry no orientation field.
    let mut f = FlowFields::new(params(Ellipsoid::sphere(0.5 * d)));
    f.observe(&observation(Stage::Settled, 0.0, &base, None));
    f.observe(&observation(Stage::Discharge, 0.01, &base, None));
    assert!(f.fields().unwrap().p2_flow.iter().all(|p| p.is_nan()));
}

/// Coordination number from pair loads: every particle in exactly four contacts
/// gives 4 in every occupied bin; without pair loads the field is undefined.
#[test]
fn coordination_counts_pair_loads() {
    let d = 0.004;
    let s = lattice(d, 4, |_| DVec3::ZERO, DQuat::IDENTITY);
    let n = s.position.len() as u32;
    // Two interleaved rings of partners: i-(i+1) and i-(i+2), modulo n.
    let pairs: Vec<PairLoad> = (0..n)
        .flat_map(|i| {
            [1, 2].map(|k| PairLoad {
                i,
                j: (i + k) % n,
                point: DVec3::ZERO,
                force_on_i: DVec3::ZERO,
                normal: DVec3::Z,
                overlap: 0.0,
            })
        })
        .collect();
    let mut f = FlowFields::new(params(Ellipsoid::sphere(0.5 * d)));
    f.observe(&observation(Stage::Settled, 0.0, &s, Some(&pairs)));
    f.observe(&observation(Stage::Discharge, 0.01, &s, Some(&pairs)));
    let fields = f.fields().unwrap();
    let mut seen = 0;
    for k in 0..fields.grid.len() {
        if fields.solid_fraction[k] > 0.0 {
            assert!(
                (fields.coordination[k] - 4.0).abs() < 1e-12,
                "{}",
                fields.coordination[k]
            );
            seen += 1;
        }
    }
    assert!(seen > 50);
    let mut f = FlowFields::new(params(Ellipsoid::sphere(0.5 * d)));
    f.observe(&observation(Stage::Settled, 0.0, &s, None));
    f.observe(&observation(Stage::Discharge, 0.01, &s, None));
    assert!(f.fields().unwrap().coordination.iter().all(|c| c.is_nan()));
}

/// Steady mode recycles discharged particles: a particle seen below the plate and
/// then above the bed loses its band; particles that stay keep theirs.
#[test]
fn recycled_particles_lose_their_band() {
    let d = 0.004;
    let s0 = lattice(d, 10, |_| DVec3::ZERO, DQuat::IDENTITY);
    let mut f = FlowFields::new(params(Ellipsoid::sphere(0.5 * d)));
    f.observe(&observation(Stage::Settled, 0.0, &s0, None));
    let mut s1 = s0.clone();
    s1.position[0].z = -0.002;
    f.observe(&observation(Stage::Discharge, 0.01, &s1, None));
    let mut s2 = s1.clone();
    s2.position[0].z = 0.045;
    f.observe(&observation(Stage::Discharge, 0.02, &s2, None));
    let fields = f.fields().unwrap();
    let g = fields.grid;
    // The recycled particle sits alone in the top layer: its bins are unlabelled.
    let k = g.clamped(s2.position[0].truncate().length(), 0.045);
    assert!(
        fields.labelled_fraction[k] < 0.6,
        "{}",
        fields.labelled_fraction[k]
    );
    // An undisturbed lattice: each bin holds one layer, so no mixing anywhere.
    assert!(fields
        .band_std
        .iter()
        .filter(|b| b.is_finite())
        .all(|&b| b <= 0.5 + 1e-12));
}

/// Synthetic fields with a stagnant wedge `z < (r - r0) tan(alpha)` into which the
/// speed decays exponentially: the log-linear boundary interpolation is exact for
/// an exponential, so the fitted angle must match alpha to 0.5 degrees; the inner
/// radius sits where the 1% contour meets the bottom row.
#[test]
fn stagnant_wedge_angle_is_recovered() {
    for alpha_deg in [35.0f64, 50.0] {
        let grid = Grid::new(0.05, 0.0025, 0.1);
        let n = grid.len();
        let (r0, ell, v0) = (0.015, 0.002, 0.5);
        let tan = alpha_deg.to_radians().tan();
        let mut f = Fields {
            speed: vec![0.0; n],
            ..uniform_fields(grid, 0.6, v0)
        };
        for iz in 0..grid.n_z {
            for ir in 0..grid.n_r {
                let (r, z) = (grid.r_center(ir), grid.z_center(iz));
                let h = (r - r0) * tan;
                let k = grid.index(ir, iz);
                if z < h {
                    f.flow_speed[k] = v0 * ((z - h) / ell).exp();
                }
                // A mixed layer three bins wide along the wall above 40 mm.
                if ir + 3 >= grid.n_r && z > 0.04 {
                    f.band_std[k] = 1.2;
                }
            }
        }
        let zones = flow_zones(&f, &ZoneSettings::default(), 0.01, 0.004, 0.1);
        assert!((zones.orifice_speed - v0).abs() < 1e-12);
        let angle = zones.angle_deg.unwrap();
        assert!(
            (angle - alpha_deg).abs() < 0.5,
            "alpha {alpha_deg}: fitted {angle}"
        );
        // The 1% contour: z = h(r) + ell ln(0.01) meets the bottom row centre (1.25 mm).
        let r_in = r0 + (grid.z_center(0) - ell * 0.01f64.ln()) / tan;
        assert!(
            (zones.inner_radius.unwrap() - r_in).abs() < 1e-6,
            "{:?} vs {r_in}",
            zones.inner_radius
        );
        assert!(zones.stagnant_area > 0.0 && zones.stagnant[grid.index(grid.n_r - 1, 0)]);
        assert!(!zones.stagnant[grid.index(0, 0)]);
        let secant = zones.angle_secant_deg.unwrap();
        assert!((secant - alpha_deg).abs() < 2.0, "secant {secant}");
        assert!((zones.mixed_wall_mean_width.unwrap() - 3.0 * grid.dr).abs() < 1e-12);
        let (lo, hi) = zones.mixed_wall_heights.unwrap();
        assert!(
            (lo - 0.04).abs() <= grid.dz && (hi - 0.1).abs() <= grid.dz,
            "{lo} {hi}"
        );
    }
}

/// A field of uniform solid fraction `phi` and mean-flow speed `v` on `grid`.
fn uniform_fields(grid: Grid, phi: f64, v: f64) -> Fields {
    let n = grid.len();
    Fields {
        grid,
        samples: 10,
        solid_fraction: vec![phi; n],
        solid_fraction_settled: vec![phi; n],
        velocity_r: vec![0.0; n],
        velocity_z: vec![0.0; n],
        velocity_theta: vec![0.0; n],
        speed: vec![v; n],
        flow_speed: vec![v; n],
        granular_temperature: vec![0.0; n],
        coordination: vec![6.0; n],
        wall_coordination: vec![0.0; n],
        p2_flow: vec![f64::NAN; n],
        p2_vertical: vec![f64::NAN; n],
        band_mean: vec![5.0; n],
        band_std: vec![0.2; n],
        labelled_fraction: vec![1.0; n],
        particle_volume: 0.0,
    }
}

/// The grid of the corner tests: R = 50 mm in 20 rings of 2.5 mm = d_v / 2 (the
/// default bin) for d_v = 5 mm, 40 rows; orifice radius 10 mm.
const CORNER_D_V: f64 = 0.005;
const CORNER_R0: f64 = 0.01;
const CORNER_V0: f64 = 0.5;

fn corner_grid() -> Grid {
    Grid::new(0.05, 0.5 * CORNER_D_V, 0.1)
}

/// At the default bin (d_v / 2) the seed neighbourhood is the corner bin and its two
/// neighbours (centres 0.35 and 0.79 d_v from the corner; the diagonal bin is at
/// 1.06 d_v). A finer grid (d_v / 4) takes every bin whose centre is within one d_v
/// of the corner, counted here by hand: rows 0..3 hold 4, 4, 3, 2 such bins.
#[test]
fn corner_seed_neighbourhood() {
    let g = corner_grid();
    let w = g.n_r - 1;
    let mut seeds = corner_seeds(&g, CORNER_D_V);
    seeds.sort();
    let mut expected = vec![g.index(w, 0), g.index(w - 1, 0), g.index(w, 1)];
    expected.sort();
    assert_eq!(seeds, expected);
    let fine = Grid::new(0.05, 0.25 * CORNER_D_V, 0.1);
    assert_eq!(corner_seeds(&fine, CORNER_D_V).len(), 4 + 4 + 3 + 2);
    // A coarse grid (bin = 1.25 d_v) still seeds from the corner bin's two neighbours.
    let coarse = Grid::new(0.05, 1.25 * CORNER_D_V, 0.1);
    assert_eq!(corner_seeds(&coarse, CORNER_D_V).len(), 3);
}

/// The defect of the corner-bin seed: the corner bin, packed loosely by wall and
/// plate, is at solid fraction 0.29, just below the dense cut 0.3, while the 4 x 4
/// block of bins at the corner is slow (1e-4 m/s, under 1% of the orifice speed
/// 0.5 m/s) and the rest of it dense (0.6). The zone is the block less the corner
/// bin: 15 bins. By hand, rings ir = 16..19 have (2 ir + 1) = 33, 35, 37, 39, four
/// rows each, less the corner bin (ring 19): 4 (33 + 35 + 37 + 39) - 39 = 537, so the
/// volume is 537 pi dr^2 dz and the area 15 dr dz. An isolated slow dense bin
/// elsewhere stays out. Seeded from the corner bin alone this zone was empty.
#[test]
fn stagnant_zone_found_when_the_corner_bin_is_below_the_dense_cut() {
    let g = corner_grid();
    assert_eq!((g.n_r, g.dr), (20, 0.0025));
    let mut f = uniform_fields(g, 0.6, CORNER_V0);
    for iz in 0..4 {
        for ir in 16..20 {
            f.flow_speed[g.index(ir, iz)] = 1e-4;
        }
    }
    f.solid_fraction[g.index(19, 0)] = 0.29;
    f.flow_speed[g.index(8, 20)] = 1e-4;
    let z = flow_zones(&f, &ZoneSettings::default(), CORNER_R0, CORNER_D_V, 0.1);
    assert!((z.orifice_speed - CORNER_V0).abs() < 1e-12);
    let expected_volume = 537.0 * PI * g.dr * g.dr * g.dz;
    assert!(
        (z.stagnant_volume - expected_volume).abs() < 1e-12 * expected_volume,
        "{} vs {expected_volume}",
        z.stagnant_volume
    );
    assert!((z.stagnant_area - 15.0 * g.dr * g.dz).abs() < 1e-15);
    assert_eq!(z.stagnant.iter().filter(|&&s| s).count(), 15);
    assert!(!z.stagnant[g.index(19, 0)] && !z.stagnant[g.index(8, 20)]);
    assert!(z.stagnant[g.index(19, 1)] && z.stagnant[g.index(18, 0)]);
    // Columns 16..18 stand on the plate, and the wall column on its loosened corner
    // bin, each with the boundary between rows 3 and 4 at the same height (a flat
    // top, angle 0): the wall column gives its point from the bin above the corner.
    assert_eq!(z.boundary.len(), 4);
    assert!(z
        .boundary
        .iter()
        .all(|p| p.1 > 3.5 * g.dz && p.1 < 4.5 * g.dz));
    assert!(z.angle_deg.unwrap().abs() < 1e-9);
    let h = z.wall_height.expect("the wall column's boundary");
    assert!(h > 3.5 * g.dz && h < 4.5 * g.dz, "{h}");
    let r_in = z.inner_radius.unwrap();
    assert!(r_in > g.r_center(15) && r_in < g.r_center(16), "{r_in}");
    let secant = z.angle_secant_deg.expect("a secant angle");
    let expected = (h / (g.radius() - r_in)).atan().to_degrees();
    assert!((secant - expected).abs() < 1e-12, "{secant} vs {expected}");
}

/// The wider seed must not invent zones. Corner neighbourhood dense (0.6, the corner
/// bin at 0.29) but flowing at the orifice speed: no zone, even with slow dense bins
/// just outside the neighbourhood (the diagonal bin, 1.06 d_v from the corner, and a
/// block above it) or far from the corner. A slow corner neighbourhood that is not
/// dense (0.2, outside the bed) gives no zone either.
#[test]
fn no_stagnant_zone_without_a_slow_dense_corner_neighbourhood() {
    let g = corner_grid();
    let mut f = uniform_fields(g, 0.6, CORNER_V0);
    f.solid_fraction[g.index(19, 0)] = 0.29;
    f.flow_speed[g.index(18, 1)] = 1e-4;
    for iz in 2..6 {
        for ir in 15..20 {
            f.flow_speed[g.index(ir, iz)] = 1e-4;
        }
    }
    for iz in 10..14 {
        for ir in 2..6 {
            f.flow_speed[g.index(ir, iz)] = 1e-4;
        }
    }
    let z = flow_zones(&f, &ZoneSettings::default(), CORNER_R0, CORNER_D_V, 0.1);
    assert!((z.orifice_speed - CORNER_V0).abs() < 1e-12);
    assert!(z.stagnant.iter().all(|&s| !s));
    assert_eq!(z.stagnant_volume, 0.0);
    assert_eq!((z.inner_radius, z.angle_deg), (None, None));

    let mut f = uniform_fields(g, 0.6, CORNER_V0);
    for (ir, iz) in [(19, 0), (18, 0), (19, 1)] {
        f.solid_fraction[g.index(ir, iz)] = 0.2;
        f.flow_speed[g.index(ir, iz)] = 1e-4;
    }
    let z = flow_zones(&f, &ZoneSettings::default(), CORNER_R0, CORNER_D_V, 0.1);
    assert!(z.stagnant.iter().all(|&s| !s));
    assert_eq!(z.stagnant_volume, 0.0);
}

/// The observers' accumulated state goes through the checkpoint: a run stopped
/// mid-window and resumed reports exactly the same `analysis` entry (fields, zones,
/// wall stress, Janssen fits) as the uninterrupted run, and the same fields.csv.
#[test]
fn analysis_survives_stop_and_resume_exactly() {
    use ellipdem::config::scene;
    use ellipdem::run::{resume, run, Backend, RunOptions};
    let text = r#"{
      "name": "restart",
      "hopper": { "diameter": 0.04, "orifice_diameter": 0.02 },
      "particles": { "count": 150, "shape": { "kind": "spheroid", "aspect_ratio": 1.5, "equivalent_diameter": 0.005 } },
      "material": { "youngs_modulus": 2e6, "rolling_friction": 2e-5 },
      "fill": { "seed": 11 },
      "discharge": { "mode": "steady", "duration": 0.3, "measure_from": 0.05 },
      "output": { "every": 0.005, "snapshot_every": 0.1, "checkpoint_every": 0.05 }
    }"#;
    let dir = |name: &str| {
        let d = std::env::temp_dir().join(format!("ellipdem-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    };
    let opts = |d: &std::path::Path, stop: Option<f64>| RunOptions {
        backend: Backend::Cpu,
        out_dir: Some(d.to_path_buf()),
        quiet: true,
        stop_after: stop,
    };
    let straight = dir("analysis-straight");
    let a = run(
        scene::parse(text, "restart", &[]).unwrap(),
        &opts(&straight, None),
    )
    .unwrap();
    let pieces = dir("analysis-pieces");
    let first = run(
        scene::parse(text, "restart", &[]).unwrap(),
        &opts(&pieces, Some(0.17)),
    )
    .unwrap();
    assert!(!first.finished);
    let b = resume(&pieces, &opts(&pieces, None)).unwrap();
    let (x, y) = (&a.summary["analysis"], &b.summary["analysis"]);
    assert!(x["flow_fields"]["samples"].as_u64().unwrap() >= 10, "{x}");
    assert_eq!(x, y);
    assert_eq!(
        std::fs::read_to_string(straight.join("fields.csv")).unwrap(),
        std::fs::read_to_string(pieces.join("fields.csv")).unwrap()
    );
}
