//! Measurement noise of a 3-D point as a stereo head sees it: much larger along the view ray than
//! across it. Used where a simulation skips the depth rendering (the calibration's own tests); the
//! full pipeline measures through depth maps instead.

use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard deviations of a measured point, m, at 1 m range; at range `r` (m) both are times
/// `r^range_power` (0: the same at every range; 2: as a stereo head's depth noise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointNoise {
    /// Across the view ray (per axis).
    pub lateral: f64,
    /// Along the view ray.
    pub along_ray: f64,
    /// How both grow with the range.
    pub range_power: f64,
}

impl PointNoise {
    /// The covariance of a measurement at `p` (eye frame).
    pub fn covariance(&self, p: &Vector3<f64>) -> Matrix3<f64> {
        let r = p.norm();
        let u = p / r;
        let uu = u * u.transpose();
        let g = if self.range_power == 0.0 {
            1.0
        } else {
            r.powf(self.range_power)
        };
        (uu * self.along_ray.powi(2) + (Matrix3::identity() - uu) * self.lateral.powi(2)) * (g * g)
    }

    /// A noisy measurement of `p` and its covariance.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        p: &Vector3<f64>,
        rng: &mut R,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let cov = self.covariance(p);
        let l = cov.cholesky().map(|c| c.l()).unwrap_or_else(Matrix3::zeros);
        let z = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
        (p + l * z, cov)
    }
}
