//! Property tests of the exploration updates: Eq. (6) / Eq. (8) with their
//! clamps (the `diagonal-adaptive` and `eigen-lambda` explorers), and the
//! beta_k R^-1 schedules of `correlated`.
//!
//! Every expectation is computed here, from the paper's equations, by
//! explicit loops over rollouts j:
//!
//!   Q_jt   = sum_{s >= t} r_js,
//!   Lambda'= sum_j w_j (Psi^T eps_j)^2 / sum_j w_j,  w_j = sum_t Q_jt   (Eq. 6 / 8),
//!   Sigma_k = beta_0 schedule(k) R^-1,  R = A2^T A2 built here,
//!
//! never from the library's own intermediate results.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use psearch_core::{
    AdaptContext, BuildContext, Covariance, Explorer, ExplorerConfig, Rewards, Rollout,
};
use psearch_explorers::{
    CorrelatedConfig, DiagonalAdaptiveConfig, EigenLambdaConfig, Schedule, lower_bound_eigenvalues,
};
use psearch_test_support::{
    Sigma, ijspeert, max_diff, proptest_config, q_values, r_inverse, rollouts as plain_rollouts,
    sigma,
};

// ---------------------------------------------------------------------------
// Eq. (6) and Eq. (8)
// ---------------------------------------------------------------------------

/// Eq. (6)/(8) by hand: sum_j w_j (Psi^T eps_j)^2 / sum_j w_j, w_j = sum_t Q_jt,
/// with Psi as the test knows it.
fn expected_lambda(
    dims: usize,
    k: usize,
    psi: Option<&[DMatrix<f64>]>,
    theta: &DVector<f64>,
    runs: &[(DVector<f64>, Vec<f64>)],
) -> DVector<f64> {
    let mut num = DVector::zeros(dims * k);
    let mut den = 0.0;
    for (th, rewards) in runs {
        let w: f64 = q_values(rewards).iter().sum();
        let eps = th - theta;
        for d in 0..dims {
            let e = eps.rows(d * k, k).into_owned();
            let coords = match psi {
                None => e,
                Some(p) => p[d].transpose() * e,
            };
            for i in 0..k {
                num[d * k + i] += w * coords[i].powi(2);
            }
        }
        den += w;
    }
    num / den
}

fn sym_eigenvalues(m: &DMatrix<f64>) -> DVector<f64> {
    m.clone().symmetric_eigen().eigenvalues
}

/// Orthonormality and reconstruction of a covariance held in eigen form,
/// checked on the dense matrix.
fn check_eigen_form(cov: &Covariance) -> Result<(), TestCaseError> {
    let k = cov.kernels();
    for d in 0..cov.dims() {
        if let Some(p) = cov.psi(d) {
            let err = (p.transpose() * p - DMatrix::identity(k, k)).amax();
            prop_assert!(err <= 1e-10, "Psi^T Psi - I = {err:e}");
        }
    }
    let s = cov.dense();
    let asym = (&s - s.transpose()).amax();
    prop_assert!(
        asym <= 1e-12 * s.amax().max(f64::MIN_POSITIVE),
        "Sigma not symmetric: {asym:e}"
    );
    let ev = sym_eigenvalues(&s);
    prop_assert!(
        ev.min() >= -1e-10 * ev.amax(),
        "Sigma has eigenvalue {}",
        ev.min()
    );
    prop_assert!(
        cov.lambda().iter().all(|&l| l >= 0.0),
        "negative eigenvalue {}",
        cov.lambda()
    );
    Ok(())
}

/// (theta_j, rewards r_jt) of the rollouts an exploration update reuses.
type Runs = Vec<(DVector<f64>, Vec<f64>)>;

/// Rollouts for the exploration update: thetas around a mean, rewards in
/// [0, 1] (some exactly zero), over a few steps.
fn adapt_runs(n: usize) -> impl Strategy<Value = (DVector<f64>, Runs)> {
    let reward = prop_oneof![1 => Just(0.0), 4 => 0.0..1.0f64];
    let run = (
        prop::collection::vec(-50.0..50.0f64, n),
        prop::collection::vec(reward, 1..6),
    );
    (
        prop::collection::vec(-10.0..10.0f64, n),
        prop::collection::vec(run, 1..8),
    )
        .prop_map(|(theta, runs)| {
            let theta = DVector::from_vec(theta);
            let runs = runs
                .into_iter()
                .map(|(e, r)| (&theta + DVector::from_vec(e), r))
                .collect();
            (theta, runs)
        })
}

fn has_reward(runs: &[(DVector<f64>, Vec<f64>)]) -> bool {
    runs.iter().any(|(_, r)| r.iter().any(|&v| v > 0.0))
}

fn relative_close(a: &DVector<f64>, b: &DVector<f64>, rel: f64) -> bool {
    a.iter()
        .zip(b.iter())
        .all(|(x, y)| (x - y).abs() <= rel * y.abs().max(1e-300) + 1e-300)
}

/// The dimension count and kernels of the adaptation problems, and a
/// random covariance with a random mean and rollouts around it.
fn eq8_problem() -> impl Strategy<Value = (usize, usize, Sigma, DVector<f64>, Runs)> {
    (1..=2usize, 1..=6usize, any::<bool>()).prop_flat_map(|(dims, k, corr)| {
        (
            Just(dims),
            Just(k),
            sigma(dims, k, corr),
            adapt_runs(dims * k),
        )
            .prop_map(|(dims, k, s, (theta, runs))| (dims, k, s, theta, runs))
    })
}

proptest! {
    #![proptest_config(proptest_config(128))]

    /// (6) Eq. (6) (Psi = I) and Eq. (8) (random orthonormal Psi) equal the
    /// hand-computed weighted average, are non-negative, and do not change
    /// when the rewards are scaled or reported as log-rewards far below
    /// double range.
    #[test]
    fn lower_bound_eigenvalues_are_the_weighted_average((dims, k, sigma, theta, runs) in eq8_problem()) {
        let cov = sigma.covariance(dims, k);
        let rs = plain_rollouts(&cov, &runs, |r| Rewards::Linear(r.to_vec()));
        let refs: Vec<&Rollout> = rs.iter().collect();
        let got = lower_bound_eigenvalues(&cov, &theta, &refs);
        if !has_reward(&runs) {
            prop_assert!(got.is_none());
            return Ok(());
        }
        let got = got.unwrap();
        let want = expected_lambda(dims, k, sigma.psi.as_deref(), &theta, &runs);
        prop_assert!(got.iter().all(|&l| l >= 0.0));
        prop_assert!(relative_close(&got, &want, 1e-10) || max_diff(&got, &want) <= 1e-12 * want.amax(),
            "Eq. (8): {got} vs {want}");
        for c in [1e-300, 1e300 / 10.0, 0.5 * f64::MAX] {
            let scaled = plain_rollouts(&cov, &runs, |r| Rewards::Linear(r.iter().map(|v| v * c).collect()));
            let refs: Vec<&Rollout> = scaled.iter().collect();
            let again = lower_bound_eigenvalues(&cov, &theta, &refs).unwrap();
            prop_assert!(max_diff(&again, &got) <= 1e-9 * got.amax(), "c = {c:e}: {again} vs {got}");
        }
        let logs = plain_rollouts(&cov, &runs, |r| Rewards::Log(r.iter().map(|v| v.ln() - 5000.0).collect()));
        let refs: Vec<&Rollout> = logs.iter().collect();
        let again = lower_bound_eigenvalues(&cov, &theta, &refs).unwrap();
        prop_assert!(max_diff(&again, &got) <= 1e-9 * got.amax(), "log r - 5000: {again} vs {got}");
    }

    /// (6) The adaptive explorers (Eq. 6 diagonal, Eq. 8 eigen-Lambda) after
    /// any number of adaptations: each step is clamp(Eq. (8)) relative to the
    /// initial eigenvalues, Psi stays the initial orthonormal Psi, and Sigma
    /// stays symmetric positive semi-definite.
    #[test]
    fn adaptive_explorers_stay_clamped_and_psd(
        dims in 1..=2usize,
        k in 1..=10usize,
        eigen in any::<bool>(),
        clamp in (0.01..1.0f64, 1.0..1000.0f64),
        variance in 1.0..5000.0f64,
        per_parameter in prop::option::of(prop::collection::vec(1.0..5000.0f64, 20)),
        steps in prop::collection::vec(adapt_runs(20), 1..12),
    ) {
        let policy = ijspeert(dims, k);
        let clamp = [clamp.0, clamp.1];
        let mut explorer: Box<dyn Explorer> = if eigen {
            EigenLambdaConfig { beta_0: variance, clamp, noise: Default::default(), step_size: None }.build(&BuildContext::standalone().with_policy(&policy)).unwrap()
        } else {
            let variances = per_parameter.map(|v| v[..dims * k].to_vec());
            DiagonalAdaptiveConfig { variance: variances.is_none().then_some(variance), variances, clamp }.build(&BuildContext::standalone().with_policy(&policy)).unwrap()
        };
        let initial = explorer.covariance().clone();
        check_eigen_form(&initial)?;
        prop_assert_eq!(initial.is_diagonal(), !eigen);
        if eigen {
            // Sigma_0 = beta_0 R^-1, with R from an A2 built here.
            let want = r_inverse(k) * variance;
            for d in 0..dims {
                let err = (initial.block(d) - &want).amax();
                prop_assert!(err <= 1e-9 * want.amax(), "Sigma_0 block {d} differs from beta_0 R^-1 by {err:e}");
            }
        }
        let psi: Vec<Option<DMatrix<f64>>> = (0..dims).map(|d| initial.psi(d).cloned()).collect();
        let n = dims * k;
        for (theta, runs) in &steps {
            let theta = theta.rows(0, n).into_owned();
            let runs: Vec<(DVector<f64>, Vec<f64>)> = runs.iter().map(|(th, r)| (th.rows(0, n).into_owned(), r.clone())).collect();
            let before = explorer.covariance().clone();
            let rs = plain_rollouts(&before, &runs, |r| Rewards::Linear(r.to_vec()));
            let refs: Vec<&Rollout> = rs.iter().collect();
            explorer.adapt(&AdaptContext { theta: &theta, reused: &refs, rollouts_done: rs.len(), next_theta: &theta, generation: &[], }).unwrap();
            let now = explorer.covariance();
            check_eigen_form(now)?;
            for (d, p) in psi.iter().enumerate() {
                prop_assert_eq!(now.psi(d), p.as_ref(), "Psi changed");
            }
            let want = if has_reward(&runs) {
                let blocks: Option<Vec<DMatrix<f64>>> = psi.iter().cloned().collect();
                let raw = expected_lambda(dims, k, blocks.as_deref(), &theta, &runs);
                raw.zip_map(initial.lambda(), |v, l0| v.max(clamp[0] * l0).min(clamp[1] * l0))
            } else {
                before.lambda().clone()
            };
            prop_assert!(relative_close(now.lambda(), &want, 1e-9), "{} vs {}", now.lambda(), want);
            for (l, l0) in now.lambda().iter().zip(initial.lambda().iter()) {
                prop_assert!(*l >= clamp[0] * l0 && *l <= clamp[1] * l0, "{l} outside {clamp:?} x {l0}");
            }
        }
    }
}

// ---------------------------------------------------------------------------
// beta_k schedules (7)
// ---------------------------------------------------------------------------

const KS: [usize; 12] = [0, 1, 10, 30, 59, 60, 61, 90, 120, 300, 1200, 100_000];

#[test]
fn schedules_follow_their_formulas() {
    let beta_0 = 3000.0;
    let tanh = Schedule::Tanh {
        center: 60.0,
        width: 30.0,
    };
    for k in KS {
        let kf = k as f64;
        let want = beta_0 * (1.0 - ((kf - 60.0) / 30.0).tanh()) / 2.0;
        let got = beta_0 * tanh.factor(k);
        assert!(
            (got - want).abs() <= 1e-12 * beta_0,
            "tanh at k = {k}: {got} vs {want}"
        );
    }
    assert_eq!(tanh.factor(60), 0.5);
    assert!((tanh.factor(0) - (1.0 + 2f64.tanh()) / 2.0).abs() < 1e-15);
    assert!(tanh.factor(100_000) >= 0.0 && tanh.factor(100_000) < 1e-15);
    for c in [1.0, 25.0, 300.0] {
        let hyp = Schedule::Hyperbolic { c };
        for k in KS {
            let want = beta_0 * c / (c + k as f64);
            assert!(
                (beta_0 * hyp.factor(k) - want).abs() <= 1e-12 * beta_0,
                "hyperbolic c = {c} at k = {k}"
            );
        }
        assert_eq!(hyp.factor(0), 1.0);
    }
    assert_eq!(Schedule::Constant.factor(1234), 1.0);
    // The config defaults are the paper's baseline: center 60, width 30.
    let parsed: Schedule = psearch_core::serde_json::from_str(r#"{"type": "tanh"}"#).unwrap();
    assert_eq!(parsed, tanh);
}

/// (7) The correlated explorer's Sigma after adapt at k is beta_k R^-1, for
/// every schedule, compared densely with an inverse computed here.
#[test]
fn correlated_explorer_is_beta_k_r_inverse() {
    let beta_0 = 2000.0;
    for (dims, k) in [(1, 10), (2, 4), (1, 1), (3, 7)] {
        let policy = ijspeert(dims, k);
        let r_inv = r_inverse(k);
        let schedules = [
            Schedule::Constant,
            Schedule::Tanh {
                center: 60.0,
                width: 30.0,
            },
            Schedule::Tanh {
                center: 5.0,
                width: 2.0,
            },
            Schedule::Hyperbolic { c: 50.0 },
        ];
        for schedule in &schedules {
            let cfg: Box<dyn ExplorerConfig> = Box::new(CorrelatedConfig {
                beta_0,
                schedule: *schedule,
            });
            // Through the registry, as a config file would build it.
            let json = psearch_core::serde_json::to_string(&cfg).unwrap();
            let cfg: Box<dyn ExplorerConfig> = psearch_core::serde_json::from_str(&json).unwrap();
            let mut explorer = cfg
                .build(&BuildContext::standalone().with_policy(&policy))
                .unwrap();
            let want0 = &r_inv * beta_0;
            let dense = explorer.covariance().dense();
            assert!(
                blockdiag_close(&dense, &want0, dims, k),
                "{schedule:?} initial Sigma"
            );
            let theta = DVector::zeros(dims * k);
            for kk in KS {
                explorer
                    .adapt(&AdaptContext {
                        theta: &theta,
                        reused: &[],
                        rollouts_done: kk,
                        next_theta: &theta,
                        generation: &[],
                    })
                    .unwrap();
                let factor = paper_factor(schedule, kk as f64);
                let want = &r_inv * (beta_0 * factor);
                let dense = explorer.covariance().dense();
                assert!(
                    blockdiag_close(&dense, &want, dims, k),
                    "{schedule:?} at k = {kk} (dims {dims}, kernels {k})"
                );
                check_eigen_form(explorer.covariance()).unwrap();
            }
        }
    }
}

/// beta_k / beta_0 as the paper and the benchmark write it.
fn paper_factor(schedule: &Schedule, k: f64) -> f64 {
    match *schedule {
        Schedule::Constant => 1.0,
        Schedule::Tanh { center, width } => (1.0 - ((k - center) / width).tanh()) / 2.0,
        Schedule::Hyperbolic { c } => c / (c + k),
    }
}

/// `dense` is blockdiag(block, ..., block) to 1e-9 of the block's largest entry.
fn blockdiag_close(dense: &DMatrix<f64>, block: &DMatrix<f64>, dims: usize, k: usize) -> bool {
    let want = DMatrix::from_fn(dims * k, dims * k, |i, j| {
        if i / k == j / k {
            block[(i % k, j % k)]
        } else {
            0.0
        }
    });
    let err = (dense - &want).amax();
    err <= 1e-9 * block.amax().max(f64::MIN_POSITIVE) || (block.amax() < 1e-300 && err == 0.0)
}

/// The shrunk case that found the overflow bug: three finite rewards whose
/// linear sum overflows. Q_t stays finite in log space and neither Eq. (4)
/// nor Eq. (8) notices the scale.
#[test]
fn overflowing_reward_sums_keep_their_weight() {
    let rewards = [0.7265829208056922, 0.5575652364899376, 0.8717467428430925];
    let c = 0.5 * f64::MAX;
    let scaled: Vec<f64> = rewards.iter().map(|r| r * c).collect();
    assert!(scaled.iter().all(|r| r.is_finite()) && scaled.iter().sum::<f64>().is_infinite());
    let log_q = Rewards::Linear(scaled.clone()).log_q(0).unwrap();
    for (t, l) in log_q.iter().enumerate() {
        let want = rewards[t..].iter().sum::<f64>().ln() + c.ln();
        assert!(
            (l - want).abs() <= 1e-12 * want,
            "log Q_{t} = {l}, want {want}"
        );
    }
    let cov = Covariance::diagonal(1, 1, DVector::from_element(1, 0.1)).unwrap();
    let theta = DVector::zeros(1);
    let runs = vec![
        (DVector::from_element(1, 2.0), rewards.to_vec()),
        (DVector::from_element(1, -1.0), vec![0.2; 3]),
    ];
    let plain = plain_rollouts(&cov, &runs, |r| Rewards::Linear(r.to_vec()));
    let huge = plain_rollouts(&cov, &runs, |r| {
        Rewards::Linear(r.iter().map(|v| v * c).collect())
    });
    let [a, b] = [&plain, &huge].map(|rs| {
        let refs: Vec<&Rollout> = rs.iter().collect();
        lower_bound_eigenvalues(&cov, &theta, &refs).expect("rewarded rollouts")
    });
    assert!(max_diff(&a, &b) <= 1e-12 * a.amax(), "Eq. (6): {a} vs {b}");
}
