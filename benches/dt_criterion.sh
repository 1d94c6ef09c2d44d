#!/usr/bin/env bash
# The time-step criterion study (docs/VALIDATION.md §4): for spheroids of AR 1.5, 3
# and 0.3, the hopper of configs/accuracy/dt_arX.json discharged at dt from each of
# the three Rayleigh radii (smallest curvature radius, smallest semi-axis,
# volume-equivalent radius), plus the force, trajectory and elastic-collision
# energy errors of each setting. About an hour on 2 cores, most of it AR 0.3 at the
# curvature criterion. Resumable: rerun it and finished runs are read
# back, an interrupted one is resumed from its checkpoint.
#
#   benches/dt_criterion.sh [OUT]      (OUT defaults to sweeps/dt_criterion)
# Each AR writes OUT/arX/accuracy.csv; the script copies them to docs/data/.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-sweeps/dt_criterion}
exe=${ELLIPDEM:-target/release/ellipdem}
[ -n "${ELLIPDEM:-}" ] || cargo build --release -q
mkdir -p docs/data
status=0
# AR 1.5 (the default scene's shape) at 0.2 and 0.3 t_R; AR 3 and 0.3 at 0.2 t_R only
# (--quick), where today's criterion costs 4-7x the others.
for ar in 1.5 3 0.3; do
  quick=(); [ "$ar" = 1.5 ] || quick=(--quick)
  if "$exe" accuracy "configs/accuracy/dt_ar$ar.json" --discharge --knob dt_radius \
    "${quick[@]}" --gpu off --out "$out/ar$ar"; then
    cp "$out/ar$ar/accuracy.csv" "docs/data/dt_criterion_ar$ar.csv"
  else
    status=1
  fi
done
exit $status
