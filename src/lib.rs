//! # handeye
//!
//! Hand-eye calibration of a robot arm against its own stereo eyes, after Nickels, Huber and
//! DiCicco, "Hand-Eye Calibration Using Active Vision" (NASA Robonaut, JPL modular manipulator),
//! and a simulation-backed harness that tests it.
//!
//! Data flows one way: scenario -> world -> depth maps -> detections -> dataset -> calibration ->
//! evaluation -> report. Inside, every quantity is `f64` in SI units (metres, radians); files say
//! which units they use.
#![warn(missing_docs)]

pub mod base;
pub mod calib;
pub mod cli;
pub mod depth;
pub mod detect;
pub mod io;
pub mod plan;
pub mod report;
pub mod robot;
pub mod scenario;
pub mod sim;
pub mod stereo;
