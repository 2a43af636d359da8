//! One source for each number: every figure the README's tables quote must appear in the file
//! the row links to (an eval's `table.md`, a comparison, the model card), so that a README
//! edited by hand cannot drift from what was measured. The model card's tables are held to the
//! same rule against the result files they link.

use std::path::{Path, PathBuf};

/// Decimal figures (`56.9`, `0.62`) of a table row outside its links and code spans.
fn figures(row: &str) -> Vec<String> {
    let mut text = String::new();
    let mut depth = 0usize;
    let mut in_code = false;
    for c in row.chars() {
        match c {
            '`' => in_code = !in_code,
            '(' if text.ends_with(']') => depth += 1,
            ')' if depth > 0 => depth -= 1,
            _ if depth > 0 || in_code => {}
            _ => text.push(c),
        }
    }
    let mut out = Vec::new();
    let mut cur = String::new();
    for c in text.chars().chain(std::iter::once(' ')) {
        if c.is_ascii_digit() || (c == '.' && !cur.is_empty() && !cur.contains('.')) {
            cur.push(c);
        } else {
            if cur.contains('.') && !cur.ends_with('.') {
                out.push(cur.clone());
            }
            cur.clear();
        }
    }
    out
}

/// The repository-relative targets of the row's links, `#anchors` dropped.
fn links(row: &str) -> Vec<String> {
    row.split("](")
        .skip(1)
        .filter_map(|s| s.split(')').next())
        .map(|s| s.split('#').next().unwrap_or("").to_string())
        .filter(|s| !s.starts_with("http"))
        .collect()
}

/// Checks every linked table row of `doc`; returns the rows checked.
fn check(doc: &Path) -> usize {
    let text = std::fs::read_to_string(doc).unwrap();
    let dir = doc.parent().unwrap();
    // The results folder of the tree the document is in (a test's temporary tree, or the
    // repository: the document's folder or the one above it).
    let results = [dir.join("results"), dir.join("../results")]
        .into_iter()
        .find_map(|r| r.canonicalize().ok())
        .unwrap_or_else(|| dir.join("results"));
    let mut checked = 0;
    for (n, row) in text.lines().enumerate() {
        if !row.starts_with('|') || row.starts_with("|---") {
            continue;
        }
        let targets: Vec<PathBuf> = links(row)
            .iter()
            // Normalised, so that the model card's `../results/...` links count as results.
            .filter_map(|l| dir.join(l).canonicalize().ok())
            .filter(|p| p.is_file() && (p.starts_with(&results) || p.ends_with("models/README.md")))
            .collect();
        if targets.is_empty() {
            continue;
        }
        let sources: String = targets
            .iter()
            .map(|p| std::fs::read_to_string(p).unwrap_or_default())
            .collect();
        for f in figures(row) {
            assert!(
                sources.contains(&f),
                "{}:{}: {f} is not in {:?}: quote the measured figure\n{row}",
                doc.display(),
                n + 1,
                targets
            );
        }
        checked += 1;
    }
    checked
}

#[test]
fn every_figure_of_the_readme_tables_is_in_the_file_it_cites() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    assert!(
        check(&root.join("README.md")) >= 3,
        "the README's table of what to expect"
    );
    assert!(
        check(&root.join("models/README.md")) >= 10,
        "the model card's tables"
    );
}

/// The check itself fails on a figure the cited file does not hold.
#[test]
fn a_figure_missing_from_its_source_is_caught() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("results/a")).unwrap();
    std::fs::write(tmp.path().join("results/a/table.md"), "| **mean** | 56.9 |").unwrap();
    let doc = tmp.path().join("README.md");
    std::fs::write(&doc, "| x | 56.9 | [t](results/a/table.md) |\n").unwrap();
    assert_eq!(check(&doc), 1);
    std::fs::write(&doc, "| x | 57.9 | [t](results/a/table.md) |\n").unwrap();
    let caught = std::panic::catch_unwind(|| check(&doc));
    assert!(caught.is_err());
    // Code spans and link targets are not figures; link text is.
    assert_eq!(
        figures("| a 1.5 `2.5` [3.5](results/4.5.md) 6.25 |"),
        vec!["1.5", "3.5", "6.25"]
    );
}
