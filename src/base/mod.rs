//! The bottom layer: vocabulary every module may use, importing nothing of this crate.
//!
//! - [`Observation`] and [`Skipped`]: a measured pose, or a pose left out with its reason, as
//!   datasets, the simulation and the calibration all speak of them;
//! - [`rng`]: the deterministic random streams (one per name and index, never a shared generator);
//! - [`serde_f64`]: reading back the `null` JSON writes for a non-finite `f64`.

pub mod obs;
pub mod rng;
pub mod serde_f64;

pub use obs::{Observation, Skipped};
