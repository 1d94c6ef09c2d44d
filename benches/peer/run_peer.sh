#!/usr/bin/env bash
# Side-by-side peer benchmark: the same settled sphere bed discharged by ellipdem
# (1 and 2 threads) and LIGGGHTS 3.8 (1 and 2 MPI ranks), 10 000 steps each, one
# after the other on the same cores. Prints particle-steps/s and their ratios.
#
#   benches/peer/run_peer.sh [BED_DUMP] [OUT_DIR=/tmp/peer]
#
# ROUNDS (environment, default 3) repeats the four runs, each round in the order
# ellipdem 1 thread, LIGGGHTS 1 rank, ellipdem 2 threads, LIGGGHTS 2 ranks, so that
# each ratio compares runs minutes apart: a shared machine's speed drifts by tens of
# percent over the quarter hour a round takes (LIGGGHTS' own 2-rank figure moved
# 1.6x between two rounds here). The table gives the median over rounds of each
# figure and of each round's own ratio.
#
# ELLIPDEM (environment) times that binary instead of building this checkout's, to
# put an older build beside LIGGGHTS in the same way.
#
# Without BED_DUMP it uses benches/peer/bed.dump, running fill.in first if that file
# is missing. Needs `apt-get install -y liggghts` (and python3 for the plate STL).
# Particle-steps use the mean of the particle count at the start and at the end
# (both codes delete particles 0.01 m below the plate), as run_liggghts.sh does.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
bed=${1:-$here/bed.dump}
out=${2:-/tmp/peer}
mkdir -p "$out"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

if [ ! -r "$bed" ]; then
    echo "no bed at $bed: running the LIGGGHTS fill (a few minutes)" >&2
    (cd "$out" && mpirun -np 2 liggghts -in "$here/fill.in" -var bed "$bed" -log "$out/fill.log" >/dev/null)
fi

[ -n "${ELLIPDEM:-}" ] || (cd "$root" && cargo build --release -q)
ellipdem=${ELLIPDEM:-$root/target/release/ellipdem}

run_ellipdem() {
    local threads=$1 dir=$out/ellipdem_t$1
    rm -rf "$dir"
    "$ellipdem" --threads "$threads" run "$here/peer_scene.json" --bed "$bed" --backend cpu \
        --out "$dir" --quiet > "$dir.stdout" 2>&1 || { cat "$dir.stdout" >&2; exit 1; }
    python3 - "$dir" "$threads" <<'PY'
import csv, json, sys
d, threads = sys.argv[1], int(sys.argv[2])
s = json.load(open(f"{d}/summary.json"))
rows = list(csv.DictReader(open(f"{d}/discharge.csv")))
n0 = s["particles"]
n1 = n0 - int(rows[-1]["discharged_count"])
steps = round(float(rows[-1]["time"]) / s["dt"])
t = s["discharge_wall_time_seconds"]
p = (n0 + n1) / 2
print(f"ellipdem threads={threads} steps={steps} particles={p:.0f} loop_seconds={t:.3f} "
      f"particle_steps_per_second={p * steps / t:.4g} p_start={n0} p_end={n1}")
PY
}

rounds=${ROUNDS:-3}
for round in $(seq "$rounds"); do
    run_ellipdem 1
    "$here/run_liggghts.sh" "$bed" 1 "$out/liggghts"
    run_ellipdem 2
    "$here/run_liggghts.sh" "$bed" 2 "$out/liggghts"
done | tee "$out/peer.txt"

python3 - "$out/peer.txt" <<'PY'
import statistics, sys
rates = {}
for line in open(sys.argv[1]):
    f = dict(kv.split("=") for kv in line.split()[1:])
    key = (line.split()[0], int(f.get("threads", f.get("ranks"))))
    rates.setdefault(key, []).append(float(f["particle_steps_per_second"]))
med = {k: statistics.median(v) for k, v in rates.items()}
# Each round's own ratios (runs i of each list belong to round i).
ratio = {c: statistics.median(e / l for e, l in zip(rates[("ellipdem", c)], rates[("liggghts", c)]))
         for c in (1, 2)}
scaling = {code: statistics.median(b / a for a, b in zip(rates[(code, 1)], rates[(code, 2)]))
           for code in ("ellipdem", "liggghts")}
n = len(rates[("ellipdem", 1)])
print()
print(f"{n} rounds; medians over rounds, ratios taken within each round")
print()
print("| code | 1 core | 2 cores | 2 over 1 |")
print("|---|---|---|---|")
print(f"| ellipdem (threads) | {med[('ellipdem', 1)]:.3e} | {med[('ellipdem', 2)]:.3e} | {scaling['ellipdem']:.2f} |")
print(f"| LIGGGHTS 3.8 (MPI ranks) | {med[('liggghts', 1)]:.3e} | {med[('liggghts', 2)]:.3e} | {scaling['liggghts']:.2f} |")
print(f"| ellipdem / LIGGGHTS | {ratio[1]:.2f} | {ratio[2]:.2f} | |")
print()
print("each round's ratios, 1 core:", " ".join(f"{e / l:.2f}" for e, l in zip(rates[("ellipdem", 1)], rates[("liggghts", 1)])),
      "| 2 cores:", " ".join(f"{e / l:.2f}" for e, l in zip(rates[("ellipdem", 2)], rates[("liggghts", 2)])))
PY
