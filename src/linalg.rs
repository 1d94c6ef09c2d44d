//! Small dense linear algebra the contact solvers need (3x3 symmetric matrices).

use glam::{DMat3, DVec3};

/// Eigenvalues of a symmetric 3x3 matrix, ascending, by the closed-form
/// trigonometric method (Smith 1961, CACM 4:168). Accurate to a few ulps of the
/// matrix norm, which is what the secular-equation bracket below needs.
pub fn symmetric_eigenvalues(m: &DMat3) -> [f64; 3] {
    let (a11, a22, a33) = (m.x_axis.x, m.y_axis.y, m.z_axis.z);
    let (a12, a13, a23) = (m.y_axis.x, m.z_axis.x, m.z_axis.y);
    let off = a12 * a12 + a13 * a13 + a23 * a23;
    if off == 0.0 {
        let mut d = [a11, a22, a33];
        d.sort_by(f64::total_cmp);
        return d;
    }
    let q = (a11 + a22 + a33) / 3.0;
    let p2 = (a11 - q).powi(2) + (a22 - q).powi(2) + (a33 - q).powi(2) + 2.0 * off;
    let p = (p2 / 6.0).sqrt();
    let b = (*m - DMat3::from_diagonal(DVec3::splat(q))) * (1.0 / p);
    let r = (0.5 * b.determinant()).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let middle = 3.0 * q - largest - smallest;
    [smallest, middle, largest]
}

/// Unit eigenvector of a symmetric 3x3 matrix for a given (simple) eigenvalue:
/// the largest cross product of two rows of `M - l I`.
pub fn symmetric_eigenvector(m: &DMat3, eigenvalue: f64) -> DVec3 {
    let a = *m - DMat3::from_diagonal(DVec3::splat(eigenvalue));
    let (r0, r1, r2) = (a.row(0), a.row(1), a.row(2));
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = candidates
        .iter()
        .copied()
        .max_by(|u, v| u.length_squared().total_cmp(&v.length_squared()))
        .unwrap_or(DVec3::X);
    if best.length_squared() > 0.0 {
        best.normalize()
    } else {
        DVec3::X
    }
}

/// Solves `A x = b` for symmetric positive definite `A` by Cholesky; `None` if `A`
/// is not numerically positive definite.
pub fn solve_spd(a: &DMat3, b: DVec3) -> Option<DVec3> {
    let (a11, a22, a33) = (a.x_axis.x, a.y_axis.y, a.z_axis.z);
    let (a21, a31, a32) = (a.x_axis.y, a.x_axis.z, a.y_axis.z);
    if !(a11 > 0.0) {
        return None;
    }
    let l11 = a11.sqrt();
    let l21 = a21 / l11;
    let l31 = a31 / l11;
    let d2 = a22 - l21 * l21;
    if !(d2 > 0.0) {
        return None;
    }
    let l22 = d2.sqrt();
    let l32 = (a32 - l31 * l21) / l22;
    let d3 = a33 - l31 * l31 - l32 * l32;
    if !(d3 > 0.0) {
        return None;
    }
    let l33 = d3.sqrt();
    let y1 = b.x / l11;
    let y2 = (b.y - l21 * y1) / l22;
    let y3 = (b.z - l31 * y1 - l32 * y2) / l33;
    let x3 = y3 / l33;
    let x2 = (y2 - l32 * x3) / l22;
    let x1 = (y1 - l21 * x2 - l31 * x3) / l11;
    Some(DVec3::new(x1, x2, x3))
}

/// `A = L D L^T` of a symmetric positive definite 3x3 matrix: Cholesky without square
/// roots (Golub & Van Loan, Matrix Computations, §4.1.2), with the three pivots kept as
/// reciprocals. A Newton iteration of the deepest-point solve factorises once and
/// solves twice, and then pays three divisions instead of three square roots and
/// fifteen divisions, off its serial dependency chain (docs/ENGINES.md,
/// "Arithmetic of the hot loops"). Backward stable for positive definite `A`, as Cholesky is.
#[derive(Clone, Copy, Debug)]
pub struct Ldlt3 {
    l21: f64,
    l31: f64,
    l32: f64,
    inverse_pivots: DVec3,
}

impl Ldlt3 {
    /// `None` if `A` is not numerically positive definite (a pivot is not positive).
    pub fn factor(a: &DMat3) -> Option<Self> {
        let (a11, a22, a33) = (a.x_axis.x, a.y_axis.y, a.z_axis.z);
        let (a21, a31, a32) = (a.x_axis.y, a.x_axis.z, a.y_axis.z);
        if !(a11 > 0.0) {
            return None;
        }
        let inv_d1 = 1.0 / a11;
        let (l21, l31) = (a21 * inv_d1, a31 * inv_d1);
        let d2 = a22 - l21 * a21;
        if !(d2 > 0.0) {
            return None;
        }
        let inv_d2 = 1.0 / d2;
        let l32 = (a32 - l31 * a21) * inv_d2;
        let d3 = a33 - l31 * a31 - l32 * l32 * d2;
        if !(d3 > 0.0) {
            return None;
        }
        Some(Self {
            l21,
            l31,
            l32,
            inverse_pivots: DVec3::new(inv_d1, inv_d2, 1.0 / d3),
        })
    }

    /// `x` with `A x = b`.
    pub fn solve(&self, b: DVec3) -> DVec3 {
        let z2 = b.y - self.l21 * b.x;
        let z3 = b.z - self.l31 * b.x - self.l32 * z2;
        let y = DVec3::new(b.x, z2, z3) * self.inverse_pivots;
        let x3 = y.z;
        let x2 = y.y - self.l32 * x3;
        let x1 = y.x - self.l21 * x2 - self.l31 * x3;
        DVec3::new(x1, x2, x3)
    }
}

/// Outer product `u v^T`.
pub fn outer(u: DVec3, v: DVec3) -> DMat3 {
    DMat3::from_cols(u * v.x, u * v.y, u * v.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvalues_of_rotated_diagonal() {
        let r = DMat3::from_quat(glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0));
        let m = r * DMat3::from_diagonal(DVec3::new(5.0, -1.0, 2.0)) * r.transpose();
        let e = symmetric_eigenvalues(&m);
        assert!(
            (e[0] + 1.0).abs() < 1e-13 && (e[1] - 2.0).abs() < 1e-13 && (e[2] - 5.0).abs() < 1e-13
        );
        let v = symmetric_eigenvector(&m, e[0]);
        assert!((m * v - v * e[0]).length() < 1e-12);
    }

    #[test]
    fn cholesky_solves_and_rejects_indefinite() {
        let m = DMat3::from_cols(
            DVec3::new(4.0, 1.0, 0.5),
            DVec3::new(1.0, 3.0, 0.2),
            DVec3::new(0.5, 0.2, 2.0),
        );
        let b = DVec3::new(1.0, -2.0, 0.5);
        let x = solve_spd(&m, b).unwrap();
        assert!((m * x - b).length() < 1e-14);
        assert!(solve_spd(&DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0)), b).is_none());
    }

    /// LDL^T against Cholesky on random SPD matrices of condition up to 1e6 (a Newton
    /// Hessian `Q_G + lambda Q_i` at axis ratio 5 has about 1e3): both are backward
    /// stable, so their solutions agree to a few `cond * eps`, and the residual of each
    /// is at rounding level.
    #[test]
    fn ldlt_matches_cholesky_and_rejects_indefinite() {
        let mut seed = 7u64;
        let mut uniform = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let q = glam::DQuat::from_xyzw(
                uniform() - 0.5,
                uniform() - 0.5,
                uniform() - 0.5,
                uniform() - 0.5,
            )
            .normalize();
            let r = DMat3::from_quat(q);
            let cond = 10f64.powf(6.0 * uniform());
            let d = DVec3::new(1.0, 1.0 + (cond - 1.0) * uniform(), cond);
            let m = r * DMat3::from_diagonal(d) * r.transpose();
            let b = DVec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
            let x = Ldlt3::factor(&m).unwrap().solve(b);
            let reference = solve_spd(&m, b).unwrap();
            let size = reference.length().max(b.length());
            assert!((x - reference).length() <= 50.0 * cond * f64::EPSILON * size);
            assert!((m * x - b).length() <= 50.0 * f64::EPSILON * cond * b.length());
        }
        let indefinite = DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0));
        assert!(Ldlt3::factor(&indefinite).is_none());
        assert!(Ldlt3::factor(&DMat3::from_diagonal(DVec3::new(1.0, 1.0, 0.0))).is_none());
    }
}
