#!/usr/bin/env python3
"""The accuracy tables of the released model's card (models/README.md), printed as Markdown from
the outputs tools/model_card.sh writes into OUT, so that the card quotes them rather than
copies them by hand:

    python3 tools/card_tables.py results/ycb21 > /tmp/tables.md

Prints: the summary table (val, held-out test, ICC+ICP, visibility < 0.3), the per-class table,
the refinement methods' class means (refine-eval), the real frame and the regression set. Each
row links the file its figures come from (tests/readme_figures.rs checks them against it).
"""

import json
import sys
from pathlib import Path

from card_summaries import column_means, mm_cells, real_frame_errors

VAL, TEST, REF = "eval-val-every5", "eval-test-every3", "eval-val-every25-icc+icp"


KEYS = ("auc_add_or_add_s", "auc_add_s", "rotation_deg_median", "translation_mm_median")


def tables(out: Path, name: str) -> list:
    return json.loads((out / name / "summary.json").read_text())


def md_row(out: Path, name: str, label: str, nth: int = 0) -> dict:
    """The `label` row (`mean`, `pooled`) of the nth table of NAME/table.md, as the binary wrote
    it (summary.json has the classes only): instances and the KEYS figures."""
    rows = [l for l in (out / name / "table.md").read_text().splitlines() if l.startswith(f"| **{label}** |")]
    c = [x.strip() for x in rows[nth].strip("|").split("|")]
    num = lambda x: None if x == "n/a" else float(x)
    return {"instances": int(c[1]), **dict(zip(KEYS, (num(c[3]), num(c[4]), num(c[7]), num(c[9]))))}


def fmt(v) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def link(name: str, file: str = "table.md", label: str = "table") -> str:
    return f"[{label}](../results/ycb21/{name}/{file})"


def summary(out: Path) -> str:
    lines = [
        "| what | instances | ADD(-S) | ADD-S | rot. err. median (deg) | trans. err. median (mm) | source |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for what, name, nth in [
        ("single view, val", VAL, 0),
        ("single view, held-out test", TEST, 0),
        ("single view + ICC+ICP, val", REF, 0),
        ("single view, val, visibility < 0.3", VAL, 1),
        ("single view + ICC+ICP, val, visibility < 0.3", REF, 1),
    ]:
        m = md_row(out, name, "mean", nth)
        lines.append(f"| {what} | {m['instances']} | {' | '.join(fmt(m[k]) for k in KEYS)} | {link(name)} |")
    return "\n".join(lines)


def per_class(out: Path) -> str:
    val, test, ref = tables(out, VAL)[0], tables(out, TEST)[0], tables(out, REF)[0]
    by_id = lambda t: {r["class_id"]: r for r in t["rows"]}
    v, te, r = by_id(val), by_id(test), by_id(ref)
    src = f"{link(VAL, label='val')}, {link(TEST, label='test')}, {link(REF, label='ICC+ICP')}"
    lines = [
        "| class | val ADD(-S) | val ADD-S | test ADD(-S) | test ADD-S | val rot. median (deg) | "
        "val trans. median (mm) | ICC+ICP ADD(-S) | ICC+ICP ADD-S | ICC+ICP rot. (deg) | "
        "ICC+ICP trans. (mm) | sources |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]

    def cells(a, b, c):
        return " | ".join(
            fmt(x)
            for x in (
                a["auc_add_or_add_s"], a["auc_add_s"], b["auc_add_or_add_s"], b["auc_add_s"],
                a["rotation_deg_median"], a["translation_mm_median"], c["auc_add_or_add_s"],
                c["auc_add_s"], c["rotation_deg_median"], c["translation_mm_median"],
            )
        )

    for cid in sorted(v):
        lines.append(f"| {cid:02} {v[cid]['name']} | {cells(v[cid], te[cid], r[cid])} | {src} |")
    for label in ("mean", "pooled"):
        lines.append(f"| {label} | {cells(*(md_row(out, n, label) for n in (VAL, TEST, REF)))} | {src} |")
    return "\n".join(lines)


def refine(out: Path) -> str:
    md = (out / "refine-eval-val-every25" / "refine.md").read_text().splitlines()
    row = lambda label: next(l for l in md if l.startswith(f"| **{label}** |"))
    cols = lambda l: [c.strip() for c in l.strip("|").split("|")]
    mean, low = cols(row("class mean")), cols(row("class mean, visibility < 0.3"))
    src = link("refine-eval-val-every25", "refine.md", "refine.md")
    return "\n".join(
        [
            "| class mean | instances | none | ICP | ICC | ICC+ICP | source |",
            "|---|---:|---:|---:|---:|---:|---|",
            f"| ADD(-S) | {mean[1]} | {' | '.join(mean[2:6])} | {src} |",
            f"| ADD-S | {mean[1]} | {' | '.join(mean[6:10])} | {src} |",
            f"| ADD(-S), visibility < 0.3 | {low[1]} | {' | '.join(low[2:6])} | {src} |",
        ]
    )


def real_frame(out: Path) -> str:
    rows = real_frame_errors(out)
    src = "[real-frame.md](../results/ycb21/real-frame.md)"
    lines = [
        "| object | ADD-S (mm) | after ICC+ICP | ADD(-S) (mm) | after ICC+ICP | source |",
        "|---|---:|---:|---:|---:|---|",
    ]
    lines += [f"| {name} | {mm_cells(vals)} | {src} |" for name, _, vals in rows]
    lines.append(f"| mean | {mm_cells(column_means(rows))} | {src} |")
    return "\n".join(lines)


def regression(out: Path) -> str:
    m = md_row(out, "regression", "mean")
    return "\n".join(
        [
            "| regression set | instances | ADD(-S) | ADD-S | source |",
            "|---|---:|---:|---:|---|",
            f"| class mean | {m['instances']} | {fmt(m['auc_add_or_add_s'])} | {fmt(m['auc_add_s'])} | "
            f"{link('regression', label='table.md')} |",
        ]
    )


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/ycb21")
    for title, f in [
        ("Accuracy", summary), ("Per class", per_class), ("Refinement methods", refine),
        ("Real frame", real_frame), ("Regression set", regression),
    ]:
        print(f"<!-- {title} -->\n{f(out)}\n")


if __name__ == "__main__":
    main()
