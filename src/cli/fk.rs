//! `handeye fk`: forward kinematics of a robot file, printed as JSON.

use super::{emit_json, CliResult};
use handeye::robot::{ChainId, JointKind, Robot};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `handeye fk`.
#[derive(clap::Args, Debug)]
#[command(
    allow_negative_numbers = true,
    after_help = "Two forms:\n  \
--chain arm|head|NAME --joints v1,...,vn   prints {\"chain\", \"set\", \"pose\"}: the chain's last DH frame in its own \
base frame (A_1...A_n only: no mount, no camera), a 4x4 row-major matrix in metres.\n  \
--arm v1,...,vn [--head h1,...,hm]    prints {\"fixture_in_eye_m\": [x, y, z]}: the fixture centre in the \
camera's optical frame (OpenCV: x right, y down, z forward); --head for a head with joints.\n\n\
Joint values are radians (metres for prismatic joints); --deg reads revolute values in degrees.\n\n\
Examples:\n  handeye fk --robot robots/robonaut_unit_a.json --chain arm --joints 0,0,0,0,0,0,0\n  \
handeye fk --robot robots/robonaut_unit_a.json --set full_ds1 --arm 10,-80,0,-60,0,0,0 --head 0,0,0 --deg\n  \
handeye fk --robot robots/robonaut_unit_b.json --fixture left --arm -10,80,0,60,0,0,0 --head 0,0,0 --deg"
)]
pub struct FkArgs {
    /// Robot file (JSON, e.g. robots/robonaut_unit_a.json).
    #[arg(long)]
    robot: PathBuf,
    /// Parameter set of the robot file (default: the file's `default_set`).
    #[arg(long)]
    set: Option<String>,
    /// Which chain `--joints` is for: `arm` (a one-arm robot's), `head`, or an arm's name (`right`,
    /// `left`).
    #[arg(long, requires = "joints", conflicts_with_all = ["arm", "head"])]
    chain: Option<String>,
    /// Joint values of `--chain`, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        requires = "chain",
        allow_hyphen_values = true
    )]
    joints: Option<Vec<f64>>,
    /// Arm joint values, comma-separated: the fixture in the eye frame (with --head for a robot
    /// whose head has joints).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    arm: Option<Vec<f64>>,
    /// Head joint values, comma-separated (leave it out, or give --head '', for a fixed camera).
    #[arg(long, value_delimiter = ',', requires = "arm", num_args = 0..=1, default_missing_value = "", allow_hyphen_values = true)]
    head: Option<Vec<String>>,
    /// With --arm: whose fixture, by arm name, for a robot with several arms.
    #[arg(long, requires = "arm")]
    fixture: Option<String>,
    /// Read revolute joint values in degrees.
    #[arg(long)]
    deg: bool,
}

/// The chain a name gives: `head`, an arm's name, or `arm` for a one-arm robot.
fn chain_of(robot: &Robot, name: &str) -> anyhow::Result<ChainId> {
    let rig = &robot.rig;
    if let Some(c) = rig.chain_by_name(name) {
        return Ok(c);
    }
    if name == "arm" && rig.n_arms() == 1 {
        return Ok(ChainId::Arm(0));
    }
    Err(anyhow::Error::msg(format!(
        "`{name}` is not a chain of {}: its chains are {}",
        robot.origin,
        rig.chains()
            .into_iter()
            .map(|c| rig.chain_name(c).to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )))
}

/// Converts CLI joint values to SI, checking they are finite.
fn joint_values(
    robot: &Robot,
    chain: ChainId,
    values: &[f64],
    deg: bool,
) -> anyhow::Result<Vec<f64>> {
    let joints = robot.rig.readings(chain);
    if values.len() != joints.len() {
        return Err(anyhow::Error::msg(format!(
            "the {} chain of {} has {} joints ({}) but {} values were given",
            robot.rig.chain_name(chain),
            robot.origin,
            joints.len(),
            joints
                .iter()
                .map(|j| j.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            values.len()
        )));
    }
    values
        .iter()
        .zip(joints)
        .enumerate()
        .map(|(i, (&v, j))| {
            if !v.is_finite() {
                return Err(anyhow::Error::msg(format!(
                    "{} joint {} ({}) is {v}: joint values must be finite numbers",
                    robot.rig.chain_name(chain),
                    i + 1,
                    j.name
                )));
            }
            Ok(if deg && j.kind == JointKind::Revolute {
                v.to_radians()
            } else {
                v
            })
        })
        .collect()
}

/// Runs `handeye fk`.
pub fn run(args: FkArgs) -> CliResult {
    let robot = Robot::load(&args.robot)?;
    let set_name = args
        .set
        .clone()
        .unwrap_or_else(|| robot.default_set.clone());
    let params = robot.params(Some(&set_name))?;
    let out = match (args.chain.as_deref(), &args.joints, &args.arm, &args.head) {
        (Some(c), Some(values), None, None) => {
            let chain = chain_of(&robot, c)?;
            let q = joint_values(&robot, chain, values, args.deg)?;
            let pose = robot.rig.chain_pose(params, chain, &q)?;
            serde_json::json!({"chain": robot.rig.chain_name(chain), "set": set_name, "pose": pose.to_rows()})
        }
        (None, None, Some(arm), head) => {
            if head.is_none() && !robot.rig.joints(ChainId::Head).is_empty() {
                return Err(anyhow::Error::msg(format!(
                    "{}: the head has {} joint(s) ({}): give their values with --head",
                    robot.origin,
                    robot.rig.joints(ChainId::Head).len(),
                    robot
                        .rig
                        .joints(ChainId::Head)
                        .iter()
                        .map(|j| j.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            let head: Vec<f64> = head
                .iter()
                .flatten()
                .filter(|s| !s.trim().is_empty())
                .map(|s| {
                    s.trim()
                        .parse::<f64>()
                        .map_err(|_| anyhow::Error::msg(format!("--head: `{s}` is not a number")))
                })
                .collect::<Result<_, _>>()?;
            let which = match (&args.fixture, robot.rig.n_arms()) {
                (Some(name), _) => match chain_of(&robot, name)? {
                    ChainId::Arm(k) => k,
                    ChainId::Head | ChainId::Torso => {
                        return Err(anyhow::Error::msg("--fixture names an arm, not the head"))
                    }
                },
                (None, 1) => 0,
                (None, n) => {
                    return Err(anyhow::Error::msg(format!(
                        "{} has {n} arms: say whose fixture --arm moves with --fixture NAME",
                        robot.origin
                    )))
                }
            };
            let qa = joint_values(&robot, ChainId::Arm(which), arm, args.deg)?;
            let qh = joint_values(&robot, ChainId::Head, &head, args.deg)?;
            let p = robot.rig.fixture_in_eye_of(params, which, &qa, &qh)?;
            serde_json::json!({"fixture_in_eye_m": [p.x, p.y, p.z]})
        }
        _ => return Err(anyhow::Error::msg(
            "give either --chain NAME with --joints, or --arm (with --head where the head has joints; see handeye fk --help)",
        )),
    };
    emit_json(&out)?;
    Ok(ExitCode::SUCCESS)
}
