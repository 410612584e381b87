//! What the arm's last link carries, as geometry for the simulated scene: the hand (or tool) and
//! the fixture's handle and hand guard, in the hand frame (the last arm DH frame). The ball itself
//! is the robot file's `fixture`. A robot file describes it in its `end_effector` section, in the
//! file's length unit; without one, the hand is a plain 5 cm ball.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The hand, or the tool at the end of the arm.
#[derive(Clone, Debug, PartialEq)]
pub enum Hand {
    /// A ball at the hand frame's origin: the simplest stand-in.
    Ball {
        /// Radius, m.
        radius: f64,
    },
    /// A hand gripping the fixture's handle: a palm (a box, axis-aligned in the hand frame) and
    /// fingers (chains of capsules) curled around the handle, stacked along it about the grip.
    Gripping {
        /// Where the handle's axis passes through the fist, m (hand frame).
        grip: Vector3<f64>,
        /// The palm's centre, m.
        palm_center: Vector3<f64>,
        /// The palm's half extents along the hand frame's axes, m.
        palm_half_extents: Vector3<f64>,
        /// The fingers' radius, m.
        finger_radius: f64,
        /// How many fingers.
        fingers: usize,
        /// Their spacing along the handle, m.
        finger_spacing: f64,
    },
    /// A gloved fist around the handle: an ellipsoid, axis-aligned in the hand frame, centred
    /// where the handle's axis passes through it (a rounded hand, which a ball finder sees as a
    /// large smooth blob beside the ball).
    Glove {
        /// Its centre, where the handle passes through, m (hand frame).
        center: Vector3<f64>,
        /// Its semi-axes along the hand frame's x, y and z, m.
        semi_axes: Vector3<f64>,
    },
    /// An instrument turret: a cylinder about the hand frame's z axis.
    Turret {
        /// Its centre, m (hand frame).
        center: Vector3<f64>,
        /// Radius, m.
        radius: f64,
        /// Half its height along z, m.
        half_height: f64,
    },
}

/// The end effector: the hand, and the fixture's handle and guard.
#[derive(Clone, Debug, PartialEq)]
pub struct EndEffector {
    /// The hand or tool.
    pub hand: Hand,
    /// The handle's radius, m. It runs from the grip (the hand frame's origin for a ball hand or a
    /// turret) to the ball.
    pub handle_radius: f64,
    /// The hand guard (a disk around the handle): radius, m.
    pub guard_radius: f64,
    /// Its thickness, m.
    pub guard_thickness: f64,
    /// Its distance from the grip along the handle, m.
    pub guard_from_grip: f64,
}

impl EndEffector {
    /// The default: a 5 cm ball hand at the origin, a 1.2 cm handle, a 4.5 cm guard at 35 % of the
    /// way to the ball at `fixture` (hand frame).
    pub fn default_for(fixture: &Vector3<f64>) -> EndEffector {
        EndEffector {
            hand: Hand::Ball { radius: 0.05 },
            handle_radius: 0.012,
            guard_radius: 0.045,
            guard_thickness: 0.006,
            guard_from_grip: 0.35 * fixture.norm(),
        }
    }

    /// Where the handle's axis passes through the hand.
    pub fn grip(&self) -> Vector3<f64> {
        match &self.hand {
            Hand::Gripping { grip, .. } => *grip,
            Hand::Glove { center, .. } => *center,
            _ => Vector3::zeros(),
        }
    }

    /// How far the handle reaches behind the grip (through the fist), m.
    pub fn handle_behind_grip(&self) -> f64 {
        match &self.hand {
            Hand::Gripping {
                fingers,
                finger_spacing,
                finger_radius,
                ..
            } => *fingers as f64 * finger_spacing / 2.0 + finger_radius,
            _ => 0.0,
        }
    }
}

/// The `end_effector` section of a robot file (lengths in the file's unit).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawEndEffector {
    pub hand: RawHand,
    pub handle_radius: f64,
    pub guard_radius: f64,
    pub guard_thickness: f64,
    pub guard_from_grip: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rationale: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub(crate) enum RawHand {
    Ball {
        radius: f64,
    },
    Gripping {
        grip: [f64; 3],
        palm_center: [f64; 3],
        palm_half_extents: [f64; 3],
        finger_radius: f64,
        fingers: usize,
        finger_spacing: f64,
    },
    Glove {
        center: [f64; 3],
        semi_axes: [f64; 3],
    },
    Turret {
        center: [f64; 3],
        radius: f64,
        half_height: f64,
    },
}

impl RawEndEffector {
    /// In SI (`ls` metres per file unit), checked: the message names the field.
    pub(crate) fn resolve(&self, ls: f64) -> Result<EndEffector, (String, String)> {
        let pos = |f: &str, v: f64| -> Result<f64, (String, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(v * ls)
            } else {
                Err((
                    format!("end_effector.{f}"),
                    format!("{v}: must be a positive length"),
                ))
            }
        };
        let point = |f: &str, v: [f64; 3]| -> Result<Vector3<f64>, (String, String)> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(Vector3::from(v) * ls)
            } else {
                Err((format!("end_effector.{f}"), "not finite".into()))
            }
        };
        let hand = match &self.hand {
            RawHand::Ball { radius } => Hand::Ball {
                radius: pos("hand.radius", *radius)?,
            },
            RawHand::Gripping {
                grip,
                palm_center,
                palm_half_extents,
                finger_radius,
                fingers,
                finger_spacing,
            } => {
                if *fingers == 0 || *fingers > 8 {
                    return Err((
                        "end_effector.hand.fingers".into(),
                        format!("{fingers}: give 1 to 8"),
                    ));
                }
                Hand::Gripping {
                    grip: point("hand.grip", *grip)?,
                    palm_center: point("hand.palm_center", *palm_center)?,
                    palm_half_extents: Vector3::new(
                        pos("hand.palm_half_extents", palm_half_extents[0])?,
                        pos("hand.palm_half_extents", palm_half_extents[1])?,
                        pos("hand.palm_half_extents", palm_half_extents[2])?,
                    ),
                    finger_radius: pos("hand.finger_radius", *finger_radius)?,
                    fingers: *fingers,
                    finger_spacing: pos("hand.finger_spacing", *finger_spacing)?,
                }
            }
            RawHand::Glove { center, semi_axes } => Hand::Glove {
                center: point("hand.center", *center)?,
                semi_axes: Vector3::new(
                    pos("hand.semi_axes", semi_axes[0])?,
                    pos("hand.semi_axes", semi_axes[1])?,
                    pos("hand.semi_axes", semi_axes[2])?,
                ),
            },
            RawHand::Turret {
                center,
                radius,
                half_height,
            } => Hand::Turret {
                center: point("hand.center", *center)?,
                radius: pos("hand.radius", *radius)?,
                half_height: pos("hand.half_height", *half_height)?,
            },
        };
        Ok(EndEffector {
            hand,
            handle_radius: pos("handle_radius", self.handle_radius)?,
            guard_radius: pos("guard_radius", self.guard_radius)?,
            guard_thickness: pos("guard_thickness", self.guard_thickness)?,
            guard_from_grip: pos("guard_from_grip", self.guard_from_grip)?,
        })
    }
}
