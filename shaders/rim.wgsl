// The orifice rim against an ellipsoid (docs/PHYSICS.md §5). Mirrors contact::walls::rim_contacts and its
// helpers in f32, with the rim parametrised by the angle psi from the rim point nearest the
// centre's radial direction (contact_detect.wgsl, RimFrame) instead of the absolute angle phi:
// the samples sit at the same places (phi = phi_c + psi), and every rim point is a small, precise
// offset from the particle centre.
//
// f32 stopping rules: roots in psi to 4 eps of the bracket ends plus 4 eps of the sample spacing
// (the rounding of psi itself; the rim point then moves by about 1e-10 m along a 10 cm rim), the
// nearest-point root in t to 4 eps of the axis scale; iteration caps 64 and 100 (the f64
// reference allows 200 but f32 runs out of digits in about 24 bisections).

const RIM_SAMPLES: u32 = 48u;
const RIM_ROOT_ITERATIONS: u32 = 64u;
const NEAREST_ITERATIONS: u32 = 100u;

// Signed depth of a body-frame point (positive inside) and the nearest surface point.
struct NearestPoint {
    point: vec3<f32>,
    depth: f32,
    iterations: u32,
}

// mirrors contact::walls::medial_nearest_point
fn medial_nearest_point(semi_axes: vec3<f32>, p: vec3<f32>) -> vec3<f32> {
    let a2 = semi_axes * semi_axes;
    let a_min2 = min(a2.x, min(a2.y, a2.z));
    var x = vec3<f32>(0.0);
    var used = 0.0;
    var first_shortest = 3u;
    var dir = vec3<f32>(0.0);
    for (var k = 0u; k < 3u; k++) {
        if a2[k] > a_min2 {
            x[k] = a2[k] * p[k] / (a2[k] - a_min2);
            used += x[k] * x[k] / a2[k];
        } else {
            if first_shortest == 3u {
                first_shortest = k;
            }
            dir[k] = p[k];
        }
    }
    let spare = semi_axes[first_shortest] * sqrt(max(1.0 - used, 0.0));
    if dot(dir, dir) == 0.0 {
        dir[first_shortest] = 1.0;
    }
    return x + normalize(dir) * spare;
}

// mirrors contact::walls::nearest_surface_point (Eberly 2013): x_k = a_k^2 p_k / (a_k^2 + t),
// t the root of sum (a_k p_k / (a_k^2 + t))^2 = 1, safeguarded Newton on the bracket.
fn nearest_surface_point(semi_axes: vec3<f32>, p: vec3<f32>) -> NearestPoint {
    let a2 = semi_axes * semi_axes;
    let a_min2 = min(a2.x, min(a2.y, a2.z));
    let inside = dot(p * p, 1.0 / a2) < 1.0;
    var lo = 0.0;
    var hi = 0.0;
    if inside {
        lo = -a_min2;
    } else {
        hi = max(semi_axes.x, max(semi_axes.y, semi_axes.z)) * length(p);
    }
    var t = select(0.5 * hi, 0.5 * lo, inside);
    var iterations = 0u;
    for (var k = 0u; k < NEAREST_ITERATIONS; k++) {
        iterations += 1u;
        let r = semi_axes * p / (a2 + vec3<f32>(t));
        let value = dot(r, r) - 1.0;
        if value > 0.0 {
            lo = t;
        } else {
            hi = t;
        }
        let slope = -2.0 * dot(r * r, 1.0 / (a2 + vec3<f32>(t)));
        let newton = t - value / slope;
        var next = 0.5 * (lo + hi);
        if newton > lo && newton < hi && is_finite_f32(newton) {
            next = newton;
        }
        let done = abs(next - t) <= 4.0 * F32_EPSILON * (a_min2 + abs(t)) || hi - lo <= 4.0 * F32_EPSILON * a_min2;
        t = next;
        if done {
            break;
        }
    }
    var x = a2 * p / (a2 + vec3<f32>(t));
    // The hard case: the root sits at the pole t = -a_min^2 (f32 threshold about 1000 eps).
    if inside && abs(dot(x * x, 1.0 / a2) - 1.0) > 1e-4 {
        x = medial_nearest_point(semi_axes, p);
    }
    let distance = length(x - p);
    return NearestPoint(x, select(-distance, distance, inside), iterations);
}

// What the rim search evaluates along the rim, in the particle's body frame.
struct RimBody {
    rot: mat3x3<f32>,
    semi_axes: vec3<f32>,
    inv_a2: vec3<f32>,
    frame: RimFrame,
}

fn rim_body_point(rb: RimBody, psi: f32) -> vec3<f32> {
    return transpose(rb.rot) * rim_point(rb.frame, psi);
}

// mirrors the `potential` closure of contact::walls::rim_contacts
fn rim_potential(rb: RimBody, psi: f32) -> f32 {
    let p = rim_body_point(rb, psi);
    return dot(p * p, rb.inv_a2) - 1.0;
}

// Which function bracketed_root follows (WGSL has no closures).
const RIM_POTENTIAL_SLOPE: u32 = 0u;
const RIM_DEPTH_SLOPE: u32 = 1u;

// mirrors the `potential_slope` and `depth_slope` closures of contact::walls::rim_contacts
fn rim_slope(rb: RimBody, which: u32, psi: f32) -> f32 {
    let p = rim_body_point(rb, psi);
    let dp = transpose(rb.rot) * rim_tangent(rb.frame, psi);
    if which == RIM_POTENTIAL_SLOPE {
        return 2.0 * dot(p * dp, rb.inv_a2);
    }
    let s = nearest_surface_point(rb.semi_axes, p).point;
    let n = normalize(s * rb.inv_a2);
    return -dot(n, dp);
}

fn same_side(a: f32, b: f32) -> bool {
    return (a < 0.0) == (b < 0.0);
}

// mirrors contact::walls::bracketed_root (Illinois regula falsi); returns (root, iterations).
fn bracketed_root(rb: RimBody, which: u32, lo_in: f32, hi_in: f32, spacing: f32) -> vec2<f32> {
    var lo = lo_in;
    var hi = hi_in;
    var f_lo = rim_slope(rb, which, lo);
    var f_hi = rim_slope(rb, which, hi);
    var iterations = 2.0;
    if f_lo == 0.0 {
        return vec2<f32>(lo, iterations);
    }
    if f_hi == 0.0 || same_side(f_lo, f_hi) {
        return vec2<f32>(select(hi, lo, abs(f_lo) < abs(f_hi)), iterations);
    }
    var side = 0;
    var x = 0.5 * (lo + hi);
    for (var k = 0u; k < RIM_ROOT_ITERATIONS; k++) {
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
        if !(x > min(lo, hi) && x < max(lo, hi)) {
            x = 0.5 * (lo + hi);
        }
        let fx = rim_slope(rb, which, x);
        iterations += 1.0;
        if fx == 0.0 || abs(hi - lo) <= 4.0 * F32_EPSILON * (abs(lo) + abs(hi) + spacing) {
            break;
        }
        if same_side(fx, f_hi) {
            hi = x;
            f_hi = fx;
            if side == -1 {
                f_lo *= 0.5;
            }
            side = -1;
        } else {
            lo = x;
            f_lo = fx;
            if side == 1 {
                f_hi *= 0.5;
            }
            side = 1;
        }
    }
    return vec2<f32>(x, iterations);
}

// Whether the rim can enter the ellipsoid at all (a GPU-only prefilter before the sampled search,
// exact-or-conservative: it never drops a contact the search would find). The rim lies in the
// plate plane, so it can only enter the body through the body's section by that plane, the
// footprint. For an ellipsoid x^T A x <= 1 about its centre, the section by the plane n.x = t is
// an ellipse centred at t A^-1 n / h_n^2 with semi-axes those of the central section (at most
// the bounding radius r_b) scaled by sqrt(1 - t^2/h_n^2), where h_n^2 = n^T A^-1 n is the squared
// support extent along n and A^-1 = R diag(a^2) R^T; here t = -h. The footprint therefore lies in
// a disc of radius r_f = r_b sqrt(1 - h^2/h_n^2) about that centre, and the rim circle (radius R
// about the plate centre, -h n - rho rho_hat from the particle centre) can meet it only if the
// disc centre's distance from the plate centre is within r_f of R. Why: the sampled search costs
// tens of potential evaluations and three nested root findings per particle whose bounding sphere
// reaches the rim, and on SIMD hardware every lane of a group pays for one such particle; resting
// particles near the rim have footprints of sqrt(2 r delta), a small fraction of r_b, so most of
// them are rejected here. The margin covers the f32 rounding of the test (8 eps of R + r_b).
fn rim_crosses_footprint(body: Body, rot: mat3x3<f32>, frame: RimFrame) -> bool {
    let axes = body.semi_axes.xyz;
    let reach = body.semi_axes.w;
    let n_body = transpose(rot) * frame.n;
    let a2n = axes * axes * n_body;
    let extent2 = dot(n_body, a2n);
    let h = frame.height;
    let margin = 8.0 * F32_EPSILON * (frame.radius + reach);
    if h * h >= extent2 + 2.0 * margin * sqrt(extent2) {
        return false;
    }
    let footprint = reach * sqrt(max(1.0 - h * h / extent2, 0.0));
    // Disc centre relative to the plate centre, in the plate plane: w + rho rho_hat with
    // w = -h A^-1 n / h_n^2 + h n (the in-plane part of the section centre, at most r_b).
    let w = -h * (rot * a2n) / extent2 + h * frame.n;
    // |v|^2 - R^2 = |w|^2 + 2 rho (w.rho_hat) - (R - rho)(R + rho), with the precise gap R - rho.
    let v2_minus_r2 = dot(w, w) + 2.0 * frame.rho * dot(w, frame.rho_hat) - frame.gap * (frame.radius + frame.rho);
    let v = sqrt(max(v2_minus_r2 + frame.radius * frame.radius, 0.0));
    let offset = v2_minus_r2 / (v + frame.radius);
    return abs(offset) <= footprint + margin;
}

// mirrors contact::walls::rim_contacts: sample the potential of the rim inside the bounding
// sphere, refine each local minimum, climb to the depth maximum, keep the arcs whose normal leans
// outward. At most two (an ellipse footprint crosses a circle in at most four points).
fn sampled_rim_contacts(body: Body, rot: mat3x3<f32>, frame: RimFrame) -> RimContacts {
    var out: RimContacts;
    out.count = 0u;
    let reach = body.semi_axes.w;
    let radius = frame.radius;
    // Angular window of the rim inside the bounding sphere: cos(psi) >= kappa, with
    // 1 - kappa = (r_b^2 - h^2 - (R - rho)^2) / (2 R rho), free of cancellation.
    var kappa = 2.0;
    if frame.rho > 0.0 {
        kappa = 1.0 + (frame.gap * frame.gap + frame.height * frame.height - reach * reach) / (2.0 * radius * frame.rho);
    } else if radius * radius + frame.height * frame.height < reach * reach {
        kappa = -2.0;
    }
    if kappa >= 1.0 || !rim_crosses_footprint(body, rot, frame) {
        return out;
    }
    var half_width = PI;
    if kappa > -1.0 {
        half_width = 2.0 * asin(sqrt(0.5 * (1.0 - kappa)));
    }
    let axes = body.semi_axes.xyz;
    let rb = RimBody(rot, axes, inverse_square_axes(axes), frame);
    let start = -half_width;
    let step = 2.0 * half_width / f32(RIM_SAMPLES);
    var samples: array<f32, 49>;
    for (var k = 0u; k <= RIM_SAMPLES; k++) {
        samples[k] = rim_potential(rb, start + step * f32(k));
    }
    var iterations = RIM_SAMPLES + 1u;
    for (var k = 0u; k <= RIM_SAMPLES; k++) {
        var left = 3.4e38;
        var right = 3.4e38;
        if k > 0u {
            left = samples[k - 1u];
        }
        if k < RIM_SAMPLES {
            right = samples[k + 1u];
        }
        if !(samples[k] <= left && samples[k] < right) {
            continue;
        }
        let lo = start + step * (f32(k) - 1.0);
        let hi = start + step * (f32(k) + 1.0);
        let minimum = bracketed_root(rb, RIM_POTENTIAL_SLOPE, lo, hi, step);
        iterations += u32(minimum.y);
        let psi_min = minimum.x;
        if !(rim_potential(rb, psi_min) < 0.0) {
            continue;
        }
        // Bracket the depth slope's sign change outwards from the potential minimum.
        var left_psi = psi_min;
        var right_psi = psi_min;
        var widen = step * 0.25;
        for (var w = 0u; w < 60u; w++) {
            if rim_slope(rb, RIM_DEPTH_SLOPE, left_psi) > 0.0 {
                break;
            }
            left_psi -= widen;
            widen *= 1.5;
            iterations += 1u;
        }
        widen = step * 0.25;
        for (var w = 0u; w < 60u; w++) {
            if rim_slope(rb, RIM_DEPTH_SLOPE, right_psi) < 0.0 {
                break;
            }
            right_psi += widen;
            widen *= 1.5;
            iterations += 1u;
        }
        let deepest_root = bracketed_root(rb, RIM_DEPTH_SLOPE, left_psi, right_psi, step);
        iterations += u32(deepest_root.y);
        let psi_star = deepest_root.x;
        let p_body = rim_body_point(rb, psi_star);
        let nearest = nearest_surface_point(axes, p_body);
        iterations += nearest.iterations;
        if !(nearest.depth > 0.0) {
            continue;
        }
        let normal = rot * normalize(nearest.point * rb.inv_a2);
        let rim_radial = cos(psi_star) * frame.rho_hat + sin(psi_star) * frame.t_hat;
        if dot(normal, rim_radial) <= 0.0 {
            continue;
        }
        let wall_point = rim_point(frame, psi_star);
        let geom = flat_wall_geometry(rot, axes, rot * nearest.point, wall_point, normal, nearest.depth, iterations);
        // Two minima that climb to the same depth maximum give one contact (f32: within 1e-4 of
        // the bounding radius, the CPU's 1e-9 in f64).
        var distinct = true;
        if out.count > 0u && length(out.first.deepest_j.xyz - wall_point) <= 1e-4 * reach {
            distinct = false;
        }
        if out.count > 1u && length(out.second.deepest_j.xyz - wall_point) <= 1e-4 * reach {
            distinct = false;
        }
        if distinct {
            if out.count == 0u {
                out.first = geom;
                out.count = 1u;
            } else if out.count == 1u {
                out.second = geom;
                out.count = 2u;
            }
        }
    }
    return out;
}
