#!/usr/bin/env python3
"""The time-step criterion table of docs/VALIDATION.md §4 (stdlib only).

    python3 docs/dt_table.py docs/data/dt_criterion_ar*.csv [--fills docs/data/dt_criterion_fills.csv]

Reads the accuracy.csv files that benches/dt_criterion.sh copies to docs/data/ (one per
aspect ratio, rows of the dt_radius knob plus the base row) and prints one Markdown
table: per aspect ratio and setting, dt, the run's cost in particle-steps relative to
the finest step of that aspect ratio, W with its standard error, the difference from
the finest step's W over their combined error (z), the packing fraction, and the
elastic-collision energy and trajectory errors of `ellipdem accuracy`.

With --fills, a second table: the packing fraction per aspect ratio and radius over
its fills (seed 1 from the hopper run, the others from `ellipdem fill`), mean and
standard error, and its difference from the curvature radius's over their combined
error (Welch's t).
"""
import csv
import math
import re
import sys


def number(row, key):
    try:
        return float(row[key])
    except (KeyError, ValueError):
        return None


def main(paths):
    runs = {}
    print("| AR | radius | dt / t_R | dt (us) | cost | W (kg/s) | z vs finest | packing | energy error | trajectory error | status |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        ar = re.search(r"ar([0-9.]+)\.csv$", path).group(1)
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if r["knob"] in ("dt_radius", "base")]
        # One row per (radius, fraction): the base row may repeat a knob row.
        seen, unique = set(), []
        for r in rows:
            key = (r["dt_radius"], r["dt_fraction"])
            if key not in seen:
                seen.add(key)
                unique.append(r)
        unique.sort(key=lambda r: float(r["dt"]))
        finest = unique[0]
        w0, e0 = number(finest, "discharge_rate"), number(finest, "discharge_rate_error")
        steps0 = number(finest, "particle_steps")
        for r in unique:
            w, e = number(r, "discharge_rate"), number(r, "discharge_rate_error")
            steps = number(r, "particle_steps")
            cost = f"{steps / steps0:.2f}" if steps and steps0 else "-"
            wtext = f"{w:.4f} +- {e:.4f}" if w is not None and e is not None else "-"
            z = "-"
            if None not in (w, e, w0, e0) and r is not finest:
                z = f"{(w - w0) / math.hypot(e, e0):+.2f}"
            packing = number(r, "packing_fraction")
            if packing is not None and r["dt_fraction"] == "0.2":
                runs[(ar, r["dt_radius"])] = packing
            ptext = f"{packing:.4f}" if packing is not None else "-"
            print(
                f"| {ar} | {r['dt_radius']} | {r['dt_fraction']} | {float(r['dt']) * 1e6:.1f} | {cost} | "
                f"{wtext} | {z} | {ptext} | {float(r['energy_error']):.2e} | "
                f"{float(r['trajectory_error']):.2e} | {r['discharge_status']} |"
            )
    return runs


def packing_table(runs, fills_path):
    """runs: {(ar, radius): packing of seed 1 at 0.2 t_R}."""
    by = {}
    for (ar, radius), p in runs.items():
        by.setdefault((ar, radius), []).append(p)
    with open(fills_path) as f:
        for r in csv.DictReader(f):
            by.setdefault((r["aspect_ratio"], r["dt_radius"]), []).append(float(r["packing_fraction"]))
    def stats(v):
        n = len(v)
        m = sum(v) / n
        se = math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1) / n) if n > 1 else float("nan")
        return n, m, se
    print()
    print("| AR | radius | fills | packing fraction | difference from curvature | Welch t |")
    print("|---|---|---|---|---|---|")
    for ar in sorted({k[0] for k in by}, key=float):
        ref = stats(by[(ar, "curvature")]) if (ar, "curvature") in by else None
        for radius in ("curvature", "semi_axis", "equivalent"):
            if (ar, radius) not in by:
                continue
            n, m, se = stats(by[(ar, radius)])
            diff, t = "-", "-"
            if ref and radius != "curvature":
                d = m - ref[1]
                c = math.hypot(se, ref[2])
                diff = f"{d:+.4f} +- {c:.4f}"
                t = f"{d / c:+.2f}"
            print(f"| {ar} | {radius} | {n} | {m:.4f} +- {se:.4f} | {diff} | {t} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    fills = None
    if "--fills" in args:
        i = args.index("--fills")
        fills = args[i + 1]
        del args[i : i + 2]
    runs = main(args)
    if fills:
        packing_table(runs, fills)
