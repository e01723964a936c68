//! Property tests and a hand-computed example of the `pi-bb-covariance`
//! explorer (PI-BB's covariance adaptation).
//!
//! Every expectation is computed here from the equations, with dense
//! matrices, never from the library's intermediate results:
//!
//!   S_k      = -ln Q_k (+inf at Q = 0)  or  -Q_k   (Q_k the return of rollout k),
//!   P_k      = exp(-h (S_k - min) / (max - min)) / sum   (finite costs; +inf -> 0; all equal -> 1/K),
//!   Sigma'_d = clamp_eig((1 - rate) Sigma_d + rate sum_k P_k eps_k,d eps_k,d^T).

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use psearch_core::weighting::CostMapping;
use psearch_core::{
    AdaptContext, BuildContext, Covariance, Explorer, ExplorerConfig, Outcome, Rewards, Rollout,
};
use psearch_explorers::{PiBbCovariance, PiBbCovarianceConfig};
use psearch_test_support::{
    cost_mapping as mapping, cost_of, expected_probabilities, ijspeert, orthonormal,
    proptest_config, r_inverse,
};

/// One adaptation: the mean before it, and the reused theta_k with their returns.
type Adaptation = (DVector<f64>, Vec<(DVector<f64>, f64)>);

#[derive(Debug, Clone)]
struct CovCase {
    dims: usize,
    k: usize,
    initial_psi: Option<Vec<DMatrix<f64>>>,
    initial_lambda: DVector<f64>,
    /// Several adaptations in a row.
    steps: Vec<Adaptation>,
    rate: f64,
    clamp: [f64; 2],
    cost: CostMapping,
}

fn cov_case() -> impl Strategy<Value = CovCase> {
    (1..=2usize, 1..=5usize, any::<bool>(), 1..=4usize).prop_flat_map(|(dims, k, corr, updates)| {
        let n = dims * k;
        let psi = if corr {
            prop::collection::vec(orthonormal(k), dims)
                .prop_map(Some)
                .boxed()
        } else {
            Just(None).boxed()
        };
        let reused = prop::collection::vec(
            (prop::collection::vec(-30.0..30.0f64, n), 0.0..1.0f64),
            1..8,
        );
        let step =
            (prop::collection::vec(-10.0..10.0f64, n), reused).prop_map(|(theta, reused)| {
                let theta = DVector::from_vec(theta);
                let reused = reused
                    .into_iter()
                    .map(|(e, q)| (&theta + DVector::from_vec(e), q))
                    .collect();
                (theta, reused)
            });
        (
            psi,
            prop::collection::vec(0.5..50.0f64, n),
            prop::collection::vec(step, updates),
            prop_oneof![Just(1.0), 0.05..1.0f64],
            (0.001..1.0f64, 1.0..100.0f64),
            mapping(),
        )
            .prop_map(
                move |(initial_psi, lambda, steps, rate, (lo, hi), cost)| CovCase {
                    dims,
                    k,
                    initial_psi,
                    initial_lambda: DVector::from_vec(lambda),
                    steps,
                    rate,
                    clamp: [lo, hi],
                    cost,
                },
            )
    })
}

fn rollout_at(index: usize, theta: DVector<f64>, ret: f64, cov: &Covariance) -> Rollout {
    Rollout::new(
        index,
        theta,
        true,
        Outcome::new(Rewards::Linear(vec![ret])),
        1,
        cov.clone(),
    )
    .unwrap()
}

proptest! {
    #![proptest_config(proptest_config(256))]

    /// After every adaptation Sigma is symmetric positive definite, its
    /// eigenvectors are orthonormal, its eigenvalues lie in [floor,
    /// ceiling], and it is the formula's (1 - rate) Sigma + rate sum_k P_k
    /// eps_k eps_k^T with that matrix's eigenvalues clamped.
    #[test]
    fn adapted_covariance_stays_spd_and_inside_its_bounds(c in cov_case()) {
        let initial = match &c.initial_psi {
            None => Covariance::diagonal(c.dims, c.k, c.initial_lambda.clone()),
            Some(p) => Covariance::eigen(c.dims, c.k, Arc::new(p.clone()), c.initial_lambda.clone()),
        }.unwrap();
        let min0 = c.initial_lambda.min();
        let max0 = c.initial_lambda.max();
        let (floor, ceiling) = (c.clamp[0] * min0, c.clamp[1] * max0);
        let mut ex = PiBbCovariance::new(initial, 10.0, c.cost, c.rate, c.clamp).unwrap();
        prop_assert_eq!(ex.bounds(), [floor, ceiling]);
        for (theta, reused) in &c.steps {
            let before = ex.covariance().dense();
            let rs: Vec<Rollout> = reused.iter().enumerate().map(|(i, (t, q))| rollout_at(i, t.clone(), *q, ex.covariance())).collect();
            let refs: Vec<&Rollout> = rs.iter().collect();
            ex.adapt(&AdaptContext { theta, reused: &refs, rollouts_done: 1, next_theta: theta, generation: &[], }).unwrap();
            let cov = ex.covariance();
            prop_assert!(!cov.is_diagonal());
            for d in 0..c.dims {
                let p = cov.psi(d).unwrap();
                prop_assert!((p.transpose() * p - DMatrix::identity(c.k, c.k)).norm() < 1e-10);
            }
            for &l in cov.lambda().iter() {
                prop_assert!(l >= floor && l <= ceiling, "{l} outside [{floor}, {ceiling}]");
            }
            let sigma = cov.dense();
            let scale = sigma.norm();
            prop_assert!((&sigma - sigma.transpose()).norm() <= 1e-12 * scale);
            prop_assert!(sigma.clone().cholesky().is_some());
            let eig = sigma.clone().symmetric_eigen();
            prop_assert!(eig.eigenvalues.min() >= floor * (1.0 - 1e-9));
            // The formula, block by block.
            let s: Vec<f64> = reused.iter().map(|(_, q)| cost_of(*q, c.cost)).collect();
            let w = expected_probabilities(&s, 10.0);
            let k = c.k;
            for d in 0..c.dims {
                let mut target = before.view((d * k, d * k), (k, k)) * (1.0 - c.rate);
                for ((t, _), wk) in reused.iter().zip(&w) {
                    let e = t.rows(d * k, k) - theta.rows(d * k, k);
                    target += &e * e.transpose() * (c.rate * wk);
                }
                let got = sigma.view((d * k, d * k), (k, k)).into_owned();
                let te = target.clone().symmetric_eigen();
                for (i, mu) in te.eigenvalues.iter().enumerate() {
                    let v = te.eigenvectors.column(i);
                    let err = (&got * v - v * mu.clamp(floor, ceiling)).norm();
                    prop_assert!(err <= 1e-8 * (1.0 + got.norm()), "eigenpair {i}: {err}");
                }
            }
            // Cross-dimension blocks stay zero.
            if c.dims == 2 {
                prop_assert!(sigma.view((0, k), (k, k)).norm() == 0.0);
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Hand-computed example
// ---------------------------------------------------------------------------

/// PI-BB's covariance adaptation by hand. Three rollouts of one step in one
/// dimension with two kernels, current mean theta = (0, 0):
///
///   theta_1 = (1, 0), theta_2 = (0, 2), theta_3 = (-1, -1),
///   log-rewards -1, -2, -3, so with "neg-log" S = 1, 2, 3 (normalized 0, 1/2, 1).
///
/// With h = 2 ln 2: exp(-h x) = 2^(-2x) = 1, 1/2, 1/4, normalized 4/7, 2/7, 1/7
/// (the `pi-bb` updater's theta' for them is checked in psearch-updaters).
///
/// Covariance, eps_k = theta_k - (0, 0):
///   Sigma_new = 4/7 [[1,0],[0,0]] + 2/7 [[0,0],[0,4]] + 1/7 [[1,1],[1,1]]
///             = [[5/7, 1/7], [1/7, 9/7]].
/// (a) Sigma_0 = I, rate 1/2, clamp [0.01, 10] (inactive):
///   Sigma' = (I + Sigma_new) / 2 = [[6/7, 1/14], [1/14, 8/7]]
///          = [[0.8571428571428571, 0.07142857142857142], [.., 1.1428571428571428]],
///   eigenvalues 1 -+ sqrt((1/7)^2 + (1/14)^2) = 1 -+ sqrt(5)/14 = 0.840280858750015, 1.159719141249985.
/// (b) rate 1, clamp [0.01, 1.2] x the initial eigenvalue 1: Sigma_new has
///   eigenvalues 1 -+ sqrt(5)/7 = 0.68056171750003, 1.31943828249997; the larger
///   is clamped to 1.2 along its eigenvector v2 ~ (1, 2 + sqrt 5):
///   (5/7 - l2) x + y/7 = 0 -> y = (7 l2 - 5) x = (2 + sqrt 5) x, |v2|^2 = 10 + 4 sqrt 5 = 18.94427190999916,
///   Sigma_b = Sigma_new - (l2 - 1.2) v2 v2^T, c = (l2 - 1.2) / |v2|^2 = 0.11943828249997002 / 18.94427190999916
///           = 0.006304717492833712,
///   Sigma_b = [[5/7 - c, 1/7 - c (2 + sqrt 5)], [.., 9/7 - c (9 + 4 sqrt 5)]]
///           = [[0.7079809967928806, 0.1161499309785672], [.., 1.1725807207071495]].
#[test]
fn pi_bb_covariance_by_hand() {
    let h = 2.0 * std::f64::consts::LN_2;
    let thetas = [[1.0, 0.0], [0.0, 2.0], [-1.0, -1.0]];
    let eye = Covariance::diagonal(1, 2, DVector::from_vec(vec![1.0, 1.0])).unwrap();
    let theta = DVector::zeros(2);
    for cost in [CostMapping::NegLog, CostMapping::Negated] {
        // "negated": returns 3, 2, 1 give S = -3, -2, -1, the same normalized costs.
        let rs: Vec<Rollout> = thetas
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let rewards = match cost {
                    CostMapping::NegLog => Rewards::Log(vec![-(i as f64) - 1.0]),
                    CostMapping::Negated => Rewards::Linear(vec![3.0 - i as f64]),
                };
                Rollout::new(
                    i,
                    DVector::from_row_slice(t),
                    true,
                    Outcome::new(rewards),
                    1,
                    eye.clone(),
                )
                .unwrap()
            })
            .collect();
        let refs: Vec<&Rollout> = rs.iter().collect();
        let ctx = AdaptContext {
            theta: &theta,
            reused: &refs,
            rollouts_done: 3,
            next_theta: &theta,
            generation: &[],
        };

        let mut a = PiBbCovariance::new(eye.clone(), h, cost, 0.5, [0.01, 10.0]).unwrap();
        a.adapt(&ctx).unwrap();
        let sa = a.covariance().dense();
        let expect_a = [
            [0.8571428571428571, 0.07142857142857142],
            [0.07142857142857142, 1.1428571428571428],
        ];
        for i in 0..2 {
            for j in 0..2 {
                assert!((sa[(i, j)] - expect_a[i][j]).abs() < 1e-14, "{sa}");
            }
        }
        let la = a.covariance().lambda();
        assert!(
            (la.min() - 0.840280858750015).abs() < 1e-14
                && (la.max() - 1.159719141249985).abs() < 1e-14
        );

        let mut b = PiBbCovariance::new(eye.clone(), h, cost, 1.0, [0.01, 1.2]).unwrap();
        b.adapt(&ctx).unwrap();
        let sb = b.covariance().dense();
        let expect_b = [
            [0.7079809967928806, 0.1161499309785672],
            [0.1161499309785672, 1.1725807207071495],
        ];
        for i in 0..2 {
            for j in 0..2 {
                assert!((sb[(i, j)] - expect_b[i][j]).abs() < 1e-14, "{sb}");
            }
        }
        let lb = b.covariance().lambda();
        assert!(
            (lb.min() - 0.68056171750003).abs() < 1e-14 && lb.max() == 1.2,
            "{lb}"
        );
    }
}

/// The config's two starts: `variance` gives Sigma_0 = variance I, held with
/// explicit identity eigenvectors (so PoWER's `weights = "auto"` sees a full
/// Sigma from the first rollout on); `beta_0` gives beta_0 R^-1 (R built
/// here). Both or neither is an error naming `variance`.
#[test]
fn config_starts_from_variance_times_identity_or_beta_r_inverse() {
    let (dims, k) = (2, 5);
    let policy = ijspeert(dims, k);
    let ctx = BuildContext::standalone().with_policy(&policy);
    let config = |variance, beta_0| PiBbCovarianceConfig {
        variance,
        beta_0,
        h: 10.0,
        cost: CostMapping::NegLog,
        learning_rate: 1.0,
        clamp: [0.01, 10.0],
    };
    let iso = config(Some(3.0), None).build(&ctx).unwrap();
    let cov = iso.covariance();
    assert!(!cov.is_diagonal());
    for d in 0..dims {
        assert_eq!(cov.psi(d).unwrap(), &DMatrix::identity(k, k));
    }
    assert_eq!(cov.lambda(), &DVector::from_element(dims * k, 3.0));

    let smooth = config(None, Some(200.0)).build(&ctx).unwrap();
    let dense = smooth.covariance().dense();
    let want = r_inverse(k) * 200.0;
    for d in 0..dims {
        let block = dense.view((d * k, d * k), (k, k));
        assert!((block - &want).amax() <= 1e-9 * want.amax(), "block {d}");
    }
    assert_eq!(dense.view((0, k), (k, k)).amax(), 0.0);

    for (v, b) in [(Some(1.0), Some(1.0)), (None, None)] {
        let Err(e) = config(v, b).build(&ctx) else {
            panic!("{v:?}, {b:?}: built");
        };
        let e = e.to_string();
        assert!(e.starts_with("variance:") && e.contains("beta_0"), "{e}");
    }
}
