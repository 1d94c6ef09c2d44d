// Deepest points by the geometric potential method (docs/PHYSICS.md §2; Lin & Ng). Mirrors
// src/contact/geometry.rs in f32: Newton on the four Lagrange unknowns from a warm start, and the
// exact Moré–Sorensen secular cold start whenever Newton leaves the lambda > 0 branch or hits its
// cap. Only ellipsoid pipelines contain this file (tests/shaders_validate.rs proves the sphere
// pipelines have none of it).
//
// f32 stopping rules: a Newton step stalls at the rounding of the residual, a few eps times the
// condition number of H times the scale, so NEWTON_TOLERANCE is about 100 eps (the Rust default);
// one step below it leaves the point at the rounding floor because convergence is quadratic.

// mirrors contact::geometry::Quadric: G(x) = x^T Q x + 2 l.x + k, x from the solved body's centre.
// An ellipsoid's potential also keeps its centre c and is evaluated as (x - c)^T Q (x - c) - 1
// (`centred`): in f32 the expanded form cancels terms of size (|c|/a)^2 against a result of size
// 2 delta/a, which at aspect ratio 5 loses overlaps of 1e-8 m; the centred form does not. Walls
// (cylinder) keep the expanded form with precise constants (geometry_ellipsoid.wgsl).
struct Quadric {
    q: mat3x3<f32>,
    l: vec3<f32>,
    k: f32,
    center: vec3<f32>,
    centred: bool,
}

// mirrors contact::geometry::Quadric::ellipsoid
fn quadric_ellipsoid(shape: mat3x3<f32>, offset: vec3<f32>) -> Quadric {
    let qd = shape * offset;
    return Quadric(shape, -qd, dot(offset, qd) - 1.0, offset, true);
}

// The expanded form q, l, k only (walls).
fn quadric_general(q: mat3x3<f32>, l: vec3<f32>, k: f32) -> Quadric {
    return Quadric(q, l, k, vec3<f32>(0.0), false);
}

// mirrors contact::geometry::Quadric::value
fn quadric_value(g: Quadric, x: vec3<f32>) -> f32 {
    if g.centred {
        let y = x - g.center;
        return dot(y, g.q * y) - 1.0;
    }
    return dot(x, g.q * x) + 2.0 * dot(g.l, x) + g.k;
}

// mirrors contact::geometry::Quadric::half_gradient
fn quadric_half_gradient(g: Quadric, x: vec3<f32>) -> vec3<f32> {
    if g.centred {
        return g.q * (x - g.center);
    }
    return g.q * x + g.l;
}

// mirrors contact::geometry::DeepestPoint
struct DeepestPoint {
    offset: vec3<f32>,
    multiplier: f32,
    potential: f32,
    iterations: u32,
    converged: bool,
    cold_start: bool,
}

// mirrors contact::geometry::newton_lagrange: the KKT system [[H, g], [2 g^T, 0]] solved by its
// Schur complement with H = Q_G + lambda Q_i factorised once per iteration.
fn newton_lagrange(shape: mat3x3<f32>, other: Quadric, start: vec3<f32>, start_multiplier: f32, scale: f32) -> DeepestPoint {
    var x = start;
    var lambda = start_multiplier;
    var converged = false;
    var iterations = 0u;
    loop {
        if iterations >= MAX_NEWTON_ITERATIONS {
            break;
        }
        iterations += 1u;
        let g = shape * x;
        let r1 = quadric_half_gradient(other, x) + lambda * g;
        let r2 = dot(x, g) - 1.0;
        let h = other.q + shape * lambda;
        let c = cholesky3(h);
        if !c.ok {
            break;
        }
        let a = cholesky_solve(c, r1);
        let b = cholesky_solve(c, g);
        let d_lambda = (0.5 * r2 - dot(g, a)) / dot(g, b);
        let dx = -(a + b * d_lambda);
        x += dx;
        lambda += d_lambda;
        if !(is_finite_vec3(x) && is_finite_f32(lambda)) {
            break;
        }
        if length(dx) <= NEWTON_TOLERANCE * scale {
            converged = true;
            break;
        }
    }
    return DeepestPoint(x, lambda, quadric_value(other, x), iterations, converged, false);
}

// mirrors contact::geometry::SphereMinimum
struct SphereMinimum {
    u: vec3<f32>,
    mu: f32,
    iterations: u32,
    converged: bool,
}

// mirrors contact::geometry::minimize_quadratic_on_unit_sphere: global minimum of
// u^T M u + 2 b.u on |u| = 1 via the secular equation, safeguarded Newton on the bracket
// (-lambda_min, |b| - lambda_min], with the hard case. f32 thresholds: the bracket collapses at
// 4 eps of the spread (the CPU's 1e-15 is 4.5 f64 eps), the hard-case test allows sqrt(eps)
// (the CPU's 1e-8), a final answer counts as converged within 64 eps of the unit sphere.
fn minimize_quadratic_on_unit_sphere(m: mat3x3<f32>, b: vec3<f32>) -> SphereMinimum {
    let eig = symmetric_eigenvalues(m);
    let lambda_min = eig.x;
    let spread = max(max(abs(eig.z - eig.x), length(b)), 1e-30);
    var lo = -lambda_min;
    var hi = length(b) - lambda_min;
    var mu = 0.0;
    if !(lo < 0.0) {
        mu = min(hi, lo + 0.5 * (hi - lo));
    }
    var iterations = 0u;
    var has_best = false;
    var best_u = vec3<f32>(0.0);
    var best_mu = hi;
    loop {
        if iterations >= MAX_SECULAR_ITERATIONS {
            break;
        }
        iterations += 1u;
        var solved = vec4<f32>(0.0);
        if mu > lo {
            solved = solve_spd(m + diag3(vec3<f32>(mu)), -b);
        }
        if solved.w == 0.0 {
            lo = max(lo, mu);
            mu = 0.5 * (lo + hi);
            continue;
        }
        let u = solved.xyz;
        let norm = length(u);
        if abs(norm - 1.0) <= SECULAR_TOLERANCE {
            return SphereMinimum(u / norm, mu, iterations, true);
        }
        if norm > 1.0 {
            lo = mu;
        } else {
            hi = mu;
        }
        has_best = true;
        best_u = u;
        best_mu = mu;
        let w4 = solve_spd(m + diag3(vec3<f32>(mu)), u);
        let w = select(u, w4.xyz, w4.w != 0.0);
        let newton = mu + (norm - 1.0) * norm * norm / dot(u, w);
        if newton > lo && newton < hi {
            mu = newton;
        } else {
            mu = 0.5 * (lo + hi);
        }
        if hi - lo <= 4.0 * F32_EPSILON * spread {
            break;
        }
    }
    if !has_best {
        best_u = vec3<f32>(0.0);
        best_mu = hi;
    }
    let norm = length(best_u);
    if norm < 1.0 && abs(best_mu + lambda_min) <= sqrt(F32_EPSILON) * spread {
        let e = symmetric_eigenvector(m, lambda_min);
        let along = sqrt(max(1.0 - norm * norm, 0.0));
        let c0 = best_u + e * along;
        let c1 = best_u - e * along;
        let v0 = dot(c0, m * c0) + 2.0 * dot(b, c0);
        let v1 = dot(c1, m * c1) + 2.0 * dot(b, c1);
        let pick = select(c1, c0, v0 <= v1);
        return SphereMinimum(normalize(pick), -lambda_min, iterations, true);
    }
    var u_out = vec3<f32>(0.0, 0.0, 1.0);
    if norm > 0.0 {
        u_out = best_u / norm;
    }
    return SphereMinimum(u_out, best_mu, iterations, abs(norm - 1.0) < 64.0 * F32_EPSILON);
}

// mirrors contact::geometry::cold_deepest_point: exact solve in unit-sphere coordinates
// x = R diag(a) u, then one Newton polish in the original unknowns.
fn cold_deepest_point(semi_axes: vec3<f32>, rot: mat3x3<f32>, shape: mat3x3<f32>, other: Quadric, scale: f32) -> DeepestPoint {
    let t = rot * diag3(semi_axes);
    let m = transpose(t) * other.q * t;
    let b = transpose(t) * other.l;
    let secular = minimize_quadratic_on_unit_sphere(m, b);
    let x = t * secular.u;
    let polished = newton_lagrange(shape, other, x, secular.mu, scale);
    let iterations = secular.iterations + polished.iterations;
    if polished.converged && polished.multiplier > 0.0 {
        var out = polished;
        out.iterations = iterations;
        out.cold_start = true;
        return out;
    }
    return DeepestPoint(x, secular.mu, quadric_value(other, x), iterations, secular.converged, true);
}

// mirrors contact::geometry::warm_multiplier: the least-squares multiplier at the warm point x,
// -(Q_G x + l).g / g.g with g = Q_i x; zero where g vanishes (x = 0: no warm start).
fn warm_multiplier(shape: mat3x3<f32>, other: Quadric, x: vec3<f32>) -> f32 {
    let g = shape * x;
    let gg = dot(g, g);
    if gg > 0.0 {
        return -dot(quadric_half_gradient(other, x), g) / gg;
    }
    return 0.0;
}

// mirrors contact::geometry::deepest_point. `warm`: the previous point in the body frame (zero:
// no warm start).
fn deepest_point(semi_axes: vec3<f32>, rot: mat3x3<f32>, other: Quadric, warm: vec3<f32>) -> DeepestPoint {
    let shape = shape_matrix(rot, semi_axes);
    let scale = max(semi_axes.x, max(semi_axes.y, semi_axes.z));
    let start = rot * warm;
    let multiplier = warm_multiplier(shape, other, start);
    // A point where the other body's potential does not fall outwards is not near a deepest
    // point: start cold.
    if multiplier > 0.0 {
        let newton = newton_lagrange(shape, other, start, multiplier, scale);
        if newton.converged && newton.multiplier > 0.0 {
            return newton;
        }
        var cold = cold_deepest_point(semi_axes, rot, shape, other, scale);
        cold.iterations += newton.iterations;
        return cold;
    }
    return cold_deepest_point(semi_axes, rot, shape, other, scale);
}
