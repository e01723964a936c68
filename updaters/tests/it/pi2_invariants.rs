//! Property tests and hand-computed examples of the PI-squared and PI-BB
//! updaters (the pi-bb-covariance explorer's are in psearch-explorers).
//!
//! Every expectation is computed here from the equations, by explicit loops
//! over rollouts k and steps t with dense matrices, never from the
//! library's intermediate results:
//!
//!   Q_t,k   = sum_{s >= t} r_s,k,
//!   S_t,k   = -ln Q_t,k (+inf at Q = 0)  or  -Q_t,k,
//!   P_t,k   = exp(-h (S_t,k - min) / (max - min)) / sum   (finite costs; +inf -> 0; all equal -> 1/K),
//!   M_t,d   = Sigma_d phi_t phi_t^T / (phi_t^T Sigma_d phi_t),
//!   delta_t = sum_k P_t,k M_t,d eps_k,d     (or sum_k P_t,k eps_k,d without projection),
//!   delta_j = sum_t (T - t) phi_t,j delta_t,j / sum_t (T - t) phi_t,j,
//!   PI-BB:    theta' = sum_k P_k theta_k with P_k from S_0,k.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use psearch_core::{Covariance, Outcome, Rewards, Rollout, UpdateContext, Updater};
use psearch_test_support::{
    basis, cost_mapping as mapping, cost_of, expected_probabilities, orthonormal, proptest_config,
    q_values,
};
use psearch_updaters::{CostMapping, Pi2, PiBb, Projection, probabilities};

// ---------------------------------------------------------------------------
// Random problems
// ---------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Case {
    dims: usize,
    k: usize,
    steps: usize,
    basis: DMatrix<f64>,
    theta: DVector<f64>,
    /// theta_k of each reused rollout and its linear rewards.
    runs: Vec<(DVector<f64>, Vec<f64>)>,
    /// The explorer's current Sigma: Psi per dimension (None = I) and lambda.
    psi: Option<Vec<DMatrix<f64>>>,
    lambda: DVector<f64>,
}

impl Case {
    fn sigma_block(&self, d: usize) -> DMatrix<f64> {
        let lam = DMatrix::from_diagonal(&self.lambda.rows(d * self.k, self.k).into_owned());
        match &self.psi {
            None => lam,
            Some(p) => &p[d] * lam * p[d].transpose(),
        }
    }

    fn covariance(&self) -> Covariance {
        match &self.psi {
            None => Covariance::diagonal(self.dims, self.k, self.lambda.clone()),
            Some(p) => {
                Covariance::eigen(self.dims, self.k, Arc::new(p.clone()), self.lambda.clone())
            }
        }
        .unwrap()
    }
}

/// A reward: often exactly 0 (so Q_t = 0 happens at the end of rollouts,
/// and -ln Q_t = +inf), otherwise in [0.01, 1].
fn reward() -> impl Strategy<Value = f64> {
    prop_oneof![1 => Just(0.0), 3 => 0.01..1.0f64]
}

fn case() -> impl Strategy<Value = Case> {
    (
        1..=2usize,
        1..=5usize,
        1..=6usize,
        1..=12usize,
        any::<bool>(),
    )
        .prop_flat_map(|(dims, k, j, steps, corr)| {
            let n = dims * k;
            let run = (
                prop::collection::vec(-5.0..5.0f64, n),
                prop::collection::vec(reward(), steps),
            );
            let psi = if corr {
                prop::collection::vec(orthonormal(k), dims)
                    .prop_map(Some)
                    .boxed()
            } else {
                Just(None).boxed()
            };
            (
                basis(steps, k),
                prop::collection::vec(-10.0..10.0f64, n),
                prop::collection::vec(run, j),
                psi,
                prop::collection::vec(0.1..10.0f64, n),
            )
                .prop_map(move |(basis, theta, runs, psi, lambda)| {
                    let theta = DVector::from_vec(theta);
                    let runs = runs
                        .into_iter()
                        .map(|(eps, r)| (&theta + DVector::from_vec(eps), r))
                        .collect();
                    Case {
                        dims,
                        k,
                        steps,
                        basis,
                        theta,
                        runs,
                        psi,
                        lambda: DVector::from_vec(lambda),
                    }
                })
        })
}

fn projection() -> impl Strategy<Value = Projection> {
    prop_oneof![Just(Projection::Current), Just(Projection::None)]
}

// ---------------------------------------------------------------------------
// Driving the library
// ---------------------------------------------------------------------------

/// Rollouts as the loop makes them: `Rollout::new`, then `prepare`.
fn rollouts(
    case: &Case,
    updater: &mut dyn Updater,
    rewards: impl Fn(&[f64]) -> Rewards,
) -> Vec<Rollout> {
    case.runs
        .iter()
        .enumerate()
        .map(|(i, (theta, r))| {
            // The sampling Sigma is irrelevant to PI-squared (M_t uses the current one).
            let sampled = Covariance::diagonal(
                case.dims,
                case.k,
                DVector::from_element(case.dims * case.k, 1.0),
            )
            .unwrap();
            let mut ro = Rollout::new(
                i,
                theta.clone(),
                true,
                Outcome::new(rewards(r)),
                case.steps,
                sampled,
            )
            .unwrap();
            ro.stats = updater.prepare(&ro, &case.basis).unwrap();
            ro
        })
        .collect()
}

fn update_with(
    case: &Case,
    updater: &mut dyn Updater,
    rewards: impl Fn(&[f64]) -> Rewards,
) -> DVector<f64> {
    let rs = rollouts(case, updater, rewards);
    let refs: Vec<&Rollout> = rs.iter().collect();
    updater
        .update(&UpdateContext {
            theta: &case.theta,
            reused: &refs,
            covariance: &case.covariance(),
            basis: &case.basis,
            generation: &[],
        })
        .unwrap()
}

fn linear(r: &[f64]) -> Rewards {
    Rewards::Linear(r.to_vec())
}

fn pi2_update(case: &Case, h: f64, cost: CostMapping, proj: Projection) -> DVector<f64> {
    update_with(case, &mut Pi2::new(h, cost, proj).unwrap(), linear)
}

fn pi_bb_update(case: &Case, h: f64, cost: CostMapping) -> DVector<f64> {
    update_with(case, &mut PiBb::new(h, cost).unwrap(), linear)
}

// ---------------------------------------------------------------------------
// Independent expectations
// ---------------------------------------------------------------------------

/// P_t,k for every step (rows) and rollout (columns).
fn expected_step_probabilities(case: &Case, h: f64, cost: CostMapping) -> DMatrix<f64> {
    let q: Vec<Vec<f64>> = case.runs.iter().map(|(_, r)| q_values(r)).collect();
    let mut p = DMatrix::zeros(case.steps, case.runs.len());
    for t in 0..case.steps {
        let s: Vec<f64> = q.iter().map(|qk| cost_of(qk[t], cost)).collect();
        for (k, w) in expected_probabilities(&s, h).into_iter().enumerate() {
            p[(t, k)] = w;
        }
    }
    p
}

/// M_t,d as a dense k x k matrix.
fn projection_matrix(case: &Case, d: usize, t: usize) -> DMatrix<f64> {
    let phi = case.basis.row(t).transpose();
    let sigma = case.sigma_block(d);
    let num = &sigma * &phi * phi.transpose();
    let den = (phi.transpose() * &sigma * &phi)[(0, 0)];
    num / den
}

/// The per-step updates delta_t (one column per step) of PI-squared.
fn expected_step_updates(case: &Case, h: f64, cost: CostMapping, proj: Projection) -> DMatrix<f64> {
    let p = expected_step_probabilities(case, h, cost);
    let (k, n) = (case.k, case.dims * case.k);
    let mut delta = DMatrix::zeros(n, case.steps);
    for t in 0..case.steps {
        for d in 0..case.dims {
            let m = projection_matrix(case, d, t);
            for (j, (theta_j, _)) in case.runs.iter().enumerate() {
                let eps = theta_j.rows(d * k, k) - case.theta.rows(d * k, k);
                let step = match proj {
                    Projection::Current => &m * eps,
                    Projection::None => eps,
                };
                for i in 0..k {
                    delta[(d * k + i, t)] += p[(t, j)] * step[i];
                }
            }
        }
    }
    delta
}

/// theta + the time-averaged delta, by the formula.
fn expected_pi2(case: &Case, h: f64, cost: CostMapping, proj: Projection) -> DVector<f64> {
    let delta = expected_step_updates(case, h, cost, proj);
    let (k, big_t) = (case.k, case.steps);
    let mut out = case.theta.clone();
    for d in 0..case.dims {
        for j in 0..k {
            let (mut num, mut den) = (0.0, 0.0);
            for t in 0..big_t {
                let w = (big_t - t) as f64 * case.basis[(t, j)];
                num += w * delta[(d * k + j, t)];
                den += w;
            }
            out[d * k + j] += num / den;
        }
    }
    out
}

fn expected_pi_bb_weights(case: &Case, h: f64, cost: CostMapping) -> Vec<f64> {
    let s: Vec<f64> = case
        .runs
        .iter()
        .map(|(_, r)| cost_of(r.iter().sum(), cost))
        .collect();
    expected_probabilities(&s, h)
}

fn close(a: &DVector<f64>, b: &DVector<f64>, tol: f64) -> bool {
    (a - b).norm() <= tol * (1.0 + a.norm().max(b.norm()))
}

// ---------------------------------------------------------------------------
// Properties
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(proptest_config(256))]

    /// P >= 0, sum 1, unchanged by S -> S + b and S -> c S (c > 0), and a
    /// lower cost never gets a smaller probability.
    #[test]
    fn weights_are_a_distribution_unchanged_by_shift_and_scale(
        costs in prop::collection::vec(prop_oneof![1 => Just(f64::INFINITY), 4 => -50.0..50.0f64], 1..10),
        h in 0.1..50.0f64,
        shift in -1e3..1e3f64,
        scale in 1e-3..1e3f64,
    ) {
        let n = costs.len();
        let mut p = vec![0.0; n];
        probabilities(&costs, h, &mut p);
        prop_assert!(p.iter().all(|&w| w >= 0.0));
        prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let expect = expected_probabilities(&costs, h);
        for (a, b) in p.iter().zip(&expect) {
            prop_assert!((a - b).abs() < 1e-12, "{p:?} vs {expect:?}");
        }
        let moved: Vec<f64> = costs.iter().map(|c| scale * c + shift).collect();
        let mut q = vec![0.0; n];
        probabilities(&moved, h, &mut q);
        for (a, b) in p.iter().zip(&q) {
            prop_assert!((a - b).abs() < 1e-9, "{p:?} vs {q:?}");
        }
        for i in 0..n {
            for j in 0..n {
                if costs[i] < costs[j] {
                    prop_assert!(p[i] >= p[j]);
                }
            }
        }
    }

    /// Equal costs at a step: equal probabilities.
    #[test]
    fn equal_costs_give_equal_probabilities(c in prop_oneof![Just(f64::INFINITY), -1e6..1e6f64], n in 1..12usize, h in 0.1..50.0f64) {
        let mut p = vec![0.0; n];
        probabilities(&vec![c; n], h, &mut p);
        for w in &p {
            prop_assert!((w - 1.0 / n as f64).abs() < 1e-15);
        }
    }

    /// The library's PI-squared is the equations' (both cost mappings, both
    /// projections, diagonal and correlated Sigma, Q_t = 0 included).
    #[test]
    fn pi2_matches_the_equations(case in case(), cost in mapping(), proj in projection(), h in 0.5..30.0f64) {
        let got = pi2_update(&case, h, cost, proj);
        let expect = expected_pi2(&case, h, cost, proj);
        prop_assert!(got.iter().all(|v| v.is_finite()));
        prop_assert!(close(&got, &expect, 1e-9), "got {got}, expected {expect}");
    }

    /// PI-BB: theta' = sum_k P_k theta_k with P_k from the total costs.
    #[test]
    fn pi_bb_matches_the_equations(case in case(), cost in mapping(), h in 0.5..30.0f64) {
        let got = pi_bb_update(&case, h, cost);
        let w = expected_pi_bb_weights(&case, h, cost);
        prop_assert!(w.iter().all(|&x| x >= 0.0) && (w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let mut expect = DVector::zeros(case.theta.len());
        for ((theta, _), wk) in case.runs.iter().zip(&w) {
            expect += theta * *wk;
        }
        prop_assert!(close(&got, &expect, 1e-12), "got {got}, expected {expect}");
    }

    /// Multiplying every reward by c > 0 scales "negated" costs by c and
    /// shifts "neg-log" costs by -ln c; adding b to every log-reward
    /// shifts / scales them likewise. Neither changes either update, even
    /// where the rewards leave double range (log-rewards near -5000).
    #[test]
    fn updates_are_unchanged_by_reward_scale(
        case in case(), cost in mapping(), proj in projection(),
        e in -100.0..100.0f64, b in -5000.0..5000.0f64,
    ) {
        let c = 10f64.powf(e);
        let scaled = |r: &[f64]| Rewards::Linear(r.iter().map(|x| x * c).collect());
        let logs = |r: &[f64]| Rewards::Log(r.iter().map(|x| if *x == 0.0 { f64::NEG_INFINITY } else { x.ln() + b }).collect());
        let base = pi2_update(&case, 10.0, cost, proj);
        for rewards in [&scaled as &dyn Fn(&[f64]) -> Rewards, &logs] {
            let got = update_with(&case, &mut Pi2::new(10.0, cost, proj).unwrap(), rewards);
            prop_assert!(close(&got, &base, 1e-7), "PI2 {got} vs {base}");
            let bb = update_with(&case, &mut PiBb::new(10.0, cost).unwrap(), rewards);
            let bb0 = pi_bb_update(&case, 10.0, cost);
            prop_assert!(close(&bb, &bb0, 1e-7), "PI-BB {bb} vs {bb0}");
        }
    }

    /// Equal costs (every rollout has the same rewards): each update is the
    /// update of the mean exploration, i.e. of one rollout at the mean of
    /// the theta_k; PI-BB and unprojected PI-squared land on that mean.
    #[test]
    fn equal_costs_give_the_mean_exploration(case in case(), cost in mapping(), proj in projection()) {
        let mut same = case.clone();
        let r = case.runs[0].1.clone();
        for run in &mut same.runs {
            run.1 = r.clone();
        }
        let mean = same.runs.iter().fold(DVector::zeros(case.theta.len()), |a, (t, _)| a + t)
            / same.runs.len() as f64;
        let mut single = same.clone();
        single.runs = vec![(mean.clone(), r)];
        let got = pi2_update(&same, 10.0, cost, proj);
        prop_assert!(close(&got, &pi2_update(&single, 10.0, cost, proj), 1e-9));
        if proj == Projection::None {
            prop_assert!(close(&got, &mean, 1e-9), "{got} vs mean {mean}");
        }
        prop_assert!(close(&pi_bb_update(&same, 10.0, cost), &mean, 1e-12));
    }

    /// Where the span property holds, it holds exactly:
    /// - PI-BB: theta' - theta = sum_k P_k eps_k, a convex combination;
    /// - PI-squared without projection, costs that rank the same at every
    ///   step (only the last step rewarded): the same convex combination,
    ///   equal to PI-BB's update.
    /// In general PI-squared's update is not in the span of the eps_k (M_t
    /// maps eps_k onto Sigma phi_t, and the time average weighs each
    /// parameter differently); what holds for every parameter j is that
    /// delta_j lies between the smallest and largest (M_t eps_k)_j (or
    /// eps_k,j without projection) over steps and rollouts.
    #[test]
    fn the_update_lies_in_the_span_of_the_reused_eps_where_it_can(case in case(), cost in mapping(), proj in projection()) {
        let k = case.k;
        // Convex hull per parameter, for the general case.
        let got = pi2_update(&case, 10.0, cost, proj);
        let delta = &got - &case.theta;
        for d in 0..case.dims {
            for i in 0..k {
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for t in 0..case.steps {
                    let m = projection_matrix(&case, d, t);
                    for (theta_j, _) in &case.runs {
                        let eps = theta_j.rows(d * k, k) - case.theta.rows(d * k, k);
                        let v = match proj {
                            Projection::Current => (&m * eps)[i],
                            Projection::None => eps[i],
                        };
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
                let x = delta[d * k + i];
                let slack = 1e-9 * (1.0 + lo.abs().max(hi.abs()));
                prop_assert!(x >= lo - slack && x <= hi + slack, "delta[{}] = {x} outside [{lo}, {hi}]", d * k + i);
            }
        }
        // PI-BB, and terminal-only costs without projection: in the span, with convex weights.
        let mut terminal = case.clone();
        for run in &mut terminal.runs {
            let last = *run.1.last().unwrap();
            run.1.iter_mut().for_each(|x| *x = 0.0);
            *run.1.last_mut().unwrap() = last;
        }
        let eps = DMatrix::from_columns(&terminal.runs.iter().map(|(t, _)| t - &case.theta).collect::<Vec<_>>());
        let w = DVector::from_vec(expected_pi_bb_weights(&terminal, 10.0, cost));
        let in_span = &eps * &w;
        let bb = pi_bb_update(&terminal, 10.0, cost) - &case.theta;
        prop_assert!(close(&bb, &in_span, 1e-12), "{bb} vs {in_span}");
        let unprojected = pi2_update(&terminal, 10.0, cost, Projection::None) - &case.theta;
        prop_assert!(close(&unprojected, &in_span, 1e-9), "{unprojected} vs {in_span}");
    }
}

// ---------------------------------------------------------------------------
// Hand-computed examples
// ---------------------------------------------------------------------------

/// PI-BB by hand. Three rollouts of one step in one dimension with two
/// kernels, current mean theta = (0, 0):
///
///   theta_1 = (1, 0), theta_2 = (0, 2), theta_3 = (-1, -1),
///   log-rewards -1, -2, -3, so with "neg-log" S = 1, 2, 3 (normalized 0, 1/2, 1).
///
/// With h = 2 ln 2: exp(-h x) = 2^(-2x) = 1, 1/2, 1/4, normalized 4/7, 2/7, 1/7.
///
///   theta' = (4 (1, 0) + 2 (0, 2) + (-1, -1)) / 7 = (3/7, 3/7) = (0.42857142857142855, ...).
///
/// (The covariance these rollouts give the `pi-bb-covariance` explorer is
/// worked out by hand in psearch-explorers' tests/pi_bb_covariance.rs.)
#[test]
fn pi_bb_by_hand() {
    let h = 2.0 * std::f64::consts::LN_2;
    let thetas = [[1.0, 0.0], [0.0, 2.0], [-1.0, -1.0]];
    let eye = Covariance::diagonal(1, 2, DVector::from_vec(vec![1.0, 1.0])).unwrap();
    let basis = DMatrix::from_row_slice(1, 2, &[0.5, 0.5]);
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
        let next = PiBb::new(h, cost)
            .unwrap()
            .update(&UpdateContext {
                theta: &theta,
                reused: &refs,
                covariance: &eye,
                basis: &basis,
                generation: &[],
            })
            .unwrap();
        for v in next.iter() {
            assert!((v - 0.42857142857142855).abs() < 1e-15, "{next}");
        }
    }
}

/// PI-squared by hand: one dimension, two kernels, two steps, Sigma = I,
/// theta = (0, 0), phi_0 = (1, 0), phi_1 = (1/2, 1/2), h = ln 3 (two
/// rollouts: normalized costs 0 and 1 give weights 3/4 and 1/4).
///
///   theta_1 = (1, 0), rewards (1, 1)   -> Q = (2, 1);
///   theta_2 = (0, 2), rewards (3, 1/2) -> Q = (7/2, 1/2).
///   t = 0: rollout 2 is cheaper -> P_0 = (1/4, 3/4); t = 1: rollout 1 -> P_1 = (3/4, 1/4)
///   (for "neg-log" and "negated" alike).
///   M_0 = [[1, 0], [0, 0]], M_1 = phi phi^T / phi^T phi = [[1/2, 1/2], [1/2, 1/2]].
///   delta_0 = 1/4 M_0 (1, 0) + 3/4 M_0 (0, 2) = (1/4, 0),
///   delta_1 = 3/4 M_1 (1, 0) + 1/4 M_1 (0, 2) = 3/4 (1/2, 1/2) + 1/4 (1, 1) = (5/8, 5/8).
///   Time weights (T - t) phi_t,j, T = 2: kernel 0: 2 * 1, 1 * 1/2 -> (4/5, 1/5);
///   kernel 1: 2 * 0, 1 * 1/2 -> (0, 1).
///   theta' = (4/5 * 1/4 + 1/5 * 5/8, 5/8) = (13/40, 5/8) = (0.325, 0.625).
///   Without projection: delta_0 = 1/4 (1, 0) + 3/4 (0, 2) = (1/4, 3/2),
///   delta_1 = 3/4 (1, 0) + 1/4 (0, 2) = (3/4, 1/2),
///   theta' = (4/5 * 1/4 + 1/5 * 3/4, 1/2) = (7/20, 1/2) = (0.35, 0.5).
#[test]
fn pi2_by_hand() {
    let basis = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.5, 0.5]);
    let eye = Covariance::diagonal(1, 2, DVector::from_vec(vec![1.0, 1.0])).unwrap();
    let theta = DVector::zeros(2);
    let runs = [([1.0, 0.0], vec![1.0, 1.0]), ([0.0, 2.0], vec![3.0, 0.5])];
    for cost in [CostMapping::NegLog, CostMapping::Negated] {
        for (proj, expect) in [
            (Projection::Current, [0.325, 0.625]),
            (Projection::None, [0.35, 0.5]),
        ] {
            let mut pi2 = Pi2::new(3f64.ln(), cost, proj).unwrap();
            let rs: Vec<Rollout> = runs
                .iter()
                .enumerate()
                .map(|(i, (t, r))| {
                    let mut ro = Rollout::new(
                        i,
                        DVector::from_row_slice(t),
                        true,
                        Outcome::new(Rewards::Linear(r.clone())),
                        2,
                        eye.clone(),
                    )
                    .unwrap();
                    ro.stats = pi2.prepare(&ro, &basis).unwrap();
                    ro
                })
                .collect();
            let refs: Vec<&Rollout> = rs.iter().collect();
            let next = pi2
                .update(&UpdateContext {
                    theta: &theta,
                    reused: &refs,
                    covariance: &eye,
                    basis: &basis,
                    generation: &[],
                })
                .unwrap();
            assert!(
                (next[0] - expect[0]).abs() < 1e-14 && (next[1] - expect[1]).abs() < 1e-14,
                "{cost:?} {proj:?}: {next}"
            );
        }
    }
}

/// A rollout that gets no reward at all (Q_t = 0 everywhere, -ln Q = +inf)
/// next to rewarded ones: no NaN, and it has no say.
#[test]
fn zero_reward_rollouts_have_no_say_and_make_no_nan() {
    let basis = DMatrix::from_row_slice(3, 1, &[1.0, 1.0, 1.0]);
    let cov = Covariance::diagonal(1, 1, DVector::from_vec(vec![1.0])).unwrap();
    let theta = DVector::from_vec(vec![0.0]);
    let runs = [
        (5.0, vec![0.0, 0.0, 0.0]),
        (1.0, vec![0.2, 0.1, 0.0]),
        (1.0, vec![0.0, 0.0, 0.0]),
    ];
    let mut pi2 = Pi2::new(10.0, CostMapping::NegLog, Projection::Current).unwrap();
    let rs: Vec<Rollout> = runs
        .iter()
        .enumerate()
        .map(|(i, (t, r))| {
            let mut ro = Rollout::new(
                i,
                DVector::from_vec(vec![*t]),
                true,
                Outcome::new(Rewards::Linear(r.clone())),
                3,
                cov.clone(),
            )
            .unwrap();
            ro.stats = pi2.prepare(&ro, &basis).unwrap();
            ro
        })
        .collect();
    let refs: Vec<&Rollout> = rs.iter().collect();
    let ctx = UpdateContext {
        theta: &theta,
        reused: &refs,
        covariance: &cov,
        basis: &basis,
        generation: &[],
    };
    // Steps 0, 1: only rollout 1 has Q > 0 -> delta = 1. Step 2: every Q is 0,
    // all equal -> delta = mean eps = 7/3. Weights (T - t) = 3, 2, 1:
    // (3 + 2 + 7/3) / 6 = 22/18 = 1.2222222222222223.
    let next = pi2.update(&ctx).unwrap();
    assert!((next[0] - 22.0 / 18.0).abs() < 1e-14, "{next}");
    let bb = PiBb::new(10.0, CostMapping::NegLog)
        .unwrap()
        .update(&ctx)
        .unwrap();
    assert_eq!(bb[0], 1.0);
}
