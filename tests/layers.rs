//! The one-way house, checked: every top-level module of `src/` imports only the modules below
//! it (ARCHITECTURE.md's table), and only `sim` touches parry or rapier. The check reads the
//! source: every `crate::NAME` outside comments counts as an import of `NAME`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Each module and the modules it may import. Keep in step with ARCHITECTURE.md.
const ALLOWED: &[(&str, &[&str])] = &[
    ("base", &[]),
    ("robot", &["base"]),
    ("depth", &["base", "robot"]),
    ("stereo", &["base", "robot", "depth"]),
    ("io", &["base", "robot", "depth", "stereo"]),
    ("sim", &["base", "robot", "depth", "stereo"]),
    ("detect", &["base", "robot", "depth", "io"]),
    ("calib", &["base", "robot"]),
    ("plan", &["base", "robot", "depth", "sim", "calib"]),
    (
        "scenario",
        &[
            "base", "robot", "depth", "stereo", "io", "sim", "detect", "calib", "plan",
        ],
    ),
    (
        "report",
        &[
            "base", "robot", "depth", "stereo", "io", "sim", "detect", "calib", "plan", "scenario",
        ],
    ),
    (
        "cli",
        &[
            "base", "robot", "depth", "stereo", "io", "sim", "detect", "calib", "plan", "scenario",
            "report",
        ],
    ),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file belongs to (`src/sim/world.rs` -> `sim`, `src/depth.rs` -> `depth`).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel.components().next()?.as_os_str().to_str()?;
    let name = first.strip_suffix(".rs").unwrap_or(first);
    (name != "lib" && name != "main").then(|| name.to_string())
}

/// The `crate::NAME` references of one file's code (comments stripped).
fn imports(text: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    for line in text.lines() {
        let code = match line.find("//") {
            Some(i) => &line[..i],
            None => line,
        };
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            let tail = &rest[i + "crate::".len()..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                found.insert(name);
            }
            rest = tail;
        }
        // `use crate::{a, b}` groups.
        if let Some(i) = code.find("crate::{") {
            for part in code[i + "crate::{".len()..].split([',', '}']) {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    found.insert(name);
                }
            }
        }
    }
    found
}

fn source() -> (PathBuf, Vec<PathBuf>) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    (src, files)
}

#[test]
fn no_module_imports_a_module_above_it() {
    let allowed: BTreeMap<&str, BTreeSet<&str>> = ALLOWED
        .iter()
        .map(|(m, a)| (*m, a.iter().copied().collect()))
        .collect();
    let (src, files) = source();
    let mut violations = Vec::new();
    let mut seen_modules = BTreeSet::new();
    for f in &files {
        let Some(m) = module_of(&src, f) else {
            continue;
        };
        seen_modules.insert(m.clone());
        let Some(ok) = allowed.get(m.as_str()) else {
            violations.push(format!(
                "{}: module `{m}` is not in the layer table",
                f.display()
            ));
            continue;
        };
        for imp in imports(&std::fs::read_to_string(f).unwrap()) {
            if imp != m && !ok.contains(imp.as_str()) {
                violations.push(format!("{}: `{m}` imports `crate::{imp}`", f.display()));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
    // The table names every module, and the check saw them all (a renamed module cannot escape).
    let listed: BTreeSet<String> = allowed.keys().map(|s| s.to_string()).collect();
    assert_eq!(seen_modules, listed);
}

#[test]
fn the_checker_sees_an_upward_import() {
    let text =
        "use crate::robot::Robot;\nuse crate::{calib, sim::World};\n// crate::cli in a comment\n";
    let got: Vec<String> = imports(text).into_iter().collect();
    assert_eq!(got, ["calib", "robot", "sim"]);
}

#[test]
fn only_sim_touches_parry_or_rapier() {
    let (src, files) = source();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let uses = text
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .any(|l| l.contains("parry3d") || l.contains("rapier3d"));
        if uses {
            assert_eq!(
                module_of(&src, f).as_deref(),
                Some("sim"),
                "{} uses parry/rapier",
                f.display()
            );
        }
    }
}
