//! The scene, in rapier3d (parry underneath): the arm's links as cylinders (or capsules) attached
//! to their DH frames, the chest, the end effector of the robot file (a hand gripping the fixture's
//! handle, or a turret; the handle, the hand guard, the ball), a floor, and clutter. Built once per world and
//! updated per pose; collision and occlusion checks use rapier's queries. This module and
//! [`super::render`] are the only places that touch parry and rapier types.

use crate::robot::{ChainId, EndEffector, Frame, Hand, Params, Robot};
use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Vector as PVec};
use parry3d_f64::query::Ray;
use rapier3d_f64::geometry::{
    ActiveCollisionTypes, Collider, ColliderBuilder, ColliderHandle, SharedShape,
};
use rapier3d_f64::pipeline::PhysicsWorld;
use serde::{Deserialize, Serialize};

/// Geometry of the scene around the robot (body frame, metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Height of the floor (a plane z = floor_z_m), or none.
    pub floor_z_m: Option<f64>,
    /// Radius of the links of the arm and the neck.
    pub link_radius_m: f64,
    /// Their shape: `cylinder` (flat ends, as a robot's link tubes) or `capsule` (rounded ends).
    pub link_shape: LinkShape,
    /// The chest / body as a box, or none.
    pub body: Option<BoxSpec>,
    /// Boxes and balls in the workspace (e.g. a distractor ball of another radius).
    pub clutter: Vec<ClutterItem>,
    /// How textured each kind of surface is for the stereo matcher.
    pub texture: TextureConfig,
}

/// A surface's texture as a block-matching stereo head sees it.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Texture {
    /// Enough texture everywhere: every pixel matched, with the matcher's base noise.
    #[default]
    Good,
    /// Smooth, uniform surfaces (white fabric, paint): the matcher finds matches in scattered
    /// patches only, with more noise (see `world.stereo.weak_texture_*`).
    Weak,
}

/// The texture of each kind of surface in the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TextureConfig {
    /// The links of the arm and the neck.
    pub links: Texture,
    /// The hand (or turret).
    pub hand: Texture,
    /// The fixture's handle and hand guard.
    pub fixture_parts: Texture,
    /// The calibration ball.
    pub ball: Texture,
    /// The chest.
    pub body: Texture,
    /// The floor.
    pub floor: Texture,
    /// The clutter (and a distractor ball).
    pub clutter: Texture,
}

/// The shape of a link.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LinkShape {
    /// A cylinder from one DH frame's origin to the next: flat ends.
    #[default]
    Cylinder,
    /// A capsule: rounded ends, spheres of the link's radius (which a ball finder can mistake for
    /// a ball of about that radius).
    Capsule,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            floor_z_m: None,
            link_radius_m: 0.04,
            link_shape: LinkShape::default(),
            body: None,
            clutter: Vec::new(),
            texture: TextureConfig::default(),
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
    /// Arm k's hand.
    Hand(usize),
    /// The calibration ball arm k holds.
    FixtureBall(usize),
    /// The handle or guard of arm k's fixture.
    FixturePart(usize),
    /// The chest.
    Body,
    /// The floor.
    Floor,
    /// A clutter item (index in the scene config).
    Clutter(usize),
}

impl ItemKind {
    /// The arm a hand, a fixture or an arm link belongs to.
    fn arm(self) -> Option<usize> {
        match self {
            ItemKind::Link(ChainId::Arm(k), _)
            | ItemKind::Hand(k)
            | ItemKind::FixtureBall(k)
            | ItemKind::FixturePart(k) => Some(k),
            _ => None,
        }
    }

    /// A hand or the fixture it holds.
    fn in_hand(self) -> bool {
        matches!(
            self,
            ItemKind::Hand(_) | ItemKind::FixtureBall(_) | ItemKind::FixturePart(_)
        )
    }
}

struct Item {
    handle: ColliderHandle,
    kind: ItemKind,
    attach: Attach,
    /// Pose of the collider in its attachment frame.
    local: Frame,
    /// For links: the segment end in the attachment frame (None for others).
    segment: Option<Vector3<f64>>,
    /// An ellipsoid's semi-axes, when the collider is its convex hull: the renderer draws the
    /// ellipsoid itself.
    ellipsoid: Option<Vector3<f64>>,
}

/// The scene at the pose of the last [`Scene::update`].
pub struct Scene {
    world: PhysicsWorld,
    items: Vec<Item>,
    /// Pairs (item indices) allowed to touch: structurally adjacent parts.
    allowed: Vec<(usize, usize)>,
    /// Each arm's ball (item index).
    fixture_balls: Vec<usize>,
    /// Each arm's name in reports (empty for a one-arm robot: "hand", "arm link 3").
    arm_names: Vec<String>,
    texture: TextureConfig,
}

/// A link's shape along `seg` (from its attachment frame's origin) and its pose in that frame.
fn link_shape(kind: LinkShape, seg: &Vector3<f64>, r: f64) -> (SharedShape, Frame) {
    match kind {
        LinkShape::Capsule => (
            SharedShape::capsule(PVec::ZERO, to_pvec(seg), r),
            Frame::identity(),
        ),
        LinkShape::Cylinder => {
            // A cylinder's axis is its local y: turn it onto the segment, centred on it.
            let mut f = frame_z_along(seg * 0.5, *seg);
            f.rot *= nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
            (SharedShape::cylinder(seg.norm() / 2.0, r), f)
        }
    }
}

/// The phalanges of fingers curled around a handle: the handle's axis runs from `grip` along
/// `toward_ball`; finger `j` lies at `(j - (n - 1) / 2) spacing` along it from the grip, on a ring
/// of radius `ring` about it, three segments from beside the palm (`palm_center`'s side) around
/// 270 degrees of the handle.
fn finger_segments(
    grip: &Vector3<f64>,
    toward_ball: &Vector3<f64>,
    palm_center: &Vector3<f64>,
    ring: f64,
    n: usize,
    spacing: f64,
) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let axis = toward_ball.normalize();
    let to_palm = palm_center - grip;
    let mut e1 = to_palm - axis * to_palm.dot(&axis);
    if e1.norm() < 1e-9 {
        e1 = crate::robot::perpendicular_pair(&axis).0;
    }
    let e1 = e1.normalize();
    let e2 = axis.cross(&e1);
    let mut out = Vec::new();
    for j in 0..n {
        let s = (j as f64 - (n as f64 - 1.0) / 2.0) * spacing;
        let at = |deg: f64| {
            let a = deg.to_radians();
            grip + axis * s + (e1 * a.cos() + e2 * a.sin()) * ring
        };
        let knots = [20.0, 110.0, 200.0, 290.0].map(at);
        for w in knots.windows(2) {
            out.push((w[0], w[1]));
        }
    }
    out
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

/// The scene's colliders as they are added, each an item; the ellipsoids' semi-axes by item.
struct Parts {
    world: PhysicsWorld,
    items: Vec<Item>,
    ellipsoids: Vec<(usize, Vector3<f64>)>,
}

impl Parts {
    /// Adds a collider of `shape` as an item; returns its index.
    fn add(
        &mut self,
        shape: SharedShape,
        kind: ItemKind,
        attach: Attach,
        local: Frame,
        segment: Option<Vector3<f64>>,
    ) -> usize {
        let index = self.items.len();
        let handle = self.world.insert_collider(builder(shape, index), None);
        self.items.push(Item {
            handle,
            kind,
            attach,
            local,
            segment,
            ellipsoid: None,
        });
        index
    }
}

/// Every chain's links, arms first in order, then the head.
fn link_parts(
    parts: &mut Parts,
    rig: &crate::robot::Rig,
    prep: &crate::robot::Prepared,
    cfg: &SceneConfig,
) -> Result<(), String> {
    // Links: from each frame's origin to the next one's (at zero readings; the segment of a
    // revolute link does not depend on its joint). Arms first, in order, then the head.
    for chain in rig.chains() {
        let n = rig.readings(chain).len();
        let zero = vec![0.0; n];
        let frames = prep.link_frames(chain, &zero).map_err(|e| e.to_string())?;
        for k in 1..frames.len() {
            let seg = frames[k - 1].inverse().compose(&frames[k]).pos;
            if seg.norm() < 1e-3 {
                continue;
            }
            let (shape, local) = link_shape(cfg.link_shape, &seg, cfg.link_radius_m);
            parts.add(
                shape,
                ItemKind::Link(chain, k),
                Attach::Link(chain, k - 1),
                local,
                Some(seg),
            );
        }
    }
    Ok(())
}

/// Arm `arm`'s hand (in its hand frame `hand`): a ball, a glove, a turret, or a gripping hand
/// whose fingers close on the handle below the ball at `pe`.
fn hand_parts(
    parts: &mut Parts,
    ee: &EndEffector,
    arm: usize,
    hand: Attach,
    pe: &Vector3<f64>,
) -> Result<(), String> {
    match &ee.hand {
        Hand::Ball { radius } => {
            parts.add(
                SharedShape::ball(*radius),
                ItemKind::Hand(arm),
                hand,
                Frame::identity(),
                None,
            );
        }
        Hand::Glove { center, semi_axes } => {
            // The ellipsoid as the convex hull of 32 x 16 points on it (within 0.5 % of
            // its semi-axes between them).
            let mut pts = Vec::new();
            for i in 0..=16 {
                let th = std::f64::consts::PI * i as f64 / 16.0;
                for j in 0..32 {
                    let ph = std::f64::consts::TAU * j as f64 / 32.0;
                    pts.push(PVec::new(
                        semi_axes.x * th.sin() * ph.cos(),
                        semi_axes.y * th.sin() * ph.sin(),
                        semi_axes.z * th.cos(),
                    ));
                }
            }
            let hull = SharedShape::convex_hull(&pts)
                .ok_or_else(|| "the glove's convex hull is degenerate".to_string())?;
            let i = parts.add(hull, ItemKind::Hand(arm), hand, frame_at(*center), None);
            parts.ellipsoids.push((i, *semi_axes));
        }
        Hand::Turret {
            center,
            radius,
            half_height,
        } => {
            // A cylinder's axis is its local y: turn it onto the hand frame's z.
            let mut f = frame_at(*center);
            f.rot = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
            parts.add(
                SharedShape::cylinder(*half_height, *radius),
                ItemKind::Hand(arm),
                hand,
                f,
                None,
            );
        }
        Hand::Gripping {
            grip,
            palm_center,
            palm_half_extents: h,
            finger_radius,
            fingers,
            finger_spacing,
        } => {
            parts.add(
                SharedShape::cuboid(h.x, h.y, h.z),
                ItemKind::Hand(arm),
                hand,
                frame_at(*palm_center),
                None,
            );
            for (a, b) in finger_segments(
                grip,
                &(pe - grip),
                palm_center,
                ee.handle_radius + finger_radius,
                *fingers,
                *finger_spacing,
            ) {
                parts.add(
                    SharedShape::capsule(to_pvec(&a), to_pvec(&b), *finger_radius),
                    ItemKind::Hand(arm),
                    hand,
                    Frame::identity(),
                    None,
                );
            }
        }
    }
    Ok(())
}

/// Arm `arm`'s fixture: the ball of `radius` at `pe`, and where it stands off the grip the handle
/// and the guard around it. Returns the ball's item.
fn fixture_parts(
    parts: &mut Parts,
    ee: &EndEffector,
    arm: usize,
    hand: Attach,
    pe: &Vector3<f64>,
    radius: f64,
) -> usize {
    let ball = parts.add(
        SharedShape::ball(radius),
        ItemKind::FixtureBall(arm),
        hand,
        frame_at(*pe),
        None,
    );
    let grip = ee.grip();
    let len = (pe - grip).norm();
    if len > radius + 1e-3 {
        let axis = (pe - grip) / len;
        let a = grip - axis * ee.handle_behind_grip();
        let b = pe - axis * (radius * 0.5);
        parts.add(
            SharedShape::capsule(to_pvec(&a), to_pvec(&b), ee.handle_radius),
            ItemKind::FixturePart(arm),
            hand,
            Frame::identity(),
            None,
        );
        // A cylinder's axis is its local y: turn it onto the handle.
        let mut guard = frame_z_along(grip + axis * ee.guard_from_grip, axis);
        guard.rot *= nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        parts.add(
            SharedShape::cylinder(ee.guard_thickness / 2.0, ee.guard_radius),
            ItemKind::FixturePart(arm),
            hand,
            guard,
            None,
        );
    }
    ball
}

/// What stands around the robot: its body, the floor, the clutter.
fn surroundings(parts: &mut Parts, cfg: &SceneConfig) {
    if let Some(b) = &cfg.body {
        let h = b.half_extents_m;
        parts.add(
            SharedShape::cuboid(h[0], h[1], h[2]),
            ItemKind::Body,
            Attach::Body,
            frame_at(Vector3::from(b.center_m)),
            None,
        );
    }
    if let Some(z) = cfg.floor_z_m {
        parts.add(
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
        parts.add(
            shape,
            ItemKind::Clutter(i),
            Attach::Body,
            frame_at(Vector3::from(center)),
            None,
        );
    }
}

impl Scene {
    /// Builds the scene for a robot with its true parameters `truth` (link lengths come from them):
    /// every chain's links, each arm's hand, fixture and ball.
    pub fn new(robot: &Robot, truth: &Params, cfg: &SceneConfig) -> Result<Scene, String> {
        cfg.validate()?;
        let rig = &robot.rig;
        let prep = rig.prepare(truth).map_err(|e| e.to_string())?;
        let mut parts = Parts {
            world: PhysicsWorld::new(),
            items: Vec::new(),
            ellipsoids: Vec::new(),
        };
        let chains = rig.chains();
        link_parts(&mut parts, rig, &prep, cfg)?;
        let mut fixture_balls = Vec::new();
        for arm in 0..rig.n_arms() {
            let n_arm = rig.readings(ChainId::Arm(arm)).len();
            let hand = Attach::Link(ChainId::Arm(arm), n_arm);
            // The end effector (hand frame): the hand or turret, the handle from the grip to the
            // ball, the guard around it, the ball.
            let ee = robot.end_effector(arm);
            let pe = truth.fixture_of(rig, arm);
            let radius = robot.fixture_radii[arm];
            hand_parts(&mut parts, ee, arm, hand, &pe)?;
            fixture_balls.push(fixture_parts(&mut parts, ee, arm, hand, &pe, radius));
        }
        surroundings(&mut parts, cfg);
        let Parts {
            world,
            mut items,
            ellipsoids,
        } = parts;
        for (i, e) in ellipsoids {
            items[i].ellipsoid = Some(e);
        }
        let arm_names = if rig.n_arms() == 1 {
            vec![String::new()]
        } else {
            (0..rig.n_arms())
                .map(|k| rig.chain_name(ChainId::Arm(k)).to_string())
                .collect()
        };
        let mut scene = Scene {
            world,
            items,
            allowed: Vec::new(),
            fixture_balls,
            arm_names,
            texture: cfg.texture,
        };
        // Structural contacts: parts that touch at zero readings (a joint's neighbours overlap
        // within the capsules' radius, the shoulder segment runs inside the chest, the hand holds the
        // fixture) never count as collisions.
        // (`update` puts every arm but arm 0 at zero readings too.)
        let za = vec![0.0; rig.readings(ChainId::Arm(0)).len()];
        let zh = vec![0.0; rig.readings(ChainId::Head).len()];
        scene.update(robot, truth, &za, &zh, &Vector3::zeros())?;
        let mut allowed = scene.touching_pairs(&[]);
        allowed.extend(scene.structural_pairs(rig, &chains));
        allowed.sort_unstable();
        allowed.dedup();
        scene.allowed = allowed;
        Ok(scene)
    }

    /// The pairs that never count as colliding, whether or not they touch: neighbouring links
    /// of a chain, the fixture in its hand, the hand at its wrist's last links, the neck's links.
    fn structural_pairs(&self, rig: &crate::robot::Rig, chains: &[ChainId]) -> Vec<(usize, usize)> {
        let mut allowed = Vec::new();
        // Each chain's links that have a shape, in order; an arm's last two hold its wrist.
        let chain_links: Vec<Vec<usize>> = chains
            .iter()
            .map(|&c| {
                let mut v: Vec<usize> = self
                    .items
                    .iter()
                    .filter_map(|it| match it.kind {
                        ItemKind::Link(ch, l) if ch == c => Some(l),
                        _ => None,
                    })
                    .collect();
                v.sort_unstable();
                v
            })
            .collect();
        let shaped = |c: ChainId| &chain_links[chains.iter().position(|&x| x == c).unwrap_or(0)];
        let wrist = |arm: usize, l: usize| {
            shaped(ChainId::Arm(arm))
                .iter()
                .rev()
                .take(2)
                .any(|&w| w == l)
        };
        let link_index = |k: ItemKind| match k {
            ItemKind::Link(c, l) => Some((c, l)),
            _ => None,
        };
        for (i, a) in self.items.iter().enumerate() {
            for (j, b) in self.items.iter().enumerate().skip(i + 1) {
                // Neighbours in a chain: consecutive links that have a shape (a zero-length link
                // between two others makes them neighbours).
                let adjacent = match (link_index(a.kind), link_index(b.kind)) {
                    (Some((ca, la)), Some((cb, lb))) => {
                        ca == cb && {
                            let shaped = shaped(ca);
                            let (x, y) = (
                                shaped.iter().position(|&l| l == la),
                                shaped.iter().position(|&l| l == lb),
                            );
                            matches!((x, y), (Some(x), Some(y)) if x.abs_diff(y) <= 1)
                        }
                    }
                    _ => false,
                };
                let same_arm = a.kind.arm().is_some() && a.kind.arm() == b.kind.arm();
                let last_link = |k: ItemKind| match k {
                    ItemKind::Link(ChainId::Arm(arm), l) => {
                        l == rig.readings(ChainId::Arm(arm)).len()
                    }
                    _ => false,
                };
                let fixture_in_hand = same_arm
                    && ((a.kind.in_hand() && b.kind.in_hand())
                        || (last_link(a.kind) && b.kind.in_hand()));
                // The wrist's housing lets the hand pass the last links before it (the forearm's
                // end): the simple shapes here would touch where the real parts do not.
                let hand_at_wrist = same_arm
                    && matches!(b.kind, ItemKind::Hand(_))
                    && matches!(a.kind, ItemKind::Link(ChainId::Arm(arm), l) if wrist(arm, l));
                // The neck's links are one head housing: they never collide with each other.
                let neck = matches!(
                    (a.kind, b.kind),
                    (
                        ItemKind::Link(ChainId::Head, _),
                        ItemKind::Link(ChainId::Head, _)
                    )
                );
                if adjacent || fixture_in_hand || hand_at_wrist || neck {
                    allowed.push((i, j));
                }
            }
        }
        allowed
    }

    /// Moves every part to the pose of the true robot at physical joint angles `q_arm`, `q_head`
    /// (the fixture shifted by `grasp_offset` in the hand frame), and refreshes collision
    /// detection. A robot with several arms: arm 0 there, the others at zero readings of their
    /// own joints (a torso they ride on where arm 0's or the head's readings put it; see
    /// [`Scene::update_arms`]).
    pub fn update(
        &mut self,
        robot: &Robot,
        truth: &Params,
        q_arm: &[f64],
        q_head: &[f64],
        grasp_offset: &Vector3<f64>,
    ) -> Result<(), String> {
        let rig = &robot.rig;
        // The others at zero readings of their own joints, on the torso where it is (one torso,
        // one reading: arm 0's, or the head's).
        let torso: &[f64] = match (rig.n_torso(ChainId::Arm(0)), rig.n_torso(ChainId::Head)) {
            (0, 0) => &[],
            (0, n) => &q_head[..n.min(q_head.len())],
            (n, _) => &q_arm[..n.min(q_arm.len())],
        };
        let zeros: Vec<Vec<f64>> = (1..rig.n_arms())
            .map(|k| {
                let c = ChainId::Arm(k);
                let lead = &torso[..rig.n_torso(c).min(torso.len())];
                let mut q = lead.to_vec();
                q.resize(rig.readings(c).len(), 0.0);
                q
            })
            .collect();
        let mut qs: Vec<&[f64]> = vec![q_arm];
        qs.extend(zeros.iter().map(|v| v.as_slice()));
        let mut grasps = vec![Vector3::zeros(); rig.n_arms()];
        grasps[0] = *grasp_offset;
        self.update_arms(robot, truth, &qs, q_head, &grasps)
    }

    /// Moves every part to the pose of the true robot at each arm's physical joint angles
    /// `q_arms[k]` and the head's `q_head` (arm k's fixture shifted by `grasp_offsets[k]` in its
    /// hand frame), and refreshes collision detection.
    pub fn update_arms(
        &mut self,
        robot: &Robot,
        truth: &Params,
        q_arms: &[&[f64]],
        q_head: &[f64],
        grasp_offsets: &[Vector3<f64>],
    ) -> Result<(), String> {
        let rig = &robot.rig;
        if q_arms.len() != rig.n_arms() || grasp_offsets.len() != rig.n_arms() {
            return Err(format!(
                "the scene needs readings and a grasp for each of the robot's {} arms, got {} and {}",
                rig.n_arms(),
                q_arms.len(),
                grasp_offsets.len()
            ));
        }
        let prep = rig.prepare(truth).map_err(|e| e.to_string())?;
        let mut arms = Vec::with_capacity(q_arms.len());
        for (k, q) in q_arms.iter().enumerate() {
            arms.push(
                prep.link_frames(ChainId::Arm(k), q)
                    .map_err(|e| e.to_string())?,
            );
        }
        let head = prep
            .link_frames(ChainId::Head, q_head)
            .map_err(|e| e.to_string())?;
        for it in &self.items {
            let frames = match it.attach {
                Attach::Body => None,
                Attach::Link(ChainId::Arm(a), _) => Some(&arms[a]),
                Attach::Link(ChainId::Head, _) => Some(&head),
                Attach::Link(ChainId::Torso, _) => None,
            };
            let base = match (it.attach, frames) {
                (Attach::Link(_, k), Some(f)) => f[k],
                _ => Frame::identity(),
            };
            let mut local = it.local;
            if let ItemKind::FixtureBall(a) | ItemKind::FixturePart(a) = it.kind {
                local.pos += grasp_offsets[a];
            }
            // A prismatic joint changes its link's length: follow it.
            if let (Some(seg0), Attach::Link(_, k), Some(frames)) = (it.segment, it.attach, frames)
            {
                let seg = frames[k].inverse().compose(&frames[k + 1]).pos;
                if (seg - seg0).norm() > 1e-9 {
                    if let Some(co) = self.world.colliders.get_mut(it.handle) {
                        let sh = co.shape();
                        let (kind, r) = match (sh.as_capsule(), sh.as_cylinder()) {
                            (Some(c), _) => (LinkShape::Capsule, c.radius),
                            (_, Some(c)) => (LinkShape::Cylinder, c.radius),
                            _ => (LinkShape::Capsule, 0.04),
                        };
                        let (shape, l) = link_shape(kind, &seg, r);
                        co.set_shape(shape);
                        local = l;
                    }
                }
            }
            if let Some(co) = self.world.colliders.get_mut(it.handle) {
                co.set_position(to_pose(&base.compose(&local)));
            }
        }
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

    /// Item index pairs (not in `skip`, which is sorted) whose shapes intersect now: an AABB test,
    /// then parry's boolean intersection test (GJK) on the pairs whose boxes overlap. Cheaper than
    /// a physics narrow phase, which would also compute contact manifolds (EPA) for the joints'
    /// neighbours that always overlap.
    fn touching_pairs(&self, skip: &[(usize, usize)]) -> Vec<(usize, usize)> {
        let cos: Vec<Option<&Collider>> = self
            .items
            .iter()
            .map(|it| self.world.colliders.get(it.handle))
            .collect();
        let boxes: Vec<Option<parry3d_f64::bounding_volume::Aabb>> =
            cos.iter().map(|c| c.map(|c| c.compute_aabb())).collect();
        let mut out = Vec::new();
        for i in 0..cos.len() {
            for j in (i + 1)..cos.len() {
                if skip.binary_search(&(i, j)).is_ok() {
                    continue;
                }
                let (Some(a), Some(b), Some(ba), Some(bb)) = (cos[i], cos[j], &boxes[i], &boxes[j])
                else {
                    continue;
                };
                if !parry3d_f64::bounding_volume::BoundingVolume::intersects(ba, bb) {
                    continue;
                }
                if parry3d_f64::query::intersection_test(
                    a.position(),
                    a.shape(),
                    b.position(),
                    b.shape(),
                )
                .is_ok_and(|x| x.intersecting)
                {
                    out.push((i, j));
                }
            }
        }
        out
    }

    /// Collisions at the current pose (pairs of parts that touch and are not structurally adjacent),
    /// as readable names.
    pub fn collisions(&self) -> Vec<(String, String)> {
        self.touching_pairs(&self.allowed)
            .into_iter()
            .map(|(i, j)| (self.name(i), self.name(j)))
            .collect()
    }

    fn name(&self, i: usize) -> String {
        let arm = |k: usize, what: &str| {
            let n = self.arm_names.get(k).map(String::as_str).unwrap_or("");
            if n.is_empty() {
                what.to_string()
            } else {
                format!("{n} {what}")
            }
        };
        match self.items[i].kind {
            ItemKind::Link(ChainId::Head, k) => format!("head link {k}"),
            ItemKind::Link(ChainId::Torso, k) => format!("torso link {k}"),
            ItemKind::Link(ChainId::Arm(a), k) => {
                let n = self.arm_names.get(a).map(String::as_str).unwrap_or("");
                format!("{} link {k}", if n.is_empty() { "arm" } else { n })
            }
            ItemKind::Hand(a) => arm(a, "hand"),
            ItemKind::FixtureBall(a) => arm(a, "ball"),
            ItemKind::FixturePart(a) => arm(a, "fixture"),
            ItemKind::Body => "body".into(),
            ItemKind::Floor => "floor".into(),
            ItemKind::Clutter(k) => format!("clutter {k}"),
        }
    }

    /// Whether something hides arm 0's fixture ball (centre `ball`, body frame, radius `r`) from a
    /// camera at `eye` (body frame): rays to the centre and to 8 points of the ball's visible cap.
    pub fn ball_occluded(&self, eye: &Vector3<f64>, ball: &Vector3<f64>, r: f64) -> Option<String> {
        self.ball_occluded_of(0, eye, ball, r)
    }

    /// [`Scene::ball_occluded`] for arm `arm`'s ball (another arm's ball may hide it).
    pub fn ball_occluded_of(
        &self,
        arm: usize,
        eye: &Vector3<f64>,
        ball: &Vector3<f64>,
        r: f64,
    ) -> Option<String> {
        let own = self.fixture_balls.get(arm).copied();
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
        // Each collider cast directly (a scene of a few dozen parts needs no broad phase, and its
        // positions then need no refresh).
        for t in targets {
            let d = t - eye;
            let dist = d.norm();
            let ray = Ray::new(to_pvec(eye), to_pvec(&(d / dist)));
            for (i, it) in self.items.iter().enumerate() {
                if Some(i) == own {
                    continue;
                }
                let Some(co) = self.world.colliders.get(it.handle) else {
                    continue;
                };
                if let Some(toi) = co.shape().cast_ray(co.position(), &ray, dist - 1e-4, true) {
                    if toi < dist - 1e-4 {
                        return Some(format!("the ball is hidden behind the {}", self.name(i)));
                    }
                }
            }
        }
        None
    }

    /// Whether a kind of part is weakly textured for the stereo matcher.
    pub(crate) fn weak_texture(&self, kind: ItemKind) -> bool {
        let t = &self.texture;
        let x = match kind {
            ItemKind::Link(..) => t.links,
            ItemKind::Hand(_) => t.hand,
            ItemKind::FixtureBall(_) => t.ball,
            ItemKind::FixturePart(_) => t.fixture_parts,
            ItemKind::Body => t.body,
            ItemKind::Floor => t.floor,
            ItemKind::Clutter(_) => t.clutter,
        };
        x == Texture::Weak
    }

    /// The colliders the camera can see, with their kinds: everything but the head's own links
    /// (the head's housing hides them from its cameras; they still take part in collision checks).
    pub(crate) fn colliders(
        &self,
    ) -> impl Iterator<Item = (&Collider, ItemKind, Option<Vector3<f64>>)> + '_ {
        self.items
            .iter()
            .filter(|it| !matches!(it.kind, ItemKind::Link(ChainId::Head, _)))
            .filter_map(|it| {
                self.world
                    .colliders
                    .get(it.handle)
                    .map(|c| (c, it.kind, it.ellipsoid))
            })
    }
}
