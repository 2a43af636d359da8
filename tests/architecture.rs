//! The architecture of `docs/architecture.md`, checked: the crates depend on each other only in
//! the directions drawn there (no cycles, no `infer` -> `train`, nothing but the generator links
//! rapier3d, no Burn below `model`), and the modules of each crate form no import cycle.
//!
//! Read from the manifests and sources themselves (normal dependencies; dev-dependencies of
//! tests and benches may reach further), so a change that breaks a rule fails here naming it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The workspace crates by folder (`.` is the binary), in layer order.
const CRATES: [(&str, &str); 11] = [
    ("choice", "morefusion-choice"),
    ("data", "morefusion-data"),
    ("inputs", "morefusion-inputs"),
    ("generate", "morefusion-generate"),
    ("viz", "morefusion-viz"),
    ("model", "morefusion-model"),
    ("predict", "morefusion-predict"),
    ("train", "morefusion-train"),
    ("infer", "morefusion-infer"),
    ("test-support", "morefusion-test-support"),
    (".", "morefusion"),
];

/// The workspace crates each crate may use (its normal dependencies): everything else is a
/// wrong-way edge.
fn allowed(name: &str) -> &'static [&'static str] {
    match name {
        // The `choice!` macro, below everything (every crate may use it; it uses none).
        "morefusion-choice" => &[],
        "morefusion-data" => &["morefusion-choice"],
        "morefusion-inputs" => &["morefusion-choice", "morefusion-data"],
        "morefusion-generate" => &["morefusion-choice", "morefusion-data"],
        "morefusion-viz" => &["morefusion-choice", "morefusion-data", "morefusion-inputs"],
        "morefusion-model" => &["morefusion-choice"],
        "morefusion-predict" => &[
            "morefusion-choice",
            "morefusion-data",
            "morefusion-inputs",
            "morefusion-model",
        ],
        "morefusion-train" => &[
            "morefusion-choice",
            "morefusion-data",
            "morefusion-inputs",
            "morefusion-model",
            "morefusion-predict",
            "morefusion-viz",
        ],
        "morefusion-infer" => &[
            "morefusion-choice",
            "morefusion-data",
            "morefusion-inputs",
            "morefusion-model",
            "morefusion-predict",
        ],
        // The GPU test helpers: a dev-dependency of the crates with GPU tests, nothing's
        // normal dependency (checked below).
        "morefusion-test-support" => &["morefusion-model"],
        "morefusion" => &[
            "morefusion-choice",
            "morefusion-data",
            "morefusion-inputs",
            "morefusion-generate",
            "morefusion-model",
            "morefusion-predict",
            "morefusion-train",
            "morefusion-infer",
            "morefusion-viz",
        ],
        other => panic!("unknown crate {other}"),
    }
}

/// The names of the normal `[dependencies]` of the manifest in `dir`.
fn dependencies(dir: &str) -> BTreeSet<String> {
    let path = Path::new(ROOT).join(dir).join("Cargo.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let doc: toml::Table = toml::from_str(&text).unwrap();
    doc.get("dependencies")
        .and_then(|d| d.as_table())
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default()
}

/// The workspace crates `name` reaches through normal dependencies (itself excluded).
fn reachable(graph: &BTreeMap<String, BTreeSet<String>>, name: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut stack = vec![name.to_string()];
    while let Some(n) = stack.pop() {
        for d in graph.get(&n).into_iter().flatten() {
            if graph.contains_key(d) && seen.insert(d.clone()) {
                stack.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn crates_depend_only_downwards_and_only_the_generator_links_physics() {
    let graph: BTreeMap<String, BTreeSet<String>> = CRATES
        .iter()
        .map(|(dir, name)| (name.to_string(), dependencies(dir)))
        .collect();
    let mut wrong = Vec::new();
    for (name, deps) in &graph {
        for d in deps.iter().filter(|d| graph.contains_key(*d)) {
            if !allowed(name).contains(&d.as_str()) {
                wrong.push(format!("{name} -> {d}"));
            }
        }
        if reachable(&graph, name).contains(name) {
            wrong.push(format!("{name} depends on itself through a cycle"));
        }
        // Physics belongs to the generator; the binary reaches it only through it.
        if name != "morefusion-generate" && deps.contains("rapier3d") {
            wrong.push(format!(
                "{name} -> rapier3d (only morefusion-generate links physics)"
            ));
        }
        let reaches_generator = reachable(&graph, name).contains("morefusion-generate");
        if reaches_generator && name != "morefusion" {
            wrong.push(format!("{name} reaches the generator (and rapier3d)"));
        }
        // No deep-learning framework below the network.
        if matches!(
            name.as_str(),
            "morefusion-data" | "morefusion-inputs" | "morefusion-generate" | "morefusion-viz"
        ) && deps.iter().any(|d| d.starts_with("burn"))
        {
            wrong.push(format!("{name} -> burn (data knows nothing of Burn)"));
        }
        // The panicking GPU test helpers reach no library or the binary.
        if deps.contains("morefusion-test-support") {
            wrong.push(format!(
                "{name} -> morefusion-test-support (a dev-dependency only)"
            ));
        }
        // Pictures and charts are the viz crate's job.
        if name != "morefusion-viz" && deps.contains("plotters") {
            wrong.push(format!(
                "{name} -> plotters (charts belong to morefusion-viz)"
            ));
        }
    }
    assert!(wrong.is_empty(), "wrong-way dependencies: {wrong:#?}");
}

/// `crate::module` references of each module of a crate's `src/` (comments and test modules
/// left out), as edges module -> module.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut graph = BTreeMap::new();
    let mut files: Vec<PathBuf> = Vec::new();
    let mut dirs = vec![src.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    for f in files {
        let rel = f.strip_prefix(src).unwrap().with_extension("");
        let top = rel.components().next().unwrap().as_os_str();
        let module = top.to_string_lossy().into_owned();
        if module == "lib" || module == "main" {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap();
        let edges: &mut BTreeSet<String> = graph.entry(module.clone()).or_default();
        for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
            for (i, _) in line.match_indices("crate::") {
                let rest = &line[i + "crate::".len()..];
                let target: String = rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                // `morefusion_crate::x` is another crate, not this one.
                let before = &line[..i];
                if before.ends_with('_') || before.ends_with(char::is_alphanumeric) {
                    continue;
                }
                if !target.is_empty() && target != module {
                    edges.insert(target);
                }
            }
        }
    }
    graph
}

/// A cycle of `graph` as a path, if there is one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // 0 = unseen, 1 = on the stack, 2 = done.
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            match state.get(m).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == m).unwrap();
                    let mut cycle = path[start..].to_vec();
                    cycle.push(m.clone());
                    return Some(cycle);
                }
                0 if graph.contains_key(m) => {
                    if let Some(c) = visit(m, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if state.get(n).copied().unwrap_or(0) == 0 {
            let mut path = Vec::new();
            if let Some(c) = visit(n, graph, &mut state, &mut path) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn the_modules_of_each_crate_form_no_import_cycle() {
    let mut cycles = Vec::new();
    let mut modules = 0;
    for (dir, name) in CRATES {
        let src = Path::new(ROOT).join(dir).join("src");
        let graph = module_graph(&src);
        modules += graph.len();
        if let Some(c) = find_cycle(&graph) {
            cycles.push(format!("{name}: {}", c.join(" -> ")));
        }
    }
    assert!(modules > 40, "only {modules} modules read");
    assert!(cycles.is_empty(), "module import cycles: {cycles:#?}");
}

#[test]
fn the_cycle_finder_finds_a_cycle_and_passes_a_chain() {
    let g = |edges: &[(&str, &str)]| {
        let mut m: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            m.entry(a.to_string()).or_default().insert(b.to_string());
            m.entry(b.to_string()).or_default();
        }
        m
    };
    assert_eq!(find_cycle(&g(&[("a", "b"), ("b", "c")])), None);
    assert_eq!(
        find_cycle(&g(&[("a", "b"), ("b", "c"), ("c", "a")])),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
}
