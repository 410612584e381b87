//! A calibration written back into the URDF a robot file was imported from (`export --urdf` on a
//! file with a `urdf` section): the same document with every link, mesh, name and joint it had,
//! and only the origins of the joints the calibration moved changed.
//!
//! The import put each moving joint's modified-DH frame `M_j` on the joint's line: the URDF's joint
//! frame `J_j` (its parent link's frame times its `<origin>`, at zero positions) and `M_j` differ
//! by a constant `C_j = J_j^-1 M_j` that turns the DH z axis into the joint's axis and moves along
//! it. Rotating the child about the axis by `q` is then `Rot(z, q)` of the DH frame. With the
//! calibrated frames `M'_j`, the joint frame becomes `J'_j = M'_j C_j^-1` and its `<origin>` the
//! parent's new frame to `J'_j`; fixed joints between are kept, so every link keeps its place
//! relative to the joint it hangs from. The joint offsets are folded into the origins (ROS tools
//! ignore `<calibration>`). The camera: the first fixed joint below the head's tip on the way to the
//! camera link takes the calibrated camera pose, so the whole camera (its optical, depth and RGB
//! frames) moves as one; anything else hanging from that joint's child link moves with it. The ball's calibrated centre is added as a link `handeye_fixture`
//! (`ARM_handeye_fixture` with several arms) on each tip; a fixed camera without a head chain as
//! `handeye_camera_optical` on the base link. The text is edited in place: an element not named
//! here keeps its bytes.

use crate::robot::urdf_import::{fixed_between, origin, path_down, UrdfSource};
use crate::robot::{Axis, ChainId, DhField, Elementary, Frame, MountId, Params, Robot};
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Below this (m, and rad for the rotation's entries) a joint's new origin is its old one, and its
/// bytes are kept.
const UNCHANGED: f64 = 1e-12;

/// The import's DH frame and the URDF's joint frame must share the joint's line to this (m, and
/// the cosine of the angle between the axes).
const SAME_LINE: f64 = 1e-9;

/// The URDF rewritten with a calibration.
#[derive(Clone, Debug)]
pub struct Rewritten {
    /// The new document.
    pub text: String,
    /// The joints whose `<origin>` changed, in document order.
    pub changed: Vec<String>,
    /// The links added (the ball's centre; a fixed camera's optical frame).
    pub added: Vec<String>,
}

/// The frames of a chain's DH links 1..n in the body frame at zero readings.
fn dh_frames(robot: &Robot, params: &Params, chain: ChainId) -> Vec<Frame> {
    let rig = &robot.rig;
    let mount = match chain {
        ChainId::Arm(k) => MountId::Arm(k),
        ChainId::Head => MountId::HeadMount,
        ChainId::Torso => MountId::Torso,
    };
    let (xyz, rpy) = params.mount(rig, mount);
    let mut f = Frame::from_xyz_rpy(xyz, rpy);
    let mut out = Vec::new();
    for l in 0..rig.joints(chain).len() {
        let dh = |field| params.dh(rig, chain, l, field);
        f.apply(Elementary::Trans(Axis::X), dh(DhField::A));
        f.apply(Elementary::Rot(Axis::X), dh(DhField::Alpha));
        f.apply(Elementary::Trans(Axis::Z), dh(DhField::D));
        f.apply(Elementary::Rot(Axis::Z), dh(DhField::Theta));
        out.push(f);
    }
    out
}

fn differs(a: &Frame, b: &Frame) -> bool {
    (a.pos - b.pos).amax() > UNCHANGED || (a.rot - b.rot).amax() > UNCHANGED
}

/// Walks the joints `path` from `start` (the path's first parent link in the body frame), giving
/// each moving joint the origin that puts its frame at the calibrated DH frame. Returns the path's
/// last link in the body frame, as the calibration puts it.
fn rewrite_chain(
    path: &[&urdf_rs::Joint],
    start: Frame,
    nominal: &[Frame],
    calibrated: &[Frame],
    new: &mut BTreeMap<String, Frame>,
) -> Result<Frame, String> {
    let (mut was, mut now) = (start, start);
    let mut j = 0;
    for joint in path {
        let o = origin(joint);
        was = was.compose(&o);
        if matches!(joint.joint_type, urdf_rs::JointType::Fixed) {
            now = now.compose(&o);
            continue;
        }
        let (Some(m), Some(m_cal)) = (nominal.get(j), calibrated.get(j)) else {
            return Err(format!(
                "joint `{}`: the robot file's chain has fewer joints than the URDF's path",
                joint.name
            ));
        };
        let c = was.inverse().compose(m);
        let axis = Vector3::from(*joint.axis.xyz).normalize();
        let on_line = c.pos - axis * c.pos.dot(&axis);
        if (c.rot.column(2) - axis).amax() > SAME_LINE || on_line.amax() > SAME_LINE {
            return Err(format!(
                "joint `{}`: the robot file's DH frame is not on the URDF joint's axis (off by {:.3e} m, axis off by {:.3e}): the file's parameter set no longer describes this URDF; import it again",
                joint.name,
                on_line.norm(),
                (c.rot.column(2) - axis).norm()
            ));
        }
        let frame = m_cal.compose(&c.inverse());
        let o_new = now.inverse().compose(&frame);
        if differs(&o_new, &o) {
            new.insert(joint.name.clone(), o_new);
        }
        now = frame;
        j += 1;
    }
    if j != nominal.len() {
        return Err(format!(
            "the URDF's path has {j} moving joint(s), the robot file's chain {}",
            nominal.len()
        ));
    }
    Ok(now)
}

fn origin_tag(f: &Frame) -> String {
    let [r, p, y] = f.rpy();
    format!(
        "<origin xyz=\"{} {} {}\" rpy=\"{r} {p} {y}\"/>",
        f.pos.x, f.pos.y, f.pos.z
    )
}

/// `urdf_text` (the URDF `src` names) with `params` of `robot` written into it.
pub fn rewrite_urdf(
    robot: &Robot,
    params: &Params,
    urdf_text: &str,
    src: &UrdfSource,
) -> Result<Rewritten, String> {
    let urdf = urdf_rs::read_from_string(urdf_text).map_err(|e| format!("not a URDF: {e}"))?;
    let rig = &robot.rig;
    if !rig.joints(ChainId::Torso).is_empty() {
        return Err(
            "rewriting the source URDF of a robot with a torso is not supported yet: write the \
             calibrated model as its own URDF (io::urdf::to_urdf, what export --urdf does for it)"
                .into(),
        );
    }
    let nominal = &robot.set(Some(&src.set)).map_err(|e| e.to_string())?.params;
    let zeros = |c: ChainId| vec![0.0; rig.joints(c).len()];
    let mut new: BTreeMap<String, Frame> = BTreeMap::new();
    // (joint, parent link, child link, origin) of each element added.
    let mut added: Vec<(String, String, String, Frame)> = Vec::new();
    let several = src.arms.len() > 1;
    for arm in &src.arms {
        let k = rig
            .arm_index(&arm.name)
            .ok_or_else(|| format!("urdf.arms: no arm `{}`", arm.name))?;
        let chain = ChainId::Arm(k);
        let path = path_down(&urdf, &src.base, &arm.tip)?;
        let tip = rewrite_chain(
            &path,
            Frame::identity(),
            &dh_frames(robot, nominal, chain),
            &dh_frames(robot, params, chain),
            &mut new,
        )
        .map_err(|e| format!("arm `{}`: {e}", arm.name))?;
        // The target's frame (a ball's centre; a board's or a tag's rotation too) in the tip link.
        let target = rig
            .hand_pose_of(params, k, &zeros(chain))
            .map_err(|e| e.to_string())?
            .compose(&params.fixture_frame_of(rig, k));
        let f = tip.inverse().compose(&target);
        let link = if several {
            format!("{}_handeye_fixture", arm.name)
        } else {
            "handeye_fixture".to_string()
        };
        added.push((format!("{link}_joint"), arm.tip.clone(), link, f));
    }
    let camera = rig
        .camera_pose(params, &zeros(ChainId::Head))
        .map_err(|e| e.to_string())?;
    match &src.head {
        Some(h) => {
            let start = fixed_between(&urdf, &src.base, &h.base)?;
            let path = path_down(&urdf, &h.base, &h.tip)?;
            let tip = rewrite_chain(
                &path,
                start,
                &dh_frames(robot, nominal, ChainId::Head),
                &dh_frames(robot, params, ChainId::Head),
                &mut new,
            )
            .map_err(|e| format!("head: {e}"))?;
            let to_camera = path_down(&urdf, &h.tip, &h.camera)?;
            if let Some(j) = to_camera
                .iter()
                .find(|j| !matches!(j.joint_type, urdf_rs::JointType::Fixed))
            {
                return Err(format!(
                    "joint `{}` between the head's tip `{}` and the camera `{}` moves: only fixed joints may lie there",
                    j.name, h.tip, h.camera
                ));
            }
            match to_camera.split_first() {
                None => {
                    if differs(&tip, &camera) {
                        return Err(format!(
                            "the camera link `{}` is the head's tip itself: no fixed joint can carry the calibrated camera pose (import with the camera's optical link below the tip)",
                            h.camera
                        ));
                    }
                }
                Some((first, rest)) => {
                    let mut below = Frame::identity();
                    for j in rest {
                        below = below.compose(&origin(j));
                    }
                    let o_new = tip.inverse().compose(&camera).compose(&below.inverse());
                    if differs(&o_new, &origin(first)) {
                        new.insert(first.name.clone(), o_new);
                    }
                }
            }
        }
        None => added.push((
            "handeye_camera_joint".into(),
            src.base.clone(),
            "handeye_camera_optical".into(),
            camera,
        )),
    }
    edit(urdf_text, &new, &added)
}

/// The text edits: each changed joint's `<origin>` replaced (or inserted), the added links and
/// joints before `</robot>`.
fn edit(
    text: &str,
    new: &BTreeMap<String, Frame>,
    added: &[(String, String, String, Frame)],
) -> Result<Rewritten, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not XML: {e}"))?;
    let root = doc.root_element();
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    let mut changed = Vec::new();
    let joints: Vec<roxmltree::Node> = root
        .children()
        .filter(|n| n.has_tag_name("joint"))
        .collect();
    for j in &joints {
        let Some(name) = j.attribute("name") else {
            continue;
        };
        let Some(f) = new.get(name) else {
            continue;
        };
        changed.push(name.to_string());
        let tag = origin_tag(f);
        match j.children().find(|n| n.has_tag_name("origin")) {
            Some(o) => edits.push((o.range(), tag)),
            None => {
                // Before the first child element, indented as it is.
                let first = j.children().find(|n| n.is_element()).ok_or_else(|| {
                    format!("joint `{name}` has no child elements (not a URDF joint)")
                })?;
                let indent = first
                    .prev_sibling()
                    .filter(|n| n.is_text())
                    .and_then(|n| n.text())
                    .and_then(|t| t.rsplit('\n').next())
                    .unwrap_or("");
                let at = first.range().start;
                edits.push((at..at, format!("{tag}\n{indent}")));
            }
        }
    }
    if changed.len() != new.len() {
        let missing: Vec<&String> = new.keys().filter(|k| !changed.contains(k)).collect();
        return Err(format!("no top-level joint named {missing:?} in the URDF"));
    }
    let names: Vec<&str> = root
        .children()
        .filter(|n| n.has_tag_name("link") || n.has_tag_name("joint"))
        .filter_map(|n| n.attribute("name"))
        .collect();
    let mut tail = String::new();
    if !added.is_empty() {
        tail.push_str("  <!-- Added by handeye export: the calibrated ball centre (and a fixed camera's optical frame). -->\n");
    }
    for (joint, parent, child, f) in added {
        for n in [joint, child] {
            if names.contains(&n.as_str()) {
                return Err(format!(
                    "the URDF already has an element named `{n}`, which the export would add"
                ));
            }
        }
        let (joint, parent, child) = (
            super::xml_escape(joint),
            super::xml_escape(parent),
            super::xml_escape(child),
        );
        let _ = writeln!(
            tail,
            "  <joint name=\"{joint}\" type=\"fixed\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    {}\n  </joint>\n  <link name=\"{child}\"/>",
            origin_tag(f)
        );
    }
    if !tail.is_empty() {
        let end = root.range().end;
        let close = text[..end]
            .rfind("</")
            .ok_or("the URDF's root element has no closing tag")?;
        edits.push((close..close, tail));
    }
    edits.sort_by_key(|(r, _)| std::cmp::Reverse(r.start));
    let mut out = text.to_string();
    for (r, s) in edits {
        out.replace_range(r, &s);
    }
    Ok(Rewritten {
        text: out,
        changed,
        added: added.iter().map(|a| a.2.clone()).collect(),
    })
}
