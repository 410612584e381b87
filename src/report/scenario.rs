//! The report of one scenario (`handeye run`): the tables over seeds, and for the first seed every
//! calibration's parameters in the paper's layout beside the truth, how far each recovered value is
//! from the truth in its own standard deviations, and the paper's figures (residuals, the depth
//! image with the balls, the BallFinder's vote slice).

use super::{calibration_markdown, figures, paper_table, plots};
use crate::io::IoError;
use crate::scenario::run::{RunData, SeedReport};
use crate::scenario::summary::ScenarioSummary;
use crate::scenario::Scenario;
use std::path::Path;

/// A file-name-safe tag: `Exp. 1` -> `exp_1`.
pub fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect::<String>()
        .split('_')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

/// Each free variable's error against the truth in its own standard deviations, largest first:
/// `(name, recovered - truth, that in sd)`.
pub fn truth_z_scores(
    sc: &Scenario,
    cal: &crate::calib::Calibration,
    truth: &crate::robot::Params,
) -> Vec<(String, f64, f64)> {
    let mut z: Vec<(String, f64, f64)> = cal
        .free
        .iter()
        .filter_map(|f| {
            let k = sc.robot.rig.param_index(&f.name)?;
            let err = f.value - truth[k];
            Some((f.name.clone(), err, err / f.std))
        })
        .filter(|x| x.2.is_finite())
        .collect();
    z.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
    z
}

/// Writes the figures of the first seed into `out` and returns the report's Markdown (the tables
/// first). `sc` is the scenario resolved for that seed, `first` its report, `data` what it captured.
pub fn write_report(
    sc: &Scenario,
    summary: &ScenarioSummary,
    first: &SeedReport,
    data: &RunData,
    out: &Path,
) -> Result<String, IoError> {
    let mut md = super::suite::table(summary);
    md.push_str(&format!(
        "\n# Seed {}: the calibrations and figures\n",
        first.seed
    ));
    for e in &sc.file.experiments {
        let (Some(outcome), Some(spec)) = (first.experiments.get(&e.name), &e.calibrate) else {
            continue;
        };
        let Some(cal) = &outcome.calibration else {
            continue;
        };
        let tag = slug(&e.name);
        let day = &data.datasets[&spec.train].day;
        let truth = &sc.days[day];
        md.push_str(&format!(
            "\n## {}: {} calibration on {}\n\n",
            e.name,
            spec.mode.as_str(),
            spec.train
        ));
        md.push_str(
            &calibration_markdown(&sc.robot, cal)
                .replace("\n# ", "\n### ")
                .replacen("# ", "### ", 1),
        );
        md.push_str(&format!(
            "\n#### The truth ({day}; what the simulation knows)\n\n{}\n",
            paper_table(&sc.robot, truth, None)
        ));
        if let Some(set) = &e.paper_set {
            if let Ok(p) = sc.robot.params(Some(set)) {
                md.push_str(&format!(
                    "\n#### What the paper's calibration found (`{set}`)\n\n{}\n",
                    paper_table(&sc.robot, p, None)
                ));
            }
        }
        let z = truth_z_scores(sc, cal, truth);
        let within = z.iter().filter(|x| x.2.abs() <= 3.0).count();
        md.push_str(&format!(
            "\nRecovered minus truth: {within} of {} free variables within 3 standard deviations; largest: {}\n",
            z.len(),
            z.iter()
                .take(4)
                .map(|(n, e, zz)| format!("{n} {e:+.2e} ({zz:+.1} sd)"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        let svg = out.join(format!("residuals_{tag}.svg"));
        plots::residuals_svg(
            &svg,
            &format!(
                "{}: {} calibration on {} (Figure 3)",
                e.name,
                spec.mode.as_str(),
                spec.train
            ),
            &cal.train.per_pose,
        )?;
        md.push_str(&format!("\n![residuals](residuals_{tag}.svg)\n"));
        figure_2_and_4(
            sc,
            data,
            &outcome.start,
            cal,
            &spec.train,
            &tag,
            out,
            &mut md,
        )?;
    }
    if let Some(sw) = &summary.sweep {
        plots::sweep_svg(
            &out.join("table6.svg"),
            &format!("{}: held-out error against training-set size", summary.name),
            sw,
        )?;
        md.push_str("\n![sweep](table6.svg)\n");
        let planned: Vec<String> = sc
            .file
            .sweep
            .iter()
            .flat_map(|s| s.variants.iter())
            .filter(|v| v.planned.is_some())
            .map(|v| v.name.clone())
            .collect();
        if !planned.is_empty() {
            plots::planned_vs_random_svg(
                &out.join("planned_vs_random.svg"),
                &format!("{}: planned against random training sets", summary.name),
                sw,
                &planned,
            )?;
            md.push_str("\n![planned against random](planned_vs_random.svg) the median over seeds of the held-out error, bars: the seeds' spread.\n");
        }
        if let (Some(spec), Some(within)) = (&sc.file.sweep, sw.asymptote_within) {
            let curves: Vec<String> = spec
                .variants
                .iter()
                .filter(|v| v.mode.is_some())
                .map(|v| v.name.clone())
                .collect();
            plots::curves_svg(
                &out.join("curves.svg"),
                &format!("{}: held-out error against training-set size", summary.name),
                sw,
                &sw.curve,
                &curves,
                within,
            )?;
            md.push_str("\n![curves](curves.svg) the median over seeds of each seed's mean over its draws, bars: the seeds' spread; dashed: each curve's asymptote band, circled: the smallest size inside it.\n");
        }
    }
    Ok(md)
}

/// Figure 2 (the first measured training pose's depth image with the ball predicted before (blue)
/// and after (green) calibration and detected (red)) and Figure 4 (the BallFinder's view of the
/// same frame, seeded as the run seeded it: with what the dataset was aimed with).
#[allow(clippy::too_many_arguments)]
fn figure_2_and_4(
    sc: &Scenario,
    data: &RunData,
    start: &crate::robot::Params,
    cal: &crate::calib::Calibration,
    train: &str,
    tag: &str,
    out: &Path,
    md: &mut String,
) -> Result<(), IoError> {
    let (Some(o), Some(stereo)) = (data.observations[train].first(), sc.robot.stereo) else {
        return Ok(());
    };
    let Some(map) = data.datasets[train]
        .frames
        .iter()
        .find(|f| f.pose.id == o.id)
        .and_then(|f| f.depth.as_ref())
    else {
        return Ok(());
    };
    let k = stereo.intrinsics;
    let r_ball = sc.robot.fixture_radius();
    let predict = |p| sc.robot.rig.measured(p, o.arm, &o.q_arm, &o.q_head).ok();
    let before = predict(start);
    let (mut img, (near, far)) =
        figures::Rgb::from_depth_around(map, Some(o.measured.z).filter(|z| z.is_finite()));
    if let Some(b) = &before {
        img.ball(&k, b, r_ball, [60, 120, 255]);
    }
    if let Some(a) = predict(&cal.params.values) {
        img.ball(&k, &a, r_ball, [40, 200, 60]);
    }
    img.ball(&k, &o.measured, r_ball, [255, 40, 40]);
    img.write_png(&out.join(format!("overlay_{tag}.png")))?;
    let seeded = predict(&data.aimed_with[train]);
    if let Some(seed) = seeded.filter(|s| s.z > 0.0) {
        let cfg = sc.finder();
        if let Ok(d) = crate::detect::find_ball(map, &k, r_ball, &seed, &cfg) {
            figures::ball_debug(
                map,
                &k,
                r_ball,
                &seed,
                d.center().as_ref(),
                d.evidence().slice.as_ref(),
            )
            .write_png(&out.join(format!("votes_{tag}.png")))?;
            md.push_str(&format!(
                "\n![votes](votes_{tag}.png) the paper's Figure 4: the seed (blue), the ball found (red), and the Hough vote slice through the winner.\n"
            ));
        }
    }
    md.push_str(&format!(
        "\n![overlay](overlay_{tag}.png) pose {}: blue = predicted by the start parameters, green = by the calibrated ones, red = detected; depth from {near:.2} m (yellow, top of the bar) to {far:.2} m (dark blue), black = no data.\n",
        o.id
    ));
    Ok(())
}
