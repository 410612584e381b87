//! JSON cannot hold NaN or infinities: `serde_json` writes them as `null`. A report read back
//! (a shard's seed reports, merged by `handeye merge`) takes `null` as NaN through
//! [`number_or_nan`], so a value the run could not give stays missing rather than failing the read.
//! Every statistic over seeds counts non-finite values as missing, so NaN and infinity read back
//! as NaN give the same summaries.

use serde::{Deserialize, Deserializer};

/// An `f64` field written by `serde_json`: a number, or `null` for a non-finite value (read as
/// NaN). Use as `#[serde(deserialize_with = "crate::base::serde_f64::number_or_nan")]`.
pub fn number_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize, Debug)]
    struct T {
        #[serde(deserialize_with = "super::number_or_nan")]
        x: f64,
    }

    #[test]
    fn numbers_round_trip_and_non_finite_values_read_back_as_nan() {
        for x in [0.1 + 0.2, -1.0e-300, 12345.678901234567] {
            let text = serde_json::to_string(&T { x }).unwrap();
            let back: T = serde_json::from_str(&text).unwrap();
            assert_eq!(back.x.to_bits(), x.to_bits(), "{text}");
        }
        for x in [f64::NAN, f64::INFINITY] {
            let text = serde_json::to_string(&T { x }).unwrap();
            assert_eq!(text, r#"{"x":null}"#);
            let back: T = serde_json::from_str(&text).unwrap();
            assert!(back.x.is_nan());
        }
        assert!(serde_json::from_str::<T>(r#"{"x":"a"}"#).is_err());
    }
}
