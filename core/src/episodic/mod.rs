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
//!
//! This file is the kernel (run, propose, execute, commit, update); beside
//! it: `settings`, `records`, `faults`, `robot_limits` (the stage over a
//! task's limits), `evaluate` (parallel and outside executions), `api`.

use nalgebra::DVector;

use crate::traits::{AdaptContext, Explorer, PolicyRepresentation, Task, UpdateContext, Updater};
use crate::{Error, Observer, Outcome, Result, Rollout, Trajectory, rollout_rng};

mod api;
mod evaluate;
mod faults;
mod records;
mod robot_limits;
mod settings;

pub use faults::FaultRecord;
use records::generation;
pub use records::{Evaluation, LoopState, Proposal, RunRecord, StopReason};
pub(crate) use records::{is_one, one};
pub use settings::{LoopSettings, check_sizes};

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
        let outcomes = evaluate::execute_on_clones(task, self.policy.as_ref(), &jobs);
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

    fn step_observed(&mut self, observer: &mut dyn Observer) -> Result<()> {
        let proposal = self.propose()?;
        self.policy
            .rollout_into(&proposal.theta, &mut self.trajectory)?;
        match self.task.execute(&self.trajectory, proposal.index) {
            Ok(outcome) => self.commit(proposal, outcome, observer),
            Err(e) => Err(self.task_failed(&proposal, e, observer)),
        }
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
                draws = self.redraw_within_limits(share, &theta, &mut rng)?;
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

    /// Records a rollout and, at the end of a batch, updates; then tells
    /// `observer` (the one place observers hear of rollouts and updates).
    /// On error nothing is committed: the state is as before the call.
    fn commit(
        &mut self,
        proposal: Proposal,
        outcome: Outcome,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let rollout = self.new_rollout(proposal, outcome)?;
        let k = rollout.index;
        let successes = if rollout.success == Some(true) {
            self.state.consecutive_successes + 1
        } else {
            0
        };
        let mut stop = self.stop_after_rollout(k, successes);
        // Update with the new rollout included, but commit nothing until
        // both updates have succeeded.
        let rank = self.state.insert(rollout);
        // With several rollouts per update, the mean moves after the last of each batch.
        let batch_end = (k + 1) % self.settings.rollouts_per_update == 0;
        let mut updated = false;
        if stop.is_none() && batch_end {
            match self.update() {
                Ok(next) => {
                    stop = self.move_mean(next);
                    updated = true;
                }
                Err(e) => {
                    // The explorer adapts last and leaves itself unchanged on
                    // error (the Explorer contract), so this undoes the step.
                    self.state.remove(rank);
                    return Err(e);
                }
            }
        }
        self.state.consecutive_successes = successes;
        self.state.stopped = stop;
        observer.on_rollout(&self.state.rollouts[k])?;
        if updated {
            observer.on_update(k, &self.state.theta)?;
        }
        Ok(())
    }

    /// The rollout of an executed proposal, its exploration measured from
    /// the current mean and the updater's statistics prepared.
    fn new_rollout(&mut self, proposal: Proposal, outcome: Outcome) -> Result<Rollout> {
        let Proposal {
            index,
            theta,
            explored,
            draws,
        } = proposal;
        let mut rollout = Rollout::new(
            index,
            theta,
            explored,
            outcome,
            self.policy.steps(),
            self.explorer.covariance().clone(),
        )?;
        rollout.exploration = &rollout.theta - &self.state.theta;
        rollout.draws = draws;
        rollout.stats = self.updater.prepare(&rollout, self.policy.basis())?;
        Ok(rollout)
    }

    /// The stop rules after rollout `k`: `successes` consecutive successes
    /// reach `stop_after_successes`, or the budget is spent.
    fn stop_after_rollout(&self, k: usize, successes: usize) -> Option<StopReason> {
        if self
            .settings
            .stop_after_successes
            .is_some_and(|n| successes >= n)
        {
            Some(StopReason::Success)
        } else if k + 1 == self.settings.rollouts {
            Some(StopReason::Budget)
        } else {
            None
        }
    }

    /// Moves the mean to `next`; the convergence rule: `patience`
    /// consecutive updates that moved it at most tol (1 + |theta_k|).
    fn move_mean(&mut self, next: DVector<f64>) -> Option<StopReason> {
        let moved = (&next - &self.state.theta).norm();
        self.state.updates += 1;
        let mut stop = None;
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
        self.state.theta = next;
        stop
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
        let (theta, shortened) = robot_limits::keep_mean_within_limits(
            self.settings.mean_within_limits,
            &self.state.theta,
            theta,
            self.policy.as_ref(),
            self.task.as_ref(),
            &mut self.trajectory,
        )?;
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
}
