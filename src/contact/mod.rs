//! Contact detection and the contact law (docs/PHYSICS.md §2–3).
//!
//! - [`geometry`]: the deepest-point solver shared by pairs and walls.
//! - [`walls`]: plane, cylinder inside, flat bottom plate with orifice rim.
//! - [`law`]: Hertz–Mindlin forces with damping, Coulomb limit and rolling friction.
//! - [`material`]: material properties, pair mixing, restitution calibration.
//!
//! Mirrored by `shaders/contact_detect.wgsl` and `shaders/contact_force.wgsl`.

pub mod geometry;
pub mod law;
pub mod material;
pub mod walls;

use crate::shape::{Curvature, Ellipsoid, Pose};
use geometry::{
    deepest_point_with, finish_warm_solve, warm_pair_newton, DeepestPoint, Quadric, SolveInput,
    SolverSettings, WarmPoint,
};
use glam::{DMat3, DVec3};

/// Which quantity is the normal overlap `delta_n` (docs/PHYSICS.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverlapDefinition {
    /// `(C_i - C_j) . n`, as modern superquadric codes use. The default.
    #[default]
    Projected,
    /// `|C_i - C_j|`, the source paper's literal definition.
    DeepestDistance,
}

impl OverlapDefinition {
    pub fn name(self) -> &'static str {
        match self {
            OverlapDefinition::Projected => "projected",
            OverlapDefinition::DeepestDistance => "deepest_distance",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "projected" => Some(Self::Projected),
            "deepest_distance" => Some(Self::DeepestDistance),
            _ => None,
        }
    }

    fn overlap(self, deepest_i: DVec3, deepest_j: DVec3, normal: DVec3) -> f64 {
        match self {
            OverlapDefinition::Projected => (deepest_i - deepest_j).dot(normal),
            OverlapDefinition::DeepestDistance => (deepest_i - deepest_j).length(),
        }
    }
}

/// The geometry of one contact: what the contact law needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactGeometry {
    pub in_contact: bool,
    /// Unit normal from `i` into `j` (for walls: from the particle into the wall).
    pub normal: DVec3,
    /// Normal overlap `delta_n` (m), positive in contact.
    pub overlap: f64,
    /// Contact point: midpoint of the deepest points (world, m).
    pub point: DVec3,
    /// Deepest point of `i` (surface of `i`, deepest inside `j`), world.
    pub deepest_i: DVec3,
    /// Deepest point of `j` (or its wall counterpart), world.
    pub deepest_j: DVec3,
    /// Hertz reduced radius `R*` (m).
    pub reduced_radius: f64,
    /// Solver iterations spent on this contact (its deepest points: one when the first
    /// lies outside the other body).
    pub iterations: u32,
    pub converged: bool,
    /// Whether any deepest point needed the exact cold solve.
    pub cold_start: bool,
}

impl ContactGeometry {
    pub fn none(iterations: u32, converged: bool) -> Self {
        Self {
            in_contact: false,
            normal: DVec3::ZERO,
            overlap: 0.0,
            point: DVec3::ZERO,
            deepest_i: DVec3::ZERO,
            deepest_j: DVec3::ZERO,
            reduced_radius: 0.0,
            iterations,
            converged,
            cold_start: false,
        }
    }
}

/// Warm start of a pair: both deepest points in their own body frames.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PairWarmStart {
    pub i: WarmPoint,
    pub j: WarmPoint,
}

/// Hertz reduced radius from the principal curvatures of the two surfaces
/// (Johnson, Contact Mechanics, §4.1):
/// `A'+B' = (k1i+k2i+k1j+k2j)/2`,
/// `B'-A' = 1/2 sqrt((k1i-k2i)^2 + (k1j-k2j)^2 + 2(k1i-k2i)(k1j-k2j) cos 2phi)`,
/// `R* = 1/(2 sqrt(A'B'))`, with `phi` the angle between the `k1` directions in the
/// contact plane. Conforming contacts (`A'B' <= 0`: a particle flatter than the concave
/// wall it touches, never the case in a hopper) have no Hertz radius; they get the
/// largest principal radius of `i`.
pub fn reduced_radius(ci: &Curvature, cj: &Curvature, normal: DVec3) -> f64 {
    // Grouped so that swapping i and j gives bitwise the same R*.
    let sum = 0.5 * ((ci.k1 + ci.k2) + (cj.k1 + cj.k2));
    let di = ci.k1 - ci.k2;
    let dj = cj.k1 - cj.k2;
    let cos_2phi = {
        let pi = ci.dir1 - normal * ci.dir1.dot(normal);
        let pj = cj.dir1 - normal * cj.dir1.dot(normal);
        let denom = (pi.length_squared() * pj.length_squared()).sqrt();
        if denom > 0.0 {
            let c = pi.dot(pj) / denom;
            2.0 * c * c - 1.0
        } else {
            1.0
        }
    };
    let diff = 0.5
        * ((di * di + dj * dj) + 2.0 * (di * dj) * cos_2phi)
            .max(0.0)
            .sqrt();
    let a_prime = 0.5 * (sum - diff);
    let b_prime = 0.5 * (sum + diff);
    let product = a_prime * b_prime;
    if product > 0.0 {
        0.5 / product.sqrt()
    } else {
        1.0 / ci.k2.max(f64::MIN_POSITIVE)
    }
}

/// One body's surface at its deepest point, as the pair's normal and `R*` read it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint<'a> {
    /// The body's world shape matrix `Q`.
    pub shape_matrix: &'a DMat3,
    /// Unit outward normal, `Q x / |Q x|` (`x` the point from the centre; `grad F = 2 Q x`).
    pub outward: DVec3,
    /// `1 / |Q x|`.
    pub inverse_gradient: f64,
}

impl<'a> SurfacePoint<'a> {
    /// The surface point `offset` from the centre of a body with shape matrix `q`. The
    /// normal is bitwise `(Q x).normalize()`, which multiplies by the same reciprocal.
    pub fn at(shape_matrix: &'a DMat3, offset: DVec3) -> Self {
        let gradient = *shape_matrix * offset;
        let inverse_gradient = 1.0 / gradient.length();
        Self {
            shape_matrix,
            outward: gradient * inverse_gradient,
            inverse_gradient,
        }
    }

    /// The shape operator `K_ab = w_a . Q w_b / |Q x|` as `(K_11, K_12, K_22)`, on the
    /// basis `u` projected onto the body's own tangent plane (`w = (I - m m^T) u`, `m`
    /// its normal): an overlap tilts that plane from the contact plane, and the
    /// projection keeps the tilt out of the operator to first order.
    fn shape_operator(&self, u1: DVec3, u2: DVec3) -> DVec3 {
        let m = self.outward;
        let (w1, w2) = (u1 - m * m.dot(u1), u2 - m * m.dot(u2));
        let (q1, q2) = (*self.shape_matrix * w1, *self.shape_matrix * w2);
        DVec3::new(w1.dot(q1), w1.dot(q2), w2.dot(q2)) * self.inverse_gradient
    }
}

/// Hertz reduced radius of an ellipsoid pair from the two shape operators on the contact
/// plane (docs/PHYSICS.md §2): with `u_1`, `u_2` an orthonormal basis of the plane normal
/// to `normal` and `K` each body's [`SurfacePoint::shape_operator`] on it,
/// `R* = 1 / sqrt(det(K_i + K_j))`. That is Johnson's `1/(2 sqrt(A'B'))` of
/// [`reduced_radius`] (`A'B' = det(K_i + K_j)/4`, the product of the relative principal
/// curvatures over 4) without the two eigen-decompositions: at a solved pair the bodies'
/// tangent planes are the contact plane. The basis comes from the normal's sign-free
/// direction, so swapping `i` and `j` gives bitwise the same `R*`.
pub fn pair_reduced_radius(i: &SurfacePoint, j: &SurfacePoint, normal: DVec3) -> f64 {
    let (u1, u2) = crate::shape::tangent_basis(normal * 1.0f64.copysign(normal.z));
    let k = i.shape_operator(u1, u2) + j.shape_operator(u1, u2);
    let determinant = k.x * k.z - k.y * k.y;
    if determinant > 0.0 {
        1.0 / determinant.sqrt()
    } else {
        // Not reached by two convex bodies (both operators are positive definite); the
        // mean-curvature radius keeps a finite answer.
        2.0 / (k.x + k.z).max(f64::MIN_POSITIVE)
    }
}

/// The two matrices a body's deepest-point solves read, `R` and the shape matrix
/// `Q = R diag(a^-2) R^T`: an engine that solves many pairs builds them once per body
/// and step. The pose-taking functions here build them the same way, so both routes
/// give the same bits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyMatrices {
    pub rotation: DMat3,
    pub shape_matrix: DMat3,
}

impl BodyMatrices {
    pub fn new(shape: &Ellipsoid, pose: &Pose) -> Self {
        Self {
            rotation: pose.rotation(),
            shape_matrix: shape.shape_matrix(pose),
        }
    }
}

/// An ellipsoid where it is: a view of its shape, centre and matrices (no copies of
/// the matrices for each of a body's candidate pairs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacedEllipsoid<'a> {
    pub shape: &'a Ellipsoid,
    pub center: DVec3,
    pub matrices: &'a BodyMatrices,
}

/// Builds both bodies' matrices and runs `f` on their placed views: the pose-taking
/// entry points' way into the placed ones.
fn with_placed<R>(
    shape_i: &Ellipsoid,
    pose_i: &Pose,
    shape_j: &Ellipsoid,
    pose_j: &Pose,
    f: impl FnOnce(&PlacedEllipsoid, &PlacedEllipsoid) -> R,
) -> R {
    let (matrices_i, matrices_j) = (
        BodyMatrices::new(shape_i, pose_i),
        BodyMatrices::new(shape_j, pose_j),
    );
    let body_i = PlacedEllipsoid {
        shape: shape_i,
        center: pose_i.center,
        matrices: &matrices_i,
    };
    let body_j = PlacedEllipsoid {
        shape: shape_j,
        center: pose_j.center,
        matrices: &matrices_j,
    };
    f(&body_i, &body_j)
}

/// What the cheap tests before a deepest-point solve decide.
enum Prefilter {
    /// Bounding spheres apart: no contact, no warm start kept.
    Apart,
    /// Two spheres: the closed form.
    Spheres(ContactGeometry),
    /// Separated along the centre line: no contact, the warm start kept.
    Separated,
    /// Solve the deepest points (the second only when the first is inside the other body).
    Solve,
}

fn prefilter(body_i: &PlacedEllipsoid, body_j: &PlacedEllipsoid) -> Prefilter {
    let (shape_i, shape_j) = (body_i.shape, body_j.shape);
    let separation = body_j.center - body_i.center;
    let reach = shape_i.bounding_radius() + shape_j.bounding_radius();
    if separation.length_squared() >= reach * reach {
        return Prefilter::Apart;
    }
    if shape_i.is_sphere() && shape_j.is_sphere() {
        let pose = |center| Pose::new(center, glam::DQuat::IDENTITY);
        return Prefilter::Spheres(sphere_pair(
            shape_i.semi_axes.x,
            &pose(body_i.center),
            shape_j.semi_axes.x,
            &pose(body_j.center),
        ));
    }
    if separated_along_center_line(body_i, body_j) {
        return Prefilter::Separated;
    }
    Prefilter::Solve
}

/// Contact between two ellipsoids. Spheres take the closed form; others solve the
/// deepest points (warm-started when `warm` is given; `j`'s only when `i`'s lies inside
/// `j`). Returns the geometry and the
/// warm start for the next step (`None` when the bounding spheres are apart).
pub fn pair_contact(
    shape_i: &Ellipsoid,
    pose_i: &Pose,
    shape_j: &Ellipsoid,
    pose_j: &Pose,
    warm: Option<PairWarmStart>,
    overlap_definition: OverlapDefinition,
    settings: &SolverSettings,
) -> (ContactGeometry, Option<PairWarmStart>) {
    with_placed(shape_i, pose_i, shape_j, pose_j, |i, j| {
        placed_pair_contact(
            i,
            j,
            warm,
            overlap_definition,
            settings,
            SolveOrder::Sequential,
        )
    })
}

/// How a pair's two warm-started Newton solves are scheduled. The answer is the same bit
/// for bit either way; only the time differs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveOrder {
    /// `j`'s solve only once `i`'s point is found inside `j`: a pair apart costs one solve.
    Sequential,
    /// Both solves side by side ([`geometry::warm_pair_newton`]), `j`'s kept only if
    /// needed: each solve is a chain of dependent divisions, and two chains together let
    /// the processor overlap them. For a pair that touched at the last step, which most
    /// likely still does.
    Lockstep,
}

/// [`pair_contact`] for bodies whose matrices are built already (an engine builds
/// them once per body and step).
pub fn placed_pair_contact(
    body_i: &PlacedEllipsoid,
    body_j: &PlacedEllipsoid,
    warm: Option<PairWarmStart>,
    overlap_definition: OverlapDefinition,
    settings: &SolverSettings,
    order: SolveOrder,
) -> (ContactGeometry, Option<PairWarmStart>) {
    match prefilter(body_i, body_j) {
        Prefilter::Apart => (ContactGeometry::none(0, true), None),
        Prefilter::Spheres(g) => (g, None),
        Prefilter::Separated => (ContactGeometry::none(0, true), warm),
        Prefilter::Solve => {
            placed_ellipsoid_pair(body_i, body_j, warm, overlap_definition, settings, order)
        }
    }
}

/// Exact-or-conservative prefilter (docs/PHYSICS.md §2): the slabs of the two bodies along the
/// centre line, `h_i(u) + h_j(-u)` with `h(u) = |diag(a) R^T u|` the support extent,
/// do not reach each other, so the plane normal to `u` separates them and they
/// cannot touch. Never drops a real contact; rejects about half of the bounding-sphere
/// candidates of a dense spheroid packing for the price of two matrix products.
///
/// The extent is homogeneous of degree one, `h(s) = |s| h(s/|s|)`, so the test runs on
/// the separation `s` itself, `h_i(s) + h_j(s) < |s|^2`: no square root for the distance
/// and no division for the unit vector.
pub fn separated_along_center_line(body_i: &PlacedEllipsoid, body_j: &PlacedEllipsoid) -> bool {
    let separation = body_j.center - body_i.center;
    let distance_squared = separation.length_squared();
    if distance_squared == 0.0 {
        return false;
    }
    let extent = |body: &PlacedEllipsoid| {
        body.shape
            .support_extent(body.matrices.rotation.transpose() * separation)
    };
    extent(body_i) + extent(body_j) < distance_squared
}

/// The gap between the slabs of two bodies along their centre line,
/// `G = |s| - h_i(u) - h_j(u)` with `s = c_j - c_i`, `u = s/|s|` and `h` the support extent
/// of [`separated_along_center_line`], and `|s|` itself: `G > 0` is that test's
/// "separated". Built from the orientations directly, for list builds (docs/ENGINES.md,
/// "Orientation margin"); a coincident pair has `|s| = 0` and no gap (`-inf`).
pub fn center_line_gap(
    shape_i: &Ellipsoid,
    pose_i: &Pose,
    shape_j: &Ellipsoid,
    pose_j: &Pose,
) -> (f64, f64) {
    let separation = pose_j.center - pose_i.center;
    let distance = separation.length();
    if distance == 0.0 {
        return (0.0, f64::NEG_INFINITY);
    }
    let u = separation / distance;
    let extent =
        |shape: &Ellipsoid, pose: &Pose| shape.support_extent(pose.orientation.inverse() * u);
    (
        distance,
        distance - extent(shape_i, pose_i) - extent(shape_j, pose_j),
    )
}

/// Sphere–sphere closed form: `delta_n = r_i + r_j - |c_j - c_i|`, `R* = r_i r_j/(r_i + r_j)`.
pub fn sphere_pair(radius_i: f64, pose_i: &Pose, radius_j: f64, pose_j: &Pose) -> ContactGeometry {
    let separation = pose_j.center - pose_i.center;
    let distance = separation.length();
    let overlap = radius_i + radius_j - distance;
    if overlap <= 0.0 || distance == 0.0 {
        return ContactGeometry::none(0, true);
    }
    let normal = separation / distance;
    let deepest_i = pose_i.center + normal * radius_i;
    let deepest_j = pose_j.center - normal * radius_j;
    ContactGeometry {
        in_contact: true,
        normal,
        overlap,
        point: 0.5 * (deepest_i + deepest_j),
        deepest_i,
        deepest_j,
        reduced_radius: radius_i * radius_j / (radius_i + radius_j),
        iterations: 0,
        converged: true,
        cold_start: false,
    }
}

/// The two deepest points of an ellipsoid pair, each relative to its own centre.
pub fn pair_deepest_points(
    shape_i: &Ellipsoid,
    pose_i: &Pose,
    shape_j: &Ellipsoid,
    pose_j: &Pose,
    warm: Option<PairWarmStart>,
    settings: &SolverSettings,
) -> (DeepestPoint, DeepestPoint) {
    with_placed(shape_i, pose_i, shape_j, pose_j, |i, j| {
        placed_deepest_points(i, j, warm, settings)
    })
}

fn placed_deepest_points(
    body_i: &PlacedEllipsoid,
    body_j: &PlacedEllipsoid,
    warm: Option<PairWarmStart>,
    settings: &SolverSettings,
) -> (DeepestPoint, DeepestPoint) {
    let separation = body_j.center - body_i.center;
    // Each solve works relative to its own body's centre, so the swapped call of the
    // pair sees exactly negated offsets and returns bitwise-mirrored points.
    let potential_j = Quadric::ellipsoid(body_j.matrices.shape_matrix, separation);
    let potential_i = Quadric::ellipsoid(body_i.matrices.shape_matrix, -separation);
    let point_i = deepest_point_of(body_i, &potential_j, warm.map(|w| w.i), settings);
    let point_j = deepest_point_of(body_j, &potential_i, warm.map(|w| w.j), settings);
    (point_i, point_j)
}

/// What the deepest-point solve of `body` against `other` reads.
fn solve_input<'a>(body: &'a PlacedEllipsoid, other: &'a Quadric) -> SolveInput<'a> {
    SolveInput {
        shape: body.shape,
        rotation: &body.matrices.rotation,
        shape_matrix: &body.matrices.shape_matrix,
        other,
    }
}

/// The deepest point of `body` with respect to the other body's potential `other`.
fn deepest_point_of(
    body: &PlacedEllipsoid,
    other: &Quadric,
    warm: Option<WarmPoint>,
    settings: &SolverSettings,
) -> DeepestPoint {
    deepest_point_with(
        body.shape,
        &body.matrices.rotation,
        &body.matrices.shape_matrix,
        other,
        warm,
        settings,
    )
}

/// The general ellipsoid path (two deepest-point solves), also for spheres; the
/// scene normally takes [`pair_contact`], which routes sphere pairs to [`sphere_pair`].
pub fn ellipsoid_pair(
    shape_i: &Ellipsoid,
    pose_i: &Pose,
    shape_j: &Ellipsoid,
    pose_j: &Pose,
    warm: Option<PairWarmStart>,
    overlap_definition: OverlapDefinition,
    settings: &SolverSettings,
) -> (ContactGeometry, Option<PairWarmStart>) {
    with_placed(shape_i, pose_i, shape_j, pose_j, |i, j| {
        placed_ellipsoid_pair(
            i,
            j,
            warm,
            overlap_definition,
            settings,
            SolveOrder::Sequential,
        )
    })
}

/// [`ellipsoid_pair`] for bodies whose matrices are built already.
pub fn placed_ellipsoid_pair(
    body_i: &PlacedEllipsoid,
    body_j: &PlacedEllipsoid,
    warm: Option<PairWarmStart>,
    overlap_definition: OverlapDefinition,
    settings: &SolverSettings,
    order: SolveOrder,
) -> (ContactGeometry, Option<PairWarmStart>) {
    let separation = body_j.center - body_i.center;
    let other_of_i = Quadric::ellipsoid(body_j.matrices.shape_matrix, separation);
    let other_of_j = Quadric::ellipsoid(body_i.matrices.shape_matrix, -separation);
    let (input_i, input_j) = (
        solve_input(body_i, &other_of_i),
        solve_input(body_j, &other_of_j),
    );
    // Lockstep needs both warm starts (the same bits as one solve after the other); j's
    // answer counts only if i's point lies inside j, below.
    let both_warm = |w: &PairWarmStart| w.i.multiplier > 0.0 && w.j.multiplier > 0.0;
    let lockstep = warm.filter(|w| order == SolveOrder::Lockstep && both_warm(w));
    let (point_i, newton_j) = match lockstep {
        Some(w) => {
            let (newton_i, newton_j) = warm_pair_newton(&input_i, w.i, &input_j, w.j, settings);
            (
                finish_warm_solve(newton_i, &input_i, settings),
                Some(newton_j),
            )
        }
        None => (
            deepest_point_of(body_i, &other_of_i, warm.map(|w| w.i), settings),
            None,
        ),
    };
    let warm_point = |body: &PlacedEllipsoid, point: &DeepestPoint| WarmPoint {
        body_offset: body.matrices.rotation.transpose() * point.offset,
        multiplier: point.multiplier,
    };
    if !(point_i.potential < 0.0) {
        // No point of i lies inside j, so the bodies do not overlap, whatever j's
        // deepest point (docs/PHYSICS.md §2): j's solve is left out, and its warm start
        // kept as it was (none: a zero multiplier, which starts cold).
        let kept_j = warm.map_or(
            WarmPoint {
                body_offset: DVec3::ZERO,
                multiplier: 0.0,
            },
            |w| w.j,
        );
        let mut none = ContactGeometry::none(point_i.iterations, point_i.converged);
        none.cold_start = point_i.cold_start;
        return (
            none,
            Some(PairWarmStart {
                i: warm_point(body_i, &point_i),
                j: kept_j,
            }),
        );
    }
    let point_j = match newton_j {
        Some(newton) => finish_warm_solve(newton, &input_j, settings),
        None => deepest_point_of(body_j, &other_of_j, warm.map(|w| w.j), settings),
    };
    let next_warm = PairWarmStart {
        i: warm_point(body_i, &point_i),
        j: warm_point(body_j, &point_j),
    };
    let iterations = point_i.iterations + point_j.iterations;
    let converged = point_i.converged && point_j.converged;
    // Contact iff the deepest point of i lies inside j (docs/PHYSICS.md §2).
    if !(point_i.potential < 0.0 && point_j.potential < 0.0) {
        let mut none = ContactGeometry::none(iterations, converged);
        none.cold_start = point_i.cold_start || point_j.cold_start;
        return (none, Some(next_warm));
    }
    let deepest_i = body_i.center + point_i.offset;
    let deepest_j = body_j.center + point_j.offset;
    let surface_i = SurfacePoint::at(&body_i.matrices.shape_matrix, point_i.offset);
    let surface_j = SurfacePoint::at(&body_j.matrices.shape_matrix, point_j.offset);
    // Mean of i's outward normal at C_i and j's inward normal at C_j (never C_i - C_j).
    let normal = (surface_i.outward - surface_j.outward).normalize();
    let overlap = overlap_definition.overlap(deepest_i, deepest_j, normal);
    let reduced_radius = pair_reduced_radius(&surface_i, &surface_j, normal);
    (
        ContactGeometry {
            in_contact: overlap > 0.0,
            normal,
            overlap,
            point: 0.5 * (deepest_i + deepest_j),
            deepest_i,
            deepest_j,
            reduced_radius,
            iterations,
            converged,
            cold_start: point_i.cold_start || point_j.cold_start,
        },
        Some(next_warm),
    )
}

/// Residual of the Lagrange condition at a deepest point: the sine of the angle
/// between `grad G` and `-grad F_i` (zero at an exact solution).
pub fn lagrange_residual(shape_matrix_i: &DMat3, other: &Quadric, offset: DVec3) -> f64 {
    let gi = (*shape_matrix_i * offset).normalize();
    let gj = other.half_gradient(offset).normalize();
    gi.cross(gj).length()
}
