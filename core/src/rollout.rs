//! What one rollout leaves behind, and the reward bookkeeping in log space.
//!
//! Rewards can be astronomically small (ball-in-cup: exp(-64) at d = 80 mm,
//! exact 0 in double precision beyond ~270 mm). Every rollout therefore keeps
//! log Q_t, and updaters weight rollouts by exp(log Q - max log Q), which is
//! also what makes every update invariant to scaling all rewards by c > 0.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{Covariance, Error, Result};

/// Per-step rewards as a task reports them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Rewards {
    /// r_t >= 0.
    Linear(Vec<f64>),
    /// log r_t; `-inf` is a zero reward. Use this when rewards may underflow.
    Log(Vec<f64>),
}

impl Rewards {
    /// Number of steps.
    pub fn len(&self) -> usize {
        match self {
            Rewards::Linear(v) | Rewards::Log(v) => v.len(),
        }
    }

    /// No steps.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// log Q_t = log sum_{s >= t} r_s for every step, after checking that
    /// every reward is usable (non-negative, not NaN). `rollout` names the
    /// rollout in errors.
    pub fn log_q(&self, rollout: usize) -> Result<Vec<f64>> {
        let bad = |t: usize, v: f64, why: &str| Error::Reward {
            rollout,
            reason: format!("reward at step {t} is {v}: {why}"),
        };
        match self {
            Rewards::Linear(r) => {
                for (t, &v) in r.iter().enumerate() {
                    if v.is_nan() || v < 0.0 || v.is_infinite() {
                        return Err(bad(t, v, "rewards must be finite and non-negative"));
                    }
                }
                // Sum in linear space (exact for ordinary rewards), then log.
                let mut q = vec![0.0; r.len()];
                let mut acc = 0.0;
                for t in (0..r.len()).rev() {
                    acc += r[t];
                    q[t] = acc.ln();
                }
                if acc.is_infinite() {
                    // Finite rewards whose sum overflows: sum them relative
                    // to the largest, so Q_t stays finite in log space.
                    let max = r.iter().copied().fold(0.0, f64::max);
                    let mut acc = 0.0;
                    for t in (0..r.len()).rev() {
                        acc += r[t] / max;
                        q[t] = acc.ln() + max.ln();
                    }
                }
                Ok(q)
            }
            Rewards::Log(lr) => {
                for (t, &v) in lr.iter().enumerate() {
                    if v.is_nan() || v == f64::INFINITY {
                        return Err(bad(t, v, "log-rewards must be finite or -inf"));
                    }
                }
                let mut q = vec![f64::NEG_INFINITY; lr.len()];
                let mut acc = f64::NEG_INFINITY;
                for t in (0..lr.len()).rev() {
                    acc = log_add_exp(acc, lr[t]);
                    q[t] = acc;
                }
                Ok(q)
            }
        }
    }
}

/// log(exp(a) + exp(b)) without overflow or underflow.
pub fn log_add_exp(a: f64, b: f64) -> f64 {
    let (hi, lo) = if a > b { (a, b) } else { (b, a) };
    if hi == f64::NEG_INFINITY {
        return hi;
    }
    hi + (lo - hi).exp().ln_1p()
}

/// log sum_i exp(v_i), shifted by the maximum so nothing under- or overflows.
pub fn log_sum_exp(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + values.iter().map(|v| (v - max).exp()).sum::<f64>().ln()
}

/// exp(v_i - max v): weights proportional to exp(v_i), largest 1. All zero
/// when every value is -inf (no rollout carries any reward).
pub fn relative_weights(log_values: &[f64]) -> Vec<f64> {
    let max = log_values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return vec![0.0; log_values.len()];
    }
    log_values.iter().map(|v| (v - max).exp()).collect()
}

/// What a task returns for one executed trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// One reward per trajectory sample.
    pub rewards: Rewards,
    /// Whether the rollout achieved the task, where the task has a notion of it.
    pub success: Option<bool>,
    /// The raw measurement the rewards came from (kept so rewards can be
    /// recomputed later).
    pub measurement: serde_json::Value,
}

impl Outcome {
    /// An outcome with these rewards, no success flag and no measurement.
    pub fn new(rewards: Rewards) -> Self {
        Outcome {
            rewards,
            success: None,
            measurement: serde_json::Value::Null,
        }
    }
}

/// Numbers an updater precomputes from a rollout once, when it is made
/// (for PoWER: the Q-weighted Gram matrices of its basis), so that reusing
/// the rollout later costs no pass over its time steps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RolloutStats {
    /// Matrices, in the updater's own order.
    pub matrices: Vec<DMatrix<f64>>,
    /// Vectors, in the updater's own order.
    pub vectors: Vec<DVector<f64>>,
}

/// One executed rollout, kept for reuse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// 0-based rollout number within the run.
    pub index: usize,
    /// The parameters executed: theta_k + eps.
    pub theta: DVector<f64>,
    /// Whether exploration noise was added (false for evaluations of the mean).
    pub explored: bool,
    /// The rewards as the task reported them (kept for replay and for
    /// updaters that need per-step rewards).
    pub rewards: Rewards,
    /// log Q_t, t = 0..T-1 (Q_t = sum of rewards from t to the end).
    pub log_q: Vec<f64>,
    /// log sum_t Q_t: the weight of this rollout in Eq. (6) and Eq. (8).
    pub log_sum_q: f64,
    /// Whether the task counted it a success (tasks with a notion of it).
    pub success: Option<bool>,
    /// The raw measurement the rewards came from.
    pub measurement: serde_json::Value,
    /// The exploration covariance Sigma_j this rollout was sampled with.
    pub covariance: Covariance,
    /// The exploration eps_j it was sampled with: theta_j minus the mean it
    /// was sampled around (zero for an evaluation of the mean).
    #[serde(default)]
    pub exploration: DVector<f64>,
    /// Explorations drawn for it: more than 1 when `explore_within_limits`
    /// drew again (see [`crate::Proposal::draws`]).
    #[serde(default = "crate::episodic::one")]
    pub draws: usize,
    /// The updater's precomputed statistics.
    pub stats: RolloutStats,
}

impl Rollout {
    /// Builds a rollout record from a task outcome, checking the reward count.
    pub fn new(
        index: usize,
        theta: DVector<f64>,
        explored: bool,
        outcome: Outcome,
        steps: usize,
        covariance: Covariance,
    ) -> Result<Self> {
        if outcome.rewards.len() != steps {
            return Err(Error::Reward {
                rollout: index,
                reason: format!(
                    "the task returned {} rewards for a trajectory of {steps} samples",
                    outcome.rewards.len()
                ),
            });
        }
        let log_q = outcome.rewards.log_q(index)?;
        let log_sum_q = log_sum_exp(&log_q);
        Ok(Rollout {
            index,
            theta,
            explored,
            rewards: outcome.rewards,
            log_q,
            log_sum_q,
            success: outcome.success,
            measurement: outcome.measurement,
            covariance,
            exploration: DVector::zeros(0),
            draws: 1,
            stats: RolloutStats::default(),
        })
    }

    /// A one-step rollout with return `ret` (a reward >= 0) at parameters
    /// `theta`, sampled from a unit diagonal covariance: for testing an
    /// updater or explorer without a task.
    ///
    /// ```
    /// use psearch_core::Rollout;
    /// use psearch_core::nalgebra::DVector;
    /// let r = Rollout::from_return(3, DVector::from_vec(vec![0.5, -1.0]), 0.25).unwrap();
    /// assert_eq!((r.index, r.ret()), (3, 0.25));
    /// assert!(Rollout::from_return(0, DVector::zeros(2), f64::NAN).is_err());
    /// ```
    pub fn from_return(index: usize, theta: DVector<f64>, ret: f64) -> Result<Self> {
        let n = theta.len();
        let covariance = Covariance::diagonal(1, n, DVector::from_element(n, 1.0))?;
        Rollout::new(
            index,
            theta,
            true,
            Outcome::new(Rewards::Linear(vec![ret])),
            1,
            covariance,
        )
    }

    /// log of the return Q_0 (the sort key for reuse; exact even where the
    /// return itself underflows).
    pub fn log_return(&self) -> f64 {
        self.log_q.first().copied().unwrap_or(f64::NEG_INFINITY)
    }

    /// The return Q_0 = sum of all rewards.
    pub fn ret(&self) -> f64 {
        self.log_return().exp()
    }

    /// Q_t / Q_0 in [0, 1]: the per-step weights, scaled so the largest is 1.
    pub fn relative_q(&self) -> impl Iterator<Item = f64> + '_ {
        let l0 = self.log_return();
        self.log_q.iter().map(move |&l| {
            if l0 == f64::NEG_INFINITY {
                0.0
            } else {
                (l - l0).exp()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_q_matches_linear_sums() {
        let r = Rewards::Linear(vec![0.5, 0.25, 0.25]);
        let q: Vec<f64> = r.log_q(0).unwrap().iter().map(|l| l.exp()).collect();
        assert_eq!(q, vec![1.0, 0.5, 0.25]);
        let lr = Rewards::Log(vec![0.5f64.ln(), 0.25f64.ln(), 0.25f64.ln()]);
        let lq = lr.log_q(0).unwrap();
        for (a, b) in lq.iter().zip([1.0f64, 0.5, 0.25]) {
            assert!((a - b.ln()).abs() < 1e-15);
        }
    }

    #[test]
    fn log_rewards_below_double_precision_keep_their_order() {
        // exp(-0.01 d^2) for d = 300 mm and 400 mm: both 0.0 as doubles.
        let a = Rewards::Log(vec![f64::NEG_INFINITY, -900.0])
            .log_q(0)
            .unwrap();
        let b = Rewards::Log(vec![f64::NEG_INFINITY, -1600.0])
            .log_q(1)
            .unwrap();
        assert_eq!(a[0], -900.0);
        assert!(a[0] > b[0]);
        assert_eq!(
            relative_weights(&[a[0], b[0]]),
            vec![1.0, (-700.0f64).exp()]
        );
    }

    #[test]
    fn bad_rewards_name_the_rollout_and_step() {
        let e = Rewards::Linear(vec![1.0, f64::NAN])
            .log_q(7)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rollout 7") && e.contains("step 1") && e.contains("NaN"),
            "{e}"
        );
        let e = Rewards::Linear(vec![-0.1])
            .log_q(3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rollout 3") && e.contains("-0.1"), "{e}");
        assert!(Rewards::Log(vec![f64::NAN]).log_q(0).is_err());
        assert!(Rewards::Log(vec![f64::INFINITY]).log_q(0).is_err());
    }

    #[test]
    fn all_zero_rewards_give_zero_weights() {
        assert_eq!(relative_weights(&[f64::NEG_INFINITY; 3]), vec![0.0; 3]);
    }
}
