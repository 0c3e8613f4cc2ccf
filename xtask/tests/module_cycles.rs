//! No crate of the workspace has an import cycle between its modules: for every crate under
//! `crates/` and `xtask/`, the graph whose nodes are the crate's modules (one per source
//! file, the crate root left out: it declares the others and re-exports them) and whose
//! edges are the `crate::` paths each module's code names (outside comments and strings;
//! an edge goes to the longest module path the path starts with, or to that module's
//! enclosing module) has no cycle. A module and the modules declared inside it count as one
//! (a parent may name its children and a child its parent).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The source files under `src`, by module path (`a::b` for `src/a/b.rs` or `src/a/b/mod.rs`),
/// the crate root (`lib.rs`, `main.rs`) as the empty path.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(src).unwrap().with_extension("");
            let mut parts: Vec<String> = rel
                .iter()
                .map(|p| p.to_string_lossy().to_string())
                .collect();
            if parts.last().is_some_and(|l| l == "mod") {
                parts.pop();
            }
            if parts.len() == 1 && (parts[0] == "lib" || parts[0] == "main") {
                parts.clear();
            }
            out.insert(parts.join("::"), path);
        }
    }
    out
}

/// `source` without comments, string and char literals (their insides become spaces).
fn code_only(source: &str) -> String {
    let chars: Vec<char> = source.chars().collect();
    let mut out = String::with_capacity(source.len());
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            i += 2;
            while i + 1 < chars.len() && !(chars[i] == '*' && chars[i + 1] == '/') {
                i += 1;
            }
            i += 2;
        } else if c == '"' || (c == 'r' && next == Some('"')) {
            i += if c == 'r' { 2 } else { 1 };
            while i < chars.len() && chars[i] != '"' {
                if chars[i] == '\\' && c == '"' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

/// Every `crate::a::b` path in `code`, `use crate::{a, b::c}` groups expanded (an item of a
/// group counts by its first segment).
fn crate_paths(code: &str) -> Vec<Vec<String>> {
    let chars: Vec<char> = code.chars().collect();
    let word = |c: char| c.is_alphanumeric() || c == '_';
    let segment = |at: usize| -> String { chars[at..].iter().take_while(|&&c| word(c)).collect() };
    let key: Vec<char> = "crate::".chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i + key.len() <= chars.len() {
        if chars[i..i + key.len()] != key[..]
            || (i > 0 && (word(chars[i - 1]) || chars[i - 1] == '$'))
        {
            i += 1;
            continue;
        }
        i += key.len();
        let mut path = Vec::new();
        loop {
            if chars.get(i) == Some(&'{') {
                // A group: the first segment of each item, at depth one.
                let (mut depth, mut at_item) = (0, true);
                while i < chars.len() {
                    match chars[i] {
                        '{' => {
                            depth += 1;
                            at_item = depth == 1;
                        }
                        '}' => depth -= 1,
                        ',' if depth == 1 => at_item = true,
                        c if at_item && word(c) => {
                            let item = segment(i);
                            i += item.chars().count();
                            if item != "self" {
                                let mut p = path.clone();
                                p.push(item);
                                out.push(p);
                            }
                            at_item = false;
                            continue;
                        }
                        _ => {}
                    }
                    if depth == 0 {
                        break;
                    }
                    i += 1;
                }
                break;
            }
            let seg = segment(i);
            if seg.is_empty() {
                out.push(path);
                break;
            }
            i += seg.chars().count();
            path.push(seg);
            if chars.get(i) == Some(&':') && chars.get(i + 1) == Some(&':') {
                i += 2;
            } else {
                out.push(path);
                break;
            }
        }
    }
    out
}

/// The top module of `path` among `modules`: its first segment (a module and its children
/// are one node).
fn top(path: &[String], modules: &BTreeMap<String, PathBuf>) -> Option<String> {
    let first = path.first()?;
    modules.contains_key(first.as_str()).then(|| first.clone())
}

/// A cycle in `edges`, as the list of its nodes, if there is one.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        stack.push(node.to_string());
        for next in edges.get(node).into_iter().flatten() {
            match state.get(next.as_str()).copied().unwrap_or(0) {
                0 => {
                    if let Some(cycle) = visit(next, edges, state, stack) {
                        return Some(cycle);
                    }
                }
                1 => {
                    let at = stack.iter().position(|n| n == next).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in edges.keys() {
        if state.get(node.as_str()).copied().unwrap_or(0) == 0
            && let Some(cycle) = visit(node, edges, &mut state, &mut Vec::new())
        {
            return Some(cycle);
        }
    }
    None
}

/// The module graph of the crate whose sources are in `src`.
fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let modules = modules(src);
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (module, path) in &modules {
        if module.is_empty() {
            continue;
        }
        let from = module.split("::").next().unwrap().to_string();
        let code = code_only(&std::fs::read_to_string(path).unwrap());
        for p in crate_paths(&code) {
            if let Some(to) = top(&p, &modules)
                && to != from
            {
                edges.entry(from.clone()).or_default().insert(to);
            }
        }
        edges.entry(from).or_default();
    }
    edges
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

#[test]
fn no_crate_has_an_import_cycle_between_its_modules() {
    let root = workspace();
    let mut crates: Vec<PathBuf> = std::fs::read_dir(root.join("crates"))
        .unwrap()
        .flatten()
        .map(|e| e.path().join("src"))
        .filter(|p| p.is_dir())
        .collect();
    crates.push(root.join("xtask/src"));
    crates.sort();
    let mut cycles = Vec::new();
    for src in &crates {
        if let Some(cycle) = find_cycle(&graph(src)) {
            cycles.push(format!("{}: {}", src.display(), cycle.join(" -> ")));
        }
    }
    assert!(cycles.is_empty(), "import cycles:\n{}", cycles.join("\n"));
}

#[test]
fn the_check_sees_a_cycle_and_reads_paths_as_rust_writes_them() {
    let tmp = std::env::temp_dir().join(format!("module-cycles-{}", std::process::id()));
    let src = tmp.join("src");
    std::fs::create_dir_all(src.join("b")).unwrap();
    std::fs::write(src.join("lib.rs"), "mod a; mod b;").unwrap();
    std::fs::write(
        src.join("a.rs"),
        "// crate::c is a comment\nuse crate::{b::{self, x}, a};\nconst S: &str = \"crate::c\";",
    )
    .unwrap();
    std::fs::write(src.join("b/mod.rs"), "mod inner;").unwrap();
    std::fs::write(src.join("b/inner.rs"), "fn f() { crate::a::g() }").unwrap();
    let edges = graph(&src);
    assert_eq!(edges["a"], BTreeSet::from(["b".to_string()]));
    assert_eq!(
        find_cycle(&edges),
        Some(vec!["a".into(), "b".into(), "a".into()])
    );
    std::fs::write(src.join("b/inner.rs"), "fn f() {}").unwrap();
    assert_eq!(find_cycle(&graph(&src)), None);
    std::fs::remove_dir_all(&tmp).unwrap();
}
