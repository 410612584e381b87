//! Units that cannot pass silently: joint readings far outside their limits, or measured points at
//! ranges no camera sees, are an error that says which unit the numbers look like, before anything
//! is calibrated (a log in degrees read as radians calibrates to nonsense without a word
//! otherwise; a log in centimetres loses most of its poses as "100 m away").

use super::Observation;
use crate::robot::{ChainId, Joint, JointKind, Robot};

/// How far beyond its limits a reading may lie before it reads as a unit error: a tenth of the
/// joint's range, at least 5 deg (1 cm for a prismatic joint). Encoder offsets and limits kept a
/// little conservative stay inside; a reading in the wrong unit is off by a factor of 57 or 100.
fn slack(j: &Joint) -> f64 {
    let floor = match j.kind {
        JointKind::Revolute => 5f64.to_radians(),
        JointKind::Prismatic => 0.01,
    };
    let range = j.upper - j.lower;
    if range.is_finite() {
        (0.1 * range).max(floor)
    } else {
        floor
    }
}

/// The median range beyond which measured points cannot be a camera's, m.
pub const MAX_MEDIAN_RANGE_M: f64 = 20.0;

/// Where the readings and points came from, for the advice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// A CSV log (`--deg` reads its revolute columns in degrees).
    Csv {
        /// Whether `--deg` was given.
        deg: bool,
    },
    /// A dataset directory, whose `dataset.json` declares its units.
    Dataset,
}

/// Checks the units of `obs` for `robot`: every joint reading within its limits (with
/// [`slack`]), and the measured points' median range at most [`MAX_MEDIAN_RANGE_M`]. The error
/// names the poses and joints at fault and the unit the numbers look like.
pub fn check_units(robot: &Robot, obs: &[Observation], source: Source) -> Result<(), String> {
    let rig = &robot.rig;
    let mut outside = Vec::new();
    let mut fit_as_degrees = true;
    for o in obs {
        for (chain, q) in [(ChainId::Arm(o.arm), &o.q_arm), (ChainId::Head, &o.q_head)] {
            for (j, &v) in rig.readings(chain).iter().zip(q.iter()) {
                if !v.is_finite() {
                    continue;
                }
                let s = slack(j);
                let inside = |x: f64| x >= j.lower - s && x <= j.upper + s;
                if !inside(v) {
                    outside.push(format!(
                        "pose {} {} = {v:.4} (limits {:.4} to {:.4})",
                        o.id, j.name, j.lower, j.upper
                    ));
                    if j.kind != JointKind::Revolute || !inside(v.to_radians()) {
                        fit_as_degrees = false;
                    }
                }
            }
        }
    }
    if !outside.is_empty() {
        let n = outside.len();
        let shown = outside
            .iter()
            .take(3)
            .cloned()
            .collect::<Vec<_>>()
            .join("; ");
        let advice = match (source, fit_as_degrees) {
            (Source::Csv { deg: false }, true) => {
                "they look like degrees: give --deg (a CSV log's joint columns are radians without it)"
                    .to_string()
            }
            (Source::Dataset, true) => {
                "they look like degrees: the dataset's units.angle says otherwise; fix it in dataset.json"
                    .to_string()
            }
            _ => format!(
                "check the readings' unit and the robot file's joint limits ({})",
                robot.origin
            ),
        };
        return Err(format!(
            "{n} joint reading(s) outside the joints' limits by more than a tenth of their range: {shown}{}; {advice}",
            if n > 3 { "; ..." } else { "" }
        ));
    }
    let mut ranges: Vec<f64> = obs
        .iter()
        .filter(|o| o.measured.iter().all(|v| v.is_finite()))
        .map(|o| o.measured.norm())
        .collect();
    if ranges.is_empty() {
        return Ok(());
    }
    ranges.sort_by(f64::total_cmp);
    let median = ranges[ranges.len() / 2];
    if median > MAX_MEDIAN_RANGE_M {
        let plausible = |m: f64| (0.05..=MAX_MEDIAN_RANGE_M).contains(&m);
        let looks = if plausible(median / 100.0) {
            format!(
                "they look like centimetres ({:.3} m as metres)",
                median / 100.0
            )
        } else if plausible(median / 1000.0) {
            format!(
                "they look like millimetres ({:.3} m as metres)",
                median / 1000.0
            )
        } else {
            "no unit makes them a camera's".to_string()
        };
        return Err(format!(
            "the measured points' median range is {median:.1} m, more than any camera here sees ({MAX_MEDIAN_RANGE_M} m): {looks}; the measured x, y, z must be metres in the eye (left camera) frame"
        ));
    }
    Ok(())
}
