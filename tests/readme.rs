//! The README's walkthroughs are tests: every ```sh block runs, in order, against the built binary
//! in a temporary directory that holds the repository's `robots/`, `scenarios/` and `fixtures/`
//! (so its relative paths work and what it writes stays there). Each command must succeed; a line
//! `#=> TEXT` (on its own after a command, or trailing it) quotes what that command prints, and
//! every number in TEXT must be in its output to the digits the README prints (11.5 matches
//! 11.54; 1.852 matches only 1.852). A block after `<!-- readme-test: not run (WHY) -->` is
//! skipped, and says why. A README change that breaks an example, or a change of the program that
//! moves a quoted figure, fails here.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// One command of a block and the figures quoted for it.
struct Step {
    line: usize,
    command: String,
    quoted: Vec<String>,
}

/// The runnable blocks: each a list of steps, with the README line it starts on.
fn blocks(readme: &str) -> Vec<(usize, Vec<Step>)> {
    let mut out = Vec::new();
    let mut lines = readme.lines().enumerate().peekable();
    let mut skip_next = false;
    while let Some((i, l)) = lines.next() {
        if l.trim_start().starts_with("<!-- readme-test: not run") {
            assert!(
                l.contains('(') && l.contains(')'),
                "README line {}: a skipped block says why: <!-- readme-test: not run (WHY) -->",
                i + 1
            );
            skip_next = true;
            continue;
        }
        let fence = l.trim();
        if let Some(lang) = fence.strip_prefix("```") {
            // Shell examples are ```sh, so that none escapes the test under another name.
            assert!(
                !["bash", "shell", "console", "zsh"]
                    .iter()
                    .any(|s| lang.starts_with(s))
                    && (lang == "sh" || !lang.starts_with("sh")),
                "README line {}: write shell examples as ```sh (got ```{lang})",
                i + 1
            );
        }
        if fence != "```sh" {
            // The marker belongs to the block right after it, and to no other.
            assert!(
                !skip_next || fence.is_empty(),
                "README line {}: a readme-test marker must come right before a ```sh block",
                i + 1
            );
            continue;
        }
        let start = i + 1;
        let mut steps: Vec<Step> = Vec::new();
        let mut pending = String::new();
        let mut pending_line = 0;
        for (j, l) in lines.by_ref() {
            if l.trim() == "```" {
                break;
            }
            let t = l.trim();
            if let Some(q) = t.strip_prefix("#=>") {
                let s = steps.last_mut().expect("a quote follows a command");
                s.quoted.push(q.trim().to_string());
                continue;
            }
            if t.starts_with('#') || t.is_empty() {
                continue;
            }
            if pending.is_empty() {
                pending_line = j + 1;
            }
            let (code, quote) = match t.find("#=>") {
                Some(k) => (&t[..k], Some(t[k + 3..].trim().to_string())),
                None => (t.split(" # ").next().unwrap_or(t), None),
            };
            let code = code.trim_end();
            if let Some(c) = code.strip_suffix('\\') {
                pending.push_str(c.trim_end());
                pending.push(' ');
                if let Some(q) = quote {
                    steps.push(Step {
                        line: pending_line,
                        command: String::new(),
                        quoted: vec![q],
                    });
                }
                continue;
            }
            pending.push_str(code);
            let mut quoted = Vec::new();
            // A quote on a continued line's earlier part was parked in an empty step.
            if let Some(s) = steps.last() {
                if s.command.is_empty() {
                    quoted.extend(steps.pop().unwrap().quoted);
                }
            }
            quoted.extend(quote);
            steps.push(Step {
                line: pending_line,
                command: std::mem::take(&mut pending),
                quoted,
            });
        }
        if skip_next {
            skip_next = false;
            continue;
        }
        assert!(
            !steps.is_empty(),
            "README line {start}: an empty ```sh block"
        );
        out.push((start, steps));
    }
    out
}

/// The numbers in `text`, as printed (sign, digits, decimals, exponent): a number starts at a
/// digit or a minus sign before one, not after a letter, digit or point (`v2` and the second 4 of
/// `4x4` are not numbers; the 1.62 of `0.71-1.62` is, without a sign).
fn numbers(text: &str) -> Vec<String> {
    let b = text.as_bytes();
    let digit = |k: usize| k < b.len() && b[k].is_ascii_digit();
    let free = |k: usize| k == 0 || !(b[k - 1].is_ascii_alphanumeric() || b[k - 1] == b'.');
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let sign = b[i] == b'-' && digit(i + 1) && free(i);
        if !(sign || (digit(i) && free(i))) {
            i += 1;
            continue;
        }
        let s = i;
        i += usize::from(sign);
        while digit(i) {
            i += 1;
        }
        if i < b.len() && b[i] == b'.' && digit(i + 1) {
            i += 1;
            while digit(i) {
                i += 1;
            }
        }
        if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
            let k = i + 1 + usize::from(i + 1 < b.len() && b[i + 1] == b'-');
            if digit(k) {
                i = k;
                while digit(i) {
                    i += 1;
                }
            }
        }
        out.push(text[s..i].to_string());
    }
    out
}

/// Whether the printed number `got` shows as `want` at `want`'s digits (its decimals, or its
/// mantissa's in exponent form).
fn shows_as(got: &str, want: &str) -> bool {
    let (Ok(g), Ok(w)) = (got.parse::<f64>(), want.parse::<f64>()) else {
        return false;
    };
    let norm = |s: String| {
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            s.trim_start_matches('-').to_string()
        } else {
            s
        }
    };
    match want.split_once(['e', 'E']) {
        Some((m, _)) => {
            let d = m.split_once('.').map_or(0, |(_, d)| d.len());
            format!("{g:.d$e}") == format!("{w:.d$e}")
        }
        None => {
            // Printed to at least the quote's digits (a printed 0 is not a quoted 0.00).
            let d = want.split_once('.').map_or(0, |(_, d)| d.len());
            let dg = got.split_once('.').map_or(0, |(_, d)| d.len());
            dg >= d && norm(format!("{g:.d$}")) == norm(format!("{w:.d$}"))
        }
    }
}

fn link(from: &Path, to: &Path) {
    #[cfg(unix)]
    std::os::unix::fs::symlink(from, to).unwrap();
    #[cfg(not(unix))]
    {
        let _ = (from, to);
        panic!("the README test needs symlinks");
    }
}

#[test]
fn every_readme_example_runs_and_prints_what_the_readme_says() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let dir = common::tempdir("readme");
    for d in ["robots", "scenarios", "fixtures"] {
        link(&root.join(d), &dir.join(d));
    }
    let bin = env!("CARGO_BIN_EXE_handeye");
    let all = blocks(&readme);
    assert!(
        all.len() >= 6,
        "the README's runnable blocks: {}",
        all.len()
    );
    let mut quotes = 0;
    for (start, steps) in &all {
        for s in steps {
            assert!(
                s.command.starts_with("cargo run --release -- "),
                "README line {}: a runnable block holds handeye commands only (`cargo run --release -- ...`); \
                 mark the block `<!-- readme-test: not run (WHY) -->` otherwise: {}",
                s.line,
                s.command
            );
            let args = s.command.trim_start_matches("cargo run --release -- ");
            // sh has no pipefail: a pipeline's failure would pass unseen.
            assert!(
                !args.contains(" | ") && !args.contains("&&") && !args.contains(';'),
                "README line {}: one command per line, no pipelines: {}",
                s.line,
                s.command
            );
            let t0 = std::time::Instant::now();
            let out = Command::new("sh")
                .arg("-c")
                .arg(format!("\"$HANDEYE\" {args}"))
                .env("HANDEYE", bin)
                .env("NO_COLOR", "1")
                .current_dir(&dir)
                .output()
                .expect("sh runs");
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(
                out.status.success(),
                "README line {} (block at line {start}): `{}` exited {:?}:\n{text}",
                s.line,
                s.command,
                out.status.code()
            );
            eprintln!(
                "README line {}: {:.1} s: {}",
                s.line,
                t0.elapsed().as_secs_f64(),
                s.command
            );
            if args.starts_with("calibrate ") {
                free_parameters_are_sane(&dir, args, s.line);
            }
            // The quoted numbers, in their order, among the printed ones in theirs.
            let printed = numbers(&text);
            let mut at = 0;
            for q in &s.quoted {
                for want in numbers(q) {
                    quotes += 1;
                    match printed[at..].iter().position(|g| shows_as(g, &want)) {
                        Some(k) => at += k + 1,
                        None => panic!(
                            "README line {}: `{}` is quoted as printing {want} (\"{q}\") after the figures quoted \
                             before it, but prints:\n{text}",
                            s.line, s.command
                        ),
                    }
                }
            }
        }
    }
    assert!(
        quotes >= 10,
        "the README quotes {quotes} figures of its examples"
    );
}

/// A calibration of the README's: every free parameter with a finite uncertainty, every angle
/// within half a turn (no runaway gauge). Every README calibration names its `--out`, so each is
/// checked.
fn free_parameters_are_sane(dir: &Path, args: &str, line: usize) {
    let words: Vec<&str> = args.split_whitespace().collect();
    let out = words
        .iter()
        .position(|w| *w == "--out")
        .and_then(|k| words.get(k + 1))
        .unwrap_or_else(|| {
            panic!(
                "README line {line}: give the calibration an --out, so its parameters are checked"
            )
        });
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(out)).unwrap()).unwrap();
    let free = v["free"]
        .as_array()
        .expect("a result lists its free parameters");
    assert!(!free.is_empty(), "README line {line}: nothing free");
    for f in free {
        let name = f["name"].as_str().unwrap();
        let std = f["std"].as_f64();
        assert!(
            std.is_some_and(|s| s.is_finite()),
            "README line {line}: {name} is free without an uncertainty ({})",
            f["std"]
        );
        let angle = [".theta", ".alpha", ".roll", ".pitch", ".yaw"]
            .iter()
            .any(|a| name.contains(a));
        let value = f["value"].as_f64().unwrap();
        // No example prints an angle beyond 180 deg (a runaway gauge walks to 1e8 rad).
        assert!(
            !angle || value.abs() <= std::f64::consts::PI,
            "README line {line}: {name} = {value} rad, beyond half a turn"
        );
    }
}

#[test]
fn the_readme_parser_reads_continuations_quotes_and_skips() {
    let text = "intro\n```sh\n# a comment\ncargo run --release -- a \\\n    --b 1   #=> 11.5 mm\n#=> then 2.25\ncargo run --release -- c # not a quote 7\n```\n<!-- readme-test: not run (needs ROS) -->\n```sh\nros2 bag record\n```\n";
    let b = blocks(text);
    assert_eq!(b.len(), 1);
    let steps = &b[0].1;
    assert_eq!(steps.len(), 2);
    assert_eq!(steps[0].command, "cargo run --release -- a --b 1");
    assert_eq!(steps[0].quoted, ["11.5 mm", "then 2.25"]);
    assert_eq!(steps[1].command, "cargo run --release -- c");
    assert!(steps[1].quoted.is_empty());
    assert_eq!(
        numbers("at 0.71-1.62 m, r^-0.04, 3x, 4x4, 2.5e-12, v2, -7"),
        ["0.71", "1.62", "-0.04", "3", "4", "2.5e-12", "-7"]
    );
    assert!(shows_as("2.54e-12", "2.5e-12") && !shows_as("2.6e-12", "2.5e-12"));
    assert!(shows_as("-0.001", "0.00"));
    assert!(shows_as("11.54", "11.5") && !shows_as("11.64", "11.5"));
    assert!(!shows_as("0", "0.00") && shows_as("0.001", "0.00"));
    let misplaced = "<!-- readme-test: not run (why) -->\n```text\nx\n```\n```sh\ncargo run --release -- a\n```\n";
    assert!(std::panic::catch_unwind(|| blocks(misplaced)).is_err());
    assert!(shows_as("1.852", "1.852") && !shows_as("1.853", "1.852"));
    assert!(shows_as("-0.04", "-0.04") && !shows_as("0.04", "-0.04"));
}
