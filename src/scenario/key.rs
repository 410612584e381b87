//! What a check or a baseline's metric is about, typed: a table row, a dataset's BallFinder, a
//! calibration, a size of the sweep, a recorded session. Data only (it imports nothing of the
//! scenario module).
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
//! use handeye::scenario::key::{Key, Subject};
//! let row = Subject::Row {
//!     experiment: "Exp. 1".into(),
//!     label: "Full (Tbl. 3)".into(),
//!     test: "DS1".into(),
//!     arm: None,
//! };
//! assert_eq!(row.to_string(), "Exp. 1 / Full (Tbl. 3) / DS1");
//! assert_eq!(Subject::parse("Exp. 1 / Full (Tbl. 3) / DS1"), row);
//! let sweep = Subject::Sweep { variant: None, size: 20 };
//! assert_eq!(Key::new(sweep, "mean_error_mm").to_string(), "sweep: 20 training poses :: mean_error_mm");
//! assert_eq!(Key::parse("sweep: 20 training poses :: mean_error_mm").subject, Subject::Sweep { variant: None, size: 20 });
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
    /// row's ` / `-separated parts, ` trained on `, `: calibration`, ` on `); [`Subject::Other`] when none fits. Whatever it returns prints back as `s`. A
    /// scenario's name is not told from other text (it reads as `Other`), and text that several
    /// forms print (a recorded set named `BallFinder`) reads as the first form that fits: where
    /// it matters, compare the printed text, as the baseline does.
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
        if let Some((set, session)) = s.split_once(" trained on ") {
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
        s.split_once(" on ")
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

/// A metric of a subject: what a baseline holds one entry for.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Key {
    /// What it is about.
    pub subject: Subject,
    /// The metric's name (`mean_error_mm`).
    pub metric: String,
}

impl Key {
    /// The metric `metric` of `subject`.
    pub fn new(subject: Subject, metric: &str) -> Key {
        Key {
            subject,
            metric: metric.into(),
        }
    }

    /// The key a baseline file's `subject :: metric` text names (a text without ` :: ` is a
    /// subject with no metric name).
    pub fn parse(s: &str) -> Key {
        let (subject, metric) = s.rsplit_once(" :: ").unwrap_or((s, ""));
        Key::new(Subject::parse(subject), metric)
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
            let k = Key::new(x.clone(), "mean_error_mm");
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
                        !matches!(key.subject, Subject::Other(_)) && !key.metric.is_empty(),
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
