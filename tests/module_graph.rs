//! No import circle inside a crate: for every crate of the workspace, the `use crate::` and
//! `super::` paths of its modules (test modules left out) are read from the source, and between
//! the children of every module — the folders and files of `train/src`, the stages of
//! `register/src/pipeline`, … — the graph of who uses whom must have no cycle. A path to an
//! ancestor (a module using its parent's items) is not an edge.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A crate's modules by path (`""` the root, `"fit::trainer"`) and their source.
fn modules(src: &Path) -> BTreeMap<String, String> {
    fn walk(dir: &Path, src: &Path, out: &mut BTreeMap<String, String>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, src, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                let rel = p.strip_prefix(src).unwrap().with_extension("");
                let mut segs: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
                if matches!(segs.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    segs.pop();
                }
                out.insert(segs.join("::"), std::fs::read_to_string(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, src, &mut out);
    out
}

/// The source without line comments and without what follows the first `#[cfg(test)]`.
fn code(text: &str) -> String {
    let text = &text[..text.find("#[cfg(test)]").unwrap_or(text.len())];
    text.lines().map(|l| l.find("//").map_or(l, |i| &l[..i])).collect::<Vec<_>>().join("\n")
}

/// `a::{b, c::{d, self}}` → `a::b`, `a::c::d`, `a::c`.
fn expand(tree: &str) -> Vec<String> {
    let Some(open) = tree.find('{') else { return vec![tree.trim_end_matches("::self").to_string()] };
    let prefix = tree[..open].trim_end_matches("::");
    let inner = &tree[open + 1..tree.rfind('}').unwrap()];
    let (mut parts, mut depth, mut cur) = (Vec::new(), 0, String::new());
    for ch in inner.chars() {
        match ch {
            ',' if depth == 0 => parts.push(std::mem::take(&mut cur)),
            '{' | '}' => {
                depth += if ch == '{' { 1 } else { -1 };
                cur.push(ch)
            }
            _ => cur.push(ch),
        }
    }
    parts.push(cur);
    let join = |x: String| {
        if prefix.is_empty() {
            x
        } else if x == "self" {
            prefix.to_string()
        } else {
            format!("{prefix}::{x}")
        }
    };
    parts.into_iter().filter(|p| !p.is_empty()).flat_map(|p| expand(&p)).map(join).collect()
}

/// A `use` tree without whitespace and without its `as` renames.
fn without_aliases(tree: &str) -> String {
    let mut out = String::new();
    let mut tokens = tree.split_whitespace();
    while let Some(t) = tokens.next() {
        if t == "as" {
            // The alias's trailing punctuation (`,` `}`) stays.
            out.extend(tokens.next().unwrap_or("").chars().filter(|c| !(c.is_alphanumeric() || *c == '_')));
        } else {
            out.push_str(t);
        }
    }
    out
}

/// Every module path a module names, relative to the crate root (`super::` resolved).
fn named(module: &str, is_dir: bool, text: &str) -> Vec<Vec<String>> {
    let text = code(text);
    let mut paths = Vec::new();
    let here: Vec<&str> = if module.is_empty() { vec![] } else { module.split("::").collect() };
    // `super` of a file module is its folder; of a folder's mod.rs, the folder's parent.
    let parent =
        if is_dir || here.is_empty() { &here[..here.len().saturating_sub(1)] } else { &here[..here.len() - 1] };
    let resolve = |path: &str| -> Option<Vec<String>> {
        let segs: Vec<&str> = path.split("::").map(str::trim).filter(|s| !s.is_empty()).collect();
        match segs.first() {
            Some(&"crate") => Some(segs[1..].iter().map(|s| s.to_string()).collect()),
            Some(&"super") => {
                let ups = segs.iter().take_while(|s| **s == "super").count();
                let base = &parent[..parent.len().saturating_sub(ups - 1)];
                Some(base.iter().chain(&segs[ups..]).map(|s| s.to_string()).collect())
            }
            _ => None,
        }
    };
    // `use` statements (their trees expanded), then every other `crate::` / `super::` path.
    let mut rest = String::new();
    for stmt in text.split(';') {
        match stmt.find("use ") {
            Some(i)
                if stmt[..i].trim().trim_start_matches("pub(crate)").trim_start_matches("pub").trim().is_empty() =>
            {
                paths.extend(expand(&without_aliases(&stmt[i + 4..])).iter().filter_map(|p| resolve(p)));
            }
            _ => rest.push_str(stmt),
        }
    }
    let bytes = rest.as_bytes();
    for start in ["crate::", "super::"] {
        for (i, _) in rest.match_indices(start) {
            if i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b':') {
                continue;
            }
            let end =
                rest[i..].find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).map_or(rest.len(), |e| i + e);
            paths.extend(resolve(rest[i..end].trim_end_matches(':')));
        }
    }
    paths
}

/// The cycles (each as its modules in order) among the children of every module of a crate.
fn cycles(src: &Path) -> Vec<Vec<String>> {
    let mods = modules(src);
    let dirs: BTreeSet<String> = mods
        .keys()
        .filter(|m| {
            mods.keys().any(|o| {
                o.len() > m.len() && o.starts_with(m.as_str()) && (m.is_empty() || o[m.len()..].starts_with("::"))
            })
        })
        .cloned()
        .collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (m, text) in &mods {
        let me: Vec<&str> = if m.is_empty() { vec![] } else { m.split("::").collect() };
        for path in named(m, dirs.contains(m), text) {
            // The longest prefix of the path that is a module.
            let Some(k) = (0..=path.len()).rev().find(|&k| mods.contains_key(&path[..k].join("::"))) else { continue };
            let target = &path[..k];
            let common = me.iter().zip(target).take_while(|(a, b)| **a == b.as_str()).count();
            if common == me.len() || common == target.len() {
                continue; // itself, a child, or an ancestor
            }
            let from = me[..=common].join("::");
            edges.entry(from).or_default().insert(target[..=common].join("::"));
        }
    }
    // Depth-first search for back edges; each cycle reported once by its smallest module.
    let mut found: BTreeSet<Vec<String>> = BTreeSet::new();
    fn visit(
        v: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        stack: &mut Vec<String>,
        done: &mut BTreeSet<String>,
        found: &mut BTreeSet<Vec<String>>,
    ) {
        if let Some(i) = stack.iter().position(|s| s == v) {
            let mut cycle = stack[i..].to_vec();
            let min = (0..cycle.len()).min_by_key(|&j| &cycle[j]).unwrap();
            cycle.rotate_left(min);
            found.insert(cycle);
            return;
        }
        if !done.insert(v.to_string()) {
            return;
        }
        stack.push(v.to_string());
        for w in edges.get(v).into_iter().flatten() {
            visit(w, edges, stack, done, found);
        }
        stack.pop();
    }
    let mut done = BTreeSet::new();
    for v in edges.keys() {
        visit(v, &edges, &mut Vec::new(), &mut done, &mut found);
    }
    found.into_iter().collect()
}

#[test]
fn no_crate_has_an_import_circle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let crates = ["geometry", "data", "register", "models", "train", "readers", "commands", "fuzz", "."];
    let mut report = Vec::new();
    for c in crates {
        let src = root.join(c).join("src");
        assert!(src.is_dir(), "{} is missing", src.display());
        for cycle in cycles(&src) {
            report.push(format!("{c}/src: {} → {}", cycle.join(" → "), cycle[0]));
        }
    }
    assert!(report.is_empty(), "import circles:\n{}", report.join("\n"));
}

/// The check finds what it is for: a circle between two folders through a `use` tree, one
/// through `super::` between two files, and none where a file uses only its folder's parent.
#[test]
fn the_check_finds_circles() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let write = |p: &str, t: &str| {
        let p = src.join(p);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, t).unwrap();
    };
    write("lib.rs", "pub mod a;\npub mod b;\npub fn helper() {}\n");
    write("a/mod.rs", "pub mod x;\npub mod y;\n");
    write("a/x.rs", "use crate::b::{self, z::{Z, W as V}};\nuse super::y::Y;\npub struct X;\n");
    write("a/y.rs", "pub struct Y;\npub fn f() -> super::x::X { crate::helper(); super::x::X }\n");
    write("b/mod.rs", "pub mod z;\n");
    write(
        "b/z.rs",
        "// crate::a::x is named only in a comment\npub struct Z;\npub struct W;\n#[cfg(test)]\nmod tests { use crate::a::x::X; }\n",
    );
    assert_eq!(cycles(src), vec![vec!["a::x".to_string(), "a::y".to_string()]]);
    write("b/z.rs", "pub struct Z;\npub struct W;\npub fn g() { let _ = crate::a::y::f(); }\n");
    assert_eq!(cycles(src), vec![vec!["a".to_string(), "b".to_string()], vec!["a::x".to_string(), "a::y".to_string()]]);
}
