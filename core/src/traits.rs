//! The four component traits. Each is called once per rollout (or once per
//! update), never once per time step.

use nalgebra::{DMatrix, DVector};
use rand_chacha::ChaCha8Rng;

use crate::{Covariance, Outcome, Result, Rollout, RolloutStats, Trajectory};

/// A parameterized movement: theta in, desired trajectory out.
///
/// theta is dimension-major: `theta[d * kernels + i]` is weight i of
/// dimension d. The basis phi(t) (one row per trajectory sample, one column
/// per kernel) is the same for every dimension and every rollout, which is
/// what makes PoWER's W_t state-independent.
pub trait PolicyRepresentation: Send + Sync {
    /// Degrees of freedom of the movement (columns of a trajectory).
    fn dims(&self) -> usize;
    /// Basis functions per dimension (columns of the basis).
    fn kernels(&self) -> usize;
    /// Length of theta: `dims * kernels`.
    fn n_params(&self) -> usize {
        self.dims() * self.kernels()
    }
    /// Number of trajectory samples (and of rewards a task must return).
    fn steps(&self) -> usize;
    /// Time between samples, in seconds.
    fn dt(&self) -> f64;
    /// The movement's duration in seconds, as configured. The default is
    /// the time of the last sample, `steps * dt` (sample j is at (j + 1) dt),
    /// which can exceed the configured duration by up to one dt.
    fn duration(&self) -> f64 {
        self.steps() as f64 * self.dt()
    }
    /// The goal position the movement converges to, one value per
    /// dimension, for policies that have one (a DMP's g).
    fn goal(&self) -> Option<DVector<f64>> {
        None
    }
    /// The parameters a run starts from (learned from a demonstration, or given).
    fn initial_theta(&self) -> DVector<f64>;
    /// phi(t): `steps x kernels`.
    fn basis(&self) -> &DMatrix<f64>;
    /// Integrates the movement for `theta` into `out` (already sized by
    /// [`PolicyRepresentation::new_trajectory`]), without allocating.
    fn rollout_into(&self, theta: &DVector<f64>, out: &mut Trajectory) -> Result<()>;

    /// An all-zero trajectory of this policy's size.
    fn new_trajectory(&self) -> Trajectory {
        Trajectory::zeros(self.steps(), self.dims(), self.dt())
    }

    /// The movement for `theta`, in a new trajectory.
    fn rollout(&self, theta: &DVector<f64>) -> Result<Trajectory> {
        let mut out = self.new_trajectory();
        self.rollout_into(theta, &mut out)?;
        Ok(out)
    }
}

/// What an explorer sees when it adapts after an update.
pub struct AdaptContext<'a> {
    /// The current mean theta_k, before the policy update replaces it
    /// (exploration eps_j = theta_j - theta_k is measured from it).
    pub theta: &'a DVector<f64>,
    /// The best rollouts so far for the exploration update, best first.
    pub reused: &'a [&'a Rollout],
    /// Rollouts executed so far (the k of the beta schedules).
    pub rollouts_done: usize,
    /// theta_{k+1}, the mean the updater has just produced (the step is
    /// `next_theta - theta`; an evolution strategy's step-size and
    /// covariance paths follow it).
    pub next_theta: &'a DVector<f64>,
    /// The generation just finished, best first: see [`UpdateContext::generation`].
    pub generation: &'a [&'a Rollout],
}

/// The exploration distribution eps ~ N(0, Sigma).
pub trait Explorer: Send {
    /// The current Sigma, in eigen form.
    fn covariance(&self) -> &Covariance;
    /// Draws one eps into `eps` (length n_params).
    fn sample(&self, rng: &mut ChaCha8Rng, eps: &mut DVector<f64>) {
        self.covariance().sample(rng, eps);
    }
    /// Adapts Sigma after an update (a no-op for constant exploration).
    /// On error the explorer must be left as it was: the loop then drops
    /// the step and keeps going from the state before it.
    fn adapt(&mut self, ctx: &AdaptContext<'_>) -> Result<()>;
}

/// What an updater sees for one policy update.
pub struct UpdateContext<'a> {
    /// The current mean theta_k.
    pub theta: &'a DVector<f64>,
    /// The best rollouts so far for the policy update, best first.
    pub reused: &'a [&'a Rollout],
    /// The explorer's current Sigma.
    pub covariance: &'a Covariance,
    /// The policy's basis phi(t).
    pub basis: &'a DMatrix<f64>,
    /// The generation just finished: the `rollouts_per_update` rollouts
    /// sampled from theta_k and the current Sigma since the last update,
    /// best return first (ties: earlier first), evaluations of the mean
    /// included (their `explored` is false). Unlike `reused`, it holds no
    /// older rollout: what an evolution strategy such as CMA-ES selects
    /// from. One rollout when `rollouts_per_update` is 1.
    pub generation: &'a [&'a Rollout],
}

/// A policy update rule: reused rollouts in, theta_{k+1} out.
pub trait Updater: Send {
    /// Precomputes what `update` will need from a rollout, once, when it is
    /// made (`&mut` so an updater can keep scratch buffers). The default
    /// keeps nothing.
    fn prepare(&mut self, _rollout: &Rollout, _basis: &DMatrix<f64>) -> Result<RolloutStats> {
        Ok(RolloutStats::default())
    }
    /// Returns theta_{k+1}.
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<DVector<f64>>;
}

/// Something that executes a trajectory and scores it.
pub trait Task: Send {
    /// Executes one trajectory; `rollout` is its index (for messages and for
    /// tasks that log). Rewards: one per trajectory sample.
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome>;
    /// Scores a raw measurement this task recorded in an Outcome (or one made
    /// outside psearch, for `psearch tell` and `psearch rescore`), without
    /// executing anything. Tasks whose rewards come from a measurement
    /// implement it; the default says it cannot.
    fn score(&self, _measurement: &serde_json::Value, _steps: usize) -> Result<Outcome> {
        Err(crate::Error::Task(
            "this task cannot score a raw measurement; give per-step rewards instead".into(),
        ))
    }
    /// How much of the robot's limits the commanded motion of `trajectory`
    /// uses: the largest ratio of a commanded peak (speed, acceleration, a
    /// joint's ...) to its limit, 1 at a limit. Computed without executing
    /// anything; +inf for a motion the task would refuse outright; `None`
    /// (the default) for a task that models no limits. What the loop's
    /// `explore_within_limits` and `mean_within_limits` keep in check.
    fn limit_usage(&self, _trajectory: &Trajectory) -> Result<Option<f64>> {
        Ok(None)
    }
    /// Whether the rollout whose measurement this task recorded reached the
    /// robot's limits (the run's `limits_hit_rate`); `None` (the default)
    /// for a task that does not say.
    fn limits_hit(&self, _measurement: &serde_json::Value) -> Option<bool> {
        None
    }
    /// The peaks of the commanded motion of a rollout, from the measurement
    /// this task recorded of it (the run's initial and final kinematics);
    /// `None` (the default) for a task that does not measure them.
    fn commanded_peaks(&self, _measurement: &serde_json::Value) -> Option<crate::Kinematics> {
        None
    }
    /// An independent copy for parallel rollouts; `None` for a task that
    /// cannot be duplicated (a real robot).
    fn try_clone(&self) -> Option<Box<dyn Task>> {
        None
    }
}
