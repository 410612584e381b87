//! Statistics over world seeds: one seed is one draw of the world, and a metric over seeds is its
//! values' median, spread, mean and standard deviation ([`Stat`]). The bottom of the scenario
//! module: it imports nothing of it.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, StudentsT};

/// A quantile of sorted values (linear interpolation between order statistics); NaN if empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let x = q.clamp(0.0, 1.0) * (n - 1) as f64;
            let i = x.floor() as usize;
            let j = (i + 1).min(n - 1);
            sorted[i] + (sorted[j] - sorted[i]) * (x - i as f64)
        }
    }
}

/// Seeds from which the spread is p10-p90 rather than min-max.
pub const QUANTILE_SPREAD_FROM: usize = 10;

/// A metric over seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Per seed, in seed order (null where the seed could not give it).
    pub values: Vec<Option<f64>>,
    /// Median over seeds.
    pub median: f64,
    /// The spread's low end: the smallest value, or the 10th percentile from 10 seeds on.
    pub lo: f64,
    /// Its high end: the largest, or the 90th percentile.
    pub hi: f64,
    /// Mean.
    pub mean: f64,
    /// Standard deviation over seeds (n - 1).
    pub sd: f64,
}

impl Stat {
    /// The statistics of per-seed values (non-finite values count as missing).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Stat {
        let values: Vec<Option<f64>> = values
            .into_iter()
            .map(|v| v.is_finite().then_some(v))
            .collect();
        let mut s: Vec<f64> = values.iter().flatten().copied().collect();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let mean = if n == 0 {
            f64::NAN
        } else {
            s.iter().sum::<f64>() / n as f64
        };
        let sd = if n > 1 {
            (s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        let (lo, hi) = if n >= QUANTILE_SPREAD_FROM {
            (quantile(&s, 0.1), quantile(&s, 0.9))
        } else {
            (
                s.first().copied().unwrap_or(f64::NAN),
                s.last().copied().unwrap_or(f64::NAN),
            )
        };
        Stat {
            values,
            median: quantile(&s, 0.5),
            lo,
            hi,
            mean,
            sd,
        }
    }

    /// Seeds that gave a value.
    pub fn n(&self) -> usize {
        self.values.iter().flatten().count()
    }

    /// Standard error of the mean.
    pub fn se(&self) -> f64 {
        self.sd / (self.n().max(1) as f64).sqrt()
    }

    /// `14.80 (14.1-15.6)`: the median and the spread, with `digits` decimals, `scale` applied.
    pub fn show(&self, scale: f64, digits: usize) -> String {
        if self.n() <= 1 {
            return format!("{:.*}", digits, self.median * scale);
        }
        format!(
            "{:.*} ({:.*}-{:.*})",
            digits,
            self.median * scale,
            digits,
            self.lo * scale,
            digits,
            self.hi * scale
        )
    }
}

/// Which spread [`Stat`] gives for `n` seeds, in words.
pub fn spread_name(n: usize) -> &'static str {
    if n >= QUANTILE_SPREAD_FROM {
        "p10-p90"
    } else {
        "min-max"
    }
}

/// Student's t quantile with `df` degrees of freedom (the normal's for df = infinity).
pub fn t_quantile(df: usize, p: f64) -> f64 {
    StudentsT::new(0.0, 1.0, df.max(1) as f64)
        .map(|t| t.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}

/// The chi-square quantile with `dof` degrees of freedom.
pub fn chi2_quantile(dof: usize, p: f64) -> f64 {
    ChiSquared::new(dof.max(1) as f64)
        .map(|c| c.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}
