//! What a check or a baseline's metric is about, typed ([`Subject`]: a table row, a dataset's
//! BallFinder, a calibration, a size of the sweep, a recorded session), and which metric of it
//! ([`Metric`]). Data only (it imports nothing of the scenario module).
//!
//! Each key prints as the text the reports, the JSON and the JUnit have always shown
//! (`Exp. 1 / Full (Tbl. 3) / DS1`, `BallFinder on DS1`, `sweep: 20 training poses`), and a
//! baseline file holds a metric under `subject :: metric` in that text: one [`std::fmt::Display`]
//! writes every form, so a form cannot drift between the files that build it and the baselines
//! that must match it. [`Subject::parse`] reads the text back (a baseline's keys, `fit-budget
//! --row`); it returns [`Subject::Other`] for text no key prints, and whatever it returns prints
//! back as the text it read.
//!
//! ```
//! use handeye::scenario::key::{Key, Metric, Subject};
//! let row = Subject::Row {
//!     experiment: "Exp. 1".into(),
//!     label: "Full (Tbl. 3)".into(),
//!     test: "DS1".into(),
//!     arm: None,
//! };
//! assert_eq!(row.to_string(), "Exp. 1 / Full (Tbl. 3) / DS1");
//! assert_eq!(Subject::parse("Exp. 1 / Full (Tbl. 3) / DS1"), row);
//! let sweep = Subject::Sweep { variant: None, size: 20 };
//! let key = Key::new(sweep, Metric::MeanErrorMm);
//! assert_eq!(key.to_string(), "sweep: 20 training poses :: mean_error_mm");
//! assert_eq!(Key::parse("sweep: 20 training poses :: mean_error_mm"), key);
//! ```

use serde::{Serialize, Serializer};
use std::fmt;

/// What a check or a metric is about.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Subject {
    /// A table row: `experiment / label / test`, and ` / arm` on a robot with several arms.
    Row {
        /// The experiment's name.
        experiment: String,
        /// The row's label.
        label: String,
        /// The dataset it is evaluated on.
        test: String,
        /// The arm, on a robot with several.
        arm: Option<String>,
    },
    /// The BallFinder on a dataset: `BallFinder on DS1`.
    Finder {
        /// The dataset.
        dataset: String,
    },
    /// An experiment's calibration, judged against its own covariance: `Exp. 1: calibration`.
    Calibration {
        /// The experiment.
        experiment: String,
    },
    /// The same calibration's NEES as a baseline holds it: `NEES of Exp. 1`.
    Nees {
        /// The experiment.
        experiment: String,
    },
    /// Every calibration of a scenario at once: `calibrations`.
    Calibrations,
    /// The sweep's baseline row: `sweep baseline on TEST`.
    SweepBaseline {
        /// The sweep's test set.
        test: String,
    },
    /// One training-set size of the sweep (`sweep: 20 training poses`) or of one of its variants
    /// (`sweep V: 20 training poses`).
    Sweep {
        /// The variant (None: the sweep's own random draws).
        variant: Option<String>,
        /// Training poses per draw.
        size: usize,
    },
    /// One size of the sweep with a planned variant's set of that size beside its random draws:
    /// `sweep: 20 training poses, V`.
    PlannedAt {
        /// The planned variant.
        variant: String,
        /// Training poses.
        size: usize,
    },
    /// A planned variant's few poses against many random ones: `sweep: 20 planned (V) against
    /// 60 random`.
    PlannedVsRandom {
        /// The planned variant.
        variant: String,
        /// Its poses.
        planned: usize,
        /// The random draws' poses.
        random: usize,
    },
    /// A recorded suite's set (by name or by label) on a session: `SET on SESSION`.
    Recorded {
        /// The set (its name, or its label where a check prints it).
        set: String,
        /// The session.
        session: String,
    },
    /// A recorded set's training fit on a session: `SET trained on SESSION`.
    Trained {
        /// The set.
        set: String,
        /// The session it was trained on.
        session: String,
    },
    /// A scenario or recorded suite as a whole (its baseline file): its name.
    Scenario(String),
    /// Text no key prints (a baseline's metric the run no longer has), kept as read.
    Other(String),
}

impl fmt::Display for Subject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Subject::Row {
                experiment,
                label,
                test,
                arm: None,
            } => write!(f, "{experiment} / {label} / {test}"),
            Subject::Row {
                experiment,
                label,
                test,
                arm: Some(a),
            } => write!(f, "{experiment} / {label} / {test} / {a}"),
            Subject::Finder { dataset } => write!(f, "BallFinder on {dataset}"),
            Subject::Calibration { experiment } => write!(f, "{experiment}: calibration"),
            Subject::Nees { experiment } => write!(f, "NEES of {experiment}"),
            Subject::Calibrations => f.write_str("calibrations"),
            Subject::SweepBaseline { test } => write!(f, "sweep baseline on {test}"),
            Subject::Sweep {
                variant: None,
                size,
            } => write!(f, "sweep: {size} training poses"),
            Subject::Sweep {
                variant: Some(v),
                size,
            } => write!(f, "sweep {v}: {size} training poses"),
            Subject::PlannedAt { variant, size } => {
                write!(f, "sweep: {size} training poses, {variant}")
            }
            Subject::PlannedVsRandom {
                variant,
                planned,
                random,
            } => write!(
                f,
                "sweep: {planned} planned ({variant}) against {random} random"
            ),
            Subject::Recorded { set, session } => write!(f, "{set} on {session}"),
            Subject::Trained { set, session } => write!(f, "{set} trained on {session}"),
            Subject::Scenario(s) | Subject::Other(s) => f.write_str(s),
        }
    }
}

/// Reports, the JSON and the JUnit show a subject as its text.
impl Serialize for Subject {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// `N` of a decimal count, only as [`Subject`]'s Display prints one (no sign, no leading zero).
fn count(s: &str) -> Option<usize> {
    let n: usize = s.parse().ok()?;
    (n.to_string() == s).then_some(n)
}

impl Subject {
    /// The subject whose text is `s`, tried against each form in turn (the fixed prefixes, a
    /// row's ` / `-separated parts, the last ` trained on `, `: calibration`, the last ` on `: a
    /// session's name holds none); [`Subject::Other`] when none fits. Whatever it returns prints
    /// back as `s`. A scenario's name is not told from other text (it reads as `Other`), and text
    /// that several forms print (a recorded set named `BallFinder`) reads as the first form that
    /// fits: where it matters, compare the printed text, as the baseline does.
    pub fn parse(s: &str) -> Subject {
        let found = Self::parse_form(s).filter(|x| x.to_string() == s);
        found.unwrap_or_else(|| Subject::Other(s.to_string()))
    }

    fn parse_form(s: &str) -> Option<Subject> {
        if let Some(dataset) = s.strip_prefix("BallFinder on ") {
            return Some(Subject::Finder {
                dataset: dataset.into(),
            });
        }
        if let Some(test) = s.strip_prefix("sweep baseline on ") {
            return Some(Subject::SweepBaseline { test: test.into() });
        }
        if let Some(experiment) = s.strip_prefix("NEES of ") {
            return Some(Subject::Nees {
                experiment: experiment.into(),
            });
        }
        if s == "calibrations" {
            return Some(Subject::Calibrations);
        }
        if let Some(rest) = s.strip_prefix("sweep") {
            if let Some(x) = Self::parse_sweep(rest) {
                return Some(x);
            }
        }
        let parts: Vec<&str> = s.split(" / ").collect();
        if let [experiment, label, test, arm @ ..] = parts.as_slice() {
            if arm.len() <= 1 {
                return Some(Subject::Row {
                    experiment: experiment.to_string(),
                    label: label.to_string(),
                    test: test.to_string(),
                    arm: arm.first().map(|a| a.to_string()),
                });
            }
        }
        if let Some((set, session)) = s.rsplit_once(" trained on ") {
            return Some(Subject::Trained {
                set: set.into(),
                session: session.into(),
            });
        }
        if let Some(experiment) = s.strip_suffix(": calibration") {
            return Some(Subject::Calibration {
                experiment: experiment.into(),
            });
        }
        s.rsplit_once(" on ")
            .map(|(set, session)| Subject::Recorded {
                set: set.into(),
                session: session.into(),
            })
    }

    /// The sweep's forms after `sweep`.
    fn parse_sweep(rest: &str) -> Option<Subject> {
        if let Some(r) = rest.strip_prefix(": ") {
            if let Some(n) = r.strip_suffix(" training poses").and_then(count) {
                return Some(Subject::Sweep {
                    variant: None,
                    size: n,
                });
            }
            if let Some((n, variant)) = r.split_once(" training poses, ") {
                return Some(Subject::PlannedAt {
                    variant: variant.into(),
                    size: count(n)?,
                });
            }
            let (planned, r) = r.split_once(" planned (")?;
            let (variant, r) = r.rsplit_once(") against ")?;
            let random = r.strip_suffix(" random")?;
            return Some(Subject::PlannedVsRandom {
                variant: variant.into(),
                planned: count(planned)?,
                random: count(random)?,
            });
        }
        let (variant, r) = rest.strip_prefix(' ')?.rsplit_once(": ")?;
        let n = r.strip_suffix(" training poses").and_then(count)?;
        Some(Subject::Sweep {
            variant: Some(variant.into()),
            size: n,
        })
    }
}

/// Defines [`Metric`]: each named metric's variant, its text and what it is.
macro_rules! metrics {
    ($($(#[doc = $doc:literal])* $variant:ident => $text:literal,)*) => {
        /// A metric: what a check judges of its subject, or a baseline holds of it. Printed (and
        /// serialised) as its name, the text the files and reports have always used.
        #[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub enum Metric {
            $($(#[doc = $doc])* $variant,)*
            /// A name no metric has (a baseline's metric the run no longer gives), kept as read.
            Other(String),
        }

        impl Metric {
            /// Every named metric.
            pub const NAMED: &'static [Metric] = &[$(Metric::$variant,)*];

            /// Its name.
            pub fn as_str(&self) -> &str {
                match self {
                    $(Metric::$variant => $text,)*
                    Metric::Other(s) => s,
                }
            }
        }
    };
}

metrics! {
    /// Poses the row is evaluated on (a recorded row: the session's).
    Poses => "poses",
    /// The paper's metric: the mean distance between the measured and the predicted ball, mm (of
    /// a sweep's size: the mean over its draws of that held-out error).
    MeanErrorMm => "mean_error_mm",
    /// The same error for the test day's true parameters (the floor), mm.
    FloorMm => "floor_mm",
    /// Predicted against the true ball on held-out poses, mm (of a sweep's size: the mean over
    /// its draws).
    WorkspaceMm => "workspace_mm",
    /// The same for the true parameters, mm.
    WorkspaceFloorMm => "workspace_floor_mm",
    /// Predicted against the true ball in the body frame, mm.
    WorkspaceBodyMm => "workspace_body_mm",
    /// RMS error of the DH lengths, mm.
    LengthErrorMm => "length_error_mm",
    /// The estimated stereo baseline error, relative (true over calibrated, minus 1), for rows
    /// whose calibration freed it.
    StereoBaselineError => "stereo_baseline_error",
    /// The head's free angles' mean standard deviation, deg.
    HeadSdDeg => "head_sd_deg",
    /// The held-out whitened error over the floor's.
    FloorRatio => "floor_ratio",
    /// The model error the calibration estimated, mm per axis.
    ModelErrorMm => "model_error_mm",
    /// Balls looked for, per seed.
    Frames => "frames",
    /// The fraction of them found.
    FoundFraction => "found_fraction",
    /// The median distance of the found centres from the ball the depth map shows, mm.
    MedianMm => "median_mm",
    /// Its 95th percentile, mm.
    P95Mm => "p95_mm",
    /// The median error along the view ray, mm.
    BiasAlongMm => "bias_along_mm",
    /// The robust standard deviation of that error over frames, mm.
    SdAlongMm => "sd_along_mm",
    /// The median error across the ray, mm.
    BiasAcrossMm => "bias_across_mm",
    /// The error over the least-squares bound (1: at the bound).
    BoundRatio => "bound_ratio",
    /// The error over the finder's own reported covariance (1: honest).
    ReportedRatio => "reported_ratio",
    /// The fraction of found centres more than 10 bound standard deviations off.
    GrossFraction => "gross_fraction",
    /// The median distance from the true centre (the stereo head's calibration error included), mm.
    MedianTotalMm => "median_total_mm",
    /// The known-radius fit's second-order bias scale, `sigma_z^2 / r`, mm.
    SecondOrderMm => "second_order_mm",
    /// Where the world has a distractor, the fraction of found centres nearer it.
    WrongBallFraction => "wrong_ball_fraction",
    /// A calibration's normalised estimation error squared (as the baseline holds it).
    Nees => "nees",
    /// A recorded row's leave-one-out re-registered RMSE, the frames refitted on positions, mm.
    LooMm => "loo_mm",
    /// The peer's metric: the leave-one-out re-registration's position RMSE on the measured poses, mm.
    LooPoseMm => "loo_pose_mm",
    /// Its rotation RMS, mrad.
    LooPoseMrad => "loo_pose_mrad",
    /// The RMS of the frames refitted on every pose, mm.
    RefitRmsMm => "refit_rms_mm",
    /// For a calibrated set: the RMS with its own frames kept (nothing refitted), mm.
    KeptFramesMm => "kept_frames_mm",
    /// A training fit's RMS after, mm.
    RmsMm => "rms_mm",
    /// The finder's error over the least-squares bound (a theory check).
    ErrorOverBound => "error over the bound",
    /// The finder's bias along the ray (a theory check), mm.
    BiasAlongRay => "bias along the ray, mm",
    /// A calibration's NEES summed over the seeds, against its chi-square interval (a theory
    /// check).
    NeesTest => "NEES",
    /// Found centres nearer a distractor than the fixture (a theory check).
    WrongBall => "wrong ball",
    /// A row's workspace error over another row's (a theory check).
    WorkspaceOverCompared => "workspace error / compared row's",
    /// The held-out whitened error over its floor (a theory check).
    HeldOutOverFloor => "held-out whitened error / floor",
    /// A planned set's error less the random draws' (a theory check), mm.
    PlannedMinusRandom => "planned - random mean error, mm",
    /// 20 planned poses' error over 60 random ones' (a theory check).
    PlannedOverRandom => "planned(20) / random(60)",
    /// A training fit converged with every uncertainty finite (a theory check).
    Converged => "converged",
    /// The baseline file itself (a scenario without one).
    Baseline => "baseline",
}

impl Metric {
    /// The metric named `s` ([`Metric::Other`] when none is).
    pub fn parse(s: &str) -> Metric {
        let named = Metric::NAMED.iter().find(|m| m.as_str() == s);
        named
            .cloned()
            .unwrap_or_else(|| Metric::Other(s.to_string()))
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for Metric {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// A metric of a subject: what a baseline holds one entry for.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Key {
    /// What it is about.
    pub subject: Subject,
    /// The metric.
    pub metric: Metric,
}

impl Key {
    /// The metric `metric` of `subject`.
    pub fn new(subject: Subject, metric: Metric) -> Key {
        Key { subject, metric }
    }

    /// The key a baseline file's `subject :: metric` text names (split at its last ` :: `; a
    /// text without one reads as a subject with the metric `Other("")`, and prints back with the
    /// ` :: ` added: a baseline's keys always have it).
    pub fn parse(s: &str) -> Key {
        let (subject, metric) = s.rsplit_once(" :: ").unwrap_or((s, ""));
        Key::new(Subject::parse(subject), Metric::parse(metric))
    }
}

/// `subject :: metric`, the text a baseline file keys the metric by.
impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} :: {}", self.subject, self.metric)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_form() -> Vec<Subject> {
        let s = |x: &str| x.to_string();
        vec![
            Subject::Row {
                experiment: s("Exp. 1"),
                label: s("Full (Tbl. 3)"),
                test: s("DS1"),
                arm: None,
            },
            Subject::Row {
                experiment: s("Exp. 2"),
                label: s("Daily"),
                test: s("DS2B"),
                arm: Some(s("left")),
            },
            Subject::Finder { dataset: s("DS1") },
            Subject::Calibration {
                experiment: s("Exp. 1"),
            },
            Subject::Nees {
                experiment: s("Exp. 1"),
            },
            Subject::Calibrations,
            Subject::SweepBaseline { test: s("novel") },
            Subject::Sweep {
                variant: None,
                size: 20,
            },
            Subject::Sweep {
                variant: Some(s("planned")),
                size: 5,
            },
            Subject::PlannedAt {
                variant: s("planned"),
                size: 40,
            },
            Subject::PlannedVsRandom {
                variant: s("d-optimal"),
                planned: 20,
                random: 60,
            },
            Subject::Recorded {
                set: s("handeye"),
                session: s("session_1"),
            },
            Subject::Trained {
                set: s("handeye"),
                session: s("session_1"),
            },
        ]
    }

    #[test]
    fn every_form_reads_back_as_itself() {
        for x in every_form() {
            assert_eq!(Subject::parse(&x.to_string()), x, "{x}");
            let k = Key::new(x.clone(), Metric::MeanErrorMm);
            assert_eq!(Key::parse(&k.to_string()), k, "{k}");
        }
    }

    #[test]
    fn the_forms_print_the_texts_the_baselines_hold() {
        let printed: Vec<String> = every_form().iter().map(|x| x.to_string()).collect();
        assert_eq!(
            printed,
            [
                "Exp. 1 / Full (Tbl. 3) / DS1",
                "Exp. 2 / Daily / DS2B / left",
                "BallFinder on DS1",
                "Exp. 1: calibration",
                "NEES of Exp. 1",
                "calibrations",
                "sweep baseline on novel",
                "sweep: 20 training poses",
                "sweep planned: 5 training poses",
                "sweep: 40 training poses, planned",
                "sweep: 20 planned (d-optimal) against 60 random",
                "handeye on session_1",
                "handeye trained on session_1",
            ]
        );
    }

    /// Every key of every committed baseline reads as a typed key and prints back as its text.
    #[test]
    fn every_committed_baseline_key_is_typed() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut n = 0;
        for dir in ["scenarios/baselines", "scenarios/studies/baselines"].map(|d| root.join(d)) {
            for e in std::fs::read_dir(dir).expect("baselines") {
                let path = e.expect("entry").path();
                let text = std::fs::read_to_string(&path).expect("baseline");
                let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
                for k in v["metrics"].as_object().expect("metrics").keys() {
                    let key = Key::parse(k);
                    assert!(
                        !matches!(key.subject, Subject::Other(_))
                            && !matches!(key.metric, Metric::Other(_)),
                        "{}: `{k}` is no typed key",
                        path.display()
                    );
                    assert_eq!(&key.to_string(), k);
                    n += 1;
                }
            }
        }
        assert!(n > 1000, "only {n} keys found");
    }

    #[test]
    fn every_metric_has_its_own_name() {
        let mut names: Vec<&str> = Metric::NAMED.iter().map(Metric::as_str).collect();
        for m in Metric::NAMED {
            assert_eq!(&Metric::parse(m.as_str()), m);
        }
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Metric::NAMED.len(), "two metrics share a name");
        assert_eq!(Metric::parse("typo_mm"), Metric::Other("typo_mm".into()));
    }

    #[test]
    fn text_no_form_prints_is_kept_as_read() {
        for s in [
            "robonaut_table1",
            "sweep: 020 training poses",
            "sweep: many training poses",
            "a / b",
            "a / b / c / d / e",
            "",
        ] {
            assert_eq!(Subject::parse(s), Subject::Other(s.into()), "{s}");
            assert_eq!(Subject::parse(s).to_string(), s);
        }
    }
}
