//! `handeye calibrate` and `handeye evaluate`.

use super::data::{load_observations, select_ids, start_params};
use super::{emit, emit_json, CliResult};
use handeye::calib::{
    calibrate, evaluate, CalibOptions, Extras, Loss, Mode, NmObjective, PriorSpec, Selection,
    SolverKind, Start, Unidentifiable, Weighting,
};
use handeye::io::{write_atomic, write_json};
use handeye::report::{calibration_markdown, paper_table_json, std_by_slot};
use handeye::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
/// Daily or full calibration.
pub enum ModeArg {
    Daily,
    Full,
}

/// The free parameters of `--mode` or `--params`, with `--fixture` and `--camera-mount` freeing
/// their slots with either (as `calibrate` and `plan` both take them).
pub fn selection_of(
    mode: Option<ModeArg>,
    params: Option<&[String]>,
    extras: Extras,
) -> anyhow::Result<Selection> {
    match (mode, params) {
        (Some(m), None) => Ok(Selection::Mode {
            mode: match m {
                ModeArg::Daily => Mode::Daily,
                ModeArg::Full => Mode::Full,
            },
            extras,
        }),
        (None, Some(names)) => Ok(Selection::Names {
            names: names.to_vec(),
            extras,
        }),
        _ => Err(anyhow::Error::msg(
            "give --mode daily|full or --params NAMES",
        )),
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum SolverArg {
    Lm,
    NelderMead,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum UnidArg {
    Fix,
    Regularize,
    Keep,
}

/// Arguments of `handeye calibrate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "DATA is a dataset directory (dataset.json with detections.json, see README) or a \
CSV joint log (id, one column per joint, x, y, z in metres).\n\n\
Examples:\n  \
handeye calibrate --robot robots/robonaut_unit_a.json --data out/ds1 --mode full --start as_designed --out full.json\n  \
handeye calibrate --robot robots/robonaut_unit_a.json --data out/ds2 --mode daily --start full.json --out daily.json\n  \
handeye calibrate --robot my_arm.json --data log.csv --deg --mode full --prior 5,0.5"
)]
pub struct CalibrateArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// Keep every pose: do not flag outliers (a wrong ball found) and refit without them.
    #[arg(long)]
    keep_outliers: bool,
    /// Dataset directory or CSV log.
    #[arg(long)]
    data: PathBuf,
    /// Daily (joint offsets) or full (every non-trivial DH parameter, ties kept).
    #[arg(long, value_enum, conflicts_with = "params")]
    mode: Option<ModeArg>,
    /// Instead of a mode: exactly these parameters (comma-separated names, e.g. arm.theta1,arm.d3).
    #[arg(long, value_delimiter = ',')]
    params: Option<Vec<String>>,
    /// Start from a parameter set of the robot file, or from a result file (RESULT.json).
    #[arg(long)]
    start: Option<String>,
    /// Solver: Levenberg-Marquardt (fast, default) or the paper's Nelder-Mead.
    #[arg(long, value_enum, default_value = "lm")]
    solver: SolverArg,
    /// Use only these poses for training (comma-separated ids).
    #[arg(long)]
    train: Option<String>,
    /// Also free the fixture point in the hand (with measured target rotations in the data, the
    /// target's whole frame on the hand).
    #[arg(long)]
    fixture: bool,
    /// Also free the 6-DOF camera mount (the head mount of a head without joints).
    #[arg(long)]
    camera_mount: bool,
    /// Also free the target frame's rotation on the hand (for a board or tag whose measured pose
    /// gives its rotation: the log's roll,pitch,yaw / qx,qy,qz,qw / rx,ry,rz columns).
    #[arg(long, conflicts_with = "positions_only")]
    fixture_rotation: bool,
    /// Measured rotations weigh this many mrad per mm of a pose's position standard deviation.
    #[arg(long, default_value_t = 2.0, conflicts_with = "positions_only")]
    rotation_mrad_per_mm: f64,
    /// Ignore measured rotations: fit the target's position only.
    #[arg(long)]
    positions_only: bool,
    /// Also free the stereo head's own calibration error: `stereo.baseline_error` (true over
    /// calibrated baseline, minus 1) and `stereo.disparity_px`. Give --use-radius with it, or
    /// free no more than some of the lengths: else the depth scale and the lengths are one direction.
    #[arg(long)]
    stereo: bool,
    /// Use the known ball radius: each detection with a measured radius (free-radius fit) adds a
    /// residual, which tells the stereo head's depth scale.
    #[arg(long)]
    use_radius: bool,
    /// Free only these chains' parameters (arm names and `head`; e.g. `right,head`); every pose
    /// still counts. Default: every chain.
    #[arg(long, value_delimiter = ',')]
    chains: Option<Vec<String>>,
    /// Robust loss: l2, huber:K or cauchy:K (K in standard deviations).
    #[arg(long, default_value = "l2")]
    loss: String,
    /// Gaussian prior toward the start values: LENGTH_MM,ANGLE_DEG (e.g. 5,0.5).
    #[arg(long)]
    prior: Option<String>,
    /// Measurement standard deviation where the data gives no covariance, mm.
    #[arg(long, default_value_t = handeye::calib::DEFAULT_FALLBACK_SIGMA_M * 1e3)]
    sigma_mm: f64,
    /// Measurement weighting: `estimated` (each measurement's covariance plus a model error
    /// estimated with the parameters: the errors the model does not describe), `finder` (the
    /// covariances alone), or `isotropic:MM`.
    #[arg(long, default_value = "estimated")]
    weighting: String,
    /// What to do with directions the data cannot identify.
    #[arg(long, value_enum, default_value = "fix")]
    unidentifiable: UnidArg,
    /// Nelder-Mead: random restarts after the first run.
    #[arg(long, default_value_t = 3)]
    restarts: usize,
    /// Seed of the restarts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// CSV joint columns are in degrees.
    #[arg(long)]
    deg: bool,
    /// Write the result (JSON; a Markdown report goes beside it with the extension .md).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result JSON on stdout instead of the summary.
    #[arg(long)]
    json: bool,
}

/// `--prior LENGTH_MM,ANGLE_DEG` ([`PriorSpec::parse`]).
pub fn parse_prior(s: &str) -> anyhow::Result<PriorSpec> {
    PriorSpec::parse(s).map_err(|e| anyhow::Error::msg(format!("--prior {e}")))
}

/// Runs `handeye calibrate`.
pub fn run(args: CalibrateArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let (start, start_name) = start_params(&robot, args.start.as_deref())?;
    let (mut obs, skipped_load) = load_observations(&robot, &args.data, args.deg, &start)?;
    if obs.is_empty() {
        return Err(no_usable(&args.data, &skipped_load));
    }
    if let Some(ids) = &args.train {
        obs = select_ids(obs, ids)?;
    }
    // Poses that measure the target's rotation (a board, a tag) weigh it in only where the target's
    // frame on the hand is fitted (--fixture): its rotation on the hand is never known beforehand.
    let has_rotations = obs.iter().any(|o| o.rotation.is_some());
    let measured_rotations =
        has_rotations && !args.positions_only && (args.fixture || args.fixture_rotation);
    if has_rotations && !args.positions_only && !measured_rotations {
        eprintln!(
            "note: the data measure the target's rotation, which needs the target's frame on the \
             hand fitted with it: give --fixture to use the rotations; positions only this time"
        );
    }
    let selection = selection_of(
        args.mode,
        args.params.as_deref(),
        Extras {
            fixture: args.fixture,
            camera_mount: args.camera_mount,
            fixture_rotation: args.fixture_rotation || (args.fixture && measured_rotations),
            stereo: args.stereo,
            chains: args.chains.clone().unwrap_or_default(),
            ..Default::default()
        },
    )?;
    if !(args.sigma_mm.is_finite() && args.sigma_mm > 0.0) {
        return Err(anyhow::Error::msg("--sigma-mm must be a positive number"));
    }
    let mut opts = CalibOptions {
        selection,
        weighting: match super::suite::parse_weighting(&args.weighting)? {
            Weighting::Covariance { .. } => Weighting::Covariance {
                fallback_sigma: args.sigma_mm / 1000.0,
            },
            Weighting::CovariancePlusModel { model_sigma, .. } => Weighting::CovariancePlusModel {
                fallback_sigma: args.sigma_mm / 1000.0,
                model_sigma,
            },
            w => w,
        },
        loss: args
            .loss
            .parse::<Loss>()
            .map_err(|e| anyhow::Error::msg(format!("--loss {e}")))?,
        prior: args.prior.as_deref().map(parse_prior).transpose()?,
        outlier_k: (!args.keep_outliers).then_some(handeye::calib::DEFAULT_OUTLIER_K),
        use_radius: args.use_radius,
        rotation_rad_per_m: rotation_weight(!measured_rotations, args.rotation_mrad_per_mm)?,
        unidentifiable: match args.unidentifiable {
            UnidArg::Fix => Unidentifiable::Fix,
            UnidArg::Regularize => Unidentifiable::Regularize {
                length_sigma: 0.01,
                angle_sigma: 1f64.to_radians(),
            },
            UnidArg::Keep => Unidentifiable::Keep,
        },
        ..Default::default()
    };
    opts.solver.solver = match args.solver {
        SolverArg::Lm => SolverKind::Lm,
        SolverArg::NelderMead => SolverKind::NelderMead,
    };
    opts.solver.nm_objective = NmObjective::PaperDistance;
    opts.solver.nm_restarts = args.restarts;
    opts.solver.seed = args.seed;
    let mut cal = calibrate(&robot, Start::new(&start, &start_name), &obs, &opts)?;
    let mut all_skipped = skipped_load;
    all_skipped.append(&mut cal.skipped);
    cal.skipped = all_skipped;

    let stds = std_by_slot(&robot, &cal);
    let mut json: serde_json::Value = serde_json::from_str(&cal.to_json_string())?;
    json["paper_table"] = paper_table_json(&robot, &cal.params.values, Some(&stds));
    let md = calibration_markdown(&robot, &cal);
    if let Some(out) = &args.out {
        write_json(out, &json)?;
        write_atomic(&out.with_extension("md"), md.as_bytes())?;
    }
    if args.json {
        emit_json(&json)?;
    } else {
        emit(&md)?;
    }
    if let Some(out) = &args.out {
        let said = format!(
            "wrote {} (the result: parameters, uncertainties, residuals) and {} (this report)",
            out.display(),
            out.with_extension("md").display()
        );
        // Standard output stays pure JSON with --json.
        if args.json {
            eprintln!("{said}");
        } else {
            emit(&format!("{said}\n"))?;
        }
    }
    for s in &cal.skipped {
        eprintln!("skipped pose {}: {}", s.id, s.reason);
    }
    for w in &cal.warnings {
        eprintln!("warning: {w}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `handeye evaluate`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
handeye evaluate --robot robots/robonaut_unit_a.json --set full_ds1 --data out/ds2\n  \
handeye evaluate --robot robots/robonaut_unit_a.json --params daily.json --data out/ds2b --json")]
pub struct EvaluateArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// Parameter set of the robot file.
    #[arg(long, conflicts_with = "params")]
    set: Option<String>,
    /// A calibration result (JSON) to evaluate.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Dataset directory or CSV log.
    #[arg(long)]
    data: PathBuf,
    /// CSV joint columns are in degrees.
    #[arg(long)]
    deg: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `handeye evaluate`.
pub fn run_evaluate(args: EvaluateArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let params = match (&args.set, &args.params) {
        (_, Some(p)) => handeye::calib::load_params(&robot, p)?,
        (s, None) => robot.params(s.as_deref())?.clone(),
    };
    let (obs, mut skipped) = load_observations(&robot, &args.data, args.deg, &params)?;
    let (stats, mut more) = evaluate(&robot, &params, &obs);
    skipped.append(&mut more);
    if stats.n == 0 {
        return Err(no_usable(&args.data, &skipped));
    }
    for s in &skipped {
        eprintln!("skipped pose {}: {}", s.id, s.reason);
    }
    if args.json {
        let v = serde_json::json!({
            "mean_error_mm": stats.mean * 1000.0,
            "rms_error_mm": stats.rms * 1000.0,
            "max_error_mm": stats.max * 1000.0,
            "median_error_mm": stats.median * 1000.0,
            "poses": stats.n,
            "skipped": skipped.len(),
        });
        emit_json(&v)?;
    } else {
        emit(&format!(
            "{} poses: mean {:.2} mm, RMS {:.2} mm, median {:.2} mm, max {:.2} mm ({} skipped)\n",
            stats.n,
            stats.mean * 1000.0,
            stats.rms * 1000.0,
            stats.median * 1000.0,
            stats.max * 1000.0,
            skipped.len()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The error of a dataset or log none of whose poses can be used, with the reasons.
fn no_usable(data: &std::path::Path, skipped: &[handeye::calib::Skipped]) -> anyhow::Error {
    let mut reasons: Vec<String> = skipped
        .iter()
        .take(5)
        .map(|s| format!("  pose {}: {}", s.id, s.reason))
        .collect();
    if skipped.len() > 5 {
        reasons.push(format!("  ... and {} more", skipped.len() - 5));
    }
    anyhow::Error::msg(format!(
        "{}: no usable pose ({} skipped):\n{}",
        data.display(),
        skipped.len(),
        reasons.join("\n")
    ))
}

/// The rotation weight of `--rotation-mrad-per-mm` (mrad per mm = rad per m), or none with
/// `--positions-only`.
pub fn rotation_weight(positions_only: bool, mrad_per_mm: f64) -> anyhow::Result<Option<f64>> {
    if positions_only {
        return Ok(None);
    }
    if !(mrad_per_mm.is_finite() && mrad_per_mm > 0.0) {
        return Err(anyhow::Error::msg(
            "--rotation-mrad-per-mm must be a positive number (or give --positions-only)",
        ));
    }
    Ok(Some(mrad_per_mm))
}
