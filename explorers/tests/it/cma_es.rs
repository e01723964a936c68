//! CMA-ES (`cma-es` explorer and updater) against the tutorial and known
//! behaviour, not against its own output:
//!
//! - evaluations to f < 1e-8 on the sphere and on the ellipsoid (condition
//!   1e6) in n = 10, within the range pycma needs. pycma 4.6.0, measured once
//!   with `python3 experiments/cma-es/pycma_reference.py` (x_0 = 1, sigma_0 =
//!   1, lambda = 10, 20 seeds, evaluations counted to the end of the first
//!   generation whose best f < 1e-8), with `CMA_active = False` (positive
//!   weights only, `with_active(false)`):
//!   sphere: median 1295, range 1150-1510;
//!   ellipsoid: median 5465, range 4990-5890
//!   and with pycma's defaults (active CMA, our default too): sphere 1345
//!   (1190-1480), ellipsoid 4020 (3590-4330);
//! - invariance to an order-preserving transformation of the return (bit
//!   for bit: only ranks enter) and to a rotation of the parameter space
//!   (statistically, over seeds);
//! - properties: C stays symmetric positive definite, sigma positive and
//!   finite, and the mean update is the weighted recombination of the best
//!   mu with the tutorial's weights.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use psearch_core::{
    AdaptContext, Covariance, Explorer, Learner, LoopSettings, Outcome, PolicyRepresentation,
    Result, Rewards, Rollout, Task, Trajectory, UpdateContext, Updater,
};
use psearch_explorers::cma_es::{CmaEs, CmaEsMean, Parameters, default_population};
use psearch_test_support::proptest_config;

const N: usize = 10;

/// theta itself as the "trajectory": sample i is theta_i (basis = I).
struct Direct {
    start: DVector<f64>,
    basis: DMatrix<f64>,
}

impl Direct {
    fn new(start: DVector<f64>) -> Self {
        let n = start.len();
        Direct {
            start,
            basis: DMatrix::identity(n, n),
        }
    }
}

impl PolicyRepresentation for Direct {
    fn dims(&self) -> usize {
        1
    }
    fn kernels(&self) -> usize {
        self.start.len()
    }
    fn steps(&self) -> usize {
        self.start.len()
    }
    fn dt(&self) -> f64 {
        1.0
    }
    fn initial_theta(&self) -> DVector<f64> {
        self.start.clone()
    }
    fn basis(&self) -> &DMatrix<f64> {
        &self.basis
    }
    fn rollout_into(&self, theta: &DVector<f64>, out: &mut Trajectory) -> Result<()> {
        out.positions.column_mut(0).copy_from(theta);
        Ok(())
    }
}

fn sphere(x: &DVector<f64>) -> f64 {
    x.norm_squared()
}

fn ellipsoid(x: &DVector<f64>) -> f64 {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(i, v)| 10f64.powf(6.0 * i as f64 / (n - 1) as f64) * v * v)
        .sum()
}

/// Minimises f(Q x): the return is exp(-transform(f)) (log-reward -transform(f)
/// at the first sample), a success once f < 1e-8.
#[derive(Clone)]
struct Minimise {
    f: fn(&DVector<f64>) -> f64,
    transform: fn(f64) -> f64,
    rotation: Option<Arc<DMatrix<f64>>>,
}

impl Task for Minimise {
    fn execute(&mut self, trajectory: &Trajectory, _rollout: usize) -> Result<Outcome> {
        let x: DVector<f64> = trajectory.positions.column(0).into_owned();
        let x = match &self.rotation {
            Some(q) => q.as_ref() * x,
            None => x,
        };
        let f = (self.f)(&x);
        let mut log_rewards = vec![f64::NEG_INFINITY; x.len()];
        log_rewards[0] = -(self.transform)(f);
        Ok(Outcome {
            rewards: Rewards::Log(log_rewards),
            success: Some(f < 1e-8),
            measurement: serde_json::Value::Null,
        })
    }
    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(self.clone()))
    }
}

fn learner(task: Minimise, start: DVector<f64>, seed: u64, budget: usize, active: bool) -> Learner {
    let n = start.len();
    let settings = LoopSettings {
        seed,
        rollouts: budget,
        rollouts_per_update: default_population(n),
        evaluate_initial: false,
        stop_after_successes: Some(1),
        ..LoopSettings::DEFAULT
    };
    let explorer = CmaEs::new(1, n, 1.0, DMatrix::identity(n, n))
        .unwrap()
        .with_active(active);
    Learner::new(
        settings,
        Box::new(Direct::new(start)),
        Box::new(explorer),
        Box::new(CmaEsMean),
        Box::new(task),
    )
    .unwrap()
}

/// Evaluations to the end of the generation holding the first f < 1e-8
/// (pycma's count), or None within the budget.
fn evaluations(task: Minimise, start: DVector<f64>, seed: u64, active: bool) -> Option<usize> {
    let lambda = default_population(start.len());
    let mut l = learner(task, start, seed, 30_000, active);
    let record = l.run(&mut ()).unwrap();
    record.success_at.map(|k| (k / lambda + 1) * lambda)
}

fn plain(f: fn(&DVector<f64>) -> f64) -> Minimise {
    Minimise {
        f,
        transform: |v| v,
        rotation: None,
    }
}

fn median(mut v: Vec<usize>) -> f64 {
    v.sort_unstable();
    let m = v.len() / 2;
    if v.len().is_multiple_of(2) {
        (v[m - 1] + v[m]) as f64 / 2.0
    } else {
        v[m] as f64
    }
}

fn runs(
    task: &Minimise,
    start: &DVector<f64>,
    seeds: std::ops::Range<u64>,
    active: bool,
) -> Vec<usize> {
    seeds
        .map(|s| {
            evaluations(task.clone(), start.clone(), s, active)
                .unwrap_or_else(|| panic!("seed {s}: no f < 1e-8 within 30000 evaluations"))
        })
        .collect()
}

#[test]
fn default_population_is_4_plus_floor_3_ln_n() {
    assert_eq!(default_population(10), 10);
    assert_eq!(default_population(34), 14);
    assert_eq!(default_population(2), 6);
    assert_eq!(default_population(1), 4);
}

#[test]
fn default_parameters_match_pycma_for_n_10() {
    // pycma 4.6.0 for n = 10, lambda = 10, CMA_active = False
    // (`cma.CMAEvolutionStrategy(10 * [1], 1, {'CMA_active': False}).sp`).
    let p = Parameters::new(10, 10).unwrap();
    assert_eq!(p.mu, 5);
    let pycma_weights = [
        0.45627264690340597,
        0.2707530970017852,
        0.16223111715866978,
        0.08523354710016448,
        0.025509591835974777,
    ];
    for (w, want) in p.weights.iter().zip(pycma_weights) {
        assert!((w - want).abs() < 1e-14, "{w} vs {want}");
    }
    // Active CMA's negative weights, pycma's defaults (`CMAEvolutionStrategy(10
    // * [1], 1).sp.weights[5:]`, pycma 4.0.0); they sum to -(1 + c_1 / c_mu).
    let pycma_negative = [
        -0.08001260758087224,
        -0.22176416099914653,
        -0.34455494178482093,
        -0.45286408637842196,
        -0.5497499176973853,
    ];
    assert_eq!(p.negative_weights.len(), 5);
    for (w, want) in p.negative_weights.iter().zip(pycma_negative) {
        assert!((w - want).abs() < 1e-14, "{w} vs {want}");
    }
    assert!(
        (p.mu_eff - 3.1672992814107017).abs() < 1e-12,
        "{}",
        p.mu_eff
    );
    assert!((p.c_1 - 0.015283824524751714).abs() < 1e-15, "{}", p.c_1);
    assert!((p.c_mu - 0.02355177665041747).abs() < 1e-15, "{}", p.c_mu);
    assert!((p.c_c - 0.29499038303562225).abs() < 1e-15, "{}", p.c_c);
    // The tutorial's c_sigma = (mu_eff + 2) / (n + mu_eff + 5) and d_sigma =
    // 1 + c_sigma here; pycma uses n + mu_eff + 3 (0.3196).
    assert!((p.c_sigma - (p.mu_eff + 2.0) / (10.0 + p.mu_eff + 5.0)).abs() < 1e-15);
    assert!((p.d_sigma - (1.0 + p.c_sigma)).abs() < 1e-15);
    assert!(Parameters::new(10, 1).is_err());
}

#[test]
fn sphere_n10_reaches_1e_8_within_pycmas_range() {
    let e = runs(&plain(sphere), &DVector::from_element(N, 1.0), 1..21, false);
    let m = median(e.clone());
    eprintln!("sphere: median {m}, {e:?}");
    // pycma (positive weights): median 1295, range 1150-1510 over 20 seeds.
    assert!((1150.0..=1510.0).contains(&m), "median {m}: {e:?}");
    assert!(e.iter().all(|&v| (1000..=1800).contains(&v)), "{e:?}");
}

#[test]
fn ellipsoid_n10_reaches_1e_8_within_pycmas_range() {
    let e = runs(
        &plain(ellipsoid),
        &DVector::from_element(N, 1.0),
        1..21,
        false,
    );
    let m = median(e.clone());
    eprintln!("ellipsoid: median {m}, {e:?}");
    // pycma (positive weights): median 5465, range 4990-5890 over 20 seeds.
    assert!((4990.0..=5890.0).contains(&m), "median {m}: {e:?}");
    assert!(e.iter().all(|&v| (4000..=7000).contains(&v)), "{e:?}");
}

#[test]
fn active_cma_on_the_sphere_is_within_pycmas_default_range() {
    let e = runs(&plain(sphere), &DVector::from_element(N, 1.0), 1..21, true);
    let m = median(e.clone());
    eprintln!("sphere, active: median {m}, {e:?}");
    // pycma defaults (active CMA): median 1345, range 1190-1480 over 20 seeds.
    assert!((1190.0..=1480.0).contains(&m), "median {m}: {e:?}");
    assert!(e.iter().all(|&v| (1000..=1800).contains(&v)), "{e:?}");
}

#[test]
fn active_cma_on_the_ellipsoid_is_within_pycmas_default_range() {
    let e = runs(
        &plain(ellipsoid),
        &DVector::from_element(N, 1.0),
        1..21,
        true,
    );
    let m = median(e.clone());
    eprintln!("ellipsoid, active: median {m}, {e:?}");
    // pycma defaults (active CMA): median 4020, range 3590-4330 over 20
    // seeds; positive weights alone need 4990-5890, so this tells them apart.
    assert!((3590.0..=4330.0).contains(&m), "median {m}: {e:?}");
    assert!(e.iter().all(|&v| (3000..=5200).contains(&v)), "{e:?}");
}

/// The executed thetas of a whole run, as bits.
fn trajectory_bits(task: Minimise, seed: u64) -> Vec<u64> {
    let mut l = learner(task, DVector::from_element(N, 1.0), seed, 600, true);
    l.run(&mut ()).unwrap();
    l.state()
        .rollouts
        .iter()
        .flat_map(|r| r.theta.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        .collect()
}

#[test]
fn an_order_preserving_transformation_of_the_return_changes_nothing() {
    for seed in [1, 2, 3] {
        let f = trajectory_bits(plain(sphere), seed);
        let exp_f = trajectory_bits(
            Minimise {
                transform: f64::exp,
                ..plain(sphere)
            },
            seed,
        );
        let cubic = trajectory_bits(
            Minimise {
                transform: |v| v * v * v + 3.0 * v - 7.0,
                ..plain(sphere)
            },
            seed,
        );
        assert_eq!(f.len(), 600 * N);
        assert!(f == exp_f, "seed {seed}: f and exp(f) diverged");
        assert!(f == cubic, "seed {seed}: f and f^3 + 3 f - 7 diverged");
    }
}

/// A random rotation (orthonormal Q from the QR of a Gaussian matrix).
fn rotation(n: usize, seed: u64) -> DMatrix<f64> {
    let unit = Covariance::diagonal(1, n, DVector::from_element(n, 1.0)).unwrap();
    let mut cols = Vec::new();
    for j in 0..n {
        let mut v = DVector::zeros(n);
        unit.sample(&mut psearch_core::rollout_rng(seed, j), &mut v);
        cols.push(v);
    }
    DMatrix::from_columns(&cols).qr().q()
}

#[test]
fn a_rotation_of_the_parameter_space_changes_the_search_only_statistically() {
    let q = rotation(N, 99);
    assert!((q.transpose() * &q - DMatrix::identity(N, N)).norm() < 1e-12);
    // f(Q x) from x_0 = Q^T 1: the same function values along the way.
    let start = DVector::from_element(N, 1.0);
    let rotated_start = q.transpose() * &start;
    let task = plain(ellipsoid);
    let rotated = Minimise {
        rotation: Some(Arc::new(q)),
        ..plain(ellipsoid)
    };
    let a = runs(&task, &start, 1..13, true);
    let b = runs(&rotated, &rotated_start, 101..113, true);
    let (ma, mb) = (median(a.clone()), median(b.clone()));
    eprintln!("ellipsoid {ma} {a:?}; rotated {mb} {b:?}");
    // One run's spread is about +-5 %; medians of 12 agree to well within 10 %.
    assert!((mb / ma - 1.0).abs() < 0.1, "{ma} vs {mb}");
}

/// A random symmetric positive definite n x n matrix (Q diag(l) Q^T).
fn spd(n: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (
        proptest::collection::vec(-1.0f64..1.0, n * n),
        proptest::collection::vec(0.01f64..100.0, n),
    )
        .prop_map(move |(entries, l)| {
            let q = DMatrix::from_vec(n, n, entries).qr().q();
            &q * DMatrix::from_diagonal(&DVector::from_vec(l)) * q.transpose()
        })
}

fn case() -> impl Strategy<Value = (usize, usize, usize, DMatrix<f64>, f64, u64, bool)> {
    (1usize..4, 1usize..5, 2usize..13).prop_flat_map(|(dims, k, lambda)| {
        (
            Just(dims),
            Just(k),
            Just(lambda),
            spd(dims * k),
            1e-3f64..1e3,
            any::<u64>(),
            any::<bool>(),
        )
    })
}

/// The tutorial's weights, computed here: w_i ~ ln((lambda + 1) / 2) - ln i, i <= mu, sum 1.
fn tutorial_weights(lambda: usize) -> Vec<f64> {
    let mu = lambda / 2;
    let w: Vec<f64> = (1..=mu)
        .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
        .collect();
    let s: f64 = w.iter().sum();
    w.into_iter().map(|v| v / s).collect()
}

proptest! {
    #![proptest_config(proptest_config(64))]

    /// Over 8 generations of random returns (and, with `foreign`, the mean
    /// moved by an arbitrary step as another updater might): C symmetric
    /// positive definite, sigma positive and finite, and (with the cma-es
    /// updater) the new mean sum_{i <= mu} w_i x_{i:lambda}.
    #[test]
    fn c_stays_spd_sigma_positive_and_the_mean_is_the_weighted_best_mu(
        (dims, k, lambda, c0, sigma0, seed, foreign) in case(), active in any::<bool>()
    ) {
        let n = dims * k;
        let mut explorer = CmaEs::new(dims, k, sigma0, c0).unwrap().with_active(active);
        let mut mean = DVector::from_element(n, 0.5);
        let mut index = 0;
        for g in 0..8u64 {
            let mut rollouts = Vec::new();
            let mut rng = psearch_core::rollout_rng(seed, g as usize);
            for j in 0..lambda {
                let mut eps = DVector::zeros(n);
                explorer.sample(&mut psearch_core::rollout_rng(seed ^ 0x5eed, index), &mut eps);
                // A return from the seed, not from theta: any ranking must do.
                let mut u = DVector::zeros(1);
                Covariance::diagonal(1, 1, DVector::from_element(1, 1.0)).unwrap().sample(&mut rng, &mut u);
                let r = Rollout::from_return(index, &mean + &eps, u[0].exp()).unwrap();
                rollouts.push((j, r));
                index += 1;
            }
            let mut ranked: Vec<&Rollout> = rollouts.iter().map(|(_, r)| r).collect();
            ranked.sort_by(|a, b| b.ret().total_cmp(&a.ret()));
            let cov = explorer.covariance().clone();
            let basis = DMatrix::zeros(1, k);
            let recombined = CmaEsMean.update(&UpdateContext {
                theta: &mean, reused: &[], covariance: &cov, basis: &basis, generation: &ranked,
            }).unwrap();
            let mut want = DVector::zeros(n);
            for (r, w) in ranked.iter().zip(tutorial_weights(lambda)) {
                want += &r.theta * w;
            }
            let scale = 1.0 + want.amax() + mean.amax();
            prop_assert!((&recombined - &want).amax() <= 1e-12 * scale,
                "mean {recombined} vs sum w x {want}");
            let next = if foreign {
                &mean + (&ranked[lambda - 1].theta - &mean) * 3.0
            } else {
                recombined
            };
            explorer.adapt(&AdaptContext {
                theta: &mean, reused: &[], rollouts_done: index,
                next_theta: &next, generation: &ranked,
            }).unwrap();
            mean = next;
            let c = explorer.c();
            prop_assert_eq!(c, &c.transpose(), "C is not symmetric");
            let eig = c.clone().symmetric_eigenvalues();
            prop_assert!(eig.iter().all(|l| *l > 0.0 && l.is_finite()), "eigenvalues {eig}");
            let s = explorer.sigma();
            prop_assert!(s.is_finite() && s > 0.0, "sigma {s}");
            // What the loop samples from is sigma^2 C.
            let full = explorer.full_covariance().dense();
            prop_assert!((full - c * (s * s)).amax() <= 1e-9 * (c.amax() * s * s));
            prop_assert_eq!(explorer.generations() as u64, g + 1);
        }
    }
}
