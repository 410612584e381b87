//! `handeye fk` as a user runs it: the real binary, its stdout, stderr and exit code.

use handeye::robot::{ChainId, Robot};
use std::process::Command;

mod common;

use common::{assert_fails, handeye, ok_json};

fn robot_path(name: &str) -> String {
    format!("{}/robots/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn fk_chain_prints_the_dh_product() {
    let robonaut = robot_path("robonaut_unit_a.json");
    let out = handeye(&[
        "fk",
        "--robot",
        &robonaut,
        "--set",
        "full_ds1",
        "--chain",
        "arm",
        "--joints",
        "-30,90,10,-45,20,-10,5",
        "--deg",
    ]);
    let v = ok_json(&out);
    assert_eq!(v["chain"], "arm");
    assert_eq!(v["set"], "full_ds1");
    let robot = Robot::load(&robonaut).unwrap();
    let q: Vec<f64> = [-30.0f64, 90.0, 10.0, -45.0, 20.0, -10.0, 5.0]
        .iter()
        .map(|d| d.to_radians())
        .collect();
    let t = robot
        .rig
        .chain_pose(robot.params(Some("full_ds1")).unwrap(), ChainId::Arm(0), &q)
        .unwrap()
        .to_rows();
    for r in 0..4 {
        for c in 0..4 {
            let got = v["pose"][r][c].as_f64().unwrap();
            assert!(
                (got - t[r][c]).abs() < 1e-12,
                "[{r}][{c}] {got} vs {}",
                t[r][c]
            );
        }
    }
    assert_eq!(v["pose"][3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
}

#[test]
fn fk_head_chain_at_zero_matches_hand_computation() {
    // Table 2's neck at zero readings, by hand:
    //   A1 = Tx(-5.08) Rx(90) Tz(28.575): origin (-5.08, -28.575, 0), R = Rx(90)   (Rx(90) z = -y)
    //   A2 = Tx(-11.96) Rx(90) Rz(-60):   origin (-17.04, -28.575, 0), R = Rx(180) Rz(-60)
    //   A3 = Tz(2.92) Rz(-90):            origin (-17.04, -28.575, -2.92)  (that frame's z = -z)
    //   R = Rx(180) Rz(-150) = [[-cos30, 1/2, 0], [1/2, cos30, 0], [0, 0, -1]].
    let v = ok_json(&handeye(&[
        "fk",
        "--robot",
        &robot_path("robonaut_unit_a.json"),
        "--chain",
        "head",
        "--joints",
        "0,0,0",
    ]));
    assert_eq!(v["chain"], "head");
    assert_eq!(v["set"], "as_designed");
    let rows: Vec<Vec<f64>> = serde_json::from_value(v["pose"].clone()).unwrap();
    let c30 = 3f64.sqrt() / 2.0;
    let expect = [
        [-c30, 0.5, 0.0, -0.1704],
        [0.5, c30, 0.0, -0.28575],
        [0.0, 0.0, -1.0, -0.0292],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for r in 0..4 {
        for c in 0..4 {
            assert!(
                (rows[r][c] - expect[r][c]).abs() < 1e-12,
                "[{r}][{c}] {rows:?}"
            );
        }
    }
}

#[test]
fn fk_fixture_in_eye_matches_the_library() {
    let robonaut = robot_path("robonaut_unit_a.json");
    let v = ok_json(&handeye(&[
        "fk",
        "--robot",
        &robonaut,
        "--arm",
        "-0.5,1.4,0.2,-1.0,0.3,0.1,-0.2",
        "--head",
        "0.1,0.2,0",
    ]));
    let robot = Robot::load(&robonaut).unwrap();
    let p = robot
        .rig
        .fixture_in_eye(
            robot.params(None).unwrap(),
            &[-0.5, 1.4, 0.2, -1.0, 0.3, 0.1, -0.2],
            &[0.1, 0.2, 0.0],
        )
        .unwrap();
    let got: Vec<f64> = serde_json::from_value(v["fixture_in_eye_m"].clone()).unwrap();
    assert_eq!(got.len(), 3);
    for k in 0..3 {
        assert!((got[k] - p[k]).abs() < 1e-12);
    }
    assert!(got[2] > 0.3, "the ball is in front of the camera: {got:?}");
}

#[test]
fn fk_fixed_head_takes_an_empty_head() {
    let v = ok_json(&handeye(&[
        "fk",
        "--robot",
        &robot_path("jpl_modular_5dof.json"),
        "--arm",
        "0,0.3,1.2,0.4,0",
        "--head",
    ]));
    assert!(v["fixture_in_eye_m"][2].as_f64().unwrap() > 0.0);
    // A fixed camera needs no --head at all: the same point.
    let w = ok_json(&handeye(&[
        "fk",
        "--robot",
        &robot_path("jpl_modular_5dof.json"),
        "--arm",
        "0,0.3,1.2,0.4,0",
    ]));
    assert_eq!(v, w);
    // A head with joints does: the message names them.
    assert_fails(
        &handeye(&[
            "fk",
            "--robot",
            &robot_path("robonaut_unit_a.json"),
            "--arm",
            "0,0,0,0,0,0,0",
        ]),
        &["--head", "3 joint(s)"],
    );
}

#[test]
fn fk_bad_input_exits_2_with_nothing_on_stdout() {
    let robonaut = robot_path("robonaut_unit_a.json");
    assert_fails(
        &handeye(&[
            "fk", "--robot", &robonaut, "--chain", "arm", "--joints", "0,0,0",
        ]),
        &["7 joints", "shoulder_roll", "3 values"],
    );
    assert_fails(
        &handeye(&[
            "fk",
            "--robot",
            &robonaut,
            "--chain",
            "arm",
            "--joints",
            "0,0,NaN,0,0,0,0",
        ]),
        &["elbow_roll", "NaN"],
    );
    assert_fails(
        &handeye(&[
            "fk",
            "--robot",
            &robonaut,
            "--set",
            "table_6",
            "--chain",
            "arm",
            "--joints",
            "0,0,0,0,0,0,0",
        ]),
        &["table_6", "full_ds1"],
    );
    assert_fails(
        &handeye(&[
            "fk",
            "--robot",
            "/nonexistent.json",
            "--chain",
            "arm",
            "--joints",
            "0",
        ]),
        &["/nonexistent.json"],
    );
    assert_fails(
        &handeye(&[
            "fk",
            "--robot",
            &robonaut,
            "--arm",
            "0,0,0,0,0,0,0",
            "--head",
            "0,x,0",
        ]),
        &["x"],
    );
    assert_fails(
        &handeye(&[
            "fk", "--robot", &robonaut, "--chain", "arm", "--joints", "0,zero,0",
        ]),
        &["zero"],
    );
    assert_fails(&handeye(&["fk", "--robot", &robonaut]), &["--chain"]);
}

#[test]
fn a_closed_stdout_is_not_a_panic() {
    // `handeye fk ... | head -0`: the reader is gone before anything is written.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_handeye"))
        .args([
            "fk",
            "--robot",
            &robot_path("robonaut_unit_a.json"),
            "--chain",
            "arm",
            "--joints",
            "0,0,0,0,0,0,0",
        ])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(0), "{err}");
}
