//! `docs/equations.md` names, for each of the paper's equations, the items that implement
//! it. Every Rust path it names must still be defined somewhere in the workspace's sources,
//! so a rename or a removal fails here instead of leaving the table pointing at nothing.

use std::collections::BTreeSet;
use std::path::Path;

/// Every name the workspace defines: functions, types, traits, modules, constants, enum
/// variants and struct fields (by their declaration lines), and the crates' short names.
fn defined_names() -> BTreeSet<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut names: BTreeSet<String> = ["core", "policies", "explorers", "updaters", "tasks"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut stack: Vec<std::path::PathBuf> =
        ["core", "policies", "explorers", "updaters", "tasks", "src"]
            .iter()
            .map(|d| root.join(d).join("src"))
            .chain([root.join("src")])
            .collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let stem = path.file_stem().unwrap().to_string_lossy().to_string();
                names.insert(stem);
                let text = std::fs::read_to_string(&path).unwrap();
                for line in text.lines() {
                    collect_line(line.trim(), &mut names);
                }
            }
        }
    }
    names
}

/// The name a declaration line introduces, if it is one.
fn collect_line(line: &str, names: &mut BTreeSet<String>) {
    let line = line
        .trim_start_matches("pub(crate) ")
        .trim_start_matches("pub ");
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    for keyword in [
        "fn ", "struct ", "enum ", "trait ", "mod ", "const ", "type ", "static ",
    ] {
        if let Some(rest) = line.strip_prefix(keyword) {
            names.insert(ident(rest));
            return;
        }
    }
    // A struct field (`name: Type,`) or an enum variant (`Name,`, `Name {`, `Name(`).
    let head = ident(line);
    if head.is_empty() || head.len() == line.len() && !line.ends_with(',') {
        return;
    }
    let after = &line[head.len()..];
    if after.starts_with(':') && !after.starts_with("::")
        || after.starts_with(',')
        || after.starts_with(" {")
        || after.starts_with('(')
        || after.starts_with(" =")
    {
        names.insert(head);
    }
}

/// The Rust paths in backticks in the table's last column: `a::B::c`, `Type`, and
/// `Enum::{A, B}` (each variant).
fn named_paths(markdown: &str) -> Vec<Vec<String>> {
    let mut paths = Vec::new();
    for row in markdown.lines().filter(|l| l.starts_with("| ")) {
        let Some(cell) = row.trim_end_matches('|').rsplit('|').next() else {
            continue;
        };
        for (k, code) in cell.split('`').enumerate() {
            if k % 2 == 0 {
                continue;
            }
            let (base, group) = match code.split_once("::{") {
                Some((base, rest)) => (base, Some(rest.trim_end_matches('}'))),
                None => (code, None),
            };
            let is_path = base
                .chars()
                .all(|c| c.is_alphanumeric() || c == '_' || c == ':')
                && (base.contains("::") || base.starts_with(|c: char| c.is_uppercase()));
            if !is_path {
                continue;
            }
            let segments: Vec<String> = base.split("::").map(str::to_owned).collect();
            match group {
                None => paths.push(segments),
                Some(list) => {
                    for v in list.split(',') {
                        let mut p = segments.clone();
                        p.push(v.trim().to_owned());
                        paths.push(p);
                    }
                }
            }
        }
    }
    paths
}

#[test]
fn every_item_the_equations_table_names_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let markdown = std::fs::read_to_string(root.join("docs/equations.md")).unwrap();
    let names = defined_names();
    let paths = named_paths(&markdown);
    assert!(
        paths.len() > 40,
        "the table names only {} paths",
        paths.len()
    );
    let missing: Vec<String> = paths
        .iter()
        .filter(|p| p.iter().any(|s| !names.contains(s)))
        .map(|p| p.join("::"))
        .collect();
    assert!(
        missing.is_empty(),
        "docs/equations.md names items that do not exist: {missing:?}"
    );
}

#[test]
fn a_renamed_item_is_caught() {
    let names = defined_names();
    let paths = named_paths("| x | y | `policies::Dmp::step_renamed`, `tasks::cup::Cup::score` |");
    let missing: Vec<&Vec<String>> = paths
        .iter()
        .filter(|p| p.iter().any(|s| !names.contains(s)))
        .collect();
    assert_eq!(missing.len(), 1, "{paths:?}");
    assert_eq!(missing[0].last().unwrap(), "step_renamed");
}
