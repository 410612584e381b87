//! Fitting one scale of the world to one number of the paper ("fit little, predict much"): the
//! unmodeled-error budget (`world.unmodeled.scale`), or the truth generator's perturbations
//! (`truth.scale`), so that one designated row's median over seeds lands on the paper's value;
//! every other row is then a prediction. Bisection on the logarithm of the scale: with the same
//! seeds every random draw is the same at every scale (common random numbers), so the row's value
//! is a smooth function of the scale.

use super::key::Subject;
use super::run::RunOptions;
use super::suite::run_seeds;
use super::summary::ScenarioSummary;
use super::{Scenario, ScenarioError};
use serde::Serialize;

/// Which scale to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Knob {
    /// `world.unmodeled.scale`: the size of the errors the model does not describe.
    Unmodeled,
    /// `truth.scale`: the size of the true robot's perturbation from its nominal set.
    Truth,
}

/// One evaluation of the fit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Step {
    /// The scale tried.
    pub scale: f64,
    /// The row's median over seeds there, mm.
    pub value_mm: f64,
}

/// The fit's outcome.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fit {
    /// The fitted scale.
    pub scale: f64,
    /// The row's median over seeds at it, mm.
    pub value_mm: f64,
    /// Every evaluation, in order.
    pub steps: Vec<Step>,
}

/// The row's median over seeds in a summary: a table row ([`Subject::Row`], `Exp. 1 / Full (Tbl. 3)
/// / DS1`), a size of the sweep's own curve ([`Subject::Sweep`] without a variant, `sweep: N
/// training poses`), or the sweep's baseline row ([`Subject::SweepBaseline`], `sweep baseline on
/// TEST`); None for any other subject, or one the summary does not have. A row is matched by its
/// text, as a baseline matches it (a label holding ` / ` reads back as other parts, or as
/// [`Subject::Other`], but prints the same).
pub fn row_value(s: &ScenarioSummary, subject: &Subject) -> Option<f64> {
    let text = subject.to_string();
    if let Some(r) = s
        .rows
        .iter()
        .find(|r| super::summary::row_subject(r).to_string() == text)
    {
        return Some(r.mean_error_mm.median);
    }
    match subject {
        Subject::SweepBaseline { test } => {
            let sw = s.sweep.as_ref().filter(|sw| sw.test == *test)?;
            Some(sw.baseline_mean_error_mm.median)
        }
        Subject::Sweep {
            variant: None,
            size,
        } => s
            .sweep
            .as_ref()?
            .rows
            .iter()
            .find(|r| r.train_size == *size)
            .map(|r| r.mean_error_mm.median),
        _ => None,
    }
}

/// The forms `--row` takes, as its errors name them.
pub const ROW_FORMS: &str =
    "`experiment / label / test` (`/ arm` after it on a robot with several), \
     `sweep: N training poses` or `sweep baseline on TEST`";

/// `--row`'s subject: one [`row_value`] can read (any text of ` / `-separated parts counts as a
/// row: it is matched by its text), or an error naming the forms.
pub fn fit_subject(text: &str) -> Result<Subject, String> {
    let subject = Subject::parse(text);
    match subject {
        Subject::Row { .. }
        | Subject::SweepBaseline { .. }
        | Subject::Sweep { variant: None, .. } => Ok(subject),
        Subject::Other(_) if text.contains(" / ") => Ok(subject),
        _ => Err(format!("`{text}` is not a row: give one as {ROW_FORMS}")),
    }
}

/// The scenario with the knob at `scale` (replacing the file's).
pub fn with_scale(sc: &Scenario, knob: Knob, scale: f64) -> Result<Scenario, ScenarioError> {
    let mut file = sc.file.clone();
    match knob {
        Knob::Unmodeled => file.world.unmodeled.scale = scale,
        Knob::Truth => file.truth.scale = scale,
    }
    let s = Scenario::resolve(file, &sc.path)?;
    s.for_seed(sc.seed)
}

/// Fits the knob's scale in `[lo, hi]` so that `subject`'s median over `seeds` is `target_mm`.
#[allow(clippy::too_many_arguments)]
pub fn fit_scale(
    sc: &Scenario,
    knob: Knob,
    subject: &Subject,
    target_mm: f64,
    seeds: &[u64],
    (lo, hi): (f64, f64),
    iterations: usize,
    opts: &RunOptions,
    step: &dyn Fn(&Step),
) -> Result<Fit, String> {
    let eval = |scale: f64| -> Result<Step, String> {
        let s = with_scale(sc, knob, scale).map_err(|e| e.to_string())?;
        let (summary, _) = run_seeds(&s, seeds, opts, false).map_err(|e| e.to_string())?;
        let value_mm = row_value(&summary, subject).ok_or_else(|| {
            format!(
                "no row `{subject}`: give a row as {ROW_FORMS}; the rows are: {}",
                summary
                    .rows
                    .iter()
                    .map(|r| super::summary::row_subject(r).to_string())
                    .collect::<Vec<_>>()
                    .join("; ")
            )
        })?;
        let st = Step { scale, value_mm };
        step(&st);
        Ok(st)
    };
    if !(lo > 0.0 && hi > lo && lo.is_finite() && hi.is_finite()) {
        return Err(format!("the bracket [{lo}, {hi}] must be 0 < lo < hi"));
    }
    let mut steps = vec![eval(lo)?, eval(hi)?];
    let (mut a, mut b) = (steps[0], steps[1]);
    let increasing = b.value_mm > a.value_mm;
    let below = |s: &Step| (s.value_mm < target_mm) == increasing;
    if below(&a) == below(&b) {
        return Err(format!(
            "`{subject}` is {:.3} mm at scale {lo} and {:.3} mm at {hi}: {target_mm} mm is not \
             between them; widen the bracket (--lo, --hi)",
            a.value_mm, b.value_mm
        ));
    }
    for _ in 0..iterations {
        let m = (a.scale * b.scale).sqrt();
        let s = eval(m)?;
        steps.push(s);
        if below(&s) {
            a = s;
        } else {
            b = s;
        }
    }
    // The closer end of the final bracket.
    let best = if (a.value_mm - target_mm).abs() <= (b.value_mm - target_mm).abs() {
        a
    } else {
        b
    };
    Ok(Fit {
        scale: best.scale,
        value_mm: best.value_mm,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_is_given_in_one_of_three_forms() {
        let row = fit_subject("Exp. 1 / Full (Tbl. 3) / DS1").expect("a row");
        assert_eq!(
            row,
            Subject::Row {
                experiment: "Exp. 1".into(),
                label: "Full (Tbl. 3)".into(),
                test: "DS1".into(),
                arm: None
            }
        );
        let arm = fit_subject("Full / Full / held_out_1 / left").expect("a row with its arm");
        assert!(matches!(arm, Subject::Row { arm: Some(a), .. } if a == "left"));
        assert_eq!(
            fit_subject("sweep: 20 training poses"),
            Ok(Subject::Sweep {
                variant: None,
                size: 20
            })
        );
        assert_eq!(
            fit_subject("sweep baseline on novel"),
            Ok(Subject::SweepBaseline {
                test: "novel".into()
            })
        );
        // A label holding ` / ` is a row too, matched by its text.
        let five = fit_subject("Exp / a / b / DS1 / left").expect("a row by its text");
        assert_eq!(five.to_string(), "Exp / a / b / DS1 / left");
        for not_a_row in [
            "BallFinder on DS1",
            "sweep planned: 20 training poses",
            "NEES of Exp. 1",
            "Exp. 1",
        ] {
            let e = fit_subject(not_a_row).expect_err(not_a_row);
            assert!(e.contains("experiment / label / test"), "{e}");
        }
    }
}
