//! The expectations a scenario's results are judged by, of three kinds, each a statistical test
//! whose derivation is written here and printed beside its result:
//!
//! - **paper plausibility**: the paper's value is one draw of the real world, so if the simulated
//!   world is the paper's, it lies inside the seeds' 99 % prediction interval for one more draw,
//!   `mean +- t(n-1, 0.995) sd sqrt(1 + 1/n)`. No hand-picked band.
//! - **theory**: bounds that follow from the statistics of the estimators, one-sided at 99.9 %
//!   over the seeds' standard error: a least-squares fit's held-out error over the floor
//!   (`sqrt(1 + p / (N - p - 1))`), a finder unbiased along the ray and no better than the
//!   Cramer-Rao bound, a calibration whose NEES follows its chi-square law.
//! - **regression**: every metric against the committed baseline of the same scenario
//!   ([`super::baseline`]): worse than the baseline's mean by more than its sampling tolerance
//!   fails, and so does better by more (the baseline is stale: an unexplained improvement is as
//!   suspect as a regression, and is reviewed and rewritten).
//!
//! Each check's [`Verdict`] is pass, improved, fail or not judged; only pass lets a run through.

pub use super::baseline::regression_check;
use super::baseline::Baseline;
pub use super::key::{Key, Metric, Subject};
pub use super::stats::{chi2_quantile, t_quantile};
pub use super::summary::row_subject;
use super::summary::{ScenarioSummary, Stat};
pub(crate) use super::verdict::not_judged;
pub use super::verdict::{Check, Kind, Verdict};
use super::{Expect, Scenario, TheoryCheck};

/// The paper-plausibility check of a paper value against per-seed values.
fn paper_check(subject: Subject, metric: Metric, paper: f64, s: &Stat) -> Check {
    paper_check_of(subject, metric, paper, s.mean, s.sd, s.n(), "")
}

/// The paper-plausibility check of a paper value that is one draw, against draws whose mean is
/// `mean` and standard deviation `sd`, estimated from `n` independent seeds.
fn paper_check_of(
    subject: Subject,
    metric: Metric,
    paper: f64,
    mean: f64,
    sd: f64,
    n: usize,
    what: &str,
) -> Check {
    if n < 2 {
        return not_judged(
            Kind::Paper,
            subject,
            metric,
            "one seed: a prediction interval needs at least 2",
        );
    }
    let half = t_quantile(n - 1, 0.995) * sd * (1.0 + 1.0 / n as f64).sqrt();
    let (lo, hi) = (mean - half, mean + half);
    let s = Stat {
        values: Vec::new(),
        median: mean,
        lo,
        hi,
        mean,
        sd,
    };
    Check {
        kind: Kind::Paper,
        subject,
        metric,
        value: paper,
        lo,
        hi,
        rule: format!(
            "paper {paper:.2} in the 99 % prediction interval {lo:.2}-{hi:.2} of {n} seeds{what} (mean {:.2}, sd {:.2})",
            s.mean, s.sd
        ),
        verdict: Verdict::of(paper >= lo && paper <= hi),
        note: None,
    }
}

/// A one-sided bound on a mean over seeds: `mean <= bound + t sd / sqrt(n)` (or `>=`).
fn mean_bound(
    subject: Subject,
    metric: Metric,
    s: &Stat,
    bound: f64,
    upper: bool,
    why: &str,
) -> Check {
    let n = s.n();
    if n < 2 {
        return not_judged(Kind::Theory, subject, metric, "one seed: no standard error");
    }
    let slack = t_quantile(n - 1, 0.999) * s.se();
    let (lo, hi, pass) = if upper {
        (f64::NEG_INFINITY, bound + slack, s.mean <= bound + slack)
    } else {
        (bound - slack, f64::INFINITY, s.mean >= bound - slack)
    };
    Check {
        kind: Kind::Theory,
        subject,
        metric,
        value: s.mean,
        lo,
        hi,
        rule: format!(
            "mean {:.4} {} {why} {bound:.4} {} {slack:.4} (t(n-1, 0.999) standard errors of {n} seeds)",
            s.mean,
            if upper { "<=" } else { ">=" },
            if upper { "+" } else { "-" }
        ),
        verdict: Verdict::of(pass),
        note: None,
    }
}

/// Every expectation of a scenario's summary: the rows' and sweep's paper and floor-bound checks,
/// the scenario's theory checks, and the regression against `baseline` (None: no baseline, said
/// as one skipped check).
pub fn judge(sc: &Scenario, s: &ScenarioSummary, baseline: Option<&Baseline>) -> Vec<Check> {
    let mut out = Vec::new();
    row_checks(sc, s, &mut out);
    sweep_paper_checks(sc, s, &mut out);
    if let (Some(sw), Some(spec)) = (&s.sweep, &sc.file.sweep) {
        if spec.expect.contains(&Expect::PlannedVsRandom) {
            out.extend(planned_checks(sw, spec));
        }
    }
    for t in &sc.file.theory {
        match t {
            TheoryCheck::Finder => finder_checks(s, &mut out),
            TheoryCheck::NoWrongBall => wrong_ball_checks(sc, s, &mut out),
            TheoryCheck::Nees => {
                for (exp, n) in &s.nees {
                    out.push(nees_check(
                        Subject::Calibration {
                            experiment: exp.clone(),
                        },
                        n,
                    ));
                }
                if s.nees.is_empty() {
                    out.push(not_judged(
                        Kind::Theory,
                        Subject::Calibrations,
                        Metric::NeesTest,
                        "the truth is not in the model class here (unmodeled errors, or a prior)",
                    ));
                }
            }
        }
    }
    let rewrite = super::baseline::rewrite_command(&sc.path);
    match baseline {
        Some(b) => out.extend(b.compare(s, &rewrite)),
        None => out.push(not_judged(
            Kind::Regression,
            Subject::Scenario(s.name.clone()),
            Metric::Baseline,
            &format!("no baseline file: write one with `{rewrite}`"),
        )),
    }
    out
}

/// The rows' checks, in the order of the file's rows: paper, no worse than another row, the
/// floor bound.
fn row_checks(sc: &Scenario, s: &ScenarioSummary, out: &mut Vec<Check>) {
    let specs: Vec<&super::RowSpec> = sc
        .file
        .experiments
        .iter()
        .flat_map(|e| e.rows.iter())
        .collect();
    for (row, spec) in s.rows.iter().zip(specs) {
        let subject = row_subject(row);
        for x in &spec.expect {
            match x {
                Expect::Paper => match row.paper_mm {
                    Some(p) => out.push(paper_check(
                        subject.clone(),
                        Metric::MeanErrorMm,
                        p,
                        &row.mean_error_mm,
                    )),
                    None => out.push(not_judged(
                        Kind::Paper,
                        subject.clone(),
                        Metric::MeanErrorMm,
                        "the row has no paper_mm to judge",
                    )),
                },
                // A sweep's expectation: nothing to judge on a row.
                Expect::PlannedVsRandom => {}
                Expect::NoWorseThan => {
                    let other = spec.compare_with.as_deref().and_then(|e| {
                        s.rows
                            .iter()
                            .find(|o| o.experiment == e && o.test == row.test && o.arm == row.arm)
                    });
                    match other {
                        Some(o) => out.push(ratio_no_worse(
                            subject.clone(),
                            Metric::WorkspaceOverCompared,
                            &row.workspace_mm,
                            &o.workspace_mm,
                            &format!("no worse than {} on the held-out workspace", o.experiment),
                        )),
                        None => out.push(Check {
                            verdict: Verdict::Fail,
                            ..not_judged(
                                Kind::Theory,
                                subject.clone(),
                                Metric::WorkspaceOverCompared,
                                "no row of `compare_with` with the same test set and arm",
                            )
                        }),
                    }
                }
                Expect::FloorBound => match (&row.floor_ratio, row.floor_ratio_expected) {
                    (Some(r), Some(e)) => out.push(mean_bound(
                        subject.clone(),
                        Metric::HeldOutOverFloor,
                        r,
                        e,
                        true,
                        "sqrt(1 + p/(N-p-1)) =",
                    )),
                    _ => out.push(not_judged(
                        Kind::Theory,
                        subject.clone(),
                        Metric::HeldOutOverFloor,
                        "no ratio (too few training rows)",
                    )),
                },
            }
        }
    }
}

/// The sweep's paper checks: its baseline row, and each size the paper gives.
fn sweep_paper_checks(sc: &Scenario, s: &ScenarioSummary, out: &mut Vec<Check>) {
    if let (Some(sw), Some(spec)) = (&s.sweep, &sc.file.sweep) {
        if spec.expect.contains(&Expect::Paper) {
            let subject = Subject::SweepBaseline {
                test: sw.test.clone(),
            };
            match sw.baseline_paper_mm {
                Some(p) => out.push(paper_check(
                    subject,
                    Metric::MeanErrorMm,
                    p,
                    &sw.baseline_mean_error_mm,
                )),
                None => out.push(not_judged(
                    Kind::Paper,
                    subject,
                    Metric::MeanErrorMm,
                    "the sweep has no baseline_paper_mm to judge",
                )),
            }
            // The paper drew one training set per size: its value is one draw, whose spread is
            // the draws' within a seed plus the seeds' between them.
            for r in &sw.rows {
                if let Some(p) = r.paper_mm {
                    let within: f64 = r
                        .draw_std_mm
                        .values
                        .iter()
                        .flatten()
                        .map(|v| v * v)
                        .sum::<f64>()
                        / r.draw_std_mm.n().max(1) as f64;
                    let sd = (within + r.mean_error_mm.sd.powi(2)).sqrt();
                    out.push(paper_check_of(
                        Subject::Sweep {
                            variant: None,
                            size: r.train_size,
                        },
                        Metric::MeanErrorMm,
                        p,
                        r.mean_error_mm.mean,
                        sd,
                        r.mean_error_mm.n(),
                        &format!(" x {} draws, one draw", r.trials),
                    ));
                }
            }
        }
    }
}

/// The finder against its theory on each dataset: unbiased along the ray, at its bound.
fn finder_checks(s: &ScenarioSummary, out: &mut Vec<Check>) {
    for (name, d) in &s.detection {
        let subject = Subject::Finder {
            dataset: name.clone(),
        };
        out.push(bias_check(subject.clone(), d));
        if d.bound_ratio.n() == 0 {
            out.push(not_judged(
                Kind::Theory,
                subject,
                Metric::ErrorOverBound,
                "no closed-form bound: the rendered head's depth noise is the matcher's, \
                 not a model's (stereo.model: matcher)",
            ));
            continue;
        }
        out.push(mean_bound(
            subject,
            Metric::ErrorOverBound,
            &d.bound_ratio,
            1.0,
            false,
            "at the least-squares bound of the true noise (no unbiased fit beats it):",
        ));
    }
}

/// No wrong ball, by design, on each dataset a finder that can answer "ambiguous" measured.
fn wrong_ball_checks(sc: &Scenario, s: &ScenarioSummary, out: &mut Vec<Check>) {
    for (name, d) in &s.detection {
        let paper = sc.finder_of(name).preset == crate::detect::Preset::Paper;
        // The expectation is about a finder that can answer "ambiguous": the paper's
        // always answers, so its datasets are not its subject.
        if paper {
            continue;
        }
        let Some(w) = d.wrong_ball_fraction.as_ref() else {
            out.push(not_judged(
                Kind::Theory,
                Subject::Finder {
                    dataset: name.clone(),
                },
                Metric::WrongBall,
                "no distractor in view to be wrong about",
            ));
            continue;
        };
        let found: f64 = d
            .found_fraction
            .values
            .iter()
            .zip(&d.frames.values)
            .map(|(f, n)| f.unwrap_or(0.0) * n.unwrap_or(0.0))
            .sum();
        let wrong: f64 = w
            .values
            .iter()
            .zip(d.found_fraction.values.iter().zip(&d.frames.values))
            .map(|(w, (f, n))| w.unwrap_or(0.0) * f.unwrap_or(0.0) * n.unwrap_or(0.0))
            .sum();
        out.push(Check {
            kind: Kind::Theory,
            subject: Subject::Finder {
                dataset: name.clone(),
            },
            metric: Metric::WrongBall,
            value: wrong.round(),
            lo: 0.0,
            hi: 0.0,
            rule: format!(
                "by design, ambiguity instead of a wrong ball: {:.0} of {:.0} found centres nearer the distractor than the fixture",
                wrong.round(),
                found.round()
            ),
            verdict: Verdict::of(wrong.round() == 0.0),
            note: None,
        });
    }
}

/// The finder is unbiased along the ray to first order: the seeds' mean bias within
/// t(n-1, 0.9995) standard errors (two-sided 99.9 %) plus the second-order bias scale
/// `sigma_z^2 / r` of a nonlinear least-squares fit.
fn bias_check(subject: Subject, d: &super::summary::FinderSummary) -> Check {
    let s = &d.bias_along_mm;
    let n = s.n();
    if n < 2 {
        return not_judged(Kind::Theory, subject, Metric::BiasAlongRay, "one seed");
    }
    let second = d.second_order_mm.mean;
    let slack = t_quantile(n - 1, 0.9995) * s.se();
    let half = slack + second;
    Check {
        kind: Kind::Theory,
        subject,
        metric: Metric::BiasAlongRay,
        value: s.mean,
        lo: -half,
        hi: half,
        rule: format!(
            "unbiased to first order: mean {:.4} mm within +-({slack:.4} + {second:.4}) mm (t(n-1, 0.9995) standard errors of {n} seeds, plus sigma_z^2 / r)",
            s.mean
        ),
        verdict: Verdict::of(s.mean.abs() <= half),
        note: None,
    }
}

/// The NEES summed over seeds inside its two-sided 99.9 % chi-square interval.
fn nees_check(subject: Subject, n: &super::summary::NeesSummary) -> Check {
    let total: f64 = n.value.values.iter().flatten().sum();
    let dof: usize = n
        .value
        .values
        .iter()
        .zip(&n.dof)
        .filter(|(v, _)| v.is_some())
        .map(|(_, d)| *d)
        .sum();
    if dof == 0 {
        return not_judged(
            Kind::Theory,
            subject,
            Metric::NeesTest,
            "no degrees of freedom",
        );
    }
    let (lo, hi) = (chi2_quantile(dof, 0.0005), chi2_quantile(dof, 0.9995));
    Check {
        kind: Kind::Theory,
        subject,
        metric: Metric::NeesTest,
        value: total,
        lo,
        hi,
        rule: format!(
            "consistent: the NEES summed over {} seeds, {total:.1}, in the 99.9 % chi-square interval {lo:.1}-{hi:.1} of {dof} degrees of freedom (ratio {:.2})",
            n.value.n(),
            total / dof as f64
        ),
        verdict: Verdict::of(total >= lo && total <= hi),
        note: None,
    }
}

/// Over the seeds where both have a value, `f(a, b)`'s mean, `t(n-1, 0.99)` standard errors of it,
/// and the number of seeds; None below 2 seeds.
fn paired(a: &Stat, b: &Stat, f: impl Fn(f64, f64) -> f64) -> Option<(f64, f64, usize)> {
    let d: Vec<f64> = a
        .values
        .iter()
        .zip(&b.values)
        .filter_map(|(x, y)| Some(f((*x)?, (*y)?)))
        .filter(|v| v.is_finite())
        .collect();
    let n = d.len();
    if n < 2 {
        return None;
    }
    let m = d.iter().sum::<f64>() / n as f64;
    let sd = (d.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    Some((m, t_quantile(n - 1, 0.99) * sd / (n as f64).sqrt(), n))
}

/// `a` no worse than `b`, paired over seeds: the mean of `a - b` at most `t(n-1, 0.99)` standard
/// errors plus 1 % of `b`'s mean.
fn paired_no_worse(subject: Subject, metric: Metric, a: &Stat, b: &Stat, what: &str) -> Check {
    let Some((m, t_se, n)) = paired(a, b, |x, y| x - y) else {
        return not_judged(Kind::Theory, subject, metric, "one seed: no standard error");
    };
    let slack = t_se + 0.01 * b.mean;
    theory_at_most(
        subject,
        metric,
        m,
        slack,
        format!(
            "{what}: paired mean difference {m:+.3} mm <= {slack:.3} mm (t(n-1, 0.99) standard errors of {n} seeds, plus 1 % of {:.2} mm)",
            b.mean
        ),
    )
}

/// A theory check that `value` is at most `hi`, as `rule` says.
fn theory_at_most(subject: Subject, metric: Metric, value: f64, hi: f64, rule: String) -> Check {
    Check {
        kind: Kind::Theory,
        subject,
        metric,
        value,
        lo: f64::NEG_INFINITY,
        hi,
        rule,
        verdict: Verdict::of(value <= hi),
        note: None,
    }
}

/// `a` no worse than `b` relative to it, paired over seeds: the mean of `ln(a / b)` at most
/// `t(n-1, 0.99)` standard errors plus `ln(1.01)`. Scale-free: a seed whose world makes both
/// errors large weighs no more than one whose world makes them small, so a change that worsens
/// every seed by the same fraction stands out against the seeds' spread.
fn ratio_no_worse(subject: Subject, metric: Metric, a: &Stat, b: &Stat, what: &str) -> Check {
    ratio_at_most(subject, metric, a, b, 1.01, |ratio, hi, n| {
        format!(
            "{what}: paired geometric mean ratio {ratio:.4} <= {hi:.4} (exp of t(n-1, 0.99) standard errors of {n} seeds' log ratios, plus 1 %)"
        )
    })
}

/// `a` at most `factor` times `b`, paired over seeds: the mean of `ln(a / b)` at most
/// `ln(factor)` plus `t(n-1, 0.99)` standard errors. The value shown is the geometric mean ratio,
/// the bound its `exp`; `rule(ratio, bound, seeds)` words the check. Not judged with one seed.
fn ratio_at_most(
    subject: Subject,
    metric: Metric,
    a: &Stat,
    b: &Stat,
    factor: f64,
    rule: impl FnOnce(f64, f64, usize) -> String,
) -> Check {
    // A non-positive error has no logarithm: NaN, left out like a missing seed.
    let Some((m, t_se, n)) = paired(a, b, |x, y| (x / y).ln()) else {
        return not_judged(Kind::Theory, subject, metric, "one seed: no standard error");
    };
    let slack = t_se + factor.ln();
    Check {
        kind: Kind::Theory,
        subject,
        metric,
        value: m.exp(),
        lo: 0.0,
        hi: slack.exp(),
        rule: rule(m.exp(), slack.exp(), n),
        verdict: Verdict::of(m <= slack),
        note: None,
    }
}

/// The `planned_vs_random` checks of a sweep (see [`Expect::PlannedVsRandom`]).
fn planned_checks(sw: &super::summary::SweepSummary, spec: &super::SweepSpec) -> Vec<Check> {
    let mut out = Vec::new();
    let planned: Vec<&(String, Vec<super::summary::SweepRowSummary>)> = sw
        .variants
        .iter()
        .filter(|(name, _)| {
            spec.variants
                .iter()
                .any(|v| &v.name == name && v.planned.is_some())
        })
        .collect();
    for (name, rows) in planned {
        for (r, p) in sw.rows.iter().zip(rows) {
            out.push(paired_no_worse(
                Subject::PlannedAt {
                    variant: name.clone(),
                    size: r.train_size,
                },
                Metric::PlannedMinusRandom,
                &p.mean_error_mm,
                &r.mean_error_mm,
                "the planned set no worse than random draws",
            ));
        }
        let at = |rows: &[super::summary::SweepRowSummary], k: usize| {
            rows.iter()
                .find(|r| r.train_size == k)
                .map(|r| r.mean_error_mm.clone())
        };
        let subject = Subject::PlannedVsRandom {
            variant: name.clone(),
            planned: 20,
            random: 60,
        };
        let metric = Metric::PlannedOverRandom;
        let (Some(p20), Some(r60)) = (at(rows, 20), at(&sw.rows, 60)) else {
            out.push(not_judged(
                Kind::Theory,
                subject,
                metric,
                "the sweep has no 20 planned or no 60 random poses",
            ));
            continue;
        };
        // The log ratio: the level a seed's world sets (its test poses, its error budget) cancels,
        // as it would not in a difference against 1.1 x random.
        out.push(ratio_at_most(subject, metric, &p20, &r60, 1.1, |ratio, hi, n| {
            format!(
                "20 planned poses within 10 % of 60 random: paired geometric mean ratio {ratio:.4} <= {hi:.4} (1.1 times exp of t(n-1, 0.99) standard errors of {n} seeds' log ratios; means {:.3} and {:.3} mm)",
                p20.mean, r60.mean
            )
        }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stat(v: &[f64]) -> Stat {
        Stat::of(v.iter().copied())
    }

    /// The ratio check passes on equal errors, fails on errors 5 % worse on every seed even when
    /// the seeds' levels differ thirtyfold (where a difference in mm would drown in that spread),
    /// and is not judged with one seed.
    #[test]
    fn the_ratio_check_sees_a_fraction_through_the_seeds_spread() {
        let b = [5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 10.0, 20.0];
        let wobble = [1.002, 0.998, 1.001, 0.999, 1.003, 0.997, 1.0, 1.001];
        let same: Vec<f64> = b.iter().zip(&wobble).map(|(x, w)| x * w).collect();
        let worse: Vec<f64> = same.iter().map(|x| x * 1.05).collect();
        let (s, m) = (|| Subject::Other("s".into()), || Metric::Other("m".into()));
        let c = ratio_no_worse(s(), m(), &stat(&same), &stat(&b), "w");
        assert!(c.passed() && (c.value - 1.0).abs() < 0.01, "{c:?}");
        let c = ratio_no_worse(s(), m(), &stat(&worse), &stat(&b), "w");
        assert!(c.failed() && (c.value - 1.05).abs() < 0.01, "{c:?}");
        // The same 5 % as millimetres, paired: the difference's spread hides it.
        let d = paired_no_worse(s(), m(), &stat(&worse), &stat(&b), "w");
        assert!(d.passed(), "{d:?}");
        let c = ratio_no_worse(s(), m(), &stat(&[1.0]), &stat(&[1.0]), "w");
        assert!(c.unjudged() && !c.failed() && c.note.is_some());
    }
}
