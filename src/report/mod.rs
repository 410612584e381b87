//! Reports: the paper's table layouts, calibration summaries, and (in submodules) plots.

pub mod figures;
#[cfg(feature = "ros")]
pub mod foxglove;
#[cfg(feature = "plots")]
pub mod plots;
#[cfg(feature = "sim")]
pub mod scenario;
#[cfg(feature = "sim")]
pub mod suite;

use crate::calib::{Calibration, ErrorStats};
use crate::robot::{AngleUnit, ChainId, DhField, LengthUnit, Params, Robot};
use std::collections::BTreeMap;
use std::fmt::Write;

/// `shoulder_roll` -> `Shoulder Roll`.
pub fn title_case(name: &str) -> String {
    name.split(['_', ' '])
        .filter(|w| !w.is_empty())
        .map(|w| {
            let mut c = w.chars();
            match c.next() {
                Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
                None => String::new(),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn unit_names(robot: &Robot) -> (&'static str, &'static str) {
    let l = match robot.units.length {
        LengthUnit::M => "m",
        LengthUnit::Cm => "cm",
        LengthUnit::Mm => "mm",
    };
    let a = match robot.units.angle {
        AngleUnit::Rad => "rad",
        AngleUnit::Deg => "deg",
    };
    (l, a)
}

/// The paper's table layout of a parameter set (as Tables 2-5): a column per joint (every arm, then the head),
/// rows theta, d, alpha, a, in the robot file's units. With `std` (slot -> SI standard deviation) a
/// second block gives the standard deviations of the calibrated entries.
pub fn paper_table(robot: &Robot, params: &Params, std: Option<&BTreeMap<usize, f64>>) -> String {
    let rig = &robot.rig;
    let (lu, au) = unit_names(robot);
    let cols: Vec<(ChainId, usize, String)> = rig
        .dh_chains()
        .iter()
        .flat_map(|&c| {
            rig.joints(c)
                .iter()
                .enumerate()
                .map(move |(l, j)| (c, l, title_case(&j.name)))
        })
        .collect();
    let mut s = String::new();
    let _ = write!(s, "| |");
    for (_, _, n) in &cols {
        let _ = write!(s, " {n} |");
    }
    let _ = write!(s, "\n|---|");
    for _ in &cols {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    let row_name = |f: DhField| match f {
        DhField::Theta => format!("theta_j ({au})"),
        DhField::D => format!("d_j ({lu})"),
        DhField::Alpha => format!("alpha_j ({au})"),
        DhField::A => format!("a_j ({lu})"),
    };
    let fmt = |v: f64| {
        let r = (v * 1000.0).round() / 1000.0;
        let r = if r == 0.0 { 0.0 } else { r };
        format!("{r:.3}")
    };
    for f in DhField::ALL {
        let _ = write!(s, "| {} |", row_name(f));
        for (c, l, _) in &cols {
            let k = rig.dh_index(*c, *l, f);
            let _ = write!(s, " {} |", fmt(robot.to_file_units(k, params[k])));
        }
        s.push('\n');
    }
    if let Some(std) = std {
        let _ = write!(s, "| std. dev. |");
        for _ in &cols {
            s.push_str(" |");
        }
        s.push('\n');
        for f in DhField::ALL {
            let any = cols
                .iter()
                .any(|(c, l, _)| std.contains_key(&rig.dh_index(*c, *l, f)));
            if !any {
                continue;
            }
            let _ = write!(s, "| +- {} |", row_name(f));
            for (c, l, _) in &cols {
                let k = rig.dh_index(*c, *l, f);
                match std.get(&k) {
                    Some(v) if v.is_finite() => {
                        let _ = write!(s, " {:.3} |", robot.to_file_units(k, *v));
                    }
                    Some(_) => s.push_str(" inf |"),
                    None => s.push_str(" |"),
                }
            }
            s.push('\n');
        }
    }
    s
}

/// The paper's table layout as JSON: `{"units", "joints", "theta", "d", "alpha", "a", "std"}` with
/// values in the robot file's units; `std` holds the standard deviation of calibrated entries (null
/// elsewhere).
pub fn paper_table_json(
    robot: &Robot,
    params: &Params,
    std: Option<&BTreeMap<usize, f64>>,
) -> serde_json::Value {
    let rig = &robot.rig;
    let (lu, au) = unit_names(robot);
    let cols: Vec<(ChainId, usize)> = rig
        .dh_chains()
        .iter()
        .flat_map(|&c| (0..rig.joints(c).len()).map(move |l| (c, l)))
        .collect();
    let names: Vec<String> = cols
        .iter()
        .map(|(c, l)| rig.joints(*c)[*l].name.clone())
        .collect();
    let mut out = serde_json::json!({
        "units": {"length": lu, "angle": au},
        "joints": names,
    });
    let mut stds = serde_json::Map::new();
    for f in DhField::ALL {
        let row: Vec<f64> = cols
            .iter()
            .map(|(c, l)| {
                let k = rig.dh_index(*c, *l, f);
                robot.to_file_units(k, params[k])
            })
            .collect();
        out[f.as_str()] = serde_json::json!(row);
        if let Some(std) = std {
            let row: Vec<Option<f64>> = cols
                .iter()
                .map(|(c, l)| {
                    let k = rig.dh_index(*c, *l, f);
                    std.get(&k)
                        .filter(|v| v.is_finite())
                        .map(|v| robot.to_file_units(k, *v))
                })
                .collect();
            stds.insert(f.as_str().to_string(), serde_json::json!(row));
        }
    }
    if std.is_some() {
        out["std"] = serde_json::Value::Object(stds);
    }
    out
}

/// Slot -> standard deviation of a calibration's free variables (followers get their root's).
pub fn std_by_slot(robot: &Robot, cal: &Calibration) -> BTreeMap<usize, f64> {
    let mut m = BTreeMap::new();
    for f in &cal.free {
        if let Some(k) = robot.rig.param_index(&f.name) {
            m.insert(k, f.std);
        }
        for fl in &f.followers {
            if let Some(k) = robot.rig.param_index(fl.trim_start_matches('-')) {
                m.insert(k, f.std);
            }
        }
    }
    m
}

fn stats_row(name: &str, s: &ErrorStats) -> String {
    format!(
        "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
        s.n,
        s.mean * 1000.0,
        s.rms * 1000.0,
        s.median * 1000.0,
        s.max * 1000.0
    )
}

/// A Markdown summary of a calibration: data, residuals, the calibrated table, identifiability,
/// uncertainty, and what the user should know.
pub fn calibration_markdown(robot: &Robot, cal: &Calibration) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# {} calibration of {}\n\nStart: `{}`. Solver: {} ({}: {}; {} iterations, {} evaluations, {:.3} s).\n",
        cal.mode, cal.robot, cal.start_set, cal.solver, cal.termination.as_str(), cal.termination_detail, cal.iterations, cal.evaluations, cal.wall_time_s
    );
    if let Some(m) = cal.model_error_sigma_m {
        let _ = writeln!(
            s,
            "Weighting: each measurement's covariance plus a model error of {:.2} mm per axis (the errors the \
             kinematic model does not describe, estimated with the parameters); {:.1} parameters determined \
             by the data.\n",
            m * 1000.0,
            cal.effective_parameters
        );
    }
    s.push_str("## Residuals on the training poses (mm)\n\nThe distance between the measured ball and where the parameters predict it: before, the start set; after, the calibrated one (measured, so the finder's error is in it; a simulation's truth figures are the model against the true ball).\n\n| | poses | mean | RMS | median | max |\n|---|---:|---:|---:|---:|---:|\n");
    s.push_str(&stats_row("before", &cal.train.before));
    s.push_str(&stats_row("after", &cal.train.after));
    if let Some(w) = &cal.with_outliers {
        s.push_str(&stats_row("first fit, outliers in", w));
        let _ = writeln!(
            s,
            "\nThe before and after rows are on {} pose(s): the {} outlier(s) below are left out (the last row \
             is the first fit on all {}).",
            cal.train.after.n,
            cal.outliers.len(),
            w.n
        );
        let _ = writeln!(
            s,
            "\nOutliers: {} pose(s) flagged after the first fit and left out of this one (mean {:.2} mm with them):\n",
            cal.outliers.len(),
            w.mean * 1000.0
        );
        for o in &cal.outliers {
            let _ = writeln!(
                s,
                "- {}: {:.1} mm from the prediction, {:.1} robust standard deviations above the median",
                o.id,
                o.distance_m * 1000.0,
                o.robust_z
            );
        }
    }
    if !cal.skipped.is_empty() {
        let _ = writeln!(s, "\nSkipped poses ({}):\n", cal.skipped.len());
        for k in &cal.skipped {
            let _ = writeln!(s, "- `{}`: {}", k.id, k.reason);
        }
    }
    let _ = writeln!(
        s,
        "\n## Calibrated parameters (the paper's table layout)\n\n{}",
        paper_table(robot, &cal.params.values, Some(&std_by_slot(robot, cal)))
    );
    let id = &cal.identifiability;
    let _ = writeln!(
        s,
        "## Identifiability at the start\n\n{} free parameters, {} equations, rank {}, condition number {:.3e}.\n",
        id.n_params, id.n_rows, id.rank, id.condition_number
    );
    for d in &id.null_directions {
        let _ = writeln!(s, "- not identifiable: {}", d.description);
    }
    if !cal.fixed_unidentifiable.is_empty() {
        let _ = writeln!(
            s,
            "- fixed at the start value: {}",
            cal.fixed_unidentifiable.join(", ")
        );
    }
    if !cal.regularized.is_empty() {
        let _ = writeln!(
            s,
            "- regularised toward the start value: {}",
            cal.regularized.join(", ")
        );
    }
    let u = &cal.uncertainty;
    let o = &u.observability;
    let _ = writeln!(
        s,
        "\n## Uncertainty\n\nVariance factor {:.3}. Observability: O1 {:.3e}, O3 (min singular value) {:.3e}, O4 (noise amplification) {:.3e}, condition {:.3e}.\n",
        u.variance_factor, o.o1_geometric_mean, o.o3_min_singular_value, o.o4_noise_amplification, o.condition_number
    );
    if !u.correlations.is_empty() {
        s.push_str("Strongest correlations:\n\n");
        for (a, b, r) in u.correlations.iter().take(5) {
            let _ = writeln!(s, "- {a} / {b}: {r:+.3}");
        }
    }
    if !cal.warnings.is_empty() {
        s.push_str("\n## Warnings\n\n");
        for w in &cal.warnings {
            let _ = writeln!(s, "- {w}");
        }
    }
    s
}
