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

VAL, TEST, REF = "eval-val-every5", "eval-test-every3", "eval-val-every25-icc+icp"


def tables(out: Path, name: str) -> list:
    return json.loads((out / name / "summary.json").read_text())


def mean_row(table: dict) -> dict:
    """The class-mean row: the mean of the per-class figures (n/a classes left out)."""
    rows = table["rows"]

    def mean(key):
        v = [r[key] for r in rows if r.get(key) is not None]
        return sum(v) / len(v) if v else None

    return {
        "instances": sum(r["instances"] for r in rows),
        **{k: mean(k) for k in ("auc_add_or_add_s", "auc_add_s", "rotation_deg_median", "translation_mm_median")},
    }


def fmt(v) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def link(name: str, file: str = "table.md", label: str = "table") -> str:
    return f"[{label}](../results/ycb21/{name}/{file})"


def summary(out: Path) -> str:
    val, test, ref = tables(out, VAL), tables(out, TEST), tables(out, REF)
    lines = [
        "| what | instances | ADD(-S) | ADD-S | rot. err. median (deg) | trans. err. median (mm) | source |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for what, t, name in [
        ("single view, val", val[0], VAL),
        ("single view, held-out test", test[0], TEST),
        ("single view + ICC+ICP, val", ref[0], REF),
        ("single view, val, visibility < 0.3", val[1], VAL),
        ("single view + ICC+ICP, val, visibility < 0.3", ref[1], REF),
    ]:
        m = mean_row(t)
        cells = " | ".join(
            fmt(m[k]) for k in ("auc_add_or_add_s", "auc_add_s", "rotation_deg_median", "translation_mm_median")
        )
        lines.append(f"| {what} | {m['instances']} | {cells} | {link(name)} |")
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
    lines.append(f"| mean | {cells(mean_row(val), mean_row(test), mean_row(ref))} | {src} |")
    pooled = [pooled_row(out, name) for name in (VAL, TEST, REF)]
    lines.append(f"| pooled | {cells(*pooled)} | {src} |")
    return "\n".join(lines)


def pooled_row(out: Path, name: str) -> dict:
    """The pooled row of the first table of NAME/table.md (summary.json has classes only)."""
    line = next(l for l in (out / name / "table.md").read_text().splitlines() if l.startswith("| **pooled** |"))
    c = [x.strip() for x in line.strip("|").split("|")]
    num = lambda x: None if x == "n/a" else float(x)
    return {
        "auc_add_or_add_s": num(c[3]), "auc_add_s": num(c[4]),
        "rotation_deg_median": num(c[7]), "translation_mm_median": num(c[9]),
    }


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
    doc = json.loads((out / "real-frame-icc+icp" / "poses.json").read_text())
    src = "[real-frame.md](../results/ycb21/real-frame.md)"
    lines = [
        "| object | ADD-S (mm) | after ICC+ICP | ADD(-S) (mm) | after ICC+ICP | source |",
        "|---|---:|---:|---:|---:|---|",
    ]
    sums = [0.0] * 4
    for p in doc["poses"]:
        e, r = p["errors"], p["refined"]["errors"]
        vals = [e["add_s"], r["add_s"], e["add_or_add_s"], r["add_or_add_s"]]
        sums = [s + x for s, x in zip(sums, vals)]
        lines.append(f"| {p['class']} | {' | '.join(f'{x * 1000:.1f}' for x in vals)} | {src} |")
    n = len(doc["poses"])
    lines.append(f"| mean | {' | '.join(f'{s / n * 1000:.1f}' for s in sums)} | {src} |")
    return "\n".join(lines)


def regression(out: Path) -> str:
    m = mean_row(tables(out, "regression")[0])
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
