# shellcheck shell=bash
# Shared by tools/gpu_check.sh and tools/gpu_run.sh (gpu_pack.sh packs it beside gpu_run.sh):
# whether an NVIDIA GPU is there, the peak GPU memory of a command, and one bench-network row.
# Sourced; uses $BIN (the morefusion binary).

HAVE_NVIDIA=0
if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then HAVE_NVIDIA=1; fi

# Peak GPU memory (MiB) while "$@" runs, sampled by nvidia-smi; "-" without NVIDIA. The
# command's output goes to $log; a failure is marked in it.
gpu_peak() {
    local log="$1"; shift
    if [ "$HAVE_NVIDIA" = 1 ]; then
        nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 >"$log.mem" &
        local pid=$!
        "$@" >"$log" 2>&1 || echo "FAILED" >>"$log"
        kill "$pid" 2>/dev/null || true
        wait "$pid" 2>/dev/null || true
        sort -n "$log.mem" | tail -n 1
    else
        "$@" >"$log" 2>&1 || echo "FAILED" >>"$log"
        echo "-"
    fi
}

# bench_network LOG PRESET BACKEND ITERS BATCH: `bench-network` of one preset on one backend;
# sets BENCH_ROW (the table row) and BENCH_TIMES ("forward F, forward + backward FB"); returns
# 1 when it failed.
bench_network() {
    local log="$1" preset="$2" b="$3" iters="$4" batch="$5" mem fwd fb rss
    mem=$(gpu_peak "$log" "$BIN" bench-network --preset "$preset" --device "$b" --iters "$iters" --batch "$batch")
    fwd=$(grep -oP 'forward: +median \K[0-9.]+ s' "$log" || echo "FAILED")
    fb=$(grep -oP 'forward \+ backward: median \K[0-9.]+ s' "$log" || echo "FAILED")
    rss=$(grep -oP 'with the Adam step .*peak RSS \K[0-9]+ MiB' "$log" || echo "-")
    BENCH_TIMES="forward $fwd, forward + backward $fb"
    BENCH_ROW="| bench-network $preset (batch $batch) | $b | $BENCH_TIMES | host RSS $rss, GPU $mem MiB |"
    [ "$fb" != FAILED ]
}
