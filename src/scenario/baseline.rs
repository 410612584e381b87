//! The regression baseline of a scenario: every metric's per-seed values, mean and spread from a
//! committed run, in `baselines/NAME.json` beside the scenario file. `handeye suite
//! --update-baseline` rewrites it; its diff is reviewed like a snapshot's.

use super::key::{Key, Metric, Subject};
use super::stats::t_quantile;
use super::summary::{ScenarioSummary, Stat};
use super::verdict::{Check, Kind, Verdict};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag of a baseline file.
pub const BASELINE_FORMAT: &str = "handeye-baseline/1";

/// Which way a metric gets worse.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Worse {
    /// An error: higher is worse.
    Higher,
    /// A rate of success: lower is worse.
    Lower,
    /// A bias: farther from zero is worse.
    Away,
    /// An estimate or a count (a model error, an uncertainty, a number of poses): a move either
    /// way beyond the tolerance is a change to review, never an improvement.
    Either,
}

/// A metric's statistics in the baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseStat {
    /// Mean over the baseline's seeds.
    pub mean: f64,
    /// Standard deviation over them.
    pub sd: f64,
    /// Seeds that gave a value.
    pub n: usize,
    /// Which way is worse.
    pub worse: Worse,
    /// Per seed (rounded), for review.
    pub values: Vec<Option<f64>>,
}

/// A baseline file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// Always [`BASELINE_FORMAT`].
    pub format: String,
    /// The scenario's name.
    pub scenario: String,
    /// The seeds it was measured on.
    pub seeds: Vec<u64>,
    /// How it was written.
    pub written_by: String,
    /// The commit of the repository holding the scenario when it was written (`+dirty`: with
    /// changes not committed to files other than baselines), when git could say.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub commit: Option<String>,
    /// Every metric by its key's text, `subject :: metric` ([`Key`]'s Display: the run's keys are
    /// matched by it, so a file written before the keys were typed reads the same).
    pub metrics: BTreeMap<String, BaseStat>,
}

/// Where a scenario's baseline lives: `baselines/NAME.json` beside the scenario file.
pub fn path_for(scenario_file: &Path, name: &str) -> PathBuf {
    scenario_file
        .parent()
        .unwrap_or(Path::new("."))
        .join("baselines")
        .join(format!("{name}.json"))
}

/// The command that rewrites the baseline of the scenario file `scenario` (its diff then reviewed).
pub fn rewrite_command(scenario: &Path) -> String {
    format!("handeye suite {} --update-baseline", scenario.display())
}

/// The metrics of a summary the regression checks: every metric of every row (the paper's, the
/// truth's, the calibration's estimates), every dataset's BallFinder figures, every calibration's
/// NEES, and the sweep's curve and every variant's (each size's mean and workspace error). `(key,
/// values, which way worse)`.
pub fn metrics_of(s: &ScenarioSummary) -> Vec<(Key, &Stat, Worse)> {
    use Worse::{Away, Either, Higher, Lower};
    let mut out = Vec::new();
    fn add<'a>(
        out: &mut Vec<(Key, &'a Stat, Worse)>,
        subject: &Subject,
        metrics: impl IntoIterator<Item = (Metric, &'a Stat, Worse)>,
    ) {
        out.extend(
            metrics
                .into_iter()
                .map(|(m, st, w)| (Key::new(subject.clone(), m), st, w)),
        );
    }
    for r in &s.rows {
        let subject = super::summary::row_subject(r);
        add(
            &mut out,
            &subject,
            [
                (Metric::Poses, &r.poses, Either),
                (Metric::MeanErrorMm, &r.mean_error_mm, Higher),
                (Metric::FloorMm, &r.floor_mm, Higher),
                (Metric::WorkspaceMm, &r.workspace_mm, Higher),
                (Metric::WorkspaceFloorMm, &r.workspace_floor_mm, Higher),
                (Metric::WorkspaceBodyMm, &r.workspace_body_mm, Higher),
                (Metric::LengthErrorMm, &r.length_error_mm, Higher),
            ],
        );
        let estimates = [
            (Metric::StereoBaselineError, &r.stereo_baseline_error),
            (Metric::HeadSdDeg, &r.head_sd_deg),
            (Metric::FloorRatio, &r.floor_ratio),
            (Metric::ModelErrorMm, &r.model_error_mm),
        ];
        add(
            &mut out,
            &subject,
            estimates
                .into_iter()
                .filter_map(|(m, st)| st.as_ref().map(|st| (m, st, Either))),
        );
    }
    for (name, d) in &s.detection {
        let subject = Subject::Finder {
            dataset: name.clone(),
        };
        add(
            &mut out,
            &subject,
            [
                (Metric::Frames, &d.frames, Either),
                (Metric::FoundFraction, &d.found_fraction, Lower),
                (Metric::MedianMm, &d.median_mm, Higher),
                (Metric::P95Mm, &d.p95_mm, Higher),
                (Metric::BiasAlongMm, &d.bias_along_mm, Away),
                (Metric::SdAlongMm, &d.sd_along_mm, Higher),
                (Metric::BiasAcrossMm, &d.bias_across_mm, Higher),
                (Metric::BoundRatio, &d.bound_ratio, Higher),
                (Metric::ReportedRatio, &d.reported_ratio, Either),
                (Metric::GrossFraction, &d.gross_fraction, Higher),
                (Metric::MedianTotalMm, &d.median_total_mm, Higher),
                (Metric::SecondOrderMm, &d.second_order_mm, Either),
            ],
        );
        if let Some(w) = &d.wrong_ball_fraction {
            add(&mut out, &subject, [(Metric::WrongBallFraction, w, Higher)]);
        }
    }
    for (name, n) in &s.nees {
        let subject = Subject::Nees {
            experiment: name.clone(),
        };
        add(&mut out, &subject, [(Metric::Nees, &n.value, Either)]);
    }
    if let Some(sw) = &s.sweep {
        add(
            &mut out,
            &Subject::SweepBaseline {
                test: sw.test.clone(),
            },
            [
                (Metric::MeanErrorMm, &sw.baseline_mean_error_mm, Higher),
                (Metric::WorkspaceMm, &sw.baseline_workspace_mm, Higher),
            ],
        );
        let curves = std::iter::once((None, &sw.rows))
            .chain(sw.variants.iter().map(|(v, rows)| (Some(v), rows)));
        for (variant, rows) in curves {
            for r in rows {
                let subject = Subject::Sweep {
                    variant: variant.cloned(),
                    size: r.train_size,
                };
                // Not the draws' spread within a seed (`draw_std_mm`, printed): one draw far off
                // moves it, so it has no normal law over seeds (a t-test on it false-alarms on
                // other seeds); the mean it spreads around is judged.
                add(
                    &mut out,
                    &subject,
                    [
                        (Metric::MeanErrorMm, &r.mean_error_mm, Higher),
                        (Metric::WorkspaceMm, &r.workspace_mm, Higher),
                    ],
                );
            }
        }
    }
    // A metric no seed could give (e.g. the bound without depth maps) is not a metric.
    out.retain(|m| m.1.n() > 0);
    out
}

fn round4(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let digits = 4 - v.abs().log10().ceil() as i32;
    let f = 10f64.powi(digits.clamp(0, 12));
    (v * f).round() / f
}

impl Baseline {
    /// A baseline from a summary.
    pub fn from_summary(s: &ScenarioSummary, written_by: &str) -> Baseline {
        Self::from_metrics(&s.name, &s.seeds, &metrics_of(s), written_by)
    }

    /// A baseline of `metrics` (`(key, values, which way worse)`) of scenario `name` measured on
    /// `seeds`.
    pub fn from_metrics(
        name: &str,
        seeds: &[u64],
        metrics: &[(Key, &Stat, Worse)],
        written_by: &str,
    ) -> Baseline {
        let metrics = metrics
            .iter()
            .map(|(key, st, worse)| {
                (
                    key.to_string(),
                    BaseStat {
                        mean: round4(st.mean),
                        sd: round4(st.sd),
                        n: st.n(),
                        worse: *worse,
                        values: st.values.iter().map(|v| v.map(round4)).collect(),
                    },
                )
            })
            .collect();
        Baseline {
            format: BASELINE_FORMAT.into(),
            scenario: name.to_string(),
            seeds: seeds.to_vec(),
            written_by: written_by.into(),
            commit: None,
            metrics,
        }
    }

    /// This baseline with the commit of the git repository holding `dir` (None: not in one, or no
    /// git), `+dirty` when files other than baselines have changes not committed.
    pub fn with_commit_of(mut self, dir: &Path) -> Baseline {
        let git = |args: &[&str]| {
            std::process::Command::new("git")
                .arg("-C")
                .arg(dir)
                .args(args)
                .output()
                .ok()
                .filter(|o| o.status.success())
                .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        };
        self.commit = git(&["rev-parse", "HEAD"]).map(|head| {
            // Changes to baselines are not the code's: a run that rewrites several writes one
            // after the other.
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| {
                s.lines().any(|l| {
                    // "XY path" (a rename, "XY from -> to", always counts).
                    let path = l.get(3..).unwrap_or(l);
                    let baseline = !path.contains(" -> ")
                        && path.ends_with(".json")
                        && path.rsplit('/').nth(1) == Some("baselines");
                    !baseline
                })
            });
            if dirty {
                format!("{head}+dirty")
            } else {
                head
            }
        });
        self
    }

    /// Reads a baseline (None when the file does not exist).
    pub fn load(path: &Path) -> Result<Option<Baseline>, crate::io::IoError> {
        if !path.exists() {
            return Ok(None);
        }
        let b: Baseline = crate::io::read_json(path)?;
        if b.format != BASELINE_FORMAT {
            return Err(crate::io::IoError::field(
                path,
                "format".into(),
                format!("`{}`: expected `{BASELINE_FORMAT}`", b.format),
            ));
        }
        Ok(Some(b))
    }

    /// Writes it: JSON with every metric on one line, sorted, so that its diff reads metric by
    /// metric.
    pub fn save(&self, path: &Path) -> Result<(), crate::io::IoError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| {
                crate::io::IoError::new(dir, format!("cannot create the directory: {e}"))
            })?;
        }
        fn line<T: Serialize + ?Sized>(v: &T) -> String {
            serde_json::to_string(v).expect("a baseline serialises")
        }
        let mut text = String::from("{\n");
        text.push_str(&format!("  \"format\": {},\n", line(&self.format)));
        text.push_str(&format!("  \"scenario\": {},\n", line(&self.scenario)));
        text.push_str(&format!("  \"seeds\": {},\n", line(&self.seeds)));
        text.push_str(&format!("  \"written_by\": {},\n", line(&self.written_by)));
        if let Some(c) = &self.commit {
            text.push_str(&format!("  \"commit\": {},\n", line(c)));
        }
        text.push_str("  \"metrics\": {\n");
        let n = self.metrics.len();
        for (i, (k, m)) in self.metrics.iter().enumerate() {
            text.push_str(&format!(
                "    {}: {}{}\n",
                line(k),
                line(m),
                if i + 1 < n { "," } else { "" }
            ));
        }
        text.push_str("  }\n}\n");
        crate::io::write_atomic(path, text.as_bytes())
    }

    /// The regression checks of a summary against this baseline: one per metric of either; a
    /// metric only one of them has fails (the baseline is out of date: update and review it).
    /// `rewrite` is the command that rewrites it ([`rewrite_command`]), quoted where one must.
    pub fn compare(&self, s: &ScenarioSummary, rewrite: &str) -> Vec<Check> {
        self.compare_metrics(&metrics_of(s), rewrite)
    }

    /// [`Baseline::compare`] on a list of metrics (`(key, values, which way worse)`), each matched
    /// to the baseline's entry by its key's text.
    pub fn compare_metrics(&self, current: &[(Key, &Stat, Worse)], rewrite: &str) -> Vec<Check> {
        let m = current.len().max(self.metrics.len());
        let mut out = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for (key, st, worse) in current {
            let text = key.to_string();
            out.push(match self.metrics.get(&text) {
                Some(b) => regression_check(key.clone(), st, b, *worse, m, rewrite),
                None => missing(key.clone(), "the baseline has no such metric", rewrite),
            });
            seen.insert(text);
        }
        for k in self.metrics.keys().filter(|k| !seen.contains(*k)) {
            out.push(missing(
                Key::parse(k),
                "the run gives no such metric",
                rewrite,
            ));
        }
        out
    }
}

fn missing(key: Key, why: &str, rewrite: &str) -> Check {
    Check {
        kind: Kind::Regression,
        subject: key.subject,
        metric: key.metric,
        value: f64::NAN,
        lo: f64::NAN,
        hi: f64::NAN,
        rule: format!("{why}: the baseline is out of date; run `{rewrite}` and review its diff"),
        verdict: Verdict::Fail,
        note: None,
    }
}

/// The regression check of one metric `key`: `current` against the baseline's `base`, one of `m`
/// in the scenario; `rewrite` is the command that rewrites a stale baseline.
pub fn regression_check(
    key: Key,
    current: &Stat,
    base: &BaseStat,
    worse: Worse,
    m: usize,
    rewrite: &str,
) -> Check {
    let n = current.n();
    if n == 0 {
        return Check {
            kind: Kind::Regression,
            subject: key.subject,
            metric: key.metric,
            value: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
            rule: "the run gives no value where the baseline has one".into(),
            verdict: Verdict::Fail,
            note: None,
        };
    }
    // Two-sided: each direction at half the level.
    let alpha = 0.005 / m.max(1) as f64;
    let t = if base.n > 1 {
        t_quantile(base.n - 1, 1.0 - alpha)
    } else {
        0.0
    };
    // The sampling tolerance, 1 % of the value, and 1e-6 for values that are zero in theory (a
    // truth row's own error) and differ only by rounding.
    let tol = t * base.sd * (1.0 / base.n.max(1) as f64 + 1.0 / n as f64).sqrt()
        + 0.01 * base.mean.abs()
        + 1e-6;
    let cur = current.mean;
    // How much worse than the baseline (negative: better; an estimate is never better, only off).
    let delta = match worse {
        Worse::Higher => cur - base.mean,
        Worse::Lower => base.mean - cur,
        Worse::Away => cur.abs() - base.mean.abs(),
        Worse::Either => (cur - base.mean).abs(),
    };
    // The interval that passes, both sides.
    let (lo, hi) = match worse {
        // Only the distance from zero is judged (a bias of either sign, within |baseline| + tol).
        Worse::Away => (-(base.mean.abs() + tol), base.mean.abs() + tol),
        _ => (base.mean - tol, base.mean + tol),
    };
    Check {
        kind: Kind::Regression,
        subject: key.subject,
        metric: key.metric,
        value: cur,
        lo,
        hi,
        rule: format!(
            "mean {cur:.4} vs baseline {:.4} ({} seeds, sd {:.4}): within {tol:.4} of it ({})",
            base.mean,
            base.n,
            base.sd,
            match worse {
                Worse::Higher => "higher is worse, lower the baseline stale",
                Worse::Lower => "lower is worse, higher the baseline stale",
                Worse::Away => "farther from zero is worse, nearer the baseline stale",
                Worse::Either => "an estimate: off either way is a change",
            }
        ),
        verdict: if delta > tol {
            Verdict::Fail
        } else if delta < -tol {
            Verdict::Improved
        } else {
            Verdict::Pass
        },
        note: (delta < -tol).then(|| {
            format!(
                "improved by {:.4}: the baseline is stale; review the change, then rewrite it with \
                 `{rewrite}`",
                -delta
            )
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finder(dataset: &str) -> Subject {
        Subject::Finder {
            dataset: dataset.into(),
        }
    }

    #[test]
    fn a_file_keyed_by_text_is_matched_by_the_typed_keys_and_what_either_lacks_fails() {
        // A file as the baselines have always been written: keys are `subject :: metric` text.
        let text = r#"{
  "format": "handeye-baseline/1",
  "scenario": "s",
  "seeds": [1, 2, 3],
  "written_by": "hand",
  "metrics": {
    "BallFinder on DS1 :: median_mm": {"mean":1.0,"sd":0.1,"n":3,"worse":"higher","values":[0.9,1.0,1.1]},
    "BallFinder on DS2 :: median_mm": {"mean":1.0,"sd":0.1,"n":3,"worse":"higher","values":[0.9,1.0,1.1]}
  }
}"#;
        let b: Baseline = serde_json::from_str(text).expect("an old file reads");
        let same = Stat::of([0.9, 1.0, 1.1]);
        // Three seeds: t(2, 1 - 0.005/2) = 14.1 sampling standard errors of slack (1.16 here).
        let worse = Stat::of([2.9, 3.0, 3.1]);
        let current = [
            (
                Key::new(finder("DS1"), Metric::MedianMm),
                &same,
                Worse::Higher,
            ),
            (Key::new(finder("DS1"), Metric::P95Mm), &same, Worse::Higher),
        ];
        let checks = b.compare_metrics(&current, "rewrite");
        let got: Vec<(String, Verdict)> = checks
            .iter()
            .map(|c| (format!("{} :: {}", c.subject, c.metric), c.verdict))
            .collect();
        assert_eq!(
            got,
            [
                ("BallFinder on DS1 :: median_mm".to_string(), Verdict::Pass),
                ("BallFinder on DS1 :: p95_mm".to_string(), Verdict::Fail),
                ("BallFinder on DS2 :: median_mm".to_string(), Verdict::Fail),
            ]
        );
        assert!(checks[1].rule.contains("the baseline has no such metric"));
        assert!(checks[2].rule.contains("the run gives no such metric"));
        // The entry the run lacks reads back as a typed key.
        assert_eq!(checks[2].subject, finder("DS2"));
        assert_eq!(checks[2].metric, Metric::MedianMm);
        let worse_run = [(
            Key::new(finder("DS1"), Metric::MedianMm),
            &worse,
            Worse::Higher,
        )];
        assert_eq!(
            b.compare_metrics(&worse_run, "rewrite")[0].verdict,
            Verdict::Fail
        );
    }

    #[test]
    fn a_baseline_is_written_under_its_keys_text() {
        let st = Stat::of([1.0, 2.0]);
        let key = Key::new(
            Subject::Sweep {
                variant: None,
                size: 20,
            },
            Metric::MeanErrorMm,
        );
        let b = Baseline::from_metrics("s", &[1, 2], &[(key, &st, Worse::Higher)], "hand");
        let keys: Vec<&String> = b.metrics.keys().collect();
        assert_eq!(keys, ["sweep: 20 training poses :: mean_error_mm"]);
    }
}
