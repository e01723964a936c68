//! The runaway of the full-W_t PoWER step when rewards cover only part of
//! the movement (issue: learned ball-in-cup motions beyond the robot's
//! limits), reproduced on ball-in-cup, and the
//! properties of the fix: the search distribution N(theta, Sigma / kappa)
//! as a prior on the new mean,
//!
//!   step_d = B (B^T A B + kappa I)^-1 B^T r,   B = Psi_d Lambda_d^1/2,
//!   A = sum_j w_j G_jd,   r = sum_j w_j G_jd eps_jd,
//!
//! checked here against bounds derived by hand, not against the library.

use std::sync::Arc;

use proptest::prelude::*;
use psearch::explorers::{Noise, lower_bound_eigenvalues_with};
use psearch::nalgebra::{DMatrix, DVector};
use psearch::updaters::{Power, WeightForm};
use psearch::{Covariance, Experiment, Outcome, Rewards, Rollout, UpdateContext, Updater};
use psearch_test_support::{experiment, proptest_config};

/// The first 40 rollouts of the shipped Fig. 7 eigen-Lambda setup from
/// +80 mm, with Eq. (4) and Eq. (8) as written (PoWER's prior weight
/// `kappa`), seed `seed`. Returns the largest update step in units of the
/// exploration it was taken under (the Sigma_k^-1 norm) and the largest
/// exploration of any rollout in the units of its own Sigma.
fn ball_in_cup_steps(kappa: f64, seed: u64) -> (f64, f64) {
    let path = experiment("sensitivity/as-written-far.toml");
    let loaded = Experiment::load(
        &path,
        &[
            "rollouts=40".into(),
            format!("updater.prior_weight={kappa:?}"),
            format!("seed={seed}"),
        ],
        &crate::registry(),
    )
    .unwrap();
    let mut learner = loaded.experiment.build(&loaded.context).unwrap();
    let whitened = |cov: &Covariance, v: &DVector<f64>| {
        let c = cov.to_eigenbasis(v);
        c.iter()
            .zip(cov.lambda().iter())
            .map(|(x, l)| x * x / l)
            .sum::<f64>()
            .sqrt()
    };
    let (mut step, mut explored) = (0.0f64, 0.0f64);
    while !learner.is_done() {
        let before = learner.theta().clone();
        let cov = learner.explorer().covariance().clone();
        let r = learner.step().unwrap();
        explored = explored.max(whitened(&r.covariance, &r.exploration));
        step = step.max(whitened(&cov, &(learner.theta() - &before)));
    }
    (step, explored)
}

/// The measured runaway (a last-kernel weight from -0.08 to 20.9 in one
/// update, seed 0): Eq. (4) as written steps thousands of standard
/// deviations along directions that only the steps just before t_c see;
/// with the prior no step is longer than the explorations it averages.
#[test]
fn ball_in_cup_full_w_runs_away_without_the_prior_and_stays_bounded_with_it() {
    for seed in 0..3 {
        let (exact, explored) = ball_in_cup_steps(0.0, seed);
        assert!(
            exact > 100.0 * explored,
            "seed {seed}: exact Eq. (4) step {exact:.1} sigma vs explorations up to {explored:.1}"
        );
        let (prior, explored) = ball_in_cup_steps(1.0, seed);
        assert!(
            prior <= explored,
            "seed {seed}: step {prior:.2} sigma vs explorations up to {explored:.2}"
        );
    }
}

// ---------------------------------------------------------------------------
// Properties of one update with rewards on the first m of T steps
// ---------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Partial {
    k: usize,
    basis: DMatrix<f64>,
    psi: DMatrix<f64>,
    lambda: DVector<f64>,
    theta: DVector<f64>,
    eps: Vec<DVector<f64>>,
    rewards: Vec<Vec<f64>>,
    kappa: f64,
}

fn orthonormal(k: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(-1.0..1.0f64, k * k)
        .prop_map(move |v| DMatrix::from_row_slice(k, k, &v).qr().q())
}

/// One dimension, k kernels, T steps of normalized Gaussian-like rows, and
/// every rollout rewarded on its own first m_j < T steps only.
fn partial() -> impl Strategy<Value = Partial> {
    (2..=6usize, 1..=5usize).prop_flat_map(|(k, j)| {
        let steps = 3 * k + 4;
        (
            // Strictly positive, so no row of the basis sums to zero (a
            // shrunk all-zero row made the basis NaN, not a PoWER input).
            prop::collection::vec(1e-3..1.0f64, steps * k),
            orthonormal(k),
            prop::collection::vec(-12.0..0.0f64, k),
            prop::collection::vec(-3.0..3.0f64, k),
            prop::collection::vec(prop::collection::vec(-3.0..3.0f64, k), j),
            prop::collection::vec((1..steps, prop::collection::vec(0.01..1.0f64, steps)), j),
            prop_oneof![Just(1.0), 0.01..10.0f64],
        )
            .prop_map(move |(b, psi, log_l, theta, eps, rew, kappa)| {
                let mut basis = DMatrix::from_row_slice(steps, k, &b);
                // Late kernels barely active early on, as a DMP's are.
                for t in 0..steps {
                    for i in 0..k {
                        let c = (i as f64 + 0.5) / k as f64 * steps as f64;
                        basis[(t, i)] *= (-((t as f64 - c) / 2.0).powi(2)).exp() + 1e-9;
                    }
                    let s = basis.row(t).sum();
                    basis.row_mut(t).scale_mut(1.0 / s);
                }
                let lambda = DVector::from_iterator(k, log_l.iter().map(|l| l.exp()));
                let rewards = rew
                    .into_iter()
                    .map(|(m, r)| {
                        r.iter()
                            .enumerate()
                            .map(|(t, &x)| if t < m { x } else { 0.0 })
                            .collect()
                    })
                    .collect();
                Partial {
                    k,
                    basis,
                    psi,
                    lambda,
                    theta: DVector::from_vec(theta),
                    eps: eps.into_iter().map(DVector::from_vec).collect(),
                    rewards,
                    kappa,
                }
            })
    })
}

fn cov(p: &Partial) -> Covariance {
    Covariance::eigen(1, p.k, Arc::new(vec![p.psi.clone()]), p.lambda.clone()).unwrap()
}

fn step(p: &Partial) -> DVector<f64> {
    let mut power = Power::new(WeightForm::Full)
        .with_prior_weight(p.kappa)
        .unwrap();
    let c = cov(p);
    let rollouts: Vec<Rollout> = p
        .eps
        .iter()
        .zip(&p.rewards)
        .enumerate()
        .map(|(j, (e, r))| {
            let steps = r.len();
            let mut ro = Rollout::new(
                j,
                &p.theta + e,
                true,
                Outcome::new(Rewards::Linear(r.clone())),
                steps,
                c.clone(),
            )
            .unwrap();
            ro.stats = power.prepare(&ro, &p.basis).unwrap();
            ro
        })
        .collect();
    let refs: Vec<&Rollout> = rollouts.iter().collect();
    let next = power
        .update(&UpdateContext {
            theta: &p.theta,
            reused: &refs,
            covariance: &c,
            basis: &p.basis,
            generation: &[],
        })
        .unwrap();
    next - &p.theta
}

/// Q_jt / max_j Q_j0 (the relative weights PoWER uses) and the whitened
/// Gram M_j = B^T G_j B of each rollout, computed from the equations.
fn whitened(p: &Partial) -> (DMatrix<f64>, Vec<(f64, DMatrix<f64>)>) {
    let sigma = &p.psi * DMatrix::from_diagonal(&p.lambda) * p.psi.transpose();
    let b = &p.psi * DMatrix::from_diagonal(&p.lambda.map(f64::sqrt));
    let q0: Vec<f64> = p.rewards.iter().map(|r| r.iter().sum()).collect();
    let best = q0.iter().copied().fold(0.0, f64::max);
    let mut m = Vec::new();
    for r in &p.rewards {
        let mut g = DMatrix::zeros(p.k, p.k);
        let mut q = 0.0;
        for t in (0..r.len()).rev() {
            q += r[t];
            let phi = p.basis.row(t).transpose();
            let s = (phi.transpose() * &sigma * &phi)[(0, 0)];
            g += &phi * phi.transpose() * (q / best / s);
        }
        m.push((1.0, b.transpose() * g * &b));
    }
    (b, m)
}

proptest! {
    #![proptest_config(proptest_config(256))]

    /// The step lies in span{Sigma phi_t : t rewarded in some reused
    /// rollout}: along anything the rewarded steps do not see, theta stays.
    #[test]
    fn prior_step_moves_only_where_rewarded_steps_support(p in partial()) {
        let s = step(&p);
        let sigma = &p.psi * DMatrix::from_diagonal(&p.lambda) * p.psi.transpose();
        let rewarded = p.rewards.iter().map(|r| r.iter().rposition(|x| *x > 0.0).map_or(0, |t| t + 1)).max().unwrap();
        let cols: Vec<DVector<f64>> = (0..rewarded).map(|t| &sigma * p.basis.row(t).transpose()).collect();
        let span = DMatrix::from_columns(&cols);
        let svd = span.clone().svd(true, false);
        let u = svd.u.unwrap();
        // The rewarded rows are generic (positive random entries), so the
        // span has exactly min(rewarded, k) dimensions. Taking that many
        // singular vectors, not those above a cutoff, matters: a cutoff
        // (say 1e-9 of the largest) would call weakly supported but
        // supported directions "off-support", and the step may move along
        // one by up to cutoff * sigma_max^2 / kappa of its length.
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        let basis: Vec<_> = order
            .into_iter()
            .take(rewarded.min(p.k))
            .map(|i| u.column(i).into_owned())
            .collect();
        let mut rest = s.clone();
        for v in &basis {
            rest -= v * v.dot(&s);
        }
        prop_assert!(rest.norm() <= 1e-6 * (s.norm() + 1e-300) + 1e-12, "off-support part {} of {}", rest.norm(), s.norm());
    }

    /// ||step||_{Sigma^-1} <= sqrt( sum_j w_j e_j^T M_j e_j / (4 kappa) ),
    /// e_j = Sigma^-1/2 eps_j (Cauchy-Schwarz with v^T M (M + kappa)^-2 M... <= 1/(4 kappa)):
    /// a bound that does not depend on how ill-conditioned sum_j G_j is.
    #[test]
    fn prior_step_is_bounded_by_the_reused_explorations(p in partial()) {
        let s = step(&p);
        let (b, m) = whitened(&p);
        let b_inv = b.clone().try_inverse().unwrap();
        let step_w = &b_inv * &s;
        let mut bound = 0.0;
        for ((w, mj), e) in m.iter().zip(&p.eps) {
            let ew = &b_inv * e;
            bound += w * (ew.transpose() * mj * &ew)[(0, 0)];
        }
        let bound = (bound / (4.0 * p.kappa)).sqrt();
        prop_assert!(step_w.norm() <= bound * (1.0 + 1e-6) + 1e-9, "{} > {}", step_w.norm(), bound);
    }

    /// With every lambda > 0 the MAP step is (A + kappa Sigma^-1)^-1 r,
    /// A = sum_j w_j G_j, r = sum_j w_j G_j eps_j, from the equations.
    #[test]
    fn prior_step_is_the_map_closed_form(p in partial()) {
        let s = step(&p);
        let (b, m) = whitened(&p);
        let b_inv = b.clone().try_inverse().unwrap();
        let sigma_inv = b_inv.transpose() * &b_inv;
        let mut a = DMatrix::zeros(p.k, p.k);
        let mut r = DVector::zeros(p.k);
        for ((w, mj), e) in m.iter().zip(&p.eps) {
            let g = b_inv.transpose() * mj * &b_inv;
            r += &g * e * *w;
            a += g * *w;
        }
        let want = (a + sigma_inv * p.kappa).lu().solve(&r).unwrap();
        // Compare in the whitened norm, where the problem is well scaled.
        let err = (&b_inv * (&s - &want)).norm();
        let size = (&b_inv * &want).norm();
        prop_assert!(err <= 1e-6 * (size + 1e-12), "{err} vs {size}");
    }

    /// Eq. (8) over equally rewarded rollouts, with the sampled noise, is the
    /// plain mean of the squared eigen-coordinates of what was sampled: in a
    /// direction selection does not act on, nothing pushes Lambda up or down.
    #[test]
    fn equal_rewards_give_the_mean_squared_sampled_exploration(p in partial(), drift in prop::collection::vec(-5.0..5.0f64, 6)) {
        let c = cov(&p);
        let steps = p.rewards[0].len();
        let rollouts: Vec<Rollout> = p.eps.iter().enumerate().map(|(j, e)| {
            // Sampled around a mean that has since moved (by `drift`).
            let mut ro = Rollout::new(j, &p.theta + e, true, Outcome::new(Rewards::Linear(vec![0.5; steps])), steps, c.clone()).unwrap();
            ro.exploration = e.clone();
            ro
        }).collect();
        let refs: Vec<&Rollout> = rollouts.iter().collect();
        let moved = &p.theta + DVector::from_iterator(p.k, drift.iter().copied().take(p.k).chain(std::iter::repeat(0.0)).take(p.k));
        let got = lower_bound_eigenvalues_with(&c, &moved, &refs, Noise::Sampled, |_| 1.0).unwrap();
        for i in 0..p.k {
            let want = p.eps.iter().map(|e| (p.psi.column(i).dot(e)).powi(2)).sum::<f64>() / p.eps.len() as f64;
            prop_assert!((got[i] - want).abs() <= 1e-9 * (want + 1e-300), "{i}: {} vs {want}", got[i]);
        }
    }
}
