//! ROS 2 bags in: joint states, depth images and camera info from an MCAP bag, paired into the
//! dataset layout that `detect` and `calibrate` read (`handeye import-bag`).
//!
//! - Storage: MCAP (the default since ROS 2 Iron), read with the `mcap` crate (chunked, indexed,
//!   zstd or lz4). A bag directory (`metadata.yaml` beside the `.mcap` files) or one `.mcap` file.
//!   sqlite3 `.db3` storage is not read: no well-kept pure-Rust reader of rosbag2's sqlite schema
//!   exists, and `ros2 bag convert` or `rosbags-convert` turn it into MCAP in one command, which
//!   the error says.
//! - Messages: CDR (the `cdr` crate, serde) of `sensor_msgs/msg/JointState`, `sensor_msgs/msg/Image`
//!   (depth in `16UC1` millimetres or `32FC1` metres; 0 or NaN = no data; other encodings are an
//!   error) and `sensor_msgs/msg/CameraInfo` (the intrinsics from K; the stereo baseline from the
//!   `-fx B` term of the right camera's P, given as its own topic or found in the depth camera's,
//!   else from the robot file's stereo).
//! - Pairing, by header stamps: each depth frame gets, from every joint topic, the joint state
//!   nearest in time within `max_dt`, and only while the arm is still (every robot joint's speed
//!   at most the threshold, from the message's velocity field or, without one, from the
//!   neighbouring positions). Every frame it skips is listed with the reason. The still frames of
//!   one hold become one pose, the frame nearest the hold's middle ([`Station`]), unless
//!   `every_frame`.
//! - Bad bags are errors, and nothing is written: a corrupt chunk, a missing topic, a topic of the
//!   wrong type, a depth encoding other than the two above, a robot joint no topic names, or a
//!   clock jump (a topic's header stamps going back). A chunk is known corrupt when it fails its
//!   CRC (ros2's MCAP writer stores one), its decompression or its messages' CDR, or when the
//!   summary's message count disagrees; a writer that stores no CRC (rosbags) leaves a flipped
//!   byte inside an image's pixels undetectable, as it would be for any reader.

use super::dataset::{CameraRecord, DatasetIndex, PoseRecord, DATASET_FORMAT};
use super::{write_json, IoError};
use crate::base::Skipped;
use crate::depth::DepthMap;
use crate::robot::{AngleUnit, ChainId, LengthUnit, Robot, Units};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What to read from a bag.
#[derive(Clone, Debug, PartialEq)]
pub struct BagSpec {
    /// `sensor_msgs/msg/JointState` topics (arm and head may come on different ones).
    pub joints: Vec<String>,
    /// The depth image topic (`sensor_msgs/msg/Image`).
    pub depth: String,
    /// The depth camera's `sensor_msgs/msg/CameraInfo` topic.
    pub camera_info: String,
    /// The stereo pair's right camera's `CameraInfo` topic, whose P gives the baseline (`-fx B`).
    pub right_camera_info: Option<String>,
    /// The largest time between a depth frame and the joint state paired with it, s.
    pub max_dt_s: f64,
    /// The largest joint speed at which the arm counts as still, rad/s (m/s for prismatic).
    pub still_rad_s: f64,
    /// Keep every still frame as a pose of its own, rather than one per station (see [`Station`]).
    pub every_frame: bool,
}

/// Readings within this of a hold's first frame (every joint, rad or m) are the same station:
/// encoders jitter by far less, and two poses of a calibration differ by far more.
pub const STATION_TOLERANCE: f64 = 1e-3;

/// One hold of the arm: the still frames in a row (no frame taken while moving, or unpaired,
/// between them) whose joint readings agree within [`STATION_TOLERANCE`]. It becomes one pose:
/// the frame nearest the hold's middle. Not their average: the middle frame is the farthest from
/// the motion at either end (the arm settling), and it is one real frame, whose noise the finder's
/// covariance describes; the errors of a matcher's depth repeat between frames of a still scene,
/// so an average of k frames is not k times better, and a covariance that said so would claim
/// too much. Every frame of a hold counted as a pose would count the hold's unmodeled error k
/// times.
#[derive(Clone, Debug, PartialEq)]
pub struct Station {
    /// The pose it became (the id of the frame kept).
    pub id: String,
    /// The frames of the hold.
    pub frames: usize,
    /// From its first frame to its last, s.
    pub seconds: f64,
}

/// A bag read and paired, ready to be written as a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct BagImport {
    /// The index `dataset.json` will hold (depth paths `depth/ID.tiff`).
    pub index: DatasetIndex,
    /// Each pose's depth map, in the index's order.
    pub depth: Vec<DepthMap>,
    /// The depth frames left out, with the reason.
    pub skipped: Vec<Skipped>,
    /// The stations the poses came from, one per pose (empty with `every_frame`).
    pub stations: Vec<Station>,
    /// Messages read on the chosen topics.
    pub messages: usize,
}

#[derive(Debug, Deserialize)]
struct Time {
    sec: i32,
    nanosec: u32,
}

#[derive(Debug, Deserialize)]
struct Header {
    stamp: Time,
    frame_id: String,
}

impl Header {
    fn seconds(&self) -> f64 {
        self.stamp.sec as f64 + self.stamp.nanosec as f64 * 1e-9
    }
}

#[derive(Debug, Deserialize)]
struct JointState {
    header: Header,
    name: Vec<String>,
    position: Vec<f64>,
    velocity: Vec<f64>,
    #[allow(dead_code)]
    effort: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct Image {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
}

#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct RegionOfInterest {
    x_offset: u32,
    y_offset: u32,
    height: u32,
    width: u32,
    do_rectify: bool,
}

#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct CameraInfo {
    header: Header,
    height: u32,
    width: u32,
    distortion_model: String,
    d: Vec<f64>,
    k: [f64; 9],
    r: [f64; 9],
    p: [f64; 12],
    binning_x: u32,
    binning_y: u32,
    roi: RegionOfInterest,
}

const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
const IMAGE: &str = "sensor_msgs/msg/Image";
const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";

#[derive(Debug, Deserialize)]
struct Point {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Debug, Deserialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Debug, Deserialize)]
struct Pose {
    position: Point,
    orientation: Quaternion,
}

#[derive(Debug, Deserialize)]
struct PoseStamped {
    header: Header,
    pose: Pose,
}

/// The `.mcap` files of a bag directory or file, in order.
fn mcap_files(path: &Path) -> Result<Vec<PathBuf>, IoError> {
    let convert = |p: &Path| {
        IoError::new(
            p,
            "sqlite3 storage (.db3) is not read: convert the bag to MCAP first, e.g. `ros2 bag convert -i BAG -o out.yaml` with `storage_id: mcap` in out.yaml, or `rosbags-convert --src BAG --dst BAG_MCAP --dst-storage mcap`".into(),
        )
    };
    let ext = |p: &Path, e: &str| {
        p.extension()
            .is_some_and(|x| x.to_string_lossy().eq_ignore_ascii_case(e))
    };
    if path.is_file() {
        if ext(path, "db3") {
            return Err(convert(path));
        }
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.is_dir() {
        return Err(IoError::new(
            path,
            "no such bag: give a bag directory (metadata.yaml and .mcap files) or an .mcap file"
                .into(),
        ));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| IoError::new(path, format!("cannot list: {e}")))?
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    let mcap: Vec<PathBuf> = files.iter().filter(|p| ext(p, "mcap")).cloned().collect();
    if mcap.is_empty() {
        if let Some(db) = files.iter().find(|p| ext(p, "db3")) {
            return Err(convert(db));
        }
        return Err(IoError::new(
            path,
            "no .mcap file in the bag directory".into(),
        ));
    }
    Ok(mcap)
}

/// Decodes a CDR payload of `topic`.
fn decode<T: serde::de::DeserializeOwned>(
    file: &Path,
    topic: &str,
    k: usize,
    data: &[u8],
) -> Result<T, IoError> {
    cdr::deserialize::<T>(data).map_err(|e| {
        IoError::field(
            file,
            format!("{topic} message {k}"),
            format!("not a valid CDR message of its type: {e}"),
        )
    })
}

/// Depth in metres (NaN = no data) of a `16UC1` or `32FC1` image.
fn depth_of(file: &Path, topic: &str, k: usize, im: &Image) -> Result<DepthMap, IoError> {
    let field = || format!("{topic} message {k}");
    let (bytes_per, mm) = match im.encoding.as_str() {
        "16UC1" | "mono16" => (2usize, true),
        "32FC1" => (4usize, false),
        other => {
            return Err(IoError::field(
                file,
                field(),
                format!("image encoding `{other}`: only depth images are read, 16UC1 (millimetres) or 32FC1 (metres)"),
            ))
        }
    };
    let (w, h) = (im.width as usize, im.height as usize);
    let step = im.step as usize;
    if w == 0 || h == 0 || step < w * bytes_per || im.data.len() < step * h {
        return Err(IoError::field(
            file,
            field(),
            format!(
                "a {w} x {h} image with step {step} needs {} bytes; it has {}",
                step * h,
                im.data.len()
            ),
        ));
    }
    let big = im.is_bigendian != 0;
    let mut data = Vec::with_capacity(w * h);
    for row in 0..h {
        let line = &im.data[row * step..row * step + w * bytes_per];
        if mm {
            data.extend(line.chunks_exact(2).map(|b| {
                let v = if big {
                    u16::from_be_bytes([b[0], b[1]])
                } else {
                    u16::from_le_bytes([b[0], b[1]])
                };
                if v == 0 {
                    f32::NAN
                } else {
                    v as f32 * 1e-3
                }
            }));
        } else {
            data.extend(line.chunks_exact(4).map(|b| {
                let a = [b[0], b[1], b[2], b[3]];
                let v = if big {
                    f32::from_be_bytes(a)
                } else {
                    f32::from_le_bytes(a)
                };
                if v > 0.0 && v.is_finite() {
                    v
                } else {
                    f32::NAN
                }
            }));
        }
    }
    Ok(DepthMap {
        width: im.width,
        height: im.height,
        data,
    })
}

/// Header stamps must not go back (by more than a microsecond).
fn check_clock(file: &Path, topic: &str, stamps: &[f64]) -> Result<(), IoError> {
    for (k, w) in stamps.windows(2).enumerate() {
        if w[1] < w[0] - 1e-6 {
            return Err(IoError::field(
                file,
                topic.to_string(),
                format!(
                    "clock jump: the header stamp goes back {:.3} s at message {} ({:.3} -> {:.3} s): the bag mixes clocks (wall and sim time?) or was recorded across a time reset; split it at the jump",
                    w[0] - w[1],
                    k + 1,
                    w[0],
                    w[1]
                ),
            ));
        }
    }
    Ok(())
}

/// Reads the bag at `path` for `robot` as `spec` says and pairs its frames (nothing is written).
pub fn read_bag(path: &Path, robot: &Robot, spec: &BagSpec) -> Result<BagImport, IoError> {
    check_spec(path, spec)?;
    let rec = read_topics(path, spec, false)?;
    let first = rec.first.clone();
    if rec.images.is_empty() {
        return Err(rec.missing(&spec.depth));
    }
    let Some(info) = rec.infos.first() else {
        return Err(rec.missing(&spec.camera_info));
    };
    let sources = joint_sources(&rec, robot, spec)?;
    check_clock(
        &first,
        &spec.depth,
        &rec.images.iter().map(|i| i.0).collect::<Vec<_>>(),
    )?;
    let camera = camera_of(&rec, robot, spec, info)?;
    // Pair.
    let mut images: Vec<&(f64, Image)> = rec.images.iter().collect();
    images.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut poses = Vec::new();
    let mut depth = Vec::new();
    let mut skipped = Vec::new();
    let mut holds = Holds::default();
    for (n, (t, im)) in images.iter().enumerate() {
        let id = format!("{n:04}");
        if im.width != info.width || im.height != info.height {
            return Err(IoError::field(
                &first,
                format!("{} message {n}", spec.depth),
                format!(
                    "a {} x {} image, but the camera info says {} x {}",
                    im.width, im.height, info.width, info.height
                ),
            ));
        }
        let map = depth_of(&first, &spec.depth, n, im)?;
        let Some((q_arm, q_head)) =
            holds.pair(&rec, &sources, spec, *t, poses.len(), &id, &mut skipped)?
        else {
            continue;
        };
        poses.push(PoseRecord {
            id: id.clone(),
            q_arms: Default::default(),
            q_arm,
            q_head,
            depth_png: None,
            depth_tiff: Some(format!("depth/{id}.tiff")),
        });
        depth.push(map);
    }
    let ids: Vec<String> = poses.iter().map(|p| p.id.clone()).collect();
    let (keep, stations) = holds.select(&ids, spec.every_frame, &mut skipped);
    let mut k = keep.iter();
    poses.retain(|_| *k.next().expect("one flag per pose"));
    let mut k = keep.iter();
    depth.retain(|_| *k.next().expect("one flag per map"));
    Ok(BagImport {
        index: DatasetIndex {
            format: DATASET_FORMAT.into(),
            robot: robot.rig.name().to_string(),
            description: Some(format!(
                "Imported by handeye import-bag from {} (joints {}, depth {}, camera info {})",
                path.display(),
                spec.joints.join(", "),
                spec.depth,
                spec.camera_info
            )),
            units: Units {
                length: LengthUnit::M,
                angle: AngleUnit::Rad,
            },
            camera: Some(camera),
            fixture_radius_m: Some(robot.fixture_radius()),
            poses,
        },
        depth,
        skipped,
        stations,
        messages: rec.messages,
    })
}

/// A bag of target poses (a board's or a tag's `geometry_msgs/msg/PoseStamped` in the camera
/// frame, from a detector) read and paired with the joints, as the rows of a CSV log.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseImport {
    /// Per pose: id, arm readings, head readings, the target's position (m) and its rotation as a
    /// unit quaternion `(x, y, z, w)`, in the camera frame the messages name.
    pub rows: Vec<PoseRow>,
    /// The pose messages left out, with the reason.
    pub skipped: Vec<Skipped>,
    /// The stations the rows came from (empty with `every_frame`).
    pub stations: Vec<Station>,
    /// Messages read on the chosen topics.
    pub messages: usize,
    /// The frame the poses are in (their header's `frame_id`).
    pub frame_id: String,
}

/// One paired target pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseRow {
    /// The message's index on its topic, as `0000`.
    pub id: String,
    /// Arm readings (rad; m for prismatic joints).
    pub q_arm: Vec<f64>,
    /// Head readings.
    pub q_head: Vec<f64>,
    /// The target's origin in the camera frame, m.
    pub position: [f64; 3],
    /// Its rotation, `(x, y, z, w)`, normalised.
    pub quaternion: [f64; 4],
}

/// Reads the joint states and the target poses of `pose_topic` (`geometry_msgs/msg/PoseStamped`)
/// from a bag and pairs them as [`read_bag`] pairs depth frames: the nearest joint state within
/// `max_dt`, only while the arm is still, one pose per hold unless `every_frame`. No depth, no
/// camera info: the detector that wrote the poses has done the vision.
pub fn read_pose_bag(
    path: &Path,
    robot: &Robot,
    spec: &BagSpec,
    pose_topic: &str,
) -> Result<PoseImport, IoError> {
    check_spec(path, spec)?;
    if robot.rig.n_arms() > 1 {
        return Err(IoError::new(
            path,
            format!(
                "--pose reads one target on one arm; the robot has {} arms: import each arm's poses from a one-arm robot file",
                robot.rig.n_arms()
            ),
        ));
    }
    let spec = BagSpec {
        depth: pose_topic.to_string(),
        ..spec.clone()
    };
    let rec = read_topics(path, &spec, true)?;
    let first = rec.first.clone();
    if rec.targets.is_empty() {
        return Err(rec.missing(pose_topic));
    }
    let sources = joint_sources(&rec, robot, &spec)?;
    check_clock(
        &first,
        pose_topic,
        &rec.targets.iter().map(|p| p.0).collect::<Vec<_>>(),
    )?;
    let mut targets: Vec<&(f64, PoseStamped)> = rec.targets.iter().collect();
    targets.sort_by(|a, b| a.0.total_cmp(&b.0));
    let frame_id = targets[0].1.header.frame_id.clone();
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    let mut holds = Holds::default();
    for (n, (t, msg)) in targets.iter().enumerate() {
        let id = format!("{n:04}");
        let p = &msg.pose.position;
        let o = &msg.pose.orientation;
        let norm = (o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt();
        let finite = [p.x, p.y, p.z, o.x, o.y, o.z, o.w]
            .iter()
            .all(|v| v.is_finite());
        if !finite || (norm - 1.0).abs() > 1e-3 {
            skipped.push(Skipped {
                id,
                reason: format!(
                    "not a pose: position ({}, {}, {}), orientation of norm {norm:.4}",
                    p.x, p.y, p.z
                ),
            });
            // A failed detection is not a move of the arm: the hold goes on.
            continue;
        }
        if msg.header.frame_id != frame_id {
            return Err(IoError::field(
                &first,
                format!("{pose_topic} message {n}"),
                format!(
                    "frame `{}`, where the first pose is in `{frame_id}`: one camera frame per bag",
                    msg.header.frame_id
                ),
            ));
        }
        let Some((q_arm, q_head)) =
            holds.pair(&rec, &sources, &spec, *t, rows.len(), &id, &mut skipped)?
        else {
            continue;
        };
        rows.push(PoseRow {
            id,
            q_arm,
            q_head,
            position: [p.x, p.y, p.z],
            quaternion: [o.x / norm, o.y / norm, o.z / norm, o.w / norm],
        });
    }
    let ids: Vec<String> = rows.iter().map(|r| r.id.clone()).collect();
    let (keep, stations) = holds.select(&ids, spec.every_frame, &mut skipped);
    let mut k = keep.iter();
    rows.retain(|_| *k.next().expect("one flag per row"));
    Ok(PoseImport {
        rows,
        skipped,
        stations,
        messages: rec.messages,
        frame_id,
    })
}

/// Writes the rows of a pose bag as a CSV log for `robot` (`id`, the joints by name, `x,y,z`,
/// `qx,qy,qz,qw`), atomically.
pub fn write_pose_log(out: &Path, robot: &Robot, imp: &PoseImport) -> Result<(), IoError> {
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "# Target poses in the camera frame `{}` paired with the joints by handeye import-bag; m and rad.",
        imp.frame_id
    );
    let names: Vec<String> = [ChainId::Arm(0), ChainId::Head]
        .iter()
        .flat_map(|&c| robot.rig.joints(c).iter().map(|j| j.name.clone()))
        .collect();
    // The torso's names where its readings lead arm 0's or the head's (where they are written).
    let carried = robot.rig.n_torso(ChainId::Arm(0)) + robot.rig.n_torso(ChainId::Head) > 0;
    let torso: Vec<String> = robot
        .rig
        .joints(ChainId::Torso)
        .iter()
        .filter(|_| carried)
        .map(|j| j.name.clone())
        .collect();
    let names: Vec<String> = torso.iter().cloned().chain(names).collect();
    let _ = writeln!(text, "id,{},x,y,z,qx,qy,qz,qw", names.join(","));
    // The torso's readings once (they lead both chains' on it), then each chain's own.
    let (nta, nth) = (
        robot.rig.n_torso(ChainId::Arm(0)),
        robot.rig.n_torso(ChainId::Head),
    );
    for r in &imp.rows {
        let torso_q = if nta > 0 {
            &r.q_arm[..nta]
        } else {
            &r.q_head[..nth]
        };
        let q: Vec<String> = torso_q
            .iter()
            .chain(&r.q_arm[nta..])
            .chain(&r.q_head[nth..])
            .map(|v| format!("{v}"))
            .collect();
        let _ = writeln!(
            text,
            "{},{},{},{},{},{},{},{},{}",
            r.id,
            q.join(","),
            r.position[0],
            r.position[1],
            r.position[2],
            r.quaternion[0],
            r.quaternion[1],
            r.quaternion[2],
            r.quaternion[3]
        );
    }
    super::write_atomic(out, text.as_bytes())
}

/// The thresholds make sense.
fn check_spec(path: &Path, spec: &BagSpec) -> Result<(), IoError> {
    if !(spec.max_dt_s > 0.0 && spec.still_rad_s >= 0.0) {
        return Err(IoError::new(
            path,
            "--max-dt must be positive and --still-threshold not negative".into(),
        ));
    }
    Ok(())
}

/// The messages of the chosen topics, from every MCAP file of a bag.
struct Recorded {
    /// The bag's first file (errors name it).
    first: PathBuf,
    joints: BTreeMap<String, Vec<JointState>>,
    images: Vec<(f64, Image)>,
    infos: Vec<CameraInfo>,
    right_infos: Vec<CameraInfo>,
    /// With a pose topic: its messages (on `spec.depth`'s name), with their stamps.
    targets: Vec<(f64, PoseStamped)>,
    /// Every topic of the bag and its type.
    seen: BTreeMap<String, String>,
    messages: usize,
}

impl Recorded {
    /// A topic with no messages: the error lists what the bag has.
    fn missing(&self, t: &str) -> IoError {
        IoError::field(
            &self.first,
            t.to_string(),
            format!(
                "no messages on this topic; the bag has: {}",
                self.seen
                    .iter()
                    .map(|(t, ty)| format!("{t} ({ty})"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    }
}

/// Reads every message of the spec's topics (with `poses`, `spec.depth` names a PoseStamped
/// topic), checking types, encodings, chunks and the summary's count.
fn read_topics(path: &Path, spec: &BagSpec, poses: bool) -> Result<Recorded, IoError> {
    let files = mcap_files(path)?;
    let mut rec = Recorded {
        first: files[0].clone(),
        joints: spec
            .joints
            .iter()
            .map(|t| (t.clone(), Vec::new()))
            .collect(),
        images: Vec::new(),
        infos: Vec::new(),
        right_infos: Vec::new(),
        targets: Vec::new(),
        seen: BTreeMap::new(),
        messages: 0,
    };
    let right_topic = spec.right_camera_info.as_deref().filter(|_| !poses);
    for file in &files {
        let bytes =
            std::fs::read(file).map_err(|e| IoError::new(file, format!("cannot read: {e}")))?;
        let stream = mcap::MessageStream::new(&bytes)
            .map_err(|e| IoError::new(file, format!("not an MCAP file: {e}")))?;
        // The summary's message count is checked against the chunks' at the end: a writer that
        // leaves chunk CRCs out (rosbags does) cannot otherwise show every corrupt chunk.
        let expected = mcap::Summary::read(&bytes)
            .map_err(|e| {
                IoError::new(
                    file,
                    format!("corrupt MCAP summary: {e}; nothing was written"),
                )
            })?
            .and_then(|s| s.stats.map(|st| st.message_count));
        let mut in_file = 0u64;
        for (k, m) in stream.enumerate() {
            in_file += 1;
            let m = m.map_err(|e| {
                IoError::new(
                    file,
                    format!("corrupt MCAP after {k} messages: {e}; nothing was written"),
                )
            })?;
            let topic = m.channel.topic.as_str();
            let ty = m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            rec.seen
                .entry(topic.to_string())
                .or_insert_with(|| ty.clone());
            let wanted = if rec.joints.contains_key(topic) {
                JOINT_STATE
            } else if topic == spec.depth {
                if poses {
                    POSE_STAMPED
                } else {
                    IMAGE
                }
            } else if !poses && (topic == spec.camera_info || Some(topic) == right_topic) {
                CAMERA_INFO
            } else {
                continue;
            };
            if ty != wanted {
                return Err(IoError::field(
                    file,
                    topic.to_string(),
                    format!("has type `{ty}`, not `{wanted}`"),
                ));
            }
            if m.channel.message_encoding != "cdr" {
                return Err(IoError::field(
                    file,
                    topic.to_string(),
                    format!(
                        "message encoding `{}`: ROS 2 bags hold `cdr`",
                        m.channel.message_encoding
                    ),
                ));
            }
            rec.messages += 1;
            match wanted {
                JOINT_STATE => {
                    let j: JointState = decode(file, topic, k, &m.data)?;
                    rec.joints.get_mut(topic).expect("checked").push(j);
                }
                IMAGE => {
                    let im: Image = decode(file, topic, k, &m.data)?;
                    rec.images.push((im.header.seconds(), im));
                }
                POSE_STAMPED => {
                    let p: PoseStamped = decode(file, topic, k, &m.data)?;
                    rec.targets.push((p.header.seconds(), p));
                }
                _ if Some(topic) == right_topic && topic != spec.camera_info => {
                    rec.right_infos.push(decode(file, topic, k, &m.data)?)
                }
                _ => rec.infos.push(decode(file, topic, k, &m.data)?),
            }
        }
        if let Some(n) = expected.filter(|&n| n != in_file) {
            return Err(IoError::new(
                file,
                format!("corrupt MCAP: its summary counts {n} messages, its chunks hold {in_file}; nothing was written"),
            ));
        }
    }
    for (t, v) in &rec.joints {
        if v.is_empty() {
            return Err(rec.missing(t));
        }
    }
    Ok(rec)
}

/// Where each robot joint comes from: `(chain, name, topic, index in its messages)`; the joint
/// topics' clocks checked.
type Source = (ChainId, String, String, usize);

fn joint_sources(rec: &Recorded, robot: &Robot, spec: &BagSpec) -> Result<Vec<Source>, IoError> {
    let first = &rec.first;
    // Clocks, per topic, in the order recorded.
    for (t, v) in &rec.joints {
        check_clock(
            first,
            t,
            &v.iter().map(|j| j.header.seconds()).collect::<Vec<_>>(),
        )?;
    }
    // Every robot joint from one of the topics.
    let mut out = Vec::new();
    for c in [ChainId::Arm(0), ChainId::Head] {
        for j in robot.rig.readings(c) {
            let name = &j.name;
            let found = rec.joints.iter().find_map(|(t, v)| {
                v[0].name
                    .iter()
                    .position(|n| n == name)
                    .map(|i| (t.clone(), i))
            });
            match found {
                Some((t, i)) => out.push((c, name.clone(), t, i)),
                None => {
                    return Err(IoError::field(
                        first,
                        spec.joints.join(", "),
                        format!(
                            "the robot's joint `{name}` is on none of the joint topics ({})",
                            rec.joints
                                .iter()
                                .map(|(t, v)| format!("{t} has {}", v[0].name.join(", ")))
                                .collect::<Vec<_>>()
                                .join("; ")
                        ),
                    ))
                }
            }
        }
    }
    Ok(out)
}

/// The arm's and head's readings for a frame at time `t`: from every joint topic the message
/// nearest in time, within `max_dt`, while every robot joint is still; else why not.
#[allow(clippy::type_complexity)]
fn readings_at(
    rec: &Recorded,
    sources: &[Source],
    spec: &BagSpec,
    t: f64,
) -> Result<Result<(Vec<f64>, Vec<f64>), String>, IoError> {
    let mut near: BTreeMap<&str, usize> = BTreeMap::new();
    for (topic, v) in &rec.joints {
        let i = v.partition_point(|j| j.header.seconds() < t);
        let best = [i.saturating_sub(1), i.min(v.len() - 1)]
            .into_iter()
            .min_by(|&a, &b| {
                (v[a].header.seconds() - t)
                    .abs()
                    .total_cmp(&(v[b].header.seconds() - t).abs())
            })
            .expect("two candidates");
        let dt = (v[best].header.seconds() - t).abs();
        if dt > spec.max_dt_s {
            return Ok(Err(format!(
                "no {topic} message within {:.3} s (the nearest is {dt:.3} s away)",
                spec.max_dt_s
            )));
        }
        near.insert(topic.as_str(), best);
    }
    for (_, name, topic, idx) in sources {
        let v = &rec.joints[topic];
        let i = near[topic.as_str()];
        let speed = if v[i].velocity.len() == v[i].name.len() {
            v[i].velocity[*idx].abs()
        } else {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(v.len() - 1));
            let dt = v[b].header.seconds() - v[a].header.seconds();
            if b > a && dt > 0.0 {
                (v[b].position[*idx] - v[a].position[*idx]).abs() / dt
            } else {
                0.0
            }
        };
        if speed.is_nan() || speed > spec.still_rad_s {
            return Ok(Err(format!(
                "the arm is moving: `{name}` at {speed:.3} rad/s (still means at most {})",
                spec.still_rad_s
            )));
        }
    }
    let mut q_arm = Vec::new();
    let mut q_head = Vec::new();
    for (chain, name, topic, idx) in sources {
        let j = &rec.joints[topic][near[topic.as_str()]];
        let Some(&v) = j.position.get(*idx) else {
            return Err(IoError::field(
                &rec.first,
                topic.to_string(),
                format!("a message names `{name}` but has no position for it"),
            ));
        };
        match chain {
            ChainId::Arm(_) => q_arm.push(v),
            ChainId::Head => q_head.push(v),
            // Never a source: the torso's readings lead its chains'.
            ChainId::Torso => {}
        }
    }
    Ok(Ok((q_arm, q_head)))
}

/// One hold: (frame index, time) of each of its frames, and its first frame's readings.
type Hold = (Vec<(usize, f64)>, Vec<f64>);

/// The holds of the arm as frames are paired (see [`Station`]).
#[derive(Default)]
struct Holds {
    /// Every hold so far.
    holds: Vec<Hold>,
    /// The last frame was paired (a skipped frame between two ends a hold).
    open: bool,
}

impl Holds {
    /// A frame that was not paired: the hold it interrupts ends.
    fn interrupt(&mut self) {
        self.open = false;
    }

    /// The readings of a frame at time `t` (see [`readings_at`]), which becomes paired frame
    /// `index` of its hold; or None, the frame listed in `skipped` with the reason and the hold it
    /// interrupts ended.
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn pair(
        &mut self,
        rec: &Recorded,
        sources: &[Source],
        spec: &BagSpec,
        t: f64,
        index: usize,
        id: &str,
        skipped: &mut Vec<Skipped>,
    ) -> Result<Option<(Vec<f64>, Vec<f64>)>, IoError> {
        match readings_at(rec, sources, spec, t)? {
            Ok((q_arm, q_head)) => {
                self.push(index, t, q_arm.iter().chain(&q_head).copied().collect());
                Ok(Some((q_arm, q_head)))
            }
            Err(reason) => {
                skipped.push(Skipped {
                    id: id.to_string(),
                    reason,
                });
                self.interrupt();
                Ok(None)
            }
        }
    }

    /// Paired frame `index` at time `t` with readings `q`.
    fn push(&mut self, index: usize, t: f64, q: Vec<f64>) {
        let same = self.open
            && self.holds.last().is_some_and(|(_, q0)| {
                q0.iter()
                    .zip(&q)
                    .all(|(a, b)| (a - b).abs() <= STATION_TOLERANCE)
            });
        if same {
            self.holds.last_mut().expect("open").0.push((index, t));
        } else {
            self.holds.push((vec![(index, t)], q));
        }
        self.open = true;
    }

    /// Which frames stay (the one nearest each hold's middle; all with `every_frame`), the
    /// stations, and the others added to `skipped` (sorted by id).
    fn select(
        self,
        ids: &[String],
        every_frame: bool,
        skipped: &mut Vec<Skipped>,
    ) -> (Vec<bool>, Vec<Station>) {
        if every_frame {
            return (vec![true; ids.len()], Vec::new());
        }
        let mut keep = vec![false; ids.len()];
        let mut stations = Vec::new();
        for (frames, _) in &self.holds {
            let (t0, t1) = (frames[0].1, frames[frames.len() - 1].1);
            let mid = 0.5 * (t0 + t1);
            let &(k, _) = frames
                .iter()
                .min_by(|a, b| (a.1 - mid).abs().total_cmp(&(b.1 - mid).abs()))
                .expect("a hold has a frame");
            keep[k] = true;
            let kept = ids[k].clone();
            for &(i, _) in frames {
                if i != k {
                    skipped.push(Skipped {
                        id: ids[i].clone(),
                        reason: format!(
                            "the same station as {kept} (a hold of {} frames over {:.2} s; the frame nearest its middle is kept, --every-frame keeps them all)",
                            frames.len(),
                            t1 - t0
                        ),
                    });
                }
            }
            stations.push(Station {
                id: kept,
                frames: frames.len(),
                seconds: t1 - t0,
            });
        }
        skipped.sort_by(|a, b| a.id.cmp(&b.id));
        (keep, stations)
    }
}

/// The depth camera's record: K's intrinsics and the stereo baseline (the right camera's P, the
/// depth camera's own P, or the robot file's stereo).
fn camera_of(
    rec: &Recorded,
    robot: &Robot,
    spec: &BagSpec,
    info: &CameraInfo,
) -> Result<CameraRecord, IoError> {
    let first = &rec.first;
    let k = info.k;
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(IoError::field(
            first,
            spec.camera_info.clone(),
            format!(
                "K has fx = {}, fy = {}: not a calibrated camera",
                k[0], k[4]
            ),
        ));
    }
    let baseline = if let Some(t) = spec.right_camera_info.as_deref() {
        let r = if t == spec.camera_info {
            rec.infos.first()
        } else {
            rec.right_infos.first()
        };
        let Some(r) = r else {
            return Err(rec.missing(t));
        };
        if r.p[3] == 0.0 || r.p[0] == 0.0 {
            return Err(IoError::field(
                first,
                t.to_string(),
                "P has no -fx B term: not a right camera's CameraInfo".into(),
            ));
        }
        (-r.p[3] / r.p[0]).abs()
    } else if info.p[3] != 0.0 && info.p[0] != 0.0 {
        (-info.p[3] / info.p[0]).abs()
    } else {
        match robot.stereo {
            Some(s) => s.baseline,
            None => {
                return Err(IoError::field(
                    first,
                    spec.camera_info.clone(),
                    format!("P holds no baseline (a left or mono camera) and the robot file has no `stereo` to take it from: give --right-camera-info TOPIC, or {}", crate::robot::ADD_STEREO),
                ))
            }
        }
    };
    Ok(CameraRecord {
        width: info.width,
        height: info.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        baseline_m: baseline,
        matcher_window_px: robot.stereo.and_then(|s| s.matcher_window_px),
        matcher: robot.stereo.and_then(|s| s.matcher),
    })
}

/// Writes `imp` as a dataset directory at `out` (which must not hold a dataset yet): the depth
/// images and `dataset.json` go into a sibling temporary directory first, renamed into place at
/// the end, so a failure leaves nothing behind.
pub fn write_bag_dataset(out: &Path, imp: &BagImport) -> Result<(), IoError> {
    use rayon::prelude::*;
    if out.join("dataset.json").exists() {
        return Err(IoError::new(
            out,
            "already holds a dataset: remove it or choose another --out".into(),
        ));
    }
    if out.exists()
        && std::fs::read_dir(out)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        return Err(IoError::new(
            out,
            "exists and is not empty: choose another --out".into(),
        ));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "dataset".into());
    let tmp = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = (|| {
        std::fs::create_dir_all(tmp.join("depth"))
            .map_err(|e| IoError::new(&tmp, format!("cannot create: {e}")))?;
        imp.index
            .poses
            .par_iter()
            .zip(&imp.depth)
            .try_for_each(|(p, map)| {
                // The directory is renamed into place whole: no per-file sync is needed.
                let f = tmp.join(p.depth_tiff.as_ref().expect("set"));
                let bytes = super::depth_image::encode_depth(&f, map)?;
                std::fs::write(&f, bytes)
                    .map_err(|e| IoError::new(&f, format!("cannot write: {e}")))
            })?;
        write_json(&tmp.join("dataset.json"), &imp.index)?;
        if out.exists() {
            std::fs::remove_dir(out)
                .map_err(|e| IoError::new(out, format!("cannot replace: {e}")))?;
        }
        std::fs::rename(&tmp, out)
            .map_err(|e| IoError::new(out, format!("cannot move the dataset into place: {e}")))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}
