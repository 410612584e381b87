//! The one-way house, checked: every top-level module of `src/` imports only the modules below
//! it (ARCHITECTURE.md's table), the files of `src/scenario/` likewise among themselves, and only
//! `sim` touches parry or rapier; and no function of `src/` is over 150 lines. The check reads the
//! source: every `crate::NAME` outside comments counts as an import of `NAME`; in `scenario`, every
//! `super::NAME` or `crate::scenario::NAME` (and each item of a `super::{...}` group) as an import
//! of that file.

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
        // The binary's `cli` reaches the library as `handeye::`.
        let code = code.replace("handeye::", "crate::");
        let code = code.as_str();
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

/// The files of `src/scenario/`, bottom first, and the files each may import (only files above it
/// in this list: the table is one-way by construction, and the test checks that too). `mod` is
/// the spec (`Scenario`, `ScenarioError`, the file types re-exported from `file`): what a file
/// reaches as `super::Item`. Keep in step with ARCHITECTURE.md.
const SCENARIO: &[(&str, &[&str])] = &[
    ("stats", &[]),
    ("key", &[]),
    ("verdict", &["key"]),
    ("file", &[]),
    ("record", &[]),
    ("mod", &["file"]),
    ("export", &["mod"]),
    ("faults", &["mod", "record"]),
    ("metrics", &["mod", "record", "stats"]),
    ("run", &["mod", "record", "metrics", "faults"]),
    ("summary", &["key", "record", "stats", "verdict"]),
    ("baseline", &["stats", "key", "verdict", "summary"]),
    (
        "expect",
        &["mod", "stats", "key", "verdict", "summary", "baseline"],
    ),
    (
        "recorded",
        &[
            "mod", "file", "stats", "key", "verdict", "summary", "baseline",
        ],
    ),
    ("suite", &["mod", "run", "summary", "baseline", "expect"]),
    ("fit", &["mod", "key", "run", "summary", "expect", "suite"]),
    (
        "shard",
        &[
            "mod", "record", "run", "summary", "baseline", "recorded", "suite",
        ],
    ),
];

/// The identifier at the start of `s`.
fn ident(s: &str) -> String {
    s.trim_start()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

/// The files of `scenario` that a file of it imports (`files`: the submodules' names): each
/// `super::NAME` / `crate::scenario::NAME`, each item of a `super::{...}` group; a name that is not
/// a file (`super::Scenario`, `super::model_mismatch`) is `mod`'s. In `mod.rs` itself, each
/// `NAME::` of a file not preceded by `::` (`file::is_recorded`), the `mod NAME;` lines aside.
fn scenario_imports(text: &str, is_mod: bool, files: &BTreeSet<String>) -> BTreeSet<String> {
    let code: String = text
        .lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .filter(|l| {
            !(is_mod
                && l.trim_start()
                    .trim_start_matches("pub ")
                    .starts_with("mod "))
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut found = BTreeSet::new();
    let mut name_of = |n: String| {
        if n.is_empty() {
            return;
        }
        found.insert(if files.contains(&n) { n } else { "mod".into() });
    };
    for prefix in ["super::", "crate::scenario::"] {
        let mut rest = code.as_str();
        while let Some(i) = rest.find(prefix) {
            rest = &rest[i + prefix.len()..];
            if let Some(group) = rest.strip_prefix('{') {
                // The group's top-level items, nested groups skipped.
                let (mut depth, mut item) = (0usize, String::new());
                for c in group.chars() {
                    match c {
                        '{' => depth += 1,
                        '}' if depth == 0 => break,
                        '}' => depth -= 1,
                        ',' if depth == 0 => {
                            name_of(ident(&item));
                            item.clear();
                            continue;
                        }
                        _ => {}
                    }
                    if depth == 0 {
                        item.push(c);
                    }
                }
                name_of(ident(&item));
            } else {
                name_of(ident(rest));
            }
        }
    }
    if is_mod {
        found.clear();
        for f in files {
            let pat = format!("{f}::");
            let mut at = 0;
            while let Some(i) = code[at..].find(&pat) {
                let start = at + i;
                let before = code[..start].chars().last();
                if !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                    found.insert(f.clone());
                }
                at = start + pat.len();
            }
        }
    }
    found
}

#[test]
fn the_scenario_files_import_one_way() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/scenario");
    let mut on_disk: BTreeSet<String> = BTreeSet::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        assert!(
            !p.is_dir(),
            "{}: a nested module: extend the check",
            p.display()
        );
        if p.extension().is_some_and(|x| x == "rs") {
            on_disk.insert(p.file_stem().unwrap().to_str().unwrap().to_string());
        }
    }
    let listed: BTreeSet<String> = SCENARIO.iter().map(|(m, _)| m.to_string()).collect();
    assert_eq!(
        on_disk, listed,
        "the table names every file of src/scenario"
    );
    // One-way by construction: each file may import only files listed before it.
    for (i, (m, ok)) in SCENARIO.iter().enumerate() {
        for o in *ok {
            let j = SCENARIO.iter().position(|(n, _)| n == o);
            assert!(
                j.is_some_and(|j| j < i),
                "`{m}` may import `{o}`, which is not below it"
            );
        }
    }
    let files: BTreeSet<String> = listed.iter().filter(|m| *m != "mod").cloned().collect();
    let mut violations = Vec::new();
    for (m, ok) in SCENARIO {
        let text = std::fs::read_to_string(dir.join(format!("{m}.rs"))).unwrap();
        for imp in scenario_imports(&text, *m == "mod", &files) {
            if imp != *m && !ok.contains(&imp.as_str()) {
                violations.push(format!("src/scenario/{m}.rs imports `{imp}`"));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_scenario_checker_sees_groups_spec_items_and_mods_own_paths() {
    let files: BTreeSet<String> = ["run", "summary", "expect", "file"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let text = "use super::{\n    run::{self, Row},\n    Scenario,\n};\nlet x = crate::scenario::summary::Stat::of(v);\n// super::expect in a comment\n";
    let got: Vec<String> = scenario_imports(text, false, &files).into_iter().collect();
    assert_eq!(got, ["mod", "run", "summary"]);
    let text = "pub mod run;\npub use file::*;\nlet d = crate::detect::run::x();\nlet k = expect::judge();\n";
    let got: Vec<String> = scenario_imports(text, true, &files).into_iter().collect();
    assert_eq!(got, ["expect", "file"]);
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

/// The longest a function of `src/` may be, in lines from its `fn` line to its closing brace.
const MAX_FN_LINES: usize = 150;

/// The functions of `text` longer than `max` lines, as `(name, first line, lines)`: a line
/// `fn NAME` (after any indentation, `pub`/`pub(..)`, `const`, `unsafe`, `async`) opens one whose
/// signature ends on the first line ending in `{` (a declaration's in `;`, skipped; a one-line
/// function's in `}`, shorter than any limit), and the next line holding only the `fn` line's
/// indentation and `}` (rustfmt's layout) closes it.
fn long_functions(text: &str, max: usize) -> Vec<(String, usize, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let body = line.trim_start();
        let indent = &line[..line.len() - body.len()];
        let mut rest = body;
        for word in [
            "pub(crate) ",
            "pub(super) ",
            "pub ",
            "const ",
            "unsafe ",
            "async ",
        ] {
            rest = rest.strip_prefix(word).unwrap_or(rest);
        }
        let Some(name) = rest.strip_prefix("fn ").map(ident) else {
            continue;
        };
        let signature_end = lines[i..].iter().position(|l| {
            let l = l.trim_end();
            l.ends_with('{') || l.ends_with(';') || l.ends_with('}')
        });
        let Some(s) = signature_end else { continue };
        if name.is_empty() || !lines[i + s].trim_end().ends_with('{') {
            continue;
        }
        let close = format!("{indent}}}");
        if let Some(end) = lines[i..].iter().position(|l| *l == close) {
            if end + 1 > max {
                out.push((name, i + 1, end + 1));
            }
        }
    }
    out
}

#[test]
fn no_function_in_src_is_over_150_lines() {
    let (_, files) = source();
    let mut long = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).expect("source");
        for (name, line, n) in long_functions(&text, MAX_FN_LINES) {
            long.push(format!("{}:{line} {name}: {n} lines", f.display()));
        }
    }
    assert!(
        long.is_empty(),
        "functions over {MAX_FN_LINES} lines (split them into named steps):\n{}",
        long.join("\n")
    );
}

#[test]
fn the_length_checker_measures_from_fn_to_its_brace() {
    let body = "    let x = 1;\n".repeat(4);
    let text = format!(
        "/// doc\npub(crate) fn long() {{\n{body}}}\n\nfn declared();\n\nimpl A {{\n    pub fn short() {{\n    }}\n}}\n"
    );
    assert_eq!(long_functions(&text, 5), [("long".to_string(), 2, 6)]);
    assert!(long_functions(&text, 6).is_empty());
    // A declaration over several lines and a one-line function end at their own line, not at a
    // later method's brace.
    let text = format!(
        "trait T {{\n    fn spread(\n        a: u8,\n    ) -> u8;\n    fn one() {{}}\n    fn two() {{\n{body}    }}\n}}\n"
    );
    assert_eq!(long_functions(&text, 5), [("two".to_string(), 6, 6)]);
}
