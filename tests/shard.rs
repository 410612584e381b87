//! `handeye suite --shard I/N` and `handeye merge`: the shards of a suite, merged, give what one
//! run gives (tables, JSON, JUnit and exit code, to the digit; only the wall times differ), and a
//! merge of shards that do not make up one suite is refused with the reason.

mod common;

use common::{handeye, masked, tempdir, without_times};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

/// Two small simulated scenarios (the distractor worlds, about 0.1 s a seed) and the recorded
/// suite: seven units of work on three seeds.
const FILES: &[&str] = &[
    "scenarios/robonaut_distractor.json",
    "scenarios/robonaut_distractor_same_radius.json",
    "scenarios/tiago_head_camera.json",
];

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(p: &Path) -> Value {
    without_times(serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap())
}

/// JUnit without its `time="..."` attributes.
fn junit(p: &Path) -> String {
    let text = std::fs::read_to_string(p).unwrap();
    let mut out = String::new();
    let mut rest = text.as_str();
    while let Some(i) = rest.find(" time=\"") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 7..];
        rest = &after[after.find('"').unwrap() + 1..];
    }
    out + rest
}

/// `handeye suite --seeds 1-3 --shard I/3` for I = 1..3, into `d`; the shards' paths.
fn shards(d: &Path, extra: &[&str]) -> Vec<PathBuf> {
    (1..=3)
        .map(|i| {
            let p = d.join(format!("shard{i}.json"));
            let shard = format!("{i}/3");
            let mut args = vec!["suite", "-q", "--seeds", "1-3", "--shard", &shard];
            args.extend_from_slice(extra);
            args.extend_from_slice(&["--json", s(&p)]);
            args.extend_from_slice(FILES);
            let out = handeye(&args);
            assert!(
                out.status.success(),
                "shard {i}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let said = String::from_utf8_lossy(&out.stdout);
            assert!(said.contains(&format!("shard {i}/3:")), "{said}");
            p
        })
        .collect()
}

#[test]
fn merged_shards_give_what_one_run_gives() {
    let d = tempdir("equal");
    let (one_json, one_xml) = (d.join("one.json"), d.join("one.xml"));
    let mut args = vec!["suite", "-q", "--seeds", "1-3", "--allow-unjudged"];
    args.extend_from_slice(&["--json", s(&one_json), "--junit", s(&one_xml)]);
    args.extend_from_slice(FILES);
    let one = handeye(&args);
    assert!(
        one.status.code().is_some_and(|c| c < 2),
        "{}",
        String::from_utf8_lossy(&one.stderr)
    );
    let parts = shards(&d, &[]);
    // Seven units over three shards: 3, 2 and 2, a scenario's seeds spread over them.
    let units: Vec<usize> = parts
        .iter()
        .map(|p| {
            let v: Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            v["seeds"].as_array().unwrap().len() + v["recorded"].as_array().unwrap().len()
        })
        .collect();
    assert_eq!(units, [3, 2, 2]);
    let (m_json, m_xml) = (d.join("merged.json"), d.join("merged.xml"));
    let mut args = vec!["merge", "--allow-unjudged"];
    args.extend_from_slice(&["--json", s(&m_json), "--junit", s(&m_xml)]);
    // In any order.
    args.extend(parts.iter().rev().map(|p| s(p)));
    let merged = handeye(&args);
    assert_eq!(
        merged.status.code(),
        one.status.code(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    let a = json(&one_json);
    assert_eq!(a["scenarios"].as_array().unwrap().len(), 2);
    assert_eq!(a["recorded"].as_array().unwrap().len(), 1);
    assert!(a["scenarios"][0]["checks"].as_array().unwrap().len() > 5);
    assert_eq!(json(&m_json), a);
    assert_eq!(junit(&m_xml), junit(&one_xml));
    // The tables, line by line, the wall time in each heading (`(3 seeds: 1-3; 1.2 s)`) masked.
    let (t1, tm) = (
        masked(&String::from_utf8_lossy(&one.stdout)),
        masked(&String::from_utf8_lossy(&merged.stdout)),
    );
    let (t1, tm): (Vec<&str>, Vec<&str>) = (t1.lines().collect(), tm.lines().collect());
    assert!(t1.len() > 50 && t1.contains(&"## robonaut_distractor (3 seeds: 1-3; time)"));
    assert_eq!(tm.len(), t1.len());
    for (a, b) in tm.iter().zip(&t1) {
        assert_eq!(a, b);
    }
    // The verdict's lines (the single run also notes that --seeds leaves the recorded suite be).
    let verdict = |o: &Output| -> Vec<String> {
        String::from_utf8_lossy(&o.stderr)
            .lines()
            .filter(|l| !l.starts_with("note:"))
            .map(String::from)
            .collect()
    };
    assert_eq!(verdict(&merged), verdict(&one));
}

fn refused(args: &[&str], why: &str) {
    let out = handeye(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(why), "{args:?}: `{err}` does not say `{why}`");
}

#[test]
fn a_merge_of_shards_that_are_not_one_suite_is_refused() {
    let d = tempdir("refused");
    let parts = shards(&d, &[]);
    let [a, b, c] = [s(&parts[0]), s(&parts[1]), s(&parts[2])];
    refused(&["merge", a, b], "shard(s) 3/3 missing");
    refused(&["merge", a, b, c, b], "shard 2/3 is given twice");
    // A shard of other seeds.
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    let p = other.join("shard3.json");
    let mut args = vec!["suite", "-q", "--seeds", "4-6", "--shard", "3/3"];
    args.extend_from_slice(&["--json", s(&p)]);
    args.extend_from_slice(FILES);
    assert!(handeye(&args).status.success());
    refused(&["merge", a, b, s(&p)], "is not of the same suite");
    // A shard cut short: its last report gone.
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(c).unwrap()).unwrap();
    v["seeds"].as_array_mut().unwrap().pop();
    let cut = d.join("cut.json");
    std::fs::write(&cut, v.to_string()).unwrap();
    refused(&["merge", a, b, s(&cut)], "incomplete");
    // Not a shard's file.
    refused(
        &["merge", a, b, "scenarios/baselines/robonaut_ideal.json"],
        "robonaut_ideal.json",
    );
    // Bad arguments.
    refused(
        &["suite", "-q", "--shard", "1/2", FILES[0]],
        "give --json FILE",
    );
    refused(&["suite", "-q", "--shard", "0/2", FILES[0]], "1 <= I <= N");
    let j = d.join("x.json");
    refused(
        &[
            "suite",
            "-q",
            "--shard",
            "1/2",
            "--json",
            s(&j),
            "--update-baseline",
            FILES[0],
        ],
        "a shard judges nothing",
    );
}
