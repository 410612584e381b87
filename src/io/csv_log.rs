//! A plain CSV joint log, for robots whose vision already gives 3-D points.
//!
//! One row per pose; a header names the columns:
//!
//! ```text
//! id,shoulder_roll,shoulder_pitch,...,neck_roll,x,y,z
//! p001,-0.52,1.31,...,0,0.112,0.087,0.734
//! ```
//!
//! `id` is the pose id; each arm and head joint has a column named as in the robot file (or
//! positionally `arm1..armN`, `head1..headM`); `x,y,z` are the measured ball centre in the eye
//! frame in metres (optional: leave them out, or a row's cells empty, for poses still to be
//! measured). Joint values are radians (metres for prismatic joints), or degrees when the caller says
//! so (`--deg`).
//!
//! A target whose orientation is measured (a chessboard, a ChArUco board, an AprilTag: its pose in
//! the eye frame) gives its rotation too, in one of three column groups: `roll,pitch,yaw`
//! (`R = Rz(yaw) Ry(pitch) Rx(roll)`, radians, or degrees with `--deg`), `qx,qy,qz,qw` (a unit
//! quaternion) or `rx,ry,rz` (a rotation vector, radians). `x,y,z` are then the target frame's
//! origin.
//!
//! A robot with several arms has every arm's joint columns (by name, or `right1..`, `left1..`) and
//! a `fixture` column naming the arm whose ball `x,y,z` is: a pose with both balls measured is
//! two rows with the same joints, and its observations are `ID:ARM`.

use super::IoError;
use crate::base::{Observation, Skipped};
use crate::robot::{ChainId, JointKind, Robot};
use nalgebra::Vector3;
use std::path::Path;

/// Rows of a CSV log: observations with a measured position, and the rows without one.
pub struct CsvLog {
    /// Rows with joints and a measurement.
    pub observations: Vec<Observation>,
    /// Rows that cannot be used, with the reason.
    pub skipped: Vec<Skipped>,
    /// Every row's joints (SI), measured or not, in file order.
    pub poses: Vec<(String, Vec<f64>, Vec<f64>)>,
}

/// Reads a CSV joint log for `robot`; `deg` reads revolute joint columns in degrees.
pub fn read_csv_log(robot: &Robot, path: &Path, deg: bool) -> Result<CsvLog, IoError> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_path(path)
        .map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    let header: Vec<String> = rdr
        .headers()
        .map_err(|e| IoError::new(path, format!("cannot read the header: {e}")))?
        .iter()
        .map(|s| s.to_string())
        .collect();
    let cols = Columns::of(robot, path, header, deg)?;
    let mut log = CsvLog {
        observations: Vec::new(),
        skipped: Vec::new(),
        poses: Vec::new(),
    };
    for (r, rec) in rdr.records().enumerate() {
        let line = r + 2;
        let rec = rec.map_err(|e| IoError::new(path, format!("line {line}: {e}")))?;
        cols.read_row(robot, path, &rec, line, &mut log)?;
    }
    Ok(log)
}

/// Which column of a log holds what: the pose id, each joint reading (with its scale to SI), the
/// measured ball centre, its rotation, the arm whose ball it is.
struct Columns {
    id: usize,
    /// Each joint's chain, column and scale, in the rig's reading order.
    joints: Vec<(ChainId, usize, f64)>,
    xyz: Vec<Option<usize>>,
    rotation: Option<RotationColumns>,
    fixture: Option<usize>,
    /// The robot has more than one arm (a row names its arm in `fixture`).
    several: bool,
    /// The header (its names go into the errors).
    header: Vec<String>,
    /// Revolute joints and rotations in degrees.
    deg: bool,
}

impl Columns {
    /// The columns of `header` for `robot`: every joint's, all of x, y, z or none, a rotation
    /// only with a position, `fixture` where there are several arms, and nothing unknown.
    fn of(robot: &Robot, path: &Path, header: Vec<String>, deg: bool) -> Result<Columns, IoError> {
        let find = |names: &[String]| header.iter().position(|h| names.iter().any(|n| n == h));
        let id_col = find(&["id".into()]).ok_or_else(|| {
            IoError::field(path, "header".into(), "no `id` column (the pose id)".into())
        })?;
        let mut joint_cols = Vec::new();
        for chain in robot.rig.chains() {
            let nt = robot.rig.n_torso(chain);
            for (k, j) in robot.rig.readings(chain).iter().enumerate() {
                // A torso joint's column is the torso's (`torso1`), under each chain on it.
                let (prefix, k) = if k < nt {
                    ("torso".to_string(), k)
                } else {
                    (robot.rig.chain_name(chain).to_string(), k - nt)
                };
                let col = find(&[j.name.clone(), format!("{prefix}{}", k + 1)]).ok_or_else(|| {
                    IoError::field(
                        path,
                        "header".into(),
                        format!(
                            "missing the column of {} joint {} (`{}` or `{prefix}{}`); the header is: {}",
                            robot.rig.chain_name(chain),
                            k + 1,
                            j.name,
                            k + 1,
                            header.join(",")
                        ),
                    )
                })?;
                let scale = if deg && j.kind == JointKind::Revolute {
                    std::f64::consts::PI / 180.0
                } else {
                    1.0
                };
                joint_cols.push((chain, col, scale));
            }
        }
        let xyz: Vec<Option<usize>> = ["x", "y", "z"]
            .iter()
            .map(|a| find(&[a.to_string(), format!("ball_{a}")]))
            .collect();
        if xyz.iter().any(|c| c.is_some()) && xyz.iter().any(|c| c.is_none()) {
            return Err(IoError::field(
                path,
                "header".into(),
                "give all three of x, y, z (the measured ball centre, m) or none".into(),
            ));
        }
        // A rotation column is one no joint took (a joint may be called `roll` or `yaw`).
        let taken: Vec<usize> = joint_cols.iter().map(|c| c.1).collect();
        let find_free = |names: &[String]| {
            header
                .iter()
                .enumerate()
                .position(|(i, h)| !taken.contains(&i) && names.iter().any(|n| n == h))
        };
        let rotation = RotationColumns::find(&header, &find_free)
            .map_err(|m| IoError::field(path, "header".into(), m))?;
        if rotation.is_some() && xyz[0].is_none() {
            return Err(IoError::field(
                path,
                "header".into(),
                "a target rotation without its position: give x, y, z as well".into(),
            ));
        }
        let several = robot.rig.n_arms() > 1;
        let fixture_col = find(&["fixture".into()]);
        if several && fixture_col.is_none() {
            return Err(IoError::field(
                path,
                "header".into(),
                format!(
                    "no `fixture` column: the robot has {} arms; name the arm whose ball x, y, z is",
                    robot.rig.n_arms()
                ),
            ));
        }
        let used: Vec<usize> = std::iter::once(id_col)
            .chain(fixture_col)
            .chain(joint_cols.iter().map(|c| c.1))
            .chain(xyz.iter().flatten().copied())
            .chain(rotation.iter().flat_map(|r| r.columns()))
            .collect();
        if let Some((i, h)) = header.iter().enumerate().find(|(i, _)| !used.contains(i)) {
            return Err(IoError::field(
                path,
                format!("header column {}", i + 1),
                format!(
                    "unknown column `{h}`: expected id, the joints of the robot, x, y, z, a rotation \
                     (roll, pitch, yaw; qx, qy, qz, qw; or rx, ry, rz){}",
                    if several { " and fixture" } else { "" }
                ),
            ));
        }
        Ok(Columns {
            id: id_col,
            joints: joint_cols,
            xyz,
            rotation,
            fixture: fixture_col,
            several,
            header,
            deg,
        })
    }

    /// Reads row `rec` (file line `line`) into `log`: its joints always, its observation where it
    /// has a measured position, else a skipped pose.
    fn read_row(
        &self,
        robot: &Robot,
        path: &Path,
        rec: &csv::StringRecord,
        line: usize,
        log: &mut CsvLog,
    ) -> Result<(), IoError> {
        let header = &self.header;
        let (id_col, fixture_col, several) = (self.id, self.fixture, self.several);
        let (joint_cols, xyz, rotation) = (&self.joints, &self.xyz, &self.rotation);
        let cell = |c: usize| rec.get(c).unwrap_or("").trim().to_string();
        let num = |c: usize| -> Result<f64, IoError> {
            let s = cell(c);
            s.parse::<f64>().map_err(|_| {
                IoError::field(
                    path,
                    format!("line {line}, column `{}`", header[c]),
                    format!("`{s}` is not a number"),
                )
            })
        };
        let id = cell(id_col);
        let arm = match fixture_col {
            None => 0,
            Some(c) => {
                let name = cell(c);
                match robot.rig.arm_index(&name) {
                    Some(a) => a,
                    None if !several && name.is_empty() => 0,
                    None => {
                        return Err(IoError::field(
                            path,
                            format!("line {line}, column `fixture`"),
                            format!("`{name}` is not an arm of the robot"),
                        ))
                    }
                }
            }
        };
        let id = robot.rig.observation_id(&id, arm);
        let (mut qa, mut qh) = (Vec::new(), Vec::new());
        for &(chain, c, scale) in joint_cols {
            match chain {
                ChainId::Arm(a) if a == arm => qa.push(num(c)? * scale),
                ChainId::Arm(_) => {}
                ChainId::Head => qh.push(num(c)? * scale),
                // Never a source: the torso's readings lead its chains'.
                ChainId::Torso => {}
            }
        }
        log.poses.push((id.clone(), qa.clone(), qh.clone()));
        let measured = match (xyz[0], xyz[1], xyz[2]) {
            (Some(cx), Some(cy), Some(cz)) => {
                if cell(cx).is_empty() && cell(cy).is_empty() && cell(cz).is_empty() {
                    None
                } else {
                    Some(Vector3::new(num(cx)?, num(cy)?, num(cz)?))
                }
            }
            _ => None,
        };
        let rot = match &rotation {
            Some(r) if measured.is_some() => r
                .read(rec, self.deg)
                .map_err(|m| IoError::field(path, format!("line {line}"), m))?,
            _ => None,
        };
        match measured {
            Some(m) => log.observations.push(Observation {
                rotation: rot,
                id,
                arm,
                radius: None,
                q_arm: qa,
                q_head: qh,
                measured: m,
                covariance: None,
            }),
            None => log.skipped.push(Skipped {
                id,
                reason: "no measured ball position (x, y, z empty)".into(),
            }),
        }
        Ok(())
    }
}

/// The rotation columns of a log: which group, at which columns.
#[derive(Clone, Debug)]
enum RotationColumns {
    /// roll, pitch, yaw.
    Rpy([usize; 3]),
    /// qx, qy, qz, qw.
    Quaternion([usize; 4]),
    /// rx, ry, rz.
    Vector([usize; 3]),
}

impl RotationColumns {
    /// The group the header has (none, or exactly one whole group).
    fn find(
        header: &[String],
        find: &dyn Fn(&[String]) -> Option<usize>,
    ) -> Result<Option<RotationColumns>, String> {
        let group = |names: &[&str]| -> Vec<Option<usize>> {
            names.iter().map(|n| find(&[n.to_string()])).collect()
        };
        let groups = [
            ("roll, pitch, yaw", group(&["roll", "pitch", "yaw"])),
            ("qx, qy, qz, qw", group(&["qx", "qy", "qz", "qw"])),
            ("rx, ry, rz", group(&["rx", "ry", "rz"])),
        ];
        let mut found = None;
        for (k, (names, cols)) in groups.iter().enumerate() {
            let some = cols.iter().filter(|c| c.is_some()).count();
            if some == 0 {
                continue;
            }
            if some < cols.len() {
                return Err(format!(
                    "give all of {names} (the target's rotation) or none"
                ));
            }
            if found.is_some() {
                return Err(format!(
                    "two rotations in one log: give one of roll, pitch, yaw; qx, qy, qz, qw; rx, ry, rz (the header is: {})",
                    header.join(",")
                ));
            }
            let c: Vec<usize> = cols.iter().flatten().copied().collect();
            found = Some(match k {
                0 => RotationColumns::Rpy([c[0], c[1], c[2]]),
                1 => RotationColumns::Quaternion([c[0], c[1], c[2], c[3]]),
                _ => RotationColumns::Vector([c[0], c[1], c[2]]),
            });
        }
        Ok(found)
    }

    /// The columns.
    fn columns(&self) -> Vec<usize> {
        match self {
            RotationColumns::Rpy(c) | RotationColumns::Vector(c) => c.to_vec(),
            RotationColumns::Quaternion(c) => c.to_vec(),
        }
    }

    /// A row's rotation (None: its cells empty).
    fn read(
        &self,
        rec: &csv::StringRecord,
        deg: bool,
    ) -> Result<Option<nalgebra::Matrix3<f64>>, String> {
        let cols = self.columns();
        let cells: Vec<&str> = cols
            .iter()
            .map(|&c| rec.get(c).unwrap_or("").trim())
            .collect();
        if cells.iter().all(|c| c.is_empty()) {
            return Ok(None);
        }
        let v: Vec<f64> = cells
            .iter()
            .map(|c| {
                c.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("rotation `{c}` is not a finite number"))
            })
            .collect::<Result<_, _>>()?;
        Ok(Some(match self {
            RotationColumns::Rpy(_) => {
                let k = if deg {
                    std::f64::consts::PI / 180.0
                } else {
                    1.0
                };
                crate::robot::Frame::from_xyz_rpy([0.0; 3], [v[0] * k, v[1] * k, v[2] * k]).rot
            }
            RotationColumns::Quaternion(_) => {
                let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
                if (n - 1.0).abs() > 1e-3 {
                    return Err(format!(
                        "the quaternion qx, qy, qz, qw has norm {n:.6}, not 1: is a column missing or out of order?"
                    ));
                }
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    v[3], v[0], v[1], v[2],
                ));
                q.to_rotation_matrix().into_inner()
            }
            RotationColumns::Vector(_) => {
                nalgebra::Rotation3::from_scaled_axis(nalgebra::Vector3::new(v[0], v[1], v[2]))
                    .into_inner()
            }
        }))
    }
}
