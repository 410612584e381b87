//! The hand-written Levenberg-Marquardt (`calib::lm`) against the `levenberg-marquardt` crate
//! (MINPACK's algorithm) on the same problems: Robonaut's daily (10 free, 67 poses: 201 x 10) and
//! full calibration (19 free), and a Panda-sized one (29 free, 100 poses). Both get the same exact
//! Jacobian; the crate's problem linearises once per parameter point and hands out the cached
//! residuals and Jacobian, so neither pays for a second pass. Also the two QR factorisations the
//! header of `calib/lm.rs` compares: nalgebra's plain Householder QR, which the hand-written LM
//! factors once per iteration, and the column-pivoted QR the crate factors with.
//!
//! Run: `cargo bench --bench lm`. The figures it printed are in `calib/lm.rs`'s header.

use criterion::{criterion_group, criterion_main, Criterion};
use handeye::calib::{lm, FreeSet, Loss, Mode, Observation, Problem, Weighting};
use handeye::robot::{FixtureJacobian, Params, Robot};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn};
use std::hint::black_box;

mod common;
use common::{observations, robot};

/// The crate's view of a [`Problem`]: linearised once per `set_params`.
struct Crate<'p, 'a> {
    problem: &'p Problem<'a>,
    buf: FixtureJacobian,
    x: DVector<f64>,
    lin: (DVector<f64>, DMatrix<f64>),
}

impl<'p, 'a> Crate<'p, 'a> {
    fn new(problem: &'p Problem<'a>, buf: FixtureJacobian, x0: &[f64]) -> Self {
        let mut c = Crate {
            problem,
            buf,
            x: DVector::from_column_slice(x0),
            lin: (DVector::zeros(0), DMatrix::zeros(0, 0)),
        };
        c.relinearize();
        c
    }

    fn relinearize(&mut self) {
        let l = self.problem.linearize(self.x.as_slice(), &mut self.buf);
        self.lin = (l.residuals, l.jacobian);
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Crate<'_, '_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
        self.relinearize();
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        Some(self.lin.0.clone())
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        Some(self.lin.1.clone())
    }
}

struct Case<'a> {
    name: &'static str,
    problem: Problem<'a>,
    buf: FixtureJacobian,
    x0: Vec<f64>,
}

fn case<'a>(
    name: &'static str,
    robot: &'a Robot,
    start: &Params,
    free: FreeSet,
    obs: &'a [Observation],
) -> Case<'a> {
    let x0 = free.values(start);
    let problem = Problem::new(
        &robot.rig,
        start.clone(),
        free,
        obs,
        Weighting::Covariance {
            fallback_sigma: 0.002,
        },
        Loss::L2,
        None,
    );
    Case {
        name,
        problem,
        buf: robot.rig.jacobian_buffer(),
        x0,
    }
}

fn bench(c: &mut Criterion) {
    let robonaut = robot("robots/robonaut_unit_a.json");
    let t2 = robonaut.params(Some("full_ds1")).unwrap().clone();
    let t3 = robonaut.params(Some("daily_ds2")).unwrap().clone();
    let ds = observations(&robonaut, &t2, &t3, 67, 0.0005);
    let daily = FreeSet::for_mode(&robonaut, &t2, Mode::Daily, &Default::default()).unwrap();
    let full = FreeSet::for_mode(&robonaut, &t2, Mode::Full, &Default::default()).unwrap();
    let panda = robot("fixtures/panda_mdh.json");
    let nominal = panda.params(None).unwrap().clone();
    let mut truth = nominal.clone();
    for (k, v) in truth.as_mut_slice().iter_mut().enumerate() {
        *v += 1e-3 * ((k as f64 * 0.7).sin());
    }
    let pobs = observations(&panda, &nominal, &truth, 100, 0.0001);
    let pfree = FreeSet::for_mode(&panda, &nominal, Mode::Full, &Default::default()).unwrap();
    let cases = [
        case("robonaut daily", &robonaut, &t2, daily, &ds),
        case("robonaut full", &robonaut, &t2, full, &ds),
        case("panda full", &panda, &nominal, pfree, &pobs),
    ];

    let mut g = c.benchmark_group("lm");
    for k in &cases {
        let cost = |x: &[f64]| {
            0.5 * k
                .problem
                .linearize(x, &mut k.buf.clone())
                .residuals
                .norm_squared()
        };
        let mut buf = k.buf.clone();
        let mut lin = |x: &[f64]| {
            let l = k.problem.linearize(x, &mut buf);
            (l.residuals, l.jacobian)
        };
        let ours = lm::minimize(&k.x0, 100, &mut lin, None);
        let (done, rep) =
            LevenbergMarquardt::new().minimize(Crate::new(&k.problem, k.buf.clone(), &k.x0));
        eprintln!(
            "{} ({} x {}): hand-written {} ({}), {} linearisations, cost {:.6e}; crate {:?}, {} evaluations, cost {:.6e}",
            k.name,
            k.problem.n_residuals(),
            k.x0.len(),
            ours.termination.as_str(),
            ours.detail,
            ours.evaluations,
            cost(&ours.x),
            rep.termination,
            rep.number_of_evaluations,
            cost(done.x.as_slice()),
        );
        g.bench_function(format!("{} hand-written", k.name), |b| {
            b.iter(|| {
                let mut buf = k.buf.clone();
                let mut lin = |x: &[f64]| {
                    let l = k.problem.linearize(x, &mut buf);
                    (l.residuals, l.jacobian)
                };
                black_box(lm::minimize(&k.x0, 100, &mut lin, None))
            })
        });
        g.bench_function(format!("{} levenberg-marquardt crate", k.name), |b| {
            b.iter(|| {
                black_box(LevenbergMarquardt::new().minimize(Crate::new(
                    &k.problem,
                    k.buf.clone(),
                    &k.x0,
                )))
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("qr");
    for k in &cases[..1] {
        let j = k.problem.linearize(&k.x0, &mut k.buf.clone()).jacobian;
        let dims = format!("{} x {}", j.nrows(), j.ncols());
        g.bench_function(format!("householder {dims}"), |b| {
            b.iter(|| black_box(black_box(&j).clone().qr()))
        });
        g.bench_function(format!("column-pivoted {dims}"), |b| {
            b.iter(|| black_box(black_box(&j).clone().col_piv_qr()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
