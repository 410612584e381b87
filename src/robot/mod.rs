//! The robot: immutable rig models, modified-DH kinematics with exact Jacobians, and robot files.
//!
//! The convention is the paper's (Craig's modified DH):
//! `A_j = Trans(x, a_j) Rot(x, alpha_j) Trans(z, d_j) Rot(z, theta_j + q_j)`, chain pose
//! `T = A_1 ... A_n`, and the fixture seen by the eye `P_e,i = (T_ce,i)^-1 T_c,i P_e`.
//! A [`Rig`] holds structure only; every evaluation takes a [`Params`] value in the rig's flat layout.

mod aim;
mod camera;
mod end_effector;
mod file;
mod frame;
mod kinematics;
mod model;
pub mod urdf_import;

pub use camera::{Intrinsics, Stereo, StereoMatcher, ADD_STEREO};
pub use end_effector::{EndEffector, Hand};
pub use file::{AngleUnit, LengthUnit, ParamSet, Robot, RobotFileError, Tie, TieRelation, Units};
pub use frame::{perpendicular_pair, wrap_angle, Axis, Elementary, Frame};
pub use kinematics::{FixtureJacobian, KinematicsError, Prepared, PreparedPose, StepMask};
pub use model::{
    ChainId, DhField, Joint, JointKind, MountId, ParamInfo, ParamKind, ParamRole, Params, Rig,
    MOUNT_FIELDS,
};
