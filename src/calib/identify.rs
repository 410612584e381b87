//! Identifiability before solving and uncertainty after: singular values of the Jacobian, the
//! directions the data cannot see (named in parameter terms), parameter standard deviations,
//! correlations and observability indices.

use super::free::FreeSet;
use crate::robot::{ChainId, Robot};
use nalgebra::DMatrix;

/// Relative singular value below which a direction counts as unidentifiable in the covariance.
pub const NULL_TOLERANCE: f64 = 1e-7;

/// A parameter the measurements cannot tell apart from a combination of others.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NullDirection {
    /// The dependent parameter (the one `Fix` freezes).
    pub parameter: String,
    /// Its Jacobian column as a combination of earlier free parameters' columns, physical units:
    /// changing `parameter` by 1 moves every prediction exactly as changing each of these by its
    /// coefficient does. Terms below 5 % (in column-equilibrated units) are left out.
    pub acts_as: Vec<(String, f64)>,
    /// The chains the dependency spans (arm names, `head`, `stereo head`), in layout order: more
    /// than one is a cross-chain dependency (a head-mount direction against both arms' first
    /// joints, say).
    pub chains: Vec<String>,
    /// Readable: `arm.d4 acts as +1.000 arm.d3`, with the chains when it spans several.
    pub description: String,
}

/// The chain a free variable's root slot belongs to, for reports.
fn chain_label(robot: &Robot, free: &FreeSet, k: usize) -> String {
    let rig = &robot.rig;
    match rig.chain_of(free.params[k].root) {
        Some(c) => rig.chain_name(c).to_string(),
        None => "stereo head".to_string(),
    }
}

/// The identifiability of a problem at a point.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Identifiability {
    /// Free variables.
    pub n_params: usize,
    /// Measurement rows (3 per pose).
    pub n_rows: usize,
    /// Numerical rank: the free variables that each add a direction the data can see.
    pub rank: usize,
    /// Largest over smallest singular value of the column-equilibrated Jacobian.
    pub condition_number: f64,
    /// Singular values of the column-equilibrated Jacobian, largest first.
    pub singular_values: Vec<f64>,
    /// The parameters the data cannot tell apart from others.
    pub null_directions: Vec<NullDirection>,
    /// Indices (into the free set) of the dependent parameters, in order: what `Fix` freezes.
    #[serde(skip)]
    pub dependent: Vec<usize>,
}

/// Singular values (descending) and right singular vectors (columns) of `j`.
fn svd_sorted(j: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let n = j.ncols();
    // An SVD of NaN or infinity does not terminate: report no information instead.
    if !j.iter().all(|v| v.is_finite()) || j.nrows() == 0 {
        return (vec![0.0; n], DMatrix::identity(n, n));
    }
    // A tall matrix: its singular values and right vectors are those of the n x n factor R of
    // J = Q R, which is much cheaper to decompose than J itself (and as accurate).
    let svd = if j.nrows() > n {
        j.clone().qr().r().svd(false, true)
    } else {
        j.clone().svd(false, true)
    };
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

/// A dependent column and its coefficients on the kept columns.
type Dependency = (usize, Vec<(usize, f64)>);

/// Relative size below which a column's part independent of the earlier columns counts as zero.
const DEPENDENT_TOLERANCE: f64 = 1e-6;

/// Size, relative to the largest column's, below which a column counts as zero (rounding: a
/// parameter that moves nothing has a column of order 1e-16 of the others').
const ZERO_COLUMN: f64 = 1e-9;

/// The free variables that are a chain's last joint offset while the frame at that chain's end
/// is free: the arm's last joint with every coordinate of its free fixture point (a turn of the
/// joint moves the point as a move of the point does), and the head's last joint with the
/// camera frame's six degrees of freedom (a turn of the joint turns the camera as a turn of the
/// camera frame does). Such an offset is a gauge of the frame, whatever the data: the walk
/// takes it after the frame, so that the offset is the one fixed. A joint's offset is what
/// carries over to other sessions, while the frame is refitted whenever the target is
/// re-grasped or the camera re-registered.
pub fn end_frame_gauges(robot: &Robot, free: &FreeSet) -> Vec<usize> {
    use crate::robot::{DhField, JointKind, MountId};
    let rig = &robot.rig;
    let is_free = |slot: usize| {
        free.params
            .iter()
            .any(|p| p.root == slot && p.followers.is_empty())
    };
    let last_offset = |chain: ChainId| -> Option<usize> {
        let joints = rig.joints(chain);
        let last = joints.len().checked_sub(1)?;
        let field = match joints[last].kind {
            JointKind::Revolute => DhField::Theta,
            JointKind::Prismatic => DhField::D,
        };
        let slot = rig.dh_index(chain, last, field);
        free.params
            .iter()
            .position(|p| p.root == slot && p.local.is_none())
    };
    let mut out = Vec::new();
    for arm in 0..rig.n_arms() {
        let f = rig.fixture_offset_of(arm);
        if (f..f + 3).all(is_free) {
            out.extend(last_offset(ChainId::Arm(arm)));
        }
    }
    let cam = rig.mount_offset(MountId::Camera);
    let camera_free = (0..3).all(|k| is_free(cam + k))
        && free.rotations.iter().any(|b| {
            b.of == super::free::RotationOf::Mount(MountId::Camera)
                && b.vars.iter().all(|v| v.is_some())
        });
    if camera_free {
        out.extend(last_offset(ChainId::Head));
    }
    out
}

/// Walks the columns in `order` (the free set's layout order: arm DH link by link, head DH,
/// mounts, fixture; with the [`end_frame_gauges`] last), keeping each column that adds a new
/// direction. Returns the kept indices and, for each dependent column, its coefficients on the
/// kept ones (column-equilibrated units).
fn dependent_columns(jn: &DMatrix<f64>, order: &[usize]) -> (Vec<usize>, Vec<Dependency>) {
    let n = jn.ncols();
    let mut basis: Vec<nalgebra::DVector<f64>> = Vec::new();
    let mut kept: Vec<usize> = Vec::new();
    let mut deps = Vec::new();
    if !jn.iter().all(|v| v.is_finite()) {
        return ((0..n).collect(), deps);
    }
    for &c in order {
        let col = jn.column(c).into_owned();
        let mut r = col.clone();
        // Gram-Schmidt twice keeps the orthogonality at machine precision.
        for _ in 0..2 {
            for q in &basis {
                let d = q.dot(&r);
                r.axpy(-d, q, 1.0);
            }
        }
        let norm = r.norm();
        if norm > DEPENDENT_TOLERANCE && col.norm() > 0.0 {
            basis.push(r / norm);
            kept.push(c);
        } else {
            // Coefficients of the column on the kept columns: least squares on their span.
            let k = jn.select_columns(&kept);
            // The kept columns are independent (each added a direction): QR least squares.
            let coef = if kept.is_empty() {
                nalgebra::DVector::zeros(0)
            } else {
                let m = kept.len();
                let qr = k.qr();
                let mut qtc = col.clone();
                qr.q_tr_mul(&mut qtc);
                qr.r()
                    .solve_upper_triangular(&qtc.rows(0, m).into_owned())
                    .unwrap_or_else(|| nalgebra::DVector::zeros(kept.len()))
            };
            deps.push((c, kept.iter().copied().zip(coef.iter().copied()).collect()));
        }
    }
    (kept, deps)
}

/// Analyses the measurement rows `j` (residual rows x free variables) of a problem.
pub fn analyse(robot: &Robot, free: &FreeSet, j: &DMatrix<f64>) -> Identifiability {
    let n = j.ncols();
    let mut jn = j.clone();
    let mut norms: Vec<f64> = (0..n).map(|c| jn.column(c).norm()).collect();
    // A column that is zero but for rounding (a joint whose axis passes through the ball: a turn of
    // it moves nothing) would be scaled up to a unit column of rounding noise and pass for a new
    // direction: it counts as zero.
    let largest = norms.iter().copied().fold(0.0, f64::max);
    for (c, norm) in norms.iter_mut().enumerate() {
        if *norm <= ZERO_COLUMN * largest {
            *norm = 0.0;
            jn.column_mut(c).fill(0.0);
        } else {
            jn.column_mut(c).scale_mut(1.0 / *norm);
        }
    }
    let (sv, _) = svd_sorted(&jn);
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let gauges = end_frame_gauges(robot, free);
    let order: Vec<usize> = (0..n)
        .filter(|c| !gauges.contains(c))
        .chain(gauges.iter().copied())
        .collect();
    let (kept, deps) = dependent_columns(&jn, &order);
    let dependent: Vec<usize> = deps.iter().map(|(c, _)| *c).collect();
    let null_directions = deps
        .into_iter()
        .map(|(c, coef)| {
            let mut chains = vec![chain_label(robot, free, c)];
            let mut terms: Vec<(String, f64, f64)> = coef
                .into_iter()
                .filter(|(_, a)| a.abs() >= 0.05)
                .map(|(k, a)| {
                    let ch = chain_label(robot, free, k);
                    if !chains.contains(&ch) {
                        chains.push(ch);
                    }
                    // Physical coefficient: J_c = sum a_k (|J_c| / |J_k|) J_k.
                    let b = if norms[k] > 0.0 {
                        a * norms[c] / norms[k]
                    } else {
                        0.0
                    };
                    (free.describe(robot, k), b, a.abs())
                })
                .collect();
            terms.sort_by(|x, y| y.2.total_cmp(&x.2));
            let parameter = free.describe(robot, c);
            let mut description = if terms.is_empty() {
                format!("{parameter} does not move the predictions at all")
            } else {
                format!(
                    "{parameter} acts as {}",
                    terms
                        .iter()
                        .map(|(nm, b, _)| format!("{b:+.3} {nm}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                )
            };
            if chains.len() > 1 {
                description.push_str(&format!(" (across chains: {})", chains.join(", ")));
            }
            if gauges.contains(&c) {
                description.push_str(
                    " (the last joint's offset is a gauge of the free frame at its chain's end: \
                     the frame takes it, the offset is fixed)",
                );
            }
            // A torso that carries the camera's chain and the seen arm moves both alike: what the
            // eye sees of the target does not change, whatever the data.
            let rig = &robot.rig;
            let on_torso = matches!(rig.chain_of(free.params[c].root), Some(ChainId::Torso));
            let carries_all = rig.on_torso(ChainId::Head)
                && (0..rig.n_arms()).all(|k| rig.on_torso(ChainId::Arm(k)));
            if on_torso && carries_all {
                description.push_str(
                    " (the torso carries the head and the arm: it moves the camera with the \
                     target, so the eye cannot see it; a gauge, fixed)",
                );
            }
            let stereo_root = robot.rig.stereo_offset();
            if free.params[c].root == stereo_root && !terms.is_empty() {
                description.push_str(
                    ": the stereo head's depth scale cannot be told from the free lengths; use the \
                     known ball radius (calibrate --use-radius) or leave a length fixed",
                );
            }
            NullDirection {
                parameter,
                acts_as: terms.into_iter().map(|(nm, b, _)| (nm, b)).collect(),
                chains,
                description,
            }
        })
        .collect();
    Identifiability {
        n_params: n,
        n_rows: j.nrows(),
        rank: kept.len(),
        condition_number: if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        },
        singular_values: sv,
        null_directions,
        dependent,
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
    let rows = measurement_rows.min(j.nrows());
    let svm = if rows == j.nrows() {
        sv.clone()
    } else {
        svd_sorted(&j.rows(0, rows).into_owned()).0
    };
    let m = rows.max(1) as f64;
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
