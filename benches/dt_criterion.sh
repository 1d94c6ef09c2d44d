#!/usr/bin/env bash
# The time-step criterion study (docs/VALIDATION.md §4): for spheroids of AR 1.5, 3
# and 0.3, the hopper of configs/accuracy/dt_arX.json discharged at dt from each of
# the three Rayleigh radii (smallest curvature radius, smallest semi-axis,
# volume-equivalent radius), plus the force, trajectory and elastic-collision
# energy errors of each setting; then more fills per AR and radius at 0.2 t_R
# (seeds 2 and 3, and 4 and 5 at AR 0.3), for the packing fraction's fill-to-fill
# scatter. About 90 minutes on 2 cores, most of it AR 0.3 at the curvature criterion. Resumable:
# rerun it and finished runs and fills are read back, an interrupted run is resumed
# from its checkpoint.
#
#   benches/dt_criterion.sh [OUT]      (OUT defaults to sweeps/dt_criterion)
# Each AR writes OUT/arX/accuracy.csv, copied to docs/data/dt_criterion_arX.csv; the
# fills go to OUT/fills and docs/data/dt_criterion_fills.csv. The table:
#   python3 docs/dt_table.py docs/data/dt_criterion_ar*.csv
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-sweeps/dt_criterion}
exe=${ELLIPDEM:-target/release/ellipdem}
[ -n "${ELLIPDEM:-}" ] || cargo build --release -q
mkdir -p docs/data
status=0
# AR 1.5 (the default scene's shape) at 0.2 and 0.3 t_R; AR 3 and 0.3 at 0.2 t_R only
# (--quick), where the curvature criterion costs 4-7x the others.
for ar in 1.5 3 0.3; do
  quick=(); [ "$ar" = 1.5 ] || quick=(--quick)
  if "$exe" accuracy "configs/accuracy/dt_ar$ar.json" --discharge --knob dt_radius \
    "${quick[@]}" --gpu off --out "$out/ar$ar"; then
    cp "$out/ar$ar/accuracy.csv" "docs/data/dt_criterion_ar$ar.csv"
  else
    status=1
  fi
done
fills=docs/data/dt_criterion_fills.csv
echo "aspect_ratio,dt_radius,seed,dt,packing_fraction,fill_steps" > "$fills.tmp"
for ar in 1.5 3 0.3; do
  for radius in curvature semi_axis equivalent; do
    # AR 0.3, where the packing differed, gets two more fills per radius.
    seeds=(2 3); [ "$ar" = 0.3 ] && seeds=(2 3 4 5)
    for seed in "${seeds[@]}"; do
      dir="$out/fills/ar${ar}_${radius}_seed$seed"
      if [ ! -f "$dir/fill.json" ]; then
        "$exe" fill "configs/accuracy/dt_ar$ar.json" --set "time.dt_radius=$radius" \
          --set "fill.seed=$seed" --out "$dir" --quiet > /dev/null || { status=1; continue; }
      fi
      python3 - "$dir/fill.json" "$ar" "$radius" "$seed" >> "$fills.tmp" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))
print(",".join([sys.argv[2], sys.argv[3], sys.argv[4], str(f["dt"]), str(f["bed"]["packing_fraction"]), str(f["fill_steps"])]))
PY
    done
  done
done
mv "$fills.tmp" "$fills"
exit $status
