//! `handeye export`: a calibration result as a parameter set of the robot file, as URDF, and as the
//! paper's table.

use super::data::start_params;
use super::{emit, CliResult};
use handeye::io::write_atomic;
use handeye::robot::{ParamSet, Robot};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye export`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
handeye export --robot robots/robonaut_unit_a.json --params out/full.json --set-name full_2026_12 \\\n    --robot-out robots/robonaut_calibrated.json --urdf out/robonaut.urdf --table out/full.md\n\n\
The robot file written is the input with one more parameter set (then `--set full_2026_12` names it). \
The URDF folds the joint offsets into the joint origins: ROS tools ignore <calibration> tags.")]
pub struct ExportArgs {
    /// The robot file.
    #[arg(long)]
    robot: PathBuf,
    /// The parameters: a calibration result (.json) or a set of the robot file.
    #[arg(long)]
    params: String,
    /// The new set's name in the robot file written by --robot-out.
    #[arg(long, default_value = "calibrated")]
    set_name: String,
    /// Write the robot file with the new set here.
    #[arg(long)]
    robot_out: Option<PathBuf>,
    /// Write URDF here.
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Write the paper's table layout (Markdown) here.
    #[arg(long)]
    table: Option<PathBuf>,
}

/// Runs `handeye export`.
pub fn run(args: ExportArgs) -> CliResult {
    let mut robot = Robot::load(&args.robot)?;
    let (mut params, from) = start_params(&robot, Some(&args.params))?;
    // Every angle in (-180, 180] deg: a turn more or less is the same rotation, and a joint offset
    // that ran round the circle during the search reads as what it is.
    let angles: Vec<usize> = robot
        .rig
        .layout()
        .iter()
        .enumerate()
        .filter(|(_, i)| i.kind == handeye::robot::ParamKind::Angle)
        .map(|(k, _)| k)
        .collect();
    for k in angles {
        params.as_mut_slice()[k] = handeye::robot::wrap_angle(params[k]);
    }
    if args.robot_out.is_none() && args.urdf.is_none() && args.table.is_none() {
        return Err(anyhow::Error::msg(
            "nothing to write: give --robot-out, --urdf and/or --table",
        ));
    }
    if let Some(p) = &args.urdf {
        // A torso's chain is not rewritten into its source URDF yet: such a robot is written as
        // its own URDF, and the output says so.
        let has_torso = !robot.rig.joints(handeye::robot::ChainId::Torso).is_empty();
        match robot.urdf.as_ref().filter(|_| !has_torso) {
            Some(src) => {
                let from = handeye::io::beside(&args.robot, &src.file);
                let text = std::fs::read_to_string(&from).map_err(|e| {
                    anyhow::Error::msg(format!(
                        "{}: cannot read the URDF it was imported from (urdf.file `{}`, relative to the robot file): {e}",
                        args.robot.display(),
                        src.file
                    ))
                })?;
                let out = handeye::io::urdf_rewrite::rewrite_urdf(&robot, &params, &text, src)
                    .map_err(|e| anyhow::Error::msg(format!("{}: {e}", from.display())))?;
                write_atomic(p, out.text.as_bytes())?;
                emit(&format!(
                    "wrote {}: {} with the calibrated origins of {} joint(s) ({}), offsets folded in; every other element as it was; added {}\n",
                    p.display(),
                    from.display(),
                    out.changed.len(),
                    out.changed.join(", "),
                    out.added.join(", ")
                ))?;
            }
            None => {
                let name = robot.rig.name().to_string();
                write_atomic(
                    p,
                    handeye::io::urdf::to_urdf(&robot, &params, &name).as_bytes(),
                )?;
                emit(&format!(
                    "wrote {} (URDF of the robot file's chains, offsets folded into the joint origins; \
                     a robot file imported from a URDF (import-urdf) gets that URDF rewritten instead{})\n",
                    p.display(),
                    if has_torso && robot.urdf.is_some() {
                        ", except one with a torso, as this one: its source URDF is not rewritten yet"
                    } else {
                        ""
                    }
                ))?;
            }
        }
        let s0 = robot.rig.stereo_offset();
        let (e, delta) = (params[s0], params[s0 + 1]);
        if e != 0.0 || delta != 0.0 {
            let baseline = robot.stereo.map(|st| st.baseline).unwrap_or(f64::NAN);
            emit(&format!(
                "note: the stereo head's own calibration is not in the URDF: stereo.baseline_error = \
                 {:+.3} % (the true baseline {:.5} m) and stereo.disparity_px = {delta:+.3} px belong \
                 in the stereo calibration (the right camera's P: Tx = -fx x baseline)\n",
                e * 100.0,
                baseline * (1.0 + e)
            ))?;
        }
    }
    if let Some(p) = &args.table {
        let t = handeye::report::paper_table(&robot, &params, None);
        write_atomic(p, format!("# `{from}`\n\n{t}").as_bytes())?;
        emit(&format!("wrote {}\n", p.display()))?;
    }
    if let Some(p) = &args.robot_out {
        if robot.sets.contains_key(&args.set_name) {
            return Err(anyhow::Error::msg(format!(
                "--set-name {}: the robot file already has a set of that name; choose another",
                args.set_name
            )));
        }
        robot.sets.insert(
            args.set_name.clone(),
            ParamSet {
                params,
                source: Some(format!("handeye calibration result {from}")),
            },
        );
        if let Some(src) = &mut robot.urdf {
            // The URDF named beside the file written, wherever that is.
            let urdf = handeye::io::beside(&args.robot, &src.file);
            let dir = p.parent().unwrap_or(std::path::Path::new(""));
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| {
                    anyhow::Error::msg(format!("cannot create {}: {e}", dir.display()))
                })?;
            }
            src.file = handeye::io::relative_to(&urdf, dir).display().to_string();
        }
        write_atomic(p, robot.to_json().as_bytes())?;
        // What was written must load back as the same numbers.
        let back = Robot::load(p)?;
        back.params(Some(&args.set_name))?;
        emit(&format!(
            "wrote {} with the set `{}`\n",
            p.display(),
            args.set_name
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
