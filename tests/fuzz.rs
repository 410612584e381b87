//! Fuzzing every parser and the BallFinder with proptest-driven generators: valid inputs from the
//! repository (the corpus: robot files, scenarios, a dataset, a CSV log, depth images) mutated by
//! random byte edits and truncations, and random depth maps, intrinsics, seeds and radii for the
//! finder. The property is the project's rule: bad input is an error, never a panic.
//!
//! `PROPTEST_CASES` sets the number of cases per parser (256 by default in CI); a long local run:
//! `PROPTEST_CASES=20000 cargo test --release --test fuzz`.

use handeye::depth::DepthMap;
use handeye::detect::{find_ball, FinderConfig, Preset};
use handeye::robot::{Intrinsics, Robot};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn root(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A fresh file path per case (cases may run in parallel test threads).
fn scratch(ext: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!("handeye-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("{}.{ext}", N.fetch_add(1, Ordering::Relaxed)))
}

/// Byte edits: (position as a fraction of the length, what to do, a byte).
fn edits() -> impl Strategy<Value = Vec<(f64, u8, u8)>> {
    prop::collection::vec((0.0..1.0f64, 0u8..4, any::<u8>()), 1..8)
}

/// Applies the edits: 0 overwrite, 1 insert, 2 delete, 3 truncate here.
fn mutate(seed: &[u8], edits: &[(f64, u8, u8)]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for &(at, op, byte) in edits {
        if b.is_empty() {
            break;
        }
        let i = ((at * b.len() as f64) as usize).min(b.len() - 1);
        match op {
            0 => b[i] = byte,
            1 => b.insert(i, byte),
            2 => {
                b.remove(i);
            }
            _ => b.truncate(i),
        }
    }
    b
}

/// Some edits that keep JSON mostly well-formed: replace a digit by another token.
fn json_token() -> impl Strategy<Value = &'static str> {
    prop_oneof![
        Just("-1"),
        Just("0"),
        Just("1e308"),
        Just("-1e308"),
        Just("null"),
        Just("\"x\""),
        Just("[]"),
        Just("{}"),
        Just("1e-320"),
        Just("true")
    ]
}

fn replace_number(text: &str, at: f64, token: &str) -> String {
    let digits: Vec<usize> = text
        .char_indices()
        .filter(|(_, c)| c.is_ascii_digit())
        .map(|(i, _)| i)
        .collect();
    if digits.is_empty() {
        return text.to_string();
    }
    let i = digits[((at * digits.len() as f64) as usize).min(digits.len() - 1)];
    format!("{}{}{}", &text[..i], token, &text[i + 1..])
}

fn robot_seeds() -> Vec<Vec<u8>> {
    [
        "robots/robonaut_unit_a.json",
        "robots/jpl_modular_5dof.json",
        "fixtures/panda_mdh.json",
    ]
    .iter()
    .map(|p| std::fs::read(root(p)).unwrap())
    .collect()
}

proptest! {
    #[test]
    fn robot_files(which in 0usize..3, e in edits(), at in 0.0..1.0f64, tok in json_token(), structural in any::<bool>()) {
        let seed = &robot_seeds()[which];
        let bytes = if structural {
            mutate(seed, &e)
        } else {
            replace_number(std::str::from_utf8(seed).unwrap(), at, tok).into_bytes()
        };
        let f = scratch("json");
        std::fs::write(&f, &bytes).unwrap();
        if let Ok(r) = Robot::load(&f) {
            // Whatever loads must be usable: every set evaluates without a panic.
            let p = r.params(None).unwrap().clone();
            let qa = vec![0.1; r.rig.joints(handeye::robot::ChainId::Arm(0)).len()];
            let qh = vec![0.0; r.rig.joints(handeye::robot::ChainId::Head).len()];
            let _ = r.rig.fixture_in_eye(&p, &qa, &qh);
            let _ = r.to_json();
        }
    }

    #[test]
    fn scenario_files(which in 0usize..2, at in 0.0..1.0f64, tok in json_token(), e in edits(), structural in any::<bool>()) {
        let name = ["scenarios/jpl_table6.json", "scenarios/robonaut_table1.json"][which];
        let text = std::fs::read_to_string(root(name)).unwrap();
        let text = text.replace("\"../robots/", &format!("\"{}/", root("robots").display()));
        let bytes = if structural { mutate(text.as_bytes(), &e) } else { replace_number(&text, at, tok).into_bytes() };
        let f = scratch("json");
        std::fs::write(&f, &bytes).unwrap();
        // Loading checks everything (no simulation: that is what the suite tests do).
        let _ = handeye::scenario::Scenario::load(&f);
    }

    #[test]
    fn csv_logs(e in edits()) {
        let robot = Robot::load(root("fixtures/panda_mdh.json")).unwrap();
        let seed = std::fs::read(root("fixtures/panda_log.csv")).unwrap();
        let f = scratch("csv");
        std::fs::write(&f, mutate(&seed[..seed.len().min(600)], &e)).unwrap();
        let _ = handeye::io::read_csv_log(&robot, &f, true);
    }

    #[test]
    fn datasets(at in 0.0..1.0f64, tok in json_token(), e in edits(), structural in any::<bool>()) {
        let text = std::fs::read_to_string(root("fixtures/bad/dataset_ball_out_of_view/dataset.json")).unwrap();
        let bytes = if structural { mutate(text.as_bytes(), &e) } else { replace_number(&text, at, tok).into_bytes() };
        let dir = scratch("d");
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        std::fs::copy(root("fixtures/bad/dataset_ball_out_of_view/depth/0000.png"), dir.join("depth/0000.png")).unwrap();
        std::fs::write(dir.join("dataset.json"), &bytes).unwrap();
        if let Ok(ds) = handeye::io::Dataset::load(&dir) {
            let robot = Robot::load(root("robots/jpl_modular_5dof.json")).unwrap();
            let p = robot.params(None).unwrap().clone();
            let _ = handeye::detect::dataset::detect_dataset(&ds, &robot, &p, &FinderConfig::default());
        }
    }

    #[test]
    fn depth_images(e in edits(), tiff in any::<bool>()) {
        let mut map = DepthMap::empty(24, 16);
        for (i, z) in map.data.iter_mut().enumerate() {
            *z = if i % 5 == 0 { f32::NAN } else { 0.5 + i as f32 * 0.001 };
        }
        let seed = if tiff {
            handeye::io::depth_image::encode_tiff_m(&map).unwrap()
        } else {
            handeye::io::depth_image::encode_png_mm(&map).unwrap()
        };
        let bytes = mutate(&seed, &e);
        let _ = handeye::io::depth_image::decode_png_mm(&bytes);
        let _ = handeye::io::depth_image::decode_tiff_m(&bytes);
    }

    #[test]
    fn the_ball_finder(
        w in 1u32..48, h in 1u32..40,
        values in prop::collection::vec(prop_oneof![
            Just(f32::NAN), Just(f32::INFINITY), Just(-1.0f32), Just(0.0f32), 0.2f32..3.0, Just(1e30f32)
        ], 1..2000),
        f in prop_oneof![Just(f64::NAN), Just(-5.0), Just(0.0), 1.0..400.0f64],
        cx in -10.0..60.0f64, cy in -10.0..50.0f64,
        r in prop_oneof![Just(f64::NAN), Just(-0.01), Just(0.0), 0.001..0.5f64, Just(1e9)],
        seed in prop::array::uniform3(prop_oneof![Just(f64::NAN), -2.0..2.0f64, Just(1e12)]),
        paper in any::<bool>(),
        given_sigma in any::<bool>(),
    ) {
        let mut map = DepthMap::empty(w, h);
        for (i, z) in map.data.iter_mut().enumerate() {
            *z = values[i % values.len()];
        }
        let k = Intrinsics { width: w, height: h, fx: f, fy: f, cx, cy };
        let cfg = FinderConfig {
            preset: if paper { Preset::Paper } else { Preset::Default },
            sigma_z_at_1m_m: if given_sigma { 0.002 } else { 0.0 },
            ..FinderConfig::default()
        };
        let _ = find_ball(&map, &k, r, &nalgebra::Vector3::from(seed), &cfg);
    }
}

proptest! {
    /// Random finder settings on a real frame: an invalid value is an error naming the field, and
    /// no setting can make the accumulator (a cube of cells) eat the machine.
    #[test]
    fn finder_settings(
        prune in prop_oneof![Just(-1.0), Just(0.0), 0.01..2.0f64, Just(1e6)],
        cell in prop_oneof![Just(0.0), 1e-5..0.1f64, Just(f64::NAN)],
        frac in -0.5..1.5f64,
        votes in 0usize..400,
        cands in 0usize..8,
        cone in -10.0..100.0f64,
        stride in 0u32..10,
        r in prop_oneof![0.005..0.2f64, Just(1e9)],
    ) {
        let mut map = DepthMap::empty(64, 48);
        let k = Intrinsics { width: 64, height: 48, fx: 60.0, fy: 60.0, cx: 31.5, cy: 23.5 };
        let c = nalgebra::Vector3::new(0.0, 0.0, 0.6);
        for v in 0..48 {
            for u in 0..64 {
                let a = k.ray(u as f64, v as f64);
                let (aa, b, cc) = (a.dot(&a), a.dot(&c), c.dot(&c) - 0.04 * 0.04);
                let disc = b * b - aa * cc;
                map.data[(v * 64 + u) as usize] = if disc >= 0.0 { ((b - disc.sqrt()) / aa) as f32 } else { 1.5 };
            }
        }
        let cfg = FinderConfig {
            prune_radius_m: prune,
            cell_m: cell,
            min_region_fraction: frac,
            paper_votes_per_point: votes,
            directed_votes_per_point: votes,
            candidates: cands,
            directed_cone_deg: cone,
            vote_stride: stride,
            ..FinderConfig::default()
        };
        match find_ball(&map, &k, r, &c, &cfg) {
            Ok(_) => {}
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
