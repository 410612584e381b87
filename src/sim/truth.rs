//! The "true" robot a simulation measures: a named parameter set, or a nominal set plus a seeded
//! perturbation, plus per-day encoder offsets.

use crate::base::rng;
use crate::robot::{DhField, MountId, ParamKind, ParamRole, Params, Robot};
use rand_distr::{Distribution, Normal};

/// Which slots a perturbation touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerturbScope {
    /// Joint offsets (theta) only.
    JointOffsets,
    /// Every DH parameter of both chains (theta, d, alpha, a).
    AllDh,
    /// Every DH parameter, the mounts, the camera frame and the fixture point.
    Everything,
    /// The mounts, the camera frame and the fixture point (no DH parameter): what assembling a
    /// rig moves most.
    Mounts,
    /// The head's mount only: for a fixed stereo head, the camera's registration to the arm.
    HeadMount,
}

/// Gaussian perturbation sizes, SI: metres for lengths, radians for angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    /// Standard deviation of lengths, m.
    pub length_sigma: f64,
    /// Standard deviation of angles, rad.
    pub angle_sigma: f64,
    /// Which slots.
    pub scope: PerturbScope,
}

fn in_scope(role: &ParamRole, scope: PerturbScope) -> bool {
    match (scope, role) {
        // A fixture's rotation (a board's or a tag's) is seen only in a pose's rotation, which the
        // world does not measure: never perturbed.
        (_, ParamRole::Fixture { k, .. }) if *k >= 3 => false,
        (PerturbScope::JointOffsets, ParamRole::Dh { field, .. }) => *field == DhField::Theta,
        (PerturbScope::JointOffsets, _) => false,
        (PerturbScope::AllDh, ParamRole::Dh { .. }) => true,
        (PerturbScope::AllDh, _) => false,
        (PerturbScope::Everything, _) => true,
        (PerturbScope::Mounts, ParamRole::Dh { .. }) => false,
        (PerturbScope::Mounts, _) => true,
        (PerturbScope::HeadMount, ParamRole::Mount { mount, .. }) => *mount == MountId::HeadMount,
        (PerturbScope::HeadMount, _) => false,
    }
}

/// `base` plus independent Gaussian noise on the slots in scope; ties of the robot file are kept
/// (a tied slot follows its root's perturbation), so a tied design stays tied in the truth.
pub fn perturb(
    robot: &Robot,
    base: &Params,
    pert: &Perturbation,
    seed: u64,
    stream: &str,
) -> Params {
    let slots: Vec<usize> = robot
        .rig
        .layout()
        .iter()
        .enumerate()
        .filter(|(_, info)| in_scope(&info.role, pert.scope))
        .map(|(k, _)| k)
        .collect();
    perturb_slots(robot, base, &slots, pert, seed, stream)
}

/// `base` plus independent Gaussian noise on exactly `slots` (sizes from `pert`; its scope is
/// ignored), ties kept as in [`perturb`]. The draw for a slot does not depend on which others are
/// perturbed.
pub fn perturb_slots(
    robot: &Robot,
    base: &Params,
    slots: &[usize],
    pert: &Perturbation,
    seed: u64,
    stream: &str,
) -> Params {
    let mut out = base.clone();
    let mut r = rng::stream(seed, stream, 0);
    let nl = Normal::new(0.0, pert.length_sigma.max(0.0)).expect("sigma >= 0");
    let na = Normal::new(0.0, pert.angle_sigma.max(0.0)).expect("sigma >= 0");
    let mut delta = vec![0.0; base.len()];
    for (k, info) in robot.rig.layout().iter().enumerate() {
        // Draw for every slot so the sequence does not depend on the scope.
        let v = match info.kind {
            ParamKind::Length => nl.sample(&mut r),
            ParamKind::Angle => na.sample(&mut r),
            // The stereo head's true error is the world's (`unmodeled.stereo`), not a DH draw.
            ParamKind::Ratio | ParamKind::Pixels => 0.0,
        };
        if slots.contains(&k) {
            delta[k] = v;
        }
    }
    for t in &robot.ties {
        delta[t.param] = t.relation.sign() * delta[t.to];
    }
    for (o, d) in out.as_mut_slice().iter_mut().zip(&delta) {
        *o += d;
    }
    out
}
