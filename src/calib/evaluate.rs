//! Judging a parameter set on observations: which poses are usable, the distances, the held-out
//! statistics, the poses that stand out after a fit, and the model-error level the residuals call
//! for.

use super::{Calibration, ErrorStats, Observation, Outlier, PoseResidual, Skipped, Weighting};
use crate::robot::{Params, Robot};

/// Measurements farther than this from the camera (m) are rejected as implausible.
pub const MAX_PLAUSIBLE_RANGE: f64 = 100.0;

/// Whether a solver's end point may replace the start: finite, and not worse than the start by more
/// than rounding. Anything else is a divergence and the start values are kept.
pub fn accept_solution(start_cost: f64, end_cost: f64, x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
        && end_cost.is_finite()
        && (end_cost <= start_cost * (1.0 + 1e-12) || !start_cost.is_finite())
}

/// Splits observations into usable ones and skipped ones with a reason each (never silently).
pub fn check_observations(robot: &Robot, obs: &[Observation]) -> (Vec<Observation>, Vec<Skipped>) {
    use crate::robot::ChainId;
    let mut good = Vec::new();
    let mut skipped = Vec::new();
    let p = robot.rig.zero_params();
    for o in obs {
        let reason = if let Err(e) = robot.rig.check(&p, ChainId::Arm(o.arm), &o.q_arm) {
            Some(e.to_string())
        } else if let Err(e) = robot.rig.check(&p, ChainId::Head, &o.q_head) {
            Some(e.to_string())
        } else if let Some(r) = torso_disagrees(robot, o) {
            Some(r)
        } else if !o.measured.iter().all(|v| v.is_finite()) {
            Some("the measured position is not finite (no detection)".to_string())
        } else if o.measured.norm() > MAX_PLAUSIBLE_RANGE {
            Some(format!(
                "the measured position is {:.3e} m from the camera: not a plausible detection",
                o.measured.norm()
            ))
        } else if let Some(c) = o.covariance {
            if !c.iter().all(|v| v.is_finite()) || c.cholesky().is_none() {
                Some("the measurement covariance is not positive definite".to_string())
            } else {
                None
            }
        } else {
            None
        };
        match reason {
            Some(r) => skipped.push(Skipped {
                id: o.id.clone(),
                reason: r,
            }),
            None => good.push(o.clone()),
        }
    }
    (good, skipped)
}

/// Why a pose's torso readings are not one torso's: a joint shared by the arm and the head (the
/// torso's, leading both reading vectors) read differently in the two.
fn torso_disagrees(robot: &Robot, o: &Observation) -> Option<String> {
    use crate::robot::ChainId;
    let rig = &robot.rig;
    let n = rig
        .n_torso(ChainId::Arm(o.arm))
        .min(rig.n_torso(ChainId::Head));
    let torso = rig.joints(ChainId::Torso);
    (0..n).find_map(|k| {
        let (a, h) = (o.q_arm[k], o.q_head[k]);
        ((a - h).abs() > 1e-9 * (1.0 + a.abs())).then(|| {
            format!(
                "torso joint {} reads {a} in the arm's readings and {h} in the head's: one joint \
                 has one reading",
                torso[k].name
            )
        })
    })
}

/// Per-pose distances between prediction and measurement with `params`, m.
pub fn distances(robot: &Robot, params: &Params, obs: &[Observation]) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            robot
                .rig
                .measured(params, o.arm, &o.q_arm, &o.q_head)
                .map(|p| (p - o.measured).norm())
                .unwrap_or(f64::NAN)
        })
        .collect()
}

/// Held-out evaluation: statistics of the distances of `params` on `obs` (unusable poses skipped
/// and returned).
pub fn evaluate(robot: &Robot, params: &Params, obs: &[Observation]) -> (ErrorStats, Vec<Skipped>) {
    let (good, skipped) = check_observations(robot, obs);
    (ErrorStats::of(&distances(robot, params, &good)), skipped)
}

/// The model error's standard deviation that makes the whitened residuals of `cal` on the poses it
/// used add up to their expectation `3 n - p_eff`; 0 when the measurement covariances already
/// explain them (or the data leave no degrees of freedom).
pub fn model_sigma_estimate(
    robot: &Robot,
    cal: &Calibration,
    obs: &[Observation],
    fallback_sigma: f64,
) -> f64 {
    let used: Vec<&Observation> = obs
        .iter()
        .filter(|o| cal.train.per_pose.iter().any(|p| p.id == o.id))
        .collect();
    let Ok(prep) = robot.rig.prepare(&cal.params.values) else {
        return 0.0;
    };
    let w = Weighting::Covariance { fallback_sigma };
    let terms: Vec<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)> = used
        .iter()
        .filter_map(|o| {
            let e = prep.measured(o.arm, &o.q_arm, &o.q_head).ok()? - o.measured;
            Some((e, w.covariance(o)))
        })
        .collect();
    let dof = 3.0 * terms.len() as f64 - cal.effective_parameters;
    if dof <= 0.5 {
        return 0.0;
    }
    let whitened = |s2: f64| -> f64 {
        terms
            .iter()
            .map(|(e, c)| {
                let m = c + nalgebra::Matrix3::identity() * s2;
                m.cholesky().map(|ch| e.dot(&ch.solve(e))).unwrap_or(0.0)
            })
            .sum()
    };
    if whitened(0.0) <= dof {
        return 0.0;
    }
    // The sum falls as s^2 grows: bisect on log s between a micrometre and the largest residual.
    let hi0 = terms.iter().map(|(e, _)| e.norm()).fold(1e-6, f64::max) * 10.0;
    let (mut lo, mut hi) = (1e-6f64.ln(), hi0.ln());
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if whitened((2.0 * mid).exp()) > dof {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The poses that stand out after the fit both in their whitened residual (the distance in the
/// measurement's own standard deviations, so a far pose's larger stereo error is not held against
/// it) and in their plain distance (so a very precise near pose with an ordinary unmodeled error
/// is not either): more than `k` robust standard deviations (1.4826 MAD) above the median in both.
/// None with fewer than 8 poses (too few to tell).
pub fn flag_outliers(per_pose: &[PoseResidual], k: f64) -> Vec<Outlier> {
    if per_pose.len() < 8 {
        return Vec::new();
    }
    let robust_z = |values: Vec<f64>| -> Vec<f64> {
        let mut d = values.clone();
        d.sort_by(f64::total_cmp);
        let med = d[d.len() / 2];
        let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let scale = (1.4826 * dev[dev.len() / 2]).max(1e-12);
        values.iter().map(|v| (v - med) / scale).collect()
    };
    let zw = robust_z(per_pose.iter().map(|p| p.whitened_after).collect());
    let zd = robust_z(per_pose.iter().map(|p| p.after_m).collect());
    per_pose
        .iter()
        .zip(zw.iter().zip(&zd))
        .filter(|(_, (a, b))| **a > k && **b > k)
        .map(|(p, (a, b))| Outlier {
            id: p.id.clone(),
            distance_m: p.after_m,
            robust_z: a.min(*b),
        })
        .collect()
}

/// `tr((J^T J + P)^-1 J^T J)` of a Jacobian whose first `rows` rows are the measurements and the
/// rest the prior: how many parameters the measurements determine (the columns without a prior).
pub(super) fn effective_parameters(j: &nalgebra::DMatrix<f64>, rows: usize) -> f64 {
    let n = j.ncols();
    let jm = j.rows(0, rows.min(j.nrows()));
    let data = jm.transpose() * jm;
    let all = j.transpose() * j;
    match all.clone().cholesky() {
        Some(ch) => ch.solve(&data).trace(),
        None => n as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn pose(id: usize, after_m: f64, whitened_after: f64) -> PoseResidual {
        PoseResidual {
            id: format!("p{id}"),
            before_m: 0.0,
            after_m,
            whitened_after,
        }
    }

    #[test]
    fn an_outlier_must_stand_out_both_whitened_and_in_distance() {
        let mut poses: Vec<PoseResidual> = (0..12)
            .map(|i| {
                pose(
                    i,
                    0.010 + 0.001 * (i % 4) as f64,
                    1.0 + 0.1 * (i % 3) as f64,
                )
            })
            .collect();
        poses.push(pose(99, 0.200, 20.0));
        // Far in distance but ordinary in its own standard deviations (a far, noisy pose): kept.
        poses.push(pose(98, 0.200, 1.1));
        let out = flag_outliers(&poses, 5.0);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(out[0].id, "p99");
        assert!(out[0].robust_z > 5.0);
        // Too few poses to tell.
        assert!(flag_outliers(&poses[..7], 5.0).is_empty());
    }

    #[test]
    fn effective_parameters_count_the_columns_the_data_determine() {
        // 6 measurement rows over 2 columns, then a prior row on column 1.
        let mut j = DMatrix::zeros(7, 2);
        for r in 0..6 {
            j[(r, 0)] = 1.0 + r as f64;
            j[(r, 1)] = (r as f64 - 2.5) * 0.5;
        }
        assert!((effective_parameters(&j, 6) - 2.0).abs() < 1e-12);
        // A prior as strong as the data on column 1 halves what the data determine of it
        // (the columns are orthogonal: 1 + d / (d + p)).
        let d1: f64 = (0..6).map(|r| j[(r, 1)] * j[(r, 1)]).sum();
        let dot: f64 = (0..6).map(|r| j[(r, 0)] * j[(r, 1)]).sum();
        assert!(dot.abs() > 0.0);
        j[(6, 1)] = d1.sqrt();
        let e = effective_parameters(&j, 6);
        assert!(e > 1.0 && e < 2.0, "{e}");
    }

    #[test]
    fn the_accept_rule_rejects_worse_or_non_finite_ends() {
        assert!(accept_solution(2.0, 1.0, &[0.0, 1.0]));
        assert!(accept_solution(2.0, 2.0, &[0.0]));
        assert!(!accept_solution(2.0, 2.1, &[0.0]));
        assert!(!accept_solution(2.0, 1.0, &[f64::NAN]));
        assert!(!accept_solution(2.0, f64::INFINITY, &[0.0]));
        // A non-finite start accepts any finite end.
        assert!(accept_solution(f64::NAN, 5.0, &[0.0]));
    }
}
