//! Materials, the mixing rules that turn two materials into [`PairParams`], the
//! calibration of `c_n` from a coefficient of restitution (docs/VALIDATION.md §2), and the
//! critical time steps (docs/VALIDATION.md §4).

use super::law::PairParams;

/// Elastic and frictional properties of a particle or wall material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Young's modulus `E` (Pa).
    pub youngs_modulus: f64,
    /// Poisson ratio `nu` (-), in [0, 0.5).
    pub poisson_ratio: f64,
    /// Coulomb coefficient `mu_s` (-).
    pub sliding_friction: f64,
    /// Rolling friction lever arm `mu_r` (m).
    pub rolling_friction: f64,
    /// Normal damping `c_n`, a fraction of critical (-).
    pub normal_damping: f64,
    /// Tangential damping `c_t` (-).
    pub tangential_damping: f64,
}

impl Material {
    /// Shear modulus `G = E / (2 (1 + nu))`.
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }
}

/// `1/E* = (1-nu_a^2)/E_a + (1-nu_b^2)/E_b` (Johnson); equals `E/(2(1-nu^2))` for equal
/// materials, as docs/PHYSICS.md §3 has it.
pub fn effective_modulus(a: &Material, b: &Material) -> f64 {
    1.0 / ((1.0 - a.poisson_ratio.powi(2)) / a.youngs_modulus
        + (1.0 - b.poisson_ratio.powi(2)) / b.youngs_modulus)
}

/// Particle–particle parameters (one particle material per scene).
pub fn particle_pair_params(particle: &Material) -> PairParams {
    PairParams {
        effective_modulus: effective_modulus(particle, particle),
        sliding_friction: particle.sliding_friction,
        rolling_friction: particle.rolling_friction,
        normal_damping: particle.normal_damping,
        tangential_damping: particle.tangential_damping,
        poisson_ratio: particle.poisson_ratio,
    }
}

/// Particle–wall parameters (docs/PHYSICS.md §3): mixed `E*`, the wall's friction, rolling
/// friction and damping, the particle's `nu` in `delta_t,max`.
pub fn wall_pair_params(particle: &Material, wall: &Material) -> PairParams {
    PairParams {
        effective_modulus: effective_modulus(particle, wall),
        sliding_friction: wall.sliding_friction,
        rolling_friction: wall.rolling_friction,
        normal_damping: wall.normal_damping,
        tangential_damping: wall.tangential_damping,
        poisson_ratio: particle.poisson_ratio,
    }
}

/// Coefficient of restitution of the damped Hertz law with the attractive total force
/// clipped to zero (docs/VALIDATION.md §2, variant B), for damping fraction `c_n`.
///
/// The law reduces to one dimensionless ODE whatever the material, size and speed:
/// with `K = (4/3) E* sqrt(R*)`, `delta = delta_0 x`, `t = T tau`, `delta_0 = (m v0^2/K)^(2/5)`
/// and `T = delta_0 / v0`, it reads `x'' = -max(0, x^(3/2) + sqrt(6) c_n x^(1/4) x')`,
/// `x(0) = 0`, `x'(0) = 1`, and `e = -x'` when `x` returns to zero. Integrated by RK4 in
/// `s = sqrt(x)`-free form with a step far below the contact time (3.2 in tau); the
/// step that crosses `x = 0` is refined by bisection. Accurate to about 1e-7.
pub fn restitution_for_damping(normal_damping: f64) -> f64 {
    let alpha = 6f64.sqrt() * normal_damping;
    let accel = |x: f64, v: f64| {
        let xp = x.max(0.0);
        -(xp * xp.sqrt() + alpha * xp.sqrt().sqrt() * v).max(0.0)
    };
    let rk4 = |x: f64, v: f64, h: f64| {
        let (k1x, k1v) = (v, accel(x, v));
        let (k2x, k2v) = (
            v + 0.5 * h * k1v,
            accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v),
        );
        let (k3x, k3v) = (
            v + 0.5 * h * k2v,
            accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v),
        );
        let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v));
        (
            x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
            v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
        )
    };
    let h = 2e-5;
    let (mut x, mut v) = (0.0, 1.0);
    // A strongly damped contact can creep apart slowly; give it ample time.
    for _ in 0..50_000_000u64 {
        let (xn, vn) = rk4(x, v, h);
        if xn <= 0.0 {
            let (mut lo, mut hi) = (0.0, h);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if rk4(x, v, mid).0 > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return -rk4(x, v, hi).1;
        }
        x = xn;
        v = vn;
    }
    0.0
}

/// Smallest coefficient of restitution that [`damping_for_restitution`] calibrates.
/// Clipped Hertz damping cannot stop a contact dead; below this `c_n` grows past 10.
pub const MIN_CALIBRATED_RESTITUTION: f64 = 0.05;

/// `c_n` that gives restitution `e` in this law (inverse of [`restitution_for_damping`],
/// by bisection: `e(c_n)` decreases monotonically). `Err` names the allowed range.
///
/// The bisection integrates the contact ODE about 45 times (a quarter of a second), and
/// a run resolves the same materials several times (particles and walls, every scene
/// build), so answers are kept for the process by the bits of `e`: the same input gives
/// the same output either way.
pub fn damping_for_restitution(restitution: f64) -> Result<f64, String> {
    use std::sync::Mutex;
    static SOLVED: Mutex<Vec<(u64, f64)>> = Mutex::new(Vec::new());
    let key = restitution.to_bits();
    let known = |solved: &Vec<(u64, f64)>| solved.iter().find(|(k, _)| *k == key).map(|s| s.1);
    if let Some(c) = SOLVED.lock().ok().and_then(|s| known(&s)) {
        return Ok(c);
    }
    let c = solve_damping_for_restitution(restitution)?;
    if let Ok(mut solved) = SOLVED.lock() {
        solved.push((key, c));
    }
    Ok(c)
}

fn solve_damping_for_restitution(restitution: f64) -> Result<f64, String> {
    if !(MIN_CALIBRATED_RESTITUTION..=1.0).contains(&restitution) {
        return Err(format!(
            "restitution {restitution} outside the calibrated range [{MIN_CALIBRATED_RESTITUTION}, 1]"
        ));
    }
    if restitution == 1.0 {
        return Ok(0.0);
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while restitution_for_damping(hi) > restitution {
        hi *= 2.0;
        if hi > 64.0 {
            return Err(format!(
                "restitution {restitution} is below what c_n <= 64 reaches"
            ));
        }
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if restitution_for_damping(mid) > restitution {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Rayleigh time `t_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766)` (docs/VALIDATION.md §4) with `R`
/// the length [`RayleighRadius`] picks (docs/PHYSICS.md §4).
pub fn rayleigh_time(radius: f64, density: f64, material: &Material) -> f64 {
    std::f64::consts::PI * radius * (density / material.shear_modulus()).sqrt()
        / (0.1631 * material.poisson_ratio + 0.8766)
}

/// Which length of a non-spherical particle enters the Rayleigh time (`time.dt_radius`).
/// For spheres all three are the radius. docs/VALIDATION.md §4 has the measurement
/// that chose the default.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RayleighRadius {
    /// The smallest principal radius of curvature, `a_min^2/a_max` (at the tip).
    Curvature,
    /// The smallest semi-axis `a_min`.
    SemiAxis,
    /// The volume-equivalent radius `(a1 a2 a3)^(1/3)`.
    Equivalent,
}

impl Default for RayleighRadius {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl RayleighRadius {
    /// The production default (docs/VALIDATION.md §4 has the measurement).
    pub const DEFAULT: RayleighRadius = RayleighRadius::Equivalent;

    pub const NAMES: [&'static str; 3] = ["curvature", "semi_axis", "equivalent"];

    pub fn name(self) -> &'static str {
        match self {
            RayleighRadius::Curvature => "curvature",
            RayleighRadius::SemiAxis => "semi_axis",
            RayleighRadius::Equivalent => "equivalent",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "curvature" => Some(RayleighRadius::Curvature),
            "semi_axis" => Some(RayleighRadius::SemiAxis),
            "equivalent" => Some(RayleighRadius::Equivalent),
            _ => None,
        }
    }

    /// The length (m) of `shape` this criterion uses.
    pub fn of(self, shape: &crate::shape::Ellipsoid) -> f64 {
        match self {
            RayleighRadius::Curvature => shape.min_radius_of_curvature(),
            RayleighRadius::SemiAxis => shape.semi_axes.min_element(),
            RayleighRadius::Equivalent => 0.5 * shape.equivalent_diameter(),
        }
    }
}

/// Hertz contact duration at impact speed `v`: `t_H = 2.9433 (m*^2/(R* E*^2 v))^(1/5)
/// (15/16)^(2/5)`, i.e. `2.9433 delta_max / v` (docs/VALIDATION.md §1, exact constant).
pub fn hertz_contact_time(
    reduced_mass: f64,
    reduced_radius: f64,
    effective_modulus: f64,
    speed: f64,
) -> f64 {
    2.943_28 * hertz_max_overlap(reduced_mass, reduced_radius, effective_modulus, speed) / speed
}

/// Hertz maximum overlap `(15 m* v^2 / (16 E* sqrt(R*)))^(2/5)`.
pub fn hertz_max_overlap(
    reduced_mass: f64,
    reduced_radius: f64,
    effective_modulus: f64,
    speed: f64,
) -> f64 {
    (15.0 * reduced_mass * speed * speed / (16.0 * effective_modulus * reduced_radius.sqrt()))
        .powf(0.4)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three Rayleigh radii of a prolate spheroid with semi-axes (1, 1, 2): the tip's
    /// curvature radius 1^2/2, the smallest semi-axis 1, the equivalent radius 2^(1/3);
    /// for a sphere all three are its radius, so the criterion never changes a sphere
    /// scene.
    #[test]
    fn rayleigh_radii_of_a_spheroid_and_a_sphere() {
        let prolate = crate::shape::Ellipsoid::new(glam::DVec3::new(1.0, 1.0, 2.0));
        assert_eq!(RayleighRadius::Curvature.of(&prolate), 0.5);
        assert_eq!(RayleighRadius::SemiAxis.of(&prolate), 1.0);
        assert!((RayleighRadius::Equivalent.of(&prolate) - 2f64.cbrt()).abs() < 1e-15);
        let sphere = crate::shape::Ellipsoid::new(glam::DVec3::splat(0.003));
        for r in [RayleighRadius::SemiAxis, RayleighRadius::Equivalent] {
            assert!((r.of(&sphere) - RayleighRadius::Curvature.of(&sphere)).abs() < 1e-18);
        }
        for name in RayleighRadius::NAMES {
            assert_eq!(RayleighRadius::parse(name).unwrap().name(), name);
        }
    }

    /// docs/VALIDATION.md §2, variant B table (direct ODE solution, computed outside this project).
    #[test]
    fn restitution_table_variant_b() {
        for (c, e) in [
            (0.05, 0.8468),
            (0.10, 0.7247),
            (0.20, 0.5454),
            (0.30, 0.4231),
            (0.40, 0.3365),
            (0.50, 0.2732),
        ] {
            let got = restitution_for_damping(c);
            assert!((got - e).abs() < 1.5e-4, "c_n={c}: e={got}, table {e}");
        }
        assert!((restitution_for_damping(0.0) - 1.0).abs() < 1e-7);
    }

    #[test]
    fn calibration_inverts() {
        for e in [0.2, 0.5, 0.8, 0.9, 0.98] {
            let c = damping_for_restitution(e).unwrap();
            assert!((restitution_for_damping(c) - e).abs() < 1e-6);
        }
        assert!(damping_for_restitution(1.2).is_err());
        assert!(damping_for_restitution(f64::NAN).is_err());
    }

    /// docs/VALIDATION.md §4 worked values of t_R.
    #[test]
    fn rayleigh_time_worked_values() {
        let glass = Material {
            youngs_modulus: 48e9,
            poisson_ratio: 0.2,
            sliding_friction: 0.0,
            rolling_friction: 0.0,
            normal_damping: 0.0,
            tangential_damping: 0.0,
        };
        let t = rayleigh_time(0.01, 2800.0, &glass);
        assert!((t / 12.93e-6 - 1.0).abs() < 1e-3, "{t}");
    }
}
