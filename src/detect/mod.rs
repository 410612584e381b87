//! The BallFinder: the paper's Sphere Hough Transform on a depth map, then a known-radius fit along
//! each pixel's ray.
//!
//! Steps (see each module): [`region`] prunes the map to a sphere around the seed (the kinematic
//! prediction) and keeps connected surfaces of at least a fraction of the ball's expected pixel
//! count; [`hough`] votes for centres in a Cartesian accumulator (the paper: every point votes for M
//! random centres on a sphere of the known radius around it; the default votes only along the local
//! normal, behind the surface); [`fit`] refines the peak by least squares on the depth along each
//! pixel's ray with a robust loss, and reports the centre's covariance.
//!
//! ```
//! use handeye::depth::DepthMap;
//! use handeye::detect::{find_ball, FinderConfig};
//! use handeye::robot::Intrinsics;
//! use nalgebra::Vector3;
//! // A 4 cm ball 0.8 m in front of a camera, rendered by hand (no noise).
//! let k = Intrinsics { width: 160, height: 120, fx: 150.0, fy: 150.0, cx: 79.5, cy: 59.5 };
//! let c = Vector3::new(0.02, -0.01, 0.8);
//! let mut map = DepthMap::empty(160, 120);
//! for v in 0..120 {
//!     for u in 0..160 {
//!         let a = k.ray(u as f64, v as f64);
//!         let (aa, b, cc) = (a.dot(&a), a.dot(&c), c.dot(&c) - 0.04 * 0.04);
//!         let disc = b * b - aa * cc;
//!         if disc >= 0.0 {
//!             map.data[v * 160 + u] = ((b - disc.sqrt()) / aa) as f32;
//!         }
//!     }
//! }
//! let seed = c + Vector3::new(0.05, 0.03, -0.04); // the kinematic prediction, 7 cm off
//! let d = find_ball(&map, &k, 0.04, &seed, &FinderConfig::default()).unwrap();
//! let ball = d.ball().expect("found");
//! assert!((ball.center - c).norm() < 1e-4);
//! ```

pub mod crb;
pub mod dataset;
pub mod fit;
pub mod hough;
pub mod measure;
pub mod region;

pub use measure::{measure_frame, Missed, Unmeasured};

use crate::depth::DepthMap;
use crate::robot::Intrinsics;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The two finders: the paper's, and this project's default.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The paper's BallFinder: prune, regions, full-sphere Hough voting, the best cell's centre.
    Paper,
    /// Directed voting, a sub-cell peak, then the known-radius ray fit with a robust loss.
    Default,
}

/// OpenCV's StereoSGBM (MODE_SGBM, 9 px block, P1 = 8 x 81, P2 = 32 x 81) as the fit models it:
/// the share of a uniform window's second moment its flattening of a curved surface has, and how
/// far down the image it carries a surface (its paths come from above, never from below).
/// Measured once on its output (the project's matcher is OpenCV's bit for bit) on Table 1's world
/// with the head as calibrated, seed 1, 40 poses of DS1: the values that leave the fitted centre
/// unbiased along the ray and in the image's y; every other seed, world and hand is a prediction
/// (`tests/stereo_world.rs`).
pub const SGBM_FLATTENING: f64 = 0.5;
/// See [`SGBM_FLATTENING`].
pub const SGBM_VERTICAL_LAG_PX: f64 = 0.65;
/// OpenCV's StereoSGBM correlates its errors farther than its block: its paths carry each
/// pixel's cost along whole rows and diagonals. The finder's covariance takes its window this
/// many times the block (`FinderConfig::correlation_scale`). Measured once, on the ideal world
/// with the rendered head (`scenarios/studies/robonaut_ideal_matcher.json`), seed 1, DS1: 1.1 (a
/// 10 px box for the 9 px block) leaves the error over the reported covariance at 1.02 (1.12 with
/// the block's own 9 px, 0.93 with 11 px).
pub const SGBM_CORRELATION_SCALE: f64 = 1.1;

/// BallFinder settings. Lengths in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FinderConfig {
    /// Which algorithm.
    #[schemars(with = "String")]
    pub preset: Preset,
    /// Points farther than this from the seed are ignored, m (wide enough for 15 cm prediction
    /// errors plus the ball).
    pub prune_radius_m: f64,
    /// Neighbouring pixels whose depths differ by more than this are not connected, m.
    pub continuity_m: f64,
    /// A connected region is kept if it has at least this fraction of the ball's expected pixels.
    pub min_region_fraction: f64,
    /// Hough accumulator cell size, m.
    pub cell_m: f64,
    /// Votes per point: the paper's random centres on the sphere around it.
    pub paper_votes_per_point: usize,
    /// Votes per point of the default finder, spread over a small cone around the local normal.
    pub directed_votes_per_point: usize,
    /// Half-angle of that cone, deg.
    pub directed_cone_deg: f64,
    /// For a ball expected to cover at least 1000 pixels, the default finder prunes, grows regions
    /// and votes on every `vote_stride`-th row and column (each vote weighs the surface its pixels
    /// see, so the accumulator is the same up to noise); the fit uses every pixel. The paper's
    /// finder, and the default on smaller balls, use every pixel throughout.
    pub vote_stride: u32,
    /// The default finder fits up to this many Hough candidates (at least `candidate_fraction` of
    /// the best cell's votes, farther than the radius from each other) and keeps the one that looks
    /// most like the ball; the paper's finder takes the best cell.
    pub candidates: usize,
    /// See `candidates`.
    pub candidate_fraction: f64,
    /// A candidate is the ball only if a free-radius fit over its pixels finds the known radius:
    /// `|r_fit - r| <= 3.5 sqrt(sd^2 + (radius_tolerance r)^2)`, this fraction allowing for the
    /// stereo head's own scale errors. A link's rounded end seen end-on or the hand differ by a few
    /// percent with a tiny sd; they would win otherwise.
    pub radius_tolerance: f64,
    /// Ambiguous when a second candidate farther than the radius from the winner has at least this
    /// fraction of its support (the default: not found, two balls of the same radius) or of its
    /// votes (the paper's finder, which still takes the best cell, marked weak).
    pub ambiguity_ratio: f64,
    /// A rival whose free radius is measured (enough independent pixels) and within the radius
    /// check makes the detection ambiguous from this fraction of the winner's support on: two
    /// balls of the fixture's radius.
    pub ball_rival_ratio: f64,
    /// A candidate counts as a ball (to win, or to make the frame ambiguous) when it measures its
    /// radius to this fraction of it (standard deviation), or has the Hough votes of one
    /// (`rival_votes_ratio`):
    /// a ball measures 0.8-3.5 % in full view on a real matcher's depth, up to 10 % far away or
    /// partly hidden; a patch of a hand or a rounded glove 9 % to several times the radius, and
    /// 30-60 % of the ball's votes.
    pub rival_radius_sd: f64,
    /// A candidate that measures no radius to `rival_radius_sd` is a ball only with at least this
    /// share of the most Hough votes any candidate gathered (and a radius measured to three times
    /// that).
    pub rival_votes_ratio: f64,
    /// A candidate too small to measure a radius (fewer than 10 independent measurements) is a
    /// ball only with a silhouette: at most this share of the ring just outside its rim at its
    /// rim's depth ([`fit::continuation`]).
    pub rival_max_continuation: f64,
    /// The fit uses pixels whose surface normal is within this angle of the viewing ray, deg
    /// (the limb is where mixed pixels and grazing dropouts are).
    pub max_incidence_deg: f64,
    /// The robust loss's scale (Cauchy), in standard deviations of the depth noise.
    pub robust_k: f64,
    /// The depth comes from a block matcher, which reports each pixel about a weighted mean of
    /// the disparity over its window (`noise_correlation_px`): curved surfaces come out flatter,
    /// and the fit models it (see `fit::Model`). This is the weighting's second moment as a share
    /// of a uniform window's (1: a box-filter block matcher; 0: no flattening, a pixel-wise
    /// sensor).
    pub flattening: f64,
    /// A matcher whose paths run down the image but not up (OpenCV's StereoSGBM in its default
    /// MODE_SGBM: left to right, right to left and the three from the row above) carries each
    /// row's disparity a little way down: the surface it reports sits this many pixels below the
    /// true one. The fit reads each pixel as seen along the ray this far above it.
    pub vertical_lag_px: f64,
    /// The stereo matcher's window, px: its noise is correlated over it (the flattening model's
    /// window, and with `correlation_scale` the box the reported covariance's sandwich assumes;
    /// roughly, N pixels carry the information of N / window^2 independent ones).
    pub noise_correlation_px: f64,
    /// The reported covariance takes the noise correlated over a box of this many times
    /// `noise_correlation_px` (1: a block matcher's own window; more for a matcher whose errors
    /// spread farther, [`SGBM_CORRELATION_SCALE`]).
    pub correlation_scale: f64,
    /// Depth noise at 1 m, m: `sigma_z(z) = sigma_z_1m z^2` (for weights and the reported
    /// covariance when too few pixels estimate it); 0 = estimate from the residuals.
    pub sigma_z_at_1m_m: f64,
}

impl Default for FinderConfig {
    fn default() -> Self {
        FinderConfig {
            preset: Preset::Default,
            prune_radius_m: 0.25,
            continuity_m: 0.02,
            min_region_fraction: 0.2,
            cell_m: 0.01,
            paper_votes_per_point: 150,
            directed_votes_per_point: 7,
            directed_cone_deg: 10.0,
            vote_stride: 2,
            candidates: 5,
            candidate_fraction: 0.25,
            radius_tolerance: 0.015,
            ambiguity_ratio: 0.8,
            ball_rival_ratio: 0.4,
            rival_radius_sd: 0.08,
            flattening: 0.0,
            vertical_lag_px: 0.0,
            rival_votes_ratio: 0.65,
            rival_max_continuation: 0.5,
            max_incidence_deg: 70.0,
            robust_k: 3.0,
            noise_correlation_px: 1.0,
            correlation_scale: 1.0,
            sigma_z_at_1m_m: 0.0,
        }
    }
}

impl FinderConfig {
    /// The default finder for a stereo camera as its user describes it: the matcher's window
    /// from the camera's description (1 px when unknown); the depth noise level is estimated from
    /// each fit's residuals, never given.
    pub fn for_camera(stereo: &crate::robot::Stereo) -> FinderConfig {
        let (flattening, vertical_lag_px, correlation_scale) = match stereo.matcher {
            Some(crate::robot::StereoMatcher::OpencvSgbm) => (
                SGBM_FLATTENING,
                SGBM_VERTICAL_LAG_PX,
                SGBM_CORRELATION_SCALE,
            ),
            Some(crate::robot::StereoMatcher::BlockMatching) => (1.0, 0.0, 1.0),
            None => (0.0, 0.0, 1.0),
        };
        FinderConfig {
            noise_correlation_px: stereo.matcher_window_px.unwrap_or(1.0),
            flattening,
            vertical_lag_px,
            correlation_scale,
            ..FinderConfig::default()
        }
    }

    /// The paper's finder with otherwise default settings.
    pub fn paper() -> FinderConfig {
        FinderConfig {
            preset: Preset::Paper,
            ..FinderConfig::default()
        }
    }

    /// Checks every value; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be positive"))
            }
        };
        pos("prune_radius_m", self.prune_radius_m)?;
        pos("continuity_m", self.continuity_m)?;
        pos("cell_m", self.cell_m)?;
        pos("robust_k", self.robust_k)?;
        pos("noise_correlation_px", self.noise_correlation_px)?;
        pos("correlation_scale", self.correlation_scale)?;
        if self.noise_correlation_px * self.correlation_scale > 64.0 {
            return Err(format!(
                "noise_correlation_px x correlation_scale = {}: at most 64 px (no stereo matcher \
                 correlates its errors farther)",
                self.noise_correlation_px * self.correlation_scale
            ));
        }
        pos("radius_tolerance", self.radius_tolerance)?;
        if !(0.0..=1.0).contains(&self.min_region_fraction) {
            return Err(format!(
                "min_region_fraction = {}: must be in [0, 1]",
                self.min_region_fraction
            ));
        }
        pos("rival_radius_sd", self.rival_radius_sd)?;
        if !(self.vertical_lag_px.is_finite() && self.vertical_lag_px.abs() <= 5.0) {
            return Err(format!(
                "vertical_lag_px = {}: must be within +-5 px",
                self.vertical_lag_px
            ));
        }
        if !(self.flattening.is_finite() && self.flattening >= 0.0) {
            return Err(format!(
                "flattening = {}: must be a non-negative share",
                self.flattening
            ));
        }
        if !(0.0..=1.0).contains(&self.rival_max_continuation) {
            return Err(format!(
                "rival_max_continuation = {}: must be in [0, 1]",
                self.rival_max_continuation
            ));
        }
        if !(self.rival_votes_ratio > 0.0 && self.rival_votes_ratio <= 1.0) {
            return Err(format!(
                "rival_votes_ratio = {}: must be in (0, 1]",
                self.rival_votes_ratio
            ));
        }
        if !(self.ball_rival_ratio > 0.0 && self.ball_rival_ratio <= 1.0) {
            return Err(format!(
                "ball_rival_ratio = {}: must be in (0, 1]",
                self.ball_rival_ratio
            ));
        }
        if !(self.ambiguity_ratio > 0.0 && self.ambiguity_ratio <= 1.0) {
            return Err(format!(
                "ambiguity_ratio = {}: must be in (0, 1]",
                self.ambiguity_ratio
            ));
        }
        if !(self.max_incidence_deg > 0.0 && self.max_incidence_deg <= 90.0) {
            return Err(format!(
                "max_incidence_deg = {}: must be in (0, 90]",
                self.max_incidence_deg
            ));
        }
        if !(self.directed_cone_deg >= 0.0 && self.directed_cone_deg < 90.0) {
            return Err(format!(
                "directed_cone_deg = {}: must be in [0, 90)",
                self.directed_cone_deg
            ));
        }
        if self.vote_stride == 0 || self.vote_stride > 8 {
            return Err(format!(
                "vote_stride = {}: must be in 1..=8",
                self.vote_stride
            ));
        }
        if self.candidates == 0 {
            return Err("candidates must be at least 1".into());
        }
        if !(self.candidate_fraction > 0.0 && self.candidate_fraction <= 1.0) {
            return Err(format!(
                "candidate_fraction = {}: must be in (0, 1]",
                self.candidate_fraction
            ));
        }
        if self.paper_votes_per_point == 0 || self.directed_votes_per_point == 0 {
            return Err("votes per point must be at least 1".into());
        }
        if !(self.sigma_z_at_1m_m.is_finite() && self.sigma_z_at_1m_m >= 0.0) {
            return Err(format!(
                "sigma_z_at_1m_m = {}: must be >= 0",
                self.sigma_z_at_1m_m
            ));
        }
        Ok(())
    }
}

/// How much to trust a detection.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quality {
    /// Many inliers, a residual RMS consistent with the noise.
    Good,
    /// Found, but with few inliers or a large residual: use with care.
    Weak,
}

/// Why no ball was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NotFound {
    /// No depth data within the prune sphere around the seed.
    NothingNearSeed,
    /// No connected surface large enough to be the ball.
    RegionTooSmall,
    /// No cell gathered votes.
    NoVotes,
    /// Two distant peaks of similar strength.
    AmbiguousPeak,
    /// The refinement did not converge or left too few inliers.
    FitDiverged,
    /// Every candidate's surface is a sphere of another radius (a hand, a link's end, another ball).
    WrongRadius,
}

impl NotFound {
    /// Every reason, in the order of [`NotFound::index`].
    pub const ALL: [NotFound; 6] = [
        NotFound::NothingNearSeed,
        NotFound::RegionTooSmall,
        NotFound::NoVotes,
        NotFound::AmbiguousPeak,
        NotFound::FitDiverged,
        NotFound::WrongRadius,
    ];

    /// Its place in [`NotFound::ALL`] (an exhaustive match: a new reason does not compile until
    /// it has one, and a unit test holds `ALL` to it).
    pub fn index(self) -> usize {
        match self {
            NotFound::NothingNearSeed => 0,
            NotFound::RegionTooSmall => 1,
            NotFound::NoVotes => 2,
            NotFound::AmbiguousPeak => 3,
            NotFound::FitDiverged => 4,
            NotFound::WrongRadius => 5,
        }
    }

    /// A sentence for reports.
    pub fn describe(self) -> &'static str {
        match self {
            NotFound::NothingNearSeed => "nothing near the seed: no depth data within the prune radius",
            NotFound::RegionTooSmall => "region too small: no connected surface near the seed has enough pixels to be the ball",
            NotFound::NoVotes => "no Hough votes",
            NotFound::AmbiguousPeak => "ambiguous peak: two distant candidate centres with similar votes",
            NotFound::FitDiverged => "fit diverged: the refinement did not converge or kept too few inliers",
            NotFound::WrongRadius => "wrong radius: the round surfaces near the seed are spheres of another radius than the ball's",
        }
    }
}

/// A ball the finder found.
#[derive(Clone, Debug, PartialEq)]
pub struct Ball {
    /// Its centre in the camera's optical frame, m.
    pub center: Vector3<f64>,
    /// The centre's covariance, m^2 (the paper's finder gives none).
    pub covariance: Option<Matrix3<f64>>,
    /// Pixels the fit used (for the paper's finder, the points that voted).
    pub inliers: usize,
    /// RMS of the fit's depth residuals, m (NaN for the paper's finder, which fits nothing).
    pub rms: f64,
    /// The radius a free-radius fit over the ball's pixels found and its standard deviation, m,
    /// when the pixels carry enough independent measurements (10) to tell; None for the paper's
    /// finder.
    pub radius: Option<(f64, f64)>,
    /// Trust.
    pub quality: Quality,
}

/// What the Hough stage saw, found or not: for reports and the paper's Figure 4.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Evidence {
    /// Votes in the winning cell: points for the paper's finder; for the default, the surface area
    /// (cm^2) whose normals point there (about the visible cap's area for a ball).
    pub votes: f64,
    /// The Hough peak before refinement (the paper's answer), if there was one.
    pub peak: Option<Vector3<f64>>,
    /// The vote slice through the peak: (rows, columns, counts) over the accumulator's x-y plane
    /// at the peak's z.
    pub slice: Option<(usize, usize, Vec<f32>)>,
}

/// A BallFinder result: a ball, or the reason there is none. Either way, the Hough stage's
/// evidence.
#[derive(Clone, Debug, PartialEq)]
pub enum Detection {
    /// A ball was found.
    Found {
        /// The ball.
        ball: Ball,
        /// What the Hough stage saw.
        evidence: Evidence,
    },
    /// No ball was found.
    NotFound {
        /// Why.
        reason: NotFound,
        /// What the Hough stage saw.
        evidence: Evidence,
    },
}

impl Detection {
    /// The detection as `handeye find-ball --json` writes it: found, the centre (m), inliers,
    /// votes, the fit's RMS (m; null where it has none), quality, covariance (m^2, row by row,
    /// where the finder gives one), the `preset` that found it; or found false with the reason in
    /// words and as its code.
    ///
    /// ```
    /// # use handeye::detect::{Detection, Evidence, NotFound, Preset};
    /// let evidence = Evidence { votes: 0.0, peak: None, slice: None };
    /// let d = Detection::NotFound { reason: NotFound::NothingNearSeed, evidence };
    /// let v = d.to_json(Preset::Default);
    /// assert_eq!((v["found"].as_bool(), v["code"].as_str()), (Some(false), Some("nothing_near_seed")));
    /// ```
    pub fn to_json(&self, preset: Preset) -> serde_json::Value {
        let votes = self.evidence().votes;
        let rms_json = |rms: f64| rms.is_finite().then_some(rms);
        match self {
            Detection::Found { ball, .. } => {
                let c = ball.center;
                let mut v = serde_json::json!({
                    "found": true,
                    "center_m": [c.x, c.y, c.z],
                    "inliers": ball.inliers,
                    "votes": votes,
                    "rms_m": rms_json(ball.rms),
                    "quality": ball.quality,
                    "preset": preset,
                });
                if let Some(cov) = ball.covariance {
                    v["covariance_m2"] = serde_json::json!((0..3)
                        .map(|r| (0..3).map(|c| cov[(r, c)]).collect::<Vec<_>>())
                        .collect::<Vec<_>>());
                }
                v
            }
            Detection::NotFound { reason, .. } => serde_json::json!({
                "found": false, "reason": reason.describe(), "code": reason, "preset": preset
            }),
        }
    }

    fn not_found(reason: NotFound, votes: f64, peak: Option<Vector3<f64>>) -> Detection {
        Detection::NotFound {
            reason,
            evidence: Evidence {
                votes,
                peak,
                slice: None,
            },
        }
    }

    /// The ball, if one was found.
    pub fn ball(&self) -> Option<&Ball> {
        match self {
            Detection::Found { ball, .. } => Some(ball),
            Detection::NotFound { .. } => None,
        }
    }

    /// The ball's centre, if one was found.
    pub fn center(&self) -> Option<Vector3<f64>> {
        self.ball().map(|b| b.center)
    }

    /// Why no ball was found (None when one was).
    pub fn reason(&self) -> Option<NotFound> {
        match self {
            Detection::Found { .. } => None,
            Detection::NotFound { reason, .. } => Some(*reason),
        }
    }

    /// What the Hough stage saw.
    pub fn evidence(&self) -> &Evidence {
        match self {
            Detection::Found { evidence, .. } | Detection::NotFound { evidence, .. } => evidence,
        }
    }
}

/// Input the finder cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FindError {
    /// Radius not a positive finite length.
    #[error("the ball radius {0} m must be a positive length")]
    Radius(f64),
    /// Map and camera disagree.
    #[error("{0}")]
    Size(String),
    /// The seed is not in front of the camera.
    #[error(
        "the seed ({0}, {1}, {2}) m is not in front of the camera (z must be positive and finite)"
    )]
    Seed(f64, f64, f64),
    /// A configuration value is invalid.
    #[error("finder configuration: {0}")]
    Config(String),
    /// Intrinsics are invalid.
    #[error("camera intrinsics: {0}")]
    Intrinsics(String),
}

/// The Hough accumulator's largest side, cells (200^3 cells of f32: 32 MB).
const MAX_CELLS_PER_AXIS: f64 = 200.0;

/// Expected ball pixels from which the default finder screens its candidates on a subsample.
const SCREEN_MIN_PIXELS: f64 = 1000.0;

/// The default finder's candidates: the Hough peaks, each fitted (screened on a subsample for a
/// big ball), their supports compared at one noise level. Each fit comes with the index of its
/// peak in the returned peaks; a detection instead when no candidate could be fitted.
fn candidate_fits(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    acc: &hough::Accumulator,
    expected: f64,
    cfg: &FinderConfig,
) -> Result<Candidates, Box<Detection>> {
    let cands = acc.candidates(cfg.candidates, cfg.candidate_fraction, radius);
    if cands.is_empty() {
        return Err(Box::new(Detection::not_found(NotFound::NoVotes, 0.0, None)));
    }
    // Fit every candidate; the ball is the one whose sphere the depth map supports best.
    // A big ball's candidates are screened on a subsample, and the winner gets the full fit
    // later; a small one's (few pixels: cheap, and a subsample would be too thin) are fitted in
    // full.
    let subsample = expected >= SCREEN_MIN_PIXELS;
    let mut fits: Vec<(fit::Fit, usize)> = cands
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let f = if subsample {
                fit::screen(map, k, radius, &p.refined, cfg)
            } else {
                fit::refine(map, k, radius, &p.refined, cfg)
            };
            f.map(|f| (f, i))
        })
        .collect();
    if fits.is_empty() {
        return Err(Box::new(Detection::not_found(
            NotFound::FitDiverged,
            cands[0].votes,
            Some(cands[0].refined),
        )));
    }
    // Without a given noise level each fit estimated its own, and a poor fit's is larger, which
    // widens its own tolerance: compare the candidates at the smallest (the ball's).
    if cfg.sigma_z_at_1m_m == 0.0 && fits.len() > 1 {
        let s = fits
            .iter()
            .map(|(f, _)| f.sigma_1m)
            .fold(f64::INFINITY, f64::min);
        for (f, _) in fits.iter_mut() {
            f.support = fit::support_with(map, k, radius, f, s, subsample, cfg);
        }
    }
    Ok(Candidates { fits, peaks: cands })
}

/// The Hough peaks and the fits of those that could be fitted (each with its peak's index).
struct Candidates {
    fits: Vec<(fit::Fit, usize)>,
    peaks: Vec<hough::Peak>,
}

/// The finder's inputs, checked: a positive radius, a map of the camera's size, a seed in front
/// of it, a valid configuration and an accumulator of bounded size.
fn check_inputs(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    seed: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Result<(), FindError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(FindError::Radius(radius));
    }
    k.validate().map_err(FindError::Intrinsics)?;
    map.check_size(k).map_err(FindError::Size)?;
    if map.data.len() != map.width as usize * map.height as usize {
        return Err(FindError::Size(format!(
            "the depth map holds {} values for {}x{} pixels",
            map.data.len(),
            map.width,
            map.height
        )));
    }
    if !(seed.iter().all(|v| v.is_finite()) && seed.z > 0.0) {
        return Err(FindError::Seed(seed.x, seed.y, seed.z));
    }
    cfg.validate().map_err(FindError::Config)?;
    // The accumulator is a cube of cells around the seed: keep it to a few million cells.
    let cells = (2.0 * (cfg.prune_radius_m + radius) / cfg.cell_m).ceil();
    if cells > MAX_CELLS_PER_AXIS {
        return Err(FindError::Config(format!(
            "cell_m = {} m is too fine for prune_radius_m = {} m and a {} m ball: the accumulator \
             would need {cells} cells per axis (at most {MAX_CELLS_PER_AXIS}); use cell_m >= {:.4}",
            cfg.cell_m,
            cfg.prune_radius_m,
            radius,
            2.0 * (cfg.prune_radius_m + radius) / MAX_CELLS_PER_AXIS
        )));
    }

    Ok(())
}

/// One of the default finder's candidates, for diagnosis (see [`explain`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// The Hough peak it was fitted from, m.
    pub peak: Vector3<f64>,
    /// Its votes.
    pub votes: f64,
    /// The fit (screened on a subsample for a big ball).
    pub fit: fit::Fit,
}

/// The default finder's candidates in `map` and how each fitted: why a frame was found
/// ambiguous, or which surface the finder took for the ball. Empty where the finder stops
/// before fitting (nothing near the seed, no region, no votes).
pub fn explain(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    seed: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Result<Vec<Candidate>, FindError> {
    check_inputs(map, k, radius, seed, cfg)?;
    let expected = region::expected_pixels(k, radius, seed.norm());
    let stride = if expected >= SCREEN_MIN_PIXELS {
        cfg.vote_stride
    } else {
        1
    };
    let pts = region::prune(map, k, seed, cfg.prune_radius_m, stride);
    let kept = region::large_regions(
        &pts,
        cfg.continuity_m,
        cfg.min_region_fraction * expected,
        stride,
    );
    if kept.is_empty() {
        return Ok(Vec::new());
    }
    let acc = hough::vote_directed(&pts, &kept, map, k, seed, radius, stride, cfg);
    Ok(match candidate_fits(map, k, radius, &acc, expected, cfg) {
        Ok(c) => c
            .fits
            .into_iter()
            .map(|(fit, i)| Candidate {
                peak: c.peaks[i].refined,
                votes: c.peaks[i].votes,
                fit,
            })
            .collect(),
        Err(_) => Vec::new(),
    })
}

/// The paper's answer: the best cell's centre whatever else voted (a distant rival with almost as
/// many votes only marks the detection weak).
fn paper_answer(
    acc: &hough::Accumulator,
    inliers: usize,
    radius: f64,
    cfg: &FinderConfig,
) -> Detection {
    let Some(peak) = acc.peak(radius, cfg.ambiguity_ratio) else {
        return Detection::not_found(NotFound::NoVotes, 0.0, None);
    };
    // The paper's BallFinder takes the best cell whatever else voted: a distant rival with
    // almost as many votes only marks the detection weak.
    Detection::Found {
        ball: Ball {
            center: peak.cell_center,
            covariance: None,
            inliers,
            rms: f64::NAN,
            radius: None,
            quality: if peak.ambiguous {
                Quality::Weak
            } else {
                Quality::Good
            },
        },
        evidence: Evidence {
            votes: peak.votes,
            peak: Some(peak.cell_center),
            slice: Some(acc.slice_at(&peak.cell)),
        },
    }
}

/// Finds the ball of radius `radius` (m) in `map`, seeded at `seed` (camera frame, m).
pub fn find_ball(
    map: &DepthMap,
    k: &Intrinsics,
    radius: f64,
    seed: &Vector3<f64>,
    cfg: &FinderConfig,
) -> Result<Detection, FindError> {
    check_inputs(map, k, radius, seed, cfg)?;
    // The paper's finder looks at every pixel; the default votes with every `vote_stride`-th row
    // and column (the fit then uses every pixel near each candidate).
    let expected = region::expected_pixels(k, radius, seed.norm());
    let stride = match cfg.preset {
        Preset::Default if expected >= SCREEN_MIN_PIXELS => cfg.vote_stride,
        _ => 1,
    };
    let pts = region::prune(map, k, seed, cfg.prune_radius_m, stride);
    if pts.is_empty() {
        return Ok(Detection::not_found(NotFound::NothingNearSeed, 0.0, None));
    }
    let kept = region::large_regions(
        &pts,
        cfg.continuity_m,
        cfg.min_region_fraction * expected,
        stride,
    );
    if kept.is_empty() {
        return Ok(Detection::not_found(NotFound::RegionTooSmall, 0.0, None));
    }
    let acc = match cfg.preset {
        Preset::Paper => hough::vote_sphere(&pts, &kept, seed, radius, cfg),
        Preset::Default => hough::vote_directed(&pts, &kept, map, k, seed, radius, stride, cfg),
    };
    if cfg.preset == Preset::Paper {
        return Ok(paper_answer(&acc, kept.len(), radius, cfg));
    }
    let Candidates { fits, peaks } = match candidate_fits(map, k, radius, &acc, expected, cfg) {
        Ok(x) => x,
        Err(d) => return Ok(*d),
    };
    let mut fits: Vec<(fit::Fit, &hough::Peak)> =
        fits.into_iter().map(|(f, i)| (f, &peaks[i])).collect();
    let subsample = expected >= SCREEN_MIN_PIXELS;
    // How many standard deviations the free radius is off (0 when it cannot be estimated, or
    // when the pixels carry fewer than 10 independent measurements: the matcher's correlated noise
    // then makes the radius's Gaussian error model unreliable).
    let radius_z = |f: &fit::Fit| {
        if f.independent < 10.0 {
            return 0.0;
        }
        let (r_hat, sd) = f.free_radius;
        let z = (r_hat - radius).abs() / sd.hypot(cfg.radius_tolerance * radius);
        if z.is_finite() {
            z
        } else {
            0.0
        }
    };
    // A ball: its radius where the pixels can measure one, and a radius measured to
    // `rival_radius_sd` or the Hough votes of one (`rival_votes_ratio` of the most any candidate
    // has, with a radius measured to three times that). A patch of a larger rounded surface (a
    // gloved hand) fits a sphere of the radius too, but measures no radius and gathers few votes:
    // its normals point at no one centre.
    // Where the pixels carry too few independent measurements to tell a radius (a small ball far
    // away), a ball is what has a silhouette: the ring just outside its rim does not show a
    // surface at its rim's depth, as a patch of a larger one (a turret's edge, a link's end
    // rounded by the matcher's window) does.
    let max_votes = fits.iter().map(|(_, p)| p.votes).fold(0.0, f64::max);
    let gap = cfg.noise_correlation_px / 2.0 + 2.0;
    let ball_like = |f: &fit::Fit, p: &hough::Peak| {
        let sd = f.free_radius.1;
        if f.independent < 10.0 {
            return fit::continuation(map, k, &f.center, radius, gap, None)
                <= cfg.rival_max_continuation;
        }
        sd <= cfg.rival_radius_sd * radius
            || (p.votes >= cfg.rival_votes_ratio * max_votes
                && sd <= 3.0 * cfg.rival_radius_sd * radius)
    };
    fits.retain(|(f, _)| radius_z(f) <= 3.5);
    if fits.is_empty() {
        return Ok(Detection::not_found(
            NotFound::WrongRadius,
            peaks[0].votes,
            Some(peaks[0].refined),
        ));
    }
    // The winner: the best supported, its support weighed by its share of the most Hough votes
    // (a ball both shows its cap and has its normals meet: a patch of a larger surface may fit as
    // well but gathers few votes).
    let score = |f: &fit::Fit, p: &hough::Peak| f.support * p.votes / max_votes.max(1e-12);
    fits.sort_by(|a, b| score(&b.0, b.1).total_cmp(&score(&a.0, a.1)));
    let (best, peak) = &fits[0];
    let free_radius = (best.independent >= 10.0
        && best.free_radius.0.is_finite()
        && best.free_radius.1.is_finite()
        && best.free_radius.1 > 0.0)
        .then_some(best.free_radius);
    // Ambiguous: a distant rival that is a ball of this radius too (see `ball_like`): as
    // convincing a ball, or one whose radius is measurably the ball's (enough independent pixels)
    // with a fair share of the winner's support: two balls of the radius, and no depth map can
    // say which is the fixture (a partly hidden fixture can look less like a ball than a stray
    // one in full view).
    let rival = fits[1..].iter().find(|(f, p)| {
        (f.center - best.center).norm() > radius
            && ball_like(f, p)
            && ((f.support >= cfg.ambiguity_ratio * best.support
                && f.quality == Quality::Good
                && radius_z(f) <= 2.0)
                || (f.independent >= 10.0 && f.support >= cfg.ball_rival_ratio * best.support))
    });
    if rival.is_some() {
        return Ok(Detection::not_found(
            NotFound::AmbiguousPeak,
            peak.votes,
            None,
        ));
    }
    let best = if subsample {
        fit::refine_chosen(map, k, radius, &best.center, cfg)
    } else {
        Some(best.clone())
    };
    let Some(best) = best else {
        return Ok(Detection::not_found(
            NotFound::FitDiverged,
            peak.votes,
            Some(peak.refined),
        ));
    };
    Ok(Detection::Found {
        ball: Ball {
            center: best.center,
            covariance: Some(best.covariance),
            inliers: best.inliers,
            rms: best.rms,
            quality: best.quality,
            radius: free_radius,
        },
        evidence: Evidence {
            votes: peak.votes,
            peak: Some(peak.refined),
            slice: Some(acc.slice_at(&peak.cell)),
        },
    })
}
