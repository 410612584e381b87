//! `handeye import-urdf`: a URDF's chain as a modified-DH robot file.

use super::{emit, CliResult};
use handeye::io::write_atomic;
use handeye::robot::urdf_import::{import_urdf_checked, HeadSpec, UrdfSpec};

/// The ball's radius when none is given: Robonaut's fixture (3.81 cm).
const DEFAULT_RADIUS_M: f64 = 0.0381;
use handeye::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye import-urdf`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
handeye import-urdf fixtures/urdf/panda.urdf --base panda_link0 --tip panda_link8 \\\n    --fixture 0.03,0,0.1 --radius 0.03 --out robots/panda.json\n  \
handeye import-urdf fixtures/urdf/ur5_robot.urdf --base base_link --tip tool0 --fixture 0.04,0,0.05 \\\n    --radius 0.025 --camera-xyz-rpy 1.5,0,0.7,-1.92,0,1.57 --stereo 525,525,319.5,239.5,640,480,0.075,9 \\\n    --out robots/ur5_fixed_camera.json\n  \
handeye import-urdf fixtures/urdf/baxter.urdf --base base --tip right_hand_link \\\n    --head-base base --head-tip head --camera-link head_camera_link --out robots/baxter_right.json\n  \
handeye import-urdf fixtures/urdf/baxter.urdf --base base --arms right=right_hand_link,left=left_hand_link \\\n    --head-base base --head-tip head --camera-link head_camera_link --out robots/baxter.json\n\n\
The robot file is in metres and radians. Fixed joints are merged; each joint's zero position becomes its \
theta (revolute) or d (prismatic) offset; parallel axes get d = 0. The written file's forward kinematics \
equal the URDF's: the import checks 50 configurations within the limits and fails above 1e-9 m. \
A joint the modified-DH model cannot represent (floating, planar, spherical, mimic) is an error naming it.")]
pub struct ImportUrdfArgs {
    /// The URDF file.
    urdf: PathBuf,
    /// The arm's base link (the robot file's body frame).
    #[arg(long)]
    base: String,
    /// The arm's last link (hand, flange or tool).
    #[arg(long, required_unless_present = "arms", conflicts_with = "arms")]
    tip: Option<String>,
    /// Several arms sharing --base and the head, as NAME=TIP_LINK,... (e.g.
    /// `right=right_hand_link,left=left_hand_link`): the file gets `arms` (in name order), each with the ball at
    /// --fixture in its tip link.
    #[arg(long, value_delimiter = ',')]
    arms: Option<Vec<String>>,
    /// A torso (a lift, a waist) from --base to this link: the arms whose tips and the head
    /// whose base hang below it ride on it (their chains start there), and its readings lead
    /// theirs.
    #[arg(long)]
    torso_tip: Option<String>,
    /// The head (neck) chain's base link, fixed to --base (or to --torso-tip).
    #[arg(long, requires_all = ["head_tip", "camera_link"])]
    head_base: Option<String>,
    /// The head chain's last link.
    #[arg(long, requires = "head_base")]
    head_tip: Option<String>,
    /// The camera's optical-frame link (x right, y down, z forward), fixed to --head-tip.
    #[arg(long, requires = "head_base")]
    camera_link: Option<String>,
    /// The ball's centre in the tip link's frame, m: X,Y,Z (default: the tip link's origin, with a
    /// warning: a ball on the last joint's axis leaves that joint's offset unidentifiable).
    #[arg(long, allow_hyphen_values = true)]
    fixture: Option<String>,
    /// The ball's radius, m (default: Robonaut's 0.0381, with a warning).
    #[arg(long)]
    radius: Option<f64>,
    /// The stereo head, for plan, simulate and detect: FX,FY,CX,CY,W,H,BASELINE[,WINDOW] (pixels,
    /// metres; WINDOW the matcher's block size in px). From the left camera's CameraInfo K and the
    /// right one's P (baseline = -Tx / fx).
    #[arg(long, allow_hyphen_values = true)]
    stereo: Option<String>,
    /// A fixed camera (no head chain): its optical frame (x right, y down, z forward) in --base's
    /// frame, X,Y,Z,ROLL,PITCH,YAW (m, rad; URDF's rpy). Without it the camera sits at the base
    /// link's origin.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "head_base")]
    camera_xyz_rpy: Option<String>,
    /// The robot file's name (default: the URDF's).
    #[arg(long)]
    name: Option<String>,
    /// Write the robot file here.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `handeye import-urdf`.
pub fn run(args: ImportUrdfArgs) -> CliResult {
    let (spec, stereo, camera) = parse_spec(&args)?;
    let (mut v, worst) = import_urdf_checked(&args.urdf, &spec)?;
    if let Some(st) = &stereo {
        let (w, h) = (st[4], st[5]);
        if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0) {
            return Err(anyhow::Error::msg(format!(
                "--stereo: the image size {w} x {h} must be whole pixels"
            )));
        }
        let mut s = serde_json::json!({
            "width": w as u32, "height": h as u32,
            "fx": st[0], "fy": st[1], "cx": st[2], "cy": st[3], "baseline": st[6],
            "rationale": "From import-urdf --stereo.",
        });
        if let Some(win) = st.get(7) {
            s["matcher_window_px"] = (*win).into();
        }
        v["stereo"] = s;
    }
    if let Some(c) = &camera {
        v["head"]["mount"] = serde_json::json!({
            "xyz": [c[0], c[1], c[2]], "rpy": [c[3], c[4], c[5]],
            "rationale": "The fixed camera's optical frame in the base link, from import-urdf --camera-xyz-rpy.",
        });
    }
    // The URDF as the robot file will name it: relative to the file's own directory.
    let dir = args.out.parent().unwrap_or(std::path::Path::new(""));
    if let Some(d) = dir.to_str().filter(|d| !d.is_empty()) {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {d}: {e}")))?;
    }
    v["urdf"]["file"] = handeye::io::relative_to(&args.urdf, dir)
        .display()
        .to_string()
        .into();
    let mut text = serde_json::to_string_pretty(&v)?;
    text.push('\n');
    // The file must load as a robot before anything is written.
    let robot = Robot::from_json(&text, &args.out.display().to_string())?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {}: {e}", dir.display())))?;
    }
    write_atomic(&args.out, text.as_bytes())?;
    let arms = chains_summary(&robot);
    emit(&format!(
        "wrote {}: {arms}, head {} joint(s){}\nchecked against the URDF's own chain on 50 configurations within the limits: largest difference {worst:.1e} m (at most {:.0e})\n",
        args.out.display(),
        robot.rig.joints(handeye::robot::ChainId::Head).len(),
        if robot.rig.joints(handeye::robot::ChainId::Head).is_empty() {
            String::new()
        } else {
            format!(" ({})", joint_names(&robot, handeye::robot::ChainId::Head))
        },
        handeye::robot::urdf_import::FK_TOLERANCE_M,
    ))?;
    warn_about_defaults(&args, &robot, camera.is_some());
    Ok(ExitCode::SUCCESS)
}

/// The conversion's spec, and the `--stereo` and `--camera-xyz-rpy` numbers as given.
type Parsed = (UrdfSpec, Option<Vec<f64>>, Option<Vec<f64>>);

/// The conversion's spec from the flags, with the `--stereo` and `--camera-xyz-rpy` numbers.
fn parse_spec(args: &ImportUrdfArgs) -> Result<Parsed, anyhow::Error> {
    let numbers = |flag: &str, text: &str, counts: &[usize], what: &str| {
        text.split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<Vec<f64>, _>>()
            .ok()
            .filter(|v| counts.contains(&v.len()) && v.iter().all(|x| x.is_finite()))
            .ok_or_else(|| anyhow::Error::msg(format!("{flag} `{text}`: give {what}")))
    };
    let f = match &args.fixture {
        Some(t) => numbers(
            "--fixture",
            t,
            &[3],
            "the ball's centre in the tip link as X,Y,Z in metres",
        )?,
        None => vec![0.0; 3],
    };
    let stereo = args
        .stereo
        .as_deref()
        .map(|t| {
            numbers(
                "--stereo",
                t,
                &[7, 8],
                "FX,FY,CX,CY,W,H,BASELINE[,WINDOW] (pixels and metres)",
            )
        })
        .transpose()?;
    let camera = args
        .camera_xyz_rpy
        .as_deref()
        .map(|t| {
            numbers(
                "--camera-xyz-rpy",
                t,
                &[6],
                "X,Y,Z,ROLL,PITCH,YAW (metres and radians)",
            )
        })
        .transpose()?;
    let arms: Vec<(String, String)> = match &args.arms {
        None => Vec::new(),
        Some(list) => list
            .iter()
            .map(|a| {
                a.split_once('=')
                    .map(|(n, t)| (n.trim().to_string(), t.trim().to_string()))
                    .filter(|(n, t)| !n.is_empty() && !t.is_empty())
                    .ok_or_else(|| anyhow::Error::msg(format!("--arms `{a}`: give NAME=TIP_LINK")))
            })
            .collect::<Result<_, _>>()?,
    };
    let (tip, arm_name, more_arms) = match (&args.tip, arms.split_first()) {
        (Some(t), _) => (t.clone(), None, Vec::new()),
        (None, Some(((n, t), rest))) => (t.clone(), Some(n.clone()), rest.to_vec()),
        (None, None) => return Err(anyhow::Error::msg("give --tip or --arms")),
    };
    let spec = UrdfSpec {
        base: args.base.clone(),
        tip,
        more_arms,
        arm_name,
        head: args.head_base.clone().map(|b| HeadSpec {
            base: b,
            tip: args.head_tip.clone().expect("clap requires it"),
            camera: args.camera_link.clone().expect("clap requires it"),
        }),
        fixture: [f[0], f[1], f[2]],
        radius: args.radius.unwrap_or(DEFAULT_RADIUS_M),
        name: args.name.clone(),
        torso_tip: args.torso_tip.clone(),
    };
    Ok((spec, stereo, camera))
}

/// A chain's joint names, comma-separated.
fn joint_names(robot: &Robot, c: handeye::robot::ChainId) -> String {
    robot
        .rig
        .joints(c)
        .iter()
        .map(|j| j.name.clone())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The arms (and the torso, and what it carries) in words.
fn chains_summary(robot: &Robot) -> String {
    let names = |c| joint_names(robot, c);
    let arms = (0..robot.rig.n_arms())
        .map(|k| {
            let c = handeye::robot::ChainId::Arm(k);
            format!(
                "{} {} joint(s) ({})",
                robot.rig.chain_name(c),
                robot.rig.joints(c).len(),
                names(c)
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let rig = &robot.rig;
    let torso = handeye::robot::ChainId::Torso;
    if rig.joints(torso).is_empty() {
        arms
    } else {
        format!(
            "torso {} joint(s) ({}) carrying {}; {arms}",
            rig.joints(torso).len(),
            names(torso),
            rig.chains()
                .into_iter()
                .filter(|&c| rig.on_torso(c))
                .map(|c| rig.chain_name(c).to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// What the user left to the defaults, and what the file lacks for the commands that need it.
fn warn_about_defaults(args: &ImportUrdfArgs, robot: &Robot, camera_given: bool) {
    if args.radius.is_none() {
        eprintln!(
            "warning: no --radius: the ball's radius is Robonaut's {DEFAULT_RADIUS_M} m; give your fixture's (fixture.radius in the file)"
        );
    }
    if args.fixture.is_none() {
        eprintln!(
            "warning: no --fixture: the ball sits at the tip link's origin, usually on the last joint's axis, where that joint cannot move it (calibration then fixes its offset); give the ball's centre in the tip link as --fixture X,Y,Z"
        );
    }
    if robot.stereo.is_none() {
        eprintln!(
            "note: no stereo head in the file: calibrate and fk need none, but plan, simulate and detect do; give --stereo FX,FY,CX,CY,W,H,BASELINE[,WINDOW]"
        );
    }
    if args.head_base.is_none() && !camera_given {
        eprintln!(
            "note: no head chain and no --camera-xyz-rpy: the camera is at the base link's origin; give its pose, or calibrate it (calibrate --camera-mount)"
        );
    }
}
