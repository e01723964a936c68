//! The generic episodic loop (the paper's Fig. 1 and Algorithm 1):
//!
//! sample eps ~ N(0, Sigma) -> roll out theta + eps -> Q_t from the rewards
//! -> keep every rollout -> policy update from the best n, exploration
//! update from the best m (both measured from the current mean) -> repeat
//! until the budget, success or convergence.
//!
//! Faults: a task returns [`Error::Fault`] when a rollout could not be
//! executed or measured for a reason that is not the policy's (a lost
//! connection, a robot that stopped). The loop then records no rollout (the
//! fault never reaches the updates or the reuse set, and does not use up the
//! budget), records a [`FaultRecord`] (which the journal keeps) and stops
//! the run with that error. Proposals are a function of (seed, state), so
//! going on (`run` again, or `psearch resume`) redoes the rollout with the
//! same parameters and the run ends as an uninterrupted one would.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::config::Convergence;
use crate::traits::{AdaptContext, Explorer, PolicyRepresentation, Task, UpdateContext, Updater};
use crate::{Error, Kinematics, Observer, Outcome, Result, Rollout, Trajectory, rollout_rng};

/// Draws of one rollout's exploration under `explore_within_limits`
/// before the last one is taken whatever it uses.
const MAX_DRAWS: usize = 100;

/// The loop's own settings (validated once, in [`LoopSettings::validated`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopSettings {
    /// Seed of every random draw.
    pub seed: u64,
    /// Rollout budget, evaluations of the mean included.
    pub rollouts: usize,
    /// n: best rollouts reused for the policy update.
    pub reuse_policy: usize,
    /// m: best rollouts reused for the exploration update.
    pub reuse_exploration: usize,
    /// Rollouts sampled from the same mean and exploration before each
    /// update (executed in parallel when the task can be cloned).
    pub rollouts_per_update: usize,
    /// Rollout 0 executes the initial mean without exploration.
    pub evaluate_initial: bool,
    /// The last rollout executes the final mean without exploration.
    pub evaluate_final: bool,
    /// Stop after this many consecutive successes.
    pub stop_after_successes: Option<usize>,
    /// Stop once theta stops moving.
    pub convergence: Option<Convergence>,
    /// Keep the mean's commanded motion within this share of the robot's
    /// limits (tasks that model limits, [`Task::limit_usage`]): an update
    /// that would go further is shortened along its own direction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_within_limits: Option<f64>,
    /// Explore only within this share of the robot's limits: an explored
    /// rollout whose commanded motion would use more is drawn again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explore_within_limits: Option<f64>,
}

impl LoopSettings {
    /// The defaults of an experiment file with a budget of 100 rollouts.
    pub const DEFAULT: LoopSettings = LoopSettings {
        seed: 0,
        rollouts: 100,
        reuse_policy: 10,
        reuse_exploration: 20,
        rollouts_per_update: 1,
        evaluate_initial: true,
        evaluate_final: false,
        stop_after_successes: None,
        convergence: None,
        mean_within_limits: None,
        explore_within_limits: None,
    };

    /// Checks every setting (counts at least 1, tolerances positive).
    pub fn validated(self) -> Result<Self> {
        use crate::limits::{MAX_ROLLOUTS, count};
        count("rollouts", self.rollouts, MAX_ROLLOUTS)?;
        count("reuse_policy", self.reuse_policy, MAX_ROLLOUTS)?;
        count("reuse_exploration", self.reuse_exploration, MAX_ROLLOUTS)?;
        count(
            "rollouts_per_update",
            self.rollouts_per_update,
            MAX_ROLLOUTS,
        )?;
        if let Some(n) = self.stop_after_successes {
            count("stop_after_successes", n, MAX_ROLLOUTS)?;
        }
        if let Some(c) = self.convergence {
            crate::error::check::positive("convergence.tol", c.tol)?;
            crate::error::check::at_least("convergence.patience", c.patience, 1)?;
        }
        if let Some(share) = self.mean_within_limits {
            crate::error::check::positive("mean_within_limits", share)?;
        }
        if let Some(share) = self.explore_within_limits {
            crate::error::check::positive("explore_within_limits", share)?;
        }
        Ok(self)
    }
}

/// Checks the sizes a run would allocate for this policy against
/// [`crate::limits`], before anything is allocated.
pub fn check_sizes(settings: &LoopSettings, policy: &dyn PolicyRepresentation) -> Result<()> {
    use crate::limits::{MAX_DIMS, MAX_KERNELS, MAX_STEPS, count, run_memory};
    count("[policy] dimensions", policy.dims(), MAX_DIMS)?;
    count("policy.kernels", policy.kernels(), MAX_KERNELS)?;
    count(
        "[policy] samples (duration / dt + 1)",
        policy.steps(),
        MAX_STEPS,
    )?;
    run_memory(
        settings.rollouts,
        policy.steps(),
        policy.dims(),
        policy.kernels(),
    )
}

/// Executes `(index, theta)` jobs in parallel on clones of a simulated task
/// (one clone and one trajectory buffer per worker); outcomes in job order.
fn execute_on_clones(
    task: Box<dyn Task>,
    policy: &dyn PolicyRepresentation,
    jobs: &[(usize, &DVector<f64>)],
) -> Vec<Result<Outcome>> {
    use rayon::prelude::*;
    let template = std::sync::Mutex::new(task);
    jobs.par_iter()
        .map_init(
            || {
                let t = template.lock().map(|t| t.try_clone()).ok().flatten();
                (t, policy.new_trajectory())
            },
            |(task, traj), &(index, theta)| {
                let task = task
                    .as_mut()
                    .ok_or_else(|| Error::Task("the task could not be cloned".into()))?;
                policy.rollout_into(theta, traj)?;
                task.execute(traj, index)
            },
        )
        .collect()
}

/// [`Task::limit_usage`] of the commanded motion of `theta` (rolled out
/// into `trajectory`); an error for a task that models no limits
/// (`mean_within_limits` and `explore_within_limits` need one).
fn limit_usage(
    policy: &dyn PolicyRepresentation,
    task: &dyn Task,
    trajectory: &mut Trajectory,
    theta: &DVector<f64>,
) -> Result<f64> {
    policy.rollout_into(theta, trajectory)?;
    match task.limit_usage(trajectory)? {
        // +inf: a motion the task refuses outright.
        Some(u) if !u.is_nan() => Ok(u),
        Some(u) => Err(Error::Numerical(format!(
            "the task's limit usage of a commanded motion is {u}"
        ))),
        None => Err(Error::Config(
            "mean_within_limits and explore_within_limits need a task that models the robot's limits (such as ball-in-cup or iiwa); this task models none".into(),
        )),
    }
}

/// The updater's `next` mean, or its step from `theta` shortened so that
/// the new mean's `usage` is at most `share` (at most the current mean's,
/// when that is more: a mean over the limits may only come back). `true`
/// when it was shortened.
///
/// The step keeps its direction and only its length changes: theta_k +
/// a (theta_{k+1} - theta_k) with the largest a in [0, 1] that stays
/// within. For a policy whose trajectory is affine in theta (a DMP), each
/// peak of the commanded motion is a maximum of norms of affine maps of
/// theta, so the usage is convex along the step, the a that stay within
/// form an interval [0, a*], and bisection finds a*.
fn within_limits(
    share: f64,
    theta: &DVector<f64>,
    next: DVector<f64>,
    usage: &mut dyn FnMut(&DVector<f64>) -> Result<f64>,
) -> Result<(DVector<f64>, bool)> {
    let next_usage = usage(&next)?;
    if next_usage <= share {
        return Ok((next, false));
    }
    let bound = share.max(usage(theta)?);
    if next_usage <= bound {
        return Ok((next, false));
    }
    let step = next - theta;
    let (mut within, mut over) = (0.0, 1.0);
    // 2^-30 of the step: far below any exploration.
    for _ in 0..30 {
        let a = 0.5 * (within + over);
        if usage(&(theta + &step * a))? <= bound {
            within = a;
        } else {
            over = a;
        }
    }
    Ok((theta + step * within, true))
}

/// The batch just finished (the last `batch` rollouts, all sampled from
/// the current mean), best return first, ties earlier first (a stable sort
/// of the batch in index order, as the loop's ranking).
fn generation(rollouts: &[Rollout], batch: usize) -> Vec<&Rollout> {
    let mut generation: Vec<&Rollout> = rollouts[rollouts.len().saturating_sub(batch)..]
        .iter()
        .collect();
    generation.sort_by(|a, b| b.log_return().total_cmp(&a.log_return()));
    generation
}

/// One parameter vector executed and scored outside the loop ([`Learner::evaluate`]).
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

/// A faulted attempt at a rollout ([`Error::Fault`]): journaled and counted
/// in the summary, never a rollout of the run (no reward, no update, no
/// budget), and redone with the same parameters when the run goes on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// The rollout that faulted.
    pub index: usize,
    /// The short label faults are counted by (`"io"`, `"timeout"`, ...).
    pub reason: String,
    /// The error as it was reported.
    pub error: String,
    /// What the task knew of the attempt (JSON).
    #[serde(default)]
    pub details: serde_json::Value,
}

impl FaultRecord {
    /// The record of `e` if it is a fault ([`Error::Fault`]), else `None`.
    pub fn of(e: &Error) -> Option<Self> {
        match e {
            Error::Fault {
                rollout,
                reason,
                details,
                ..
            } => Some(FaultRecord {
                index: *rollout,
                reason: reason.clone(),
                error: e.to_string(),
                details: details.clone(),
            }),
            _ => None,
        }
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
    /// tasks whose measurement reports a boolean `limits_hit`.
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
    /// The loop for these components, after checking that their sizes agree.
    pub fn new(
        settings: LoopSettings,
        policy: Box<dyn PolicyRepresentation>,
        explorer: Box<dyn Explorer>,
        updater: Box<dyn Updater>,
        task: Box<dyn Task>,
    ) -> Result<Self> {
        let settings = settings.validated()?;
        check_sizes(&settings, policy.as_ref())?;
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
            stopped: None,
            faults: Vec::new(),
            shortened_updates: 0,
        };
        let mut learner = Learner {
            trajectory: policy.new_trajectory(),
            eps: DVector::zeros(n),
            settings,
            policy,
            explorer,
            updater,
            task,
            state,
        };
        if learner.settings.mean_within_limits.is_some()
            || learner.settings.explore_within_limits.is_some()
        {
            // A task without limits is a config error now, not at the first update.
            learner.limit_usage(&learner.state.theta.clone())?;
        }
        Ok(learner)
    }

    /// The loop settings.
    pub fn settings(&self) -> &LoopSettings {
        &self.settings
    }

    /// Changes the seed of a run that has not started.
    pub fn reseed(&mut self, seed: u64) -> Result<()> {
        if !self.state.rollouts.is_empty() {
            return Err(Error::Protocol(
                "cannot change the seed of a run that has started".into(),
            ));
        }
        self.settings.seed = seed;
        Ok(())
    }
    /// The loop state.
    pub fn state(&self) -> &LoopState {
        &self.state
    }

    /// The current mean theta_k.
    pub fn theta(&self) -> &DVector<f64> {
        &self.state.theta
    }
    /// Every rollout so far, in order.
    pub fn rollouts(&self) -> &[Rollout] {
        &self.state.rollouts
    }
    /// The policy.
    pub fn policy(&self) -> &dyn PolicyRepresentation {
        self.policy.as_ref()
    }
    /// The explorer (its current Sigma).
    pub fn explorer(&self) -> &dyn Explorer {
        self.explorer.as_ref()
    }
    /// Scores a raw measurement with the task's own rule (see [`Task::score`]).
    pub fn score(&self, measurement: &serde_json::Value) -> Result<Outcome> {
        self.task.score(measurement, self.policy.steps())
    }

    /// Whether the task can be duplicated (a simulation), as opposed to a
    /// robot that talks to an operator on the terminal.
    pub fn task_is_simulated(&self) -> bool {
        self.task.try_clone().is_some()
    }

    /// Whether the run has ended.
    pub fn is_done(&self) -> bool {
        self.state.stopped.is_some()
    }

    /// Executes one rollout and, unless the run then ends, one update.
    /// On error the state is as before the call: nothing already done is lost.
    pub fn step(&mut self) -> Result<&Rollout> {
        self.step_observed(&mut ())?;
        Ok(self
            .state
            .rollouts
            .last()
            .expect("a rollout was just recorded"))
    }

    fn step_observed(&mut self, observer: &mut dyn Observer) -> Result<()> {
        let proposal = self.propose()?;
        self.policy
            .rollout_into(&proposal.theta, &mut self.trajectory)?;
        match self.task.execute(&self.trajectory, proposal.index) {
            Ok(outcome) => self.commit(proposal, outcome, observer),
            Err(e) => Err(self.task_failed(&proposal, e, observer)),
        }
    }

    /// The task failed at `proposal`: a fault is recorded (and told to
    /// `observer`, so the journal keeps it) before its error is returned;
    /// any other error is returned as it is. Nothing else changes.
    fn task_failed(&mut self, proposal: &Proposal, e: Error, observer: &mut dyn Observer) -> Error {
        match FaultRecord::of(&e) {
            Some(mut fault) => {
                fault.index = proposal.index;
                match self.push_fault(proposal, fault, observer) {
                    Ok(()) => e,
                    Err(journal) => journal,
                }
            }
            None => e,
        }
    }

    fn push_fault(
        &mut self,
        proposal: &Proposal,
        fault: FaultRecord,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        self.state.faults.push(fault);
        let fault = self.state.faults.last().expect("just pushed");
        observer.on_fault(proposal, fault)
    }

    /// Records that the next proposal faulted (a fault replayed from a
    /// journal, or told by an outside executor): counted and observed, not
    /// a rollout, so the same proposal comes next again. Refuses a proposal
    /// that is not the next one, like [`Learner::tell`].
    pub fn record_fault(
        &mut self,
        proposal: &Proposal,
        fault: FaultRecord,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let expected = self.propose()?;
        if !proposal.same_rollout(&expected) || fault.index != expected.index {
            return Err(Error::Protocol(format!(
                "a fault of rollout {} with parameters that are not the ones this run proposed for rollout {}",
                fault.index, expected.index
            )));
        }
        self.push_fault(proposal, fault, observer)
    }

    /// Executes the rest of the current batch of rollouts (one rollout when
    /// `rollouts_per_update` is 1), in parallel when the task can be cloned,
    /// and records them in order, telling `observer` of each. Returns how
    /// many were recorded; on error, those before the failing one are kept.
    pub fn step_batch(&mut self, observer: &mut dyn Observer) -> Result<usize> {
        let b = self.settings.rollouts_per_update;
        let first = self.state.rollouts.len();
        let end = ((first / b + 1) * b).min(self.settings.rollouts);
        if b == 1 || end - first == 1 {
            return self.step_observed(observer).map(|_| 1);
        }
        let Some(task) = self.task.try_clone() else {
            // A robot: one rollout after the other.
            for done in 0..end - first {
                if self.is_done() {
                    return Ok(done);
                }
                self.step_observed(observer)?;
            }
            return Ok(end - first);
        };
        // Every rollout of a batch is proposed from the same state.
        let mut proposals = Vec::with_capacity(end - first);
        for index in first..end {
            proposals.push(self.propose_at(index)?);
        }
        let jobs: Vec<(usize, &DVector<f64>)> =
            proposals.iter().map(|p| (p.index, &p.theta)).collect();
        let outcomes = execute_on_clones(task, self.policy.as_ref(), &jobs);
        let mut done = 0;
        for (p, outcome) in proposals.into_iter().zip(outcomes) {
            if self.is_done() {
                break;
            }
            match outcome {
                Ok(outcome) => self.commit(p, outcome, observer)?,
                // The rollouts after it are dropped and proposed again.
                Err(e) => return Err(self.task_failed(&p, e, observer)),
            }
            done += 1;
        }
        Ok(done)
    }

    /// The next rollout to execute: a pure function of the state and the
    /// seed, so a replayed journal proposes exactly what the run executed.
    pub fn propose(&mut self) -> Result<Proposal> {
        if self.is_done() {
            return Err(Error::Protocol("the run has already ended".into()));
        }
        self.propose_at(self.state.rollouts.len())
    }

    /// The proposal for rollout `k` from the current state (the rollouts
    /// of one batch all come from the same state).
    fn propose_at(&mut self, k: usize) -> Result<Proposal> {
        let last = k + 1 == self.settings.rollouts;
        let explored =
            !((k == 0 && self.settings.evaluate_initial) || (last && self.settings.evaluate_final));
        let mut theta = self.state.theta.clone();
        let mut draws = 1;
        if explored {
            let mut rng = rollout_rng(self.settings.seed, k);
            self.explorer.sample(&mut rng, &mut self.eps);
            if let Some(share) = self.settings.explore_within_limits {
                // Rejection sampling: eps ~ N(0, Sigma) restricted to the
                // explorations within the limits, from the same stream.
                while draws < MAX_DRAWS && self.limit_usage(&(&theta + &self.eps))? > share {
                    self.explorer.sample(&mut rng, &mut self.eps);
                    draws += 1;
                }
            }
            theta += &self.eps;
        }
        Ok(Proposal {
            index: k,
            theta,
            explored,
            draws,
        })
    }

    /// The proposals of every rollout left in the budget, all from the
    /// current state, as if no update moved the mean: what a dry run
    /// rehearses (the first batch is exactly what the run executes next;
    /// later ones are samples of the same exploration). Records nothing.
    pub fn remaining_proposals(&mut self) -> Result<Vec<Proposal>> {
        if self.is_done() {
            return Ok(Vec::new());
        }
        (self.state.rollouts.len()..self.settings.rollouts)
            .map(|k| self.propose_at(k))
            .collect()
    }

    /// The desired trajectory of `theta` (for executing a proposal outside
    /// the loop).
    pub fn trajectory(&mut self, theta: &DVector<f64>) -> Result<&Trajectory> {
        self.policy.rollout_into(theta, &mut self.trajectory)?;
        Ok(&self.trajectory)
    }

    /// Records the outcome of an executed proposal and updates, telling
    /// `observer`. Refuses a proposal that is not the next one this state
    /// would make (a wrong, repeated or out-of-order rollout).
    pub fn tell(
        &mut self,
        proposal: Proposal,
        outcome: Outcome,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let expected = self.propose()?;
        if proposal.index != expected.index {
            return Err(Error::Protocol(format!(
                "the next rollout is {}, not {}",
                expected.index, proposal.index
            )));
        }
        if !proposal.same_rollout(&expected) {
            return Err(Error::Protocol(format!(
                "rollout {}: its parameters are not the ones this run proposed (another config, seed or version?)",
                proposal.index
            )));
        }
        self.commit(expected, outcome, observer)
    }

    /// Records a rollout whose parameters were executed before, without
    /// checking them against this state's proposal: for replaying a run with
    /// new rewards (`psearch rescore`), where the means legitimately differ.
    pub fn record_executed(
        &mut self,
        executed: Proposal,
        outcome: Outcome,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        if self.is_done() {
            return Err(Error::Protocol("the run has already ended".into()));
        }
        let k = self.state.rollouts.len();
        if executed.index != k || executed.theta.len() != self.state.theta.len() {
            return Err(Error::Protocol(format!(
                "rollout {} cannot be recorded as rollout {k} of this run",
                executed.index
            )));
        }
        self.commit(executed, outcome, observer)
    }

    /// Records a rollout and, at the end of a batch, updates; then tells
    /// `observer` (the one place observers hear of rollouts and updates).
    fn commit(
        &mut self,
        proposal: Proposal,
        outcome: Outcome,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let Proposal {
            index: k,
            theta,
            explored: explore,
            draws,
        } = proposal;
        let last = k + 1 == self.settings.rollouts;
        let mut rollout = Rollout::new(
            k,
            theta,
            explore,
            outcome,
            self.policy.steps(),
            self.explorer.covariance().clone(),
        )?;
        rollout.exploration = &rollout.theta - &self.state.theta;
        rollout.draws = draws;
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
        // With several rollouts per update, the mean moves after the last of each batch.
        let batch_end = (k + 1) % self.settings.rollouts_per_update == 0;
        if stop.is_none() && batch_end {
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
        let updated = next_theta.is_some();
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
        observer.on_rollout(&self.state.rollouts[k])?;
        if updated {
            observer.on_update(k, &self.state.theta)?;
        }
        Ok(())
    }

    /// Policy update from the best n, then exploration update from the best
    /// m, both measured from the current mean. Returns theta_{k+1}.
    fn update(&mut self) -> Result<DVector<f64>> {
        let generation = generation(&self.state.rollouts, self.settings.rollouts_per_update);
        let reused = self.state.best(self.settings.reuse_policy);
        let theta = self.updater.update(&UpdateContext {
            theta: &self.state.theta,
            reused: &reused,
            covariance: self.explorer.covariance(),
            basis: self.policy.basis(),
            generation: &generation,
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
        let (theta, shortened) = match self.settings.mean_within_limits {
            Some(share) => within_limits(share, &self.state.theta, theta, &mut |t| {
                limit_usage(
                    self.policy.as_ref(),
                    self.task.as_ref(),
                    &mut self.trajectory,
                    t,
                )
            })?,
            None => (theta, false),
        };
        let reused = self.state.best(self.settings.reuse_exploration);
        self.explorer.adapt(&AdaptContext {
            theta: &self.state.theta,
            reused: &reused,
            rollouts_done: self.state.rollouts.len(),
            next_theta: &theta,
            generation: &generation,
        })?;
        self.state.shortened_updates += shortened as usize;
        Ok(theta)
    }

    /// [`Task::limit_usage`] of the commanded motion of `theta`.
    fn limit_usage(&mut self, theta: &DVector<f64>) -> Result<f64> {
        limit_usage(
            self.policy.as_ref(),
            self.task.as_ref(),
            &mut self.trajectory,
            theta,
        )
    }

    /// The `n` best rollouts so far, best first (ties: earlier first).
    pub fn best(&self, n: usize) -> Vec<&Rollout> {
        self.state.best(n)
    }

    /// The episodic loop: runs to the end of the budget (or success, or
    /// convergence), telling `observer` of every rollout and update, then of
    /// the end. Stops at the first error of a component or of the observer;
    /// every rollout recorded before it stays recorded (and observed), and
    /// calling `run` again goes on from there. A task's fault
    /// ([`Error::Fault`]) is one such error: it is recorded as a
    /// [`FaultRecord`] and told to [`Observer::on_fault`] first, and calling
    /// `run` again redoes that rollout with the same parameters. Returns
    /// [`Learner::record`].
    pub fn run(&mut self, observer: &mut dyn Observer) -> Result<RunRecord> {
        let mut result = Ok(());
        while !self.is_done() && result.is_ok() {
            result = self.step_batch(observer).map(drop);
        }
        // Once: a record re-executes the initial and final means.
        let record = self.record();
        let end = observer.on_end(self, &record, result.as_ref().err());
        result.and(end).map(|_| record)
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
            limits_hit: rollouts
                .iter()
                .map(|r| r.measurement.get("limits_hit").and_then(|v| v.as_bool()))
                .collect(),
            initial_kinematics: self.kinematics(&self.policy.initial_theta()),
            final_kinematics: self.kinematics(&self.state.theta),
            faults: self.state.faults.clone(),
            shortened_updates: self.state.shortened_updates,
            redrawn_explorations: self.state.redrawn_explorations(),
        }
    }

    /// Executes each `(index, theta)` once, as a rollout of this run would
    /// be executed and scored, recording nothing (`psearch eval`, outside
    /// optimizers): in parallel on clones of a simulated task, one after
    /// the other on a robot. Results in input order; a bad theta (wrong
    /// length, not finite) is an error of its own entry only.
    pub fn evaluate(&mut self, thetas: &[(usize, DVector<f64>)]) -> Vec<Result<Evaluation>> {
        let n = self.state.theta.len();
        let checks: Vec<Result<()>> = thetas
            .iter()
            .map(|(index, theta)| {
                if theta.len() != n {
                    return Err(Error::Dimension {
                        what: format!("parameter vector {index}"),
                        expected: n,
                        got: theta.len(),
                    });
                }
                crate::check::all_finite("theta", theta.as_slice()).map(drop)
            })
            .collect();
        let jobs: Vec<(usize, &DVector<f64>)> = thetas
            .iter()
            .zip(&checks)
            .filter(|(_, c)| c.is_ok())
            .map(|((index, theta), _)| (*index, theta))
            .collect();
        let policy = self.policy.as_ref();
        let outcomes = match self.task.try_clone() {
            Some(task) => execute_on_clones(task, policy, &jobs),
            None => jobs
                .iter()
                .map(|&(index, theta)| {
                    policy.rollout_into(theta, &mut self.trajectory)?;
                    self.task.execute(&self.trajectory, index)
                })
                .collect(),
        };
        let cov = self.explorer.covariance();
        let mut outcomes = outcomes.into_iter();
        checks
            .into_iter()
            .zip(thetas)
            .map(|(checked, (index, theta))| {
                checked?;
                let outcome = outcomes.next().expect("one outcome per checked theta")?;
                let r = Rollout::new(
                    *index,
                    theta.clone(),
                    true,
                    outcome,
                    policy.steps(),
                    cov.clone(),
                )?;
                Ok(Evaluation {
                    log_return: r.log_return(),
                    success: r.success,
                    measurement: r.measurement,
                })
            })
            .collect()
    }

    /// Peaks of the commanded motion of `theta` as the task measures them
    /// (its measurement's `peak_commanded_speed` and
    /// `peak_commanded_acceleration`), for simulated tasks that report them;
    /// a robot is never moved for this.
    pub fn kinematics(&self, theta: &DVector<f64>) -> Option<Kinematics> {
        let mut task = self.task.try_clone()?;
        let mut traj = self.policy.new_trajectory();
        self.policy.rollout_into(theta, &mut traj).ok()?;
        let out = task.execute(&traj, self.state.rollouts.len()).ok()?;
        let get = |key: &str| out.measurement.get(key).and_then(|v| v.as_f64());
        Some(Kinematics {
            peak_speed: get("peak_commanded_speed")?,
            peak_acceleration: get("peak_commanded_acceleration")?,
        })
    }
}
