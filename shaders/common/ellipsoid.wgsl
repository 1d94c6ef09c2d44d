// Ellipsoid geometry (docs/PHYSICS.md §1). Mirrors src/shape.rs. Points are offsets from the body's centre
// in world axes; `rot` is R(q), body to world.

// mirrors shape::Ellipsoid::departure: a_max - a_min, the most a support extent changes per radian
// that its direction turns in the body frame (docs/ENGINES.md "Orientation margin").
fn departure(semi_axes: vec3<f32>) -> f32 {
    return max(semi_axes.x, max(semi_axes.y, semi_axes.z)) - min(semi_axes.x, min(semi_axes.y, semi_axes.z));
}

// An upper bound of asin x for 0 <= x < 1: x / sqrt(1 - x^2), the tangent of asin x. WGSL promises
// asin only to thousands of ulps, and the orientation margin's angles must not come out short.
fn asin_upper_bound(x: f32) -> f32 {
    return x / sqrt(1.0 - x * x);
}

// mirrors shape::Ellipsoid::inverse_square_axes
fn inverse_square_axes(semi_axes: vec3<f32>) -> vec3<f32> {
    return 1.0 / (semi_axes * semi_axes);
}

// mirrors shape::Ellipsoid::shape_matrix: Q = R diag(a^-2) R^T.
fn shape_matrix(rot: mat3x3<f32>, semi_axes: vec3<f32>) -> mat3x3<f32> {
    return rot * diag3(inverse_square_axes(semi_axes)) * transpose(rot);
}

// mirrors shape::Ellipsoid::support_point: the surface point farthest along `direction`.
fn support_offset(rot: mat3x3<f32>, semi_axes: vec3<f32>, direction: vec3<f32>) -> vec3<f32> {
    let body_dir = transpose(rot) * direction;
    let scaled = semi_axes * semi_axes * body_dir;
    let norm = sqrt(dot(body_dir, scaled));
    return rot * (scaled / norm);
}

// mirrors shape::Ellipsoid::outward_normal
fn outward_normal(rot: mat3x3<f32>, semi_axes: vec3<f32>, offset: vec3<f32>) -> vec3<f32> {
    let body = transpose(rot) * offset;
    return normalize(rot * (2.0 * body * inverse_square_axes(semi_axes)));
}

// mirrors shape::Curvature
struct Curvature {
    k1: f32,
    k2: f32,
    dir1: vec3<f32>,
    dir2: vec3<f32>,
}

struct TangentBasis {
    t1: vec3<f32>,
    t2: vec3<f32>,
}

// mirrors shape::tangent_basis (Duff et al. 2017)
fn tangent_basis(n: vec3<f32>) -> TangentBasis {
    let s = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    return TangentBasis(
        vec3<f32>(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        vec3<f32>(b, s + n.y * n.y * a, -n.y),
    );
}

// mirrors shape::symmetric_2x2_eigen: (l1, l2, c, s), l1 >= l2, (c, s) the eigenvector of l1.
fn symmetric_2x2_eigen(s11: f32, s12: f32, s22: f32) -> vec4<f32> {
    let mean = 0.5 * (s11 + s22);
    let half_diff = 0.5 * (s11 - s22);
    let radius = sqrt(half_diff * half_diff + s12 * s12);
    if radius == 0.0 {
        return vec4<f32>(mean, mean, 1.0, 0.0);
    }
    let theta = 0.5 * atan2(s12, half_diff);
    return vec4<f32>(mean + radius, mean - radius, cos(theta), sin(theta));
}

// mirrors shape::Ellipsoid::principal_curvatures: the shape operator P H P / |grad F| on the
// tangent plane, H = 2 diag(a^-2) in the body frame.
fn principal_curvatures(rot: mat3x3<f32>, semi_axes: vec3<f32>, offset: vec3<f32>) -> Curvature {
    let body = transpose(rot) * offset;
    let inv_sq = inverse_square_axes(semi_axes);
    let grad = 2.0 * body * inv_sq;
    let grad_norm = length(grad);
    let n = grad / grad_norm;
    let basis = tangent_basis(n);
    let t1 = basis.t1;
    let t2 = basis.t2;
    let s11 = 2.0 * dot(t1 * t1, inv_sq) / grad_norm;
    let s12 = 2.0 * dot(t1 * t2, inv_sq) / grad_norm;
    let s22 = 2.0 * dot(t2 * t2, inv_sq) / grad_norm;
    let e = symmetric_2x2_eigen(s11, s12, s22);
    let dir1 = e.z * t1 + e.w * t2;
    let dir2 = -e.w * t1 + e.z * t2;
    return Curvature(e.x, e.y, rot * dir1, rot * dir2);
}
