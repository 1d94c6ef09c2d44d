#!/usr/bin/env python3
"""Tables of docs/RESULTS.md from the run folders of a study sweep (stdlib only).

    python3 docs/study_tables.py sweeps/study_2core sweeps/study_2core_seed2 > tables.md

Reads every <dir>/*/summary.json and wall_stress.csv the runs wrote (nothing is
recomputed from raw particle data: these are the observers' own outputs) and prints
Markdown: the discharge rates with their standard errors, the flow-pattern scalars
and the wall-stress scalars per aspect ratio. Per-AR values are means over the
independent runs that flowed (different orifices and fill seeds), with the standard
error of that mean (sample standard deviation / sqrt(n)); n is given.
"""
import csv
import json
import math
import os
import sys


def runs(dirs):
    for d in dirs:
        for name in sorted(os.listdir(d)):
            path = os.path.join(d, name, "summary.json")
            if os.path.isfile(path):
                with open(path) as f:
                    yield os.path.join(d, name), json.load(f)


def aspect_ratio(s):
    shape = s["scene"]["particles"]["shape"]
    return 1.0 if shape["kind"] == "sphere" else float(shape["aspect_ratio"])


def mean_se(values):
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None, 0
    m = sum(v) / len(v)
    if len(v) < 2:
        return m, None, 1
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))
    return m, sd / math.sqrt(len(v)), len(v)


def fmt(m, se, n, digits=3):
    if m is None:
        return "-"
    if se is None:
        return f"{m:.{digits}g} (n={n})"
    return f"{m:.{digits}g} ± {se:.2g} (n={n})"


def side_profile(run_dir, stage):
    """Mean side-wall normal and shear stress over the bed (Pa), from wall_stress.csv."""
    normal, shear = [], []
    with open(os.path.join(run_dir, "wall_stress.csv")) as f:
        for row in csv.DictReader(f):
            if row["profile"] == stage and row["wall"] == "side" and float(row["contacts_per_sample"]) > 0:
                normal.append(float(row["normal_stress"]))
                shear.append(float(row["shear_stress"]))
    return (sum(normal) / len(normal) if normal else None, sum(shear) / len(shear) if shear else None)


def main(dirs):
    all_runs = list(runs(dirs))
    print("### Discharge rate W (kg/s, ± block-averaged standard error)\n")
    d0s = sorted({s["scene"]["hopper"]["orifice_diameter"] for _, s in all_runs})
    ars = sorted({aspect_ratio(s) for _, s in all_runs})
    print("| AR | " + " | ".join(f"D0 = {d0 * 1000:.0f} mm" for d0 in d0s) + " | packing | wall time per run (s) |")
    print("|---" * (len(d0s) + 3) + "|")
    for ar in ars:
        cells = []
        packing, wall = [], []
        for d0 in d0s:
            entries = []
            for _, s in all_runs:
                if aspect_ratio(s) != ar or s["scene"]["hopper"]["orifice_diameter"] != d0:
                    continue
                dis = s["discharge"]
                packing.append(s["packing_fraction"])
                wall.append(s["wall_time_seconds"])
                if dis["status"] == "steady":
                    entries.append(f"{dis['rate']:.4f} ± {dis['rate_standard_error']:.4f}")
                else:
                    entries.append(dis["status"])
            cells.append("; ".join(entries) if entries else "")
        pm, _, _ = mean_se(packing)
        print(f"| {ar:g} | " + " | ".join(cells) + f" | {pm:.3f} | {min(wall):.0f}–{max(wall):.0f} |")
    print("\nSeveral entries in a cell: independent fills (seeds 1, 2, 3 in order; a missing seed at that point did not run).\n")

    print("### Flow pattern per aspect ratio (runs that flowed)\n")
    print("| AR | stagnant-zone angle (deg from the plate) | stagnant volume / bed | mixed-region volume / bed | P2 of the axis to the flow (flowing bins) |")
    print("|---|---|---|---|---|")
    for ar in ars:
        angle, stag, mixed, p2 = [], [], [], []
        for _, s in all_runs:
            if aspect_ratio(s) != ar or s["discharge"]["status"] != "steady":
                continue
            ff = s["analysis"]["flow_fields"]
            bed_volume = ff["particle_volume_in_grid"] / max(s["packing_fraction"], 1e-9)
            sz = ff["stagnant_zone"]
            angle.append(sz.get("angle_deg"))
            stag.append(sz.get("volume_fraction_of_bed"))
            mixed.append(ff["mixed_region"]["volume"] / bed_volume)
            p2.append(ff.get("mean_p2_flow_flowing"))
        print(
            f"| {ar:g} | {fmt(*mean_se(angle))} | {fmt(*mean_se(stag))} | {fmt(*mean_se(mixed))} | {fmt(*mean_se(p2))} |"
        )

    print("\n### Wall stress per aspect ratio\n")
    print(
        "Settled bed: one per fill (the orifice is closed while filling, so the runs of one seed share it). "
        "Discharge: time average over the steady window, one per run that flowed. "
        "Stresses also in units of rho_b g D (rho_b the measured bulk density).\n"
    )
    print("| AR | settled: mean side σ_n (Pa) | settled: σ_n / ρ_b g D | settled: weight share on the side wall | discharge: mean side σ_n (Pa) | discharge: σ_n / ρ_b g D | discharge: weight share on the side wall |")
    print("|---|---|---|---|---|---|---|")
    for ar in ars:
        settled = {}
        dn, dnn, dshare = [], [], []
        for run_dir, s in all_runs:
            if aspect_ratio(s) != ar:
                continue
            ws = s["analysis"]["wall_stress"]
            rho_g_d = s["bulk_density"] * s["scene"]["time"].get("gravity", 9.81) * s["scene"]["hopper"]["diameter"]
            seed = s["scene"].get("fill", {}).get("seed", 1)
            n_set, _ = side_profile(run_dir, "settled")
            st = ws["settled"]
            settled[seed] = (n_set, n_set / rho_g_d if n_set else None, st["side_wall_vertical_force"] / st["weight"])
            if s["discharge"]["status"] == "steady":
                n_dis, _ = side_profile(run_dir, "discharge")
                di = ws["discharge"]
                dn.append(n_dis)
                dnn.append(n_dis / rho_g_d if n_dis else None)
                dshare.append(di["side_wall_vertical_force"] / di["weight"])
        sv = list(settled.values())
        print(
            f"| {ar:g} | {fmt(*mean_se([v[0] for v in sv]))} | {fmt(*mean_se([v[1] for v in sv]))} | {fmt(*mean_se([v[2] for v in sv]))} "
            f"| {fmt(*mean_se(dn))} | {fmt(*mean_se(dnn))} | {fmt(*mean_se(dshare))} |"
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
