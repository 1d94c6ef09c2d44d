// Integer-anchored positions: mirrors src/gpu/anchor.rs.
//
// A coordinate x is held as an i32 count of quanta plus an f32 remainder, x = k QUANTUM + r,
// with QUANTUM a power of two about 2^-13 of the largest bounding diameter and |r| <= QUANTUM/2
// after every drift. Why (error budget, docs/PHYSICS.md §2-4 with f32 arithmetic):
// - A plain f32 coordinate near 0.3 m carries 3e-8 m of rounding, as large as the resting overlap
//   of stiff particles (4e-8 m for E = 1e11 Pa, 2 mm, at the bottom of a 0.3 m bed), and drops
//   the 1e-10 m per-step increments v dt of slow particles entirely.
// - Here the remainder carries ulp(QUANTUM/2) ~ 2^-38 of the diameter (1.5e-14 m for 2 mm), so
//   increments and centre differences keep that resolution anywhere in a 256 m domain.
// - Differences of anchors are exact integers, and (k_j - k_i) QUANTUM is exact in f32 while
//   |k_j - k_i| < 2^24; contact geometry is computed relative to the centre of i.
// - Lengths of separations (sphere pairs, distance to a cylinder axis, sink and plane heights) are
//   computed by `precise_length`, which keeps 1e-14 m: the overlap of a sphere contact does not
//   suffer the 1e-7 relative rounding of an f32 length.
// - Ellipsoid deepest points are f32 offsets of about one semi-axis: their rounding is the
//   accuracy floor of ellipsoid overlaps, measured 0.4 eps x size median and 6 eps worst over
//   random pairs of aspect ratio 0.2-5 (tests/gpu_kernels.rs), 0.3 eps for stacked poles
//   (tests/gpu_stiff.rs): 5e-11 to 1e-9 m for 2 mm particles.
// No error-free float transformation is used, so compilers that reassociate or contract float
// arithmetic cannot break the scheme; the exact parts are integer arithmetic.

// A scalar k QUANTUM + r.
struct QScalar {
    quanta: i32,
    rem: f32,
}

// A vector k QUANTUM + r, per component.
struct QVec {
    quanta: vec3<i32>,
    rem: vec3<f32>,
}

fn qscalar_value(s: QScalar) -> f32 {
    return f32(s.quanta) * QUANTUM + s.rem;
}

fn qscalar_sub(a: QScalar, b: QScalar) -> QScalar {
    return QScalar(a.quanta - b.quanta, a.rem - b.rem);
}

fn qscalar_add(a: QScalar, b: QScalar) -> QScalar {
    return QScalar(a.quanta + b.quanta, a.rem + b.rem);
}

// Nearest f32 of the vector (rounding ulp(|v|)/2): for directions and for quadrics, never for
// the overlaps that the precise paths give.
fn qvec_value(v: QVec) -> vec3<f32> {
    return vec3<f32>(v.quanta) * QUANTUM + v.rem;
}

// What qvec_value rounded away: v - qvec_value(v), exactly, as an anchored vector (whole quanta
// of the f32 value are split off in integers, the rest is exact; no float error-free transform).
fn qvec_rounding(v: QVec) -> vec3<f32> {
    let rounded = qvec_value(v);
    let whole = round(rounded / QUANTUM);
    return vec3<f32>(v.quanta - vec3<i32>(whole)) * QUANTUM + (v.rem - (rounded - whole * QUANTUM));
}

// Separation b - a of two anchored points.
fn qvec_difference(anchor_a: vec3<i32>, rem_a: vec3<f32>, anchor_b: vec3<i32>, rem_b: vec3<f32>) -> QVec {
    return QVec(anchor_b - anchor_a, rem_b - rem_a);
}

// v + s for a small f32 vector s (a surface offset): s is split into whole quanta, which are
// exact multiples of ulp(s) for |s| above QUANTUM, and an exact remainder below QUANTUM/2, so
// the remainder part stays small and precise.
fn qvec_add_small(v: QVec, s: vec3<f32>) -> QVec {
    let whole = round(s / QUANTUM);
    return QVec(v.quanta + vec3<i32>(whole), v.rem + (s - whole * QUANTUM));
}

// Re-anchors a remainder that a drift has grown: whole quanta move into the integer part, and
// r - m QUANTUM is exact (both are multiples of ulp(r), and the result is smaller than r).
fn qvec_normalize(v: QVec) -> QVec {
    let whole = round(v.rem / QUANTUM);
    return QVec(v.quanta + vec3<i32>(whole), v.rem - whole * QUANTUM);
}

// |v| as L QUANTUM + eta, with eta accurate to ~1e-7 QUANTUM. With L = round(|v|_f32 / QUANTUM):
//   |v|^2 - (L QUANTUM)^2 = QUANTUM^2 (sum k^2 - L^2) + sum (2 QUANTUM k + r) r,
// where sum k^2 - L^2 is a small integer (|v| is within about one quantum of L QUANTUM), so it
// is exact in wrapping u32 arithmetic even though k^2 itself overflows; and
//   |v| - L QUANTUM = (|v|^2 - (L QUANTUM)^2) / (|v| + L QUANTUM).
// Valid while |v| < 2^24 QUANTUM (about 4000 bounding diameters).
fn precise_length(v: QVec) -> QScalar {
    let approx = length(qvec_value(v));
    let whole = round(approx / QUANTUM);
    let l = i32(whole);
    let k = bitcast<vec3<u32>>(v.quanta);
    let lu = bitcast<u32>(l);
    let integer_excess = bitcast<i32>(k.x * k.x + k.y * k.y + k.z * k.z - lu * lu);
    let kq = vec3<f32>(v.quanta) * QUANTUM;
    let square_excess = f32(integer_excess) * QUANTUM * QUANTUM + dot(2.0 * kq + v.rem, v.rem);
    let denominator = approx + whole * QUANTUM;
    var eta = 0.0;
    if denominator > 0.0 {
        eta = square_excess / denominator;
    }
    return QScalar(l, eta);
}

// Component of an anchored vector along a wall direction: exact integer part when the
// direction is a coordinate axis, plain f32 otherwise.
fn qvec_along(v: QVec, direction: vec3<f32>, aligned_axis: u32) -> QScalar {
    if aligned_axis < 3u {
        let s = direction[aligned_axis];
        return QScalar(select(-v.quanta[aligned_axis], v.quanta[aligned_axis], s > 0.0), s * v.rem[aligned_axis]);
    }
    return QScalar(0, dot(direction, qvec_value(v)));
}

// The part of an anchored vector perpendicular to a wall direction (exact for aligned walls).
fn qvec_perpendicular(v: QVec, direction: vec3<f32>, aligned_axis: u32) -> QVec {
    if aligned_axis < 3u {
        var out = v;
        out.quanta[aligned_axis] = 0;
        out.rem[aligned_axis] = 0.0;
        return out;
    }
    let value = qvec_value(v);
    return qvec_normalize(QVec(vec3<i32>(0), value - direction * dot(direction, value)));
}

// --- Split angular momentum: mirrors gpu::anchor::split_momentum and join_momentum ---
//
// A body-frame angular momentum held as a coarse f32 vector c on a power-of-two grid g plus a
// fine f32 vector f with |f| <= g/2, pi = c + f exactly, about 40 significant bits (docs/
// ENGINES.md, "GPU rotation"). Free rotation conserves |pi|, and in one f32 its per-step
// rounding (6e-8 relative, in part systematic near a steady spin) would drift |pi| by 1e-4 over
// 1e4 steps. g is 2^-16 of the largest component's power of two, so c keeps at most 17
// significant bits and every carry below is exact; like the anchored positions, no float
// error-free transform is used (round() does the splitting), so a compiler's reassociation
// cannot fold it away.
struct SplitVec {
    coarse: vec3<f32>,
    fine: vec3<f32>,
}

// Smallest grid, 2^-100: momenta below 2^-84 kg m^2/s (1e-25; a 1 mm grain turns at 1e-12
// rad/s with 1e-13) keep at least this absolute resolution.
const SPLIT_MIN_GRID: f32 = 0x1p-100f;

// Grid of a vector's coarse part: its largest component's power of two (the exponent bits,
// exact), times 2^-16.
fn split_grid(v: vec3<f32>) -> f32 {
    let largest = max(abs(v.x), max(abs(v.y), abs(v.z)));
    let power = bitcast<f32>(bitcast<u32>(largest) & 0x7f800000u);
    return max(power * (1.0 / 65536.0), SPLIT_MIN_GRID);
}

// The nearest f32 of c + f (one rounding).
fn split_value(v: SplitVec) -> vec3<f32> {
    return v.coarse + v.fine;
}

// v + d, back on the grid of the sum: the fine part takes d (one rounding, at 2^-40 of the
// momentum), then whole grid steps move into the coarse part. c - c_hi and r - k are exact
// (multiples of ulp on both sides, the difference smaller than either), c_hi + k is exact (both
// multiples of g, below 2^18 g). A non-finite sum is kept whole in the coarse part, where the
// bit-pattern finiteness tests see it.
fn split_add(v: SplitVec, d: vec3<f32>) -> SplitVec {
    let fine = v.fine + d;
    let sum = v.coarse + fine;
    if !is_finite_vec3(sum) {
        return SplitVec(sum, vec3<f32>(0.0));
    }
    let g = split_grid(sum);
    // 1/g by the exponent bits (exact; WGSL allows 2.5 ulp for a division).
    let inverse = bitcast<f32>(0x7f000000u - bitcast<u32>(g));
    let coarse_hi = round(v.coarse * inverse) * g;
    let r = (v.coarse - coarse_hi) + fine;
    let k = round(r * inverse) * g;
    return SplitVec(coarse_hi + k, r - k);
}
