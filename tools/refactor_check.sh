#!/usr/bin/env bash
# Behaviour fingerprint for refactors that must not change outputs: runs generate, train, eval
# (generated and BOP layouts), predict with ICC+ICP, refine with ICC, run with the dataset's camera poses and with
# odometry, on a small procedural dataset, then lists the sha256 of every output file that does
# not hold timings. Run it before and after a change and diff the two lists:
#
#   tools/refactor_check.sh /tmp/before > before.txt
#   (change, cargo build --release --workspace --bins --examples)
#   tools/refactor_check.sh /tmp/after > after.txt && diff before.txt after.txt
#
# BIN (default target/release/morefusion) and TO_BOP (target/release/examples/to_bop) name the
# binaries. About 3 minutes on 2 cores.
set -euo pipefail
OUT=${1:?usage: tools/refactor_check.sh OUT_DIR}
BIN=${BIN:-target/release/morefusion}
TO_BOP=${TO_BOP:-target/release/examples/to_bop}
rm -rf "$OUT"
mkdir -p "$OUT"
q() { "$@" > "$OUT/log.txt" 2>&1 || { cat "$OUT/log.txt" >&2; exit 1; }; }

# physics::generate_scene
q "$BIN" generate --out "$OUT/cy" --scenes 6 --frames 3 --seed 3
# bop::read_frame reads the same scenes in BOP layout
q "$TO_BOP" "$OUT/cy" "$OUT/bop/test"
# trainer::train
q "$BIN" train --config configs/test_tiny.toml --dataset "$OUT/cy" --out "$OUT/train" --iterations 12
CK="$OUT/train/latest.mfpose"
q "$BIN" eval --checkpoint "$CK" --dataset "$OUT/cy" --split val --out "$OUT/eval"
q "$BIN" eval --checkpoint "$CK" --dataset "$OUT/bop" --format bop --split test --models procedural --out "$OUT/eval-bop"
# icc::Problem::evaluate
q "$BIN" refine --dataset "$OUT/cy" --split val --method icc --poses "$OUT/eval/results.json" --out "$OUT/refine"
# predict (network, then ICC + ICP) on a generated frame
q "$BIN" predict --model "$CK" --dataset "$OUT/cy" --frame 5/0 --refine icc+icp --out "$OUT/predict"
# Pipeline::process, association::associate (dataset poses); odometry::track
q "$BIN" run --sequence "$OUT/cy/000000" --poses dataset --out "$OUT/run-dataset"
q "$BIN" generate --config configs/generate_sequence.toml --out "$OUT/seq" --scenes 1 --frames 8 --seed 4
q "$TO_BOP" "$OUT/seq" "$OUT/bop-seq/test"
q "$BIN" run --sequence "$OUT/bop-seq/test/000000" --models procedural --poses odometry --out "$OUT/run-odometry"
rm "$OUT/log.txt"
cd "$OUT"
# JSON and JSON-lines files are hashed without their wall-clock fields (`seconds`,
# `image_seconds`, `samples_per_s`, ...), BOP CSVs without their `time` column; checkpoints are
# left out (Burn's parameter ids are random per run: their weights show in eval's poses);
# every other file byte for byte.
find . -type f | LC_ALL=C sort | python3 -c '
import hashlib, json, sys
def clean(v):
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items() if not (k.endswith("seconds") or k.endswith("seconds_per_frame") or k == "samples_per_s")}
    if isinstance(v, list):
        return [clean(x) for x in v]
    return v
for path in sys.stdin.read().split():
    data = open(path, "rb").read()
    if path.endswith(".jsonl"):
        data = "\n".join(json.dumps(clean(json.loads(l)), sort_keys=True) for l in data.decode().splitlines()).encode()
    elif path.endswith(".mfpose"):
        continue
    elif path.endswith("bop.csv"):
        data = "\n".join(l.rsplit(",", 1)[0] for l in data.decode().splitlines()).encode()
    elif path.endswith(".json") or path == "./refine":
        data = json.dumps(clean(json.loads(data)), sort_keys=True).encode()
    print(hashlib.sha256(data).hexdigest(), path)
'
