//! `handeye import-urdf`: a URDF's chain as a modified-DH robot file.

use super::{emit, CliResult};
use crate::io::write_atomic;
use crate::robot::urdf_import::{import_urdf, HeadSpec, UrdfSpec};
use crate::robot::Robot;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye import-urdf`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
handeye import-urdf fixtures/urdf/panda.urdf --base panda_link0 --tip panda_link8 \\\n    --fixture 0,0,0.1 --radius 0.03 --out robots/panda.json\n  \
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
    /// The head (neck) chain's base link, fixed to --base.
    #[arg(long, requires_all = ["head_tip", "camera_link"])]
    head_base: Option<String>,
    /// The head chain's last link.
    #[arg(long, requires = "head_base")]
    head_tip: Option<String>,
    /// The camera's optical-frame link (x right, y down, z forward), fixed to --head-tip.
    #[arg(long, requires = "head_base")]
    camera_link: Option<String>,
    /// The ball's centre in the tip link's frame, m: X,Y,Z.
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    fixture: String,
    /// The ball's radius, m.
    #[arg(long, default_value_t = 0.0381)]
    radius: f64,
    /// The robot file's name (default: the URDF's).
    #[arg(long)]
    name: Option<String>,
    /// Write the robot file here.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `handeye import-urdf`.
pub fn run(args: ImportUrdfArgs) -> CliResult {
    let f: Vec<f64> = args
        .fixture
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| {
            anyhow::Error::msg(format!(
                "--fixture `{}`: give the ball's centre in the tip link as X,Y,Z in metres",
                args.fixture
            ))
        })?;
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
        radius: args.radius,
        name: args.name.clone(),
    };
    let mut v = import_urdf(&args.urdf, &spec)?;
    // The URDF as the robot file will name it: relative to the file's own directory.
    let dir = args.out.parent().unwrap_or(std::path::Path::new(""));
    if let Some(d) = dir.to_str().filter(|d| !d.is_empty()) {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::Error::msg(format!("cannot create {d}: {e}")))?;
    }
    v["urdf"]["file"] = crate::io::relative_to(&args.urdf, dir)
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
    let names = |c| {
        robot
            .rig
            .joints(c)
            .iter()
            .map(|j| j.name.clone())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let arms = (0..robot.rig.n_arms())
        .map(|k| {
            let c = crate::robot::ChainId::Arm(k);
            format!(
                "{} {} joint(s) ({})",
                robot.rig.chain_name(c),
                robot.rig.joints(c).len(),
                names(c)
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    emit(&format!(
        "wrote {}: {arms}, head {} joint(s){}\n",
        args.out.display(),
        robot.rig.joints(crate::robot::ChainId::Head).len(),
        if robot.rig.joints(crate::robot::ChainId::Head).is_empty() {
            String::new()
        } else {
            format!(" ({})", names(crate::robot::ChainId::Head))
        }
    ))?;
    Ok(ExitCode::SUCCESS)
}
