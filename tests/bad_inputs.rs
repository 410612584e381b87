//! `fixtures/bad/`: every bad input a user can bring, through the real binary. Each must give a
//! clear message (naming the file or field, saying what is wrong), exit code 2, nothing on stdout
//! that looks like a result, and never a panic.

use std::path::Path;
use std::process::Command;

fn root(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .display()
        .to_string()
}

fn bad(f: &str) -> String {
    root(&format!("fixtures/bad/{f}"))
}

#[test]
fn every_bad_input_is_a_clear_error() {
    let jpl = root("robots/jpl_modular_5dof.json");
    let fk = |robot: &str| -> Vec<String> {
        [
            "fk",
            "--robot",
            robot,
            "--arm",
            "0,0,60,0,0",
            "--head",
            "",
            "--deg",
        ]
        .map(String::from)
        .to_vec()
    };
    let find = |depth: &str, intr: &str| -> Vec<String> {
        [
            "find-ball",
            "--matcher-window-px",
            "1",
            "--depth",
            depth,
            "--intrinsics",
            intr,
            "--radius-m",
            "0.025",
            "--seed",
            "0,0,0.8",
        ]
        .map(String::from)
        .to_vec()
    };
    let calibrate = |data: &str| -> Vec<String> {
        [
            "calibrate",
            "--robot",
            &jpl,
            "--data",
            data,
            "--mode",
            "daily",
        ]
        .map(String::from)
        .to_vec()
    };
    // (what, arguments, words the message must contain)
    let cases: Vec<(&str, Vec<String>, Vec<&str>)> = vec![
        (
            "truncated JSON",
            fk(&bad("robot_truncated.json")),
            vec!["robot_truncated.json", "EOF"],
        ),
        (
            "a wrong type",
            fk(&bad("robot_wrong_type.json")),
            vec!["robot_wrong_type.json", "fixture.radius"],
        ),
        (
            "NaN in JSON",
            fk(&bad("robot_nan.json")),
            vec!["robot_nan.json"],
        ),
        (
            "inf in JSON",
            fk(&bad("robot_inf.json")),
            vec!["robot_inf.json"],
        ),
        (
            "a negative radius",
            fk(&bad("robot_negative_radius.json")),
            vec!["robot_negative_radius.json", "radius"],
        ),
        (
            "a zero baseline",
            fk(&bad("robot_zero_baseline.json")),
            vec!["robot_zero_baseline.json", "baseline"],
        ),
        (
            "a tie to an unknown parameter",
            fk(&bad("robot_unknown_tie.json")),
            vec!["robot_unknown_tie.json", "arm.a9"],
        ),
        (
            "a wrong unit",
            fk(&bad("robot_wrong_unit.json")),
            vec!["robot_wrong_unit.json", "furlong"],
        ),
        (
            "an empty depth image",
            find(&bad("depth_empty.png"), "400,400,319.5,239.5"),
            vec!["depth_empty.png"],
        ),
        (
            "an image size contradicting the intrinsics",
            find(&bad("depth_320x240_no_data.png"), "800,800,639.5,479.5"),
            vec!["principal point", "320x240"],
        ),
        (
            "a CSV without a joint column",
            calibrate(&bad("log_missing_column.csv")),
            vec!["log_missing_column.csv", "turret"],
        ),
        (
            "a CSV whose every pose has NaN",
            calibrate(&bad("log_all_nan.csv")),
            vec!["no usable"],
        ),
        (
            "a ball out of view in every pose",
            calibrate(&bad("dataset_ball_out_of_view")),
            vec!["no usable", "pose 0000", "nothing near the seed"],
        ),
        (
            "depth images of another size than the camera's",
            calibrate(&bad("dataset_wrong_size")),
            vec!["no usable", "pose 0000", "320x240"],
        ),
        (
            "a truncated scenario",
            ["suite", &bad("scenario_truncated.json"), "-q"]
                .map(String::from)
                .to_vec(),
            vec!["scenario_truncated.json"],
        ),
        (
            "a missing file",
            fk(&bad("no_such_robot.json")),
            vec!["no_such_robot.json"],
        ),
    ];
    let mut failures = Vec::new();
    for (what, args, words) in &cases {
        let out = Command::new(env!("CARGO_BIN_EXE_handeye"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        let ok = out.status.code() == Some(2)
            && !err.contains("panicked")
            && words.iter().all(|w| err.contains(w))
            && out.stdout.is_empty();
        if !ok {
            failures.push(format!(
                "{what}: exit {:?}, stdout {} bytes, stderr: {err}",
                out.status.code(),
                out.stdout.len()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
