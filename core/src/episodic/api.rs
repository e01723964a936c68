//! What a caller asks of a [`Learner`] besides running it: building it,
//! its state, one step, ask/tell, its record.

use nalgebra::DVector;

use super::{Learner, LoopSettings, LoopState, Proposal, RunRecord, StopReason, check_sizes};
use crate::{
    Error, Explorer, Observer, Outcome, PolicyRepresentation, Result, Rollout, Task, Trajectory,
    Updater,
};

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

    /// The next rollout to execute: a pure function of the state and the
    /// seed, so a replayed journal proposes exactly what the run executed.
    pub fn propose(&mut self) -> Result<Proposal> {
        if self.is_done() {
            return Err(Error::Protocol("the run has already ended".into()));
        }
        self.propose_at(self.state.rollouts.len())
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

    /// The `n` best rollouts so far, best first (ties: earlier first).
    pub fn best(&self, n: usize) -> Vec<&Rollout> {
        self.state.best(n)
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
                .map(|r| self.task.limits_hit(&r.measurement))
                .collect(),
            initial_kinematics: self.kinematics(&self.policy.initial_theta()),
            final_kinematics: self.kinematics(&self.state.theta),
            faults: self.state.faults.clone(),
            shortened_updates: self.state.shortened_updates,
            redrawn_explorations: self.state.redrawn_explorations(),
        }
    }
}
