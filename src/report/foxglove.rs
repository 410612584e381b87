//! A calibration to look at: an MCAP file for Foxglove (`handeye view`), one step per pose.
//!
//! Foxglove reads MCAP files whose messages are JSON with a JSON schema named after one of its
//! own message types, so no protobuf is needed. Per pose, at `t = pose index + 1` seconds:
//!
//! - `/tf` (`foxglove.FrameTransforms`): for each parameter set (`before`, `after`, ...) every frame
//!   of the rig in the body frame `body`: each chain's mount and link frames
//!   (`SET/CHAIN/0` .. `SET/CHAIN/n`), the camera's optical frame `SET/camera` and the target's
//!   frame on the hand `SET/target`;
//! - `/targets` (`foxglove.SceneUpdate`): per set, in its camera frame, the measured target
//!   (blue), the predicted one (the set's colour), the line between them and a label with the
//!   pose's id and error; and each set's chains drawn as lines through their frames' origins;
//! - `/SET/cloud` (`foxglove.PointCloud`), when the pose has a depth map: the points the head
//!   measured, in that set's camera frame, so that the ball sits where vision saw it.
//!
//! The prediction is what the calibration compares a measurement with (the fixture in the eye
//! frame through the stereo slots, [`crate::robot::Prepared::measured`]), so the line's length is
//! the pose's residual under that set, exactly.

use crate::base::Observation;
use crate::robot::{ChainId, Frame, KinematicsError, Params, Robot};
use base64::Engine as _;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// A parameter set to draw: its name (a frame prefix: letters, digits, `_`, `-`) and values.
#[derive(Clone, Copy, Debug)]
pub struct ViewSet<'a> {
    /// `before`, `after`, ...
    pub name: &'a str,
    /// The parameters.
    pub params: &'a Params,
}

/// One pose to draw: its observation and, if there is one, the depth map's points in the
/// camera's optical frame (m).
#[derive(Clone, Debug)]
pub struct ViewPose<'a> {
    /// The observation.
    pub obs: &'a Observation,
    /// Measured points in the eye frame.
    pub cloud: Option<Vec<Vector3<f32>>>,
}

/// What [`write_view`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewSummary {
    /// Poses written.
    pub poses: usize,
    /// Messages written, all topics.
    pub messages: usize,
    /// Topics, in channel order.
    pub topics: Vec<String>,
    /// Per set, the RMS of the drawn residuals (m).
    pub rms: Vec<(String, f64)>,
}

/// A view that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// A set's name cannot prefix frame ids.
    #[error("`{0}` cannot name a set in the view: use letters, digits, _ and -")]
    BadName(String),
    /// No pose or no set.
    #[error("nothing to draw: {0}")]
    Empty(&'static str),
    /// A pose's readings do not fit the robot.
    #[error("pose `{id}`: {source}")]
    Pose {
        /// Pose id.
        id: String,
        /// Why.
        source: KinematicsError,
    },
    /// Writing the file failed.
    #[error("writing the MCAP file: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// Foxglove's colours of the sets, in order (red, green, orange, purple), and the measurement's.
const SET_COLOURS: [[f64; 3]; 4] = [
    [0.90, 0.25, 0.20],
    [0.20, 0.75, 0.30],
    [0.95, 0.60, 0.10],
    [0.60, 0.30, 0.80],
];
const MEASURED_COLOUR: [f64; 3] = [0.20, 0.45, 0.95];

/// Writes the view of `poses` under every set in `sets` to `out` (see the module's documentation).
///
/// ```
/// # use handeye::robot::Robot;
/// # use handeye::base::Observation;
/// # use handeye::report::foxglove::{write_view, ViewPose, ViewSet};
/// let robot = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/tiago_head_camera.json")).unwrap();
/// let p = robot.params(None).unwrap();
/// let (q_arm, q_head) = (vec![0.2; 7], vec![0.1, -0.3]);
/// let seen = robot.rig.prepare(p).unwrap().measured(0, &q_arm, &q_head).unwrap();
/// // A measurement 1 cm off the prediction along the optical axis.
/// let obs = Observation { id: "p0".into(), arm: 0, q_arm, q_head,
///     measured: seen + nalgebra::Vector3::new(0.0, 0.0, 0.01),
///     covariance: None, radius: None, rotation: None };
/// let mut file = std::io::Cursor::new(Vec::new());
/// let s = write_view(&robot, &[ViewSet { name: "before", params: p }],
///                    &[ViewPose { obs: &obs, cloud: None }], &mut file).unwrap();
/// assert_eq!((s.poses, s.messages), (1, 2));
/// assert!((s.rms[0].1 - 0.01).abs() < 1e-9);
/// ```
pub fn write_view<W: Write + Seek>(
    robot: &Robot,
    sets: &[ViewSet],
    poses: &[ViewPose],
    out: W,
) -> Result<ViewSummary, ViewError> {
    check_view(sets, poses)?;
    let rig = &robot.rig;
    let prepared = sets
        .iter()
        .map(|s| rig.prepare(s.params))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| ViewError::Pose {
            id: "(parameters)".into(),
            source,
        })?;
    let mut w = mcap::Writer::new(out)?;
    let none = BTreeMap::new();
    let tf_schema = w.add_schema(
        "foxglove.FrameTransforms",
        "jsonschema",
        frame_transforms_schema().to_string().as_bytes(),
    )?;
    let scene_schema = w.add_schema(
        "foxglove.SceneUpdate",
        "jsonschema",
        scene_update_schema().to_string().as_bytes(),
    )?;
    let tf = w.add_channel(tf_schema, "/tf", "json", &none)?;
    let targets = w.add_channel(scene_schema, "/targets", "json", &none)?;
    let mut topics = vec!["/tf".to_string(), "/targets".to_string()];
    let mut clouds = Vec::new();
    if poses.iter().any(|p| p.cloud.is_some()) {
        let cloud_schema = w.add_schema(
            "foxglove.PointCloud",
            "jsonschema",
            point_cloud_schema().to_string().as_bytes(),
        )?;
        for s in sets {
            let topic = format!("/{}/cloud", s.name);
            clouds.push(w.add_channel(cloud_schema, &topic, "json", &none)?);
            topics.push(topic);
        }
    }
    let mut messages = 0;
    let mut sq = vec![0.0; sets.len()];
    for (i, pose) in poses.iter().enumerate() {
        let o = pose.obs;
        let t_ns = (i as u64 + 1) * 1_000_000_000;
        let stamp = json!({"sec": i + 1, "nsec": 0});
        let mut transforms = Vec::new();
        let mut entities = Vec::new();
        for (k, (s, prep)) in sets.iter().zip(&prepared).enumerate() {
            let bad = |source| ViewError::Pose {
                id: o.id.clone(),
                source,
            };
            let colour = SET_COLOURS[k % SET_COLOURS.len()];
            let mut skeleton = Vec::new();
            for (chain, q) in [(ChainId::Arm(o.arm), &o.q_arm), (ChainId::Head, &o.q_head)] {
                let frames = prep.link_frames(chain, q).map_err(bad)?;
                let cname = rig.chain_name(chain);
                for (l, f) in frames.iter().enumerate() {
                    transforms.push(transform(&stamp, &format!("{}/{cname}/{l}", s.name), f));
                }
                skeleton.push(line_strip(
                    frames.iter().map(|f| f.pos).collect(),
                    colour,
                    0.006,
                ));
            }
            let camera = prep.camera_pose(&o.q_head).map_err(bad)?;
            let hand = prep.hand_pose_of(o.arm, &o.q_arm).map_err(bad)?;
            let target = hand.compose(&s.params.fixture_frame_of(rig, o.arm));
            transforms.push(transform(&stamp, &format!("{}/camera", s.name), &camera));
            transforms.push(transform(&stamp, &format!("{}/target", s.name), &target));
            let predicted = prep.measured(o.arm, &o.q_arm, &o.q_head).map_err(bad)?;
            let err = (predicted - o.measured).norm();
            sq[k] += err * err;
            let ball = robot.fixture_radii.get(o.arm).copied().unwrap_or(0.02) * 2.0;
            entities.push(target_entity(
                &stamp, s.name, o, &predicted, ball, colour, err,
            ));
            entities.push(json!({
                "timestamp": stamp,
                "frame_id": "body",
                "id": format!("{}/chains", s.name),
                "frame_locked": true,
                "lines": skeleton
            }));
            if let Some(points) = &pose.cloud {
                let msg = cloud(&stamp, &format!("{}/camera", s.name), points);
                write(&mut w, clouds[k], i, t_ns, &msg)?;
                messages += 1;
            }
        }
        write(&mut w, tf, i, t_ns, &json!({ "transforms": transforms }))?;
        write(
            &mut w,
            targets,
            i,
            t_ns,
            &json!({ "deletions": [], "entities": entities }),
        )?;
        messages += 2;
    }
    w.finish()?;
    let n = poses.len() as f64;
    Ok(ViewSummary {
        poses: poses.len(),
        messages,
        topics,
        rms: sets
            .iter()
            .zip(&sq)
            .map(|(s, q)| (s.name.to_string(), (q / n).sqrt()))
            .collect(),
    })
}

/// At least one set and one pose, each set's name fit for a topic.
fn check_view(sets: &[ViewSet], poses: &[ViewPose]) -> Result<(), ViewError> {
    if sets.is_empty() {
        return Err(ViewError::Empty("no parameter set"));
    }
    if poses.is_empty() {
        return Err(ViewError::Empty("no pose"));
    }
    for s in sets {
        let ok = !s.name.is_empty()
            && s.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            return Err(ViewError::BadName(s.name.to_string()));
        }
    }
    Ok(())
}

/// One set's target at one pose, in the camera frame: the measured and the predicted ball, the
/// line between them and its length as a label.
fn target_entity(
    stamp: &Value,
    set: &str,
    o: &Observation,
    predicted: &Vector3<f64>,
    ball: f64,
    colour: [f64; 3],
    err: f64,
) -> Value {
    json!({
        "timestamp": stamp,
        "frame_id": format!("{}/camera", set),
        "id": format!("{}/target", set),
        "frame_locked": true,
        "metadata": [
            {"key": "pose", "value": o.id},
            {"key": "error_mm", "value": format!("{:.2}", err * 1e3)}
        ],
        "spheres": [sphere(&o.measured, ball, MEASURED_COLOUR, 0.6),
                    sphere(predicted, ball, colour, 0.6)],
        "lines": [line_strip(vec![o.measured, *predicted], colour, 0.003)],
        "texts": [{
            "pose": pose_json(&(predicted + Vector3::new(0.0, -1.5 * ball, 0.0)),
                              &UnitQuaternion::identity()),
            "billboard": true,
            "font_size": 14.0,
            "scale_invariant": true,
            "color": colour_json(colour, 1.0),
            "text": format!("{} {}: {:.1} mm", set, o.id, err * 1e3)
        }]
    })
}

fn write<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    channel_id: u16,
    sequence: usize,
    t_ns: u64,
    msg: &Value,
) -> Result<(), ViewError> {
    let header = mcap::records::MessageHeader {
        channel_id,
        sequence: sequence as u32,
        log_time: t_ns,
        publish_time: t_ns,
    };
    w.write_to_known_channel(&header, msg.to_string().as_bytes())?;
    Ok(())
}

fn quaternion(f: &Frame) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&f.rot))
}

fn vec_json(v: &Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn pose_json(p: &Vector3<f64>, q: &UnitQuaternion<f64>) -> Value {
    json!({"position": vec_json(p), "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}})
}

fn colour_json(c: [f64; 3], a: f64) -> Value {
    json!({"r": c[0], "g": c[1], "b": c[2], "a": a})
}

fn transform(stamp: &Value, child: &str, f: &Frame) -> Value {
    let q = quaternion(f);
    json!({
        "timestamp": stamp,
        "parent_frame_id": "body",
        "child_frame_id": child,
        "translation": vec_json(&f.pos),
        "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}
    })
}

fn sphere(p: &Vector3<f64>, diameter: f64, c: [f64; 3], a: f64) -> Value {
    json!({
        "pose": pose_json(p, &UnitQuaternion::identity()),
        "size": {"x": diameter, "y": diameter, "z": diameter},
        "color": colour_json(c, a)
    })
}

fn line_strip(points: Vec<Vector3<f64>>, c: [f64; 3], thickness: f64) -> Value {
    json!({
        "type": 0,
        "pose": pose_json(&Vector3::zeros(), &UnitQuaternion::identity()),
        "thickness": thickness,
        "scale_invariant": false,
        "points": points.iter().map(vec_json).collect::<Vec<_>>(),
        "color": colour_json(c, 1.0),
        "colors": [],
        "indices": []
    })
}

/// A point cloud of float32 x, y, z (12 bytes a point), the data base64 as Foxglove's JSON
/// encoding of bytes.
fn cloud(stamp: &Value, frame: &str, points: &[Vector3<f32>]) -> Value {
    let mut data = Vec::with_capacity(12 * points.len());
    for p in points {
        for v in [p.x, p.y, p.z] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    // Foxglove's numeric type FLOAT32 is 7.
    json!({
        "timestamp": stamp,
        "frame_id": frame,
        "pose": pose_json(&Vector3::zeros(), &UnitQuaternion::identity()),
        "point_stride": 12,
        "fields": [
            {"name": "x", "offset": 0, "type": 7},
            {"name": "y", "offset": 4, "type": 7},
            {"name": "z", "offset": 8, "type": 7}
        ],
        "data": base64::engine::general_purpose::STANDARD.encode(&data)
    })
}

// The JSON schemas: the fields this writer fills, with Foxglove's names and types (its
// documentation of foxglove.FrameTransforms, foxglove.SceneUpdate and foxglove.PointCloud).
// Foxglove chooses its rendering by the schema's name; the schema lets other tools read the JSON.

fn time_schema() -> Value {
    json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}})
}

fn xyz_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
        "w": {"type": "number"}}})
}

fn pose_schema() -> Value {
    json!({"type": "object", "properties": {
        "position": xyz_schema(), "orientation": quaternion_schema()}})
}

fn colour_schema() -> Value {
    json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"},
        "a": {"type": "number"}}})
}

fn frame_transforms_schema() -> Value {
    json!({
        "title": "foxglove.FrameTransforms",
        "type": "object",
        "properties": {"transforms": {"type": "array", "items": {
            "title": "foxglove.FrameTransform",
            "type": "object",
            "properties": {
                "timestamp": time_schema(),
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": xyz_schema(),
                "rotation": quaternion_schema()
            }}}}
    })
}

fn scene_update_schema() -> Value {
    let array = |item: Value| json!({"type": "array", "items": item});
    json!({
        "title": "foxglove.SceneUpdate",
        "type": "object",
        "properties": {
            "deletions": array(json!({"type": "object", "properties": {
                "timestamp": time_schema(), "type": {"type": "integer"}, "id": {"type": "string"}}})),
            "entities": array(json!({
                "title": "foxglove.SceneEntity",
                "type": "object",
                "properties": {
                    "timestamp": time_schema(),
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "frame_locked": {"type": "boolean"},
                    "metadata": array(json!({"type": "object", "properties": {
                        "key": {"type": "string"}, "value": {"type": "string"}}})),
                    "spheres": array(json!({"type": "object", "properties": {
                        "pose": pose_schema(), "size": xyz_schema(), "color": colour_schema()}})),
                    "lines": array(json!({"type": "object", "properties": {
                        "type": {"type": "integer"},
                        "pose": pose_schema(),
                        "thickness": {"type": "number"},
                        "scale_invariant": {"type": "boolean"},
                        "points": array(xyz_schema()),
                        "color": colour_schema(),
                        "colors": array(colour_schema()),
                        "indices": array(json!({"type": "integer"}))}})),
                    "texts": array(json!({"type": "object", "properties": {
                        "pose": pose_schema(),
                        "billboard": {"type": "boolean"},
                        "font_size": {"type": "number"},
                        "scale_invariant": {"type": "boolean"},
                        "color": colour_schema(),
                        "text": {"type": "string"}}}))
                }}))
        }
    })
}

fn point_cloud_schema() -> Value {
    json!({
        "title": "foxglove.PointCloud",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "pose": pose_schema(),
            "point_stride": {"type": "integer", "minimum": 0},
            "fields": {"type": "array", "items": {"type": "object", "properties": {
                "name": {"type": "string"},
                "offset": {"type": "integer", "minimum": 0},
                "type": {"type": "integer"}}}},
            "data": {"type": "string", "contentEncoding": "base64"}
        }
    })
}
