#!/usr/bin/env bash
# Packs the GPU check for an air-gapped GPU machine: writes a folder (default gpu-pack/, at most
# 64 MiB) that tools/gpu_run.sh runs there from alone, with no Rust, no package registry and no
# network. It holds:
#   morefusion.gz      the release binary (default features: wgpu), stripped and gzipped
#   gpu_run.sh         the check (tools/gpu_run.sh), and gpu_lib.sh that it sources
#   tools/             pytorch_twin.py (the PyTorch twin, `--device cuda`), compare_poses.py
#   configs/           the paper config (50 training iterations) and the tiny test config
#   data/cy-procedural 12 generated scenes of the embedded objects, 2 frames each (training)
#   data/regression.tar.gz  with MODELS: the released model's regression set (3 scenes of
#                      seed 7, as tests/released_model.rs), its models (meshes, materials without their
#                      textures, points.xyz), models/ycb21.mfpose and the card's regression summary
#   data/tiny.mfpose   without MODELS: a tiny network trained here on cy-procedural, so that
#                      wgpu and flex are compared on trained weights all the same
#   debs/              libvulkan1 (the Vulkan loader) as downloaded .deb files, unpacked there
#                      with `dpkg -x` where the machine has no loader
#
#   tools/gpu_pack.sh [OUT]                                       # procedural objects only
#   MODELS=path/to/YCB_Video_Models tools/gpu_pack.sh [OUT]       # with the released model
#
# Then: copy OUT to the GPU machine and run `OUT/gpu_run.sh` (QUICK=1 for tiny sizes, e.g.
# here on Mesa's lavapipe).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-gpu-pack}
LIMIT_MIB=64
MODELS=${MODELS:-}
log() { echo "[gpu_pack] $*"; }

# One feature set for the binary and the test suite (the README's build), so nothing of Burn
# compiles twice.
log "build"
cargo build --release --workspace --bins --examples 2>&1 | tail -n 1
BIN=target/release/morefusion

rm -rf "$OUT"
mkdir -p "$OUT/tools" "$OUT/configs" "$OUT/data" "$OUT/debs"
strip -o "$OUT/morefusion" "$BIN"
gzip -9 "$OUT/morefusion"
cp tools/gpu_run.sh tools/gpu_lib.sh "$OUT/"
cp tools/pytorch_twin.py tools/compare_poses.py "$OUT/tools/"
cp configs/cluttered_ycb.toml configs/test_tiny.toml "$OUT/configs/"

log "data"
"$BIN" generate --out "$OUT/data/cy-procedural" --scenes 12 --frames 2 --seed 1 >/dev/null
if [ -n "$MODELS" ]; then
    [ -f models/ycb21.mfpose ] || { echo "models/ycb21.mfpose missing" >&2; exit 1; }
    reg="$OUT/data/regression"
    mkdir -p "$reg/models"
    "$BIN" generate --out "$reg/cy" --scenes 3 --seed 7 --models "$MODELS" >/dev/null
    cp "$MODELS/objects.json" "$reg/models/" 2>/dev/null || true
    for d in "$MODELS"/*/; do
        c=$(basename "$d")
        [ -f "$d/textured.obj" ] || continue
        mkdir -p "$reg/models/$c"
        cp "$d"/textured.obj "$reg/models/$c/"
        # Without its texture line: eval does not render, and the textures (15 MB of PNG) would
        # not compress.
        sed '/map_Kd/d' "$d"/textured.mtl >"$reg/models/$c/textured.mtl"
        for f in "$d"/points.xyz "$d"/collision_*.stl; do [ -f "$f" ] && cp "$f" "$reg/models/$c/"; done
    done
    cp models/ycb21.mfpose "$reg/"
    # The card's regression figures, for the check's table.
    cp results/ycb21/regression/summary.json "$reg/card_summary.json"
    # The meshes are text: gzipped they take 9 MB instead of 32.
    tar czf "$OUT/data/regression.tar.gz" -C "$OUT/data" regression
    rm -rf "$reg"
else
    log "tiny network (no MODELS: the equivalence runs on a tiny procedural network)"
    tmp=$(mktemp -d)
    "$BIN" train --config configs/test_tiny.toml --dataset "$OUT/data/cy-procedural" \
        --models procedural --iterations 20 --out "$tmp/run" >/dev/null 2>&1
    "$BIN" export --checkpoint "$tmp/run/latest.mfpose" --out "$OUT/data/tiny.mfpose" >/dev/null
    rm -rf "$tmp"
fi

log "Vulkan loader"
(cd "$OUT/debs" && apt-get download libvulkan1 >/dev/null 2>&1) ||
    { echo "apt-get download libvulkan1 failed: the pack needs the Debian package mirror" >&2; exit 1; }

size=$(du -sb "$OUT" | cut -f1)
mib=$(awk -v s="$size" 'BEGIN { printf "%.1f", s / 1048576 }')
if [ "$size" -gt $((LIMIT_MIB * 1048576)) ]; then
    echo "$OUT is $mib MiB: over the $LIMIT_MIB MiB a GPU machine takes" >&2
    exit 1
fi
log "wrote $OUT: $mib MiB ($(du -sh "$OUT"/morefusion.gz | cut -f1) binary)"
