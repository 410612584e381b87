//! Identifiability before solving and uncertainty after: singular values of the Jacobian, the
//! directions the data cannot see (named in parameter terms), parameter standard deviations,
//! correlations and observability indices.

use super::free::FreeSet;
use crate::robot::Robot;
use nalgebra::DMatrix;

/// Relative singular value below which a direction counts as unidentifiable.
pub const NULL_TOLERANCE: f64 = 1e-7;

/// A direction in parameter space the measurements do not constrain.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NullDirection {
    /// Its singular value relative to the largest (column-equilibrated Jacobian).
    pub relative_sigma: f64,
    /// The variables taking part (|component| >= 0.1 of the unit direction, in equilibrated
    /// coordinates), largest first.
    pub components: Vec<(String, f64)>,
    /// The direction written out, e.g. `+0.71 arm.d3 -0.71 arm.d4`.
    pub description: String,
}

/// The identifiability of a problem at a point.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Identifiability {
    /// Free variables.
    pub n_params: usize,
    /// Measurement rows (3 per pose).
    pub n_rows: usize,
    /// Numerical rank of the column-equilibrated Jacobian.
    pub rank: usize,
    /// Largest over smallest singular value of the column-equilibrated Jacobian.
    pub condition_number: f64,
    /// Singular values of the column-equilibrated Jacobian, largest first.
    pub singular_values: Vec<f64>,
    /// The directions the data cannot see.
    pub null_directions: Vec<NullDirection>,
}

/// Singular values (descending) and right singular vectors (columns) of `j`.
fn svd_sorted(j: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let n = j.ncols();
    // An SVD of NaN or infinity does not terminate: report no information instead.
    if !j.iter().all(|v| v.is_finite()) || j.nrows() == 0 {
        return (vec![0.0; n], DMatrix::identity(n, n));
    }
    // The Gram matrix is n x n and n is small; SVD of J itself keeps the accuracy.
    let svd = j.clone().svd(false, true);
    let vt = svd.v_t.expect("requested V^T");
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv: Vec<f64> = idx.iter().map(|&i| svd.singular_values[i]).collect();
    let mut v = DMatrix::zeros(n, sv.len());
    for (c, &i) in idx.iter().enumerate() {
        for r in 0..n {
            v[(r, c)] = vt[(i, r)];
        }
    }
    // A wide matrix (fewer rows than columns) has n - m further null directions not returned.
    if sv.len() < n {
        let full = (j.transpose() * j).symmetric_eigen();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| full.eigenvalues[b].total_cmp(&full.eigenvalues[a]));
        let sv_full: Vec<f64> = order
            .iter()
            .map(|&i| full.eigenvalues[i].max(0.0).sqrt())
            .collect();
        let mut vf = DMatrix::zeros(n, n);
        for (c, &i) in order.iter().enumerate() {
            vf.set_column(c, &full.eigenvectors.column(i));
        }
        return (sv_full, vf);
    }
    (sv, v)
}

/// Analyses the measurement rows `j` (residual rows x free variables) of a problem.
pub fn analyse(robot: &Robot, free: &FreeSet, j: &DMatrix<f64>) -> Identifiability {
    let n = j.ncols();
    let mut jn = j.clone();
    for c in 0..n {
        let norm = jn.column(c).norm();
        if norm > 0.0 {
            jn.column_mut(c).scale_mut(1.0 / norm);
        }
    }
    let (sv, v) = svd_sorted(&jn);
    let smax = sv.first().copied().unwrap_or(0.0);
    let rank = sv.iter().filter(|&&s| s > NULL_TOLERANCE * smax).count();
    let smin = sv.last().copied().unwrap_or(0.0);
    let mut null_directions = Vec::new();
    for (c, &s) in sv.iter().enumerate() {
        if s > NULL_TOLERANCE * smax {
            continue;
        }
        let mut comps: Vec<(String, f64)> = (0..n)
            .filter(|&r| v[(r, c)].abs() >= 0.1)
            .map(|r| (free.describe(robot, r), v[(r, c)]))
            .collect();
        comps.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        // Sign convention: the largest component positive.
        if comps.first().is_some_and(|c| c.1 < 0.0) {
            comps.iter_mut().for_each(|c| c.1 = -c.1);
        }
        let description = comps
            .iter()
            .map(|(name, w)| format!("{w:+.2} {name}"))
            .collect::<Vec<_>>()
            .join(" ");
        null_directions.push(NullDirection {
            relative_sigma: if smax > 0.0 { s / smax } else { 0.0 },
            components: comps,
            description,
        });
    }
    Identifiability {
        n_params: n,
        n_rows: j.nrows(),
        rank,
        condition_number: if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        },
        singular_values: sv,
        null_directions,
    }
}

/// Variables to fix so the rest are identifiable: for each null direction, the variable with the
/// largest component not already chosen. Returns indices into the free set.
pub fn variables_to_fix(j: &DMatrix<f64>) -> Vec<usize> {
    let n = j.ncols();
    let mut jn = j.clone();
    for c in 0..n {
        let norm = jn.column(c).norm();
        if norm > 0.0 {
            jn.column_mut(c).scale_mut(1.0 / norm);
        }
    }
    let mut fixed: Vec<usize> = Vec::new();
    // Remove one variable at a time and re-analyse: directions change as columns go.
    loop {
        let keep: Vec<usize> = (0..n).filter(|c| !fixed.contains(c)).collect();
        if keep.is_empty() {
            return fixed;
        }
        let sub = jn.select_columns(&keep);
        let (sv, v) = svd_sorted(&sub);
        let smax = sv.first().copied().unwrap_or(0.0);
        let Some(c) = sv
            .iter()
            .position(|&s| s <= NULL_TOLERANCE * smax || smax == 0.0)
        else {
            return fixed;
        };
        // The largest component; ties broken toward the later variable (a joint further down the
        // chain, or the fixture) so the earlier, better-known link keeps its value.
        let mut best = 0;
        for r in 0..keep.len() {
            if v[(r, c)].abs() >= v[(best, c)].abs() - 1e-9 {
                best = r;
            }
        }
        fixed.push(keep[best]);
    }
}

/// Uncertainty of a solution.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Uncertainty {
    /// Standard deviation per free variable (SI), scaled by the a-posteriori variance factor.
    pub std: Vec<f64>,
    /// The a-posteriori variance factor: residual sum of squares over degrees of freedom.
    pub variance_factor: f64,
    /// The strongest correlations `(a, b, r)`, |r| descending.
    pub correlations: Vec<(String, String, f64)>,
    /// Observability indices of the whitened Jacobian in SI units.
    pub observability: Observability,
}

/// Observability indices (Borm & Menq; Nahvi & Hollerbach).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Observability {
    /// O1: geometric mean of the singular values over sqrt(rows).
    pub o1_geometric_mean: f64,
    /// O3: the smallest singular value.
    pub o3_min_singular_value: f64,
    /// O4: noise amplification, smallest squared over largest singular value.
    pub o4_noise_amplification: f64,
    /// Condition number, largest over smallest singular value.
    pub condition_number: f64,
}

/// Standard deviations, correlations and observability from the residual Jacobian `j` at the
/// solution (all rows, prior included) and the residual sum of squares `rss`.
pub fn uncertainty(
    robot: &Robot,
    free: &FreeSet,
    j: &DMatrix<f64>,
    measurement_rows: usize,
    rss: f64,
) -> Uncertainty {
    let n = j.ncols();
    let (sv, v) = svd_sorted(j);
    let smax = sv.first().copied().unwrap_or(0.0);
    let dof = j.nrows().saturating_sub(n).max(1) as f64;
    let factor = rss / dof;
    // Cov = factor * V S^-2 V^T over the identifiable directions; unidentifiable ones give infinity.
    let mut cov = DMatrix::zeros(n, n);
    let mut singular = vec![false; n];
    for (c, &s) in sv.iter().enumerate() {
        if s > NULL_TOLERANCE * smax && s > 0.0 {
            let vc = v.column(c);
            cov += vc * vc.transpose() / (s * s);
        } else {
            for r in 0..n {
                if v[(r, c)].abs() > 1e-6 {
                    singular[r] = true;
                }
            }
        }
    }
    cov *= factor;
    let std: Vec<f64> = (0..n)
        .map(|k| {
            if singular[k] {
                f64::INFINITY
            } else {
                cov[(k, k)].max(0.0).sqrt()
            }
        })
        .collect();
    let mut correlations = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            if std[a].is_finite() && std[b].is_finite() && std[a] > 0.0 && std[b] > 0.0 {
                let r = cov[(a, b)] / (std[a] * std[b]);
                correlations.push((free.describe(robot, a), free.describe(robot, b), r));
            }
        }
    }
    correlations.sort_by(|x, y| y.2.abs().total_cmp(&x.2.abs()));
    correlations.truncate(8);
    // Observability on the measurement rows alone: what the poses show, without the prior.
    let jm = j.rows(0, measurement_rows.min(j.nrows())).into_owned();
    let (svm, _) = svd_sorted(&jm);
    let m = jm.nrows().max(1) as f64;
    let smin_m = svm.last().copied().unwrap_or(0.0);
    let smax_m = svm.first().copied().unwrap_or(0.0);
    let geo = if svm.iter().all(|&s| s > 0.0) {
        (svm.iter().map(|s| s.ln()).sum::<f64>() / svm.len() as f64).exp()
    } else {
        0.0
    };
    Uncertainty {
        std,
        variance_factor: factor,
        correlations,
        observability: Observability {
            o1_geometric_mean: geo / m.sqrt(),
            o3_min_singular_value: smin_m,
            o4_noise_amplification: if smax_m > 0.0 {
                smin_m * smin_m / smax_m
            } else {
                0.0
            },
            condition_number: if smin_m > 0.0 {
                smax_m / smin_m
            } else {
                f64::INFINITY
            },
        },
    }
}
