//! A scenario over several world seeds. One seed is one draw of the world; every number the suite
//! reports is a per-seed value, and its seeds give the median, the spread and the standard error
//! of the mean that the expectations are judged by.

use super::key::Subject;
use super::record::{Evaluated, SeedReport};
pub use super::stats::{quantile, spread_name, Stat, QUANTILE_SPREAD_FROM};
use serde::Serialize;
use std::collections::BTreeMap;

/// A table row over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct RowSummary {
    /// The experiment's name.
    pub experiment: String,
    /// The table's label.
    pub label: String,
    /// What it evaluates (as on the first seed; the same on every seed).
    pub evaluated: Evaluated,
    /// The test dataset.
    pub test: String,
    /// Poses evaluated.
    pub poses: Stat,
    /// The paper's metric: mean distance measured - predicted, mm.
    pub mean_error_mm: Stat,
    /// The truth: the same for the test day's true parameters, mm.
    pub floor_mm: Stat,
    /// The truth: predicted against the true ball on held-out poses, mm.
    pub workspace_mm: Stat,
    /// The truth: the same for the true parameters, mm.
    pub workspace_floor_mm: Stat,
    /// The truth: predicted against the true ball in the body frame, mm.
    pub workspace_body_mm: Stat,
    /// The truth: RMS error of the DH lengths, mm.
    pub length_error_mm: Stat,
    /// The estimated stereo baseline error, for rows whose calibration freed it.
    pub stereo_baseline_error: Option<Stat>,
    /// The arm the row evaluates, when it names one.
    pub arm: Option<String>,
    /// The head's free angles' mean standard deviation, deg, for result rows that freed them.
    pub head_sd_deg: Option<Stat>,
    /// Held-out whitened error over the floor's, for rows that ask for the theory check.
    pub floor_ratio: Option<Stat>,
    /// What theory expects of it (the mean over seeds of sqrt(1 + p / (N - p - 1))).
    pub floor_ratio_expected: Option<f64>,
    /// For a result row: the model error its calibration estimated, mm per axis.
    pub model_error_mm: Option<Stat>,
    /// The paper's value, mm.
    pub paper_mm: Option<f64>,
}

/// The BallFinder on one dataset over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct FinderSummary {
    /// Frames per seed.
    pub frames: Stat,
    /// Fraction of frames with a ball found.
    pub found_fraction: Stat,
    /// Frames not found, by reason, summed over seeds.
    pub not_found: BTreeMap<crate::detect::Missed, usize>,
    /// The truth: median distance from the ball the depth map shows, mm.
    pub median_mm: Stat,
    /// The truth: its 95th percentile, mm.
    pub p95_mm: Stat,
    /// The truth: median error along the view ray, mm.
    pub bias_along_mm: Stat,
    /// The truth: robust standard deviation of that error over frames, mm.
    pub sd_along_mm: Stat,
    /// The truth: the median error across the ray, mm.
    pub bias_across_mm: Stat,
    /// The truth: error over the bound (1 = at the bound).
    pub bound_ratio: Stat,
    /// The truth: error over the finder's own reported covariance (1 = honest).
    pub reported_ratio: Stat,
    /// The truth: fraction of found centres more than 10 bound standard deviations off.
    pub gross_fraction: Stat,
    /// The truth: median distance from the true centre (stereo head's calibration error
    /// included), mm.
    pub median_total_mm: Stat,
    /// The truth: the known-radius fit's second-order bias scale, `sigma_z^2 / r`, mm.
    pub second_order_mm: Stat,
    /// The truth: where the world has a distractor, the fraction of found centres nearer it.
    pub wrong_ball_fraction: Option<Stat>,
}

/// A calibration's consistency over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct NeesSummary {
    /// Per seed NEES.
    pub value: Stat,
    /// Per seed degrees of freedom.
    pub dof: Vec<usize>,
}

/// One training-set size over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRowSummary {
    /// Training poses per draw.
    pub train_size: usize,
    /// Draws per seed.
    pub trials: usize,
    /// Per seed, the mean over draws of the held-out error, mm.
    pub mean_error_mm: Stat,
    /// Per seed, the standard deviation over draws, mm.
    pub draw_std_mm: Stat,
    /// The truth: per seed, the mean workspace error, mm.
    pub workspace_mm: Stat,
    /// The paper's value, mm.
    pub paper_mm: Option<f64>,
}

/// A sweep over seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SweepSummary {
    /// The start set's held-out error, mm.
    pub baseline_mean_error_mm: Stat,
    /// The truth: its workspace error, mm.
    pub baseline_workspace_mm: Stat,
    /// The paper's baseline, mm.
    pub baseline_paper_mm: Option<f64>,
    /// The title (default `Table 6`).
    pub title: Option<String>,
    /// The sweep's own curve's name.
    pub curve: String,
    /// See the spec's `asymptote_within`.
    pub asymptote_within: Option<f64>,
    /// The pool and the test set.
    pub pool: String,
    /// See `pool`.
    pub test: String,
    /// Per size.
    pub rows: Vec<SweepRowSummary>,
    /// The same draws with other calibration settings: (name, per size).
    pub variants: Vec<(String, Vec<SweepRowSummary>)>,
}

/// A scenario's results over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioSummary {
    /// The scenario's name.
    pub name: String,
    /// Its file.
    pub path: String,
    /// The world seeds.
    pub seeds: Vec<u64>,
    /// Why these seeds (from the file).
    pub seeds_why: Option<String>,
    /// Every row, in file order.
    pub rows: Vec<RowSummary>,
    /// The BallFinder per dataset.
    pub detection: BTreeMap<String, FinderSummary>,
    /// NEES per experiment, where the truth is in the model class.
    pub nees: BTreeMap<String, NeesSummary>,
    /// The sweep.
    pub sweep: Option<SweepSummary>,
    /// Every expectation checked.
    pub checks: Vec<super::verdict::Check>,
    /// Wall time of all seeds, s.
    pub wall_time_s: f64,
    /// The per-seed reports.
    #[serde(skip)]
    pub per_seed: Vec<SeedReport>,
}

impl ScenarioSummary {
    /// Whether every expectation was judged and holds.
    pub fn pass(&self) -> bool {
        self.checks.iter().all(|c| c.passed())
    }
}

/// A sweep's rows over seeds: its own (`variant` None) or a variant's; `first` the first seed's.
fn sweep_rows(
    reports: &[SeedReport],
    variant: Option<usize>,
    first: &[super::record::SweepRow],
) -> Vec<SweepRowSummary> {
    let rows_of = |r: &SeedReport| -> Option<Vec<super::record::SweepRow>> {
        let s = r.sweep.as_ref()?;
        match variant {
            None => Some(s.rows.clone()),
            Some(v) => s.variants.get(v).map(|x| x.rows.clone()),
        }
    };
    let per: Vec<Option<Vec<super::record::SweepRow>>> = reports.iter().map(rows_of).collect();
    first
        .iter()
        .enumerate()
        .map(|(i, w0)| {
            let at = |f: &dyn Fn(&super::record::SweepRow) -> f64| {
                Stat::of(per.iter().map(|rows| {
                    rows.as_ref()
                        .and_then(|r| r.get(i))
                        .map(f)
                        .unwrap_or(f64::NAN)
                }))
            };
            SweepRowSummary {
                train_size: w0.train_size,
                trials: w0.trials,
                mean_error_mm: at(&|x| x.mean_error_mm),
                draw_std_mm: at(&|x| x.std_mm),
                workspace_mm: at(&|x| x.workspace_mm),
                paper_mm: w0.paper_mm,
            }
        })
        .collect()
}

/// A value over the seeds' reports (NaN where a seed has none).
fn over_seeds(reports: &[SeedReport], f: &dyn Fn(&SeedReport) -> Option<f64>) -> Stat {
    Stat::of(reports.iter().map(|r| f(r).unwrap_or(f64::NAN)))
}

/// The summary of per-seed reports of one scenario (in seed order, each with the same rows).
pub fn summarize(
    name: &str,
    path: &str,
    seeds_why: Option<String>,
    reports: Vec<SeedReport>,
    wall_time_s: f64,
) -> ScenarioSummary {
    let stat = |f: &dyn Fn(&SeedReport) -> Option<f64>| over_seeds(&reports, f);
    let first = &reports[0];
    let rows = first
        .rows
        .iter()
        .enumerate()
        .map(|(i, r0)| row_summary(&reports, i, r0))
        .collect();
    let detection = first
        .detection
        .keys()
        .map(|k| (k.clone(), finder_summary(&reports, k)))
        .collect();
    let nees = first
        .experiments
        .iter()
        .filter(|(_, o)| o.nees.is_some())
        .map(|(k, _)| {
            let get = |r: &SeedReport| r.experiments.get(k).and_then(|o| o.nees);
            (
                k.clone(),
                NeesSummary {
                    value: stat(&|r: &SeedReport| get(r).map(|n| n.value)),
                    dof: reports
                        .iter()
                        .map(|r| get(r).map(|n| n.dof).unwrap_or(0))
                        .collect(),
                },
            )
        })
        .collect();
    let sweep = first.sweep.as_ref().map(|s0| SweepSummary {
        baseline_mean_error_mm: stat(&|r: &SeedReport| {
            r.sweep.as_ref().map(|s| s.baseline_mean_error_mm)
        }),
        baseline_workspace_mm: stat(&|r: &SeedReport| {
            r.sweep.as_ref().map(|s| s.baseline_workspace_mm)
        }),
        baseline_paper_mm: s0.baseline_paper_mm,
        title: s0.title.clone(),
        curve: s0.curve.clone(),
        asymptote_within: s0.asymptote_within,
        pool: s0.pool.clone(),
        test: s0.test.clone(),
        rows: sweep_rows(&reports, None, &s0.rows),
        variants: s0
            .variants
            .iter()
            .enumerate()
            .map(|(v, x)| (x.name.clone(), sweep_rows(&reports, Some(v), &x.rows)))
            .collect(),
    });
    ScenarioSummary {
        name: name.to_string(),
        path: path.to_string(),
        seeds: reports.iter().map(|r| r.seed).collect(),
        seeds_why,
        rows,
        detection,
        nees,
        sweep,
        checks: Vec::new(),
        wall_time_s,
        per_seed: reports,
    }
}

/// Row `i` over the seeds (`r0` its first seed's).
fn row_summary(reports: &[SeedReport], i: usize, r0: &super::record::RowResult) -> RowSummary {
    let stat = |f: &dyn Fn(&SeedReport) -> Option<f64>| over_seeds(reports, f);
    let at =
        |f: &dyn Fn(&super::record::RowResult) -> f64| stat(&|r: &SeedReport| r.rows.get(i).map(f));
    let ratio = r0.floor_ratio.is_some().then(|| {
        stat(&|r: &SeedReport| r.rows.get(i).and_then(|x| x.floor_ratio.map(|f| f.ratio)))
    });
    let expected = r0.floor_ratio.is_some().then(|| {
        stat(&|r: &SeedReport| {
            r.rows
                .get(i)
                .and_then(|x| x.floor_ratio.map(|f| f.expected))
        })
        .mean
    });
    RowSummary {
        experiment: r0.experiment.clone(),
        label: r0.label.clone(),
        evaluated: r0.evaluated.clone(),
        test: r0.test.clone(),
        poses: at(&|x| x.poses as f64),
        mean_error_mm: at(&|x| x.mean_error_mm),
        floor_mm: at(&|x| x.floor_mm),
        workspace_mm: at(&|x| x.workspace_mm),
        workspace_floor_mm: at(&|x| x.workspace_floor_mm),
        workspace_body_mm: at(&|x| x.workspace_body_mm),
        length_error_mm: at(&|x| x.length_error_mm),
        stereo_baseline_error: r0
            .stereo_baseline_error
            .is_some()
            .then(|| stat(&|r: &SeedReport| r.rows.get(i).and_then(|x| x.stereo_baseline_error))),
        arm: r0.arm.clone(),
        head_sd_deg: r0
            .head_sd_deg
            .is_some()
            .then(|| stat(&|r: &SeedReport| r.rows.get(i).and_then(|x| x.head_sd_deg))),
        floor_ratio: ratio,
        floor_ratio_expected: expected,
        model_error_mm: r0
            .model_error_mm
            .is_some()
            .then(|| stat(&|r: &SeedReport| r.rows.get(i).and_then(|x| x.model_error_mm))),
        paper_mm: r0.paper_mm,
    }
}

/// The BallFinder on dataset `k` over the seeds, its reasons for not finding counted over all.
fn finder_summary(reports: &[SeedReport], k: &str) -> FinderSummary {
    let stat = |f: &dyn Fn(&SeedReport) -> Option<f64>| over_seeds(reports, f);
    let d = |f: &dyn Fn(&super::record::DetectionSummary) -> Option<f64>| {
        stat(&|r: &SeedReport| r.detection.get(k).and_then(f))
    };
    let e = |f: &dyn Fn(&super::record::FinderErrors) -> f64| {
        d(&|s: &super::record::DetectionSummary| s.errors.as_ref().map(f))
    };
    let mut not_found = BTreeMap::new();
    for r in reports {
        if let Some(s) = r.detection.get(k) {
            for (why, n) in &s.not_found {
                *not_found.entry(*why).or_default() += n;
            }
        }
    }
    FinderSummary {
        frames: d(&|s| Some(s.frames as f64)),
        found_fraction: d(&|s| Some(s.found as f64 / s.frames.max(1) as f64)),
        not_found,
        median_mm: e(&|x| x.median_mm),
        p95_mm: e(&|x| x.p95_mm),
        bias_along_mm: e(&|x| x.bias_along_mm),
        sd_along_mm: e(&|x| x.sd_along_mm),
        bias_across_mm: e(&|x| x.bias_across_mm),
        bound_ratio: e(&|x| x.bound_ratio),
        reported_ratio: e(&|x| x.reported_ratio),
        gross_fraction: e(&|x| x.gross_fraction),
        median_total_mm: e(&|x| x.median_total_mm),
        second_order_mm: e(&|x| x.second_order_mm),
        wrong_ball_fraction: reports[0].detection[k]
            .errors
            .as_ref()
            .and_then(|x| x.wrong_ball_fraction)
            .map(|_| {
                d(&|s: &super::record::DetectionSummary| {
                    s.errors.as_ref().and_then(|x| x.wrong_ball_fraction)
                })
            }),
    }
}

/// The row's key (`Exp. 1 / Full (Tbl. 3) / DS1`).
pub fn row_subject(row: &RowSummary) -> Subject {
    Subject::Row {
        experiment: row.experiment.clone(),
        label: row.label.clone(),
        test: row.test.clone(),
        arm: row.arm.clone(),
    }
}
