#!/usr/bin/env python3
"""Tables and figures of docs/RESULTS.md for the D = 20 d_v shape study (stdlib only).

    python3 docs/shapes_d20_report.py                 # Markdown tables on stdout, figures
    python3 docs/shapes_d20_report.py --derive sweeps/shapes_d20   # refresh the small CSVs

Run from anywhere; paths are relative to the repository root. The default mode reads
only committed files:

- docs/data/shapes_d20/*_summary.json and sweep.csv (one run per point, 27 points);
- docs/data/spheres_beverloo/*_summary.json and fit.json (spheres at D = 30 d);
- three small CSVs derived from the run folders (not committed: too large), written by
  --derive: discharge_d0-0.065_seed-1.csv (cumulative discharged mass against time),
  orifice_d0-0.065.csv (the orifice profiles of the nine runs at D0 = 6.5 d_v) and
  stagnant_zones.csv (the stagnant zone recomputed from each run's fields.csv, see
  stagnant_from_fields).

It prints every table of RESULTS.md's D = 20 d_v sections and writes the figures
docs/figures/d20_*.svg. Nothing is typed in by hand: all numbers come from those files.

Statistics: means over fills with the standard error sample sd / sqrt(n) and a 95%
Student t interval (n - 1 dof); Welch's t test (unequal variances, Welch-Satterthwaite
dof) with a two-sided p from the Student t distribution, computed here from the
regularized incomplete beta function (continued fraction, as in Numerical Recipes).
Beverloo fits: weighted nonlinear least squares (weights 1 / block error^2) over the
per-fill runs, standard errors from the Jacobian scaled by sqrt(max(1, chi2/dof)).
"""
import csv
import glob
import json
import math
import os
import random
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "docs", "data", "shapes_d20")
SPHERES = os.path.join(ROOT, "docs", "data", "spheres_beverloo")
FIGURES = os.path.join(ROOT, "docs", "figures")
ARS = [0.5, 1.0, 2.0]
COMPARISONS = [(0.5, 1.0), (2.0, 1.0)]
PROFILE_D0 = 0.065
TRACE_SEED = 1


# --------------------------------------------------------------------------------------
# Statistics


def betacf(a, b, x):
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 1000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1.0) < 1e-15:
            return h
    raise ArithmeticError("betacf did not converge")


def betai(a, b, x):
    """Regularized incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(ln_front) * betacf(a, b, x) / a
    return 1.0 - math.exp(ln_front) * betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t, dof):
    """P(|T| >= |t|) for Student's t with dof degrees of freedom (dof > 0, real)."""
    return betai(0.5 * dof, 0.5, dof / (dof + t * t))


def t_quantile(q, dof):
    """The q quantile (q > 0.5) of Student's t, by bisection on the CDF."""
    lo, hi = 0.0, 1e4
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 1.0 - 0.5 * t_two_sided_p(mid, dof) < q:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def self_test():
    for t, dof, p in [(2.776, 4, 0.05), (12.706, 1, 0.05), (4.303, 2, 0.05), (2.571, 5, 0.05),
                      (9.925, 2, 0.01), (1.96, 1e6, 0.05), (0.0, 3, 1.0)]:
        got = t_two_sided_p(t, dof)
        assert abs(got - p) < 2e-3 * max(p, 0.01), (t, dof, got, p)
    # t = 1 with 1 dof is the Cauchy distribution: P(|T| > 1) = 1/2 exactly.
    assert abs(t_two_sided_p(1.0, 1) - 0.5) < 1e-12
    assert abs(t_quantile(0.975, 4) - 2.7764) < 1e-3
    assert abs(t_quantile(0.975, 2) - 4.3027) < 1e-3
    assert abs(betai(2.0, 3.0, 0.4) - 0.5248) < 1e-4  # 1 - sum_{j<2} C(4,j) .4^j .6^(4-j)


def mean_sd(values):
    n = len(values)
    m = sum(values) / n
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1)) if n > 1 else float("nan")
    return m, sd


def summary_stats(values):
    """(n, mean, se, half-width of the 95% t interval)."""
    v = [x for x in values if x is not None and math.isfinite(x)]
    n = len(v)
    if n == 0:
        return 0, None, None, None
    m, sd = mean_sd(v)
    if n < 2:
        return 1, m, None, None
    se = sd / math.sqrt(n)
    return n, m, se, t_quantile(0.975, n - 1) * se


def welch(a, b):
    """Welch's t for mean(a) - mean(b): (t, dof, two-sided p), or None."""
    a = [x for x in a if x is not None and math.isfinite(x)]
    b = [x for x in b if x is not None and math.isfinite(x)]
    if len(a) < 2 or len(b) < 2:
        return None
    ma, sa = mean_sd(a)
    mb, sb = mean_sd(b)
    va, vb = sa * sa / len(a), sb * sb / len(b)
    if va + vb == 0.0:
        return None
    t = (ma - mb) / math.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va * va / (len(a) - 1) + vb * vb / (len(b) - 1))
    return t, dof, t_two_sided_p(t, dof)


def welch_power(delta, na, nb, trials=20000, seed=1):
    """Monte Carlo power of the two-sided Welch test at 0.05, normal data, equal sd,
    true difference delta sd (fixed seed, so the output is reproducible)."""
    rng = random.Random(seed)
    hits = 0
    for _ in range(trials):
        a = [rng.gauss(delta, 1.0) for _ in range(na)]
        b = [rng.gauss(0.0, 1.0) for _ in range(nb)]
        r = welch(a, b)
        hits += r is not None and r[2] < 0.05
    return hits / trials


# --------------------------------------------------------------------------------------
# Data


def aspect_ratio(s):
    shape = s["scene"]["particles"]["shape"]
    return 1.0 if shape["kind"] == "sphere" else float(shape["aspect_ratio"])


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def load_runs(folder, sweep_csv=True):
    gravity = {}
    if sweep_csv:
        for row in read_csv(os.path.join(folder, "sweep.csv")):
            gravity[row["point"]] = float(row["gravity"])
    runs = []
    for path in sorted(glob.glob(os.path.join(folder, "*_summary.json"))):
        with open(path) as f:
            s = json.load(f)
        point = os.path.basename(path)[: -len("_summary.json")]
        dis = s["discharge"]
        ws = s["analysis"]["wall_stress"]["discharge"]
        ff = s["analysis"]["flow_fields"]
        orf = s["analysis"]["orifice"]
        hop = s["scene"]["hopper"]
        g = gravity.get(point, 9.81)
        r = {
            "point": point,
            "seed": s["scene"]["fill"]["seed"],
            "ar": aspect_ratio(s),
            "d0": hop["orifice_diameter"],
            "D": hop["diameter"],
            "d": s["scene"]["particles"]["shape"].get("equivalent_diameter", s["scene"]["particles"]["shape"].get("diameter")),
            "n_particles": s["particles"],
            "g": g,
            "rate": dis["rate"],
            "err": dis["rate_standard_error"],
            "status": dis["status"],
            "jammed": bool(dis["jammed"]),
            "plateau": dis["plateau_reached"],
            "drift_z": dis["drift"]["z"],
            "first_half": dis.get("first_half_rate"),
            "second_half": dis.get("second_half_rate"),
            "window": dis["window"],
            "packing": s["packing_fraction"],
            "rho_b": s["bulk_density"],
            "surface": s["bed"]["surface_height"],
            "wall_time": s["wall_time_seconds"],
            "escaped": s.get("escaped_particles", 0) or 0,
            "valid": s["beverloo_valid_geometry"],
            "stag_vf_engine": ff["stagnant_zone"]["volume_fraction_of_bed"],
            "stag_angle_engine": ff["stagnant_zone"]["angle_deg"],
            "mixed_vf": ff["mixed_region"]["volume"] / (math.pi * (hop["diameter"] / 2) ** 2 * s["bed"]["surface_height"]),
            "mixed_wall": ff["mixed_region"]["near_wall_volume"],
            "sigma_n": ws["mean_side_normal_stress"],
            "sigma_n_norm": ws["mean_side_normal_stress"] / (s["bulk_density"] * g * hop["diameter"]),
            "share": ws["side_wall_weight_share"],
            "plate_share": ws["plate_force_over_weight"],
            "settled_samples": s["analysis"]["wall_stress"]["settled"]["samples"],
            "settled_plate": s["analysis"]["wall_stress"]["settled"]["plate_force"],
            "v_fit": orf.get("velocity_fit"),
            "phi_fit": orf.get("solid_fraction_fit"),
            "rate_check": orf.get("rate_check", {}).get("ratio"),
            "material": s["scene"]["material"],
            "wall_material": s["scene"]["wall_material"],
            "density": s["scene"]["particles"]["density"],
            "dt": s["dt"],
            "dt_over_tr": s["dt_over_rayleigh_time"],
            "duration": s["scene"]["discharge"]["duration"],
            "measure_from": s["scene"]["discharge"]["measure_from"],
            "mode": s["scene"]["discharge"]["mode"],
        }
        runs.append(r)
    return runs


def select(runs, **kw):
    out = []
    for r in runs:
        if all((abs(r[k] - v) < 1e-9 if isinstance(v, float) else r[k] == v) for k, v in kw.items()):
            out.append(r)
    return out


# --------------------------------------------------------------------------------------
# Derived CSVs (--derive): small series from the uncommitted run folders


def stagnant_from_fields(rows, threshold, seeds_relaxed):
    """The stagnant zone of src/analysis/zones.rs recomputed from fields.csv.

    Candidates: dense bins (solid fraction >= 0.3) with flow speed below `threshold`.
    The zone is the 4-connected set of candidates containing the bottom corner bin
    (the engine's rule when these runs were made, which their summaries carry) or,
    with seeds_relaxed, containing the corner bin or either of its two neighbours. The
    corner bin alone falls below the dense cut in 9 runs (docs/RESULTS.md "Flow
    pattern"). The engine is fixed as of commit 3f0e2fb: it seeds from every
    qualifying bin among the corner bin, its two neighbours and any bin within one d_v
    of the corner, which at these runs' bin size (d_v / 2) is the relaxed seed here,
    and gives the same zones as seeds_relaxed on all 27 runs' fields.csv. The
    committed summaries predate the fix, so this recomputation stays the source for
    these runs. Returns (volume, area, boundary points, angle in degrees)."""
    n_r = max(int(r["ir"]) for r in rows) + 1
    n_z = max(int(r["iz"]) for r in rows) + 1
    dr = float(rows[0]["r_max"]) - float(rows[0]["r_min"])
    dz = float(rows[0]["z_max"]) - float(rows[0]["z_min"])
    grid = {(int(r["ir"]), int(r["iz"])): r for r in rows}

    def val(ir, iz, key):
        x = float(grid[(ir, iz)][key])
        return x if math.isfinite(x) else float("nan")

    dense = {k: val(*k, "solid_fraction") >= 0.3 for k in grid}
    cand = {k: dense[k] and math.isfinite(val(*k, "flow_speed")) and val(*k, "flow_speed") < threshold for k in grid}
    seeds = [(n_r - 1, 0)] + ([(n_r - 2, 0), (n_r - 1, 1)] if seeds_relaxed else [])
    zone, stack = set(), [k for k in seeds if cand[k]]
    while stack:
        k = stack.pop()
        if k in zone:
            continue
        zone.add(k)
        ir, iz = k
        for j in [(ir - 1, iz), (ir + 1, iz), (ir, iz - 1), (ir, iz + 1)]:
            if j in cand and cand[j] and j not in zone:
                stack.append(j)
    volume = sum(math.pi * dr * dr * (2 * ir + 1) * dz for ir, _ in zone)
    area = len(zone) * dr * dz

    def crossing(x1, v1, x2, v2):
        a, b, t = math.log(max(v1, 1e-300)), math.log(max(v2, 1e-300)), math.log(threshold)
        if abs(b - a) < 1e-12:
            return 0.5 * (x1 + x2)
        return x1 + min(max((t - a) / (b - a), 0.0), 1.0) * (x2 - x1)

    boundary = []
    for ir in range(n_r):
        if (ir, 0) not in zone:
            continue
        top = 0
        while top + 1 < n_z and (ir, top + 1) in zone:
            top += 1
        above = top + 1
        if above < n_z and dense[(ir, above)]:
            h = crossing((top + 0.5) * dz, val(ir, top, "flow_speed"), (above + 0.5) * dz, val(ir, above, "flow_speed"))
            boundary.append(((ir + 0.5) * dr, h))
    wall_column = (n_r - 0.5) * dr
    fit = list(boundary)
    if len(fit) >= 4:
        fit = [p for p in fit if p[0] != wall_column]
    angle = None
    if len(fit) >= 2:
        mx = sum(p[0] for p in fit) / len(fit)
        my = sum(p[1] for p in fit) / len(fit)
        sxx = sum((p[0] - mx) ** 2 for p in fit)
        sxy = sum((p[0] - mx) * (p[1] - my) for p in fit)
        if sxx > 0:
            angle = math.degrees(math.atan(sxy / sxx))
    return volume, area, len(fit), angle, val(n_r - 1, 0, "solid_fraction")


def derive(run_root):
    runs = load_runs(DATA)
    # Stagnant zones, engine rule and relaxed seed.
    out = []
    for r in runs:
        with open(os.path.join(DATA, r["point"] + "_summary.json")) as f:
            s = json.load(f)
        sz = s["analysis"]["flow_fields"]["stagnant_zone"]
        rows = read_csv(os.path.join(run_root, r["point"], "fields.csv"))
        bed = math.pi * (r["D"] / 2) ** 2 * r["surface"]
        v0, a0, n0, ang0, corner_phi = stagnant_from_fields(rows, sz["threshold_speed"], False)
        # The engine's rule as the summaries were written (corner bin only, before the
        # fix of commit 3f0e2fb), recomputed, must reproduce the summary.
        assert abs(v0 / bed - sz["volume_fraction_of_bed"]) < 1e-6, (r["point"], v0 / bed, sz["volume_fraction_of_bed"])
        assert (ang0 is None) == (sz["angle_deg"] is None), r["point"]
        assert ang0 is None or abs(ang0 - sz["angle_deg"]) < 1e-3, (r["point"], ang0, sz["angle_deg"])
        v1, a1, n1, ang1, _ = stagnant_from_fields(rows, sz["threshold_speed"], True)
        out.append([r["point"], r["seed"], f"{r['ar']:g}", f"{r['d0']:g}", f"{corner_phi:.4f}",
                    f"{sz['threshold_speed']:.6g}", f"{v1 / bed:.6f}", f"{a1:.6g}", n1,
                    "" if ang1 is None else f"{ang1:.3f}"])
    with open(os.path.join(DATA, "stagnant_zones.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["point", "seed", "aspect_ratio", "orifice_diameter", "corner_solid_fraction",
                    "threshold_speed", "volume_fraction_of_bed", "area", "angle_fit_points", "angle_deg"])
        w.writerows(out)
    # Orifice profiles at D0 = 6.5 d_v, all fills.
    with open(os.path.join(DATA, "orifice_d0-0.065.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        cols = ["inner_radius", "outer_radius", "mid_radius", "solid_fraction", "solid_fraction_error",
                "velocity", "velocity_error", "particle_samples"]
        w.writerow(["point", "seed", "aspect_ratio"] + cols)
        for r in select(runs, d0=PROFILE_D0):
            for row in read_csv(os.path.join(run_root, r["point"], "orifice.csv")):
                w.writerow([r["point"], r["seed"], f"{r['ar']:g}"] + [f"{float(row[c]):.6g}" for c in cols])
    # Cumulative discharged mass, one fill per AR at D0 = 6.5 d_v.
    series = {}
    for r in select(runs, d0=PROFILE_D0, seed=TRACE_SEED):
        rows = read_csv(os.path.join(run_root, r["point"], "discharge.csv"))
        series[r["ar"]] = [(float(x["time"]), float(x["discharged_mass"])) for x in rows]
    times = [t for t, _ in series[1.0]]
    for ar in ARS:
        assert [t for t, _ in series[ar]] == times, "output times differ between runs"
    with open(os.path.join(DATA, f"discharge_d0-0.065_seed-{TRACE_SEED}.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time"] + [f"discharged_mass_ar-{ar:g}" for ar in ARS])
        for i, t in enumerate(times):
            w.writerow([f"{t:.6f}"] + [f"{series[ar][i][1]:.6g}" for ar in ARS])
    print("wrote stagnant_zones.csv, orifice_d0-0.065.csv, discharge_d0-0.065_seed-1.csv in", DATA)


# --------------------------------------------------------------------------------------
# Beverloo fit


def beverloo_fit(points, k_fixed=None):
    """Weighted least squares of W = C rho_b sqrt(g) (D0 - k d)^2.5 over points
    (dicts with rate, err, rho_b, g, d0, d). Returns a dict."""
    d = points[0]["d"]
    kmax = min(p["d0"] for p in points) / d - 1e-6

    def c_of_k(k):
        sw = sf = 0.0
        for p in points:
            f = p["rho_b"] * math.sqrt(p["g"]) * (p["d0"] - k * d) ** 2.5
            w = 1.0 / p["err"] ** 2
            sw += w * p["rate"] * f
            sf += w * f * f
        return sw / sf

    def chi2(c, k):
        return sum(((p["rate"] - c * p["rho_b"] * math.sqrt(p["g"]) * (p["d0"] - k * d) ** 2.5) / p["err"]) ** 2
                   for p in points)

    if k_fixed is None:
        lo, hi = -5.0, kmax
        gr = (math.sqrt(5) - 1) / 2
        a, b = hi - gr * (hi - lo), lo + gr * (hi - lo)
        fa, fb = chi2(c_of_k(a), a), chi2(c_of_k(b), b)
        for _ in range(300):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - gr * (hi - lo)
                fa = chi2(c_of_k(a), a)
            else:
                lo, a, fa = a, b, fb
                b = lo + gr * (hi - lo)
                fb = chi2(c_of_k(b), b)
        k = 0.5 * (lo + hi)
    else:
        k = k_fixed
    c = c_of_k(k)
    x2 = chi2(c, k)
    npar = 1 if k_fixed is not None else 2
    dof = len(points) - npar
    # Jacobian of the model over the errors.
    jtj = [[0.0, 0.0], [0.0, 0.0]]
    for p in points:
        base = p["rho_b"] * math.sqrt(p["g"])
        dc = base * (p["d0"] - k * d) ** 2.5 / p["err"]
        dk = -2.5 * c * base * d * (p["d0"] - k * d) ** 1.5 / p["err"]
        j = [dc, dk]
        for i in range(2):
            for m in range(2):
                jtj[i][m] += j[i] * j[m]
    scale = max(1.0, x2 / dof) if dof > 0 else 1.0
    if npar == 1:
        var_c, var_k, cov = scale / jtj[0][0], 0.0, 0.0
    else:
        det = jtj[0][0] * jtj[1][1] - jtj[0][1] ** 2
        var_c = scale * jtj[1][1] / det
        var_k = scale * jtj[0][0] / det
        cov = -scale * jtj[0][1] / det
    tq = t_quantile(0.975, dof) if dof > 0 else float("nan")
    return {
        "c": c, "k": k, "c_se": math.sqrt(var_c), "k_se": math.sqrt(var_k),
        "corr": cov / math.sqrt(var_c * var_k) if var_k > 0 else None,
        "chi2": x2, "dof": dof, "n": len(points), "t": tq,
        "p_chi2": chi2_sf(x2, dof) if dof > 0 else None,
    }


def chi2_sf(x, dof):
    """P(chi2_dof > x), from the regularized upper incomplete gamma (series / fraction)."""
    a, x = 0.5 * dof, 0.5 * x
    if x <= 0:
        return 1.0
    gln = math.lgamma(a)
    if x < a + 1:
        s = term = 1.0 / a
        ap = a
        for _ in range(1000):
            ap += 1
            term *= x / ap
            s += term
            if abs(term) < abs(s) * 1e-15:
                break
        return 1.0 - s * math.exp(-x + a * math.log(x) - gln)
    tiny = 1e-300
    b = x + 1 - a
    c, d = 1 / tiny, 1 / b
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = 1 / (d if abs(d) > tiny else tiny)
        c = b + an / c
        c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1) < 1e-15:
            break
    return math.exp(-x + a * math.log(x) - gln) * h


def merged_points(runs):
    """One point per orifice as `ellipdem fit` builds it: the mean over steady fills,
    error max(over-fill SE, inverse-variance within-run error 1 / sqrt(sum 1/err^2)),
    mean rho_b."""
    out = []
    for d0 in sorted({r["d0"] for r in runs}):
        rs = [r for r in runs if r["d0"] == d0 and r["status"] == "steady"]
        n, m, se, _ = summary_stats([r["rate"] for r in rs])
        within = 1.0 / math.sqrt(sum(r["err"] ** -2 for r in rs))
        out.append({"rate": m, "err": max(se, within), "rho_b": sum(r["rho_b"] for r in rs) / n,
                    "g": rs[0]["g"], "d0": d0, "d": rs[0]["d"]})
    return out


# --------------------------------------------------------------------------------------
# Formatting


def f3(x, digits=3):
    return "-" if x is None else f"{x:.{digits}f}"


def pm(m, se, digits=3):
    if m is None:
        return "-"
    if se is None:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {se:.{digits}f}"


def fmt_p(p):
    if p is None:
        return "-"
    if p < 1e-3:
        return f"{p:.1e}"
    return f"{p:.3f}"


def d0_label(r_or_d0, d=0.01):
    d0 = r_or_d0 if isinstance(r_or_d0, float) else r_or_d0["d0"]
    return f"{d0 / d:g}"


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------
# SVG


COLORS = {0.5: "#1f6fb4", 1.0: "#222222", 2.0: "#c8322a"}
MARKERS = {0.5: "circle", 1.0: "square", 2.0: "triangle"}


def esc(s):
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def nice_ticks(lo, hi, n=5):
    span = hi - lo
    raw = span / n
    mag = 10 ** math.floor(math.log10(raw))
    step = min((s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw), default=10 * mag)
    start = math.ceil(lo / step - 1e-9) * step
    ticks = []
    x = start
    while x <= hi + 1e-9 * step:
        ticks.append(round(x, 12))
        x += step
    return ticks


def tick_label(x):
    s = f"{x:.4g}"
    return "0" if s in ("-0", "0") else s


class Svg:
    def __init__(self, width, height):
        self.w, self.h, self.items = width, height, []

    def add(self, s):
        self.items.append(s)

    def text(self, x, y, s, size=12, anchor="middle", rotate=None, color="#000"):
        tr = f' transform="rotate({rotate} {x:.1f} {y:.1f})"' if rotate else ""
        self.add(f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}" fill="{color}"{tr}>{esc(s)}</text>')

    def save(self, path):
        body = "\n".join(self.items)
        svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.w}" height="{self.h}" '
               f'viewBox="0 0 {self.w} {self.h}" font-family="sans-serif">\n'
               f'<rect width="{self.w}" height="{self.h}" fill="#fff"/>\n{body}\n</svg>\n')
        with open(path, "w") as f:
            f.write(svg)
        return len(svg.encode())


class Axes:
    def __init__(self, svg, x, y, w, h, xlim, ylim, xlabel, ylabel, title=None):
        self.svg, self.x, self.y, self.w, self.h = svg, x, y, w, h
        self.xlim, self.ylim = xlim, ylim
        svg.add(f'<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="none" stroke="#000"/>')
        for t in nice_ticks(*xlim):
            px = self.X(t)
            svg.add(f'<line x1="{px:.1f}" y1="{y + h}" x2="{px:.1f}" y2="{y + h + 5}" stroke="#000"/>')
            svg.add(f'<line x1="{px:.1f}" y1="{y}" x2="{px:.1f}" y2="{y + h}" stroke="#ddd" stroke-width="0.6"/>')
            svg.text(px, y + h + 18, tick_label(t), 11)
        for t in nice_ticks(*ylim):
            py = self.Y(t)
            svg.add(f'<line x1="{x - 5}" y1="{py:.1f}" x2="{x}" y2="{py:.1f}" stroke="#000"/>')
            svg.add(f'<line x1="{x}" y1="{py:.1f}" x2="{x + w}" y2="{py:.1f}" stroke="#ddd" stroke-width="0.6"/>')
            svg.text(x - 8, py + 4, tick_label(t), 11, anchor="end")
        svg.text(x + w / 2, y + h + 38, xlabel, 12)
        svg.text(x - 48, y + h / 2, ylabel, 12, rotate=-90)
        if title:
            svg.text(x + w / 2, y - 10, title, 13)

    def X(self, v):
        return self.x + (v - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.w

    def Y(self, v):
        return self.y + self.h - (v - self.ylim[0]) / (self.ylim[1] - self.ylim[0]) * self.h

    def line(self, xs, ys, color, width=1.5, dash=None):
        pts = " ".join(f"{self.X(a):.1f},{self.Y(b):.1f}" for a, b in zip(xs, ys))
        da = f' stroke-dasharray="{dash}"' if dash else ""
        self.svg.add(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="{width}"{da}/>')

    def marker(self, px, py, kind, color, size=4):
        if kind == "circle":
            self.svg.add(f'<circle cx="{px:.1f}" cy="{py:.1f}" r="{size}" fill="{color}"/>')
        elif kind == "square":
            self.svg.add(f'<rect x="{px - size:.1f}" y="{py - size:.1f}" width="{2 * size}" height="{2 * size}" fill="{color}"/>')
        else:
            s = size * 1.2
            self.svg.add(f'<polygon points="{px:.1f},{py - s:.1f} {px - s:.1f},{py + s * 0.8:.1f} '
                         f'{px + s:.1f},{py + s * 0.8:.1f}" fill="{color}"/>')

    def points(self, xs, ys, errs, color, kind, open_=False):
        for a, b, e in zip(xs, ys, errs):
            px, py = self.X(a), self.Y(b)
            if e:
                y1, y2 = self.Y(b - e), self.Y(b + e)
                self.svg.add(f'<line x1="{px:.1f}" y1="{y1:.1f}" x2="{px:.1f}" y2="{y2:.1f}" stroke="{color}"/>')
                for yy in (y1, y2):
                    self.svg.add(f'<line x1="{px - 3:.1f}" y1="{yy:.1f}" x2="{px + 3:.1f}" y2="{yy:.1f}" stroke="{color}"/>')
            self.marker(px, py, kind, "#fff" if open_ else color)
            if open_:
                self.svg.add(f'<circle cx="{px:.1f}" cy="{py:.1f}" r="4" fill="none" stroke="{color}" stroke-width="1.3"/>')

    def band(self, x1, x2, color="#f1e2b0"):
        self.svg.add(f'<rect x="{self.X(x1):.1f}" y="{self.y}" width="{self.X(x2) - self.X(x1):.1f}" '
                     f'height="{self.h}" fill="{color}" opacity="0.6"/>')

    def legend(self, entries, x=None, y=None):
        x = self.x + 12 if x is None else x
        y = self.y + 16 if y is None else y
        for i, (label, color, kind, dash) in enumerate(entries):
            yy = y + 17 * i
            if kind == "line":
                da = f' stroke-dasharray="{dash}"' if dash else ""
                self.svg.add(f'<line x1="{x:.1f}" y1="{yy - 4:.1f}" x2="{x + 22:.1f}" y2="{yy - 4:.1f}" stroke="{color}" stroke-width="1.5"{da}/>')
            else:
                self.marker(x + 11, yy - 4, kind, color)
            self.svg.text(x + 28, yy, label, 11, anchor="start")


# --------------------------------------------------------------------------------------
# Report


def main():
    self_test()
    runs = load_runs(DATA)
    spheres30 = load_runs(SPHERES)
    assert len(runs) == 27, len(runs)
    d = runs[0]["d"]
    D = runs[0]["D"]
    d0s = sorted({r["d0"] for r in runs})
    stag = {row["point"]: row for row in read_csv(os.path.join(DATA, "stagnant_zones.csv"))}
    for r in runs:
        row = stag[r["point"]]
        r["stag_vf"] = float(row["volume_fraction_of_bed"])
        r["stag_angle"] = float(row["angle_deg"]) if row["angle_deg"] else None
        r["corner_phi"] = float(row["corner_solid_fraction"])
    unsteady = [r for r in runs if r["status"] != "steady"]
    out = []
    p = out.append

    # ---- Scale and validity
    heights = [r["surface"] for r in runs]
    p("### Scale\n")
    p(table(["quantity", "value"], [
        ["particles N", f"{runs[0]['n_particles']}"],
        ["hopper diameter D", f"{D:g} m = {D / d:g} d_v"],
        ["volume-equivalent diameter d_v", f"{d * 1000:g} mm"],
        ["settled bed height H (min-max over the 9 beds)", f"{min(heights):.4f}-{max(heights):.4f} m = {min(heights) / D:.3f}-{max(heights) / D:.3f} D"],
        ["orifices D0", ", ".join(f"{d0 / d:g} d_v ({d0 * 1000:g} mm)" for d0 in d0s)],
        ["largest particle dimension", f"AR 0.5: {d * 0.5 ** (-1 / 3) / d:.3f} d_v (disc diameter); AR 2: {d * 2 ** (2 / 3) / d:.3f} d_v (length)"],
        ["material (particles)", "E = {youngs_modulus:g} Pa, ν = {poisson_ratio:g}, μ = {sliding_friction:g}, rolling friction "
         "{rolling_friction:g} m, damping {normal_damping:g} (normal), {tangential_damping:g} (tangential)".format(**runs[0]["material"])
         + f", density {runs[0]['density']:g} kg/m³"],
        ["wall friction", f"{runs[0]['wall_material']['sliding_friction']:g}"],
        ["time step", f"{runs[0]['dt']:.3g} s = {runs[0]['dt_over_tr']:g} t_R"],
        ["discharge", f"`{runs[0]['mode']}` (recycled), {runs[0]['duration']:g} s, W measured from {runs[0]['measure_from']:g} s "
         f"(window {runs[0]['window'][1] - runs[0]['window'][0]:.2f} s)"],
        ["runs", f"{len(runs)} ({len({(r['ar'], r['seed']) for r in runs})} beds, one per AR and fill seed, each shared by its 3 orifices)"],
        ["escaped particles (all runs)", f"{sum(r['escaped'] for r in runs)}"],
        ["runs with `beverloo_valid_geometry` true", f"{sum(1 for r in runs if r['valid'])} of {len(runs)}"],
    ]))
    p("")
    rows = []
    for d0 in d0s:
        h_min = min(heights)
        rows.append([f"{d0 / d:g}", f"{D / d0:.2f}", "yes" if D > 2.5 * d0 else "no",
                     f"{(D - d0) / d:.1f} d_v", "yes" if D > d0 + 30 * d else "no",
                     f"{h_min / max(1.2 * D, 2 * d0):.3f}", "yes" if h_min >= max(1.2 * D, 2 * d0) else "no",
                     "yes" if d0 >= 6 * d else "no",
                     f"{d0 / (d * 2 ** (2 / 3)):.2f}"])
    p(table(["D0 / d_v", "D / D0", "D > 2.5 D0", "D - D0", "D > D0 + 30 d_v", "H_min / max(1.2 D, 2 D0)",
             "H >= 1.2 D", "D0 >= 6 d_v", "D0 / AR-2 length"], rows))

    # ---- Per point W
    p("\n### Discharge rate per point (mean over fills)\n")
    rows = []
    stats_w = {}
    for ar in ARS:
        for d0 in d0s:
            rs = select(runs, ar=ar, d0=d0)
            variants = [("all fills", rs)]
            if any(r["status"] != "steady" for r in rs):
                variants.append(("steady fills only", [r for r in rs if r["status"] == "steady"]))
            for label, sub in variants:
                n, m, se, hw = summary_stats([r["rate"] for r in sub])
                within = math.sqrt(sum(r["err"] ** 2 for r in sub)) / n
                nv, mv, sev, _ = summary_stats([r["rate"] / r["rho_b"] * 1000 for r in sub])
                jam = sum(r["jammed"] or r["status"] == "jammed" for r in sub)
                stats_w[(ar, d0, label)] = (n, m, se)
                flag = ", ".join(f"seed {r['seed']} {r['status']}" for r in sub if r["status"] != "steady")
                rows.append([f"{ar:g}", f"{d0 / d:g}", label + (f" ({flag})" if flag else ""), n,
                             f"{jam}/{n}", f"{m:.3f}", f"{se:.3f}", f"{m - hw:.3f}-{m + hw:.3f}",
                             f"{within:.3f}", f"{se / within:.2f}", pm(mv, sev, 3)])
    z = 1.959963984540054
    n3 = 3
    wilson_hi = (0 + z * z / 2 + z * math.sqrt(z * z / 4)) / (n3 + z * z)
    jam_total = sum(r["jammed"] or r["status"] == "jammed" for r in runs)
    p(f"Jammed runs: {jam_total} of {len(runs)} (`discharge.jammed` and `status`); a point with 0 of 3 jammed has a "
      f"jamming probability of 0 with a 95% Wilson interval of 0 to {wilson_hi:.2f}.\n")
    p(table(["AR", "D0 / d_v", "fills", "n", "jammed", "W (kg/s)", "SE over fills", "95% t interval",
             "within-run error of the mean", "SE / within-run", "W / ρ_b (L/s)"], rows))
    p("")
    # Ratios to spheres.
    rows = []
    for ar in (0.5, 2.0):
        for d0 in d0s:
            n1, m1, s1 = stats_w[(ar, d0, "all fills")]
            n0, m0, s0 = stats_w[(1.0, d0, "all fills")]
            ratio = m1 / m0
            err = ratio * math.sqrt((s1 / m1) ** 2 + (s0 / m0) ** 2)
            rb_ar = sum(r["rho_b"] for r in select(runs, ar=ar, d0=d0)) / n1
            rb_1 = sum(r["rho_b"] for r in select(runs, ar=1.0, d0=d0)) / n0
            vol = ratio * rb_1 / rb_ar
            rows.append([f"{ar:g}", f"{d0 / d:g}", f"{ratio:.3f} ± {err:.3f}", f"{vol:.3f} ± {err * rb_1 / rb_ar:.3f}"])
    p(table(["AR", "D0 / d_v", "W / W(AR 1)", "(W/ρ_b) / (W/ρ_b)(AR 1)"], rows))
    p("\nRatio errors: the over-fill SEs of the two means combined in quadrature.")

    p("\n### Unsteady and borderline runs\n")
    rows = []
    for r in runs:
        if r["status"] != "steady" or not r["plateau"] or abs(r["drift_z"]) > 2:
            rows.append([r["point"], r["status"], "yes" if r["plateau"] else "no", f"{r['drift_z']:.2f}",
                         f"{r['first_half']:.3f}", f"{r['second_half']:.3f}", f"{r['rate']:.3f} ± {r['err']:.3f}"])
    p(table(["run", "status", "blocking plateau", "drift z", "W first half", "W second half", "W"], rows))

    # ---- Packing, cost
    p("\n### Packing and cost per aspect ratio\n")
    rows = []
    for ar in ARS:
        beds = {}
        for r in select(runs, ar=ar):
            beds.setdefault(r["seed"], r)
        n, m, se, hw = summary_stats([b["packing"] for b in beds.values()])
        _, rb, rbse, _ = summary_stats([b["rho_b"] for b in beds.values()])
        _, hm, _, _ = summary_stats([b["surface"] / D for b in beds.values()])
        wt = [r["wall_time"] / 60 for r in select(runs, ar=ar)]
        rows.append([f"{ar:g}", n, f"{m:.4f} ± {se:.4f}", f"{m - hw:.4f}-{m + hw:.4f}", f"{rb:.0f} ± {rbse:.0f}",
                     f"{hm:.3f}", f"{sum(wt) / len(wt):.1f} ({min(wt):.1f}-{max(wt):.1f})"])
    p(table(["AR", "beds", "packing fraction ± SE over beds", "95% t interval", "ρ_b (kg/m³)", "H / D",
             "wall time per point, min: mean (range)"], rows))
    total = sum(r["wall_time"] for r in runs) / 3600
    p(f"\nSum of `wall_time_seconds` over the 27 points: {total:.2f} h (discharges; the 9 fills are not in it).")
    packs = {}
    for ar in ARS:
        packs[ar] = [b["packing"] for b in {r["seed"]: r for r in select(runs, ar=ar)}.values()]
    rows = []
    for a, b in COMPARISONS:
        t, dof, pv = welch(packs[a], packs[b])
        rows.append([f"AR {a:g} vs AR {b:g}", f"{(sum(packs[a]) / 3 - sum(packs[b]) / 3):+.4f}", f"{t:.2f}", f"{dof:.2f}", fmt_p(pv)])
    p("\nPacking, Welch's t over the three beds:\n")
    p(table(["comparison", "difference", "t", "dof", "p"], rows))

    # ---- Welch tests on W
    def test_rows(key, label, digits=3, scale=1.0, per_seed_mean=False, only_steady=False, err_key=None):
        rows = []
        for a, b in COMPARISONS:
            groups = [(f"{d0 / d:g}", d0) for d0 in d0s] + ([("all (seed means)", None)] if per_seed_mean else [])
            for glabel, d0 in groups:
                def vals(ar, steady_only=False):
                    if d0 is not None:
                        rs = select(runs, ar=ar, d0=d0)
                        if steady_only:
                            rs = [r for r in rs if r["status"] == "steady"]
                        return [None if r[key] is None else r[key] * scale for r in rs]
                    out_ = []
                    for seed in (1, 2, 3):
                        v = [r[key] for r in select(runs, ar=ar, seed=seed) if r[key] is not None]
                        out_.append(sum(v) / len(v) * scale if len(v) == 3 else None)
                    return out_
                variants = [("", False)]
                if only_steady and d0 is not None and any(r["status"] != "steady" for r in select(runs, ar=a, d0=d0)):
                    variants.append((" (steady fills only)", True))
                for vlabel, so in variants:
                    va, vb = vals(a, so), vals(b)
                    na, ma, sa, _ = summary_stats(va)
                    nb, mb, sb, _ = summary_stats(vb)
                    res = welch(va, vb)
                    rel = f"{(ma / mb - 1) * 100:+.1f}%" if ma is not None and mb else "-"
                    extra = []
                    if err_key:
                        # Conservative check: each mean's error is the larger of its over-fill
                        # SE and its within-run error sqrt(sum err^2) / n.
                        def cons(ar, steady_only, se):
                            rs = select(runs, ar=ar, d0=d0)
                            if steady_only:
                                rs = [r for r in rs if r["status"] == "steady"]
                            within = math.sqrt(sum((r[err_key] * scale) ** 2 for r in rs)) / len(rs)
                            return max(se, within), len(rs)
                        ea, ka = cons(a, so, sa)
                        eb, kb = cons(b, False, sb)
                        tc = (ma - mb) / math.sqrt(ea ** 2 + eb ** 2)
                        dofc = (ea ** 2 + eb ** 2) ** 2 / (ea ** 4 / (ka - 1) + eb ** 4 / (kb - 1))
                        extra = [f"{tc:.2f}", fmt_p(t_two_sided_p(tc, dofc))]
                    if res:
                        t, dof, pv = res
                        rows.append([label, f"AR {a:g} vs {b:g}", glabel + vlabel, f"{pm(ma, sa, digits)} (n={na})",
                                     f"{pm(mb, sb, digits)} (n={nb})", rel, f"{t:.2f}", f"{dof:.2f}", fmt_p(pv)] + extra)
                    else:
                        rows.append([label, f"AR {a:g} vs {b:g}", glabel + vlabel, f"{pm(ma, sa, digits)} (n={na})",
                                     f"{pm(mb, sb, digits)} (n={nb})", rel, "-", "-", "-"] + extra)
        return rows

    hdr = ["quantity", "comparison", "D0 / d_v", "first ± SE", "second ± SE", "difference", "Welch t", "dof", "p (two-sided)"]
    p("\n### Welch tests: discharge rate\n")
    hdr_w = hdr + ["t, errors max(over-fill, within-run)", "its p"]
    p(table(hdr_w, test_rows("rate", "W (kg/s)", only_steady=True, err_key="err")))
    p("")
    for r in runs:
        r["vol_rate"] = r["rate"] / r["rho_b"] * 1000
        r["vol_err"] = r["err"] / r["rho_b"] * 1000
    p(table(hdr_w, test_rows("vol_rate", "W/ρ_b (L/s)", only_steady=True, err_key="vol_err")))
    p("\nLast two columns: each mean's error is the larger of its over-fill SE and its within-run error "
      "sqrt(sum err²)/n (block errors, docs/PHYSICS.md §5), dof from the same errors; a check against an over-fill "
      "SE that happens to be small.")

    # ---- Flow pattern
    p("\n### Flow pattern per point\n")
    rows = []
    for ar in ARS:
        for d0 in d0s:
            rs = select(runs, ar=ar, d0=d0)
            e_n = sum(1 for r in rs if r["stag_vf_engine"] > 0)
            _, me, se_e, _ = summary_stats([r["stag_vf_engine"] for r in rs])
            n1, m1, s1, _ = summary_stats([r["stag_vf"] for r in rs])
            n2, m2, s2, _ = summary_stats([r["stag_angle"] for r in rs])
            n3, m3, s3, _ = summary_stats([r["mixed_vf"] for r in rs])
            cphi = ", ".join(f"{r['corner_phi']:.3f}" for r in sorted(rs, key=lambda r: r["seed"]))
            rows.append([f"{ar:g}", f"{d0 / d:g}", f"{pm(me, se_e)} ({e_n}/3 found)", cphi, pm(m1, s1),
                         f"{pm(m2, s2, 1)} (n={n2})", pm(m3, s3, 4)])
    p(table(["AR", "D0 / d_v", "stagnant volume / bed, engine rule", "corner-bin solid fraction (seeds 1-3)",
             "stagnant volume / bed, corner or neighbour seed", "stagnant angle (deg)", "mixed volume / bed"], rows))
    missed = [r for r in runs if r["stag_vf_engine"] == 0]
    found = [r for r in runs if r["stag_vf_engine"] > 0]
    p(f"\nThe engine rule finds no stagnant zone in {len(missed)} of {len(runs)} runs "
      f"({sum(1 for r in missed if r['ar'] != 1.0)} of {sum(1 for r in runs if r['ar'] != 1.0)} non-sphere runs); "
      f"their corner-bin solid fraction is {min(r['corner_phi'] for r in missed):.3f}-{max(r['corner_phi'] for r in missed):.3f}, "
      f"below the dense cut 0.3, against {min(r['corner_phi'] for r in found):.3f}-{max(r['corner_phi'] for r in found):.3f} "
      f"where it finds one. With the corner or neighbour seed every run has a zone; where the engine found one the two agree "
      f"to {max(abs(r['stag_vf'] - r['stag_vf_engine']) for r in found):.1e} in volume fraction.")
    p(f"\nMixed region touching the side wall: {sum(1 for r in runs if r['mixed_wall'] > 0)} of {len(runs)} runs.")
    p("\n### Welch tests: flow pattern\n")
    p(table(hdr, test_rows("stag_vf", "stagnant volume / bed", per_seed_mean=True)
            + test_rows("stag_angle", "stagnant angle (deg)", 1, per_seed_mean=True)
            + test_rows("mixed_vf", "mixed volume / bed", 4, per_seed_mean=True)))

    # ---- Wall stress
    p("\n### Wall stress during discharge per point\n")
    rows = []
    for ar in ARS:
        for d0 in d0s:
            rs = select(runs, ar=ar, d0=d0)
            cells = []
            for key, dg in [("sigma_n", 0), ("sigma_n_norm", 3), ("share", 3), ("plate_share", 3)]:
                _, m, se, _ = summary_stats([r[key] for r in rs])
                cells.append(pm(m, se, dg))
            rows.append([f"{ar:g}", f"{d0 / d:g}"] + cells)
    p(table(["AR", "D0 / d_v", "mean side σ_n (Pa)", "σ_n / ρ_b g D", "weight share on the side wall",
             "plate force / weight"], rows))
    p(f"\nSettled-bed wall stress: {sum(1 for r in runs if r['settled_plate'] == 0)} of {len(runs)} summaries "
      f"record a plate force of 0 for the settled bed, from {', '.join(str(x) for x in sorted({r['settled_samples'] for r in runs}))} "
      f"sample, so it is not used.")
    p("\n### Welch tests: wall stress\n")
    p(table(hdr, test_rows("sigma_n", "side σ_n (Pa)", 0, per_seed_mean=True)
            + test_rows("sigma_n_norm", "σ_n / ρ_b g D", 3, per_seed_mean=True)
            + test_rows("share", "side-wall weight share", 3, per_seed_mean=True)))

    # ---- Orifice fits
    p("\n### Orifice profiles: Janda fits per point (mean ± SE over fills)\n")
    rows = []
    for ar in ARS:
        for d0 in d0s:
            rs = select(runs, ar=ar, d0=d0)
            cells = []
            for fit_key in ("v_fit", "phi_fit"):
                for par in ("amplitude", "exponent", "reduced_chi2"):
                    _, m, se, _ = summary_stats([r[fit_key][par] for r in rs if r[fit_key]])
                    cells.append(pm(m, se, 1 if par == "reduced_chi2" else 3))
            _, mc, sc, _ = summary_stats([r["rate_check"] for r in rs])
            rows.append([f"{ar:g}", f"{d0 / d:g}"] + cells + [pm(mc, sc, 3)])
    p(table(["AR", "D0 / d_v", "v0 (m/s)", "α (velocity)", "its χ²/dof", "φ0", "β (solid fraction)", "its χ²/dof",
             "orifice mass flow / W"], rows))

    # ---- Power
    p("\n### Power of a comparison of two points with 3 fills each\n")
    rows = []
    for delta in (1.0, 2.0, 3.0, 4.0, 5.0):
        rows.append([f"{delta:g}", f"{welch_power(delta, 3, 3):.2f}", f"{welch_power(delta, 2, 3):.2f}"])
    p(table(["true difference / fill-to-fill sd", "power, 3 vs 3", "power, 2 vs 3"], rows))
    sds = []
    for ar in ARS:
        for d0 in d0s:
            v = [r["rate"] for r in select(runs, ar=ar, d0=d0)]
            m, sd = mean_sd(v)
            sds.append(sd / m)
    sds.sort()
    med = sds[len(sds) // 2]
    p(f"\nMonte Carlo, 20000 trials per entry, normal data with equal sd, two-sided Welch test at 0.05. "
      f"Fill-to-fill sd of W over the 9 points: {min(sds) * 100:.1f}% to {max(sds) * 100:.1f}% of W, median {med * 100:.1f}%: "
      f"at the median scatter a true difference of 3 sd is {3 * med * 100:.1f}% of W and of 4 sd {4 * med * 100:.1f}%.")

    # ---- Beverloo fits
    p("\n### Beverloo fits per aspect ratio (weighted, over the per-fill runs)\n")
    rows = []
    fits = {}
    fit_sets = [(f"{ar:g}", select(runs, ar=ar)) for ar in ARS]
    fit_sets.insert(1, ("0.5, steady fills only", [r for r in select(runs, ar=0.5) if r["status"] == "steady"]))
    fit_sets.append(("1 (spheres at D = 30 d, same method)", spheres30))
    for label, pts in fit_sets:
        f = beverloo_fit(pts)
        f1 = beverloo_fit(pts, k_fixed=1.5)
        fits[label] = (f, f1)
        rows.append([label, f["n"], f"{f['c']:.3f} ± {f['c_se']:.3f} (± {f['t'] * f['c_se']:.3f})",
                     f"{f['k']:.2f} ± {f['k_se']:.2f} (± {f['t'] * f['k_se']:.2f})", f"{f['corr']:.3f}",
                     f"{f['chi2'] / f['dof']:.2f} ({f['dof']})", fmt_p(f["p_chi2"]),
                     f"{f1['c']:.4f} ± {f1['c_se']:.4f} (± {f1['t'] * f1['c_se']:.4f})", f"{f1['chi2'] / f1['dof']:.2f}"])
    p(table(["AR", "runs", "C ± SE (± 95%)", "k ± SE (± 95%)", "corr(C, k)", "χ²/dof (dof)", "p(χ²)",
             "C at k = 1.5 ± SE (± 95%)", "χ²/dof at k = 1.5"], rows))
    p("\nErrors: Jacobian standard errors scaled by sqrt(max(1, χ²/dof)); 95% half-widths with t at the fit's dof.")
    # Replica of `ellipdem fit` (one merged point per orifice).
    p("\nThe same law fitted as `ellipdem fit docs/data/shapes_d20/sweep.csv` fits it (one point per orifice: "
      "the mean over steady fills, error max(over-fill SE, within-run error), 1 dof):\n")
    rows = []
    for ar in ARS:
        f = beverloo_fit(merged_points(select(runs, ar=ar)))
        f1 = beverloo_fit(merged_points(select(runs, ar=ar)), k_fixed=1.5)
        rows.append([f"{ar:g}", f"{f['c']:.4f} ± {f['t'] * f['c_se']:.4f}", f"{f['k']:.3f} ± {f['t'] * f['k_se']:.3f}",
                     f"{f['corr']:.3f}", f"{f['chi2'] / f['dof']:.2f}", f"{f1['c']:.4f} ± {f1['t'] * f1['c_se']:.4f}"])
    p(table(["AR", "C (± 95%)", "k (± 95%)", "corr(C, k)", "χ²/dof", "C at k = 1.5 (± 95%)"], rows))
    with open(os.path.join(SPHERES, "fit.json")) as fh:
        sfit = json.load(fh)["per_aspect_ratio"][0]
    p(f"\n`docs/data/spheres_beverloo/fit.json` (spheres, D = 30 d, one point per orifice): C = {sfit['c']:.3f} ± "
      f"{sfit['c_ci95']:.3f}, k = {sfit['k']:.2f} ± {sfit['k_ci95']:.2f} (95%), corr {sfit['correlation']:.3f}; "
      f"at k = 1.5: C = {sfit['c_at_reference_k']['c']:.3f} ± {sfit['c_at_reference_k']['c_ci95']:.3f}.")
    # C at k = 1.5 compared between ARs.
    rows = []
    for a, b in [("0.5", "1"), ("0.5, steady fills only", "1"), ("2", "1"), ("1", "1 (spheres at D = 30 d, same method)")]:
        for which, idx, par in [("C at k = 1.5", 1, "c"), ("free C", 0, "c"), ("free k", 0, "k")]:
            fa, fb = fits[a][idx], fits[b][idx]
            ea, eb = fa[par + "_se"], fb[par + "_se"]
            z = (fa[par] - fb[par]) / math.sqrt(ea ** 2 + eb ** 2)
            dof = (ea ** 2 + eb ** 2) ** 2 / (ea ** 4 / fa["dof"] + eb ** 4 / fb["dof"])
            rows.append([f"AR {a} vs AR {b}", which, f"{fa[par]:.3f} vs {fb[par]:.3f}", f"{z:.2f}", f"{dof:.1f}",
                         fmt_p(t_two_sided_p(z, dof))])
    p("\nFitted constants compared (t = difference / combined SE, Welch-Satterthwaite dof from the fits' dof):\n")
    p(table(["comparison", "constant", "values", "t", "dof", "p"], rows))

    # ---- Spheres at D = 30 d, per fill
    p("\n### Spheres at D = 30 d, per fill (docs/data/spheres_beverloo)\n")
    s30_d0 = sorted({r["d0"] for r in spheres30})
    rows = []
    for seed in sorted({r["seed"] for r in spheres30}):
        rows.append([f"{seed}"] + [pm(select(spheres30, d0=d0, seed=seed)[0]["rate"], select(spheres30, d0=d0, seed=seed)[0]["err"])
                                    for d0 in s30_d0])
    cells_m, cells_r = [], []
    for d0 in s30_d0:
        rs = select(spheres30, d0=d0)
        n, m, se, _ = summary_stats([r["rate"] for r in rs])
        within = math.sqrt(sum(r["err"] ** 2 for r in rs)) / n
        cells_m.append(pm(m, se))
        cells_r.append(f"{se / within:.2f}")
    rows.append(["mean over fills ± over-fill SE"] + cells_m)
    rows.append(["over-fill SE / within-run error"] + cells_r)
    p(table(["fill"] + [f"D0 = {d0 / d:g} d ({d0 * 1000:g} mm)" for d0 in s30_d0], rows))
    st = [r["status"] for r in spheres30]
    p(f"\n{st.count('steady')} of {len(st)} runs steady, {sum(1 for r in spheres30 if r['plateau'])} with the blocking "
      f"plateau reached, {sum(1 for r in spheres30 if r['jammed'])} jammed; {spheres30[0]['n_particles']} spheres, "
      f"packing {sum(r['packing'] for r in spheres30) / len(spheres30):.3f}.")

    # ---- Spheres at D = 20 d_v and D = 30 d
    p("\n### Spheres: D = 20 d against D = 30 d at the shared orifices\n")
    rows = []
    for d0 in sorted({r["d0"] for r in spheres30}):
        a = [r["rate"] for r in select(runs, ar=1.0, d0=d0)]
        b = [r["rate"] for r in select(spheres30, d0=d0)]
        if not a:
            continue
        na, ma, sa, _ = summary_stats(a)
        nb, mb, sb, _ = summary_stats(b)
        t, dof, pv = welch(a, b)
        rows.append([f"{d0 / d:g}", f"{ma:.3f} ± {sa:.3f}", f"{mb:.3f} ± {sb:.3f}", f"{(ma / mb - 1) * 100:+.1f}%",
                     f"{t:.2f}", f"{dof:.2f}", fmt_p(pv)])
    rb20 = sum(r["rho_b"] for r in select(runs, ar=1.0)) / 9
    rb30 = sum(r["rho_b"] for r in spheres30) / len(spheres30)
    p(table(["D0 / d", "W, D = 20 d (kg/s)", "W, D = 30 d (kg/s)", "difference", "Welch t", "dof", "p"], rows))
    p(f"\nMean ρ_b: {rb20:.0f} kg/m³ at D = 20 d, {rb30:.0f} kg/m³ at D = 30 d.")

    print("\n".join(out))
    figures(runs, fits, d0s, d)


def figures(runs, fits, d0s, d):
    sizes = {}
    # 1. Cumulative discharged mass against time.
    rows = read_csv(os.path.join(DATA, f"discharge_d0-0.065_seed-{TRACE_SEED}.csv"))
    t = [float(r["time"]) for r in rows]
    svg = Svg(620, 420)
    mmax = max(float(r[f"discharged_mass_ar-{ar:g}"]) for r in rows for ar in ARS)
    ax = Axes(svg, 75, 40, 500, 310, (0, 2.5), (0, math.ceil(mmax)), "time since the orifice opened (s)",
              "cumulative discharged mass (kg)", f"D0 = {PROFILE_D0 / d:g} d_v, fill seed {TRACE_SEED}")
    w0, w1 = select(runs, ar=1.0, d0=PROFILE_D0, seed=TRACE_SEED)[0]["window"]
    ax.band(w0, w1)
    svg.text(ax.X(0.5 * (w0 + w1)), ax.y + 16, "measuring window", 11, color="#7a6420")
    entries = []
    for ar in ARS:
        m = [float(r[f"discharged_mass_ar-{ar:g}"]) for r in rows]
        ax.line(t, m, COLORS[ar], 1.6)
        run = select(runs, ar=ar, d0=PROFILE_D0, seed=TRACE_SEED)[0]
        # Mean-flux line through the window: mass at the window start + W (t - t0).
        i0 = min(range(len(t)), key=lambda i: abs(t[i] - w0))
        ax.line([w0, w1], [m[i0], m[i0] + run["rate"] * (w1 - w0)], COLORS[ar], 0.9, "5,3")
        entries.append((f"AR {ar:g}: W = {run['rate']:.3f} ± {run['err']:.3f} kg/s", COLORS[ar], "line", None))
    entries.append(("slope W over the window", "#666", "line", "5,3"))
    ax.legend(entries, ax.x + 12, ax.y + 40)
    sizes["d20_discharge_time.svg"] = svg.save(os.path.join(FIGURES, "d20_discharge_time.svg"))

    # 2. Orifice profiles.
    prof = read_csv(os.path.join(DATA, "orifice_d0-0.065.csv"))
    svg = Svg(960, 420)
    R0 = PROFILE_D0 / 2
    axes = [Axes(svg, 75, 40, 370, 310, (0, 1), (0, 1.2), "r / R0", "downward velocity v (m/s)",
                 f"velocity at the orifice, D0 = {PROFILE_D0 / d:g} d_v"),
            Axes(svg, 555, 40, 370, 310, (0, 1), (0, 0.7), "r / R0", "solid fraction φ",
                 f"solid fraction at the orifice, D0 = {PROFILE_D0 / d:g} d_v")]
    for ar in ARS:
        rs = [r for r in prof if abs(float(r["aspect_ratio"]) - ar) < 1e-9]
        seeds = sorted({r["seed"] for r in rs})
        radii = sorted({r["mid_radius"] for r in rs}, key=float)
        # The annuli are the same for every fill at one orifice.
        for s in seeds:
            assert sorted((r["mid_radius"] for r in rs if r["seed"] == s), key=float) == radii
        for ax, key, fit_key in [(axes[0], "velocity", "v_fit"), (axes[1], "solid_fraction", "phi_fit")]:
            xs, ys, es = [], [], []
            for rad in radii:
                vals = [float(r[key]) for r in rs if r["mid_radius"] == rad]
                n, m, se, _ = summary_stats(vals)
                xs.append(float(rad) / R0 + (ar - 1) * 0.006)
                ys.append(m)
                es.append(se)
            ax.points(xs, ys, es, COLORS[ar], MARKERS[ar])
            fr = [r for r in select(runs, ar=ar, d0=PROFILE_D0) if r[fit_key]]
            amp = sum(r[fit_key]["amplitude"] for r in fr) / len(fr)
            ex = sum(r[fit_key]["exponent"] for r in fr) / len(fr)
            cx = [i / 100 for i in range(0, 100)] + [0.995, 0.999]
            ax.line(cx, [amp * (1 - x * x) ** ex for x in cx], COLORS[ar], 1.2, "6,3")
    axes[0].legend([(f"AR {ar:g}", COLORS[ar], MARKERS[ar], None) for ar in ARS]
                   + [("Janda fit (mean of 3 fills)", "#666", "line", "6,3")], axes[0].x + 15, axes[0].y + 225)
    svg.text(480, 410, "points: mean ± SE over 3 fills, 8 annuli of equal area; curves: y0 (1 - (r/R0)^2)^exponent "
             "with the fills' mean y0 and exponent", 11)
    sizes["d20_orifice_profiles.svg"] = svg.save(os.path.join(FIGURES, "d20_orifice_profiles.svg"))

    # 3. Packing fraction against AR.
    svg = Svg(520, 400)
    vals = {}
    for ar in ARS:
        beds = {r["seed"]: r["packing"] for r in select(runs, ar=ar)}
        vals[ar] = summary_stats(list(beds.values()))
    lo = min(v[1] - v[3] for v in vals.values())
    hi = max(v[1] + v[3] for v in vals.values())
    pad = 0.2 * (hi - lo)
    ax = Axes(svg, 80, 40, 400, 290, (0.3, 2.2), (lo - pad, hi + pad), "aspect ratio AR",
              "packing fraction of the settled bed", "packing fraction, 3 beds per AR")
    for ar in ARS:
        beds = [r["packing"] for r in {r["seed"]: r for r in select(runs, ar=ar)}.values()]
        ax.points([ar + 0.04] * 3, beds, [None] * 3, COLORS[ar], MARKERS[ar], open_=True)
        n, m, se, hw = vals[ar]
        ax.points([ar - 0.04], [m], [se], COLORS[ar], MARKERS[ar])
    ax.legend([("mean ± SE over beds", "#222", "square", None), ("single beds", "#888", "circle", None)],
              ax.x + 230, ax.y + 250)
    sizes["d20_packing.svg"] = svg.save(os.path.join(FIGURES, "d20_packing.svg"))

    # 4. W against D0 with Beverloo fits.
    svg = Svg(620, 440)
    wmax = max(r["rate"] for r in runs)
    ax = Axes(svg, 75, 40, 500, 320, (4.5, 8), (0, math.ceil(wmax * 1.1 * 2) / 2), "orifice diameter D0 / d_v",
              "discharge rate W (kg/s)", "W against D0 at D = 20 d_v, with Beverloo fits")
    entries = []
    for ar in ARS:
        xs, ys, es = [], [], []
        for d0 in d0s:
            n, m, se, _ = summary_stats([r["rate"] for r in select(runs, ar=ar, d0=d0)])
            xs.append(d0 / d + (ar - 1) * 0.05)
            ys.append(m)
            es.append(se)
        ax.points(xs, ys, es, COLORS[ar], MARKERS[ar])
        f = fits[f"{ar:g}"][0]
        rb = sum(r["rho_b"] for r in select(runs, ar=ar)) / 9
        g = runs[0]["g"]
        cx = [4.5 + i * 0.05 for i in range(71)]
        cy = [f["c"] * rb * math.sqrt(g) * max(x * d - f["k"] * d, 0) ** 2.5 for x in cx]
        ax.line(cx, cy, COLORS[ar], 1.2, "6,3")
        entries.append((f"AR {ar:g}: C = {f['c']:.2f}, k = {f['k']:.2f}", COLORS[ar], MARKERS[ar], None))
    entries.append(("points: mean ± SE over 3 fills; dashed: fit", "#666", "line", "6,3"))
    ax.legend(entries)
    sizes["d20_beverloo.svg"] = svg.save(os.path.join(FIGURES, "d20_beverloo.svg"))
    for name, size in sizes.items():
        assert size < 60000, (name, size)
    print("\n" + ", ".join(f"docs/figures/{n} ({s / 1000:.1f} kB)" for n, s in sizes.items()), file=sys.stderr)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--derive":
        self_test()
        derive(sys.argv[2])
    elif len(sys.argv) == 1:
        main()
    else:
        sys.exit(__doc__)
