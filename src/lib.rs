//! # handeye
//!
//! Hand-eye calibration of a robot arm against its own stereo eyes, after Nickels, Huber and
//! DiCicco, "Hand-Eye Calibration Using Active Vision" (NASA Robonaut, JPL modular manipulator),
//! and a simulation-backed harness that tests it.
//!
//! Data flows one way: scenario -> world -> depth maps -> detections -> dataset -> calibration ->
//! evaluation -> report. Inside, every quantity is `f64` in SI units (metres, radians); files say
//! which units they use.
//!
//! ## Quick start
//!
//! Load a robot file and calibrate it from observations (here the day-2 robot seen without
//! noise at a dozen poses; from a real robot they come from [`detect`] on its depth images, or
//! from [`io`]'s datasets and logs). Daily calibration fits the joint offsets only:
//!
//! ```
//! use handeye::calib::{calibrate, CalibOptions, Mode, Observation, Selection, Start};
//! use handeye::robot::Robot;
//! let robot = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/robonaut_unit_a.json"))?;
//! let truth = robot.params(Some("daily_ds2"))?; // what the robot really is today
//! let start = robot.params(Some("full_ds1"))?; // what we believed (the paper's Table 3)
//! let obs: Vec<Observation> = (0..12)
//!     .map(|i| {
//!         let t = i as f64 / 12.0;
//!         let q_arm = vec![-0.6 + 0.5 * t, 1.2 + 0.6 * t, 0.3 - t, -1.2 + t, 0.5 - t, 0.3 - 0.5 * t, -0.3 + 0.6 * t];
//!         let q_head = vec![-0.3 + 0.6 * t, -0.2 + 0.3 * t, 0.0];
//!         let seen = robot.rig.fixture_in_eye(truth, &q_arm, &q_head).unwrap();
//!         Observation::new(format!("p{i}"), 0, q_arm, q_head, seen)
//!     })
//!     .collect();
//! let opts = CalibOptions {
//!     selection: Selection::Mode { mode: Mode::Daily, extras: Default::default() },
//!     ..Default::default()
//! };
//! let cal = calibrate(&robot, Start::new(start, "full_ds1"), &obs, &opts)?;
//! assert!(cal.train.before.mean > 0.01); // centimetres off before
//! assert!(cal.train.after.mean < 1e-6); // the offsets recovered
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Find the calibration ball in a depth map, seeded where the kinematics predicts it:
//!
//! ```
//! use handeye::depth::DepthMap;
//! use handeye::detect::{find_ball, FinderConfig};
//! use handeye::robot::Intrinsics;
//! use nalgebra::Vector3;
//! let k = Intrinsics { width: 160, height: 120, fx: 150.0, fy: 150.0, cx: 79.5, cy: 59.5 };
//! let (c, r) = (Vector3::new(0.02, -0.01, 0.8), 0.04); // a 4 cm ball 0.8 m away
//! let mut map = DepthMap::empty(160, 120);
//! for v in 0..120 {
//!     for u in 0..160 {
//!         // Each pixel's ray against the sphere: its nearer hit's z-depth.
//!         let a = k.ray(u as f64, v as f64);
//!         let (aa, b, cc) = (a.dot(&a), a.dot(&c), c.dot(&c) - r * r);
//!         if b * b >= aa * cc {
//!             map.data[v * 160 + u] = ((b - (b * b - aa * cc).sqrt()) / aa) as f32;
//!         }
//!     }
//! }
//! let seed = c + Vector3::new(0.05, 0.03, -0.04); // the prediction, 7 cm off
//! let found = find_ball(&map, &k, r, &seed, &FinderConfig::default())?;
//! assert!((found.ball().expect("a ball").center - c).norm() < 1e-4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
#![cfg_attr(
    feature = "sim",
    doc = r#"Run a scenario of the simulated world on its seeds and judge it, as `handeye suite` does
([`scenario::suite`]; minutes of CPU, so not run here):

```no_run
use handeye::scenario::{run::RunOptions, suite::run_seeds, Scenario};
let sc = Scenario::load("scenarios/robonaut_table1.json".as_ref())?;
let (summary, _) = run_seeds(&sc, &sc.seeds, &RunOptions::quiet(), false)?;
for check in &summary.checks {
    println!("{} {} {}: {:?}", check.kind.as_str(), check.subject, check.metric, check.verdict);
}
assert!(summary.pass());
# Ok::<(), Box<dyn std::error::Error>>(())
```"#
)]
//!
//! The modules, bottom first: [`base`] (observations, random streams), [`robot`] (models, MDH
//! kinematics, Jacobians), [`depth`] and [`stereo`] (depth maps, the semi-global matcher),
//! [`io`] (files), [`sim`] (the synthetic world), [`detect`] (the BallFinder), [`calib`]
//! (calibration), [`plan`] (choosing poses), [`scenario`] (suites, expectations, baselines),
//! [`report`] (tables, plots). ARCHITECTURE.md says what each owns and may import.
//!
//! ## Features
//!
//! The core (`base`, `robot`, `depth`, `stereo`, `detect`, `calib`, `io` and `report`'s tables)
//! needs none of the default features, so a program that only calibrates or finds balls builds
//! with `default-features = false`, without the simulator's, ROS's, the plots' or the command
//! line's crates:
//! - `sim`: the simulated world ([`sim`]: rapier and parry), the pose planner ([`plan`]) and the
//!   scenario harness ([`scenario`], `report::scenario`, `report::suite`); turns on `plots`.
//! - `ros`: ROS 2 bags in (`io::bag`: mcap, cdr) and Foxglove scenes out (`report::foxglove`).
//! - `plots`: SVG plots (`report::plots`: plotters).
//! - `cli`: the `handeye` binary (clap, indicatif, anyhow) and the clap derives on the enums it
//!   parses ([`detect::Preset`]); turns on the three others.
#![warn(missing_docs)]

pub mod base;
pub mod calib;
pub mod depth;
pub mod detect;
pub mod io;
#[cfg(feature = "sim")]
pub mod plan;
pub mod report;
pub mod robot;
#[cfg(feature = "sim")]
pub mod scenario;
#[cfg(feature = "sim")]
pub mod sim;
pub mod stereo;
