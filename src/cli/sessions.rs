//! `handeye sessions`: one calibration over several sessions, the kinematics shared and what a
//! session changes fitted per session.

use super::calibrate::{rotation_weight, selection_of, ModeArg};
use super::data::{load_observations, start_params};
use super::{emit, CliResult};
use handeye::calib::sessions::{calibrate_sessions, PerSession, Session, SessionsCalibration};
use handeye::calib::{CalibOptions, Extras, Observation, Weighting};
use handeye::io::write_atomic;
use handeye::robot::{Params, Robot};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye sessions`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "The selection (--mode or --params, with --fixture and --camera-mount) is free; \
the classes of --per-session get one value per session, everything else one value for all: \
'target' (the target's frame on the hand: the board or ball re-grasped), 'offsets' (every joint \
offset: a power cycle of relative encoders, the paper's daily offsets), 'camera' (the camera \
frame), or parameter names. Each session is named by its file's stem. With --out-dir it writes \
DIR/SESSION.json per session (its full parameters, as calibrate's results, for --start of \
evaluate, reregister or view) and DIR/sessions.json (every estimate with its uncertainty).\n\n\
Examples:\n  \
handeye sessions --robot robots/tiago_head_camera.json --mode daily --fixture --camera-mount \\\n    \
--per-session target --data fixtures/tiago/logs/2023-11-27-center.csv \\\n    \
--data fixtures/tiago/logs/2023-10-27-test1.csv --positions-only --out-dir out/tiago/sessions\n  \
handeye sessions --robot robots/robonaut_unit_a.json --mode full --per-session offsets \\\n    \
--data out/day1/DS1 --data out/day2/DS2"
)]
pub struct SessionsArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// A session: a dataset directory or a CSV log (give two or more).
    #[arg(long, required = true, num_args = 1)]
    data: Vec<PathBuf>,
    /// What each session has its own of: target, offsets, camera, or parameter names
    /// (comma-separated).
    #[arg(long, default_value = "target")]
    per_session: String,
    /// Daily (joint offsets) or full (every DH parameter) calibration.
    #[arg(long, value_enum, conflicts_with = "params")]
    mode: Option<ModeArg>,
    /// Instead of a mode: exactly these parameters (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    params: Option<Vec<String>>,
    /// Free the target's point (and, with measured rotations, its frame) on the hand.
    #[arg(long)]
    fixture: bool,
    /// Free the camera frame.
    #[arg(long)]
    camera_mount: bool,
    /// Starting parameters: a parameter set of the robot file or a calibration result.
    #[arg(long)]
    start: Option<String>,
    /// CSV joint columns are in degrees.
    #[arg(long)]
    deg: bool,
    /// Ignore measured target rotations.
    #[arg(long)]
    positions_only: bool,
    /// Measured rotations weigh this many mrad per mm of a pose's position standard deviation.
    #[arg(long, default_value_t = 2.0, conflicts_with = "positions_only")]
    rotation_mrad_per_mm: f64,
    /// Measurement standard deviation where the data gives no covariance, mm.
    #[arg(long, default_value_t = 2.0)]
    sigma_mm: f64,
    /// Write DIR/SESSION.json per session and DIR/sessions.json.
    #[arg(long)]
    out_dir: Option<PathBuf>,
}

/// Runs `handeye sessions`.
pub fn run(args: SessionsArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let (start, start_name) = start_params(&robot, args.start.as_deref())?;
    if args.data.len() < 2 {
        return Err(anyhow::Error::msg(
            "give two or more sessions (--data A --data B); one session is `handeye calibrate`",
        ));
    }
    if !(args.sigma_mm.is_finite() && args.sigma_mm > 0.0) {
        return Err(anyhow::Error::msg("--sigma-mm must be a positive number"));
    }
    let (names, data) = load_sessions(&robot, &args, &start)?;
    let rotations = !args.positions_only && data.iter().flatten().any(|o| o.rotation.is_some());
    let selection = selection_of(
        args.mode,
        args.params.as_deref(),
        Extras {
            fixture: args.fixture,
            camera_mount: args.camera_mount,
            fixture_rotation: args.fixture && rotations,
            ..Default::default()
        },
    )?;
    let opts = CalibOptions {
        selection,
        weighting: Weighting::Isotropic {
            sigma: args.sigma_mm * 1e-3,
        },
        rotation_rad_per_m: rotation_weight(
            !(rotations && args.fixture),
            args.rotation_mrad_per_mm,
        )?,
        outlier_k: None,
        ..CalibOptions::default()
    };
    let per = PerSession::parse(&args.per_session);
    let sessions: Vec<Session> = names
        .iter()
        .zip(&data)
        .map(|(n, o)| Session {
            name: n,
            observations: o,
        })
        .collect();
    let cal = calibrate_sessions(&robot, &start, &sessions, &per, &opts)?;
    let text = report(&robot, &start_name, &cal);
    emit(&text)?;
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", dir.display())))?;
        for s in &cal.sessions {
            let json = serde_json::json!({
                "format": "handeye-calibration/1",
                "robot": robot.rig.name(),
                "units": "SI: metres and radians",
                "session": s.name,
                "sessions": names,
                "converged": cal.converged,
                "params": s.params,
            });
            let p = dir.join(format!("{}.json", s.name));
            write_atomic(&p, (serde_json::to_string_pretty(&json)? + "\n").as_bytes())?;
        }
        let p = dir.join("sessions.json");
        write_atomic(&p, (serde_json::to_string_pretty(&cal)? + "\n").as_bytes())?;
        eprintln!(
            "wrote {} and one SESSION.json per session in {}",
            p.display(),
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Each `--data` file's usable observations, named by the file's stem (once each, never
/// `sessions`); a file's skipped poses are said on stderr.
fn load_sessions(
    robot: &Robot,
    args: &SessionsArgs,
    start: &Params,
) -> Result<(Vec<String>, Vec<Vec<Observation>>), anyhow::Error> {
    let mut names = Vec::new();
    let mut data = Vec::new();
    for path in &args.data {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| path.display().to_string());
        if name == "sessions" {
            return Err(anyhow::Error::msg(format!(
                "{}: a session cannot be named `sessions` (its result would be --out-dir's \
                 sessions.json): rename the file",
                path.display()
            )));
        }
        if names.contains(&name) {
            return Err(anyhow::Error::msg(format!(
                "{}: two sessions are named `{name}` (sessions are named by their file's stem)",
                path.display()
            )));
        }
        let (obs, skipped) = load_observations(robot, path, args.deg, start)?;
        if !skipped.is_empty() {
            eprintln!(
                "{}: {} pose(s) skipped ({}: {})",
                path.display(),
                skipped.len(),
                skipped[0].id,
                skipped[0].reason
            );
        }
        names.push(name);
        data.push(obs);
    }
    Ok((names, data))
}

/// The calibration in words: per session the RMS before and after, every estimate with its
/// uncertainty in mm or deg, the gauges fixed, the warnings.
fn report(robot: &Robot, start_name: &str, cal: &SessionsCalibration) -> String {
    let mut text = format!(
        "{} sessions of {} from `{start_name}`: {} variables ({} shared, {} per session) on {} rows; {} after {} iterations{}\n\n",
        cal.sessions.len(),
        robot.rig.name(),
        cal.n_variables,
        cal.shared.len(),
        cal.sessions[0].own.len(),
        cal.n_rows,
        cal.termination.as_str(),
        cal.iterations,
        if cal.converged { "" } else { " (NOT converged)" }
    );
    text += "| session | poses | before RMS mm | after RMS mm |\n|---|---:|---:|---:|\n";
    for s in &cal.sessions {
        text += &format!(
            "| {} | {} | {:.2} | {:.2} |\n",
            s.name,
            s.n,
            s.before_rms_m * 1e3,
            s.after_rms_m * 1e3
        );
    }
    let unit = |name: &str, v: f64| {
        // A frame's rotation vector (`camera.rx`) is an angle; else the slot's own kind.
        let angle = handeye::calib::free::name_slots(robot, name)
            .first()
            .is_some_and(|&k| robot.rig.layout()[k].kind == handeye::robot::ParamKind::Angle);
        if angle {
            format!("{:.4} deg", v.to_degrees())
        } else {
            format!("{:.2} mm", v * 1e3)
        }
    };
    let line = |e: &handeye::calib::sessions::Estimate| {
        format!(
            "  {:<16} {} +- {}\n",
            e.name,
            unit(&e.name, e.value),
            unit(&e.name, e.std)
        )
    };
    text += "\nshared (value +- sd):\n";
    text.extend(cal.shared.iter().map(line));
    for s in &cal.sessions {
        text += &format!("{}'s own:\n", s.name);
        text.extend(s.own.iter().map(line));
    }
    if !cal.fixed.is_empty() {
        text += &format!("fixed as gauges: {}\n", cal.fixed.join(", "));
    }
    for w in &cal.warnings {
        text += &format!("note: {w}\n");
    }
    text
}
