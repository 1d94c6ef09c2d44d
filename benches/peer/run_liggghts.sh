#!/usr/bin/env bash
# Time the LIGGGHTS discharge of a settled bed.
#
#   benches/peer/run_liggghts.sh BED_DUMP [RANKS=1] [LOG_DIR=/tmp/peer_logs]
#
# Runs discharge.in with `mpirun -np RANKS liggghts` (10 000 steps), keeps the
# log as LOG_DIR/discharge_np<RANKS>.log, and prints one line:
#
#   liggghts ranks=N steps=10000 particles=P loop_seconds=T particle_steps_per_second=X
#
# P is the MEAN of the atom count at the start of the run (printed by
# discharge.in as DISCHARGE_START) and at the end (the "Loop time of T on N procs
# for S steps with P_end atoms" line), because particles are deleted as they
# leave through the orifice; X = P * S / T. The line also gives p_start and
# p_end. Environment: LIGGGHTS (default: liggghts on PATH), MPIRUN (default mpirun).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
bed=${1:?usage: run_liggghts.sh BED_DUMP [RANKS] [LOG_DIR]}
ranks=${2:-1}
logdir=${3:-/tmp/peer_logs}
liggghts=${LIGGGHTS:-liggghts}
mpirun=${MPIRUN:-mpirun}

bed=$(cd "$(dirname "$bed")" && pwd)/$(basename "$bed")
[ -r "$bed" ] || { echo "no bed dump: $bed" >&2; exit 1; }
mkdir -p "$logdir"
log=$logdir/discharge_np$ranks.log

# read_dump needs the snapshot's exact timestep: line 2 of the dump
bedstep=$(sed -n 2p "$bed" | tr -d '[:space:]')

# the mesh plate; regenerate if missing
plate=$here/plate_hole.stl
[ -r "$plate" ] || python3 "$here/make_plate_stl.py" "$plate" >/dev/null

# Open MPI refuses to run as root without these
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

(cd "$logdir" && "$mpirun" -np "$ranks" "$liggghts" -in "$here/discharge.in" -log "$log" \
    -var bed "$bed" -var bedstep "$bedstep" -var plate "$plate" -var nsteps 10000 \
    > "$log.stdout" 2>&1) || { echo "liggghts failed, see $log.stdout" >&2; tail -20 "$log.stdout" >&2; exit 1; }

awk -v ranks="$ranks" '
    /^DISCHARGE_START atoms=/ { split($2, a, "="); p0 = a[2] }
    /^Loop time of .* steps with .* atoms/ {
        # Loop time of T on N procs for S steps with P atoms
        t = $4; n = $6; s = $9; p1 = $12
    }
    END {
        if (t == "" || p0 == "") { print "could not parse the log" > "/dev/stderr"; exit 1 }
        if (n != ranks) { print "log says " n " procs, asked for " ranks > "/dev/stderr"; exit 1 }
        p = (p0 + p1) / 2
        printf "liggghts ranks=%d steps=%d particles=%.0f loop_seconds=%.3f particle_steps_per_second=%.4g p_start=%d p_end=%d\n",
            n, s, p, t, p * s / t, p0, p1
    }' "$log"
