#!/usr/bin/env bash
# The GPU check, run on the GPU machine from the folder tools/gpu_pack.sh wrote (no Rust, no
# network; under 8 minutes on one H100-class GPU with 16 cores). Steps:
#   1. wgpu against flex on the same trained weights: `eval` of the released model on its
#      regression set (or of the packed tiny network) and `predict --refine icc+icp` of one
#      frame on each device, the network's poses compared by tools/compare_poses.py (0.5 mm,
#      0.3 degrees; the refined ones reported);
#   2. bench-network of the paper and small networks on wgpu and on flex (forward, forward +
#      backward, host peak RSS; GPU memory peak from nvidia-smi where there is one), and the
#      PyTorch twin on the same GPU (`--device cuda`, where PyTorch with CUDA is installed);
#   3. 50 training iterations of the paper config on wgpu;
#   4. ICC, 30 iterations x 10 objects (`bench-icc`) on wgpu and flex;
#   5. the released model's AUC on the regression set (wgpu) beside the model card's;
# and writes one table, $OUT/table.md (default out/ beside this script), logs beside it.
#
#   ./gpu_run.sh               # on the GPU machine
#   QUICK=1 ./gpu_run.sh       # tiny sizes, e.g. on Mesa's lavapipe
#   PACKED_LOADER=1 ...        # the packed Vulkan loader even where the machine has one
#
# Without a Vulkan loader on the machine, the packed libvulkan1 is unpacked (`dpkg -x`) and put
# on LD_LIBRARY_PATH; without a Vulkan driver manifest in the default places, NVIDIA's container
# one (/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json) is added (VK_ADD_DRIVER_FILES).
set -euo pipefail
cd "$(dirname "$0")"
HERE=$PWD
OUT=${OUT:-$HERE/out}
QUICK=${QUICK:-0}
mkdir -p "$OUT" "$HERE/bin"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
t0=$(date +%s)
failures=0
rows=()
stamp() { echo "[$(($(date +%s) - t0)) s] $*"; }
fail() { failures=$((failures + 1)); stamp "FAILED: $*"; }

gunzip -c morefusion.gz >bin/morefusion
chmod +x bin/morefusion
BIN=$HERE/bin/morefusion

loader="the machine's"
if [ "${PACKED_LOADER:-0}" = 1 ] || ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
    rm -rf vulkan
    for d in debs/*.deb; do dpkg -x "$d" vulkan; done
    export LD_LIBRARY_PATH="$HERE/vulkan/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    loader="packed ($(ls debs))"
fi
NVIDIA_ICD=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [ -f "$NVIDIA_ICD" ] && ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
    export VK_ADD_DRIVER_FILES="$NVIDIA_ICD"
fi
# HAVE_NVIDIA, gpu_peak, bench_network
source "$HERE/gpu_lib.sh"
stamp "Vulkan loader: $loader; extra driver manifest: ${VK_ADD_DRIVER_FILES:-none}; NVIDIA: $HAVE_NVIDIA"

if [ "$QUICK" = 1 ]; then
    PRESETS="tiny"; ITERS=1; BATCH=2; TRAIN_ITERS=2; TRAIN_CONFIG=configs/test_tiny.toml
    ICC_ITERS=1; ICC_REPEATS=1; TWIN="small"; EVERY=45
else
    PRESETS="paper small"; ITERS=3; BATCH=16; TRAIN_ITERS=50; TRAIN_CONFIG=configs/cluttered_ycb.toml
    ICC_ITERS=30; ICC_REPEATS=5; TWIN="paper small"; EVERY=3
fi

stamp "1. wgpu against flex on trained weights"
if [ -f data/regression.tar.gz ] && [ ! -d data/regression ]; then tar xzf data/regression.tar.gz -C data; fi
if [ -f data/regression/ycb21.mfpose ]; then
    MODEL=data/regression/ycb21.mfpose; DATA=data/regression/cy; MODELS=data/regression/models
    what="released model, regression set every $EVERY"
else
    MODEL=data/tiny.mfpose; DATA=data/cy-procedural; MODELS=procedural
    what="tiny packed network, cy-procedural every $EVERY"
fi
FRAME=$(basename "$(ls -d "$DATA"/0* | head -n 1)")/000000
equivalence=passed
for dev in wgpu cpu; do
    "$BIN" eval --checkpoint "$MODEL" --dataset "$DATA" --models "$MODELS" --split all \
        --every "$EVERY" --device "$dev" --out "$OUT/eval-$dev" >"$OUT/eval-$dev.log" 2>&1 ||
        { equivalence=FAILED; fail "eval on $dev ($OUT/eval-$dev.log)"; }
    "$BIN" predict --model "$MODEL" --dataset "$DATA" --frame "$FRAME" --models "$MODELS" \
        --refine icc+icp --device "$dev" --out "$OUT/predict-$dev" >"$OUT/predict-$dev.log" 2>&1 ||
        { equivalence=FAILED; fail "predict on $dev ($OUT/predict-$dev.log)"; }
done
# The network's poses must agree (eval's, predict's before refinement); the refined ones are
# reported: ICC's early stop and ICP's correspondences can branch on the last bits.
for check in "eval-wgpu/results.json eval-cpu/results.json strict" \
    "predict-wgpu/poses.json predict-cpu/poses.json strict --initial" \
    "predict-wgpu/poses.json predict-cpu/poses.json reported"; do
    set -- $check
    if gap=$(python3 tools/compare_poses.py "$OUT/$1" "$OUT/$2" ${4:-} 2>&1); then :;
    elif [ "$3" = strict ]; then equivalence=FAILED; fi
    name="$(dirname "$1" | sed 's/-wgpu//')${4:+ (network)}"
    [ "$3" = reported ] && name="$name (after icc+icp, reported)"
    rows+=("| $name wgpu vs flex ($what) | wgpu, cpu | $gap | |")
    stamp "   $name: $gap"
done

stamp "2. bench-network"
for b in wgpu cpu; do
    for preset in $PRESETS; do
        log="$OUT/bench-$preset-$b.txt"
        bench_network "$log" "$preset" "$b" "$ITERS" "$BATCH" || fail "bench-network $preset on $b ($log)"
        rows+=("$BENCH_ROW")
        stamp "   $preset on $b: $BENCH_TIMES"
    done
done
twin_device=cpu
if [ "$HAVE_NVIDIA" = 1 ]; then twin_device=cuda; fi
if python3 -c "import torch, sys; sys.exit(0 if '$twin_device' == 'cpu' or torch.cuda.is_available() else 1)" 2>/dev/null; then
    for preset in $TWIN; do
        log="$OUT/twin-$preset-$twin_device.txt"
        python3 tools/pytorch_twin.py --preset "$preset" --batch "$BATCH" --iters "$ITERS" \
            --device "$twin_device" --threads "$(nproc)" >"$log" 2>&1 || echo FAILED >>"$log"
        fwd=$(grep -oP 'forward: median \K[0-9.]+ s' "$log" || echo "FAILED")
        fb=$(grep -oP 'forward \+ backward: median \K[0-9.]+ s' "$log" || echo "FAILED")
        gmem=$(grep -oP 'forward \+ backward.*GPU peak \K[0-9]+ MiB' "$log" || echo "-")
        rows+=("| PyTorch twin $preset (batch $BATCH) | torch $twin_device | forward $fwd, forward + backward $fb | GPU $gmem (allocator peak) |")
        stamp "   twin $preset on $twin_device: forward $fwd, forward + backward $fb"
    done
else
    rows+=("| PyTorch twin | - | not run: no PyTorch (with CUDA) here | |")
    stamp "   PyTorch twin: not run (no PyTorch with $twin_device)"
fi

stamp "3. training iterations"
CONFIG="$OUT/train.toml"
sed -e 's/^val_instances = .*/val_instances = 32/' "$TRAIN_CONFIG" >"$CONFIG"
run="$OUT/train-wgpu"
rm -rf "$run"
start=$(date +%s.%N)
mem=$(gpu_peak "$OUT/train-wgpu.log" "$BIN" train --config "$CONFIG" --dataset data/cy-procedural \
    --models procedural --iterations "$TRAIN_ITERS" --device wgpu --out "$run")
secs=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
rate=$(grep -h '"kind":"train"' "$run/metrics.jsonl" 2>/dev/null | tail -n 1 |
    grep -oP '"samples_per_s":\K[0-9.]+' | xargs -r printf '%.2f' || true)
if [ -z "$rate" ] || grep -q FAILED "$OUT/train-wgpu.log"; then
    rate="FAILED"; fail "train on wgpu ($OUT/train-wgpu.log)"
fi
rows+=("| train $(basename "$TRAIN_CONFIG") $TRAIN_ITERS iterations | wgpu | $secs s in all, $rate samples/s at the end | GPU $mem MiB |")
stamp "   train on wgpu: $secs s, $rate samples/s"

stamp "4. ICC $ICC_ITERS iterations x 10 objects"
for b in wgpu cpu; do
    log="$OUT/icc-$b.txt"
    if "$BIN" bench-icc --iterations "$ICC_ITERS" --repeats "$ICC_REPEATS" --device "$b" >"$log" 2>&1; then
        t=$(grep -oP 'median \K[0-9.]+ s' "$log")
        rows+=("| ICC $ICC_ITERS iterations x 10 objects | $b | median $t over $ICC_REPEATS | |")
        stamp "   ICC on $b: $t"
    else
        fail "bench-icc on $b ($log)"
    fi
done

stamp "5. AUC of the evaluated model (wgpu)"
auc=$(python3 - "$OUT/eval-wgpu/summary.json" data/regression/card_summary.json <<'PY'
import json, os, sys
def mean(path):
    m = json.load(open(path))[0]["mean"]
    return m["auc_add_or_add_s"], m["auc_add_s"]
a, s = mean(sys.argv[1])
card = (f"; the model card's regression row (every 3rd frame): {mean(sys.argv[2])[0]:.1f} / "
        f"{mean(sys.argv[2])[1]:.1f}") if os.path.exists(sys.argv[2]) else ""
print(f"class mean ADD(-S) {a:.1f} / ADD-S {s:.1f}{card}")
PY
) || { auc="FAILED"; fail "AUC of eval-wgpu"; }
rows+=("| eval AUC ($what) | wgpu | $auc | |")
stamp "   $auc"

{
    echo "# GPU check ($(date -u +%Y-%m-%d), $(uname -n), from the gpu_pack folder)"
    echo
    if [ "$HAVE_NVIDIA" = 1 ]; then nvidia-smi -L; echo; fi
    echo "CPU: $(nproc) cores. Vulkan loader: $loader. QUICK=$QUICK."
    echo "wgpu against flex: **$equivalence**; $failures step(s) failed. Total $(($(date +%s) - t0)) s."
    echo
    echo "| what | backend | result | memory |"
    echo "|---|---|---|---|"
    printf '%s\n' "${rows[@]}"
} >"$OUT/table.md"
stamp "wrote $OUT/table.md"
cat "$OUT/table.md"
[ "$equivalence" = passed ] && [ "$failures" = 0 ]
