//! Ellipsoid geometry (docs/PHYSICS.md §1): semi-axes along the body axes, a body-to-world
//! quaternion, mass properties, the shape function and its derivatives, and the
//! principal curvatures that the Hertz reduced radius needs (docs/PHYSICS.md §2).
//!
//! Mirrored in WGSL by `shaders/common/ellipsoid.wgsl`.

use glam::{DMat3, DQuat, DVec3};
use std::f64::consts::PI;

/// An ellipsoid's shape: semi-axes `a1, a2, a3` (m) along body x, y, z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipsoid {
    pub semi_axes: DVec3,
}

/// Where a body is: centre (m) and unit quaternion rotating body to world,
/// `p_world = R(q) p_body + c`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub center: DVec3,
    pub orientation: DQuat,
}

impl Pose {
    pub fn new(center: DVec3, orientation: DQuat) -> Self {
        Self {
            center,
            orientation,
        }
    }
    pub fn to_body(&self, world: DVec3) -> DVec3 {
        self.orientation.inverse() * (world - self.center)
    }
    pub fn to_world(&self, body: DVec3) -> DVec3 {
        self.orientation * body + self.center
    }
    pub fn rotation(&self) -> DMat3 {
        DMat3::from_quat(self.orientation)
    }
}

/// Principal curvatures (1/m) of a surface at a point, `k1 >= k2`, with their
/// unit directions in world coordinates (tangent to the surface).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Curvature {
    pub k1: f64,
    pub k2: f64,
    pub dir1: DVec3,
    pub dir2: DVec3,
}

impl Ellipsoid {
    pub fn new(semi_axes: DVec3) -> Self {
        Self { semi_axes }
    }

    pub fn sphere(radius: f64) -> Self {
        Self::new(DVec3::splat(radius))
    }

    /// Spheroid with its symmetry axis on body z (docs/PHYSICS.md §1): `a1 = a2 = (d_v/2) AR^(-1/3)`,
    /// `a3 = (d_v/2) AR^(2/3)`, so the volume equals that of a sphere of diameter `d_v`.
    pub fn spheroid(equivalent_diameter: f64, aspect_ratio: f64) -> Self {
        let r = 0.5 * equivalent_diameter;
        let equatorial = r * aspect_ratio.powf(-1.0 / 3.0);
        let polar = r * aspect_ratio.powf(2.0 / 3.0);
        Self::new(DVec3::new(equatorial, equatorial, polar))
    }

    /// Departure from a sphere, `a_max - a_min`: the most a support extent changes per
    /// radian that its direction turns in the body frame (docs/ENGINES.md, "Orientation
    /// margin"); 0 exactly for a sphere.
    pub fn departure(&self) -> f64 {
        self.semi_axes.max_element() - self.semi_axes.min_element()
    }

    /// Exactly equal semi-axes: the scene may take the sphere fast path.
    pub fn is_sphere(&self) -> bool {
        self.semi_axes.x == self.semi_axes.y && self.semi_axes.y == self.semi_axes.z
    }

    pub fn volume(&self) -> f64 {
        4.0 / 3.0 * PI * self.semi_axes.x * self.semi_axes.y * self.semi_axes.z
    }

    /// Diameter of the sphere of equal volume.
    pub fn equivalent_diameter(&self) -> f64 {
        2.0 * (self.semi_axes.x * self.semi_axes.y * self.semi_axes.z).cbrt()
    }

    pub fn mass(&self, density: f64) -> f64 {
        density * self.volume()
    }

    /// Principal moments of inertia about the body axes, `m/5 (a2²+a3², a1²+a3², a1²+a2²)`.
    pub fn principal_inertia(&self, mass: f64) -> DVec3 {
        let a2 = self.semi_axes * self.semi_axes;
        mass / 5.0 * DVec3::new(a2.y + a2.z, a2.x + a2.z, a2.x + a2.y)
    }

    /// Radius of the smallest sphere about the centre that holds the body.
    pub fn bounding_radius(&self) -> f64 {
        self.semi_axes.max_element()
    }

    /// Smallest principal radius of curvature anywhere on the surface, `a_min²/a_max`
    /// (at the tip of the longest axis). Sets the Rayleigh time step (docs/PHYSICS.md §4).
    pub fn min_radius_of_curvature(&self) -> f64 {
        let a_min = self.semi_axes.min_element();
        a_min * a_min / self.semi_axes.max_element()
    }

    /// `diag(a1^-2, a2^-2, a3^-2)`: the shape matrix in the body frame.
    pub fn inverse_square_axes(&self) -> DVec3 {
        DVec3::ONE / (self.semi_axes * self.semi_axes)
    }

    /// World shape matrix `Q = R diag(a^-2) R^T`, so that `F(x) = (x-c)^T Q (x-c) - 1`.
    pub fn shape_matrix(&self, pose: &Pose) -> DMat3 {
        let r = pose.rotation();
        r * DMat3::from_diagonal(self.inverse_square_axes()) * r.transpose()
    }

    /// `S = R diag(a²) R^T`, the inverse of the shape matrix; `S n / sqrt(n^T S n)` is the
    /// support offset in direction `n`.
    pub fn support_matrix(&self, pose: &Pose) -> DMat3 {
        let r = pose.rotation();
        r * DMat3::from_diagonal(self.semi_axes * self.semi_axes) * r.transpose()
    }

    /// Shape function (geometric potential), negative inside, zero on the surface.
    pub fn shape_function(&self, pose: &Pose, world: DVec3) -> f64 {
        let b = pose.to_body(world);
        (b * b * self.inverse_square_axes()).element_sum() - 1.0
    }

    /// Gradient of the shape function in world coordinates, `2 Q (x - c)`.
    pub fn gradient(&self, pose: &Pose, world: DVec3) -> DVec3 {
        let b = pose.to_body(world);
        pose.orientation * (2.0 * b * self.inverse_square_axes())
    }

    /// Outward unit normal at (or near) a surface point.
    pub fn outward_normal(&self, pose: &Pose, world: DVec3) -> DVec3 {
        self.gradient(pose, world).normalize()
    }

    /// Half the body's width along the unit direction `body_direction` (body frame):
    /// its support function `|diag(a) u|`. A plane normal to the direction through the
    /// centre has the surface this far away on each side.
    pub fn support_extent(&self, body_direction: DVec3) -> f64 {
        (self.semi_axes * body_direction).length()
    }

    /// Point of the surface farthest along `direction` (world, need not be unit).
    pub fn support_point(&self, pose: &Pose, direction: DVec3) -> DVec3 {
        let body_dir = pose.orientation.inverse() * direction;
        let scaled = self.semi_axes * self.semi_axes * body_dir;
        let norm = (body_dir * scaled).element_sum().sqrt();
        pose.to_world(scaled / norm)
    }

    /// Principal curvatures at a surface point (world coordinates), positive for this
    /// convex surface. The shape operator of an implicit surface is `P H P / |grad F|`
    /// on the tangent plane (`P = I - n n^T`); for the ellipsoid `H = 2 diag(a^-2)` in
    /// the body frame, so the 2x2 eigenproblem below is exact.
    pub fn principal_curvatures(&self, pose: &Pose, world: DVec3) -> Curvature {
        let (k1, k2, dir1, dir2) = self.body_curvatures(pose.to_body(world));
        Curvature {
            k1,
            k2,
            dir1: pose.orientation * dir1,
            dir2: pose.orientation * dir2,
        }
    }

    /// `(k1, k2, dir1, dir2)` at the surface point `body`, directions in the body
    /// frame: the eigen-pairs of the shape operator `P H P / |grad F|` in the tangent
    /// plane (`F = x^T diag(a^-2) x - 1`).
    fn body_curvatures(&self, body: DVec3) -> (f64, f64, DVec3, DVec3) {
        let inv_sq = self.inverse_square_axes();
        let grad = 2.0 * body * inv_sq;
        let inverse_norm = 1.0 / grad.length();
        let n = grad * inverse_norm;
        let (t1, t2) = tangent_basis(n);
        let hess = |u: DVec3, v: DVec3| 2.0 * (u * v * inv_sq).element_sum() * inverse_norm;
        let (s11, s12, s22) = (hess(t1, t1), hess(t1, t2), hess(t2, t2));
        let (k1, k2, c, s) = symmetric_2x2_eigen(s11, s12, s22);
        (k1, k2, c * t1 + s * t2, -s * t1 + c * t2)
    }
}

/// Two unit vectors that with `n` form a right-handed orthonormal frame. Branch
/// chosen for numerical safety (Duff et al. 2017, "Building an orthonormal basis, revisited").
pub fn tangent_basis(n: DVec3) -> (DVec3, DVec3) {
    let sign = 1.0f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        DVec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// Eigen-decomposition of `[[s11, s12], [s12, s22]]`: returns `(l1, l2, c, s)` with
/// `l1 >= l2` and `(c, s) = (cos theta, sin theta)` the unit eigenvector of `l1`, where
/// `tan(2 theta) = 2 s12 / (s11 - s22)` and `theta` in `(-pi/2, pi/2]` (the angle
/// `atan2(s12, (s11 - s22)/2) / 2`).
///
/// The half angle comes from `cos 2theta` and `sin 2theta` algebraically, with no
/// trigonometric call (one ellipsoid contact needs two of these): the larger of `c`
/// and `|s|` from `sqrt((1 +- cos 2theta)/2)`, the other from `sin 2theta = 2 s c`, so
/// both keep full relative precision. It agrees with the `atan2`/`cos`/`sin` form to a
/// few units in the last place (tested below).
pub fn symmetric_2x2_eigen(s11: f64, s12: f64, s22: f64) -> (f64, f64, f64, f64) {
    let mean = 0.5 * (s11 + s22);
    let half_diff = 0.5 * (s11 - s22);
    let radius = (half_diff * half_diff + s12 * s12).sqrt();
    let (l1, l2) = (mean + radius, mean - radius);
    if radius == 0.0 {
        return (l1, l2, 1.0, 0.0);
    }
    let (cos_2theta, sin_2theta) = (half_diff / radius, s12 / radius);
    let (c, s) = if cos_2theta >= 0.0 {
        let c = (0.5 * (1.0 + cos_2theta)).sqrt();
        (c, sin_2theta / (2.0 * c))
    } else {
        let s = (0.5 * (1.0 - cos_2theta)).sqrt().copysign(sin_2theta);
        (sin_2theta / (2.0 * s), s)
    };
    (l1, l2, c, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_pose(seed: u64) -> Pose {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let q =
            DQuat::from_xyzw(next() - 0.5, next() - 0.5, next() - 0.5, next() - 0.5).normalize();
        Pose::new(DVec3::new(next(), next(), next()), q)
    }

    #[test]
    fn spheroid_keeps_volume_and_aspect_ratio() {
        for ar in [0.2, 0.3, 1.0, 2.0, 5.0] {
            let e = Ellipsoid::spheroid(0.01, ar);
            let sphere = Ellipsoid::sphere(0.005);
            assert!((e.volume() / sphere.volume() - 1.0).abs() < 1e-14);
            assert!((e.semi_axes.z / e.semi_axes.x - ar).abs() < 1e-13 * ar);
            assert!((e.equivalent_diameter() - 0.01).abs() < 1e-16);
        }
    }

    #[test]
    fn sphere_curvature_is_inverse_radius_everywhere() {
        let e = Ellipsoid::sphere(0.02);
        let pose = random_pose(3);
        let p = e.support_point(&pose, DVec3::new(0.3, -0.2, 0.9));
        let c = e.principal_curvatures(&pose, p);
        assert!((c.k1 - 50.0).abs() < 1e-10 && (c.k2 - 50.0).abs() < 1e-10);
    }

    #[test]
    fn curvature_at_axis_tips_matches_closed_form() {
        // At the tip of axis a3 the principal radii are a1²/a3 and a2²/a3, along body x and y.
        let e = Ellipsoid::new(DVec3::new(3.0, 2.0, 1.0));
        let pose = random_pose(7);
        let tip = pose.to_world(DVec3::new(0.0, 0.0, 1.0));
        let c = e.principal_curvatures(&pose, tip);
        assert!((c.k1 - 1.0 / 4.0 * 1.0).abs() < 1e-12, "k1 {}", c.k1); // a3/a2² = 1/4
        assert!((c.k2 - 1.0 / 9.0).abs() < 1e-12, "k2 {}", c.k2); // a3/a1² = 1/9
        let body_dir1 = pose.orientation.inverse() * c.dir1;
        assert!((body_dir1.y.abs() - 1.0).abs() < 1e-12);
        let tip_a = pose.to_world(DVec3::new(3.0, 0.0, 0.0));
        let c = e.principal_curvatures(&pose, tip_a);
        assert!((c.k1 - 3.0).abs() < 1e-12 && (c.k2 - 3.0 / 4.0).abs() < 1e-12);
        assert!((e.min_radius_of_curvature() - 1.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn gauss_curvature_matches_closed_form_at_a_generic_point() {
        // K = 1 / (a b c)^2 / |x/a², y/b², z/c²|^4 (e.g. Weisstein, "Ellipsoid", MathWorld).
        let e = Ellipsoid::new(DVec3::new(2.5, 1.2, 0.7));
        let pose = random_pose(11);
        let body = {
            let d = DVec3::new(0.4, -0.7, 0.55);
            let s = e.semi_axes * e.semi_axes * d;
            s / (d * s).element_sum().sqrt()
        };
        let world = pose.to_world(body);
        let c = e.principal_curvatures(&pose, world);
        let abc = e.semi_axes.element_product();
        let g = body * e.inverse_square_axes();
        let k_expected = 1.0 / (abc * abc * g.length_squared().powi(2));
        assert!(((c.k1 * c.k2) / k_expected - 1.0).abs() < 1e-12);
        assert!(c.dir1.dot(e.outward_normal(&pose, world)).abs() < 1e-12);
        assert!(c.dir1.dot(c.dir2).abs() < 1e-12);
    }

    #[test]
    fn support_point_lies_on_surface_with_normal_along_direction() {
        let e = Ellipsoid::new(DVec3::new(0.004, 0.002, 0.001));
        let pose = random_pose(5);
        let dir = DVec3::new(-0.2, 0.5, 0.1).normalize();
        let p = e.support_point(&pose, dir);
        // The centre sits ~0.5 m out, so rounding of x - c is ~1e-16 * 0.5 m against a 1 mm axis.
        assert!(e.shape_function(&pose, p).abs() < 1e-12);
        assert!((e.outward_normal(&pose, p) - dir).length() < 1e-12);
    }

    #[test]
    fn inertia_of_a_sphere_is_two_fifths_m_r_squared() {
        let e = Ellipsoid::sphere(0.5);
        let i = e.principal_inertia(2.0);
        assert!((i - DVec3::splat(0.2)).length() < 1e-15);
    }

    /// The algebraic half angle against the trigonometric definition it replaces:
    /// eigenvalues to 6e-16 of the spectral radius, eigenvector to 4e-16, unit length
    /// to 3e-16 (a few ulp), over random matrices, the diagonal and anti-diagonal cases and
    /// `theta` near `+-pi/2` (where `c` is tiny and must still be exact).
    #[test]
    fn symmetric_2x2_eigen_matches_the_trigonometric_form() {
        let reference = |s11: f64, s12: f64, s22: f64| {
            let half_diff = 0.5 * (s11 - s22);
            let radius = half_diff.hypot(s12);
            let theta = 0.5 * s12.atan2(half_diff);
            let mean = 0.5 * (s11 + s22);
            (mean + radius, mean - radius, theta.cos(), theta.sin())
        };
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut cases: Vec<(f64, f64, f64)> = (0..20_000)
            .map(|_| (1e3 * next(), 1e3 * next(), 1e3 * next()))
            .collect();
        cases.extend([
            (5.0, 0.0, 2.0),
            (2.0, 0.0, 5.0),
            (3.0, 1.0, 3.0),
            (3.0, -1.0, 3.0),
            (1.0, 1e-9, 2.0),
            (1.0, -1e-9, 2.0),
            (2.0, 1e-12, 1.0),
        ]);
        for (s11, s12, s22) in cases {
            let (l1, l2, c, s) = symmetric_2x2_eigen(s11, s12, s22);
            let (r1, r2, rc, rs) = reference(s11, s12, s22);
            let scale = r1.abs().max(r2.abs());
            // Measured worst: 4.2e-16, 2.2e-16, 2.2e-16 (two to three ulp at most).
            assert!((l1 - r1).abs() <= 6e-16 * scale && (l2 - r2).abs() <= 6e-16 * scale);
            assert!(
                (c - rc).abs() <= 4e-16 && (s - rs).abs() <= 4e-16,
                "{s11} {s12} {s22}"
            );
            assert!(c >= 0.0 && ((c * c + s * s) - 1.0).abs() <= 3e-16);
            // (c, s) is the eigenvector of l1.
            let residual = ((s11 - l1) * c + s12 * s).abs() + (s12 * c + (s22 - l1) * s).abs();
            assert!(
                residual <= 1e-12 * scale.max(1.0),
                "{s11} {s12} {s22}: {residual}"
            );
        }
    }
}
