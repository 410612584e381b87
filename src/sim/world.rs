//! The world: a true robot in its scene, seen by its stereo head. Generates calibration poses the
//! way the paper's robot does (active vision: the robot chooses poses where its own model says the
//! ball is in view, reachable and unoccluded, and aims its neck there), applies the unmodeled
//! errors, and renders the depth maps the stereo head would deliver, whether or not the real ball
//! ended up in view.

use super::poses::{in_view, sample_candidate_arms, PoseOptions};
use super::render::{render_into, TrueDepth};
use super::scene::{ClutterItem, Scene, SceneConfig};
use crate::base::rng;
use rand::RngExt;

/// Where the distractor waits while poses are checked: far outside any view.
const PARKED: [f64; 3] = [1.0e4, 1.0e4, 1.0e4];

/// How far right of what the finder can use the statistical model's crop reaches, px, for the
/// occlusion shadows cast into it: a surface at column `u + k` hides the left camera's pixel `u`
/// from the right camera only if its disparity exceeds `u`'s by more than `k`, so 64 px covers
/// everything nearer to the camera than the ball by up to 64 px of disparity (on Robonaut's head,
/// f B = 35 px m: down to 0.28 m from the camera for a ball at 0.55 m, 0.36 m for one at 1 m; the
/// matcher's own 128 px range ends at 0.28 m).
const OCCLUSION_REACH_PX: i64 = 64;
use super::cull;
use super::photo::Crop;
use super::stereo::{corrupt_crop_into, Scratch, StereoModel, StereoNoise};
use super::unmodeled::{apply, Unmodeled};
use crate::depth::DepthMap;
use crate::robot::{Params, Robot, Stereo};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How calibration poses are chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PoseConfig {
    /// Neck servo error per head joint (uniform in +-), deg.
    pub aim_jitter_deg: f64,
    /// Nearest depth of the ball's centre, m.
    pub min_range_m: f64,
    /// Farthest depth of the ball's centre, m.
    pub max_range_m: f64,
    /// Pixels the ball's silhouette keeps from the image edges, in both cameras.
    pub margin_px: f64,
    /// Attempts per pose before giving up.
    pub max_attempts: usize,
    /// Reject poses where the robot's model says links collide with each other or the scene.
    pub check_collisions: bool,
    /// Reject poses where the robot's model says something hides the ball from either camera.
    pub check_occlusion: bool,
}

impl Default for PoseConfig {
    fn default() -> Self {
        PoseConfig {
            aim_jitter_deg: 2.0,
            min_range_m: 0.3,
            max_range_m: 1.5,
            margin_px: 4.0,
            max_attempts: 300,
            check_collisions: true,
            check_occlusion: true,
        }
    }
}

impl PoseConfig {
    /// The pose rules as the samplers take them (angles in rad).
    pub fn options(&self) -> PoseOptions {
        PoseOptions {
            aim_jitter: self.aim_jitter_deg.to_radians(),
            min_range: self.min_range_m,
            max_range: self.max_range_m,
            margin_px: self.margin_px,
            max_attempts: self.max_attempts,
        }
    }
}

/// Everything about the world besides the robot and its truth: the scene, the stereo matcher, the
/// unmodeled errors, the pose rules. Every field has a default; a scenario overrides what it needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Scene geometry.
    pub scene: SceneConfig,
    /// The stereo matcher's noise and artefacts.
    pub stereo: StereoNoise,
    /// Errors the model does not describe.
    pub unmodeled: Unmodeled,
    /// Pose generation.
    pub poses: PoseConfig,
    /// A second ball placed near the fixture in every rendered frame, to test the BallFinder.
    pub distractor: Option<Distractor>,
}

/// A distractor ball: each rendered frame puts it at a random distance in
/// `[min_distance_m, max_distance_m]` from the fixture's true centre, in a random direction
/// perpendicular to the left camera's view ray (beside the fixture, so it hides nothing). It is
/// placed after the collision and occlusion checks and only for rendering.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Distractor {
    /// Its radius, m (another radius than the fixture's, or the finder could not tell them apart).
    pub radius_m: f64,
    /// Nearest centre-to-centre distance, m.
    pub min_distance_m: f64,
    /// Farthest centre-to-centre distance, m.
    pub max_distance_m: f64,
}

impl WorldConfig {
    /// Checks every part; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        self.scene
            .validate()
            .map_err(|m| format!("world.scene.{m}"))?;
        self.stereo
            .validate()
            .map_err(|m| format!("world.stereo.{m}"))?;
        self.unmodeled
            .validate()
            .map_err(|m| format!("world.unmodeled.{m}"))?;
        let p = &self.poses;
        if !(p.min_range_m > 0.0 && p.max_range_m > p.min_range_m && p.max_range_m.is_finite()) {
            return Err(format!(
                "world.poses: range [{}, {}] m: need 0 < min_range_m < max_range_m",
                p.min_range_m, p.max_range_m
            ));
        }
        if !(p.aim_jitter_deg.is_finite() && p.aim_jitter_deg >= 0.0) {
            return Err(format!(
                "world.poses.aim_jitter_deg = {}: must be >= 0",
                p.aim_jitter_deg
            ));
        }
        if !(p.margin_px.is_finite() && p.margin_px >= 0.0) {
            return Err(format!(
                "world.poses.margin_px = {}: must be >= 0",
                p.margin_px
            ));
        }
        if p.max_attempts == 0 {
            return Err("world.poses.max_attempts must be at least 1".into());
        }
        if let Some(d) = &self.distractor {
            if !(d.radius_m.is_finite() && d.radius_m > 0.0) {
                return Err(format!(
                    "world.distractor.radius_m = {}: must be positive",
                    d.radius_m
                ));
            }
            if !(d.min_distance_m.is_finite()
                && d.max_distance_m.is_finite()
                && d.min_distance_m >= 0.0
                && d.max_distance_m >= d.min_distance_m)
            {
                return Err(format!(
                    "world.distractor: distances [{}, {}] m: need 0 <= min_distance_m <= max_distance_m",
                    d.min_distance_m, d.max_distance_m
                ));
            }
        }
        Ok(())
    }
}

/// A simulation that cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is invalid.
    #[error("{0}")]
    Config(String),
    /// No acceptable pose was found.
    #[error(
        "{stream} pose {index}: none of {attempts} random poses was acceptable; rejections: {reasons}. \
         Check the robot's joint limits, mounts and camera, or loosen world.poses"
    )]
    NoPose {
        /// Dataset / stream name.
        stream: String,
        /// Pose index.
        index: usize,
        /// Attempts made.
        attempts: usize,
        /// Rejection counts by reason.
        reasons: String,
    },
}

/// One arm in a simulated pose: what the robot logs of it and what the world knows.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmTruth {
    /// Reported readings (rad).
    pub reading: Vec<f64>,
    /// Physical joint angles (rad).
    pub physical: Vec<f64>,
    /// The fixture's offset in the hand this pose, m.
    pub grasp_offset: Vector3<f64>,
    /// The true fixture centre in the left camera's optical frame, m (wherever it is: in view or
    /// not).
    pub fixture_eye: Vector3<f64>,
}

/// One simulated pose: what the robot logs and what the world knows, for every arm. The neck was
/// aimed at arm `target`'s ball; the accessors without an arm (`reading_arm`, `fixture_eye`, ...)
/// are that arm's.
#[derive(Clone, Debug, PartialEq)]
pub struct SimPose {
    /// Pose id.
    pub id: String,
    /// The arm whose ball the robot looked at (0 for a one-arm robot).
    pub target: usize,
    /// Every arm, in arm order.
    pub arms: Vec<ArmTruth>,
    /// Reported head readings (rad).
    pub reading_head: Vec<f64>,
    /// Physical head joint angles (rad).
    pub physical_head: Vec<f64>,
    /// The distractor ball's centre in the same frame, m, when the world has one and the pose was
    /// rendered.
    pub distractor_eye: Option<Vector3<f64>>,
    /// Candidates tried before this one was accepted.
    pub attempts: usize,
}

impl SimPose {
    /// A pose from what the unmodeled errors made of its readings, with each arm's true fixture
    /// `eyes` (no distractor placed yet).
    fn new(
        id: String,
        target: usize,
        pt: super::unmodeled::PoseTruth,
        eyes: Vec<Vector3<f64>>,
        attempts: usize,
    ) -> SimPose {
        let arms = pt
            .reading_arms
            .into_iter()
            .zip(pt.physical_arms)
            .zip(pt.grasp_offsets)
            .zip(eyes)
            .map(
                |(((reading, physical), grasp_offset), fixture_eye)| ArmTruth {
                    reading,
                    physical,
                    grasp_offset,
                    fixture_eye,
                },
            )
            .collect();
        SimPose {
            id,
            target,
            arms,
            reading_head: pt.reading_head,
            physical_head: pt.physical_head,
            distractor_eye: None,
            attempts,
        }
    }

    /// The target arm.
    pub fn arm(&self) -> &ArmTruth {
        &self.arms[self.target]
    }

    /// The target arm's reported readings (rad).
    pub fn reading_arm(&self) -> &[f64] {
        &self.arm().reading
    }

    /// The target arm's physical joint angles (rad).
    pub fn physical_arm(&self) -> &[f64] {
        &self.arm().physical
    }

    /// The target arm's fixture offset in its hand, m.
    pub fn grasp_offset(&self) -> Vector3<f64> {
        self.arm().grasp_offset
    }

    /// The target arm's true fixture centre in the left camera's optical frame, m.
    pub fn fixture_eye(&self) -> Vector3<f64> {
        self.arm().fixture_eye
    }

    /// Every arm's physical joint angles, for [`Scene::update_arms`].
    pub fn physical_arms(&self) -> Vec<&[f64]> {
        self.arms.iter().map(|a| a.physical.as_slice()).collect()
    }

    /// Every arm's grasp offset, for [`Scene::update_arms`].
    pub fn grasp_offsets(&self) -> Vec<Vector3<f64>> {
        self.arms.iter().map(|a| a.grasp_offset).collect()
    }
}

/// A pose and its depth map.
#[derive(Clone, Debug, PartialEq)]
pub struct SimFrame {
    /// The pose.
    pub pose: SimPose,
    /// The depth map the stereo head delivers (None when rendering was not asked for).
    pub depth: Option<DepthMap>,
}

/// Why candidates were rejected, counted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rejections(pub BTreeMap<String, usize>);

impl Rejections {
    fn add(&mut self, why: &str) {
        // Group by the reason's kind, not its numbers.
        let key = why.split(':').next().unwrap_or(why);
        let key = key.split(" at depth").next().unwrap_or(key).to_string();
        *self.0.entry(key).or_default() += 1;
    }

    /// Total rejected candidates.
    pub fn total(&self) -> usize {
        self.0.values().sum()
    }
}

impl std::fmt::Display for Rejections {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.0.iter().map(|(k, v)| format!("{k} ({v})")).collect();
        f.write_str(&parts.join(", "))
    }
}

/// Buffers reused from frame to frame.
struct Buffers {
    ideal: TrueDepth,
    scratch: Scratch,
}

impl Default for Buffers {
    fn default() -> Self {
        Buffers {
            ideal: TrueDepth {
                width: 0,
                height: 0,
                z: Vec::new(),
                cos_incidence: Vec::new(),
                weak_texture: Vec::new(),
            },
            scratch: Scratch::default(),
        }
    }
}

/// The robot in its world.
pub struct World<'a> {
    /// The robot (model structure, camera, fixture).
    pub robot: &'a Robot,
    /// The configuration.
    pub cfg: WorldConfig,
    stereo: Stereo,
    /// The scene's configuration: the world's, plus the distractor as the last clutter item.
    scene_cfg: SceneConfig,
    /// The rendered head's frames on disk, when asked for (`HANDEYE_FRAME_CACHE`).
    cache: Option<super::frame_cache::FrameCache>,
}

impl<'a> World<'a> {
    /// A world for `robot`; checks the configuration and that the robot has a stereo head.
    pub fn new(robot: &'a Robot, mut cfg: WorldConfig) -> Result<World<'a>, SimError> {
        cfg.validate().map_err(SimError::Config)?;
        cfg.unmodeled = cfg.unmodeled.effective();
        let stereo = robot.stereo.ok_or_else(|| {
            SimError::Config(format!(
                "{}: the robot file has no `stereo` section; the simulation needs its camera: {}",
                robot.origin,
                crate::robot::ADD_STEREO
            ))
        })?;
        stereo
            .validate()
            .map_err(|m| SimError::Config(format!("{}: stereo: {m}", robot.origin)))?;
        // The simulated head runs the software the world's stereo model is.
        let stereo = Stereo {
            matcher: cfg.stereo.software(),
            ..stereo
        };
        let mut scene_cfg = cfg.scene.clone();
        if let Some(d) = &cfg.distractor {
            scene_cfg.clutter.push(ClutterItem::Ball {
                center_m: PARKED,
                radius_m: d.radius_m,
            });
        }
        let mut world = World {
            robot,
            cfg,
            stereo,
            scene_cfg,
            cache: None,
        };
        world.cache = world
            .identity()
            .and_then(|id| super::frame_cache::FrameCache::from_env(&id));
        Ok(world)
    }

    /// What the rendered head's frames depend on besides the pose (None for the statistical
    /// model, which caches nothing).
    fn identity(&self) -> Option<String> {
        (self.cfg.stereo.model == StereoModel::Matcher)
            .then(|| format!("{:?}\n{:?}\n{:?}", self.robot, self.cfg, self.scene_cfg))
    }

    /// The world with its rendered head's frames cached in `dir` (see `HANDEYE_FRAME_CACHE`,
    /// which `World::new` reads), or not cached (None).
    pub fn with_frame_cache(mut self, dir: Option<std::path::PathBuf>) -> World<'a> {
        self.cache = match (dir, self.identity()) {
            (Some(d), Some(id)) => super::frame_cache::FrameCache::in_dir(d, &id),
            _ => None,
        };
        self
    }

    /// The stereo head.
    pub fn stereo(&self) -> &Stereo {
        &self.stereo
    }

    /// `n` poses of the true robot `truth`, the neck aimed with the robot's belief `model`; with
    /// `render`, each with its depth map. Pose `i` uses its own stream (`seed`, `stream`, `i`).
    /// `progress` is called after each pose.
    #[allow(clippy::too_many_arguments)]
    pub fn generate(
        &self,
        truth: &Params,
        model: &Params,
        n: usize,
        seed: u64,
        stream: &str,
        render_depth: bool,
        progress: Option<&(dyn Fn(usize) + Sync)>,
    ) -> Result<(Vec<SimFrame>, Rejections), SimError> {
        // Every pose has its own random stream, so poses are independent: they run in parallel,
        // each worker with its own scene and buffers, and the result does not depend on the order.
        // The true scene renders; the robot's own scene (its model's links, no stray objects)
        // decides which poses it takes.
        Scene::new(self.robot, truth, &self.scene_cfg).map_err(SimError::Config)?;
        Scene::new(self.robot, model, &self.cfg.scene).map_err(SimError::Config)?;
        let done = std::sync::atomic::AtomicUsize::new(0);
        let results: Vec<Result<(SimFrame, Rejections), SimError>> = (0..n)
            .into_par_iter()
            .map_init(
                || {
                    let scene = Scene::new(self.robot, truth, &self.scene_cfg)
                        .expect("the same inputs built a scene just above");
                    let believed = Scene::new(self.robot, model, &self.cfg.scene)
                        .expect("the same inputs built a scene just above");
                    (scene, believed, Buffers::default())
                },
                |(scene, believed, bufs), i| {
                    let mut rej = Rejections::default();
                    let r = self
                        .one(
                            (scene, believed),
                            (truth, model),
                            seed,
                            stream,
                            i,
                            render_depth,
                            &mut rej,
                            bufs,
                        )
                        .map(|f| (f, rej));
                    if let Some(p) = progress {
                        p(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                    }
                    r
                },
            )
            .collect();
        let mut rejections = Rejections::default();
        let mut out = Vec::with_capacity(n);
        for r in results {
            let (frame, rej) = r?;
            for (k, v) in rej.0 {
                *rejections.0.entry(k).or_default() += v;
            }
            out.push(frame);
        }
        Ok((out, rejections))
    }

    /// The frames of given readings (prerecorded configurations): no sampling, no aiming, no
    /// rejection; a pose whose ball is not in view is still returned (its depth map shows why).
    /// `model` is what the robot believes (the rendered head matches where it predicts the ball).
    /// One-arm robots only (a log's pose holds one arm's readings).
    pub fn replay(
        &self,
        truth: &Params,
        model: &Params,
        poses: &[(String, Vec<f64>, Vec<f64>)],
        seed: u64,
        stream: &str,
        render_depth: bool,
    ) -> Result<Vec<SimFrame>, SimError> {
        if self.robot.rig.n_arms() != 1 {
            return Err(SimError::Config(format!(
                "{}: prerecorded poses replay one arm's readings, and this robot has {} arms",
                self.robot.origin,
                self.robot.rig.n_arms()
            )));
        }
        let mut scene = Scene::new(self.robot, truth, &self.scene_cfg).map_err(SimError::Config)?;
        let mut out = Vec::new();
        let mut bufs = Buffers::default();
        for (i, (id, qa, qh)) in poses.iter().enumerate() {
            let mut r = rng::stream(seed, stream, i as u64);
            let pt = apply(&self.cfg.unmodeled, self.robot, truth, &[qa], qh, &mut r)
                .map_err(|e| SimError::Config(format!("pose {id}: {e}")))?;
            let eyes = self
                .true_fixture_eyes(truth, &pt)
                .map_err(|e| SimError::Config(format!("pose {id}: {e}")))?;
            let mut pose = SimPose::new(id.clone(), 0, pt, eyes, 1);
            let depth = if render_depth {
                scene
                    .update_arms(
                        self.robot,
                        truth,
                        &pose.physical_arms(),
                        &pose.physical_head,
                        &pose.grasp_offsets(),
                    )
                    .map_err(SimError::Config)?;
                self.place_distractor(&mut scene, truth, &mut pose, seed, stream, i)?;
                Some(self.render(&scene, (truth, model), &pose, seed, stream, i, &mut bufs)?)
            } else {
                None
            };
            out.push(SimFrame { pose, depth });
        }
        Ok(out)
    }

    /// The rendered head's full record of poses already generated (pose `index` of `stream`, as
    /// [`World::generate`] numbered them): both cameras' shots with what each pixel truly sees,
    /// the disparities and the depth map, exactly as the world rendered them, each with its pose
    /// as staged (the distractor placed). For checks and figures; the world's own frames keep only
    /// the depth map.
    pub fn matched_frames(
        &self,
        truth: &Params,
        model: &Params,
        poses: &[(usize, SimPose)],
        seed: u64,
        stream: &str,
    ) -> Result<Vec<(SimPose, super::matcher::Matched)>, SimError> {
        let mut scene = self.scene(truth)?;
        let cfg = &self.cfg.stereo.matcher;
        let mut out = Vec::with_capacity(poses.len());
        for (i, pose) in poses {
            let mut pose = pose.clone();
            let (cam, right) = self.stage(&mut scene, truth, &mut pose, seed, stream, *i)?;
            let seeds = self.predicted_balls(model, &pose);
            let roi = super::matcher::culled_roi(&scene, &cam, &self.stereo, &seeds, cfg)
                .unwrap_or_else(|| super::matcher::full_roi(&self.stereo, cfg));
            let frame_id = rng::mix(rng::stream_key(stream) ^ rng::mix(*i as u64));
            let m = super::matcher::match_frame(
                &scene,
                &cam,
                &right,
                &self.stereo,
                roi,
                cfg,
                (seed, frame_id),
                true,
            )
            .map_err(|m| SimError::Config(format!("pose {}: stereo matcher: {m}", pose.id)))?;
            out.push((pose, m));
        }
        Ok(out)
    }

    /// Puts `scene` (built from `truth`) at a pose already generated (pose `index` of `stream`):
    /// every arm, the distractor (recorded in `pose`); returns the true left and right cameras.
    pub fn stage(
        &self,
        scene: &mut Scene,
        truth: &Params,
        pose: &mut SimPose,
        seed: u64,
        stream: &str,
        index: usize,
    ) -> Result<(crate::robot::Frame, crate::robot::Frame), SimError> {
        scene
            .update_arms(
                self.robot,
                truth,
                &pose.physical_arms(),
                &pose.physical_head,
                &pose.grasp_offsets(),
            )
            .map_err(SimError::Config)?;
        self.place_distractor(scene, truth, pose, seed, stream, index)?;
        let cam = self
            .robot
            .rig
            .camera_pose(truth, &pose.physical_head)
            .map_err(|e| SimError::Config(e.to_string()))?;
        let err = &self.cfg.unmodeled.stereo;
        let right = super::matcher::right_camera(
            &cam,
            &self.stereo,
            err.baseline_scale,
            err.right_yaw_deg.to_radians(),
        );
        Ok((cam, right))
    }

    /// A scene of the true robot `truth` with the world's objects (the distractor included), for
    /// [`World::stage`].
    pub fn scene(&self, truth: &Params) -> Result<Scene, SimError> {
        Scene::new(self.robot, truth, &self.scene_cfg).map_err(SimError::Config)
    }

    /// Every arm's true fixture centre in the eye frame at the pose's physical angles, each shifted
    /// by its grasp offset.
    fn true_fixture_eyes(
        &self,
        truth: &Params,
        pt: &super::unmodeled::PoseTruth,
    ) -> Result<Vec<Vector3<f64>>, String> {
        let rig = &self.robot.rig;
        let mut p = truth.clone();
        for (arm, g) in pt.grasp_offsets.iter().enumerate() {
            let f0 = rig.fixture_offset_of(arm);
            for k in 0..3 {
                p[f0 + k] += g[k];
            }
        }
        (0..rig.n_arms())
            .map(|arm| {
                rig.fixture_in_eye_of(&p, arm, &pt.physical_arms[arm], &pt.physical_head)
                    .map_err(|e| e.to_string())
            })
            .collect()
    }

    /// Pose `i`: candidates drawn until the robot's model (`model`, and `believed`, its scene)
    /// says the ball is in range and fully inside both images, the arms collide with nothing and
    /// nothing hides the ball; then the true robot (`truth`, `scene`) moves there and, with
    /// `render_depth`, its depth map is rendered, wherever the real ball ended up. A robot with
    /// several arms moves them all and looks at arm `i mod n`'s ball.
    #[allow(clippy::too_many_arguments)]
    fn one(
        &self,
        (scene, believed): (&mut Scene, &mut Scene),
        (truth, model): (&Params, &Params),
        seed: u64,
        stream: &str,
        i: usize,
        render_depth: bool,
        rejections: &mut Rejections,
        bufs: &mut Buffers,
    ) -> Result<SimFrame, SimError> {
        let robot = self.robot;
        let opts = self.cfg.poses.options();
        let target = i % robot.rig.n_arms();
        let radius = robot.fixture_radii[target];
        let mut r = rng::stream(seed, stream, i as u64);
        let mut local = Rejections::default();
        let pc = &self.cfg.poses;
        let no_grasp = vec![Vector3::zeros(); robot.rig.n_arms()];
        for attempt in 1..=opts.max_attempts {
            let mut reject = |why: String| {
                local.add(&why);
                rejections.add(&why);
            };
            let (q_arms, q_head) = match sample_candidate_arms(robot, model, target, &opts, &mut r)
            {
                Ok(c) => c,
                Err(e) => {
                    reject(e);
                    continue;
                }
            };
            // What the robot believes about the commanded pose.
            let eye = match robot
                .rig
                .fixture_in_eye_of(model, target, &q_arms[target], &q_head)
            {
                Ok(e) => e,
                Err(e) => {
                    reject(e.to_string());
                    continue;
                }
            };
            if let Some(why) = in_view(&self.stereo, &eye, radius, &opts) {
                reject(why);
                continue;
            }
            let qs: Vec<&[f64]> = q_arms.iter().map(|q| q.as_slice()).collect();
            if pc.check_collisions || pc.check_occlusion {
                believed
                    .update_arms(robot, model, &qs, &q_head, &no_grasp)
                    .map_err(SimError::Config)?;
            }
            if pc.check_collisions {
                if let Some((a, b)) = believed.collisions().into_iter().next() {
                    reject(format!("collision: {a} touches {b}"));
                    continue;
                }
            }
            if pc.check_occlusion {
                let cam = robot
                    .rig
                    .camera_pose(model, &q_head)
                    .map_err(|e| SimError::Config(e.to_string()))?;
                let ball_body = cam.transform_point(&eye);
                let right = cam.transform_point(&Vector3::new(self.stereo.baseline, 0.0, 0.0));
                if let Some(why) = believed
                    .ball_occluded_of(target, &cam.pos, &ball_body, radius)
                    .or_else(|| believed.ball_occluded_of(target, &right, &ball_body, radius))
                {
                    reject(format!("occluded: {why}"));
                    continue;
                }
            }
            // The robot moves there: the truth decides what its joints and the ball really do.
            let pt = apply(&self.cfg.unmodeled, robot, truth, &qs, &q_head, &mut r)
                .map_err(SimError::Config)?;
            let eyes = self
                .true_fixture_eyes(truth, &pt)
                .map_err(|e| SimError::Config(format!("{stream} pose {i}: {e}")))?;
            let mut pose = SimPose::new(format!("{i:04}"), target, pt, eyes, attempt);
            let depth = if render_depth {
                scene
                    .update_arms(
                        robot,
                        truth,
                        &pose.physical_arms(),
                        &pose.physical_head,
                        &pose.grasp_offsets(),
                    )
                    .map_err(SimError::Config)?;
                self.place_distractor(scene, truth, &mut pose, seed, stream, i)?;
                Some(self.render(scene, (truth, model), &pose, seed, stream, i, bufs)?)
            } else {
                None
            };
            return Ok(SimFrame { pose, depth });
        }
        Err(SimError::NoPose {
            stream: stream.to_string(),
            index: i,
            attempts: opts.max_attempts,
            reasons: local.to_string(),
        })
    }

    /// Moves the distractor (if any) beside the pose's fixture and records where it is.
    fn place_distractor(
        &self,
        scene: &mut Scene,
        truth: &Params,
        pose: &mut SimPose,
        seed: u64,
        stream: &str,
        i: usize,
    ) -> Result<(), SimError> {
        let Some(d) = &self.cfg.distractor else {
            return Ok(());
        };
        // Its own stream, so adding a distractor changes nothing else about the world.
        let mut r = rng::stream(seed, &format!("{stream}/distractor"), i as u64);
        let fixture_eye = pose.fixture_eye();
        let view = fixture_eye.normalize();
        let e1 = view.cross(&Vector3::x()).normalize();
        let e2 = view.cross(&e1);
        let phi = r.random_range(0.0..std::f64::consts::TAU);
        let dist = d.min_distance_m + (d.max_distance_m - d.min_distance_m) * r.random::<f64>();
        let eye = fixture_eye + (e1 * phi.cos() + e2 * phi.sin()) * dist;
        let cam = self
            .robot
            .rig
            .camera_pose(truth, &pose.physical_head)
            .map_err(|e| SimError::Config(e.to_string()))?;
        let k = self.scene_cfg.clutter.len() - 1;
        // A second ball beside the fixture tests the finder only where the fixture itself is seen
        // (fully inside both images, hidden by nothing): where it is not, no finder could tell a
        // lone ball of its radius from it. The scene's designer, not the robot, decides this.
        // (Parked first: the scene still holds the last frame's distractor.)
        scene.move_clutter(k, &Vector3::from(PARKED));
        let k_int = &self.stereo.intrinsics;
        let r = self.robot.fixture_radii[pose.target];
        let margin = self.cfg.poses.margin_px;
        let ball_body = cam.transform_point(&fixture_eye);
        let right = cam.transform_point(&Vector3::new(self.stereo.baseline, 0.0, 0.0));
        let seen = k_int.sphere_inside(&fixture_eye, r, margin)
            && k_int.sphere_inside(&self.stereo.to_right(&fixture_eye), r, margin)
            && scene
                .ball_occluded_of(pose.target, &cam.pos, &ball_body, r)
                .is_none()
            && scene
                .ball_occluded_of(pose.target, &right, &ball_body, r)
                .is_none();
        if seen {
            scene.move_clutter(k, &cam.transform_point(&eye));
            pose.distractor_eye = Some(eye);
        } else {
            pose.distractor_eye = None;
        }
        Ok(())
    }

    /// The depth map of a pose the scene is already at, as the head's stereo model computes it
    /// (`model`, the robot's belief, says where the rendered head matches).
    #[allow(clippy::too_many_arguments)]
    fn render(
        &self,
        scene: &Scene,
        (truth, model): (&Params, &Params),
        pose: &SimPose,
        seed: u64,
        stream: &str,
        i: usize,
        bufs: &mut Buffers,
    ) -> Result<DepthMap, SimError> {
        let cam = self
            .robot
            .rig
            .camera_pose(truth, &pose.physical_head)
            .expect("checked when the pose was accepted");
        let frame_id = rng::mix(rng::stream_key(stream) ^ rng::mix(i as u64));
        if self.cfg.stereo.model == StereoModel::Matcher {
            return self.matched(scene, (truth, model), pose, &cam, seed, frame_id);
        }
        let k = &self.stereo.intrinsics;
        let crop = if self.cfg.stereo.full_frame {
            Crop::full(k)
        } else {
            match self.statistical_crop(scene, model, pose, &cam) {
                Some(c) => c,
                None => return Ok(DepthMap::empty(k.width, k.height)),
            }
        };
        let max_range = k.fx * self.stereo.baseline / self.cfg.stereo.min_disparity_px.max(1e-3);
        render_into(
            scene,
            &cam,
            &crop.intrinsics(k),
            max_range.min(100.0),
            &mut bufs.ideal,
        );
        let mut out = DepthMap::empty(0, 0);
        corrupt_crop_into(
            &bufs.ideal,
            crop,
            (k.width, k.height),
            &self.stereo,
            &self.cfg.stereo,
            &self.cfg.unmodeled.stereo,
            seed,
            frame_id,
            &mut bufs.scratch,
            &mut out,
        );
        Ok(out)
    }

    /// Where the robot's model predicts each arm's ball in the left camera at the pose's readings:
    /// the target's always, the others' where the model puts them in view.
    pub fn predicted_balls(&self, model: &Params, pose: &SimPose) -> Vec<Vector3<f64>> {
        self.predicted_arms(model, pose)
            .into_iter()
            .map(|(_, p)| p)
            .collect()
    }

    /// [`World::predicted_balls`] with each ball's arm.
    fn predicted_arms(&self, model: &Params, pose: &SimPose) -> Vec<(usize, Vector3<f64>)> {
        let rig = &self.robot.rig;
        let opts = self.cfg.poses.options();
        (0..rig.n_arms())
            .filter_map(|arm| {
                let p = rig
                    .fixture_in_eye_of(model, arm, &pose.arms[arm].reading, &pose.reading_head)
                    .ok()?;
                let r = self.robot.fixture_radii[arm];
                (arm == pose.target || in_view(&self.stereo, &p, r, &opts).is_none())
                    .then_some((arm, p))
            })
            .collect()
    }

    /// The crop the statistical model computes for a pose (None: nothing the finder could use is
    /// in view): the pixels whose point lies within `roi_radius_m` of a ball the model predicts
    /// ([`super::cull::culled_need`]) and those of the predicted arms' true balls (the finder's
    /// bound is computed on them), with the margins the model's steps need: the surface
    /// emulation's half window, the fattening's reach, the vertical carry and a pixel for the
    /// edges, on every side, and [`OCCLUSION_REACH_PX`] more to the right.
    fn statistical_crop(
        &self,
        scene: &Scene,
        model: &Params,
        pose: &SimPose,
        cam: &crate::robot::Frame,
    ) -> Option<Crop> {
        let noise = &self.cfg.stereo;
        let arms = self.predicted_arms(model, pose);
        let seeds: Vec<Vector3<f64>> = arms.iter().map(|(_, p)| *p).collect();
        let mut need = cull::culled_need(scene, cam, &self.stereo, &seeds, noise.roi_radius_m)
            .unwrap_or(cull::Need::NONE);
        for &(arm, _) in &arms {
            let r = self.robot.fixture_radii[arm];
            if let Some(b) = cull::ball_need(&self.stereo, &pose.arms[arm].fixture_eye, r) {
                need.include(b.u0, b.u1, b.v0, b.v1);
            }
        }
        let margin = (noise.window_px / 2) as i64
            + noise.fattening_px.ceil() as i64
            + noise.vertical_lag_px.abs().ceil() as i64
            + 2;
        cull::statistical_crop(&self.stereo, &need.some()?, margin, OCCLUSION_REACH_PX)
    }

    /// The rendered head's depth map of a pose: both cameras' crops around where the model predicts
    /// the balls, matched.
    fn matched(
        &self,
        scene: &Scene,
        (truth, model): (&Params, &Params),
        pose: &SimPose,
        cam: &crate::robot::Frame,
        seed: u64,
        frame_id: u64,
    ) -> Result<DepthMap, SimError> {
        let k = &self.stereo.intrinsics;
        let cfg = &self.cfg.stereo.matcher;
        let seeds = self.predicted_balls(model, pose);
        let Some(roi) = super::matcher::culled_roi(scene, cam, &self.stereo, &seeds, cfg) else {
            return Ok(DepthMap::empty(k.width, k.height));
        };
        let key = self
            .cache
            .as_ref()
            .map(|_| format!("{truth:?}\n{model:?}\n{pose:?}\n{seed}\n{frame_id}"));
        let invalid = ((roi.min_disparity - 1) * crate::stereo::DISP_SCALE) as i16;
        if let (Some(c), Some(key)) = (&self.cache, &key) {
            if let Some(d) = c.load(key, roi.crop.width, roi.crop.height, invalid) {
                return Ok(super::matcher::depth_of(&d, roi, &self.stereo));
            }
        }
        let err = &self.cfg.unmodeled.stereo;
        let right = super::matcher::right_camera(
            cam,
            &self.stereo,
            err.baseline_scale,
            err.right_yaw_deg.to_radians(),
        );
        let m = super::matcher::match_frame(
            scene,
            cam,
            &right,
            &self.stereo,
            roi,
            cfg,
            (seed, frame_id),
            false,
        )
        .map_err(|m| SimError::Config(format!("pose {}: stereo matcher: {m}", pose.id)))?;
        if let (Some(c), Some(key)) = (&self.cache, &key) {
            c.store(key, &m.disparity);
        }
        Ok(m.depth)
    }
}
