#!/usr/bin/env python3
"""Markdown summaries of the model card's outputs that the binary writes as JSON only
(tools/model_card.sh runs this last; models/README.md quotes these files):

- real-frame.md: each object of the real YCB-Video frame, ADD-S and ADD(-S) in mm before and
  after ICC+ICP (from real-frame-icc+icp/poses.json, whose `errors` are against the frame's
  ground truth);
- multiview.md: `run` on each val scene: objects in view, spawned, spawned within 2 cm (ADD(-S))
  and in total (from multiview/SCENE/summary.json).

    python3 tools/card_summaries.py results/ycb21
"""

import json
import sys
from pathlib import Path

WITHIN_M = 0.02


def real_frame_errors(out: Path) -> list:
    """Per object of the real frame: (class, confidence, [ADD-S, ADD-S after ICC+ICP, ADD(-S),
    ADD(-S) after ICC+ICP] in metres), from real-frame-icc+icp/poses.json."""
    doc = json.loads((out / "real-frame-icc+icp" / "poses.json").read_text())
    rows = []
    for p in doc["poses"]:
        e, r = p["errors"], p["refined"]["errors"]
        rows.append((p["class"], p["confidence"], [e["add_s"], r["add_s"], e["add_or_add_s"], r["add_or_add_s"]]))
    return rows


def mm_cells(vals: list) -> str:
    return " | ".join(f"{v * 1000:.1f}" for v in vals)


def column_means(rows: list) -> list:
    return [sum(r[2][k] for r in rows) / len(rows) for k in range(4)]


def real_frame(out: Path) -> str:
    rows = real_frame_errors(out)
    lines = [
        "Real YCB-Video frame: ADD-S / ADD(-S) in mm against its ground truth",
        "",
        "| object | confidence | ADD-S | ADD-S after ICC+ICP | ADD(-S) | ADD(-S) after ICC+ICP |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, confidence, vals in rows:
        lines.append(f"| {name} | {confidence:.2f} | {mm_cells(vals)} |")
    lines.append(f"| **mean** ({len(rows)} objects) | | {mm_cells(column_means(rows))} |")
    return "\n".join(lines) + "\n"


def multiview(out: Path) -> str:
    lines = [
        f"`run` on val scenes: objects spawned, and within {WITHIN_M * 100:.0f} cm (ADD(-S))",
        "",
        "| scene | frames | objects in view | spawned | within 2 cm |",
        "|---|---:|---:|---:|---:|",
    ]
    total = [0, 0, 0]
    for f in sorted((out / "multiview").glob("*/summary.json")):
        s = json.loads(f.read_text())
        spawned = s["spawned_add_or_add_s"]
        row = [s["objects_in_view"], len(spawned), sum(1 for e in spawned if e < WITHIN_M)]
        total = [t + v for t, v in zip(total, row)]
        lines.append(f"| {f.parent.name} | {s['frames']} | {row[0]} | {row[1]} | {row[2]} |")
    lines.append(f"| **all** | | {total[0]} | {total[1]} | {total[2]} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    out = Path(sys.argv[1])
    (out / "real-frame.md").write_text(real_frame(out))
    (out / "multiview.md").write_text(multiview(out))
    print((out / "real-frame.md").read_text())
    print((out / "multiview.md").read_text())


if __name__ == "__main__":
    main()
