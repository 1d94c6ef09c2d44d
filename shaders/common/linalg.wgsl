// Small dense linear algebra of the contact solvers. Mirrors src/linalg.rs.
// Matrices are column-major as in glam: m[c][r] is row r of column c.

const PI: f32 = 3.14159265358979;
// f32 machine epsilon: the solvers' stopping rules are stated in multiples of it.
const F32_EPSILON: f32 = 1.1920929e-7;

fn diag3(d: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(d.x, 0.0, 0.0), vec3<f32>(0.0, d.y, 0.0), vec3<f32>(0.0, 0.0, d.z));
}

fn outer3(u: vec3<f32>, v: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(u * v.x, u * v.y, u * v.z);
}

fn mat3_row(m: mat3x3<f32>, r: u32) -> vec3<f32> {
    return vec3<f32>(m[0][r], m[1][r], m[2][r]);
}

// Lower Cholesky factor of a symmetric matrix: (l11, l21, l31), (l22, l32, l33) packed, and
// whether it is numerically positive definite.
struct Cholesky {
    l11: f32,
    l21: f32,
    l31: f32,
    l22: f32,
    l32: f32,
    l33: f32,
    ok: bool,
}

fn cholesky3(a: mat3x3<f32>) -> Cholesky {
    var c: Cholesky;
    c.ok = false;
    let a11 = a[0][0];
    if !(a11 > 0.0) {
        return c;
    }
    c.l11 = sqrt(a11);
    c.l21 = a[0][1] / c.l11;
    c.l31 = a[0][2] / c.l11;
    let d2 = a[1][1] - c.l21 * c.l21;
    if !(d2 > 0.0) {
        return c;
    }
    c.l22 = sqrt(d2);
    c.l32 = (a[1][2] - c.l31 * c.l21) / c.l22;
    let d3 = a[2][2] - c.l31 * c.l31 - c.l32 * c.l32;
    if !(d3 > 0.0) {
        return c;
    }
    c.l33 = sqrt(d3);
    c.ok = true;
    return c;
}

fn cholesky_solve(c: Cholesky, b: vec3<f32>) -> vec3<f32> {
    let y1 = b.x / c.l11;
    let y2 = (b.y - c.l21 * y1) / c.l22;
    let y3 = (b.z - c.l31 * y1 - c.l32 * y2) / c.l33;
    let x3 = y3 / c.l33;
    let x2 = (y2 - c.l32 * x3) / c.l22;
    let x1 = (y1 - c.l21 * x2 - c.l31 * x3) / c.l11;
    return vec3<f32>(x1, x2, x3);
}

// mirrors linalg::solve_spd: xyz the solution of A x = b, w 1 when A is positive definite, else 0.
fn solve_spd(a: mat3x3<f32>, b: vec3<f32>) -> vec4<f32> {
    let c = cholesky3(a);
    if !c.ok {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(cholesky_solve(c, b), 1.0);
}

// mirrors linalg::symmetric_eigenvalues (Smith 1961): ascending.
fn symmetric_eigenvalues(m: mat3x3<f32>) -> vec3<f32> {
    let a11 = m[0][0];
    let a22 = m[1][1];
    let a33 = m[2][2];
    let a12 = m[1][0];
    let a13 = m[2][0];
    let a23 = m[2][1];
    let off = a12 * a12 + a13 * a13 + a23 * a23;
    if off == 0.0 {
        let lo = min(a11, min(a22, a33));
        let hi = max(a11, max(a22, a33));
        return vec3<f32>(lo, a11 + a22 + a33 - lo - hi, hi);
    }
    let q = (a11 + a22 + a33) / 3.0;
    let p2 = (a11 - q) * (a11 - q) + (a22 - q) * (a22 - q) + (a33 - q) * (a33 - q) + 2.0 * off;
    let p = sqrt(p2 / 6.0);
    let b = (m - diag3(vec3<f32>(q))) * (1.0 / p);
    let r = clamp(0.5 * determinant(b), -1.0, 1.0);
    let phi = acos(r) / 3.0;
    let largest = q + 2.0 * p * cos(phi);
    let smallest = q + 2.0 * p * cos(phi + 2.0 * PI / 3.0);
    let middle = 3.0 * q - largest - smallest;
    return vec3<f32>(smallest, middle, largest);
}

// mirrors linalg::symmetric_eigenvector: the largest cross product of two rows of M - l I.
fn symmetric_eigenvector(m: mat3x3<f32>, eigenvalue: f32) -> vec3<f32> {
    let a = m - diag3(vec3<f32>(eigenvalue));
    let r0 = mat3_row(a, 0u);
    let r1 = mat3_row(a, 1u);
    let r2 = mat3_row(a, 2u);
    var best = cross(r0, r1);
    let c02 = cross(r0, r2);
    let c12 = cross(r1, r2);
    if dot(c02, c02) > dot(best, best) {
        best = c02;
    }
    if dot(c12, c12) > dot(best, best) {
        best = c12;
    }
    if dot(best, best) > 0.0 {
        return normalize(best);
    }
    return vec3<f32>(1.0, 0.0, 0.0);
}
