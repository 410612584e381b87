//! The rig as URDF, for ROS tools (robot_state_publisher, MoveIt, RViz), for a robot file written
//! by hand (one imported from a URDF gets that URDF rewritten: [`super::urdf_rewrite`]).
//!
//! Each modified-DH link `A_j = Trans(x, a) Rot(x, alpha) Trans(z, d) Rot(z, theta + q)` becomes a
//! joint whose `<origin>` is `Trans(x, a) Rot(x, alpha) Trans(z, d) Rot(z, theta)` and whose axis is
//! `z` (for a prismatic joint the reading adds to `d`, which commutes with `Rot(z, theta)`, so the
//! same origin serves). The joint offsets `theta` are **folded into the origins**, not written as
//! `<calibration rising=...>`: robot_state_publisher, MoveIt and KDL ignore `<calibration>`, so an
//! offset written there would silently be lost (robot_calibration users meet exactly this).
//! Mounts, the camera's optical frame and the fixture point are fixed joints. Joints keep the robot
//! file's names (prefixed by the chain, `arm_NAME`, only where two chains share one). Links are `body`,
//! `arm_base`, `arm_link1..n`, `head_base`, `head_link1..m`, `camera_optical` (OpenCV axes) and
//! `fixture` (the ball's centre); with several arms, each arm's are `NAME_base`, `NAME_link1..n`
//! and `NAME_fixture` (joints `NAME_mount`, `NAME_fixture_joint`), every chain in
//! one tree under `body`. The stereo head's own slots (baseline error, disparity offset) have no
//! place in URDF: they belong in the right camera's calibration (its `P`).

use crate::robot::{ChainId, DhField, Frame, JointKind, MountId, Params, Robot};
use std::fmt::Write as _;

fn origin(f: &Frame) -> String {
    let [r, p, y] = f.rpy();
    format!(
        "<origin xyz=\"{:.17e} {:.17e} {:.17e}\" rpy=\"{r:.17e} {p:.17e} {y:.17e}\"/>",
        f.pos.x, f.pos.y, f.pos.z
    )
}

fn fixed(s: &mut String, name: &str, parent: &str, child: &str, f: &Frame) {
    let _ = writeln!(
        s,
        "  <joint name=\"{name}\" type=\"fixed\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    {}\n  </joint>",
        origin(f)
    );
}

/// The URDF of `robot` with parameters `params`, named `name`.
pub fn to_urdf(robot: &Robot, params: &Params, name: &str) -> String {
    let rig = &robot.rig;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<?xml version=\"1.0\"?>\n<!-- Written by handeye from robot `{}`. Modified DH with the joint offsets folded into the joint origins (ROS tools ignore <calibration>). Metres and radians. -->\n<robot name=\"{name}\">",
        rig.name()
    );
    let mut links = vec!["body".to_string()];
    let mount = |m: MountId| {
        let (xyz, rpy) = params.mount(rig, m);
        Frame::from_xyz_rpy(xyz, rpy)
    };
    let one_arm = rig.n_arms() == 1;
    // The robot file's own joint names, so that `/joint_states` drive the URDF; prefixed by the
    // chain only where two chains share a name.
    let all: Vec<&str> = rig
        .dh_chains()
        .into_iter()
        .flat_map(|c| rig.joints(c).iter().map(|j| j.name.as_str()))
        .collect();
    // The fixed joints this file adds are named too: a joint of the same name keeps the prefix.
    let reserved = |n: &str| {
        n == "fixture_joint"
            || n == "camera_joint"
            || n.ends_with("_mount")
            || n.ends_with("_fixture_joint")
    };
    let unique = all
        .iter()
        .all(|n| all.iter().filter(|m| *m == n).count() == 1 && !reserved(n));
    let chains: Vec<(ChainId, String, MountId, String)> = rig
        .dh_chains()
        .into_iter()
        .map(|c| {
            let prefix = rig.chain_name(c).to_string();
            let mid = match c {
                ChainId::Arm(k) => MountId::Arm(k),
                ChainId::Head => MountId::HeadMount,
                ChainId::Torso => MountId::Torso,
            };
            (c, format!("{prefix}_base"), mid, prefix)
        })
        .collect();
    // A chain on the torso is mounted on the torso's last link.
    let torso_tip = format!("torso_link{}", rig.joints(ChainId::Torso).len());
    for (chain, base, mid, prefix) in &chains {
        let (chain, base, mid) = (*chain, base.as_str(), *mid);
        links.push(base.into());
        fixed(
            &mut s,
            &format!("{prefix}_mount"),
            if rig.on_torso(chain) {
                &torso_tip
            } else {
                "body"
            },
            base,
            &mount(mid),
        );
        let mut parent = base.to_string();
        for (l, j) in rig.joints(chain).iter().enumerate() {
            let dh = |f| params.dh(rig, chain, l, f);
            let mut f = Frame::identity();
            f.apply(
                crate::robot::Elementary::Trans(crate::robot::Axis::X),
                dh(DhField::A),
            );
            f.apply(
                crate::robot::Elementary::Rot(crate::robot::Axis::X),
                dh(DhField::Alpha),
            );
            f.apply(
                crate::robot::Elementary::Trans(crate::robot::Axis::Z),
                dh(DhField::D),
            );
            f.apply(
                crate::robot::Elementary::Rot(crate::robot::Axis::Z),
                dh(DhField::Theta),
            );
            let child = format!("{prefix}_link{}", l + 1);
            let kind = match j.kind {
                JointKind::Revolute => "revolute",
                JointKind::Prismatic => "prismatic",
            };
            let _ = writeln!(
                s,
                "  <joint name=\"{}\" type=\"{kind}\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    {}\n    <axis xyz=\"0 0 1\"/>\n    <limit lower=\"{:.17e}\" upper=\"{:.17e}\" effort=\"0\" velocity=\"0\"/>\n  </joint>",
                super::xml_escape(&if unique {
                    j.name.clone()
                } else {
                    format!("{prefix}_{}", j.name)
                }),
                origin(&f),
                j.lower,
                j.upper
            );
            links.push(child.clone());
            parent = child;
        }
        match chain {
            ChainId::Arm(k) => {
                let f = params.fixture_frame_of(rig, k);
                let (joint, link) = if one_arm {
                    ("fixture_joint".to_string(), "fixture".to_string())
                } else {
                    (
                        format!("{prefix}_fixture_joint"),
                        format!("{prefix}_fixture"),
                    )
                };
                fixed(&mut s, &joint, &parent, &link, &f);
                links.push(link);
            }
            ChainId::Head => {
                fixed(
                    &mut s,
                    "camera_joint",
                    &parent,
                    "camera_optical",
                    &mount(MountId::Camera),
                );
                links.push("camera_optical".into());
            }
            ChainId::Torso => {}
        }
    }
    for l in &links {
        let _ = writeln!(s, "  <link name=\"{l}\"/>");
    }
    s.push_str("</robot>\n");
    s
}
