//! What a check says: its kind, its verdict (pass, improved, fail, not judged) and the numbers
//! and rule it was judged by. Data only; the rules that make checks are in [`super::expect`],
//! [`super::baseline`] and [`super::recorded`].

use super::key::{Key, Metric, Subject};
use serde::Serialize;

/// The kind of an expectation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// The paper's value inside the seeds' prediction interval.
    Paper,
    /// A bound from the statistics.
    Theory,
    /// Against the committed baseline.
    Regression,
    /// Against a published peer's figure on the same recorded data.
    Peer,
}

impl Kind {
    /// The kind's name as the tables print it.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Paper => "paper",
            Kind::Theory => "theory",
            Kind::Regression => "regression",
            Kind::Peer => "peer",
        }
    }

    /// Why checks of this kind are what they are.
    pub fn rationale(self) -> &'static str {
        match self {
            Kind::Paper => {
                "the paper's value is one draw of the real world: if the simulated world is the \
                 paper's, it lies inside the seeds' 99 % prediction interval for one more draw, \
                 mean +- t(n-1, 0.995) sd sqrt(1 + 1/n)"
            }
            Kind::Theory => {
                "a bound the estimator's statistics imply, tested one-sided at 99.9 % on the \
                 seeds' mean (t(n-1, 0.999) standard errors of slack), or a chi-square interval; or \
                 a property the design guarantees (no wrong ball)"
            }
            Kind::Regression => {
                "the committed baseline's mean, worse or better by at most t(n_b-1, 1 - 0.005/m) x \
                 sd_b sqrt(1/n_b + 1/n) + 1 % (m metrics in the scenario: all of them together, both \
                 ways, false-alarm with probability at most 1 % when nothing changed; 1 % is below any \
                 change worth calling a regression and above harmless numerical noise) + 1e-6 (the \
                 rounding of values zero in theory); better by more fails as a stale baseline, to be \
                 reviewed and rewritten; an estimate (a model error, an uncertainty, a count) off \
                 either way fails"
            }
            Kind::Peer => {
                "a published peer's figure on the same recorded sessions under the same metric: \
                 the calibration's value is at most it (one recording, no seeds: the value is \
                 deterministic, so no sampling slack)"
            }
        }
    }
}

/// What became of an expectation. Only `Pass` lets a run through: an improvement beyond the
/// baseline's tolerance means the baseline is stale (a metric computed wrong reads as one too), and
/// a check that could not be judged is not a pass (`suite --allow-unjudged` lets those through,
/// said as such).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Judged, and it holds.
    Pass,
    /// Better than the committed baseline by more than its tolerance: the baseline is stale and
    /// must be reviewed and rewritten; fails the run.
    Improved,
    /// Judged, and it does not hold.
    Fail,
    /// Could not be judged (the note says why: one seed, no baseline, no bound).
    NotJudged,
}

impl Verdict {
    /// Pass if `holds`, else fail.
    pub fn of(holds: bool) -> Verdict {
        if holds {
            Verdict::Pass
        } else {
            Verdict::Fail
        }
    }
}

/// One expectation, judged.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// Paper, theory or regression.
    pub kind: Kind,
    /// What it is about: a row (`Exp. 1 / Full (Tbl. 3) / DS1`), a dataset, an experiment
    /// (serialised as its text).
    pub subject: Subject,
    /// The metric (serialised as its name).
    pub metric: Metric,
    /// The value judged (a mean over seeds, or the paper's value).
    pub value: f64,
    /// The accepted interval.
    pub lo: f64,
    /// See `lo`.
    pub hi: f64,
    /// The rule with its numbers, in words.
    pub rule: String,
    /// Pass, improved (the baseline stale), fail, or not judged.
    pub verdict: Verdict,
    /// For an improvement, by how much and the command that rewrites the baseline; for a check not
    /// judged, why.
    pub note: Option<String>,
}

impl Check {
    /// Judged, and it holds.
    pub fn passed(&self) -> bool {
        self.verdict == Verdict::Pass
    }

    /// Judged, and it fails the run (a failure, or an improvement that makes the baseline stale).
    pub fn failed(&self) -> bool {
        matches!(self.verdict, Verdict::Fail | Verdict::Improved)
    }

    /// Not judged (the note says why).
    pub fn unjudged(&self) -> bool {
        self.verdict == Verdict::NotJudged
    }

    /// What it judges: its subject's metric (printed `subject :: metric`).
    pub fn key(&self) -> Key {
        Key::new(self.subject.clone(), self.metric.clone())
    }

    /// What a report says of it: the rule with its numbers, and for an improvement the note (by
    /// how much, and how to rewrite the stale baseline); for a check not judged, the reason.
    pub fn why(&self) -> String {
        match (self.verdict, &self.note) {
            (Verdict::Improved, Some(n)) => format!("{}; {n}", self.rule),
            (Verdict::NotJudged, n) => n.as_deref().unwrap_or("no reason given").to_string(),
            _ => self.rule.clone(),
        }
    }
}

/// A check that could not be judged, and why.
pub(crate) fn not_judged(kind: Kind, subject: Subject, metric: Metric, why: &str) -> Check {
    Check {
        kind,
        subject,
        metric,
        value: f64::NAN,
        lo: f64::NAN,
        hi: f64::NAN,
        rule: String::new(),
        verdict: Verdict::NotJudged,
        note: Some(why.into()),
    }
}
