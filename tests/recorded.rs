//! A real robot's recorded sessions through the suite: TIAGo's head-camera sessions (fixtures/tiago,
//! from FIGAROH's examples) scored by the leave-one-out re-registered error against the peer's
//! published figures; a defect in the data makes the suite fail; the re-registration as one
//! command; bad suite files are errors that name the field.

mod common;

use common::{handeye, root, tempdir};
use handeye::scenario::baseline::{path_for, Baseline};
use handeye::scenario::expect::{Kind, Verdict};
use handeye::scenario::key::Subject;
use handeye::scenario::recorded::{run_recorded, RecordedSuite, Role};
use serde_json::Value;

const SUITE: &str = "scenarios/tiago_head_camera.json";

fn path(p: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(root(p))
}

fn suite() -> RecordedSuite {
    RecordedSuite::load(&path(SUITE)).unwrap()
}

fn baseline(s: &RecordedSuite) -> Baseline {
    Baseline::load(&path_for(&s.path, &s.file.name))
        .unwrap()
        .expect("the committed baseline")
}

/// The peer's figures (FIGAROH's study, tiago-head-camera.md) on the three sessions it publishes
/// as held out: its joint-offset fit on 2023-11-27 center.
const PEER: [(&str, f64); 3] = [
    ("2023-11-23-distortion_original", 20.13),
    ("2023-11-07-camera", 19.78),
    ("2023-11-27-topleft", 20.21),
];

#[test]
fn the_tiago_suite_beats_the_peer_on_every_held_out_session() {
    let s = suite();
    let b = baseline(&s);
    let r = run_recorded(&s, Some(&b), &|_, _, _| {}).unwrap();
    let open: Vec<_> = r.checks.iter().filter(|c| !c.passed()).collect();
    assert!(open.is_empty(), "{open:#?}");
    for (session, peer) in PEER {
        let row = r
            .rows
            .iter()
            .find(|x| x.set == "daily" && x.session == session)
            .unwrap();
        assert_eq!(row.role, Role::HeldOut);
        assert_eq!(row.peer_mm, Some(peer));
        // Under the peer's own metric (6-D re-registration), and under the points' one.
        let pose = row.loo_pose_mm.unwrap();
        assert!(pose < peer, "{session}: {pose:.2} mm");
        assert!(row.loo_mm < peer, "{session}: {:.2} mm", row.loo_mm);
        let check = r
            .checks
            .iter()
            .find(|c| {
                c.kind == Kind::Peer
                    && matches!(&c.subject, Subject::Recorded { session: s, .. } if s == session)
            })
            .unwrap();
        assert_eq!(check.verdict, Verdict::Pass);
        assert_eq!(check.hi, peer);
    }
    // Against what no one here wrote: the 6-D calibration (the peer's model: joint offsets, both
    // frames, board poses) scored by the peer's metric reproduces the peer's own figures on every
    // session it publishes, in position and in rotation. The bands: the peer also fits a depth
    // scale (here none) and weighs rotations by its own whitening (1.6-2.4 mrad per mm, here 2).
    let peer_fit = [
        ("2023-11-27-center", 20.22, Some(57.5)),
        ("2023-11-23-distortion_original", 20.13, Some(63.7)),
        ("2023-11-07-camera", 19.78, Some(57.2)),
        ("2023-11-27-topleft", 20.21, Some(56.8)),
        ("2023-10-27-test1", 21.92, None),
        ("2023-10-27-test2", 22.79, None),
        ("2023-10-27-test3", 22.49, None),
    ];
    for (session, mm, mrad) in peer_fit {
        let row = r
            .rows
            .iter()
            .find(|x| x.set == "daily_poses" && x.session == session)
            .unwrap();
        let (p, a) = (row.loo_pose_mm.unwrap(), row.loo_pose_mrad.unwrap());
        assert!(
            (p - mm).abs() < 1.5,
            "{session}: {p:.2} mm against the peer's {mm}"
        );
        if let Some(b) = mrad {
            assert!(
                (a - b).abs() < 2.0,
                "{session}: {a:.1} mrad against the peer's {b}"
            );
        }
    }
    let t = &r.training[0];
    assert_eq!(t.poses, 17);
    assert!(t.converged);
    assert_eq!(t.fixed, ["arm.theta7", "head.theta2"]);
    // The training fits against the peer's (FIGAROH: 14.60 mm positions only, 16.85 mm on poses;
    // it holds head_1, here free): no worse.
    assert!(r.training[0].rms_mm < 14.60, "{}", r.training[0].rms_mm);
    assert_eq!(r.training[1].set, "daily_poses");
    assert!(r.training[1].rms_mm < 16.85, "{}", r.training[1].rms_mm);
    // The same numbers on every run.
    let again = run_recorded(&s, Some(&b), &|_, _, _| {}).unwrap();
    assert_eq!(r.rows, again.rows);
}

/// A power cycle that shifts arm_4's zero by 20 mrad on the held-out days, not calibrated for:
/// the kinematics no longer fit those sessions, and the suite fails (the peer and the baseline).
#[test]
fn a_shifted_encoder_on_the_held_out_days_fails_the_suite() {
    let mut s = suite();
    for (spec, obs) in s.file.sessions.iter().zip(s.observations.iter_mut()) {
        if spec.role == Role::HeldOut {
            for o in obs.iter_mut() {
                o.q_arm[3] += 0.02;
            }
        }
    }
    let b = baseline(&s);
    let r = run_recorded(&s, Some(&b), &|_, _, _| {}).unwrap();
    let failed_peer = r
        .checks
        .iter()
        .filter(|c| c.kind == Kind::Peer && c.failed())
        .count();
    let failed_regression = r
        .checks
        .iter()
        .filter(|c| c.kind == Kind::Regression && c.failed())
        .count();
    assert!(failed_peer >= 1, "{:#?}", r.checks);
    assert!(failed_regression >= 3, "{failed_regression}");
}

#[test]
fn without_a_baseline_the_regression_is_not_judged_and_the_suite_exits_1() {
    let dir = tempdir("recorded-nobase");
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(path(SUITE)).unwrap()).unwrap();
    let abs = |p: &str| root(&format!("scenarios/{p}"));
    v["robot"] = Value::from(abs(v["robot"].as_str().unwrap()));
    for s in v["sessions"].as_array_mut().unwrap() {
        s["log"] = Value::from(abs(s["log"].as_str().unwrap()));
    }
    let f = dir.join("tiago.json");
    std::fs::write(&f, serde_json::to_string(&v).unwrap()).unwrap();
    let out = handeye(&["suite", "-q", f.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not judged") && err.contains("--update-baseline"),
        "{err}"
    );
    let out = handeye(&["suite", "-q", f.to_str().unwrap(), "--allow-unjudged"]);
    assert_eq!(out.status.code(), Some(0));
}

#[test]
fn bad_recorded_suites_are_errors_naming_the_field() {
    let dir = tempdir("recorded-bad");
    let base: Value = serde_json::from_str(&std::fs::read_to_string(path(SUITE)).unwrap()).unwrap();
    let abs = |p: &str| root(&format!("scenarios/{p}"));
    type Tweak = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Tweak, &str)> = vec![
        (
            "missing log",
            Box::new(|v| v["sessions"][1]["log"] = Value::from("/nonexistent/log.csv")),
            "/nonexistent/log.csv",
        ),
        (
            "unknown joint",
            Box::new(|v| v["sets"][1]["offsets"]["arm_9_joint"] = Value::from(0.1)),
            "arm_9_joint",
        ),
        (
            "no peer figure",
            Box::new(|v| {
                v["sets"][2]["peer_mm"]
                    .as_object_mut()
                    .unwrap()
                    .remove("2023-11-07-camera");
            }),
            "2023-11-07-camera",
        ),
        (
            "train on a held-out session",
            Box::new(|v| v["sets"][2]["calibrate"]["train"] = Value::from("2023-11-07-camera")),
            "calibrate.train",
        ),
        (
            "a peer to beat on no held-out session",
            Box::new(|v| {
                for s in v["sessions"].as_array_mut().unwrap() {
                    if s["role"] == "held_out" {
                        s["role"] = Value::from("diagnostic");
                    }
                }
            }),
            "beat_peer",
        ),
        (
            "nothing refitted",
            Box::new(|v| v["frames"] = serde_json::json!({})),
            "frames",
        ),
        (
            "unknown field",
            Box::new(|v| v["seeds"] = Value::from(3)),
            "seeds",
        ),
    ];
    for (what, tweak, needle) in cases {
        let mut v = base.clone();
        v["robot"] = Value::from(abs(v["robot"].as_str().unwrap()));
        for s in v["sessions"].as_array_mut().unwrap() {
            let l = s["log"].as_str().unwrap().to_string();
            s["log"] = Value::from(abs(&l));
        }
        tweak(&mut v);
        let f = dir.join("bad.json");
        std::fs::write(&f, serde_json::to_string(&v).unwrap()).unwrap();
        let out = handeye(&["suite", "-q", f.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains(needle), "{what}: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
    }
    // A recorded suite given to `run` says what it is.
    let out = handeye(&["run", SUITE, "--out", dir.join("run").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("handeye suite"), "{err}");
}

/// `handeye reregister` as its help shows it: the kinematics of a calibration kept, both frames
/// refitted on a session, every pose left out in turn; the same numbers as the suite's row.
#[test]
fn reregister_is_one_command_and_gives_the_suites_numbers() {
    let dir = tempdir("reregister");
    let cal = dir.join("center.json");
    let out = handeye(&[
        "calibrate",
        "--robot",
        "robots/tiago_head_camera.json",
        "--data",
        "fixtures/tiago/logs/2023-11-27-center.csv",
        "--mode",
        "daily",
        "--fixture",
        "--camera-mount",
        "--positions-only",
        "--out",
        cal.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let res = dir.join("topleft.json");
    let out = handeye(&[
        "reregister",
        "--robot",
        "robots/tiago_head_camera.json",
        "--start",
        cal.to_str().unwrap(),
        "--data",
        "fixtures/tiago/logs/2023-11-27-topleft.csv",
        "--out",
        res.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = suite();
    let r = run_recorded(&s, None, &|_, _, _| {}).unwrap();
    let row = r
        .rows
        .iter()
        .find(|x| x.set == "daily" && x.session == "2023-11-27-topleft")
        .unwrap();
    // The board's poses are in the log: the re-registration refits its whole frame (the peer's
    // metric), as the suite's `poses` column.
    assert!(
        text.contains(&format!(
            "leave-one-out re-registered RMSE: {:.2} mm",
            row.loo_pose_mm.unwrap()
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "leave-one-out rotation RMS: {:.1} mrad",
            row.loo_pose_mrad.unwrap()
        )),
        "{text}"
    );
    assert_eq!(text.lines().filter(|l| l.starts_with("  p")).count(), 18);
    let v: Value = serde_json::from_slice(&std::fs::read(&res).unwrap()).unwrap();
    assert_eq!(v["left_out"].as_array().unwrap().len(), 18);
    let free: Vec<&str> = v["fit"]["free"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        free,
        [
            "camera.x",
            "camera.y",
            "camera.z",
            "camera.rx",
            "camera.ry",
            "camera.rz",
            "fixture.x",
            "fixture.y",
            "fixture.z",
            "fixture.rx",
            "fixture.ry",
            "fixture.rz"
        ]
    );
    // --positions-only: the suite's `points` column.
    let out = handeye(&[
        "reregister",
        "--robot",
        "robots/tiago_head_camera.json",
        "--start",
        cal.to_str().unwrap(),
        "--data",
        "fixtures/tiago/logs/2023-11-27-topleft.csv",
        "--positions-only",
    ]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        text.contains(&format!(
            "leave-one-out re-registered RMSE: {:.2} mm",
            row.loo_mm
        )),
        "{text}"
    );
    // A missing session file names it and exits 2.
    let out = handeye(&[
        "reregister",
        "--robot",
        "robots/tiago_head_camera.json",
        "--data",
        "fixtures/tiago/logs/nope.csv",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.csv"));
}
