//! `handeye plan`: the poses that calibrate the robot best, as a CSV the robot can run.

use super::calibrate::{selection_of, ModeArg};
use super::data::start_params;
use super::{emit, CliResult};
use handeye::io::write_atomic;
use handeye::plan::{
    plan, plan_columns, plan_csv, sample_candidates, Candidate, Criterion, MeasurementModel,
    PlanOptions,
};
use handeye::robot::{ChainId, JointKind, Robot};
use handeye::sim::poses::PoseOptions;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye plan`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
handeye plan --robot robots/jpl_modular_5dof.json --mode full --poses 20 --out poses.csv\n  \
handeye plan --robot fixtures/panda_mdh.json --mode full --camera-mount --fixture --poses 30 \\\n    --candidates 4000 --criterion d --deg --out panda_poses.csv\n  \
handeye plan --robot fixtures/panda_mdh.json --start last.json --noise-from fixtures/panda_log.csv --deg \\\n    --mode daily --poses 20 --out poses.csv   # the measurement model from the last session\n\n\
The CSV has `id` and one column per joint (the arm's, then the head's, aimed), radians or degrees with --deg: \
the CSV log format without x,y,z. Run the poses, fill in the measured ball (or record a bag and import it), \
and give the file to `calibrate`. Candidates are judged by the start model only: the ball in view in both \
images with a margin, at a depth the stereo head measures, the neck aimed at it, no collision, nothing hiding it.")]
pub struct PlanArgs {
    /// Robot file.
    #[arg(long)]
    robot: PathBuf,
    /// Daily (joint offsets) or full (every non-trivial DH parameter, ties kept).
    #[arg(long, value_enum, conflicts_with = "params")]
    mode: Option<ModeArg>,
    /// Instead of a mode: exactly these parameters (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    params: Option<Vec<String>>,
    /// Also free the fixture point in the hand.
    #[arg(long)]
    fixture: bool,
    /// Also free the 6-DOF camera mount.
    #[arg(long)]
    camera_mount: bool,
    /// The model the robot starts from: a set of the robot file or a result file (RESULT.json).
    #[arg(long)]
    start: Option<String>,
    /// Poses to plan.
    #[arg(long)]
    poses: usize,
    /// Random candidates to choose from.
    #[arg(long, default_value_t = 2000, conflicts_with = "from")]
    candidates: usize,
    /// Candidates from a CSV (`id` and the joint columns, as the output).
    #[arg(long)]
    from: Option<PathBuf>,
    /// d (D-optimal, default), a, e, o1 or o4.
    #[arg(long, default_value = "d")]
    criterion: String,
    /// Joint columns in degrees (output, and the --from and --noise-from CSV input).
    #[arg(long)]
    deg: bool,
    /// Skip the collision and occlusion checks (the ball in view is still required).
    #[arg(long)]
    no_geometry_checks: bool,
    /// The calibration's prior, LENGTH_MM,ANGLE_DEG (as `calibrate --prior`): poses then go where
    /// the prior leaves the parameters loose.
    #[arg(long)]
    prior: Option<String>,
    /// An isotropic model error added to the measurement model, mm: the model error your last
    /// calibration reported (the errors the kinematic model does not describe). Default: the
    /// `model_error_sigma_m` of the --start result file, else 0.
    #[arg(long)]
    model_sigma_mm: Option<f64>,
    /// Fit the measurement noise to the data of an earlier session (a dataset directory or a CSV
    /// log, as `calibrate --data`): along and across the view ray as powers of the range, from
    /// the covariances the finder reported, or, for measurements without any, from the residuals
    /// of the --start result (the calibration that data went into). Default: the stereo
    /// sphere-fit model of the robot file's head.
    #[arg(long)]
    noise_from: Option<PathBuf>,
    /// How far off the measurement model may be: candidates are scored under the models this
    /// factor spans (each noise term this many times larger, all of it larger and smaller, the
    /// range dependence a power off) and the poses good under all of them chosen; 1: the assumed
    /// model alone.
    #[arg(long, default_value_t = handeye::plan::DEFAULT_ROBUST_FACTOR)]
    robust: f64,
    /// Seed of the candidates.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the poses here (CSV).
    #[arg(long)]
    out: PathBuf,
    /// Print the plan's report as JSON.
    #[arg(long)]
    json: bool,
}

fn read_candidates(robot: &Robot, path: &PathBuf, deg: bool) -> anyhow::Result<Vec<Candidate>> {
    let err = |m: String| anyhow::Error::msg(format!("{}: {m}", path.display()));
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| err(format!("cannot read: {e}")))?;
    let header = rdr.headers().map_err(|e| err(e.to_string()))?.clone();
    let names = plan_columns(robot);
    let cols: Vec<usize> = names
        .iter()
        .map(|(_, n, _)| {
            header
                .iter()
                .position(|h| h == n)
                .ok_or_else(|| err(format!("no column `{n}` (the robot file's joint)")))
        })
        .collect::<anyhow::Result<_>>()?;
    let mut out = Vec::new();
    for (line, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| err(e.to_string()))?;
        let mut c = Candidate {
            q_arm: Vec::new(),
            q_head: Vec::new(),
        };
        for ((chain, name, kind), &k) in names.iter().zip(&cols) {
            let v: f64 = rec
                .get(k)
                .and_then(|s| s.parse().ok())
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| err(format!("row {}: `{name}` is not a finite number", line + 2)))?;
            let v = if deg && *kind == JointKind::Revolute {
                v.to_radians()
            } else {
                v
            };
            match chain {
                ChainId::Arm(_) => c.q_arm.push(v),
                ChainId::Head => c.q_head.push(v),
                // Never a source: the torso's readings lead its chains'.
                ChainId::Torso => {}
            }
        }
        out.push(c);
    }
    Ok(out)
}

/// What the --start result file says about its fit (model error, effective parameters), where
/// --start is a result file.
fn result_fit(start: Option<&str>) -> anyhow::Result<Option<(Option<f64>, f64)>> {
    match start.filter(|s| s.ends_with(".json")) {
        Some(path) => Ok(Some(handeye::calib::load_fit(std::path::Path::new(path))?)),
        None => Ok(None),
    }
}

/// The measurement model `plan` assumes, from the options (see [`PlanArgs`]).
fn measurement_model(
    args: &PlanArgs,
    robot: &Robot,
    start: &handeye::robot::Params,
) -> anyhow::Result<MeasurementModel> {
    handeye::plan::check_robust_factor(args.robust)
        .map_err(|e| anyhow::Error::msg(format!("--robust {e}")))?;
    if let Some(m) = args.model_sigma_mm {
        if !(m.is_finite() && m >= 0.0) {
            return Err(anyhow::Error::msg(format!(
                "--model-sigma-mm {m}: must be a non-negative number of mm"
            )));
        }
    }
    let session =
        result_fit(args.start.as_deref())?.map(|(model_error_m, effective_parameters)| {
            handeye::plan::SessionFit {
                params: start,
                model_error_m,
                effective_parameters,
            }
        });
    let mut m = match &args.noise_from {
        None => MeasurementModel {
            robust_factor: args.robust,
            model_sigma_m: session.and_then(|s| s.model_error_m).unwrap_or(0.0),
            ..MeasurementModel::default()
        },
        Some(path) => {
            let (obs, _) = super::data::load_observations(robot, path, args.deg, start)?;
            MeasurementModel::from_session(robot, &obs, session, args.robust)
                .map_err(|e| anyhow::Error::msg(format!("--noise-from {}: {e}", path.display())))?
        }
    };
    if let Some(mm) = args.model_sigma_mm {
        m.model_sigma_m = mm / 1000.0;
    }
    Ok(m)
}

/// The measurement model in one line.
fn describe(m: &MeasurementModel) -> String {
    let noise = match &m.fitted {
        Some(f) => format!(
            "fitted to {} measurements' {} at {:.2}-{:.2} m: along the ray {:.3} mm x r^{:.2}, across {:.3} mm x r^{:.2} (r in m)",
            f.measurements,
            match f.source {
                handeye::plan::NoiseSource::Covariances => "covariances",
                handeye::plan::NoiseSource::Residuals => "residuals",
            },
            f.range_m[0],
            f.range_m[1],
            f.along_at_1m_m * 1e3,
            f.along_power,
            f.across_at_1m_m * 1e3,
            f.across_power
        ),
        None => format!(
            "the stereo sphere fit ({} px disparity noise)",
            m.sigma_disparity_px
        ),
    };
    let robust = if m.robust_factor > 1.0 {
        format!("; scored under the models {}x off", m.robust_factor)
    } else {
        String::new()
    };
    format!(
        "{noise}, plus {:.2} mm model error{robust}",
        m.model_sigma_m * 1e3
    )
}

/// Runs `handeye plan`.
pub fn run(args: PlanArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let (start, start_name) = start_params(&robot, args.start.as_deref())?;
    let selection = selection_of(
        args.mode,
        args.params.as_deref(),
        handeye::calib::Extras {
            fixture: args.fixture,
            camera_mount: args.camera_mount,
            ..Default::default()
        },
    )?;
    let criterion = Criterion::parse(&args.criterion).ok_or_else(|| {
        anyhow::Error::msg(format!(
            "--criterion `{}`: use d, a, e, o1 or o4",
            args.criterion
        ))
    })?;
    let pose = PoseOptions {
        aim_jitter: 0.0,
        ..PoseOptions::default()
    };
    let stereo = robot.stereo.ok_or_else(|| {
        anyhow::Error::msg(format!(
            "{}: no `stereo` section: planning needs the camera to check the ball is in view; {}",
            args.robot.display(),
            handeye::robot::ADD_STEREO
        ))
    })?;
    let (cands, rejected) = candidates(&args, &robot, &start, &pose, &stereo)?;
    let measurement = measurement_model(&args, &robot, &start)?;
    let opts = PlanOptions {
        selection,
        poses: args.poses,
        criterion,
        measurement,
        seed: args.seed,
        prior: args
            .prior
            .as_deref()
            .map(super::calibrate::parse_prior)
            .transpose()?,
    };
    let t0 = std::time::Instant::now();
    let p = plan(&robot, &start, &cands, &opts)?;
    let plan_s = t0.elapsed().as_secs_f64();
    let csv = plan_csv(&robot, &cands, &p.chosen, args.deg);
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", dir.display())))?;
    }
    write_atomic(&args.out, csv.as_bytes())?;
    if args.json {
        let mut v = serde_json::to_value(&p)?;
        v["candidates"] = serde_json::json!(cands.len());
        v["rejected"] = serde_json::json!(rejected);
        v["start"] = serde_json::json!(start_name);
        v["plan_time_s"] = serde_json::json!(plan_s);
        super::emit_json(&v)?;
    } else {
        emit(&format!(
            "wrote {}: {} poses from {} candidates ({} rejected by the start model `{start_name}`), {:?}-optimal: criterion {:.4}\n\
             measurement model: {}\n\
             predicted error of the calibrated ball over the candidates (from the covariance): {:.3} mm RMS\n\
             free: {} ({} fixed as unidentifiable{}); rank {} of {}, condition {:.3e}\n\
             joint-space travel {:.2} rad (random order {:.2} rad); planned in {:.2} s\n",
            args.out.display(),
            p.chosen.len(),
            cands.len(),
            rejected,
            p.criterion,
            p.criterion_value,
            describe(&p.measurement),
            p.predicted_rms_m * 1e3,
            p.free.len(),
            p.fixed_unidentifiable.len(),
            if p.fixed_unidentifiable.is_empty() {
                String::new()
            } else {
                format!(": {}", p.fixed_unidentifiable.join(", "))
            },
            p.identifiability.rank,
            p.identifiability.n_params,
            p.identifiability.condition_number,
            p.path_length,
            p.random_order_path_length,
            plan_s
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The candidate poses and how many the start model rejected: `--from`'s, checked as a sampled
/// one is (in view, within limits, and unless `--no-geometry-checks` free of collisions), or
/// `--candidates` sampled.
fn candidates(
    args: &PlanArgs,
    robot: &Robot,
    start: &handeye::robot::Params,
    pose: &PoseOptions,
    stereo: &handeye::robot::Stereo,
) -> Result<(Vec<Candidate>, usize), anyhow::Error> {
    Ok(match &args.from {
        Some(f) => {
            let all = read_candidates(robot, f, args.deg)?;
            let mut scene = if args.no_geometry_checks {
                None
            } else {
                Some(
                    handeye::sim::scene::Scene::new(robot, start, &Default::default())
                        .map_err(anyhow::Error::msg)?,
                )
            };
            let n = all.len();
            let kept: Vec<Candidate> = all
                .into_iter()
                .filter(|c| {
                    handeye::plan::reject(
                        robot,
                        start,
                        &c.q_arm,
                        &c.q_head,
                        pose,
                        stereo,
                        scene.as_mut(),
                    )
                    .is_none()
                })
                .collect();
            let r = n - kept.len();
            (kept, r)
        }
        None => sample_candidates(
            robot,
            start,
            args.candidates,
            args.seed,
            pose,
            !args.no_geometry_checks,
        )?,
    })
}
