//! What the integration tests share: running the real binary, scratch directories, and the checks
//! on its exit status and output.

// Each test crate includes this module and uses a different part of it.
#![allow(dead_code)]

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

/// A path inside the repository.
pub fn root(p: &str) -> String {
    format!("{}/{p}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs `handeye` with `args` from the repository root.
pub fn handeye(args: &[&str]) -> Output {
    command(args).output().expect("the binary runs")
}

/// [`handeye`] on `threads` worker threads.
pub fn handeye_on_threads(args: &[&str], threads: &str) -> Output {
    command(args)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("the binary runs")
}

/// The binary with `args`, run from the repository root. The rendered head's frames are cached
/// for the test run (`HANDEYE_FRAME_CACHE` in cargo's scratch directory for tests): the suite runs
/// many times on the same frames, and a cached frame is the frame itself (its key is every input
/// and the executable; `tests/stereo_world.rs` checks a cached run equals a fresh one).
fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_handeye"));
    c.args(args).current_dir(env!("CARGO_MANIFEST_DIR")).env(
        "HANDEYE_FRAME_CACHE",
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("frame-cache"),
    );
    c
}

/// An empty scratch directory, named after the test crate, `name` and this process.
pub fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "handeye-{}-{name}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The run succeeded (its exit code and stderr otherwise).
pub fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The run succeeded and printed JSON; the JSON.
pub fn ok_json(out: &Output) -> Value {
    assert_ok(out);
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// The run failed cleanly: exit code 2, nothing on stdout, every one of `expect` in stderr, no
/// panic.
pub fn assert_fails(out: &Output, expect: &[&str]) {
    assert_eq!(
        out.status.code(),
        Some(2),
        "exit code; stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    for e in expect {
        assert!(err.contains(e), "`{e}` not in stderr: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// The JSON without wall times (the only thing allowed to differ between runs).
pub fn without_times(mut v: Value) -> Value {
    for key in ["scenarios", "recorded"] {
        if let Some(s) = v[key].as_array_mut() {
            for sc in s {
                sc.as_object_mut().unwrap().remove("wall_time_s");
            }
        }
    }
    v
}

/// The printed tables with wall times masked.
pub fn masked(stdout: &str) -> String {
    stdout
        .lines()
        .map(|l| match (l.starts_with("## "), l.rfind("; ")) {
            (true, Some(i)) => format!("{}; time)", &l[..i]),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}
