//! Property tests of PoWER's mean update, the paper's Eq. (4), full and
//! diagonal W_t.
//!
//! Every expectation is computed here, from the paper's equations, by
//! explicit loops over rollouts j and time steps t:
//!
//!   Q_jt   = sum_{s >= t} r_js,
//!   W_jt   = phi_t phi_t^T / (phi_t^T Sigma_j phi_t)   (full form),
//!   W_jt   = diag(phi_t)^2 / (phi_t^T Sigma_j phi_t)    (diagonal form),
//!   G_j    = sum_t Q_jt W_jt,
//!   theta' = (sum_j G_j)^-1 sum_j G_j theta_j           (Eq. 4, eps_j = theta_j - theta),
//!   L(th)  = -sum_j sum_t Q_jt (theta_j - th)^T W_jt (theta_j - th),
//!
//! never from the library's own intermediate results.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use psearch_core::{
    BuildContext, ExplorerConfig, Outcome, PolicyRepresentation, Rewards, Rollout, UpdateContext,
    Updater,
};
use psearch_explorers::EigenLambdaConfig;
use psearch_test_support::{Sigma, basis, ijspeert, max_diff, proptest_config, q_values, sigma};
use psearch_updaters::{Power, WeightForm};

// ---------------------------------------------------------------------------
// Random problems
// ---------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Run {
    theta: DVector<f64>,
    rewards: Vec<f64>,
    sigma: Sigma,
}

/// One PoWER update problem: a basis, the current mean and the reused rollouts.
#[derive(Debug, Clone)]
struct Case {
    dims: usize,
    k: usize,
    steps: usize,
    basis: DMatrix<f64>,
    theta: DVector<f64>,
    runs: Vec<Run>,
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Diagonal,
    Either,
}

/// A random orthonormal k x k matrix (the Q of a random matrix).
fn case(kind: Kind) -> impl Strategy<Value = Case> {
    case_with(kind, false)
}

/// `short`: 1 <= steps <= kernels, so sum_j G_j (full form) is singular.
fn case_with(kind: Kind, short: bool) -> impl Strategy<Value = Case> {
    let corr = match kind {
        Kind::Diagonal => Just(false).boxed(),
        Kind::Either => any::<bool>().boxed(),
    };
    (1..=2usize, 1..=5usize, 1..=6usize, corr).prop_flat_map(move |(dims, k, j, corr)| {
        let n = dims * k;
        let steps = if short { 1..=k } else { (k + 1)..=(3 * k + 8) };
        steps.prop_flat_map(move |steps| {
            let run = (
                prop::collection::vec(-5.0..5.0f64, n),
                prop::collection::vec(0.01..1.0f64, steps),
                sigma(dims, k, corr),
            );
            (
                basis(steps, k),
                prop::collection::vec(-10.0..10.0f64, n),
                prop::collection::vec(run, j),
            )
                .prop_map(move |(basis, theta, runs)| {
                    let theta = DVector::from_vec(theta);
                    let runs = runs
                        .into_iter()
                        .map(|(eps, rewards, sigma)| Run {
                            theta: &theta + DVector::from_vec(eps),
                            rewards,
                            sigma,
                        })
                        .collect();
                    Case {
                        dims,
                        k,
                        steps,
                        basis,
                        theta,
                        runs,
                    }
                })
        })
    })
}

// ---------------------------------------------------------------------------
// Driving the library
// ---------------------------------------------------------------------------

/// Rollouts as the loop makes them: `Rollout::new`, then `power.prepare`.
fn rollouts_with(
    case: &Case,
    power: &mut Power,
    rewards: impl Fn(&Run) -> Rewards,
) -> Vec<Rollout> {
    case.runs
        .iter()
        .enumerate()
        .map(|(j, run)| {
            let cov = run.sigma.covariance(case.dims, case.k);
            let mut r = Rollout::new(
                j,
                run.theta.clone(),
                true,
                Outcome::new(rewards(run)),
                case.steps,
                cov,
            )
            .unwrap();
            r.stats = power.prepare(&r, &case.basis).unwrap();
            r
        })
        .collect()
}

fn rollouts(case: &Case, power: &mut Power) -> Vec<Rollout> {
    rollouts_with(case, power, |run| Rewards::Linear(run.rewards.clone()))
}

fn update(case: &Case, power: &mut Power, rollouts: &[&Rollout]) -> DVector<f64> {
    let current = case.runs[0].sigma.covariance(case.dims, case.k);
    power
        .update(&UpdateContext {
            theta: &case.theta,
            reused: rollouts,
            covariance: &current,
            basis: &case.basis,
            generation: &[],
        })
        .unwrap()
}

fn power_update(case: &Case, form: WeightForm) -> DVector<f64> {
    let mut power = Power::new(form);
    let rs = rollouts(case, &mut power);
    let refs: Vec<&Rollout> = rs.iter().collect();
    update(case, &mut power, &refs)
}

// ---------------------------------------------------------------------------
// Independent expectations
// ---------------------------------------------------------------------------

fn phi_sigma_phi(case: &Case, run: &Run, d: usize, t: usize) -> f64 {
    let phi = case.basis.row(t).transpose();
    (phi.transpose() * run.sigma.block(d, case.k) * &phi)[(0, 0)]
}

/// G_jd = sum_t Q_jt phi phi^T / (phi^T Sigma_jd phi).
fn gram_full(case: &Case, run: &Run, d: usize) -> DMatrix<f64> {
    let q = q_values(&run.rewards);
    let mut g = DMatrix::zeros(case.k, case.k);
    for (t, qt) in q.iter().enumerate() {
        let phi = case.basis.row(t).transpose();
        g += &phi * phi.transpose() * (qt / phi_sigma_phi(case, run, d, t));
    }
    g
}

/// diag(G_jd) of the diagonal form: sum_t Q_jt phi_i^2 / (phi^T Sigma_jd phi).
fn gram_diag(case: &Case, run: &Run, d: usize) -> DVector<f64> {
    let q = q_values(&run.rewards);
    let mut g = DVector::zeros(case.k);
    for (t, qt) in q.iter().enumerate() {
        let w = qt / phi_sigma_phi(case, run, d, t);
        for i in 0..case.k {
            g[i] += w * case.basis[(t, i)].powi(2);
        }
    }
    g
}

/// Eq. (4), full W_t: theta'_d = (sum_j G_jd)^-1 sum_j G_jd theta_jd.
fn expected_full(case: &Case) -> DVector<f64> {
    let k = case.k;
    let mut out = DVector::zeros(case.dims * k);
    for d in 0..case.dims {
        let mut lhs = DMatrix::zeros(k, k);
        let mut rhs = DVector::zeros(k);
        for run in &case.runs {
            let g = gram_full(case, run, d);
            rhs += &g * run.theta.rows(d * k, k);
            lhs += g;
        }
        let inv = lhs
            .try_inverse()
            .expect("sum_j G_j is invertible for steps > kernels");
        out.rows_mut(d * k, k).copy_from(&(inv * rhs));
    }
    out
}

/// Eq. (4), diagonal W_t: a per-parameter G-weighted mean.
fn expected_diag(case: &Case) -> DVector<f64> {
    let k = case.k;
    let mut num = DVector::zeros(case.dims * k);
    let mut den = DVector::zeros(case.dims * k);
    for run in &case.runs {
        for d in 0..case.dims {
            let g = gram_diag(case, run, d);
            for i in 0..k {
                num[d * k + i] += g[i] * run.theta[d * k + i];
                den[d * k + i] += g[i];
            }
        }
    }
    num.component_div(&den)
}

/// The sampled lower bound L(theta') (up to a constant), by explicit sums over j and t.
fn lower_bound(case: &Case, th: &DVector<f64>, form: WeightForm) -> f64 {
    let k = case.k;
    let mut total = 0.0;
    for run in &case.runs {
        let q = q_values(&run.rewards);
        for d in 0..case.dims {
            let e = run.theta.rows(d * k, k) - th.rows(d * k, k);
            for (t, qt) in q.iter().enumerate() {
                let phi = case.basis.row(t).transpose();
                let quad = match form {
                    WeightForm::Full => phi.dot(&e).powi(2),
                    _ => (0..k).map(|i| phi[i].powi(2) * e[i].powi(2)).sum(),
                };
                total -= qt * quad / phi_sigma_phi(case, run, d, t);
            }
        }
    }
    total
}

/// The plain mean of the reused theta_j.
fn mean_theta(case: &Case) -> DVector<f64> {
    let mut m = DVector::zeros(case.theta.len());
    for run in &case.runs {
        m += &run.theta;
    }
    m / case.runs.len() as f64
}

/// max |theta| over the mean and the rollouts: the scale of the problem.
fn scale(case: &Case) -> f64 {
    case.runs
        .iter()
        .map(|r| r.theta.amax())
        .fold(case.theta.amax(), f64::max)
        .max(1.0)
}

fn forms() -> impl Strategy<Value = WeightForm> {
    prop_oneof![Just(WeightForm::Full), Just(WeightForm::Diagonal)]
}

fn expected(case: &Case, form: WeightForm) -> DVector<f64> {
    match form {
        WeightForm::Full => expected_full(case),
        _ => expected_diag(case),
    }
}

// ---------------------------------------------------------------------------
// PoWER, Eq. (4)
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(proptest_config(128))]

    /// (1) Diagonal Sigma, diagonal form: theta' is a convex combination of the
    /// theta_j, coordinate by coordinate.
    #[test]
    fn diagonal_update_is_a_convex_combination(case in case(Kind::Diagonal)) {
        let next = power_update(&case, WeightForm::Diagonal);
        let tol = 1e-12 * scale(&case);
        for i in 0..next.len() {
            let lo = case.runs.iter().map(|r| r.theta[i]).fold(f64::INFINITY, f64::min);
            let hi = case.runs.iter().map(|r| r.theta[i]).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!(next[i] >= lo - tol && next[i] <= hi + tol,
                "theta'[{i}] = {} outside [{lo}, {hi}]", next[i]);
        }
    }

    /// (3, general) Both forms equal Eq. (4) computed here by loops over t,
    /// for random rewards and random (diagonal or correlated) Sigma_j.
    #[test]
    fn update_matches_eq4_closed_form(case in case(Kind::Either), form in forms()) {
        let next = power_update(&case, form);
        let want = expected(&case, form);
        let err = max_diff(&next, &want);
        prop_assert!(err <= 1e-9 * scale(&case), "{form:?}: |theta' - closed form| = {err:e}\n{next}\n{want}");
    }

    /// (2) Scaling every reward by c > 0, reporting the rewards as
    /// log-rewards far below double range, and permuting the reused
    /// rollouts all leave theta' unchanged.
    #[test]
    fn update_is_invariant_to_reward_scale_and_order(
        case in case(Kind::Either),
        form in forms(),
        exponent in -300.0..300.0f64,
        log_shift in -5000.0..-800.0f64,
        seed in any::<u64>(),
    ) {
        let mut power = Power::new(form);
        let base = rollouts(&case, &mut power);
        let refs: Vec<&Rollout> = base.iter().collect();
        let reference = update(&case, &mut power, &refs);
        let tol = 1e-9 * scale(&case);

        // The last c makes every reward finite (r <= 1) but their sum overflow.
        for c in [1e-300, 10f64.powf(exponent), 1e300 / case.steps as f64, 0.5 * f64::MAX] {
            let scaled = rollouts_with(&case, &mut power, |run| Rewards::Linear(run.rewards.iter().map(|r| r * c).collect()));
            let refs: Vec<&Rollout> = scaled.iter().collect();
            let got = update(&case, &mut power, &refs);
            prop_assert!(max_diff(&got, &reference) <= tol, "c = {c:e}: {got} vs {reference}");
        }
        // Log-rewards far below (returns underflow to 0) and far above
        // (returns overflow to inf) double range.
        for shift in [-5000.0, log_shift, 5000.0] {
            let logs = rollouts_with(&case, &mut power, |run| Rewards::Log(run.rewards.iter().map(|r| r.ln() + shift).collect()));
            prop_assert!(logs.iter().all(|r| r.ret() == if shift < 0.0 { 0.0 } else { f64::INFINITY }), "outside double range");
            let refs: Vec<&Rollout> = logs.iter().collect();
            let got = update(&case, &mut power, &refs);
            prop_assert!(max_diff(&got, &reference) <= tol, "log r + {shift}: {got} vs {reference}");
        }
        // A permutation of the reused rollouts (Fisher-Yates from the seed).
        let mut order: Vec<usize> = (0..base.len()).collect();
        let mut s = seed;
        for i in (1..order.len()).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            order.swap(i, (s >> 33) as usize % (i + 1));
        }
        let refs: Vec<&Rollout> = order.iter().map(|&i| &base[i]).collect();
        let got = update(&case, &mut power, &refs);
        prop_assert!(max_diff(&got, &reference) <= tol, "order {order:?}: {got} vs {reference}");
    }

    /// (3) Equal rewards, equal Sigma_j, equal per-step profiles: every G_j is
    /// the same, so theta' = theta + mean eps, in both forms (the full form
    /// also against the loop-over-t closed form).
    #[test]
    fn equal_rollout_weights_give_the_mean(mut case in case(Kind::Either), form in forms()) {
        let (rewards, sigma) = (case.runs[0].rewards.clone(), case.runs[0].sigma.clone());
        for run in &mut case.runs {
            run.rewards = rewards.clone();
            run.sigma = sigma.clone();
        }
        let next = power_update(&case, form);
        let tol = 1e-9 * scale(&case);
        let eps_mean = case.runs.iter().fold(DVector::zeros(case.theta.len()), |acc, r| acc + (&r.theta - &case.theta))
            / case.runs.len() as f64;
        let plain = &case.theta + eps_mean;
        prop_assert!(max_diff(&plain, &mean_theta(&case)) <= 1e-12 * scale(&case));
        prop_assert!(max_diff(&next, &plain) <= tol, "{form:?}: {next} vs mean {plain}");
        prop_assert!(max_diff(&next, &expected(&case, form)) <= tol);
    }

    /// (4) One rollout carries all the reward (the others exactly zero, as
    /// linear zeros or as log-rewards of -inf): theta' lands on it.
    #[test]
    fn one_rewarded_rollout_takes_the_mean(case in case(Kind::Either), form in forms(), pick in any::<prop::sample::Index>(), log in any::<bool>()) {
        let chosen = pick.index(case.runs.len());
        let mut power = Power::new(form);
        let target = case.runs[chosen].theta.clone();
        let rs = rollouts_with(&case, &mut power, |run| {
            let this = std::ptr::eq(run, &case.runs[chosen]);
            match (this, log) {
                (true, false) => Rewards::Linear(run.rewards.clone()),
                (true, true) => Rewards::Log(run.rewards.iter().map(|r| r.ln()).collect()),
                (false, false) => Rewards::Linear(vec![0.0; run.rewards.len()]),
                (false, true) => Rewards::Log(vec![f64::NEG_INFINITY; run.rewards.len()]),
            }
        });
        let refs: Vec<&Rollout> = rs.iter().collect();
        let next = update(&case, &mut power, &refs);
        prop_assert!(max_diff(&next, &target) <= 1e-9 * scale(&case), "{form:?}: {next} vs {target}");

        // And when no rollout carries any reward, theta stays where it is.
        let none = rollouts_with(&case, &mut power, |run| Rewards::Linear(vec![0.0; run.rewards.len()]));
        let refs: Vec<&Rollout> = none.iter().collect();
        prop_assert_eq!(update(&case, &mut power, &refs), case.theta.clone());
    }

    /// (5) theta' maximizes the sampled lower bound: no perturbation, in
    /// either sign, increases L (full W_t for the full form, diag(W_t) for
    /// the diagonal one).
    #[test]
    fn update_maximizes_the_sampled_lower_bound(
        case in case(Kind::Either),
        form in forms(),
        deltas in prop::collection::vec((prop::collection::vec(-1.0..1.0f64, 10), -3.0..0.5f64), 8),
    ) {
        let next = power_update(&case, form);
        let best = lower_bound(&case, &next, form);
        prop_assert!(best <= 0.0);
        for (dir, e) in &deltas {
            let delta = DVector::from_fn(next.len(), |i, _| dir[i % dir.len()] * 10f64.powf(*e) * scale(&case));
            for sign in [1.0, -1.0] {
                let moved = lower_bound(&case, &(&next + &delta * sign), form);
                prop_assert!(moved <= best + 1e-11 * best.abs(),
                    "{form:?}: L(theta' {} delta) = {moved} > L(theta') = {best} (|delta| = {:e})",
                    if sign > 0.0 { "+" } else { "-" }, delta.norm());
            }
        }
    }

    /// With fewer samples than kernels sum_j G_j is singular: theta' still
    /// maximizes L, and the step theta' - theta has no component along the
    /// null space of sum_j G_j (computed here), where no rollout carries
    /// information.
    #[test]
    fn singular_full_form_moves_only_where_informed(
        case in case_with(Kind::Either, true),
        deltas in prop::collection::vec(prop::collection::vec(-1.0..1.0f64, 10), 4),
    ) {
        let next = power_update(&case, WeightForm::Full);
        prop_assert!(next.iter().all(|v| v.is_finite()));
        let k = case.k;
        let step = &next - &case.theta;
        for d in 0..case.dims {
            let lhs = case.runs.iter().fold(DMatrix::zeros(k, k), |acc, run| acc + gram_full(&case, run, d));
            let eig = lhs.symmetric_eigen();
            let max = eig.eigenvalues.amax();
            let part = step.rows(d * k, k);
            for (i, &ev) in eig.eigenvalues.iter().enumerate() {
                if ev <= 1e-10 * max {
                    let along = eig.eigenvectors.column(i).dot(&part);
                    prop_assert!(along.abs() <= 1e-6 * scale(&case),
                        "block {d}: step has {along:e} along a null direction of sum_j G_j (eigenvalue {ev:e} of {max:e}); step {part}");
                }
            }
        }
        let best = lower_bound(&case, &next, WeightForm::Full);
        for dir in &deltas {
            let delta = DVector::from_fn(next.len(), |i, _| dir[i % dir.len()] * 0.1 * scale(&case));
            for sign in [1.0, -1.0] {
                let moved = lower_bound(&case, &(&next + &delta * sign), WeightForm::Full);
                prop_assert!(moved <= best + 1e-11 * best.abs(), "L(theta' + delta) = {moved} > {best}");
            }
        }
    }
}

/// (3) and (5) on the benchmark's own basis (201 samples, 10 normalized Gaussian
/// kernels of the Ijspeert primitive), with exploration from beta R^-1.
#[test]
fn closed_form_and_lower_bound_on_the_benchmark_basis() {
    let policy = ijspeert(1, 10);
    let k = 10;
    let explorer = EigenLambdaConfig {
        beta_0: 2000.0,
        clamp: [0.1, 300.0],
        noise: Default::default(),
        step_size: None,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();
    let cov = explorer.covariance().clone();
    let psi = cov.psi(0).unwrap().clone();
    let sigma = Sigma {
        psi: Some(vec![psi]),
        lambda: cov.lambda().clone(),
    };
    let theta = DVector::from_fn(k, |i, _| 30.0 * (i as f64).sin());
    let runs = (0..10)
        .map(|j| {
            let mut eps = DVector::zeros(k);
            cov.sample(&mut psearch_core::rollout_rng(7, j), &mut eps);
            let rewards = (0..201)
                .map(|t| (-((t as f64 / 23.0).sin() - 0.01 * eps[j % k]).powi(2)).exp() / 201.0)
                .collect();
            Run {
                theta: &theta + eps,
                rewards,
                sigma: sigma.clone(),
            }
        })
        .collect();
    let case = Case {
        dims: 1,
        k,
        steps: 201,
        basis: policy.basis().clone(),
        theta,
        runs,
    };
    for form in [WeightForm::Full, WeightForm::Diagonal] {
        let next = power_update(&case, form);
        let want = expected(&case, form);
        assert!(
            max_diff(&next, &want) <= 1e-8 * scale(&case),
            "{form:?}: {next} vs {want}"
        );
        let best = lower_bound(&case, &next, form);
        for i in 0..k {
            for h in [1e-3, 1.0] {
                let mut moved = next.clone();
                moved[i] += h;
                assert!(lower_bound(&case, &moved, form) <= best + 1e-11 * best.abs());
                moved[i] -= 2.0 * h;
                assert!(lower_bound(&case, &moved, form) <= best + 1e-11 * best.abs());
            }
        }
    }
}

/// The shrunk case that found the null-space bug: 2 kernels, 1 sample with
/// phi = (1/2, 1/2), so G = w phi phi^T has rank 1. The rollouts inform
/// only theta_1 + theta_2; the step must be the projection of eps onto
/// (1, 1) / sqrt 2, not eps itself (nor anything along (1, -1)).
#[test]
fn rank_one_gram_moves_along_phi_only() {
    let eps = DVector::from_vec(vec![0.0, -1.9284313150326076]);
    let case = Case {
        dims: 1,
        k: 2,
        steps: 1,
        basis: DMatrix::from_row_slice(1, 2, &[0.5, 0.5]),
        theta: DVector::zeros(2),
        runs: vec![Run {
            theta: eps.clone(),
            rewards: vec![0.01],
            sigma: Sigma {
                psi: None,
                lambda: DVector::from_vec(vec![0.1, 4.37369240096614]),
            },
        }],
    };
    let next = power_update(&case, WeightForm::Full);
    let half = 0.5 * (eps[0] + eps[1]);
    let want = DVector::from_vec(vec![half, half]);
    assert!(
        max_diff(&next, &want) <= 1e-12,
        "{next} vs the projection {want}"
    );
    // The same through the solver directly: an exactly singular system.
    let a = DMatrix::from_row_slice(2, 2, &[0.005, 0.005, 0.005, 0.005]);
    let x = psearch_core::linalg::solve_psd(&a, &(&a * &eps), "a").unwrap();
    assert!(
        max_diff(&x, &want) <= 1e-12,
        "solve_psd: {x} vs the minimum-norm {want}"
    );
}
