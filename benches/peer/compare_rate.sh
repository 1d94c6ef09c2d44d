#!/usr/bin/env bash
# Discharge rate against LIGGGHTS 3.8 on the same bed (docs/VALIDATION.md §7): the peer
# scene (10 000 spheres of 5 mm, 0.1 m cylinder, 30 mm orifice, Hertz + Mindlin with
# history, mu 0.5, e 0.5, E 1e7 Pa, dt 2e-5 s) discharged by both codes from the settled
# bed LIGGGHTS wrote, for DURATION seconds (default 1.5). Prints each code's W, the mean
# mass flux over [0.3 s, DURATION], with the standard error of six block fluxes, and the
# difference. About 8 minutes on 2 cores.
#
#   benches/peer/compare_rate.sh [OUT_DIR=/tmp/peer_rate]
#
# DURATION and ELLIPDEM (a binary instead of this checkout's build) from the environment.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
out=${1:-/tmp/peer_rate}
duration=${DURATION:-1.5}
mkdir -p "$out"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
bed=$here/bed.dump
bedstep=$(sed -n 2p "$bed" | tr -d '[:space:]')
plate=$here/plate_hole.stl
[ -r "$plate" ] || python3 "$here/make_plate_stl.py" "$plate" >/dev/null
dt=2e-5
steps=$(python3 -c "print(round($duration / $dt))")

[ -n "${ELLIPDEM:-}" ] || (cd "$root" && cargo build --release -q)
ellipdem=${ELLIPDEM:-$root/target/release/ellipdem}

(cd "$out" && mpirun -np 2 liggghts -in "$here/discharge.in" -log "$out/liggghts.log" \
    -var bed "$bed" -var bedstep "$bedstep" -var plate "$plate" -var nsteps "$steps" \
    > "$out/liggghts.stdout" 2>&1) || { tail -20 "$out/liggghts.stdout" >&2; exit 1; }
rm -rf "$out/ellipdem"
"$ellipdem" --threads 2 run "$here/peer_scene.json" --bed "$bed" --backend cpu \
    --set discharge.duration="$duration" --out "$out/ellipdem" --quiet > "$out/ellipdem.stdout" 2>&1 \
    || { cat "$out/ellipdem.stdout" >&2; exit 1; }

python3 - "$out" "$bedstep" "$dt" "$duration" <<'PY'
import csv, math, statistics as st, sys
out, bedstep, dt, duration = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
mass = 2500 * math.pi / 6 * 0.005**3   # one sphere of the peer bed (kg)

def liggghts():
    # thermo rows "step atoms ..." every 1000 steps; atoms leave 0.01 m below the plate
    rows, on = [], False
    for line in open(f"{out}/liggghts.log"):
        f = line.split()
        if f[:2] == ["Step", "Atoms"]:
            on = True
        elif on and len(f) >= 2 and f[0].isdigit():
            rows.append(((int(f[0]) - bedstep) * dt, int(f[1])))
        elif rows:
            on = False
    return [(t, (rows[0][1] - n) * mass) for t, n in rows]

def ellipdem():
    return [(float(r["time"]), float(r["discharged_mass"]))
            for r in csv.DictReader(open(f"{out}/ellipdem/discharge.csv"))]

def at(series, t):
    for (ta, ma), (tb, mb) in zip(series, series[1:]):
        if ta <= t <= tb:
            return ma if tb == ta else ma + (mb - ma) * (t - ta) / (tb - ta)
    raise ValueError(f"t = {t} outside the series")

def rate(series, t0, t1, blocks=6):
    edges = [t0 + (t1 - t0) * k / blocks for k in range(blocks + 1)]
    fluxes = [(at(series, b) - at(series, a)) / (b - a) for a, b in zip(edges, edges[1:])]
    return (at(series, t1) - at(series, t0)) / (t1 - t0), st.stdev(fluxes) / math.sqrt(blocks)

t0, t1 = 0.3, duration
(wl, el), (we, ee) = rate(liggghts(), t0, t1), rate(ellipdem(), t0, t1)
diff, err = we - wl, math.hypot(el, ee)
print(f"W over [{t0}, {t1}] s (mean mass flux, +- standard error of 6 block fluxes):")
print(f"  LIGGGHTS 3.8  {wl:.4f} +- {el:.4f} kg/s")
print(f"  ellipdem      {we:.4f} +- {ee:.4f} kg/s")
print(f"  ellipdem - LIGGGHTS = {diff:+.4f} +- {err:.4f} kg/s ({100 * diff / wl:+.1f}% +- {100 * err / wl:.1f}%, {diff / err:+.2f} standard errors)")
PY
