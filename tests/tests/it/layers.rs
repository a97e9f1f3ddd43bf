//! The shape of the engine and the coordinator, checked from their sources (ARCHITECTURE.md's layer tables): no
//! module imports one of a higher layer, no two modules import each other (directly or around a circle); the
//! engine's genome, search and evaluation modules never take the whole `RunConfig`, and the engine depends on
//! nothing that does I/O for it (no async runtime, gRPC, HTTP, command line, terminal or plotting) and writes no
//! file or terminal itself. The crate boundary keeps the engine from reaching into the coordinator.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The engine's layers, lowest first: a module (a file, named by its path under `src/` without `.rs`, `mod.rs` as
/// its folder) may use modules of its own layer or lower ones. A prefix names a folder and everything in it.
const ENGINE_LAYERS: &[&[&str]] = &[
    &["eval", "seeds", "history", "invalid", "cmaes"],
    &["genome"],
    &["population"],
    &["search"],
    &["tune", "teacher", "finish/pick", "finish/validate"],
    &["config"],
    &["config/presets", "config/layers"],
    &["finish"],
    &["checkpoint", "progress"],
    &["run"],
    &["dispatch"],
    &["lib"],
];

/// The coordinator's layers, lowest first, as [`ENGINE_LAYERS`].
const COORDINATOR_LAYERS: &[&[&str]] = &[
    &["console"],
    &["output", "export", "service"],
    &["embedded", "distributed"],
    &["placement", "progress", "web"],
    &["session"],
    &["cli"],
    &["lib", "main"],
];

/// Modules that must get their settings as sections, never as the whole configuration.
const SECTION_ONLY: &[&str] = &["genome", "search", "eval"];

/// Crates the engine must not depend on.
const FORBIDDEN_CRATES: &[&str] = &["tokio", "tonic", "axum", "hyper", "clap", "indicatif", "plotters"];

/// Calls the engine's sources must not make.
const FORBIDDEN_CALLS: &[&str] = &[
    "std::fs",
    "println!",
    "eprintln!",
    "print!(",
    "eprint!(",
    "std::net",
    "std::process",
];

/// The engine's crate.
fn engine() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../coordinator/engine")
}

/// The coordinator's crate.
fn coordinator() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../coordinator")
}

/// Every source file of the crate at `root`, by module name.
fn modules(root: &Path) -> BTreeMap<String, String> {
    fn walk(dir: &Path, root: &Path, out: &mut BTreeMap<String, String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, root, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(root).unwrap().with_extension("");
                let mut name = rel.to_string_lossy().replace('\\', "/");
                if let Some(folder) = name.strip_suffix("/mod") {
                    name = folder.to_string();
                }
                out.insert(name, std::fs::read_to_string(&path).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    let src = root.join("src");
    walk(&src, &src, &mut out);
    assert!(out.len() > 5, "{} has only {} source files", src.display(), out.len());
    out
}

/// The code of a source file: comments and the unit tests removed.
fn code(text: &str) -> String {
    let text = match text.find("#[cfg(test)]") {
        Some(i) => &text[..i],
        None => text,
    };
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The modules `name` uses: every `crate::a::b…` path and `super::` path in its code, resolved to the longest
/// module that exists (an item's path names its module).
fn uses(name: &str, text: &str, all: &BTreeMap<String, String>) -> BTreeSet<String> {
    let code = code(text);
    let mut out = BTreeSet::new();
    let parent = |m: &str| m.rsplit_once('/').map_or(String::new(), |(p, _)| p.to_string());
    // The module `super` means in this file: the parent of its module (a folder's mod.rs is the folder).
    let sup = parent(name);
    let mut paths: Vec<String> = Vec::new();
    for (prefix, base) in [("crate::", String::new()), ("super::", sup)] {
        let mut rest = code.as_str();
        while let Some(i) = rest.find(prefix) {
            let before = rest[..i].chars().last();
            rest = &rest[i + prefix.len()..];
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let segs: Vec<&str> = rest
                .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                .next()
                .unwrap_or("")
                .split("::")
                .filter(|s| !s.is_empty())
                .collect();
            let mut path = base.clone();
            let mut best = None;
            for s in segs {
                path = if path.is_empty() {
                    s.to_string()
                } else {
                    format!("{path}/{s}")
                };
                if all.contains_key(&path) {
                    best = Some(path.clone());
                }
            }
            // `crate::{a, b}` and `super::{…}` groups: each listed name.
            if let Some(b) = best {
                paths.push(b);
            } else if rest.starts_with('{') {
                let group = &rest[1..rest.find('}').unwrap_or(1)];
                for item in group.split(',') {
                    let first = item.trim().split("::").next().unwrap_or("").trim();
                    let path = if base.is_empty() {
                        first.to_string()
                    } else {
                        format!("{base}/{first}")
                    };
                    if all.contains_key(&path) {
                        paths.push(path);
                    } else if !base.is_empty() {
                        paths.push(base.clone());
                    }
                }
            } else if !base.is_empty() {
                paths.push(base.clone());
            }
        }
    }
    for p in paths {
        if p != name && !p.is_empty() {
            out.insert(p);
        }
    }
    out
}

/// The layer of module `name` in `layers`: the layer of its longest listed prefix.
fn layer(layers: &[&[&str]], name: &str) -> usize {
    let mut best: Option<(usize, usize)> = None;
    for (i, layer) in layers.iter().enumerate() {
        for p in *layer {
            let matches = name == *p || name.starts_with(&format!("{p}/"));
            if matches && best.is_none_or(|(len, _)| p.len() > len) {
                best = Some((p.len(), i));
            }
        }
    }
    best.unwrap_or_else(|| panic!("module {name} is in no layer of LAYERS: add it"))
        .1
}

/// The import graph of the crate at `root`, checked against `layers` (see the module doc).
fn check_layers(root: &Path, layers: &[&[&str]]) -> BTreeMap<String, BTreeSet<String>> {
    let layer = |name: &str| layer(layers, name);
    let all = modules(root);
    let graph: BTreeMap<String, BTreeSet<String>> = all
        .iter()
        .map(|(name, text)| (name.clone(), uses(name, text, &all)))
        .collect();
    let mut upward = Vec::new();
    for (from, tos) in &graph {
        for to in tos {
            if layer(to) > layer(from) {
                upward.push(format!(
                    "{from} (layer {}) uses {to} (layer {})",
                    layer(from),
                    layer(to)
                ));
            }
        }
    }
    assert!(upward.is_empty(), "imports that run up:\n{}", upward.join("\n"));
    // Depth-first search for a circle.
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(1) => {
                let i = stack.iter().position(|s| s == n).unwrap();
                let mut circle = stack[i..].to_vec();
                circle.push(n.to_string());
                return Some(circle);
            }
            Some(2) => return None,
            _ => {}
        }
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, graph, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if let Some(circle) = visit(n, &graph, &mut state, &mut Vec::new()) {
            panic!("a circle of imports: {}", circle.join(" → "));
        }
    }
    graph
}

#[test]
fn no_engine_module_uses_a_higher_layer_and_there_is_no_circle() {
    let graph = check_layers(&engine(), ENGINE_LAYERS);
    // The graph is not empty: the check sees the imports it is about.
    assert!(graph["run"].contains("search"), "{:?}", graph["run"]);
    assert!(
        graph["genome/tree_genome"].contains("genome"),
        "{:?}",
        graph["genome/tree_genome"]
    );
}

#[test]
fn no_coordinator_module_uses_a_higher_layer_and_there_is_no_circle() {
    let graph = check_layers(&coordinator(), COORDINATOR_LAYERS);
    assert!(graph["session"].contains("output/report"), "{:?}", graph["session"]);
}

#[test]
fn genomes_searches_and_evaluation_take_their_sections_not_the_run_config() {
    let offending: Vec<String> = modules(&engine())
        .iter()
        .filter(|(name, _)| {
            SECTION_ONLY
                .iter()
                .any(|p| *name == p || name.starts_with(&format!("{p}/")))
        })
        .filter(|(_, text)| code(text).contains("RunConfig"))
        .map(|(name, _)| name.clone())
        .collect();
    assert!(offending.is_empty(), "these take the whole RunConfig: {offending:?}");
}

#[test]
fn the_engine_does_no_io_of_its_own() {
    let mut found = Vec::new();
    for (name, text) in modules(&engine()) {
        for call in FORBIDDEN_CALLS {
            if code(&text).contains(call) {
                found.push(format!("{name}: {call}"));
            }
        }
    }
    assert!(found.is_empty(), "{found:?}");
    let manifest = std::fs::read_to_string(engine().join("Cargo.toml")).unwrap();
    let deps: toml::Table = toml::from_str::<toml::Table>(&manifest).unwrap()["dependencies"]
        .as_table()
        .unwrap()
        .clone();
    for name in FORBIDDEN_CRATES {
        assert!(!deps.contains_key(*name), "gprl-engine depends on {name}");
    }
    // Nor through a dependency of ours: the engine's own (path) dependencies are the core only.
    assert_eq!(
        deps.iter()
            .filter(|(_, v)| v.get("workspace").is_some() && v.get("path").is_none())
            .map(|(k, _)| k.as_str())
            .filter(|k| k.starts_with("gprl"))
            .collect::<Vec<_>>(),
        ["gprl-core"]
    );
}
