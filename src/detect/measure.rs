//! One measurement step, shared by `handeye detect` and the scenario runner: seed the BallFinder
//! at the kinematic prediction of the ball, run it on the frame's depth map, and keep either the
//! centre (with its covariance) or the reason it was not found, in one wording.

use super::{find_ball, Ball, Detection, FinderConfig, NotFound};
use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::Vector3;

/// Why a frame gave no measurement, with what each cause says (the finder's reason, the model's
/// error, the predicted depth).
#[derive(Clone, Debug, PartialEq)]
pub enum Unmeasured {
    /// The model cannot say where the ball is (its error).
    NoPrediction(String),
    /// The predicted ball is not in front of the camera (its z-depth, m).
    BehindCamera(f64),
    /// The BallFinder looked and found no ball.
    NotFound(NotFound),
    /// The BallFinder cannot run on this frame (its error).
    CannotRun(String),
}

impl Unmeasured {
    /// Its cause, without the details: what a summary counts frames by.
    pub fn cause(&self) -> Missed {
        match self {
            Unmeasured::NoPrediction(_) => Missed::NoPrediction,
            Unmeasured::BehindCamera(_) => Missed::BehindCamera,
            Unmeasured::NotFound(r) => Missed::NotFound(*r),
            Unmeasured::CannotRun(_) => Missed::CannotRun,
        }
    }
}

/// How the sentence of a frame behind the camera begins, its depth after it.
const BEHIND_CAMERA_AT: &str = "the predicted ball is not in front of the camera (z = ";

/// The sentence a detections file and a report give for the frame: its cause's, with the details
/// after it.
impl std::fmt::Display for Unmeasured {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unmeasured::NoPrediction(e) => write!(f, "{}: {e}", Missed::NoPrediction),
            Unmeasured::BehindCamera(z) => write!(
                f,
                "{BEHIND_CAMERA_AT}{z:.3} m): nothing to seed the BallFinder at"
            ),
            Unmeasured::NotFound(r) => f.write_str(r.describe()),
            Unmeasured::CannotRun(e) => write!(f, "{}: {e}", Missed::CannotRun),
        }
    }
}

/// Why frames were not measured, as a summary counts them: an [`Unmeasured`] without its details.
/// Ordered, printed and serialised by its sentence ([`Missed::describe`]), so a count keyed by it
/// reads as one keyed by the sentence did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Missed {
    /// The model cannot say where the ball is.
    NoPrediction,
    /// The predicted ball is not in front of the camera.
    BehindCamera,
    /// The BallFinder looked and found no ball, for this reason.
    NotFound(NotFound),
    /// The BallFinder cannot run.
    CannotRun,
}

impl Missed {
    /// Every cause.
    pub const ALL: [Missed; 9] = [
        Missed::NoPrediction,
        Missed::BehindCamera,
        Missed::NotFound(NotFound::ALL[0]),
        Missed::NotFound(NotFound::ALL[1]),
        Missed::NotFound(NotFound::ALL[2]),
        Missed::NotFound(NotFound::ALL[3]),
        Missed::NotFound(NotFound::ALL[4]),
        Missed::NotFound(NotFound::ALL[5]),
        Missed::CannotRun,
    ];

    /// A sentence for reports (the finder's own for a ball not found).
    pub fn describe(self) -> &'static str {
        match self {
            Missed::NoPrediction => "no prediction to seed the BallFinder from",
            Missed::BehindCamera => {
                "the predicted ball is not in front of the camera: nothing to seed the BallFinder at"
            }
            Missed::NotFound(r) => r.describe(),
            Missed::CannotRun => "the BallFinder cannot run",
        }
    }

    /// The cause whose sentence is `s`, or whose detailed sentence ([`Unmeasured`]'s, which
    /// summaries counted by before they counted by cause) it is.
    pub fn from_sentence(s: &str) -> Option<Missed> {
        if let Some(m) = Missed::ALL.into_iter().find(|m| m.describe() == s) {
            return Some(m);
        }
        let with_details = |m: Missed| {
            s.strip_prefix(m.describe())
                .is_some_and(|rest| rest.starts_with(": "))
        };
        [Missed::NoPrediction, Missed::CannotRun]
            .into_iter()
            .find(|&m| with_details(m))
            .or_else(|| {
                s.starts_with(BEHIND_CAMERA_AT)
                    .then_some(Missed::BehindCamera)
            })
    }
}

impl Ord for Missed {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.describe().cmp(other.describe())
    }
}

impl PartialOrd for Missed {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl std::fmt::Display for Missed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.describe())
    }
}

impl serde::Serialize for Missed {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.describe())
    }
}

impl<'de> serde::Deserialize<'de> for Missed {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Missed::from_sentence(&s).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "`{s}` is no reason a frame is not measured; one of: {}",
                Missed::ALL.map(Missed::describe).join("; ")
            ))
        })
    }
}

/// Measures one frame. `prediction` is where the robot's kinematics puts the ball in the eye
/// frame (or why it cannot say); the finder is seeded there. Returns the ball, or why there is
/// none.
pub fn measure_frame(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    prediction: Result<Vector3<f64>, String>,
    cfg: &FinderConfig,
) -> Result<Ball, Unmeasured> {
    let seed = prediction.map_err(Unmeasured::NoPrediction)?;
    if seed.z.is_nan() || seed.z <= 0.0 {
        return Err(Unmeasured::BehindCamera(seed.z));
    }
    match find_ball(map, k, radius, &seed, cfg) {
        Ok(Detection::Found { ball, .. }) => Ok(ball),
        Ok(Detection::NotFound { reason, .. }) => Err(Unmeasured::NotFound(reason)),
        Err(e) => Err(Unmeasured::CannotRun(e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_reads_back_from_its_sentence_and_sorts_by_it() {
        for m in Missed::ALL {
            assert_eq!(Missed::from_sentence(m.describe()), Some(m));
            let json = serde_json::to_string(&m).expect("serialises");
            assert_eq!(json, format!("\"{}\"", m.describe()));
            assert_eq!(serde_json::from_str::<Missed>(&json).expect("reads"), m);
        }
        let mut sorted = Missed::ALL.to_vec();
        sorted.sort();
        let sentences: Vec<&str> = sorted.iter().map(|m| m.describe()).collect();
        let mut by_text = sentences.clone();
        by_text.sort();
        assert_eq!(sentences, by_text);
        // The sentences a detections file holds, as they have always read.
        assert_eq!(
            Unmeasured::BehindCamera(-0.25).to_string(),
            "the predicted ball is not in front of the camera (z = -0.250 m): nothing to seed the \
             BallFinder at"
        );
        assert_eq!(
            Unmeasured::NoPrediction("singular".into()).to_string(),
            "no prediction to seed the BallFinder from: singular"
        );
        assert_eq!(
            Unmeasured::CannotRun("empty map".into()).to_string(),
            "the BallFinder cannot run: empty map"
        );
        // A count written before causes were counted (a shard of an older binary) reads too.
        let old = Unmeasured::BehindCamera(-0.25).to_string();
        assert_eq!(Missed::from_sentence(&old), Some(Missed::BehindCamera));
        let old = Unmeasured::CannotRun("empty map".into()).to_string();
        assert_eq!(Missed::from_sentence(&old), Some(Missed::CannotRun));
        let old = Unmeasured::NoPrediction("singular".into()).to_string();
        assert_eq!(Missed::from_sentence(&old), Some(Missed::NoPrediction));
        let e = serde_json::from_str::<Missed>("\"a reason\"").expect_err("no such cause");
        assert!(
            e.to_string().contains("no reason a frame is not measured"),
            "{e}"
        );
    }

    #[test]
    fn every_finder_reason_is_listed_in_its_place() {
        for (i, r) in NotFound::ALL.iter().enumerate() {
            assert_eq!(r.index(), i, "{r:?}");
        }
    }

    #[test]
    fn frames_are_counted_by_cause_not_by_their_details() {
        let (a, b) = (
            Unmeasured::BehindCamera(-0.5),
            Unmeasured::BehindCamera(-1.25),
        );
        assert_ne!(a.to_string(), b.to_string());
        assert_eq!(a.cause(), b.cause());
        let f = Unmeasured::NotFound(NotFound::AmbiguousPeak);
        assert_eq!(f.to_string(), NotFound::AmbiguousPeak.describe());
        assert_eq!(f.cause(), Missed::NotFound(NotFound::AmbiguousPeak));
    }

    #[test]
    fn a_prediction_behind_the_camera_is_not_looked_for() {
        let k = Intrinsics {
            width: 8,
            height: 8,
            fx: 10.0,
            fy: 10.0,
            cx: 4.0,
            cy: 4.0,
        };
        let map = DepthMap::empty(8, 8);
        let got = measure_frame(
            &map,
            &k,
            0.02,
            Ok(Vector3::new(0.0, 0.0, -1.0)),
            &FinderConfig::default(),
        );
        assert_eq!(got.err(), Some(Unmeasured::BehindCamera(-1.0)));
        let got = measure_frame(
            &map,
            &k,
            0.02,
            Err("singular".into()),
            &FinderConfig::default(),
        );
        assert_eq!(got.err().map(|e| e.cause()), Some(Missed::NoPrediction));
    }
}
