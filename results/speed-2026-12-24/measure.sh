#!/bin/bash
# before: c6c9275 (/tmp/before/morefusion), after: working tree (/tmp/after)
cd /work/main
M=/work/shared/ycb/models
for r in 1 2 3; do
  for b in /tmp/before/morefusion /tmp/after; do
    echo "round $r $b"
    $b bench-icc --repeats 5 | grep -o "median [0-9.]* s"
    rm -rf /tmp/mo; $b run --sequence /tmp/bench-seq/000000 --out /tmp/mo 2>&1 | grep -o "15 frames in .*frames/s)"
    rm -rf /tmp/mo; $b run --sequence /tmp/bench-ycb/000000 --model models/ycb21.mfpose --models $M --out /tmp/mo 2>&1 | grep -o "15 frames in .*frames/s)"
  done
  /tmp/after bench-run --sequence /tmp/bench-seq/000000
  /tmp/after bench-run --sequence /tmp/bench-ycb/000000 --model models/ycb21.mfpose --models $M
done
