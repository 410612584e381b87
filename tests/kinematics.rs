//! Forward kinematics against hand-computed values and an independent expression of the MDH product;
//! exact Jacobians against central differences.

use handeye::robot::*;
use nalgebra::{Matrix3xX, Matrix4, Vector3, Vector4};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::f64::consts::{FRAC_PI_2, PI};

fn revolute(name: &str) -> Joint {
    Joint {
        name: name.into(),
        kind: JointKind::Revolute,
        lower: -PI,
        upper: PI,
    }
}

fn set_dh(rig: &Rig, p: &mut Params, chain: ChainId, link: usize, vals: [f64; 4]) {
    // [theta, d, alpha, a]
    for (f, v) in DhField::ALL.iter().zip(vals) {
        p[rig.dh_index(chain, link, *f)] = v;
    }
}

/// Craig's closed-form modified-DH link matrix (Introduction to Robotics, eq. 3.6), written out
/// independently of the screw-program implementation.
fn craig(a: f64, alpha: f64, d: f64, theta: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix4::new(
        ct,
        -st,
        0.0,
        a,
        st * ca,
        ct * ca,
        -sa,
        -sa * d,
        st * sa,
        ct * sa,
        ca,
        ca * d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn craig_chain(robot: &Robot, p: &Params, chain: ChainId, q: &[f64]) -> Matrix4<f64> {
    let rig = &robot.rig;
    let mut t = Matrix4::identity();
    for (l, j) in rig.joints(chain).iter().enumerate() {
        let g = |f| p.dh(rig, chain, l, f);
        let (mut theta, mut d) = (g(DhField::Theta), g(DhField::D));
        match j.kind {
            JointKind::Revolute => theta += q[l],
            JointKind::Prismatic => d += q[l],
        }
        t *= craig(g(DhField::A), g(DhField::Alpha), d, theta);
    }
    t
}

/// URDF-style mount matrix Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll), written out independently.
fn urdf(xyz: [f64; 3], rpy: [f64; 3]) -> Matrix4<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    Matrix4::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        xyz[0],
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        xyz[1],
        -sp,
        cp * sr,
        cp * cr,
        xyz[2],
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn load(name: &str) -> Robot {
    Robot::load(format!("{}/robots/{name}", env!("CARGO_MANIFEST_DIR"))).expect("bundled robot")
}

#[test]
fn planar_2r_matches_hand_computation() {
    // A_1 = Rot(z, q1); A_2 = Trans(x, L1) Rot(z, q2). The fixture sits at (L2, 0, 0) in the hand
    // frame, so in the base frame it is (L1 c1 + L2 c12, L1 s1 + L2 s12, 0).
    let rig = Rig::new("2r", vec![revolute("q1"), revolute("q2")], vec![]).unwrap();
    let (l1, l2) = (0.7, 0.4);
    let mut p = rig.zero_params();
    set_dh(&rig, &mut p, ChainId::Arm(0), 1, [0.0, 0.0, 0.0, l1]);
    p[rig.fixture_offset()] = l2;
    for (q1, q2) in [(0.0, 0.0), (0.3, -1.1), (FRAC_PI_2, FRAC_PI_2), (-2.5, 0.8)] {
        let expect = Vector3::new(
            l1 * f64::cos(q1) + l2 * f64::cos(q1 + q2),
            l1 * f64::sin(q1) + l2 * f64::sin(q1 + q2),
            0.0,
        );
        let got = rig.fixture_in_eye(&p, &[q1, q2], &[]).unwrap();
        assert!(
            (got - expect).norm() < 1e-12,
            "q=({q1},{q2}): {got} vs {expect}"
        );
        let t = rig.chain_pose(&p, ChainId::Arm(0), &[q1, q2]).unwrap();
        assert!((t.pos - Vector3::new(l1 * q1.cos(), l1 * q1.sin(), 0.0)).norm() < 1e-12);
        assert!((t.rot[(0, 0)] - (q1 + q2).cos()).abs() < 1e-12);
        assert!((t.rot[(1, 0)] - (q1 + q2).sin()).abs() < 1e-12);
    }
}

#[test]
fn twist_of_90_degrees_matches_hand_computation() {
    // A_1 = Rot(z, q1); A_2 = Trans(x, a) Rot(x, 90 deg) Trans(z, d) Rot(z, q2).
    // By hand: Rot(x, 90) maps (x, y, z) -> (x, -z, y) in its own axes, so frame 2's origin sits at
    // (a, 0, 0) + d * (0, -1, 0) in frame 1, and frame 2's x axis is frame 1's (cos q2, 0, sin q2).
    let rig = Rig::new("twist", vec![revolute("q1"), revolute("q2")], vec![]).unwrap();
    let (a, d) = (0.2, 0.3);
    let mut p = rig.zero_params();
    set_dh(&rig, &mut p, ChainId::Arm(0), 1, [0.0, d, FRAC_PI_2, a]);
    let q2 = 0.4;
    let t = rig.chain_pose(&p, ChainId::Arm(0), &[0.0, q2]).unwrap();
    assert!(
        (t.pos - Vector3::new(a, -d, 0.0)).norm() < 1e-12,
        "{}",
        t.pos
    );
    let x2 = t.rot.column(0).into_owned();
    assert!(
        (x2 - Vector3::new(q2.cos(), 0.0, q2.sin())).norm() < 1e-12,
        "{x2}"
    );
    let z2 = t.rot.column(2).into_owned();
    assert!((z2 - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12, "{z2}");
    // With q1 = 90 deg everything turns about z: (a, -d, 0) -> (d, a, 0).
    let t = rig
        .chain_pose(&p, ChainId::Arm(0), &[FRAC_PI_2, q2])
        .unwrap();
    assert!(
        (t.pos - Vector3::new(d, a, 0.0)).norm() < 1e-12,
        "{}",
        t.pos
    );
}

#[test]
fn prismatic_joint_adds_to_d() {
    let mut slide = revolute("slide");
    slide.kind = JointKind::Prismatic;
    let rig = Rig::new("p", vec![slide], vec![]).unwrap();
    let mut p = rig.zero_params();
    set_dh(&rig, &mut p, ChainId::Arm(0), 0, [0.0, 0.1, 0.0, 0.0]);
    let t = rig.chain_pose(&p, ChainId::Arm(0), &[0.25]).unwrap();
    assert!((t.pos - Vector3::new(0.0, 0.0, 0.35)).norm() < 1e-12);
}

fn random_q(rig: &Rig, chain: ChainId, rng: &mut StdRng) -> Vec<f64> {
    rig.joints(chain)
        .iter()
        .map(|j| {
            if j.upper > j.lower {
                rng.random_range(j.lower..=j.upper)
            } else {
                j.lower
            }
        })
        .collect()
}

#[test]
fn robonaut_chains_match_craigs_closed_form() {
    let robot = load("robonaut_unit_a.json");
    let rig = &robot.rig;
    let mut rng = StdRng::seed_from_u64(7);
    for set in ["as_designed", "full_ds1", "daily_ds2", "daily_ds2a"] {
        let p = robot.params(Some(set)).unwrap();
        for _ in 0..5 {
            let qa = random_q(rig, ChainId::Arm(0), &mut rng);
            let qh = random_q(rig, ChainId::Head, &mut rng);
            for (chain, q) in [(ChainId::Arm(0), &qa), (ChainId::Head, &qh)] {
                let ours = rig.chain_pose(p, chain, q).unwrap().to_matrix();
                let theirs = craig_chain(&robot, p, chain, q);
                assert!(
                    (ours - theirs).abs().max() < 1e-12,
                    "{set} {chain:?}: {ours} vs {theirs}"
                );
            }
            // The full prediction: (M_head A_N C)^-1 M_arm A P_e.
            let m = |id| {
                let (xyz, rpy) = p.mount(rig, id);
                urdf(xyz, rpy)
            };
            let hand = m(MountId::Arm(0)) * craig_chain(&robot, p, ChainId::Arm(0), &qa);
            let cam = m(MountId::HeadMount)
                * craig_chain(&robot, p, ChainId::Head, &qh)
                * m(MountId::Camera);
            let f = p.fixture(rig);
            let expect = cam.try_inverse().unwrap() * hand * Vector4::new(f.x, f.y, f.z, 1.0);
            let got = rig.fixture_in_eye(p, &qa, &qh).unwrap();
            assert!(
                (got - expect.xyz()).norm() < 1e-12,
                "{set}: {got} vs {expect}"
            );
        }
    }
}

#[test]
fn robonaut_zero_pose_is_the_arm_straight_out_to_the_right() {
    // By hand, Table 2 at zero readings, arm frame 0 = Rz(180) (x0 back, y0 right, z0 up): the twists
    // alternate -90/+90, so the joint axes z1, z3, z5 all lie along y0 (body -y) and d1, d3, d5 stack
    // outward; a1 + a2 = a3 + a4 = 0 cancel; z6 = z7 = body +z, so d7 = -1.27 cm is vertical; theta6 =
    // -90 turns x6 (and x7) to body +y, so a7 = 3.81 cm points back toward the shoulder.
    let robot = load("robonaut_unit_a.json");
    let p = robot.params(Some("as_designed")).unwrap();
    let hand = robot.rig.hand_pose(p, &[0.0; 7]).unwrap();
    let expect = Vector3::new(0.0, -(0.3048 + 0.3683 + 0.3683) + 0.0381, -0.0127);
    assert!((hand.pos - expect).norm() < 1e-12, "{}", hand.pos);
    assert!((hand.rot.column(0) - Vector3::y()).norm() < 1e-12);
    assert!((hand.rot.column(2) - Vector3::z()).norm() < 1e-12);
    // The ball at (-9.5, 0, -10) cm in the hand frame: 9.5 cm further out (-x7 = body -y) and
    // 10 cm below (-z7 = body -z).
    let ball = robot.rig.fixture_in_body(p, &[0.0; 7]).unwrap();
    let want = expect - Vector3::y() * 0.095 - Vector3::z() * 0.10;
    assert!((ball - want).norm() < 1e-12, "{ball}");
}

/// Central differences of `f` around `x` in coordinate `k`.
fn central(f: &dyn Fn(&[f64]) -> Vector3<f64>, x: &[f64], k: usize, h: f64) -> Vector3<f64> {
    let mut xp = x.to_vec();
    let mut xm = x.to_vec();
    xp[k] += h;
    xm[k] -= h;
    (f(&xp) - f(&xm)) / (2.0 * h)
}

/// Relative error with a floor: derivatives smaller than `floor` count as tiny.
fn rel_err(a: &Vector3<f64>, b: &Vector3<f64>, floor: f64) -> f64 {
    (a - b).norm() / b.norm().max(floor)
}

/// A parameter set perturbed away from a file's set, so the Jacobian is checked away from the
/// special values (0, 90 deg) of the tables.
fn perturbed(robot: &Robot, set: &str, rng: &mut StdRng) -> Params {
    let mut p = robot.params(Some(set)).unwrap().clone();
    for (v, info) in p.as_mut_slice().iter_mut().zip(robot.rig.layout()) {
        *v += match info.kind {
            ParamKind::Length => rng.random_range(-0.02..0.02),
            ParamKind::Angle => rng.random_range(-0.1..0.1),
            ParamKind::Ratio => rng.random_range(-0.02..0.02),
            ParamKind::Pixels => rng.random_range(-0.5..0.5),
        };
    }
    p
}

fn check_jacobians(robot: &Robot, set: &str, n: usize, seed: u64) -> (usize, f64) {
    let rig = &robot.rig;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut jac = rig.jacobian_buffer();
    let h = 1e-6;
    let (mut checked, mut worst) = (0, 0.0_f64);
    for _ in 0..n {
        let p = perturbed(robot, set, &mut rng);
        let qa = random_q(rig, ChainId::Arm(0), &mut rng);
        let qh = random_q(rig, ChainId::Head, &mut rng);
        let y = rig.fixture_in_eye_jacobian(&p, &qa, &qh, &mut jac).unwrap();
        assert!((y - rig.fixture_in_eye(&p, &qa, &qh).unwrap()).norm() < 1e-14);
        let fp = |x: &[f64]| {
            rig.fixture_in_eye(&Params::from_vec(x.to_vec()), &qa, &qh)
                .unwrap()
        };
        for k in 0..rig.n_params() {
            let num = central(&fp, p.as_slice(), k, h);
            let e = rel_err(&jac.params.column(k).into_owned(), &num, 1e-3);
            worst = worst.max(e);
            assert!(
                e < 1e-6,
                "{set}: d/d{} analytic {} numeric {num} (rel {e:e})",
                rig.layout()[k].name,
                jac.params.column(k)
            );
            checked += 1;
        }
        for (chain, q, jq) in [
            (ChainId::Arm(0), &qa, &jac.arm),
            (ChainId::Head, &qh, &jac.head),
        ] {
            let fq = |x: &[f64]| match chain {
                ChainId::Arm(_) => rig.fixture_in_eye(&p, x, &qh).unwrap(),
                ChainId::Head | ChainId::Torso => rig.fixture_in_eye(&p, &qa, x).unwrap(),
            };
            for k in 0..q.len() {
                let num = central(&fq, q, k, h);
                let e = rel_err(&jq.column(k).into_owned(), &num, 1e-3);
                worst = worst.max(e);
                assert!(e < 1e-6, "{set}: d/dq_{chain:?}{k} rel {e:e}");
                checked += 1;
            }
        }
    }
    (checked, worst)
}

#[test]
fn jacobians_match_central_differences_robonaut() {
    let robot = load("robonaut_unit_a.json");
    let (checked, worst) = check_jacobians(&robot, "as_designed", 700, 11);
    assert!(checked > 700 * 60);
    eprintln!("robonaut: {checked} derivative columns, worst relative error {worst:e}");
}

#[test]
fn jacobians_match_central_differences_jpl() {
    let robot = load("jpl_modular_5dof.json");
    let (checked, worst) = check_jacobians(&robot, "nominal", 400, 12);
    eprintln!("jpl: {checked} derivative columns, worst relative error {worst:e}");
}

#[test]
fn jacobian_of_a_prismatic_chain_matches_central_differences() {
    let mut slide = revolute("slide");
    slide.kind = JointKind::Prismatic;
    let rig = Rig::new(
        "rp",
        vec![revolute("q1"), slide, revolute("q3")],
        vec![revolute("pan")],
    )
    .unwrap();
    let mut rng = StdRng::seed_from_u64(5);
    let mut jac = rig.jacobian_buffer();
    for _ in 0..50 {
        let p = Params::from_vec(
            (0..rig.n_params())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
        );
        let qa: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let qh = [rng.random_range(-1.0..1.0)];
        rig.fixture_in_eye_jacobian(&p, &qa, &qh, &mut jac).unwrap();
        let fq = |x: &[f64]| rig.fixture_in_eye(&p, x, &qh).unwrap();
        for k in 0..3 {
            let num = central(&fq, &qa, k, 1e-6);
            assert!(rel_err(&jac.arm.column(k).into_owned(), &num, 1e-3) < 1e-6);
        }
        let fp = |x: &[f64]| {
            rig.fixture_in_eye(&Params::from_vec(x.to_vec()), &qa, &qh)
                .unwrap()
        };
        for k in 0..rig.n_params() {
            let num = central(&fp, p.as_slice(), k, 1e-6);
            assert!(rel_err(&jac.params.column(k).into_owned(), &num, 1e-3) < 1e-6);
        }
    }
}

#[test]
fn joint_columns_equal_their_offset_columns() {
    // theta_j and q_j enter only as theta_j + q_j: their columns must be identical.
    let robot = load("robonaut_unit_a.json");
    let rig = &robot.rig;
    let p = robot.params(None).unwrap();
    let mut jac = rig.jacobian_buffer();
    rig.fixture_in_eye_jacobian(p, &[0.1; 7], &[0.2, -0.1, 0.0], &mut jac)
        .unwrap();
    for l in 0..7 {
        let c = jac
            .params
            .column(rig.dh_index(ChainId::Arm(0), l, DhField::Theta));
        assert_eq!(c, jac.arm.column(l));
    }
    for l in 0..3 {
        let c = jac
            .params
            .column(rig.dh_index(ChainId::Head, l, DhField::Theta));
        assert_eq!(c, jac.head.column(l));
    }
}

#[test]
fn bad_joint_input_is_an_error_not_a_panic() {
    let robot = load("robonaut_unit_a.json");
    let rig = &robot.rig;
    let p = robot.params(None).unwrap();
    let e = rig.fixture_in_eye(p, &[0.0; 6], &[0.0; 3]).unwrap_err();
    assert_eq!(
        e,
        KinematicsError::JointCount {
            chain: "arm".into(),
            expected: 7,
            got: 6
        }
    );
    let e = rig
        .fixture_in_eye(p, &[0.0; 7], &[0.0, f64::NAN, 0.0])
        .unwrap_err();
    assert!(e.to_string().contains("neck_pitch"), "{e}");
    let short = Params::from_vec(vec![0.0; 3]);
    assert!(matches!(
        rig.hand_pose(&short, &[0.0; 7]),
        Err(KinematicsError::ParamCount { .. })
    ));
    let mut jac = Rig::new("other", vec![revolute("x")], vec![])
        .unwrap()
        .jacobian_buffer();
    // A buffer from another rig is resized, not trusted.
    rig.fixture_in_eye_jacobian(p, &[0.0; 7], &[0.0; 3], &mut jac)
        .unwrap();
    assert_eq!(jac.params.ncols(), rig.n_params());
    let _: &Matrix3xX<f64> = &jac.arm;
}

#[test]
fn masked_jacobian_columns_equal_the_full_ones() {
    let robot = load("robonaut_unit_a.json");
    let rig = &robot.rig;
    let mut rng = StdRng::seed_from_u64(21);
    let mut full = rig.jacobian_buffer();
    let mut part = rig.jacobian_buffer();
    for _ in 0..50 {
        let p = perturbed(&robot, "full_ds1", &mut rng);
        let pose = rig
            .prepare_pose(
                &random_q(rig, ChainId::Arm(0), &mut rng),
                &random_q(rig, ChainId::Head, &mut rng),
            )
            .unwrap();
        let wanted: Vec<bool> = (0..rig.n_params()).map(|_| rng.random_bool(0.4)).collect();
        let mask = rig.step_mask(&wanted);
        let prep = rig.prepare(&p).unwrap();
        let a = prep.fixture_in_eye_jacobian_at(&pose, &mut full);
        part.params.fill(f64::NAN);
        let b = prep.fixture_in_eye_jacobian_masked(&pose, &mask, &mut part);
        assert_eq!(a, b);
        for (k, &w) in wanted.iter().enumerate() {
            // The stereo slots have no kinematic column: the masked Jacobian leaves them alone
            // (the calibration's problem adds them), the full one writes zeros.
            let stereo = matches!(rig.layout()[k].role, ParamRole::Stereo { .. });
            if stereo {
                assert!(part.params[(0, k)].is_nan() && full.params.column(k).norm() == 0.0);
            } else if w {
                let d = (full.params.column(k) - part.params.column(k)).norm();
                assert!(d < 1e-14, "{}: {d}", rig.layout()[k].name);
            } else {
                assert!(part.params[(0, k)].is_nan(), "unwanted column written");
            }
        }
    }
}

#[test]
fn link_frames_end_at_the_hand_and_the_head() {
    let robot = load("robonaut_unit_a.json");
    let rig = &robot.rig;
    let p = robot.params(Some("full_ds1")).unwrap();
    let qa = [-0.4, 1.3, 0.2, -0.9, 0.3, 0.1, -0.2];
    let qh = [0.2, -0.1, 0.0];
    let prep = rig.prepare(p).unwrap();
    let arm = prep.link_frames(ChainId::Arm(0), &qa).unwrap();
    assert_eq!(arm.len(), 8);
    let hand = rig.hand_pose(p, &qa).unwrap();
    assert!((arm[7].to_matrix() - hand.to_matrix()).abs().max() < 1e-12);
    let (xyz, rpy) = p.mount(rig, MountId::Arm(0));
    assert!((arm[0].to_matrix() - urdf(xyz, rpy)).abs().max() < 1e-12);
    // The frame after link k is the mount times Craig's product of the first k links.
    let mut t = urdf(xyz, rpy);
    for (k, f) in arm.iter().enumerate().skip(1) {
        let g = |fd| p.dh(rig, ChainId::Arm(0), k - 1, fd);
        t *= craig(
            g(DhField::A),
            g(DhField::Alpha),
            g(DhField::D),
            g(DhField::Theta) + qa[k - 1],
        );
        assert!((f.to_matrix() - t).abs().max() < 1e-12, "link {k}");
    }
    let head = prep.link_frames(ChainId::Head, &qh).unwrap();
    assert_eq!(head.len(), 4);
    let (cxyz, crpy) = p.mount(rig, MountId::Camera);
    let cam = head[3].to_matrix() * urdf(cxyz, crpy);
    assert!(
        (cam - rig.camera_pose(p, &qh).unwrap().to_matrix())
            .abs()
            .max()
            < 1e-12
    );
}
