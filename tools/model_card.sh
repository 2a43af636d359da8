#!/usr/bin/env bash
# Every measurement of the released model's card (models/README.md), from a training run's best
# checkpoint: the export, the val and held-out test evaluations, ICP / ICC / ICC+ICP on val, the
# multi-view system on the first five val scenes, the real YCB-Video frame with and without
# ICC+ICP, and the regression set that tests/released_model.rs evaluates again in CI.
#
#   tools/model_card.sh RUN VAL_DATASET TEST_DATASET MODELS YCB_VIDEO_FRAME OUT [MODEL_FILE]
#
#   RUN              the training run folder (best.mfpose, metrics.jsonl, config.toml)
#   VAL_DATASET      the dataset it was trained on (its val split is evaluated)
#   TEST_DATASET     a held-out dataset of another generator seed (every split is evaluated)
#   MODELS           the YCB-Video models folder (path/to/YCB_Video_Models)
#   YCB_VIDEO_FRAME  a YCB-Video frame prefix (path/to/data/0048/000001: -color.png, -depth.png,
#                    -label.png, -meta.mat)
#   OUT              the results folder (results/ycb21)
#   MODEL_FILE       where the exported model goes (default models/ycb21.mfpose)
#
# MOREFUSION names the binary (default target/release/morefusion). The evaluations are subsets
# (every 5th val frame, every 3rd test frame, every 25th val frame for refinement) so that the
# whole card takes about an hour on a 2-core CPU; each subset spans every scene of its split.
set -euo pipefail
if [ $# -lt 6 ]; then
    sed -n '2,21p' "$0"
    exit 2
fi
RUN=$1 VAL=$2 TEST=$3 MODELS=$4 FRAME=$5 OUT=$6 MODEL=${7:-models/ycb21.mfpose}
BIN=${MOREFUSION:-target/release/morefusion}
mkdir -p "$OUT"
log() { echo "[card $(date -u +%H:%M:%S)] $*"; }
timed() {
    local name=$1
    shift
    local t=$SECONDS
    "$@"
    echo "$name $((SECONDS - t))" >> "$OUT/seconds.txt"
}
: > "$OUT/seconds.txt"

log "export"
# The file records placeholders, not this machine's folders (users pass --models).
"$BIN" export --checkpoint "$RUN/best.mfpose" --out "$MODEL" \
    --models-as path/to/YCB_Video_Models --dataset-as "$(basename "$VAL")"
cp "$RUN/metrics.jsonl" "$RUN/config.toml" "$OUT/"
"$BIN" plot "$RUN" --out "$OUT"

log "val (every 5th frame)"
timed eval-val-every5 "$BIN" eval --checkpoint "$MODEL" --dataset "$VAL" --models "$MODELS" \
    --every 5 --out "$OUT/eval-val-every5"
log "held-out test (every 3rd frame)"
timed eval-test-every3 "$BIN" eval --checkpoint "$MODEL" --dataset "$TEST" --models "$MODELS" \
    --split all --every 3 --out "$OUT/eval-test-every3"
for e in eval-val-every5 eval-test-every3; do gzip -f "$OUT/$e/results.json"; done

log "val after ICC+ICP (every 25th frame)"
timed eval-val-every25-icc+icp "$BIN" eval --checkpoint "$MODEL" --dataset "$VAL" \
    --models "$MODELS" --every 25 --refine icc+icp --out "$OUT/eval-val-every25-icc+icp"
gzip -f "$OUT/eval-val-every25-icc+icp/results.json"

log "refinement methods (every 25th val frame)"
timed refine-eval-val-every25 "$BIN" refine-eval --dataset "$VAL" --checkpoint "$MODEL" \
    --models "$MODELS" --every 25 --out "$OUT/refine-eval-val-every25"

log "multi-view: the first five val scenes"
mv=$(mktemp -d)
trap 'rm -rf "$mv"' EXIT
for s in 000005 000011 000017 000023 000029; do
    timed "run-$s" "$BIN" run --sequence "$VAL/$s" --model "$MODEL" --models "$MODELS" \
        --out "$mv/$s"
    # The summary stays; the per-frame overlays and the scene file are large.
    mkdir -p "$OUT/multiview/$s" && cp "$mv/$s/summary.json" "$OUT/multiview/$s/"
done

log "the real YCB-Video frame"
for r in none icc+icp; do
    "$BIN" predict --model "$MODEL" --color "$FRAME-color.png" --depth "$FRAME-depth.png" \
        --labels "$FRAME-label.png" --camera "$FRAME-meta.mat" --models "$MODELS" \
        --refine "$r" --out "$OUT/real-frame-$r"
done

# The scene files are large (the JSON and the refined overlay stay); the BOP CSVs can be
# written again from results.json.
rm -f "$OUT"/real-frame-*/scene.glb "$OUT"/real-frame-none/overlay.png "$OUT"/*/bop.csv

# The regression set of tests/released_model.rs (keep the two in step): 3 scenes of seed 7,
# every 3rd frame, every class.
log "regression set"
reg=$mv/regression
"$BIN" generate --out "$reg/cy" --scenes 3 --seed 7 --models "$MODELS"
"$BIN" eval --checkpoint "$MODEL" --dataset "$reg/cy" --models "$MODELS" --split all --every 3 \
    --out "$OUT/regression"
rm -f "$OUT/regression/results.json" "$OUT/regression/bop.csv"
python3 "$(dirname "$0")/card_summaries.py" "$OUT"
log "done: $OUT"
