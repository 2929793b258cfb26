//! Dependency hygiene, checked on every test run: each crate of the workspace uses every crate it
//! declares (a dependency's library name appears in its sources: `src/`, `tests/`, `benches/`),
//! and the build holds one version of the PNG encoder (geometry's and image's).

use std::path::Path;

fn sources(dir: &Path, out: &mut String) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push_str(&std::fs::read_to_string(&p).unwrap());
        }
    }
}

fn used(text: &str, name: &str) -> bool {
    let bytes = text.as_bytes();
    text.match_indices(name).any(|(i, _)| {
        let ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
        let before = i == 0 || !ident(bytes[i - 1]);
        let after = bytes.get(i + name.len()).is_none_or(|&b| !ident(b));
        before && after
    })
}

#[test]
fn every_declared_dependency_is_used() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let workspace: toml::Table = std::fs::read_to_string(root.join("Cargo.toml")).unwrap().parse().unwrap();
    let members = workspace["workspace"]["members"].as_array().unwrap().iter().map(|m| m.as_str().unwrap());
    let mut unused = Vec::new();
    for member in std::iter::once(".").chain(members) {
        let dir = root.join(member);
        let manifest: toml::Table = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap().parse().unwrap();
        let mut text = String::new();
        for sub in ["src", "tests", "benches", "examples"] {
            sources(&dir.join(sub), &mut text);
        }
        if member == "." {
            // The root's sources without the members' folders (they are read as members).
            text.clear();
            for sub in ["src", "tests"] {
                sources(&root.join(sub), &mut text);
            }
        }
        for section in ["dependencies", "dev-dependencies"] {
            let Some(deps) = manifest.get(section).and_then(|d| d.as_table()) else { continue };
            for name in deps.keys() {
                let ident = name.replace('-', "_");
                if !used(&text, &ident) {
                    unused.push(format!("{member}: [{section}] {name}"));
                }
            }
        }
    }
    assert!(unused.is_empty(), "declared but not used: {unused:?}");
}

#[test]
fn the_build_holds_one_png_encoder() {
    let lock = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.lock")).unwrap();
    let versions: Vec<&str> = lock
        .split("[[package]]")
        .filter(|p| p.contains("\nname = \"png\"\n"))
        .filter_map(|p| p.lines().find_map(|l| l.strip_prefix("version = ")))
        .collect();
    assert_eq!(versions.len(), 1, "png versions in Cargo.lock: {versions:?}");
}
