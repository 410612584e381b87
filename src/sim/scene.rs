//! The scene, in rapier3d (parry underneath): the arm's links as capsules attached to their DH frames,
//! the chest, the fixture (ball, handle, hand guard), a floor, and clutter. Built once per world and
//! updated per pose; collision and occlusion checks use rapier's queries. This module and
//! [`super::render`] are the only places that touch parry and rapier types.

use crate::robot::{ChainId, Frame, Params, Robot};
use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Vector as PVec};
use parry3d_f64::query::Ray;
use rapier3d_f64::geometry::{
    ActiveCollisionTypes, Collider, ColliderBuilder, ColliderHandle, SharedShape,
};
use rapier3d_f64::pipeline::{PhysicsWorld, QueryFilter};
use serde::{Deserialize, Serialize};

/// Geometry of the scene around the robot (body frame, metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Height of the floor (a plane z = floor_z_m), or none.
    pub floor_z_m: Option<f64>,
    /// Radius of the capsules around the arm's and neck's links.
    pub link_radius_m: f64,
    /// Radius of the hand (a ball at the hand frame's origin).
    pub hand_radius_m: f64,
    /// The chest / body as a box, or none.
    pub body: Option<BoxSpec>,
    /// The fixture's handle and hand guard (the ball's radius is the robot file's).
    pub fixture: FixtureGeometry,
    /// Boxes and balls in the workspace (e.g. a distractor ball of another radius).
    pub clutter: Vec<ClutterItem>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            floor_z_m: None,
            link_radius_m: 0.04,
            hand_radius_m: 0.05,
            body: None,
            fixture: FixtureGeometry::default(),
            clutter: Vec::new(),
        }
    }
}

/// An axis-aligned box in the body frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Centre, m.
    pub center_m: [f64; 3],
    /// Half extents, m.
    pub half_extents_m: [f64; 3],
}

/// The fixture of the paper's Figure 2 besides the ball: a handle from the hand to the ball and a
/// hand guard (a disk around the handle).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FixtureGeometry {
    /// Handle radius, m.
    pub handle_radius_m: f64,
    /// Guard radius, m.
    pub guard_radius_m: f64,
    /// Guard thickness, m.
    pub guard_thickness_m: f64,
    /// Where the guard sits along the handle, as a fraction of the hand-to-ball distance.
    pub guard_at: f64,
}

impl Default for FixtureGeometry {
    fn default() -> Self {
        FixtureGeometry {
            handle_radius_m: 0.012,
            guard_radius_m: 0.045,
            guard_thickness_m: 0.006,
            guard_at: 0.35,
        }
    }
}

/// Something in the workspace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClutterItem {
    /// A box.
    Box {
        /// Centre (body frame), m.
        center_m: [f64; 3],
        /// Half extents, m.
        half_extents_m: [f64; 3],
    },
    /// A ball (e.g. a distractor of another radius than the fixture).
    Ball {
        /// Centre (body frame), m.
        center_m: [f64; 3],
        /// Radius, m.
        radius_m: f64,
    },
}

impl SceneConfig {
    /// Checks every size; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be a positive length"))
            }
        };
        pos("link_radius_m", self.link_radius_m)?;
        pos("hand_radius_m", self.hand_radius_m)?;
        pos("fixture.handle_radius_m", self.fixture.handle_radius_m)?;
        pos("fixture.guard_radius_m", self.fixture.guard_radius_m)?;
        pos("fixture.guard_thickness_m", self.fixture.guard_thickness_m)?;
        if !(self.fixture.guard_at > 0.0 && self.fixture.guard_at < 1.0) {
            return Err(format!(
                "fixture.guard_at = {}: must be in (0, 1)",
                self.fixture.guard_at
            ));
        }
        if let Some(z) = self.floor_z_m {
            if !z.is_finite() {
                return Err(format!("floor_z_m = {z} is not finite"));
            }
        }
        if let Some(b) = &self.body {
            for v in b.half_extents_m {
                pos("body.half_extents_m", v)?;
            }
        }
        for (i, c) in self.clutter.iter().enumerate() {
            match c {
                ClutterItem::Box {
                    half_extents_m,
                    center_m,
                } => {
                    for v in half_extents_m {
                        pos(&format!("clutter[{i}].half_extents_m"), *v)?;
                    }
                    if !center_m.iter().all(|v| v.is_finite()) {
                        return Err(format!("clutter[{i}].center_m is not finite"));
                    }
                }
                ClutterItem::Ball { radius_m, center_m } => {
                    pos(&format!("clutter[{i}].radius_m"), *radius_m)?;
                    if !center_m.iter().all(|v| v.is_finite()) {
                        return Err(format!("clutter[{i}].center_m is not finite"));
                    }
                }
            }
        }
        Ok(())
    }
}

/// What a collider is attached to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Attach {
    /// Fixed in the body frame.
    Body,
    /// A frame of a chain: 0 = the mount frame, k = after link k.
    Link(ChainId, usize),
}

/// What a scene item is, for reports and collision rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItemKind {
    /// A chain's link (1-based) or the mount-to-first-joint segment (0).
    Link(ChainId, usize),
    /// The hand.
    Hand,
    /// The calibration ball.
    FixtureBall,
    /// The fixture's handle or guard.
    FixturePart,
    /// The chest.
    Body,
    /// The floor.
    Floor,
    /// A clutter item (index in the scene config).
    Clutter(usize),
}

struct Item {
    handle: ColliderHandle,
    kind: ItemKind,
    attach: Attach,
    /// Pose of the collider in its attachment frame.
    local: Frame,
    /// For links: the segment end in the attachment frame (None for others).
    segment: Option<Vector3<f64>>,
}

/// The scene at the pose of the last [`Scene::update`].
pub struct Scene {
    world: PhysicsWorld,
    items: Vec<Item>,
    /// Pairs (item indices) allowed to touch: structurally adjacent parts.
    allowed: Vec<(usize, usize)>,
    fixture_ball: usize,
}

/// Converts a frame to parry's pose.
pub(crate) fn to_pose(f: &Frame) -> Pose {
    let m = parry3d_f64::math::Matrix::from_cols_array(&[
        f.rot[(0, 0)],
        f.rot[(1, 0)],
        f.rot[(2, 0)],
        f.rot[(0, 1)],
        f.rot[(1, 1)],
        f.rot[(2, 1)],
        f.rot[(0, 2)],
        f.rot[(1, 2)],
        f.rot[(2, 2)],
    ]);
    let q = parry3d_f64::math::Rotation::from_mat3(&m).normalize();
    Pose::from_parts(to_pvec(&f.pos), q)
}

pub(crate) fn to_pvec(v: &Vector3<f64>) -> PVec {
    PVec::new(v.x, v.y, v.z)
}

/// [`to_pvec`] back: parry's vector as nalgebra's.
pub(crate) fn from_pvec(v: PVec) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn frame_at(p: Vector3<f64>) -> Frame {
    Frame {
        rot: nalgebra::Matrix3::identity(),
        pos: p,
    }
}

/// A frame whose z axis is `axis` (unit), at `p`.
fn frame_z_along(p: Vector3<f64>, axis: Vector3<f64>) -> Frame {
    let z = axis.normalize();
    let helper = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = helper.cross(&z).normalize();
    let y = z.cross(&x);
    Frame {
        rot: nalgebra::Matrix3::from_columns(&[x, y, z]),
        pos: p,
    }
}

fn builder(shape: SharedShape, index: usize) -> Collider {
    ColliderBuilder::new(shape)
        .active_collision_types(ActiveCollisionTypes::all())
        .user_data(index as u128)
        .build()
}

impl Scene {
    /// Builds the scene for a robot with its true parameters `truth` (link lengths come from them).
    pub fn new(robot: &Robot, truth: &Params, cfg: &SceneConfig) -> Result<Scene, String> {
        cfg.validate()?;
        let rig = &robot.rig;
        let prep = rig.prepare(truth).map_err(|e| e.to_string())?;
        let mut world = PhysicsWorld::new();
        let mut items: Vec<Item> = Vec::new();
        let mut add =
            |world: &mut PhysicsWorld, shape: SharedShape, kind, attach, local, segment| {
                let index = items.len();
                let handle = world.insert_collider(builder(shape, index), None);
                items.push(Item {
                    handle,
                    kind,
                    attach,
                    local,
                    segment,
                });
                index
            };
        // Links: a capsule from each frame's origin to the next one's (at zero readings; the segment
        // of a revolute link does not depend on its joint).
        for chain in [ChainId::Arm, ChainId::Head] {
            let n = rig.joints(chain).len();
            let zero = vec![0.0; n];
            let frames = prep.link_frames(chain, &zero).map_err(|e| e.to_string())?;
            for k in 1..frames.len() {
                let seg = frames[k - 1].inverse().compose(&frames[k]).pos;
                if seg.norm() < 1e-3 {
                    continue;
                }
                let r = cfg.link_radius_m;
                add(
                    &mut world,
                    SharedShape::capsule(PVec::ZERO, to_pvec(&seg), r),
                    ItemKind::Link(chain, k),
                    Attach::Link(chain, k - 1),
                    Frame::identity(),
                    Some(seg),
                );
            }
        }
        let n_arm = rig.joints(ChainId::Arm).len();
        let hand = Attach::Link(ChainId::Arm, n_arm);
        add(
            &mut world,
            SharedShape::ball(cfg.hand_radius_m),
            ItemKind::Hand,
            hand,
            Frame::identity(),
            None,
        );
        // The fixture: ball, handle from the hand toward the ball, guard around the handle.
        let pe = truth.fixture(rig);
        let radius = robot.fixture_radius;
        let fixture_ball = add(
            &mut world,
            SharedShape::ball(radius),
            ItemKind::FixtureBall,
            hand,
            frame_at(pe),
            None,
        );
        let len = pe.norm();
        if len > radius + 1e-3 {
            let axis = pe / len;
            let a = axis * (len * 0.2);
            let b = axis * (len - radius * 0.5);
            add(
                &mut world,
                SharedShape::capsule(to_pvec(&a), to_pvec(&b), cfg.fixture.handle_radius_m),
                ItemKind::FixturePart,
                hand,
                Frame::identity(),
                None,
            );
            // A cylinder's axis is its local y: turn it onto the handle.
            let mut guard = frame_z_along(axis * (len * cfg.fixture.guard_at), axis);
            guard.rot *= nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
            add(
                &mut world,
                SharedShape::cylinder(
                    cfg.fixture.guard_thickness_m / 2.0,
                    cfg.fixture.guard_radius_m,
                ),
                ItemKind::FixturePart,
                hand,
                guard,
                None,
            );
        }
        if let Some(b) = &cfg.body {
            let h = b.half_extents_m;
            add(
                &mut world,
                SharedShape::cuboid(h[0], h[1], h[2]),
                ItemKind::Body,
                Attach::Body,
                frame_at(Vector3::from(b.center_m)),
                None,
            );
        }
        if let Some(z) = cfg.floor_z_m {
            add(
                &mut world,
                SharedShape::halfspace(PVec::Z),
                ItemKind::Floor,
                Attach::Body,
                frame_at(Vector3::new(0.0, 0.0, z)),
                None,
            );
        }
        for (i, c) in cfg.clutter.iter().enumerate() {
            let (shape, center) = match *c {
                ClutterItem::Box {
                    center_m,
                    half_extents_m: h,
                } => (SharedShape::cuboid(h[0], h[1], h[2]), center_m),
                ClutterItem::Ball { center_m, radius_m } => (SharedShape::ball(radius_m), center_m),
            };
            add(
                &mut world,
                shape,
                ItemKind::Clutter(i),
                Attach::Body,
                frame_at(Vector3::from(center)),
                None,
            );
        }
        let mut scene = Scene {
            world,
            items,
            allowed: Vec::new(),
            fixture_ball,
        };
        // Structural contacts: parts that touch at zero readings (a joint's neighbours overlap
        // within the capsules' radius, the shoulder segment runs inside the chest, the hand holds the
        // fixture) never count as collisions.
        let za = vec![0.0; n_arm];
        let zh = vec![0.0; rig.joints(ChainId::Head).len()];
        scene.update(robot, truth, &za, &zh, &Vector3::zeros())?;
        let mut allowed = scene.touching_pairs();
        let link_index = |k: ItemKind| match k {
            ItemKind::Link(c, l) => Some((c, l)),
            _ => None,
        };
        for (i, a) in scene.items.iter().enumerate() {
            for (j, b) in scene.items.iter().enumerate().skip(i + 1) {
                let adjacent = match (link_index(a.kind), link_index(b.kind)) {
                    (Some((ca, la)), Some((cb, lb))) => ca == cb && la.abs_diff(lb) <= 1,
                    _ => false,
                };
                let fixture_in_hand = matches!(
                    (a.kind, b.kind),
                    (
                        ItemKind::Hand | ItemKind::FixturePart | ItemKind::FixtureBall,
                        ItemKind::Hand | ItemKind::FixturePart | ItemKind::FixtureBall
                    )
                ) || (matches!(a.kind, ItemKind::Link(ChainId::Arm, l) if l == n_arm)
                    && matches!(
                        b.kind,
                        ItemKind::Hand | ItemKind::FixturePart | ItemKind::FixtureBall
                    ));
                if adjacent || fixture_in_hand {
                    allowed.push((i, j));
                }
            }
        }
        allowed.sort_unstable();
        allowed.dedup();
        scene.allowed = allowed;
        Ok(scene)
    }

    /// Moves every part to the pose of the true robot at physical joint angles `q_arm`, `q_head`
    /// (the fixture shifted by `grasp_offset` in the hand frame), and refreshes collision detection.
    pub fn update(
        &mut self,
        robot: &Robot,
        truth: &Params,
        q_arm: &[f64],
        q_head: &[f64],
        grasp_offset: &Vector3<f64>,
    ) -> Result<(), String> {
        let rig = &robot.rig;
        let prep = rig.prepare(truth).map_err(|e| e.to_string())?;
        let arm = prep
            .link_frames(ChainId::Arm, q_arm)
            .map_err(|e| e.to_string())?;
        let head = prep
            .link_frames(ChainId::Head, q_head)
            .map_err(|e| e.to_string())?;
        for it in &self.items {
            let base = match it.attach {
                Attach::Body => Frame::identity(),
                Attach::Link(ChainId::Arm, k) => arm[k],
                Attach::Link(ChainId::Head, k) => head[k],
            };
            let mut local = it.local;
            if matches!(it.kind, ItemKind::FixtureBall | ItemKind::FixturePart) {
                local.pos += grasp_offset;
            }
            // A prismatic joint changes its link's length: follow it.
            if let (Some(seg0), Attach::Link(chain, k)) = (it.segment, it.attach) {
                let frames = if chain == ChainId::Arm { &arm } else { &head };
                let seg = frames[k].inverse().compose(&frames[k + 1]).pos;
                if (seg - seg0).norm() > 1e-9 {
                    if let Some(co) = self.world.colliders.get_mut(it.handle) {
                        co.set_shape(SharedShape::capsule(
                            PVec::ZERO,
                            to_pvec(&seg),
                            co.shape().as_capsule().map(|c| c.radius).unwrap_or(0.04),
                        ));
                    }
                }
            }
            if let Some(co) = self.world.colliders.get_mut(it.handle) {
                co.set_position(to_pose(&base.compose(&local)));
            }
        }
        self.world.detect_collisions(&(), &());
        Ok(())
    }

    /// Moves clutter item `k` (its index in the scene configuration) so its centre is at `center`
    /// (body frame); call before [`Scene::update`]'s collision results are needed, or after it for
    /// rendering only. Returns false if there is no such item.
    pub fn move_clutter(&mut self, k: usize, center: &Vector3<f64>) -> bool {
        let Some(it) = self
            .items
            .iter_mut()
            .find(|it| it.kind == ItemKind::Clutter(k))
        else {
            return false;
        };
        it.local = frame_at(*center);
        if let Some(co) = self.world.colliders.get_mut(it.handle) {
            co.set_position(to_pose(&it.local));
        }
        true
    }

    /// Item index pairs whose shapes touch now.
    fn touching_pairs(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for pair in self.world.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let (Some(a), Some(b)) = (
                self.world.colliders.get(pair.collider1),
                self.world.colliders.get(pair.collider2),
            ) else {
                continue;
            };
            let (i, j) = (a.user_data as usize, b.user_data as usize);
            out.push((i.min(j), i.max(j)));
        }
        out.sort_unstable();
        out
    }

    /// Collisions at the current pose (pairs of parts that touch and are not structurally adjacent),
    /// as readable names.
    pub fn collisions(&self) -> Vec<(String, String)> {
        self.touching_pairs()
            .into_iter()
            .filter(|p| self.allowed.binary_search(p).is_err())
            .map(|(i, j)| (self.name(i), self.name(j)))
            .collect()
    }

    fn name(&self, i: usize) -> String {
        match self.items[i].kind {
            ItemKind::Link(c, k) => format!("{c} link {k}"),
            ItemKind::Hand => "hand".into(),
            ItemKind::FixtureBall => "ball".into(),
            ItemKind::FixturePart => "fixture".into(),
            ItemKind::Body => "body".into(),
            ItemKind::Floor => "floor".into(),
            ItemKind::Clutter(k) => format!("clutter {k}"),
        }
    }

    /// Whether something hides the fixture ball (centre `ball`, body frame, radius `r`) from a camera
    /// at `eye` (body frame): rays to the centre and to 8 points of the ball's visible cap.
    pub fn ball_occluded(&self, eye: &Vector3<f64>, ball: &Vector3<f64>, r: f64) -> Option<String> {
        let to_eye = (eye - ball).normalize();
        let basis = frame_z_along(*ball, to_eye);
        let mut targets = vec![ball + to_eye * r];
        for k in 0..8 {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            let tilt = 50f64.to_radians();
            let dir =
                basis.rot * Vector3::new(tilt.sin() * a.cos(), tilt.sin() * a.sin(), tilt.cos());
            targets.push(ball + dir * r);
        }
        let ball_handle = self.items[self.fixture_ball].handle;
        let filter = QueryFilter::default().exclude_collider(ball_handle);
        let qp = self.world.query_pipeline_with_filter(filter);
        for t in targets {
            let d = t - eye;
            let dist = d.norm();
            let ray = Ray::new(to_pvec(eye), to_pvec(&(d / dist)));
            if let Some((h, toi)) = qp.cast_ray(&ray, dist - 1e-4, true) {
                if toi < dist - 1e-4 {
                    let i = self.world.colliders.get(h).map(|c| c.user_data as usize);
                    return Some(format!(
                        "the ball is hidden behind the {}",
                        i.map(|i| self.name(i)).unwrap_or_else(|| "scene".into())
                    ));
                }
            }
        }
        None
    }

    /// The colliders the camera can see, with their kinds: everything but the head's own links
    /// (the head's housing hides them from its cameras; they still take part in collision checks).
    pub(crate) fn colliders(&self) -> impl Iterator<Item = (&Collider, ItemKind)> + '_ {
        self.items
            .iter()
            .filter(|it| !matches!(it.kind, ItemKind::Link(ChainId::Head, _)))
            .filter_map(|it| self.world.colliders.get(it.handle).map(|c| (c, it.kind)))
    }
}
