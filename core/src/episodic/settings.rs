//! The loop's own settings: what every method shares.

use serde::{Deserialize, Serialize};

use crate::config::Convergence;
use crate::{PolicyRepresentation, Result};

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
    /// limits (tasks that model limits, [`Task::limit_usage`](crate::Task::limit_usage)): an update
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
