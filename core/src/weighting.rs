//! Reward-weighted averaging shared by updaters and explorers: rewards
//! become costs ([`CostMapping`]), costs become probabilities
//! ([`probabilities`]),
//!
//!   P_k = exp(-h (S_k - min_k S) / (max_k S - min_k S)), normalized over k,
//!
//! and PI-BB's per-rollout weights come from the total costs
//! ([`pi_bb_weights`]). The `pi2` and `pi-bb` updaters (psearch-updaters)
//! and the `pi-bb-covariance` explorer (psearch-explorers) all use these, so
//! they live here rather than in either crate: an explorer never depends on
//! an updater.

use serde::{Deserialize, Serialize};

use crate::Rollout;

/// How rewards become costs. Both are documented per time step t from
/// Q_t = sum of rewards from t; the probabilities only see costs up to a
/// common shift and positive scale, so either mapping makes the update
/// unchanged when all rewards are multiplied by c > 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CostMapping {
    /// S_t = -log Q_t (+inf where Q_t = 0). Rewards far below double
    /// precision (ball-in-cup's exp(-0.01 d^2)) keep their order and their
    /// spacing; a rollout with Q_t = 0 gets probability 0 at step t unless
    /// every rollout has Q_t = 0 (then all are equal).
    #[default]
    NegLog,
    /// S_t = -Q_t (the plain negated reward-to-go). Q_t = 0 is cost 0.
    Negated,
}

impl CostMapping {
    /// The costs S_k at one step from log Q_k of each rollout, into `out`,
    /// up to a common positive scale (which the probabilities ignore):
    /// "neg-log" gives -log Q_k, "negated" gives -Q_k / max_j Q_j, computed
    /// in log space so it survives rewards that underflow.
    pub fn costs(self, log_q: &[f64], out: &mut [f64]) {
        match self {
            CostMapping::NegLog => {
                for (o, &l) in out.iter_mut().zip(log_q) {
                    *o = -l;
                }
            }
            CostMapping::Negated => {
                let max = log_q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                for (o, &l) in out.iter_mut().zip(log_q) {
                    *o = if max == f64::NEG_INFINITY {
                        0.0
                    } else {
                        -(l - max).exp()
                    };
                }
            }
        }
    }
}

/// P_k = exp(-h (S_k - min S) / (max S - min S)) / sum, into `out` (of
/// the same length as `costs`; extra entries are left alone).
///
/// Every P_k >= 0 and they sum to 1. Equal costs give 1/K each. A cost of
/// +inf (or NaN) gets 0 while any cost is finite, and the others are
/// normalized over the finite range; if every cost is +inf they are equal.
/// A cost of -inf takes all the weight (shared among the -inf costs).
pub fn probabilities(costs: &[f64], h: f64, out: &mut [f64]) {
    let n = costs.len();
    if n == 0 {
        return;
    }
    if costs.contains(&f64::NEG_INFINITY) {
        let m = costs.iter().filter(|&&c| c == f64::NEG_INFINITY).count() as f64;
        for (o, &c) in out.iter_mut().zip(costs) {
            *o = if c == f64::NEG_INFINITY { 1.0 / m } else { 0.0 };
        }
        return;
    }
    let (mut lo, mut hi, mut finite) = (f64::INFINITY, f64::NEG_INFINITY, 0usize);
    for &c in costs {
        if c.is_finite() {
            lo = lo.min(c);
            hi = hi.max(c);
            finite += 1;
        }
    }
    if finite == 0 {
        out.iter_mut().take(n).for_each(|o| *o = 1.0 / n as f64);
        return;
    }
    let range = hi - lo;
    let mut sum = 0.0;
    for (o, &c) in out.iter_mut().zip(costs) {
        *o = if !c.is_finite() {
            0.0
        } else if range > 0.0 {
            (-h * (c - lo) / range).exp()
        } else {
            1.0
        };
        sum += *o;
    }
    // sum >= 1 (the cheapest rollout has exp(0)) unless `out` is short.
    if sum > 0.0 {
        out.iter_mut().take(n).for_each(|o| *o /= sum);
    }
}

/// PI-BB's weights: P_k from the total cost S_0,k of each rollout (its
/// return through `cost`), in the order given. The `pi-bb` updater averages
/// theta_k with them; the `pi-bb-covariance` explorer averages
/// eps_k eps_k^T with them.
pub fn pi_bb_weights(reused: &[&Rollout], h: f64, cost: CostMapping) -> Vec<f64> {
    let logs: Vec<f64> = reused.iter().map(|r| r.log_return()).collect();
    let mut costs = vec![0.0; logs.len()];
    cost.costs(&logs, &mut costs);
    let mut p = vec![0.0; logs.len()];
    probabilities(&costs, h, &mut p);
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probabilities_follow_the_formula() {
        // Costs 1, 2, 3 normalize to 0, 1/2, 1: weights 1, e^-5, e^-10 for h = 10.
        let mut p = [0.0; 3];
        probabilities(&[1.0, 2.0, 3.0], 10.0, &mut p);
        let z = 1.0 + (-5.0f64).exp() + (-10.0f64).exp();
        assert!((p[0] - 1.0 / z).abs() < 1e-15);
        assert!((p[1] - (-5.0f64).exp() / z).abs() < 1e-15);
        assert!((p[2] - (-10.0f64).exp() / z).abs() < 1e-15);
    }

    #[test]
    fn infinite_costs_get_nothing_and_all_infinite_are_equal() {
        let mut p = [0.0; 3];
        probabilities(&[f64::INFINITY, 4.0, 4.0], 10.0, &mut p);
        assert_eq!(p, [0.0, 0.5, 0.5]);
        probabilities(&[f64::INFINITY; 3], 10.0, &mut p);
        assert_eq!(p, [1.0 / 3.0; 3]);
        probabilities(&[f64::NEG_INFINITY, 1.0, f64::INFINITY], 10.0, &mut p);
        assert_eq!(p, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn negated_costs_survive_underflowing_rewards() {
        let mut s = [0.0; 2];
        CostMapping::Negated.costs(&[-900.0, -900.0 + 2f64.ln()], &mut s);
        // Q = (x, 2x) with x = e^-900 = 0 in doubles: costs -1/2, -1.
        assert!((s[0] + 0.5).abs() < 1e-12 && (s[1] + 1.0).abs() < 1e-12);
        CostMapping::Negated.costs(&[f64::NEG_INFINITY; 2], &mut s);
        assert_eq!(s, [0.0, 0.0]);
    }
}
