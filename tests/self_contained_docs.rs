//! The repository stands on its own: README, docs, code comments and tests cite only
//! files inside it (no `../shared`, no spec or validation file kept beside it), every
//! cited `docs/PHYSICS.md §N` or `docs/VALIDATION.md §N` section exists, and module docs
//! carry no tracker numbers ("issue 6"), which mean nothing to a reader of the code.

use std::path::{Path, PathBuf};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            files(&path, out);
        } else if matches!(
            path.extension().and_then(|e| e.to_str()),
            Some("rs" | "wgsl" | "md" | "sh" | "json" | "py" | "in")
        ) {
            out.push(path);
        }
    }
}

fn sections(doc: &str) -> Vec<u32> {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(doc)).unwrap();
    text.lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|l| l.split('.').next()?.trim().parse().ok())
        .collect()
}

#[test]
fn docs_and_comments_cite_only_what_the_repository_holds() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut all = vec![root.join("README.md")];
    for dir in ["src", "shaders", "tests", "docs", "benches", "configs"] {
        files(&root.join(dir), &mut all);
    }
    let physics = sections("docs/PHYSICS.md");
    let validation = sections("docs/VALIDATION.md");
    let this_file = root.join("tests/self_contained_docs.rs");
    let mut problems = Vec::new();
    for path in all.iter().filter(|p| **p != this_file) {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let name = path.strip_prefix(root).unwrap().display().to_string();
        for (k, line) in text.lines().enumerate() {
            let at = format!("{name}:{}", k + 1);
            if line.contains("../shared") || line.contains("SPEC.md") {
                problems.push(format!("{at}: cites a file outside the repository: {line}"));
            }
            for (doc, known) in [
                ("docs/PHYSICS.md §", &physics),
                ("docs/VALIDATION.md §", &validation),
            ] {
                for cite in line.split(doc).skip(1) {
                    let n: String = cite.chars().take_while(|c| c.is_ascii_digit()).collect();
                    if !n.parse().is_ok_and(|n: u32| known.contains(&n)) {
                        problems.push(format!("{at}: {doc}{n} does not exist"));
                    }
                }
            }
            let comment = line.trim_start().starts_with("//");
            let lower = line.to_lowercase();
            if comment
                && lower
                    .split("issue ")
                    .skip(1)
                    .any(|rest| rest.starts_with(|c: char| c.is_ascii_digit()))
            {
                problems.push(format!("{at}: a tracker number in a comment: {line}"));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
