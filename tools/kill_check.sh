#!/usr/bin/env bash
# Kill check of the publication of outputs (docs/failure-behaviour.md, issue 53): runs `run`,
# `predict` and `export` over an earlier command's outputs and kills each, N times (default
# 20), with SIGKILL at a random moment of its run; after every kill the output folder must hold
# exactly the earlier outputs or exactly the new ones, checked by hash (files that record
# timings are compared without their timing fields), never a mix or a half-written file.
#
#   tools/kill_check.sh /tmp/kill-check          # N=20 by default; BIN=target/release/morefusion
#
# About 5 minutes on 2 cores. Prints one line per command and exits non-zero at the first
# folder that is neither.
set -euo pipefail
OUT=${1:?usage: tools/kill_check.sh OUT_DIR}
N=${N:-20}
BIN=$(realpath "${BIN:-target/release/morefusion}")
CONFIG=$(realpath configs/test_tiny.toml)
rm -rf "$OUT"
mkdir -p "$OUT"
cd "$OUT"
q() { "$@" > log.txt 2>&1 || { cat log.txt >&2; exit 1; }; }

# Fingerprint of a folder's outputs: sha256 of each file (JSON / JSON lines without the keys
# that hold timings), bookkeeping (.partial-*, locks) left out.
fingerprint() {
    python3 - "$1" <<'PY'
import hashlib, json, os, re, sys
root = sys.argv[1]
timing = re.compile(r"(second|_s$|per_s|fps|time)")
def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not timing.search(k)}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v
def digest(path):
    data = open(path, "rb").read()
    if path.endswith(".json") or path.endswith(".jsonl"):
        try:
            lines = data.decode().splitlines() if path.endswith(".jsonl") else [data.decode()]
            data = "\n".join(json.dumps(strip(json.loads(l)), sort_keys=True) for l in lines if l.strip()).encode()
        except Exception:
            pass  # a half-written file hashes as it is, and matches neither side
    return hashlib.sha256(data).hexdigest()[:16]
rows = []
for d, dirs, files in os.walk(root):
    dirs[:] = [x for x in dirs if not x.startswith(".partial-")]
    for f in files:
        if f.endswith(".lock") or ".tmp" in f:
            continue
        p = os.path.join(d, f)
        rows.append(f"{os.path.relpath(p, root)} {digest(p)}")
print("\n".join(sorted(rows)))
PY
}

q "$BIN" generate --out cy --scenes 6 --frames 6 --seed 3
q "$BIN" train --config "$CONFIG" --dataset cy --out train --iterations 12
CK=train/latest.mfpose

# trial NAME SECONDS -- COMMAND...: the command writes into `target`; earlier = ref-a, new =
# ref-b. Each trial restores ref-a, starts the command, kills it after a random fraction of
# SECONDS and fingerprints what is left.
trial() {
    local name=$1 secs=$2; shift 3
    local a b ok_a=0 ok_b=0
    a=$(fingerprint ref-a); b=$(fingerprint ref-b)
    [ "$a" != "$b" ] || { echo "$name: the two reference outputs are the same" >&2; exit 1; }
    for k in $(seq 1 "$N"); do
        rm -rf target && cp -a ref-a target
        "$@" > /dev/null 2>&1 &
        local pid=$!
        # A random moment of the command's run (bash's RANDOM: no interpreter start-up delay).
        local ms d
        ms=$(awk "BEGIN { printf \"%d\", $secs * 1000 + 1 }")
        d=$(( (RANDOM * 32768 + RANDOM) % ms ))
        sleep "$(printf '%d.%03d' $((d / 1000)) $((d % 1000)))"
        kill -9 "$pid" 2>/dev/null || true
        wait "$pid" 2>/dev/null || true
        local now
        now=$(fingerprint target)
        if [ "$now" = "$a" ]; then ok_a=$((ok_a + 1));
        elif [ "$now" = "$b" ]; then ok_b=$((ok_b + 1));
        else
            echo "$name kill $k: the folder is neither the earlier outputs nor the new ones" >&2
            diff <(echo "$a") <(echo "$now") >&2 || true
            exit 1
        fi
    done
    echo "$name: $N kills, $ok_a left the earlier outputs, $ok_b the new ones, 0 a mix"
}

timed() { local t0; t0=$(date +%s.%N); q "$@"; python3 -c "print($(date +%s.%N) - $t0)"; }

# predict: the earlier outputs without refinement, the new ones with ICP.
PRED=(predict --model "$CK" --dataset cy --frame 0/0 --out)
q "$BIN" "${PRED[@]}" ref-a --refine none
secs=$(timed "$BIN" "${PRED[@]}" ref-b --refine icp)
trial predict "$secs" -- "$BIN" "${PRED[@]}" target --refine icp

# run: the earlier run over 2 frames, the new one over 4.
rm -rf ref-a ref-b
RUN=(run --sequence cy/000000 --out)
q "$BIN" "${RUN[@]}" ref-a --max-frames 2
secs=$(timed "$BIN" "${RUN[@]}" ref-b --max-frames 4)
trial run "$secs" -- "$BIN" "${RUN[@]}" target --max-frames 4

# export: one file; the earlier one records dataset a, the new one dataset b.
rm -rf ref-a ref-b && mkdir ref-a ref-b
q "$BIN" export --checkpoint "$CK" --out ref-a/model.mfpose --dataset-as a
secs=$(timed "$BIN" export --checkpoint "$CK" --out ref-b/model.mfpose --dataset-as b)
trial export "$secs" -- "$BIN" export --checkpoint "$CK" --out target/model.mfpose --dataset-as b
# A later export removes what the killed ones left.
q "$BIN" export --checkpoint "$CK" --out target/model.mfpose --dataset-as b
left=$(find target -name '.model.mfpose.tmp*' | wc -l)
[ "$left" = 0 ] || { echo "export: $left temporary files left after a later export" >&2; exit 1; }
echo "export: no temporary file left after a later export"
