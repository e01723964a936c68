//! What the loop keeps and reports: its state, a proposal, a run's record.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::FaultRecord;
use crate::{Kinematics, Rollout};

/// One parameter vector executed and scored outside the loop ([`Learner::evaluate`](super::Learner::evaluate)).
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// ln of the return Q_0, as the loop ranks rollouts (`-inf` for a zero return).
    pub log_return: f64,
    /// Whether the task counted it a success (tasks with a notion of it).
    pub success: Option<bool>,
    /// The task's raw measurement.
    pub measurement: serde_json::Value,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The rollout budget was spent.
    Budget,
    /// `stop_after_successes` consecutive successes.
    Success,
    /// theta stopped moving (`convergence`).
    Converged,
}

/// The loop's whole mutable state: enough to checkpoint and resume a run
/// (the random streams are a function of (seed, rollout index)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// The current mean theta_k.
    pub theta: DVector<f64>,
    /// Every rollout so far, in order.
    pub rollouts: Vec<Rollout>,
    /// Indices into `rollouts`, best return first (ties: earlier first).
    pub ranking: Vec<usize>,
    /// Updates of the mean so far.
    pub updates: usize,
    /// Consecutive updates that left theta (nearly) still.
    pub still_updates: usize,
    /// Consecutive successful rollouts up to now.
    pub consecutive_successes: usize,
    /// Why the run ended, once it has.
    pub stopped: Option<StopReason>,
    /// Every faulted attempt so far, in order (none of them is a rollout).
    #[serde(default)]
    pub faults: Vec<FaultRecord>,
    /// Updates whose step `mean_within_limits` shortened.
    #[serde(default)]
    pub shortened_updates: usize,
}

impl LoopState {
    /// Records `rollout` as the newest and ranks it (ties: earlier first);
    /// returns its rank, for [`LoopState::remove`].
    pub(super) fn insert(&mut self, rollout: Rollout) -> usize {
        let log_return = rollout.log_return();
        let rollouts = &self.rollouts;
        let rank = self
            .ranking
            .partition_point(|&i| rollouts[i].log_return() >= log_return);
        self.ranking.insert(rank, rollout.index);
        self.rollouts.push(rollout);
        rank
    }

    /// Undoes [`LoopState::insert`] of the newest rollout at `rank`.
    pub(super) fn remove(&mut self, rank: usize) {
        self.rollouts.pop();
        self.ranking.remove(rank);
    }

    /// Rollouts whose exploration `explore_within_limits` drew again.
    pub fn redrawn_explorations(&self) -> usize {
        self.rollouts.iter().filter(|r| r.draws > 1).count()
    }

    /// The `n` best rollouts so far, best first (ties: earlier first).
    pub fn best(&self, n: usize) -> Vec<&Rollout> {
        self.ranking
            .iter()
            .take(n)
            .map(|&i| &self.rollouts[i])
            .collect()
    }
}

/// The next rollout to execute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// Its rollout index.
    pub index: usize,
    /// theta_k + eps (or theta_k for an evaluation of the mean).
    pub theta: DVector<f64>,
    /// Whether exploration was added (false for an evaluation of the mean).
    pub explored: bool,
    /// Explorations drawn for it: more than 1 when `explore_within_limits`
    /// drew again (not part of what identifies the proposal: see
    /// [`Proposal::same_rollout`]).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub draws: usize,
}

pub(crate) fn one() -> usize {
    1
}

pub(crate) fn is_one(n: &usize) -> bool {
    *n == 1
}

impl Proposal {
    /// The same rollout: same index, parameters and exploration flag (how
    /// many draws it took does not matter to whoever executes it).
    pub fn same_rollout(&self, other: &Proposal) -> bool {
        self.index == other.index && self.theta == other.theta && self.explored == other.explored
    }
}

/// A run's result, for curves and summaries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Return of each executed rollout, in order.
    pub returns: Vec<f64>,
    /// Success flag of each rollout, where the task has one.
    pub successes: Vec<Option<bool>>,
    /// The mean theta at the end.
    pub final_theta: DVector<f64>,
    /// Why the run ended (`None` if it has not).
    pub stop: Option<StopReason>,
    /// Rollout index at which the `stop_after_successes`-th consecutive
    /// success happened, if it did.
    pub success_at: Option<usize>,
    /// Whether each rollout's execution reached the robot's limits, for
    /// tasks that say ([`crate::Task::limits_hit`]).
    #[serde(default)]
    pub limits_hit: Vec<Option<bool>>,
    /// Peaks of the commanded motion of the initial and of the final mean.
    #[serde(default)]
    pub initial_kinematics: Option<Kinematics>,
    #[serde(default)]
    /// Peaks of the commanded motion of the final mean.
    pub final_kinematics: Option<Kinematics>,
    /// Every faulted attempt (none of them is among `returns`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultRecord>,
    /// Updates whose step `mean_within_limits` shortened.
    #[serde(default)]
    pub shortened_updates: usize,
    /// Rollouts whose exploration `explore_within_limits` drew again.
    #[serde(default)]
    pub redrawn_explorations: usize,
}

impl RunRecord {
    /// The share of executed rollouts that reached the robot's limits
    /// (`None` when the task does not report it).
    pub fn limits_hit_rate(&self) -> Option<f64> {
        let known: Vec<bool> = self.limits_hit.iter().filter_map(|x| *x).collect();
        (!known.is_empty())
            .then(|| known.iter().filter(|x| **x).count() as f64 / known.len() as f64)
    }

    /// The fault of the next rollout, when the run stopped at it and it has
    /// not been redone yet (the run then did not do what it was asked).
    pub fn pending_fault(&self) -> Option<&FaultRecord> {
        self.faults
            .last()
            .filter(|f| self.stop.is_none() && f.index == self.returns.len())
    }
}

/// The batch just finished (the last `batch` rollouts, all sampled from
/// the current mean), best return first, ties earlier first (a stable sort
/// of the batch in index order, as the loop's ranking).
pub(super) fn generation(rollouts: &[Rollout], batch: usize) -> Vec<&Rollout> {
    let mut generation: Vec<&Rollout> = rollouts[rollouts.len().saturating_sub(batch)..]
        .iter()
        .collect();
    generation.sort_by(|a, b| b.log_return().total_cmp(&a.log_return()));
    generation
}
