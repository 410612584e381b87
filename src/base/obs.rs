//! What a measured pose is, for every layer: the joint readings with the fixture seen, or the
//! reason a pose was left out.

use nalgebra::{Matrix3, Vector3};

/// One calibration measurement: the joint readings and where vision saw the fixture.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Pose id (as in the dataset).
    pub id: String,
    /// Which arm's fixture was seen (0-based, in the robot file's order; 0 for a one-arm robot).
    pub arm: usize,
    /// That arm's readings, rad.
    pub q_arm: Vec<f64>,
    /// Head readings, rad.
    pub q_head: Vec<f64>,
    /// The fixture centre measured in the eye frame, m.
    pub measured: Vector3<f64>,
    /// The measurement's covariance, m^2, if the detector gave one.
    pub covariance: Option<Matrix3<f64>>,
    /// The ball's radius as a free-radius fit over the same pixels measured it, and that
    /// estimate's standard deviation, m, if the detector gave one: the known radius against it
    /// tells the stereo head's depth scale.
    pub radius: Option<(f64, f64)>,
    /// The target frame's rotation measured in the eye frame, if the detector gives one (a
    /// chessboard's, a ChArUco board's or an AprilTag's pose; a ball has none): calibration then
    /// fits the target's full frame on the hand (see `calib::Problem`'s rotation rows).
    pub rotation: Option<Matrix3<f64>>,
}

impl Observation {
    /// A pose whose fixture (on arm `arm`) vision saw at `measured` (eye frame, m), with the
    /// arm's and the head's joint readings (rad); no covariance, radius or rotation (add them with
    /// the `with_` methods).
    ///
    /// ```
    /// use handeye::base::Observation;
    /// use nalgebra::{Matrix3, Vector3};
    /// let o = Observation::new("p0", 0, vec![0.1; 7], vec![0.0; 3], Vector3::new(0.1, 0.0, 0.8))
    ///     .with_covariance(Matrix3::identity() * 1e-6);
    /// assert_eq!(o.id, "p0");
    /// assert!(o.covariance.is_some() && o.radius.is_none());
    /// ```
    pub fn new(
        id: impl Into<String>,
        arm: usize,
        q_arm: Vec<f64>,
        q_head: Vec<f64>,
        measured: Vector3<f64>,
    ) -> Observation {
        Observation {
            id: id.into(),
            arm,
            q_arm,
            q_head,
            measured,
            covariance: None,
            radius: None,
            rotation: None,
        }
    }

    /// With the measurement's covariance, m^2.
    pub fn with_covariance(mut self, covariance: Matrix3<f64>) -> Observation {
        self.covariance = Some(covariance);
        self
    }

    /// With the ball's measured radius and its standard deviation, m.
    pub fn with_radius(mut self, radius: f64, sd: f64) -> Observation {
        self.radius = Some((radius, sd));
        self
    }

    /// With the target frame's measured rotation in the eye frame.
    pub fn with_rotation(mut self, rotation: Matrix3<f64>) -> Observation {
        self.rotation = Some(rotation);
        self
    }
}

/// A pose left out, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Skipped {
    /// Pose id.
    pub id: String,
    /// Why.
    pub reason: String,
}
