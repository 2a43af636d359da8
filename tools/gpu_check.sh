#!/usr/bin/env bash
# The GPU check, for a machine with a GPU (target: under 10 minutes on one H100-class GPU with
# 16 cores, the crates already fetched). One script:
#   1. builds with the `wgpu` and `cuda` features;
#   2. runs the GPU equivalence tests (model/tests/gpu.rs: custom ops with gradients, tiny
#      networks forward / backward / Adam step against flex; ICC on wgpu against flex), with CUDA
#      required when an NVIDIA driver is present;
#   3. bench-network of the paper and small networks on each GPU backend (forward, forward +
#      backward, host peak RSS; GPU memory peak from nvidia-smi where there is one);
#   4. 50 training iterations of the paper config (configs/cluttered_ycb.toml) on the GPU, on a
#      small dataset of the embedded procedural objects generated here;
#   5. ICC, 30 iterations x 10 objects (the criterion bench of infer/benches/icc.rs);
# and writes one table, $OUT/table.md (default gpu-check/), with the logs beside it.
#
#   tools/gpu_check.sh                      # every GPU backend of the machine
#   BACKENDS="wgpu" tools/gpu_check.sh      # one backend
#   QUICK=1 FEATURES=wgpu BACKENDS=wgpu tools/gpu_check.sh  # tiny sizes, e.g. on Mesa's lavapipe
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-gpu-check}
QUICK=${QUICK:-0}
FEATURES=${FEATURES:-wgpu,cuda} # FEATURES=wgpu where the CUDA backend cannot be built
mkdir -p "$OUT"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
BIN=target/release/morefusion
# HAVE_NVIDIA, gpu_peak, bench_network
source tools/gpu_lib.sh # (the working directory is the repository root)
if [ -z "${BACKENDS:-}" ]; then
    BACKENDS="wgpu"
    if [ "$HAVE_NVIDIA" = 1 ]; then BACKENDS="cuda wgpu"; fi
fi
if [ "$QUICK" = 1 ]; then
    PRESETS="tiny"; ITERS=1; TRAIN_ITERS=2; TRAIN_CONFIG=configs/test_tiny.toml; SCENES=6
else
    PRESETS="paper small"; ITERS=3; TRAIN_ITERS=50; TRAIN_CONFIG=configs/cluttered_ycb.toml; SCENES=12
fi
t0=$(date +%s)
failures=0
stamp() { echo "[$(( $(date +%s) - t0 )) s] $*"; }

stamp "1. build (features $FEATURES)"
# One feature set for everything (the binary, the tests, the bench): building the binary alone
# would resolve other features and compile Burn a second time.
cargo test --workspace --release --features "$FEATURES" --no-run 2>&1 | tail -n 1

stamp "2. equivalence tests"
export CI=true # a backend that cannot start is a failure here, not a skip
if [ "$HAVE_NVIDIA" = 1 ]; then export MOREFUSION_REQUIRE_CUDA=1; fi
equivalence=passed
cargo test --workspace --release --features "$FEATURES" -- --nocapture on_the_gpu icc_on_wgpu \
    two_wgpu_devices cuda >"$OUT/equivalence.log" 2>&1 || equivalence=FAILED
stamp "   $equivalence ($OUT/equivalence.log)"

stamp "3. bench-network"
rows=()
for b in $BACKENDS; do
    for preset in $PRESETS; do
        bench_network "$OUT/bench-$preset-$b.txt" "$preset" "$b" "$ITERS" 16 || failures=$((failures + 1))
        rows+=("$BENCH_ROW")
        stamp "   $preset on $b: $BENCH_TIMES"
    done
done

stamp "4. training iterations"
DATA="$OUT/cy-procedural"
if [ ! -f "$DATA/dataset.json" ]; then
    "$BIN" generate --out "$DATA" --scenes "$SCENES" --frames 2 --seed 1 >"$OUT/generate.log" 2>&1
fi
CONFIG="$OUT/train.toml"
sed -e 's/^val_instances = .*/val_instances = 32/' "$TRAIN_CONFIG" >"$CONFIG"
for b in $BACKENDS; do
    run="$OUT/train-$b"
    rm -rf "$run"
    log="$OUT/train-$b.log"
    start=$(date +%s.%N)
    mem=$(gpu_peak "$log" "$BIN" train --config "$CONFIG" --dataset "$DATA" --models procedural \
        --iterations "$TRAIN_ITERS" --device "$b" --out "$run")
    secs=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
    rate=$(grep -h '"kind":"train"' "$run/metrics.jsonl" 2>/dev/null | tail -n 1 |
        grep -oP '"samples_per_s":\K[0-9.]+' || true)
    if [ -z "$rate" ] || grep -q FAILED "$log"; then rate="FAILED ($log)"; failures=$((failures + 1)); fi
    rows+=("| train $(basename "$TRAIN_CONFIG") $TRAIN_ITERS iterations | $b | $secs s in all, $rate samples/s at the end | GPU $mem MiB |")
    stamp "   train on $b: ${secs} s, $rate samples/s"
done

stamp "5. ICC 30 iterations x 10 objects"
for b in $BACKENDS; do
    log="$OUT/icc-$b.txt"
    if [ "$QUICK" = 1 ]; then filter="1_iterations"; else filter=""; fi
    MOREFUSION_DEVICE="$b" cargo bench --workspace --features "$FEATURES" --bench icc -- \
        --noplot $filter >"$log" 2>&1 || { echo "FAILED" >>"$log"; failures=$((failures + 1)); }
    for n in 1 30; do
        t=$(grep -A1 "${n}_iterations" "$log" | grep -oP 'time: +\[[^ ]+ [^ ]+ \K[0-9.]+ [a-zµ]+' | head -n 1 || true)
        [ -n "$t" ] && rows+=("| ICC $n iterations x 10 objects | $b | $t (criterion median) | |")
    done
done

{
    echo "# GPU check ($(date -u +%Y-%m-%d), $(uname -n))"
    echo
    if [ "$HAVE_NVIDIA" = 1 ]; then nvidia-smi -L; echo; fi
    echo "Equivalence tests: **$equivalence** (equivalence.log); $failures other step(s) failed. Total $(( $(date +%s) - t0 )) s."
    echo
    echo "| what | backend | time | memory |"
    echo "|---|---|---|---|"
    printf '%s\n' "${rows[@]}"
} >"$OUT/table.md"
stamp "wrote $OUT/table.md"
cat "$OUT/table.md"
[ "$equivalence" = passed ] && [ "$failures" = 0 ]
