//! `handeye export`: a calibration result as a parameter set of the robot file, as URDF, and as the
//! paper's table.

use super::data::start_params;
use super::{emit, CliResult};
use crate::io::write_atomic;
use crate::robot::{ParamSet, Robot};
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
    let (params, from) = start_params(&robot, Some(&args.params))?;
    if args.robot_out.is_none() && args.urdf.is_none() && args.table.is_none() {
        return Err(anyhow::Error::msg(
            "nothing to write: give --robot-out, --urdf and/or --table",
        ));
    }
    if let Some(p) = &args.urdf {
        let name = robot.rig.name().to_string();
        write_atomic(
            p,
            crate::io::urdf::to_urdf(&robot, &params, &name).as_bytes(),
        )?;
        emit(&format!(
            "wrote {} (URDF, offsets folded into the joint origins)\n",
            p.display()
        ))?;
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
        let t = crate::report::paper_table(&robot, &params, None);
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
