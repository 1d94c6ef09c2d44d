#!/usr/bin/env bash
# Side-by-side peer benchmark: the same settled sphere bed discharged by ellipdem
# (1 and 2 threads) and LIGGGHTS 3.8 (1 and 2 MPI ranks), 10 000 steps each, one
# after the other on the same cores. Prints particle-steps/s and their ratios.
#
#   benches/peer/run_peer.sh [BED_DUMP] [OUT_DIR=/tmp/peer]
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

(cd "$root" && cargo build --release -q)
ellipdem=$root/target/release/ellipdem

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

{
    run_ellipdem 1
    run_ellipdem 2
    "$here/run_liggghts.sh" "$bed" 1 "$out/liggghts"
    "$here/run_liggghts.sh" "$bed" 2 "$out/liggghts"
} | tee "$out/peer.txt"

python3 - "$out/peer.txt" <<'PY'
import sys
rate = {}
for line in open(sys.argv[1]):
    f = dict(kv.split("=") for kv in line.split()[1:])
    key = (line.split()[0], int(f.get("threads", f.get("ranks"))))
    rate[key] = float(f["particle_steps_per_second"])
e1, e2 = rate[("ellipdem", 1)], rate[("ellipdem", 2)]
l1, l2 = rate[("liggghts", 1)], rate[("liggghts", 2)]
print()
print("| code | 1 core | 2 cores | 2 over 1 |")
print("|---|---|---|---|")
print(f"| ellipdem (threads) | {e1:.3e} | {e2:.3e} | {e2 / e1:.2f} |")
print(f"| LIGGGHTS 3.8 (MPI ranks) | {l1:.3e} | {l2:.3e} | {l2 / l1:.2f} |")
print(f"| ellipdem / LIGGGHTS | {e1 / l1:.2f} | {e2 / l2:.2f} | |")
PY
