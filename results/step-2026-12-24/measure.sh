#!/usr/bin/env bash
# The training step (forward + backward, batch 16) of cpu_small and the paper network against
# tools/pytorch_twin.py, alternating, three rounds; then the twin's FLOP counts.
#   BEFORE=/path/to/morefusion-without-x86-v4 AFTER=target/release/morefusion \
#   PYTHON=/path/to/venv-with-torch/bin/python results/step-2026-12-24/measure.sh > measure.log
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AFTER:=target/release/morefusion}" "${PYTHON:=python3}"
twin() { "$PYTHON" tools/pytorch_twin.py --at-points "$@" 2>&1 | grep -v -i 'numpy\|_conversion_method'; }
for round in 1 2 3; do
  echo "=== round $round"
  for who in before after twin; do
    echo "--- cpu_small $who"
    case $who in
      before) [ -n "${BEFORE:-}" ] && "$BEFORE" bench-network --config configs/cpu_small.toml --iters 5 ;;
      after) "$AFTER" bench-network --config configs/cpu_small.toml --iters 5 ;;
      twin) twin --preset cpu_small --iters 5 ;;
    esac
  done
  for who in before after twin; do
    # The paper network's before binary once (round 1): its step is 10+ s.
    [ "$who" = before ] && { [ "$round" != 1 ] || [ -z "${BEFORE:-}" ]; } && continue
    echo "--- paper $who"
    case $who in
      before) "$BEFORE" bench-network --preset paper --iters 2 ;;
      after) "$AFTER" bench-network --preset paper --iters 2 ;;
      twin) twin --preset paper --iters 2 ;;
    esac
  done
done
echo "=== FLOPs (tools/pytorch_twin.py --flops, the twin's layers at the same sizes)"
for preset in cpu_small paper; do echo "--- $preset"; twin --preset "$preset" --flops; done
