//! The suite's tables (the paper's Table 1 and Table 6 layouts over seeds, the BallFinder against
//! the truth, every check with its rule) and its JUnit XML.

use crate::io::xml_escape;
use crate::scenario::expect::{Check, Kind, Verdict};
use crate::scenario::key::Subject;
use crate::scenario::run::Evaluated;
use crate::scenario::summary::{spread_name, ScenarioSummary, Stat, SweepSummary};
use std::fmt::Write;

fn seeds_text(seeds: &[u64]) -> String {
    let consecutive = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match seeds {
        [] => "no seed".into(),
        [s] => format!("seed {s}"),
        [a, .., b] if consecutive => format!("{} seeds: {a}-{b}", seeds.len()),
        _ => format!(
            "{} seeds: {}",
            seeds.len(),
            seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The seeds as `--seeds` takes them: `1-8`, or `3,5,9`.
pub fn seeds_spec(seeds: &[u64]) -> String {
    let consecutive = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match seeds {
        [a, .., b] if consecutive => format!("{a}-{b}"),
        [a] => format!("{a}-{a}"),
        _ => seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(","),
    }
}

fn cm(s: &Stat) -> String {
    s.show(0.1, 2)
}

/// A scenario's tables: the rows (median and spread over seeds, in cm as the paper prints them),
/// the sweep, the BallFinder against the truth, and the checks.
pub fn table(s: &ScenarioSummary) -> String {
    let n = s.seeds.len();
    let mut out = format!(
        "## {} ({}; {:.1} s)\n\n",
        s.name,
        seeds_text(&s.seeds),
        s.wall_time_s
    );
    if n > 1 {
        let _ = writeln!(
            out,
            "Each value: the median over seeds ({} in brackets).\n",
            spread_name(n)
        );
    }
    if !s.rows.is_empty() {
        rows_table(s, &mut out);
    }
    if s.rows.iter().any(|r| r.stereo_baseline_error.is_some()) {
        stereo_table(s, &mut out);
    }
    if s.rows.iter().any(|r| r.arm.is_some()) {
        arms_table(s, &mut out);
    }
    if let Some(sw) = &s.sweep {
        out.push('\n');
        out.push_str(&sweep_table(sw.title.as_deref().unwrap_or("Table 6"), sw));
    }
    if !s.detection.is_empty() {
        finder_table(s, &mut out);
    }
    if !s.nees.is_empty() {
        out.push('\n');
        for (exp, nn) in &s.nees {
            let dof = nn.dof.first().copied().unwrap_or(0);
            let _ = writeln!(
                out,
                "{exp}: NEES against the truth {} for {dof} degrees of freedom (truth in the model class)",
                nn.value.show(1.0, 1)
            );
        }
    }
    out.push('\n');
    out.push_str(&checks_table(&s.checks));
    out
}

/// The rows: each experiment's rows as the paper prints them, with the truth beside.
fn rows_table(s: &ScenarioSummary, out: &mut String) {
    out.push_str(
        "| Exp. | DH set | Train | Test | poses | mean error, cm | paper, cm | workspace error (truth), cm | floor (truth), cm | model error (est.), mm |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &s.rows {
        let train = match &r.evaluated {
            Evaluated::Result { train, .. } => train.as_str(),
            _ => "-",
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.0} | {} | {} | {} | {} | {} |",
            r.experiment,
            r.label,
            train,
            r.test,
            r.poses.median,
            cm(&r.mean_error_mm),
            r.paper_mm
                .map(|p| format!("{:.2}", p / 10.0))
                .unwrap_or_else(|| "-".into()),
            cm(&r.workspace_mm),
            cm(&r.floor_mm),
            r.model_error_mm
                .as_ref()
                .map(|m| m.show(1.0, 1))
                .unwrap_or_else(|| "-".into()),
        );
    }
    out.push_str(
        "\nmean error: measured minus predicted ball (the paper's metric); workspace error: the \
         predicted ball against the true one on held-out poses; floor: the true parameters' mean \
         error on the same measurements; model error: the level of the errors the kinematic model \
         does not describe, per axis, that the calibration estimated with its parameters.\n",
    );
}

/// The stereo head in the loop: each row's errors in the camera and body frames.
fn stereo_table(s: &ScenarioSummary, out: &mut String) {
    out.push_str(
        "\nThe stereo head in the loop, against the truth:\n\n\
         | Exp. | DH set | workspace error (camera frame), cm | workspace error (body frame), cm | DH length error (RMS), mm | stereo baseline error (est.), % |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in &s.rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            r.experiment,
            r.label,
            cm(&r.workspace_mm),
            cm(&r.workspace_body_mm),
            r.length_error_mm.show(1.0, 2),
            r.stereo_baseline_error
                .as_ref()
                .map(|m| m.show(100.0, 2))
                .unwrap_or_else(|| "-".into()),
        );
    }
    out.push_str(
        "\nbody frame: the arm chain's ball against the true ball in the body frame (an error the arm and \
         the head share does not cancel there); DH length error: every non-zero d and a against the truth.\n",
    );
}

/// Several chains: each arm on its own held-out poses.
fn arms_table(s: &ScenarioSummary, out: &mut String) {
    out.push_str(
        "\nSeveral chains, each arm on its own held-out poses, against the truth:\n\n\
         | Exp. | DH set | arm | workspace error (truth), cm | workspace floor (truth), cm | neck's free angles' sd (est.), deg |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in s.rows.iter().filter(|r| r.arm.is_some()) {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            r.experiment,
            r.label,
            r.arm.as_deref().unwrap_or("-"),
            cm(&r.workspace_mm),
            cm(&r.workspace_floor_mm),
            r.head_sd_deg
                .as_ref()
                .map(|m| m.show(1.0, 4))
                .unwrap_or_else(|| "-".into()),
        );
    }
    out.push_str(
        "\nworkspace floor: the true parameters on the same poses (joint noise, compliance and grasp only); \
         neck sd: the mean standard deviation the calibration gives the head's free angles, the certainty \
         of the parameters the arms share.\n",
    );
}

/// The BallFinder against the truth, per dataset.
fn finder_table(s: &ScenarioSummary, out: &mut String) {
    out.push_str("\nBallFinder against the truth (medians over seeds):\n\n");
    out.push_str(
        "| dataset | found | median error, mm | p95, mm | bias along / across the ray, mm | x bound | gross | wrong ball | median vs the true centre, mm | not found (all seeds) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, d) in &s.detection {
        let missed = if d.not_found.is_empty() {
            "-".to_string()
        } else {
            d.not_found
                .iter()
                .map(|(k, v)| format!("{v}: {k}"))
                .collect::<Vec<_>>()
                .join("; ")
        };
        let _ = writeln!(
            out,
            "| {name} | {:.1} % | {} | {} | {} / {:.3} | {} | {} | {} | {} | {missed} |",
            d.found_fraction.median * 100.0,
            d.median_mm.show(1.0, 3),
            d.p95_mm.show(1.0, 3),
            d.bias_along_mm.show(1.0, 3),
            d.bias_across_mm.median,
            if d.bound_ratio.median.is_finite() {
                d.bound_ratio.show(1.0, 2)
            } else {
                "-".into()
            },
            if d.gross_fraction.mean.is_finite() {
                format!("{:.1} %", d.gross_fraction.mean * 100.0)
            } else {
                "-".into()
            },
            d.wrong_ball_fraction
                .as_ref()
                .map(|w| format!("{:.1} %", w.mean * 100.0))
                .unwrap_or_else(|| "-".into()),
            d.median_total_mm.show(1.0, 2),
        );
    }
    out.push_str(
        "\nErrors are against the ball as the depth map shows it (the true ball seen through the \
         stereo head's own calibration error; robust: medians over frames); x bound: over the \
         covariance a known-radius fit attains under the world's true noise (1 = at the bound); \
         gross: more than 10 of its standard deviations off (both - for the rendered head, whose noise \
         has no closed form); wrong ball: nearer a distractor than \
         the fixture (both means over seeds); the last but one column against the true centre, the \
         stereo head's error included.\n",
    );
}

/// The checks: every paper and theory check in full, the regression checks as a count with every
/// failure and improvement.
pub fn checks_table(checks: &[Check]) -> String {
    let mut out = String::new();
    let shown: Vec<&Check> = checks
        .iter()
        .filter(|c| c.kind != Kind::Regression || !c.passed())
        .collect();
    if !shown.is_empty() {
        out.push_str("| expectation | subject | metric | rule | |\n|---|---|---|---|---|\n");
        for c in shown {
            let status = match (c.verdict, &c.note) {
                (Verdict::Pass, _) => "pass".to_string(),
                (Verdict::Fail, _) => "**FAIL**".to_string(),
                (Verdict::Improved, n) => {
                    format!(
                        "**IMPROVED** ({})",
                        n.as_deref().unwrap_or("baseline stale")
                    )
                }
                (Verdict::NotJudged, _) => format!("**NOT JUDGED**: {}", c.why()),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} |",
                c.kind.as_str(),
                c.subject,
                c.metric,
                c.rule,
                status
            );
        }
        out.push('\n');
    }
    if !checks.is_empty() {
        out.push('\n');
        for k in [Kind::Paper, Kind::Theory, Kind::Peer, Kind::Regression] {
            if checks.iter().any(|c| c.kind == k) {
                let _ = writeln!(out, "- {}: {}", k.as_str(), k.rationale());
            }
        }
    }
    let reg: Vec<&Check> = checks
        .iter()
        .filter(|c| c.kind == Kind::Regression && !c.unjudged())
        .collect();
    if !reg.is_empty() {
        let ok = reg.iter().filter(|c| c.passed()).count();
        let better = reg
            .iter()
            .filter(|c| c.verdict == Verdict::Improved)
            .count();
        let _ = writeln!(
            out,
            "regression: {ok} of {} metrics within the baseline's tolerance ({better} improved beyond it: a stale baseline fails)",
            reg.len()
        );
    }
    let unjudged = checks.iter().filter(|c| c.unjudged()).count();
    if unjudged > 0 {
        let _ = writeln!(
            out,
            "not judged: {unjudged} of {} checks (not a pass: see each one's reason)",
            checks.len()
        );
    }
    out
}

/// The sweep as the paper's Table 6: per size, the median over seeds of each seed's mean over its
/// draws, in mm; then the same draws under each variant's settings.
pub fn sweep_table(title: &str, sw: &SweepSummary) -> String {
    let mut s = format!(
        "{title} (mm): baseline {} (paper {}), workspace error (truth) {}\n\n",
        sw.baseline_mean_error_mm.show(1.0, 2),
        sw.baseline_paper_mm
            .map(|p| format!("{p:.2}"))
            .unwrap_or_else(|| "-".into()),
        sw.baseline_workspace_mm.show(1.0, 2),
    );
    sweep_rows_table(&mut s, &sw.rows);
    for (name, rows) in &sw.variants {
        let _ = writeln!(s, "\nThe same draws, {name}:\n");
        sweep_rows_table(&mut s, rows);
    }
    if let Some(f) = sw.asymptote_within {
        let _ = writeln!(
            s,
            "\nThe smallest training set within {:.0} % of the largest's median error (the asymptote):\n",
            f * 100.0
        );
        let curves = std::iter::once((sw.curve.as_str(), &sw.rows))
            .chain(sw.variants.iter().map(|(n, r)| (n.as_str(), r)));
        for (name, rows) in curves {
            let _ = match knee(rows, f) {
                Some((n, at, asym)) => writeln!(
                    s,
                    "- {name}: {n} poses ({at:.2} mm against {asym:.2} mm at {})",
                    rows.last().map(|r| r.train_size).unwrap_or(0)
                ),
                None => writeln!(s, "- {name}: no size"),
            };
        }
    }
    s
}

/// The smallest training size whose median error is within `f` of the largest size's, with both
/// medians (mm).
pub fn knee(
    rows: &[crate::scenario::summary::SweepRowSummary],
    f: f64,
) -> Option<(usize, f64, f64)> {
    let last = rows.iter().max_by_key(|r| r.train_size)?;
    let asym = last.mean_error_mm.median;
    let mut sorted: Vec<_> = rows.iter().collect();
    sorted.sort_by_key(|r| r.train_size);
    // The smallest size from which every larger size stays within the band.
    let mut k = sorted.len();
    while k > 0 && sorted[k - 1].mean_error_mm.median <= (1.0 + f) * asym {
        k -= 1;
    }
    sorted
        .get(k)
        .map(|r| (r.train_size, r.mean_error_mm.median, asym))
}

fn sweep_rows_table(s: &mut String, rows: &[crate::scenario::summary::SweepRowSummary]) {
    s.push_str(
        "| training poses | draws per seed | mean error, mm | sd over draws, mm | workspace error (truth), mm | paper, mm |\n\
         |---|---|---|---|---|---|\n",
    );
    for row in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {} | {} |",
            row.train_size,
            row.trials,
            row.mean_error_mm.show(1.0, 2),
            row.draw_std_mm.median,
            row.workspace_mm.show(1.0, 2),
            row.paper_mm
                .map(|p| format!("{p:.2}"))
                .unwrap_or_else(|| "-".into()),
        );
    }
}

/// A recorded suite's table: every set on every session, the leave-one-out re-registered error
/// beside the peer's, the refit's RMS and (for a calibration) the error with its own frames;
/// then the training fits and the checks.
pub fn recorded_table(s: &crate::scenario::recorded::RecordedSummary) -> String {
    let mut out = format!("## {} (recorded sessions)\n\n", s.name);
    if let Some(p) = &s.peer {
        let _ = writeln!(out, "Peer: {} ({}). {}\n", p.name, p.source, p.metric);
    }
    out.push_str(
        "| set | session | role | poses | leave-one-out, points (mm) | leave-one-out, poses (mm) | peer (mm) | poses (mrad) | peer (mrad) | refit RMS (mm) | own frames (mm) |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let opt =
        |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "-".into());
    for r in &s.rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} | {} | {:.2} | {} |",
            r.label,
            r.session,
            r.role.as_str(),
            r.poses,
            r.loo_mm,
            opt(r.loo_pose_mm, 2),
            opt(r.peer_mm, 2),
            opt(r.loo_pose_mrad, 1),
            opt(r.peer_mrad, 1),
            r.refit_rms_mm,
            opt(r.kept_frames_mm, 2),
        );
    }
    out.push_str(
        "\nleave-one-out: the set's kinematics kept, the camera frame and the target on the hand \
         refitted on the session's other poses, the left-out pose predicted (RMS over the poses); \
         points: the target point refitted on positions; poses: the target's whole frame refitted \
         on the measured poses, rotations weighed in (the peer's metric; its position and rotation \
         errors); refit RMS: the frames refitted on every pose (points); own frames: a \
         calibration's frames kept, nothing refitted (a re-grasped target shows here).\n",
    );
    for t in &s.training {
        let _ = writeln!(
            out,
            "\n{}: {} poses, RMS {:.2} mm, {} free, fixed as gauges: {}{}",
            Subject::Trained {
                set: t.set.clone(),
                session: t.session.clone(),
            },
            t.poses,
            t.rms_mm,
            t.free.len(),
            if t.fixed.is_empty() {
                "none".to_string()
            } else {
                t.fixed.join(", ")
            },
            if t.converged { "" } else { " (NOT converged)" }
        );
    }
    out.push('\n');
    out.push_str(&checks_table(&s.checks));
    out
}

/// What the verdict, JUnit and the failure lists need of a suite's report: its name, its checks
/// and how long it ran (a simulated scenario's or a recorded suite's).
#[derive(Clone, Copy, Debug)]
pub struct Judged<'a> {
    /// The scenario's name.
    pub name: &'a str,
    /// Its checks.
    pub checks: &'a [Check],
    /// Its wall time, s.
    pub wall_time_s: f64,
}

impl<'a> From<&'a ScenarioSummary> for Judged<'a> {
    fn from(s: &'a ScenarioSummary) -> Judged<'a> {
        Judged {
            name: &s.name,
            checks: &s.checks,
            wall_time_s: s.wall_time_s,
        }
    }
}

/// JUnit XML: a test suite per scenario, a test case per check.
pub fn junit(reports: &[Judged]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites name=\"handeye suite\">\n",
    );
    for r in reports {
        let failures = r.checks.iter().filter(|c| c.failed()).count();
        let skipped = r.checks.iter().filter(|c| c.unjudged()).count();
        let _ = writeln!(
            s,
            "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" skipped=\"{skipped}\" time=\"{:.3}\">",
            xml_escape(r.name),
            r.checks.len(),
            r.wall_time_s
        );
        for c in r.checks {
            let name = format!("{}: {}", c.kind.as_str(), c.key());
            let _ = write!(
                s,
                "    <testcase classname=\"{}\" name=\"{}\"",
                xml_escape(r.name),
                xml_escape(&name)
            );
            match c.verdict {
                Verdict::Fail | Verdict::Improved => {
                    let _ = write!(
                        s,
                        ">\n      <failure message=\"{}\"/>\n    </testcase>\n",
                        xml_escape(&c.why())
                    );
                }
                Verdict::NotJudged => {
                    let _ = write!(
                        s,
                        ">\n      <skipped message=\"not judged: {}\"/>\n    </testcase>\n",
                        xml_escape(&c.why())
                    );
                }
                Verdict::Pass => s.push_str("/>\n"),
            }
        }
        s.push_str("  </testsuite>\n");
    }
    s.push_str("</testsuites>\n");
    s
}

/// The failed checks (a stale baseline included) as `scenario: kind subject :: metric (why)` lines.
pub fn failures(reports: &[Judged]) -> Vec<String> {
    lines(reports, Check::failed)
}

/// The checks not judged as `scenario: kind subject :: metric (why)` lines.
pub fn unjudged(reports: &[Judged]) -> Vec<String> {
    lines(reports, Check::unjudged)
}

/// The checks `pick` picks as `scenario: kind subject :: metric (why)` lines.
fn lines(reports: &[Judged], pick: fn(&Check) -> bool) -> Vec<String> {
    reports
        .iter()
        .flat_map(|r| {
            r.checks
                .iter()
                .filter(|c| pick(c))
                .map(move |c| format!("{}: {} {} ({})", r.name, c.kind.as_str(), c.key(), c.why()))
        })
        .collect()
}
