#!/usr/bin/env bash
# GPU checks for a machine with a real GPU but no Rust toolchain and no network.
#
#   benches/device.sh prepare        # here, with the toolchain: fills .device/
#   benches/device.sh run [OUT_DIR]  # there, in the repository root, with .device/ carried
#
# `prepare` builds the release binary and the GPU test executables
# (`cargo test --release --no-run`), strips their debug info (the carried tree is
# limited in size), records the paths the tests were compiled against (the crate root
# and the `ellipdem` binary, baked in by `env!`), and downloads the Vulkan loader
# package in case the GPU machine lacks it.
#
# `run` installs the loader if `libvulkan.so.1` is missing, recreates the compiled-in
# paths as links, then runs, each under its own time limit so that the whole script
# stays inside 10 minutes on a workstation GPU:
#   1. `ellipdem adapters`;
#   2. the CPU-vs-GPU cross-check tests (kernels, trajectories, the skin's bitwise test,
#      stiff case, checkpoints, errors, hopper discharge rate against the CPU engine,
#      and free rotation with the adapter's own sin/cos, 1e5 steps);
#   3. the bench ladder on the GPU up to the largest N that fits (1e6 by default,
#      MAX_N overrides) with the traffic model's bound at BANDWIDTH bytes/s (3.35e12,
#      an H100, by default), the quick CPU ladder on the same machine for ratios, and the
#      sphere-specialisation ratio;
#   4. the accuracy sweep with its f32 GPU row;
# and prints a short table. Everything lands in OUT_DIR (default: $OUT, else
# ./device-out): device.md (the summary, to paste into benches/RESULTS.md), logs, and
# the bench JSON/CSV.
set -uo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
pack=.device

prepare() {
    set -e
    local target=${CARGO_TARGET_DIR:-$here/target}
    rm -rf "$pack"
    mkdir -p "$pack/bin" "$pack/gl"
    cargo build --release
    cargo test --release --no-run --message-format=json >"$pack/build.json"
    # The test executables of the GPU cross-checks, by target name.
    python3 - "$pack" <<'EOF'
import json, shutil, sys
pack = sys.argv[1]
wanted = {"gpu_kernels", "gpu_trajectories", "gpu_stiff", "gpu_checkpoint", "gpu_errors",
          "gpu_hopper", "gpu_stability", "gpu_bench", "gpu_cli", "gpu_skin", "gpu_rotation"}
found = set()
for line in open(f"{pack}/build.json"):
    msg = json.loads(line)
    if msg.get("reason") != "compiler-artifact" or not msg.get("executable"):
        continue
    name = msg["target"]["name"]
    if name in wanted and "test" in msg["target"]["kind"]:
        shutil.copy(msg["executable"], f"{pack}/bin/{name}")
        found.add(name)
missing = wanted - found
if missing:
    sys.exit(f"test executables not built: {sorted(missing)}")
EOF
    rm "$pack/build.json"
    cp "$target/release/ellipdem" "$pack/bin/ellipdem"
        # Symbols and debug info out, then gzip: the ten executables are 80 MB with line
    # tables, 27 MB packed, inside the 64 MiB a device call carries.
    strip --strip-all "$pack"/bin/*
    tar czf "$pack/bin.tgz" -C "$pack" bin
    rm -rf "$pack/bin"
    {
        echo "BUILD_ROOT=$here"
        echo "BUILD_BIN=$target/release/ellipdem"
        echo "BUILT_AT='$(date -u +%FT%TZ) $(git rev-parse --short HEAD)$(git diff --quiet || echo +dirty)'"
    } >"$pack/paths.env"
    (cd "$pack/gl" && apt-get download libvulkan1 >/dev/null) ||
        echo "note: no libvulkan1 package downloaded (no network?); the GPU machine must have the loader"
    du -sh "$pack"
    echo "carry .device (and nothing else is needed); run: bash benches/device.sh run"
}

# One step: name, time limit (s), command. Logs to $out/<name>.log, records the row.
step() {
    local name=$1 limit=$2
    shift 2
    local t0=$SECONDS rc left=$((deadline - SECONDS))
    if [ "$left" -lt 10 ]; then
        printf '| %s | skipped (10-minute budget spent) | 0 s |\n' "$name" >>"$out/steps.md"
        echo "$name: skipped (budget)"
        return 0
    fi
    [ "$limit" -gt "$left" ] && limit=$left
    timeout "$limit" "$@" >"$out/$name.log" 2>&1
    rc=$?
    local status=pass
    [ $rc -eq 124 ] && status="timeout (${limit}s)"
    [ $rc -ne 0 ] && [ $rc -ne 124 ] && status="FAIL rc=$rc"
    printf '| %s | %s | %d s |\n' "$name" "$status" $((SECONDS - t0)) >>"$out/steps.md"
    echo "$name: $status ($((SECONDS - t0)) s)"
    return 0
}

run() {
    out=${1:-${OUT:-$here/device-out}}
    mkdir -p "$out"
    : >"$out/steps.md"
    [ -f "$pack/paths.env" ] || { echo "no $pack/paths.env: run 'benches/device.sh prepare' first"; exit 2; }
    # shellcheck disable=SC1091
    . "$pack/paths.env"
    if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1'; then
        for f in "$pack"/gl/*.deb; do [ -f "$f" ] && dpkg -x "$f" /; done
        ldconfig
    fi
    # NVIDIA containers sometimes keep the ICD outside the loader's search path.
    if ! ls /usr/share/vulkan/icd.d/*nvidia* /etc/vulkan/icd.d/*nvidia* >/dev/null 2>&1 &&
        [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
        export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
    fi
    export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
    export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
        local bindir=$here/$pack/bin
    if [ ! -d "$bindir" ]; then
        bindir=${TMPDIR:-/tmp}/ellipdem-device/bin
        rm -rf "$bindir" && mkdir -p "$(dirname "$bindir")"
        tar xzf "$pack/bin.tgz" -C "$(dirname "$bindir")"
    fi
    # The tests find configs/ and the binary at the paths they were compiled with.
    if [ "$BUILD_ROOT" != "$here" ] && [ ! -e "$BUILD_ROOT" ]; then
        mkdir -p "$(dirname "$BUILD_ROOT")" && ln -s "$here" "$BUILD_ROOT"
    fi
    if [ ! -e "$BUILD_BIN" ]; then
                mkdir -p "$(dirname "$BUILD_BIN")" && ln -s "$bindir/ellipdem" "$BUILD_BIN"
    fi
        local bin=$bindir/ellipdem max_n=${MAX_N:-1000000}
        local t_start=$SECONDS
    # The whole run stays inside 10 minutes (9.5 here, leaving time for the summary).
    deadline=$((SECONDS + ${BUDGET_S:-570}))
    step adapters 30 "$bin" adapters
    for t in gpu_kernels gpu_trajectories gpu_skin gpu_stiff gpu_checkpoint gpu_errors \
        gpu_stability gpu_bench gpu_cli gpu_hopper gpu_rotation; do
                step "$t" 150 "$bindir/$t" --nocapture
    done
        step bench_gpu 300 "$bin" bench --backend gpu --max-particles "$max_n" \
            --bandwidth "${BANDWIDTH:-3.35e12}" --json "$out/bench_gpu.json"
    step bench_cpu_quick 120 "$bin" bench --backend cpu --quick --json "$out/bench_cpu.json"
        step specialisation 150 "$bin" bench --specialisation --json "$out/specialisation.json"
    step accuracy 90 "$bin" accuracy --quick --gpu on --out "$out/accuracy"
    {
        echo "# device.sh on $(head -1 "$out/adapters.log" | sed 's/^\* //')"
        echo
        echo "Built $BUILT_AT; run $(date -u +%FT%TZ) on $(nproc) CPU cores, $((SECONDS - t_start)) s in all."
        echo
        echo "| step | result | wall |"
        echo "|---|---|---|"
        cat "$out/steps.md"
        echo
        echo "## Cross-check measurements (the tests' own prints)"
        echo
        echo '```'
                for t in "$out"/gpu_*.log; do
                        grep -vE '^(running|test result|GPU tests on|$)' "$t" | grep -vE ' \.\.\. ok$' | head -20
        done
        echo '```'
        for b in bench_gpu bench_cpu_quick specialisation; do
            echo
            echo "## $b"
            echo
            echo '```'
                        # The table and stage split as the bench prints them at the end.
            if grep -q '^backend ' "$out/$b.log"; then
                sed -n '/^backend /,$p' "$out/$b.log" | head -120
            else
                head -40 "$out/$b.log"
            fi
            echo '```'
        done
        echo
        echo "## accuracy (--quick)"
        echo
        echo '```'
        cat "$out/accuracy.log"
        echo '```'
    } >"$out/device.md"
    echo
    cat "$out/device.md"
}

case ${1:-} in
prepare) prepare ;;
run) shift; run "$@" ;;
*) sed -n 2,4p "$0"; exit 2 ;;
esac
