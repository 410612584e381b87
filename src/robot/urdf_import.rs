//! A URDF's kinematic chain as this project's modified-DH robot file (`handeye import-urdf`).
//!
//! The chain between two links is walked at zero joint positions: fixed joints are merged, and
//! each moving joint becomes a line in the base frame (its origin and axis; a negative or arbitrary
//! axis direction just sets the line's direction, so a positive reading still turns or slides the
//! child the URDF's way). The MDH frames are then built on those lines (Craig's construction in this
//! project's indexing, `A_j = Trans(x, a_j) Rot(x, alpha_j) Trans(z, d_j) Rot(z, theta_j + q_j)`):
//!
//! - frame 0, the arm's mount in the base link: on joint 1's line, at the foot of the perpendicular
//!   from the base origin, with its x axis the base's x projected off the line (the base's y when x
//!   is along it). So `a_1 = alpha_1 = 0`, and for an arm whose first axis is the base's z axis
//!   (most) the mount is the identity;
//! - frame j (j < n): z on joint j's line, the origin at the foot of the common normal to joint
//!   j+1's line, x along that normal (of its two directions, the one nearer the previous x, so
//!   `theta_j` stays near zero and `a_{j+1}` takes the sign). Intersecting axes: x = +-z_j x z_{j+1}. **Parallel axes** (the
//!   common normal is not unique): the origin where the previous normal meets the line, so
//!   `d_j = 0`, the usual convention; coincident axes also keep x (`theta_j = 0`);
//! - frame n: on the last line where the previous normal meets it, x kept: `d_n = theta_n = 0`.
//!
//! Joint zero positions thereby become `theta` offsets (revolute) or `d` offsets (prismatic). The
//! fixture point, given in the tip link's frame, is carried into frame n. An optional head chain is
//! converted the same way; its base must hang off the arm's base link by fixed joints only, and the
//! camera link (the **optical** frame: x right, y down, z forward) must hang off the head's tip by
//! fixed joints. A joint the model cannot represent (floating, planar, spherical, a mimic joint, a
//! zero axis) is an error naming it, never a silently wrong model. Values within 1e-12 of zero (or,
//! for `alpha`, of a multiple of 90 degrees) are snapped to it, so that full calibration frees what
//! is really there; the forward kinematics then agree with the URDF's to about 1e-12 m.

use super::frame::Frame;
use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// What to convert.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfSpec {
    /// The arm's base link: the robot file's body frame.
    pub base: String,
    /// The arm's last link (the hand, flange or tool).
    pub tip: String,
    /// An optional head (neck) chain with its camera.
    pub head: Option<HeadSpec>,
    /// The fixture (ball) centre in the tip link's frame, m.
    pub fixture: [f64; 3],
    /// The ball's radius, m.
    pub radius: f64,
    /// The robot file's name (default: the URDF's robot name).
    pub name: Option<String>,
    /// Further arms sharing the base and the head, as (name, tip link), each holding a ball at
    /// `fixture` in its tip link: then the file has `arms`, the first named `arm_name`.
    pub more_arms: Vec<(String, String)>,
    /// The first arm's name when there are several (default `arm`).
    pub arm_name: Option<String>,
    /// A torso: the chain from `base` to this link (a lift, a waist). Every arm whose tip and a
    /// head whose base hang below it ride on it, mounted in its last frame.
    pub torso_tip: Option<String>,
}

impl UrdfSpec {
    /// Every arm as (name, tip link), the first from `tip`.
    pub fn arms(&self) -> Vec<(String, String)> {
        let first = self.arm_name.clone().unwrap_or_else(|| "arm".into());
        std::iter::once((first, self.tip.clone()))
            .chain(self.more_arms.iter().cloned())
            .collect()
    }
}

/// The head chain of a [`UrdfSpec`].
#[derive(Clone, Debug, PartialEq)]
pub struct HeadSpec {
    /// The head chain's base link (fixed to the arm's base link).
    pub base: String,
    /// The head chain's last link.
    pub tip: String,
    /// The camera's optical-frame link, fixed to the head's tip.
    pub camera: String,
}

/// Where a robot file came from, as `import-urdf` records it (the file's `urdf` section): the
/// URDF and the links it converted, so that `export --urdf` writes a calibration back into that
/// URDF (every name, mesh and link kept; only the calibrated joints' origins changed).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfSource {
    /// The URDF file: relative to the robot file's directory, or absolute.
    pub file: String,
    /// The arms' base link (the robot file's body frame).
    pub base: String,
    /// Each arm by the robot file's name for it, with its tip link.
    pub arms: Vec<UrdfArm>,
    /// The head chain and its camera link, if the file has one from the URDF.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head: Option<UrdfHead>,
    /// The parameter set whose kinematics equal the URDF's (the import's own).
    pub set: String,
    /// The torso's last link, if the file has a torso from the URDF.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torso: Option<String>,
}

/// An arm of a [`UrdfSource`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfArm {
    /// The robot file's name for the arm (`arm` for a one-arm file).
    pub name: String,
    /// Its tip link.
    pub tip: String,
}

/// The head of a [`UrdfSource`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfHead {
    /// The head chain's base link.
    pub base: String,
    /// Its last link.
    pub tip: String,
    /// The camera's optical-frame link.
    pub camera: String,
}

/// A URDF that cannot be converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct UrdfImportError {
    /// The URDF file.
    pub path: String,
    /// What is wrong, naming the link or joint.
    pub message: String,
}

/// A joint of the chain, as the conversion needs it.
struct ChainJoint<'u> {
    joint: &'u urdf_rs::Joint,
    /// The joint frame (parent link frame times origin) in the chain's base frame, at q = 0.
    frame: Frame,
}

/// A chain converted: the mount (frame 0 in the chain's base link), the MDH rows, the joints, and
/// the last DH frame in the base link at q = 0.
struct Converted {
    mount: Frame,
    rows: Vec<[f64; 4]>, // theta, d, alpha, a
    joints: Vec<Value>,
    last: Frame,
    /// The chain's tip link frame in the base link at q = 0.
    tip: Frame,
}

pub(crate) fn origin(j: &urdf_rs::Joint) -> Frame {
    Frame::from_xyz_rpy(*j.origin.xyz, *j.origin.rpy)
}

/// The joints from `from` down to `to` (`to` a descendant of `from`, or itself), in order.
pub(crate) fn path_down<'u>(
    urdf: &'u urdf_rs::Robot,
    from: &str,
    to: &str,
) -> Result<Vec<&'u urdf_rs::Joint>, String> {
    let by_child: BTreeMap<&str, &urdf_rs::Joint> = urdf
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let known = |l: &str| urdf.links.iter().any(|k| k.name == l);
    for l in [from, to] {
        if !known(l) {
            return Err(format!("no link `{l}` in the URDF"));
        }
    }
    let mut out = Vec::new();
    let mut at = to;
    while at != from {
        let Some(j) = by_child.get(at) else {
            return Err(format!(
                "link `{to}` is not below link `{from}` (the tree's root `{at}` is reached first)"
            ));
        };
        out.push(*j);
        at = j.parent.link.as_str();
        if out.len() > urdf.joints.len() {
            return Err("the URDF's joints form a loop".into());
        }
    }
    out.reverse();
    Ok(out)
}

/// The fixed transform of a path of fixed joints; a moving joint on it is an error.
fn fixed_path(joints: &[&urdf_rs::Joint], what: &str) -> Result<Frame, String> {
    let mut f = Frame::identity();
    for j in joints {
        if !matches!(j.joint_type, urdf_rs::JointType::Fixed) {
            return Err(format!(
                "joint `{}` between {what} moves: only fixed joints may lie there",
                j.name
            ));
        }
        f = f.compose(&origin(j));
    }
    Ok(f)
}

/// The transform of `link` in the frame of `base` when the two are joined by fixed joints only
/// (through a common ancestor if need be).
pub(crate) fn fixed_between(
    urdf: &urdf_rs::Robot,
    base: &str,
    link: &str,
) -> Result<Frame, String> {
    let by_child: BTreeMap<&str, &urdf_rs::Joint> = urdf
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let mut ancestors = vec![base];
    while let Some(j) = by_child.get(ancestors[ancestors.len() - 1]) {
        ancestors.push(j.parent.link.as_str());
        if ancestors.len() > urdf.joints.len() + 1 {
            return Err("the URDF's joints form a loop".into());
        }
    }
    let mut at = link;
    loop {
        if ancestors.contains(&at) {
            break;
        }
        match by_child.get(at) {
            Some(j) => at = j.parent.link.as_str(),
            None => {
                return Err(format!(
                    "links `{base}` and `{link}` are in different trees"
                ))
            }
        }
    }
    let what = format!("`{base}` and `{link}`");
    let up = fixed_path(&path_down(urdf, at, base)?, &what)?;
    let down = fixed_path(&path_down(urdf, at, link)?, &what)?;
    Ok(up.inverse().compose(&down))
}

/// Closest points of the lines `p1 + s z1` and `p2 + t z2` (unit directions): `None` when parallel.
fn closest(
    p1: &Vector3<f64>,
    z1: &Vector3<f64>,
    p2: &Vector3<f64>,
    z2: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let b = z1.dot(z2);
    let den = 1.0 - b * b;
    if den < 1e-12 {
        return None;
    }
    let w = p1 - p2;
    let (d, e) = (z1.dot(&w), z2.dot(&w));
    let s = (b * e - d) / den;
    let t = (e - b * d) / den;
    Some((p1 + z1 * s, p2 + z2 * t))
}

fn frame_of(o: Vector3<f64>, x: Vector3<f64>, z: Vector3<f64>) -> Frame {
    let y = z.cross(&x);
    Frame {
        rot: Matrix3::from_columns(&[x, y, z]),
        pos: o,
    }
}

/// Snaps a length within 1e-12 of zero to zero.
fn snap_length(v: f64) -> f64 {
    if v.abs() < 1e-12 {
        0.0
    } else {
        v
    }
}

/// Snaps an angle within 1e-12 of a multiple of 90 degrees to it.
fn snap_angle(v: f64) -> f64 {
    let q = (v / std::f64::consts::FRAC_PI_2).round();
    if (v - q * std::f64::consts::FRAC_PI_2).abs() < 1e-12 {
        q * std::f64::consts::FRAC_PI_2
    } else {
        v
    }
}

/// The joints of the chain `base -> tip` with their frames at q = 0, and the tip's frame.
fn walk<'u>(
    urdf: &'u urdf_rs::Robot,
    base: &str,
    tip: &str,
) -> Result<(Vec<ChainJoint<'u>>, Frame), String> {
    let mut t = Frame::identity();
    let mut out = Vec::new();
    for j in path_down(urdf, base, tip)? {
        t = t.compose(&origin(j));
        use urdf_rs::JointType as J;
        match j.joint_type {
            J::Fixed => {}
            J::Revolute | J::Continuous | J::Prismatic => {
                if let Some(m) = &j.mimic {
                    return Err(format!(
                        "joint `{}` mimics `{}`: a robot file has one reading per joint, so a mimic joint cannot be represented",
                        j.name, m.joint
                    ));
                }
                let a = Vector3::from(*j.axis.xyz);
                if a.norm().is_nan() || a.norm() <= 1e-9 || !a.iter().all(|v| v.is_finite()) {
                    return Err(format!("joint `{}`: its axis {:?} is not a direction", j.name, *j.axis.xyz));
                }
                out.push(ChainJoint { joint: j, frame: t });
            }
            J::Floating | J::Planar | J::Spherical => {
                return Err(format!(
                    "joint `{}` is {:?}: only revolute, continuous, prismatic and fixed joints have a modified-DH form",
                    j.name, j.joint_type
                ))
            }
        }
        if !t.pos.iter().chain(t.rot.iter()).all(|v| v.is_finite()) {
            return Err(format!("joint `{}`: its origin is not finite", j.name));
        }
    }
    Ok((out, t))
}

/// Converts the chain `base -> tip`.
fn convert(urdf: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Converted, String> {
    let (chain, tip_frame) = walk(urdf, base, tip)?;
    let lines: Vec<(Vector3<f64>, Vector3<f64>)> = chain
        .iter()
        .map(|c| {
            let a = Vector3::from(*c.joint.axis.xyz).normalize();
            (c.frame.pos, c.frame.rot * a)
        })
        .collect();
    let joints = chain
        .iter()
        .map(|c| {
            use urdf_rs::JointType as J;
            let (kind, limits, note) = match c.joint.joint_type {
                J::Prismatic => (
                    "prismatic",
                    [c.joint.limit.lower, c.joint.limit.upper],
                    None,
                ),
                J::Continuous => (
                    "revolute",
                    [-2.0 * std::f64::consts::PI, 2.0 * std::f64::consts::PI],
                    Some("continuous in the URDF: limits written as +-360 deg"),
                ),
                _ => ("revolute", [c.joint.limit.lower, c.joint.limit.upper], None),
            };
            let mut v = json!({"name": c.joint.name, "type": kind, "limits": limits});
            if let Some(n) = note {
                v["note"] = json!(n);
            }
            v
        })
        .collect::<Vec<_>>();
    for (c, j) in chain.iter().zip(&joints) {
        let l = j["limits"].as_array().expect("written above");
        let (lo, hi) = (
            l[0].as_f64().unwrap_or(f64::NAN),
            l[1].as_f64().unwrap_or(f64::NAN),
        );
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return Err(format!(
                "joint `{}`: its limits [{lo}, {hi}] are not an interval (a revolute or prismatic joint needs <limit lower upper>)",
                c.joint.name
            ));
        }
    }
    let Some(&(p1, z1)) = lines.first() else {
        // No moving joint: the tip is fixed to the base.
        return Ok(Converted {
            mount: Frame::identity(),
            rows: Vec::new(),
            joints,
            last: Frame::identity(),
            tip: tip_frame,
        });
    };
    // Frame 0: on line 1 at the foot of the perpendicular from the base origin.
    let o0 = p1 + z1 * (-p1).dot(&z1);
    let mut x0 = Vector3::x() - z1 * z1.x;
    if x0.norm() < 1e-9 {
        x0 = Vector3::y() - z1 * z1.y;
    }
    let x0 = x0.normalize();
    let mount = frame_of(o0, x0, z1);
    let (mut o, mut x, mut z) = (o0, x0, z1);
    let n = lines.len();
    let mut rows = Vec::with_capacity(n);
    let mut last = mount;
    for j in 0..n {
        let (pj, zj) = lines[j];
        // Where the previous frame's x axis meets line j: a_j along x, alpha_j about it.
        let s = match closest(&o, &x, &pj, &zj) {
            Some((on_x, on_line)) => {
                if (on_x - on_line).norm() > 1e-9 {
                    return Err(format!(
                        "internal: the common normal before joint `{}` misses its axis by {:e} m",
                        chain[j].joint.name,
                        (on_x - on_line).norm()
                    ));
                }
                (on_x - o).dot(&x)
            }
            // x parallel to the line cannot happen (x is normal to it by construction).
            None => {
                return Err(format!(
                    "internal: joint `{}`'s axis is parallel to the previous common normal",
                    chain[j].joint.name
                ))
            }
        };
        let foot = o + x * s;
        let a_j = s;
        let alpha_j = z.cross(&zj).dot(&x).atan2(z.dot(&zj));
        // Frame j's origin and x axis.
        let (oj, xj) = if j + 1 < n {
            let (pn, zn) = lines[j + 1];
            match closest(&pj, &zj, &pn, &zn) {
                Some((g, h)) => {
                    let v = h - g;
                    if v.norm() > 1e-9 {
                        (g, v.normalize())
                    } else {
                        (g, zj.cross(&zn).normalize())
                    }
                }
                None => {
                    // Parallel: d_j = 0; x toward the next line, or kept if they coincide.
                    let v = (pn - foot) - zj * (pn - foot).dot(&zj);
                    if v.norm() > 1e-9 {
                        (foot, v.normalize())
                    } else {
                        (foot, x)
                    }
                }
            }
        } else {
            (foot, x)
        };
        // Either direction of the normal is a valid x; the one nearer the previous x keeps theta_j
        // near zero (a_{j+1} takes the sign), as published DH tables do.
        let xj = if xj.dot(&x) < 0.0 { -xj } else { xj };
        // x is normal to z_{j-1} and z_j; rotating z_{j-1} by alpha about it gives z_j exactly.
        let d_j = (oj - foot).dot(&zj);
        let theta_j = x.cross(&xj).dot(&zj).atan2(x.dot(&xj));
        rows.push([
            snap_angle(theta_j),
            snap_length(d_j),
            snap_angle(alpha_j),
            snap_length(a_j),
        ]);
        (o, x, z) = (oj, xj, zj);
        last = frame_of(oj, xj, zj);
    }
    Ok(Converted {
        mount,
        rows,
        joints,
        last,
        tip: tip_frame,
    })
}

fn mount_json(f: &Frame, rationale: &str) -> Value {
    let p = f.pos;
    json!({
        "xyz": [snap_length(p.x), snap_length(p.y), snap_length(p.z)],
        "rpy": f.rpy().map(snap_angle),
        "rationale": rationale,
    })
}

fn rows_json(rows: &[[f64; 4]]) -> Value {
    let col = |k: usize| rows.iter().map(|r| r[k]).collect::<Vec<f64>>();
    json!({"theta": col(0), "d": col(1), "alpha": col(2), "a": col(3)})
}

/// How far (m) the converted forward kinematics may be from the URDF's before the import fails.
pub const FK_TOLERANCE_M: f64 = 1e-9;

/// Converts the URDF at `path` as `spec` says, to a robot file's JSON (metres and radians), and
/// checks it: the fixture and (with a head) the camera frame where the written file puts them
/// against where the URDF's own chain does, over 50 configurations drawn within the joint limits.
/// A difference above [`FK_TOLERANCE_M`] is an error, never a silently wrong model.
pub fn import_urdf(path: &Path, spec: &UrdfSpec) -> Result<Value, UrdfImportError> {
    import_urdf_checked(path, spec).map(|(v, _)| v)
}

/// [`import_urdf`], with the largest difference its check found (m).
pub fn import_urdf_checked(path: &Path, spec: &UrdfSpec) -> Result<(Value, f64), UrdfImportError> {
    let v = build(path, spec)?;
    let err = |m: String| UrdfImportError {
        path: path.display().to_string(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let urdf = urdf_rs::read_from_string(&text).map_err(|e| err(format!("not a URDF: {e}")))?;
    let robot =
        super::Robot::from_json(&v.to_string(), &path.display().to_string()).map_err(|e| {
            err(format!(
                "internal: the converted robot file does not load: {e}"
            ))
        })?;
    let worst = fk_difference(&urdf, spec, &robot, 50).map_err(err)?;
    if worst.is_nan() || worst > FK_TOLERANCE_M {
        return Err(err(format!(
            "the converted model's forward kinematics differ from the URDF's by {worst:e} m (at most {FK_TOLERANCE_M:e} allowed): this chain has no exact modified-DH form here"
        )));
    }
    Ok((v, worst))
}

/// A link's frame in `base`'s frame at joint positions `q` (by joint name; missing: 0), by the
/// URDF's own rules: each joint's origin, then its rotation about (or translation along) its axis.
pub fn urdf_link_pose(
    urdf: &urdf_rs::Robot,
    base: &str,
    link: &str,
    q: &BTreeMap<String, f64>,
) -> Result<Frame, String> {
    let mut t = Frame::identity();
    for j in path_down(urdf, base, link)? {
        t = t.compose(&origin(j));
        let v = q.get(&j.name).copied().unwrap_or(0.0);
        let a = Vector3::from(*j.axis.xyz);
        use urdf_rs::JointType as J;
        let motion = match j.joint_type {
            J::Revolute | J::Continuous => Frame {
                rot: *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), v)
                    .matrix(),
                pos: Vector3::zeros(),
            },
            J::Prismatic => Frame {
                rot: Matrix3::identity(),
                pos: a.normalize() * v,
            },
            _ => Frame::identity(),
        };
        t = t.compose(&motion);
    }
    Ok(t)
}

/// The largest distance between the converted robot's and the URDF's fixture point, and (with a
/// head) between their camera frames (position, and 1 m lever arms along the axes), over `n`
/// configurations drawn within the limits.
fn fk_difference(
    urdf: &urdf_rs::Robot,
    spec: &UrdfSpec,
    robot: &super::Robot,
    n: usize,
) -> Result<f64, String> {
    use rand::RngExt;
    let rig = &robot.rig;
    let params = robot.params(None).map_err(|e| e.to_string())?;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let mut r = crate::base::rng::stream(7, "urdf-check", i as u64);
        let mut value = |j: &super::Joint| {
            if i == 0 {
                0.0
            } else {
                r.random_range(j.lower..=j.upper)
            }
        };
        // The torso's readings once, leading every chain on it.
        let torso: Vec<(String, f64)> = rig
            .joints(super::ChainId::Torso)
            .iter()
            .map(|j| (j.name.clone(), value(j)))
            .collect();
        let mut draw = |chain| -> (Vec<f64>, BTreeMap<String, f64>) {
            let mut q = Vec::new();
            let mut by_name: BTreeMap<String, f64> = torso.iter().cloned().collect();
            for (name, v) in &torso[..rig.n_torso(chain)] {
                q.push(*v);
                by_name.insert(name.clone(), *v);
            }
            for j in rig.joints(chain) {
                let v = value(j);
                q.push(v);
                by_name.insert(j.name.clone(), v);
            }
            (q, by_name)
        };
        let several = spec.arms().len() > 1;
        for (k, (name, tip)) in spec.arms().iter().enumerate() {
            // A file's `arms` come in name order (a JSON object's): find each by its name.
            let k = if several {
                rig.arm_index(name)
                    .ok_or_else(|| format!("internal: arm `{name}` missing"))?
            } else {
                k
            };
            let (qa, na) = draw(super::ChainId::Arm(k));
            let ours = rig
                .fixture_in_body_of(params, k, &qa)
                .map_err(|e| e.to_string())?;
            let theirs = urdf_link_pose(urdf, &spec.base, tip, &na)?
                .transform_point(&Vector3::from(spec.fixture));
            worst = worst.max((ours - theirs).norm());
        }
        let (qh, nh) = draw(super::ChainId::Head);
        if let Some(h) = &spec.head {
            let cam = rig.camera_pose(params, &qh).map_err(|e| e.to_string())?;
            let head = if spec.torso_tip.is_some() {
                // Through the torso's joints (their readings are in `nh`).
                urdf_link_pose(urdf, &spec.base, &h.tip, &nh)?
            } else {
                fixed_between(urdf, &spec.base, &h.base)?
                    .compose(&urdf_link_pose(urdf, &h.base, &h.tip, &nh)?)
            }
            .compose(&fixed_between(urdf, &h.tip, &h.camera)?);
            for p in [Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()] {
                worst = worst.max((cam.transform_point(&p) - head.transform_point(&p)).norm());
            }
        }
    }
    Ok(worst)
}

/// The conversion proper (see the module's documentation), unchecked.
fn build(path: &Path, spec: &UrdfSpec) -> Result<Value, UrdfImportError> {
    let err = |m: String| UrdfImportError {
        path: path.display().to_string(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let urdf = urdf_rs::read_from_string(&text).map_err(|e| err(format!("not a URDF: {e}")))?;
    if !spec.fixture.iter().all(|v| v.is_finite()) {
        return Err(err("the fixture point must be finite".into()));
    }
    if !(spec.radius > 0.0 && spec.radius.is_finite()) {
        return Err(err(format!(
            "the ball radius {} m must be a positive length",
            spec.radius
        )));
    }
    let torso = torso_of(&urdf, spec).map_err(err)?;
    let mut carries = Vec::new();
    let mut arms = Vec::new();
    for (name, tip) in spec.arms() {
        arms.push(arm_of(&urdf, spec, &torso, name, tip, &mut carries).map_err(err)?);
    }
    let file_name = path
        .file_name()
        .map(|f| f.to_string_lossy().to_string())
        .unwrap_or_default();
    let (head_json, head_rows, head_note) =
        head_of(&urdf, spec, &torso, &mut carries).map_err(err)?;
    let name = spec.name.clone().unwrap_or_else(|| urdf.name.clone());
    let arm_note = arms
        .iter()
        .map(|(n, tip, ..)| format!("arm `{n}` `{}` -> `{tip}`", spec.base))
        .collect::<Vec<_>>()
        .join(", ");
    let mut v = json!({
        "name": name,
        "description": format!(
            "Imported by handeye import-urdf from {file_name} (robot `{}`): {arm_note}, {}. Modified DH built on the joint axes at zero joint positions: fixed joints merged, zero positions as theta (d) offsets, parallel axes with d = 0, intersecting axes with x = z_j x z_j+1.",
            urdf.name, head_note
        ),
        "units": {"length": "m", "angle": "rad"},
        "head": head_json,
        "default_set": "nominal",
        "parameter_sets": {
            "nominal": {
                "source": format!("{file_name}, converted by handeye import-urdf"),
                "head": rows_json(&head_rows),
            }
        }
    });
    let source = UrdfSource {
        file: path.display().to_string(),
        base: spec.base.clone(),
        arms: arms
            .iter()
            .map(|(n, tip, ..)| UrdfArm {
                name: if arms.len() == 1 {
                    "arm".into()
                } else {
                    n.clone()
                },
                tip: tip.clone(),
            })
            .collect(),
        head: spec.head.as_ref().map(|h| UrdfHead {
            base: h.base.clone(),
            tip: h.tip.clone(),
            camera: h.camera.clone(),
        }),
        set: "nominal".into(),
        torso: spec.torso_tip.clone(),
    };
    v["urdf"] = serde_json::to_value(&source).expect("plain data");
    if let Some((t, c, _)) = &torso {
        if carries.is_empty() {
            return Err(err(format!(
                "the torso `{}` -> `{t}` carries no chain: no arm tip and no head base hangs below `{t}`",
                spec.base
            )));
        }
        v["torso"] = json!({
            "mount": mount_json(&c.mount, &format!("Frame 0 of the torso chain `{}` -> `{t}` in the base link `{}`, from the URDF.", spec.base, spec.base)),
            "joints": c.joints,
            "carries": carries,
        });
        v["parameter_sets"]["nominal"]["torso"] = rows_json(&c.rows);
    }
    if arms.len() == 1 {
        let (_, _, arm_json, fixture, rows) = arms.remove(0);
        v["arm"] = arm_json;
        v["fixture"] = fixture;
        v["parameter_sets"]["nominal"]["arm"] = rows;
    } else {
        let mut map = serde_json::Map::new();
        for (n, _, mut arm_json, fixture, rows) in arms {
            arm_json["fixture"] = fixture;
            map.insert(n.clone(), arm_json);
            v["parameter_sets"]["nominal"][n.as_str()] = rows;
        }
        v["arms"] = Value::Object(map);
    }
    Ok(v)
}

/// A torso in the URDF: its name (tip link), its chain from the base, and its last DH frame's
/// pose of the tip link (a chain on it is mounted in that frame).
type TorsoChain = Option<(String, Converted, Frame)>;

/// An arm as the robot file writes it: its name, tip link, the arm's JSON, its fixture's, and its
/// nominal DH rows'.
type ArmJson = (String, String, Value, Value, Value);

/// A torso: its chain from the base, and for each chain below its tip, the torso's last DH frame
/// to its tip link.
fn torso_of(urdf: &urdf_rs::Robot, spec: &UrdfSpec) -> Result<TorsoChain, String> {
    Ok(match &spec.torso_tip {
        None => None,
        Some(t) => {
            let c = convert(urdf, &spec.base, t)?;
            if c.rows.is_empty() {
                return Err(format!(
                    "no moving joint between `{}` and the torso's tip `{t}`: nothing to call a torso",
                    spec.base
                ));
            }
            let last_to_tip = c.last.inverse().compose(&c.tip);
            Some((t.clone(), c, last_to_tip))
        }
    })
}

/// Whether `link` hangs below the torso's tip.
fn below_torso(urdf: &urdf_rs::Robot, torso: &TorsoChain, link: &str) -> bool {
    torso
        .as_ref()
        .is_some_and(|(t, _, _)| path_down(urdf, t, link).is_ok())
}

/// The arm `name` ending at link `tip`: from the torso's tip where it hangs below it (then named
/// in `carries`), else from the base; its ball carried into the last DH frame.
fn arm_of(
    urdf: &urdf_rs::Robot,
    spec: &UrdfSpec,
    torso: &TorsoChain,
    name: String,
    tip: String,
    carries: &mut Vec<String>,
) -> Result<ArmJson, String> {
    let on = below_torso(urdf, torso, &tip);
    let from = match (torso, on) {
        (Some((t, _, _)), true) => t.clone(),
        _ => spec.base.clone(),
    };
    let mut arm = convert(urdf, &from, &tip)?;
    if arm.rows.is_empty() {
        return Err(format!(
            "no moving joint between `{from}` and `{tip}`: nothing to calibrate"
        ));
    }
    if let (Some((_, _, last_to_tip)), true) = (torso, on) {
        arm.mount = last_to_tip.compose(&arm.mount);
        carries.push(if spec.arms().len() == 1 {
            "arm".to_string()
        } else {
            name.clone()
        });
    }
    let ball = arm
        .last
        .inverse()
        .transform_point(&arm.tip.transform_point(&Vector3::from(spec.fixture)));
    let fixture = json!({
        "point": [ball.x, ball.y, ball.z],
        "radius": spec.radius,
        "rationale": format!("The ball at ({}, {}, {}) m in the tip link `{tip}`, carried into the last DH frame.", spec.fixture[0], spec.fixture[1], spec.fixture[2]),
    });
    let arm_json = json!({
        "mount": mount_json(&arm.mount, &format!("Frame 0 of the arm chain `{}` -> `{tip}` in the base link `{}`: on the first joint's axis, from the URDF.", spec.base, spec.base)),
        "joints": arm.joints,
    });
    Ok((name, tip, arm_json, fixture, rows_json(&arm.rows)))
}

/// The head as the robot file writes it (its mount, camera and joints), its nominal DH rows and
/// a note for the description; a fixed camera at the body frame where the spec names no head.
fn head_of(
    urdf: &urdf_rs::Robot,
    spec: &UrdfSpec,
    torso: &TorsoChain,
    carries: &mut Vec<String>,
) -> Result<(Value, Vec<[f64; 4]>, String), String> {
    Ok(match &spec.head {
        None => (
            json!({
                "mount": {"xyz": [0, 0, 0], "rpy": [0, 0, 0], "rationale": "No head chain given: a fixed camera at the body frame. Set this to the camera's pose in the base link, or calibrate it with --camera-mount."},
                "camera": {"xyz": [0, 0, 0], "rpy": [0, 0, 0], "rationale": "Identity: the head mount is the camera's optical frame."},
                "joints": [],
            }),
            Vec::new(),
            "no head chain".to_string(),
        ),
        Some(h) => {
            let body_to_head_base = match torso {
                Some((t, _, last_to_tip)) if below_torso(urdf, torso, &h.base) => {
                    carries.push("head".to_string());
                    last_to_tip.compose(&fixed_between(urdf, t, &h.base)?)
                }
                _ => fixed_between(urdf, &spec.base, &h.base)?,
            };
            let head = convert(urdf, &h.base, &h.tip)?;
            let tip_to_camera = fixed_between(urdf, &h.tip, &h.camera)?;
            let camera_in_head_base = head.tip.compose(&tip_to_camera);
            let (mount, camera) = if head.rows.is_empty() {
                (body_to_head_base, camera_in_head_base)
            } else {
                (
                    body_to_head_base.compose(&head.mount),
                    head.last.inverse().compose(&camera_in_head_base),
                )
            };
            (
                json!({
                    "mount": mount_json(&mount, &format!("Frame 0 of the head chain `{}` -> `{}` in the base link `{}`, from the URDF.", h.base, h.tip, spec.base)),
                    "camera": mount_json(&camera, &format!("The link `{}` (taken as the optical frame: x right, y down, z forward) in the head's last DH frame, from the URDF.", h.camera)),
                    "joints": head.joints,
                }),
                head.rows,
                format!("head `{}` -> `{}`, camera `{}`", h.base, h.tip, h.camera),
            )
        }
    })
}
