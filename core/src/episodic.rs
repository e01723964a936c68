//! The generic episodic loop (the paper's Fig. 1 and Algorithm 1):
//!
//! sample eps ~ N(0, Sigma) -> roll out theta + eps -> Q_t from the rewards
//! -> keep every rollout -> policy update from the best n, exploration
//! update from the best m (both measured from the current mean) -> repeat
//! until the budget, success or convergence.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::config::Convergence;
use crate::traits::{AdaptContext, Explorer, PolicyRepresentation, Task, UpdateContext, Updater};
use crate::{Error, Result, Rollout, Trajectory, rollout_rng};

/// The loop's own settings (validated once, in [`LoopSettings::validated`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopSettings {
    pub seed: u64,
    pub rollouts: usize,
    pub reuse_policy: usize,
    pub reuse_exploration: usize,
    pub evaluate_initial: bool,
    pub evaluate_final: bool,
    pub stop_after_successes: Option<usize>,
    pub convergence: Option<Convergence>,
}

impl LoopSettings {
    pub fn validated(self) -> Result<Self> {
        crate::error::check::at_least("rollouts", self.rollouts, 1)?;
        crate::error::check::at_least("reuse_policy", self.reuse_policy, 1)?;
        crate::error::check::at_least("reuse_exploration", self.reuse_exploration, 1)?;
        if let Some(n) = self.stop_after_successes {
            crate::error::check::at_least("stop_after_successes", n, 1)?;
        }
        if let Some(c) = self.convergence {
            crate::error::check::positive("convergence.tol", c.tol)?;
            crate::error::check::at_least("convergence.patience", c.patience, 1)?;
        }
        Ok(self)
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    Budget,
    Success,
    Converged,
}

/// The loop's whole mutable state: enough to checkpoint and resume a run
/// (the random streams are a function of (seed, rollout index)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    pub theta: DVector<f64>,
    pub rollouts: Vec<Rollout>,
    /// Indices into `rollouts`, best return first (ties: earlier first).
    pub ranking: Vec<usize>,
    pub updates: usize,
    pub still_updates: usize,
    pub consecutive_successes: usize,
    /// The explorer's state, filled in by [`Learner::snapshot`].
    pub explorer: serde_json::Value,
    pub stopped: Option<StopReason>,
}

impl LoopState {
    /// The `n` best rollouts so far, best first (ties: earlier first).
    pub fn best(&self, n: usize) -> Vec<&Rollout> {
        self.ranking
            .iter()
            .take(n)
            .map(|&i| &self.rollouts[i])
            .collect()
    }
}

/// A run's result, for curves and summaries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Return of each executed rollout, in order.
    pub returns: Vec<f64>,
    /// Success flag of each rollout, where the task has one.
    pub successes: Vec<Option<bool>>,
    pub final_theta: DVector<f64>,
    pub stop: Option<StopReason>,
    /// Rollout index at which the `stop_after_successes`-th consecutive
    /// success happened, if it did.
    pub success_at: Option<usize>,
}

/// The live loop: settings, the four components and the state.
pub struct Learner {
    settings: LoopSettings,
    policy: Box<dyn PolicyRepresentation>,
    explorer: Box<dyn Explorer>,
    updater: Box<dyn Updater>,
    task: Box<dyn Task>,
    state: LoopState,
    trajectory: Trajectory,
    eps: DVector<f64>,
}

impl Learner {
    pub fn new(
        settings: LoopSettings,
        policy: Box<dyn PolicyRepresentation>,
        explorer: Box<dyn Explorer>,
        updater: Box<dyn Updater>,
        task: Box<dyn Task>,
    ) -> Result<Self> {
        let settings = settings.validated()?;
        let n = policy.n_params();
        let cov = explorer.covariance();
        if cov.n_params() != n || cov.kernels() != policy.kernels() {
            return Err(Error::Dimension {
                what: "explorer covariance vs. policy parameters".into(),
                expected: n,
                got: cov.n_params(),
            });
        }
        let theta = policy.initial_theta();
        if theta.len() != n {
            return Err(Error::Dimension {
                what: "policy initial theta".into(),
                expected: n,
                got: theta.len(),
            });
        }
        if policy.basis().nrows() != policy.steps() || policy.basis().ncols() != policy.kernels() {
            return Err(Error::Dimension {
                what: "policy basis rows vs. steps".into(),
                expected: policy.steps(),
                got: policy.basis().nrows(),
            });
        }
        let state = LoopState {
            theta,
            rollouts: Vec::new(),
            ranking: Vec::new(),
            updates: 0,
            still_updates: 0,
            consecutive_successes: 0,
            explorer: serde_json::Value::Null,
            stopped: None,
        };
        Ok(Learner {
            trajectory: policy.new_trajectory(),
            eps: DVector::zeros(n),
            settings,
            policy,
            explorer,
            updater,
            task,
            state,
        })
    }

    pub fn settings(&self) -> &LoopSettings {
        &self.settings
    }

    /// Changes the seed of a run that has not started.
    pub fn reseed(&mut self, seed: u64) -> Result<()> {
        if !self.state.rollouts.is_empty() {
            return Err(Error::Config(
                "cannot change the seed of a run that has started".into(),
            ));
        }
        self.settings.seed = seed;
        Ok(())
    }
    pub fn state(&self) -> &LoopState {
        &self.state
    }

    /// The whole loop state, explorer included, for a checkpoint.
    pub fn snapshot(&self) -> LoopState {
        LoopState {
            explorer: self.explorer.state(),
            ..self.state.clone()
        }
    }
    pub fn theta(&self) -> &DVector<f64> {
        &self.state.theta
    }
    pub fn rollouts(&self) -> &[Rollout] {
        &self.state.rollouts
    }
    pub fn policy(&self) -> &dyn PolicyRepresentation {
        self.policy.as_ref()
    }
    pub fn explorer(&self) -> &dyn Explorer {
        self.explorer.as_ref()
    }
    pub fn is_done(&self) -> bool {
        self.state.stopped.is_some()
    }

    /// Executes one rollout and, unless the run then ends, one update.
    /// On error the state is as before the call: nothing already done is lost.
    pub fn step(&mut self) -> Result<&Rollout> {
        if self.is_done() {
            return Err(Error::Config("the run has already ended".into()));
        }
        let k = self.state.rollouts.len();
        let last = k + 1 == self.settings.rollouts;
        let explore =
            !((k == 0 && self.settings.evaluate_initial) || (last && self.settings.evaluate_final));
        let mut theta = self.state.theta.clone();
        if explore {
            let mut rng = rollout_rng(self.settings.seed, k);
            self.explorer.sample(&mut rng, &mut self.eps);
            theta += &self.eps;
        }
        self.policy.rollout_into(&theta, &mut self.trajectory)?;
        let outcome = self.task.execute(&self.trajectory, k)?;
        let mut rollout = Rollout::new(
            k,
            theta,
            explore,
            outcome,
            self.policy.steps(),
            self.explorer.covariance().clone(),
        )?;
        rollout.stats = self.updater.prepare(&rollout, self.policy.basis())?;

        let success = rollout.success == Some(true);
        let mut next_theta = None;
        let mut stop = None;
        let successes = if success {
            self.state.consecutive_successes + 1
        } else {
            0
        };
        if self
            .settings
            .stop_after_successes
            .is_some_and(|n| successes >= n)
        {
            stop = Some(StopReason::Success);
        } else if last {
            stop = Some(StopReason::Budget);
        }

        // Update with the new rollout included, but commit nothing until
        // both updates have succeeded.
        let log_return = rollout.log_return();
        let rank = {
            let rollouts = &self.state.rollouts;
            self.state
                .ranking
                .partition_point(|&i| rollouts[i].log_return() >= log_return)
        };
        self.state.rollouts.push(rollout);
        self.state.ranking.insert(rank, k);
        if stop.is_none() {
            match self.update() {
                Ok(t) => next_theta = Some(t),
                Err(e) => {
                    // The explorer adapts last and leaves itself unchanged on
                    // error (the Explorer contract), so this undoes the step.
                    self.state.rollouts.pop();
                    self.state.ranking.remove(rank);
                    return Err(e);
                }
            }
        }
        self.state.consecutive_successes = successes;
        if let Some(t) = next_theta {
            let moved = (&t - &self.state.theta).norm();
            self.state.updates += 1;
            if let Some(c) = self.settings.convergence {
                if moved <= c.tol * (1.0 + self.state.theta.norm()) {
                    self.state.still_updates += 1;
                } else {
                    self.state.still_updates = 0;
                }
                if self.state.still_updates >= c.patience {
                    stop = Some(StopReason::Converged);
                }
            }
            self.state.theta = t;
        }
        self.state.stopped = stop;
        Ok(self
            .state
            .rollouts
            .last()
            .expect("a rollout was just pushed"))
    }

    /// Policy update from the best n, then exploration update from the best
    /// m, both measured from the current mean. Returns theta_{k+1}.
    fn update(&mut self) -> Result<DVector<f64>> {
        let reused = self.state.best(self.settings.reuse_policy);
        let theta = self.updater.update(&UpdateContext {
            theta: &self.state.theta,
            reused: &reused,
            covariance: self.explorer.covariance(),
            basis: self.policy.basis(),
        })?;
        if theta.len() != self.state.theta.len() {
            return Err(Error::Dimension {
                what: "updater's new theta".into(),
                expected: self.state.theta.len(),
                got: theta.len(),
            });
        }
        if let Some(i) = theta.iter().position(|v| !v.is_finite()) {
            return Err(Error::Numerical(format!(
                "the updater produced a non-finite theta[{i}]"
            )));
        }
        let reused = self.state.best(self.settings.reuse_exploration);
        self.explorer.adapt(&AdaptContext {
            theta: &self.state.theta,
            reused: &reused,
            rollouts_done: self.state.rollouts.len(),
        })?;
        Ok(theta)
    }

    /// The `n` best rollouts so far, best first (ties: earlier first).
    pub fn best(&self, n: usize) -> Vec<&Rollout> {
        self.state.best(n)
    }

    /// Runs to the end, calling `observe` after every rollout.
    pub fn run(&mut self, mut observe: impl FnMut(&Rollout)) -> Result<RunRecord> {
        while !self.is_done() {
            let r = self.step()?;
            observe(r);
        }
        Ok(self.record())
    }

    /// What the run has produced so far.
    pub fn record(&self) -> RunRecord {
        let rollouts = &self.state.rollouts;
        let success_at = match (self.settings.stop_after_successes, self.state.stopped) {
            (Some(_), Some(StopReason::Success)) => rollouts.last().map(|r| r.index),
            _ => None,
        };
        RunRecord {
            returns: rollouts.iter().map(Rollout::ret).collect(),
            successes: rollouts.iter().map(|r| r.success).collect(),
            final_theta: self.state.theta.clone(),
            stop: self.state.stopped,
            success_at,
        }
    }
}
