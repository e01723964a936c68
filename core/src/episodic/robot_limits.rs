//! The robot's limits in the loop, over the limits a task models
//! ([`Task::limit_usage`]): explorations drawn again while they would use
//! more than `explore_within_limits`, and updates shortened to keep the mean
//! within `mean_within_limits`.

use nalgebra::DVector;
use rand_chacha::ChaCha8Rng;

use super::Learner;
use crate::{Error, PolicyRepresentation, Result, Task, Trajectory};

/// Draws of one rollout's exploration under `explore_within_limits`
/// before the last one is taken whatever it uses.
const MAX_DRAWS: usize = 100;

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

/// The updater's `next` mean, shortened along its step from `theta` when
/// `mean_within_limits` (`share`) asks for it; `true` when it was shortened.
/// Free of `Learner` so the update can hold its generation borrowed.
pub(super) fn keep_mean_within_limits(
    share: Option<f64>,
    theta: &DVector<f64>,
    next: DVector<f64>,
    policy: &dyn PolicyRepresentation,
    task: &dyn Task,
    trajectory: &mut Trajectory,
) -> Result<(DVector<f64>, bool)> {
    match share {
        Some(share) => within_limits(share, theta, next, &mut |t| {
            limit_usage(policy, task, trajectory, t)
        }),
        None => Ok((next, false)),
    }
}

impl Learner {
    /// Rejection sampling: eps ~ N(0, Sigma) restricted to the explorations
    /// within `share` of the limits, from the same stream (`self.eps` holds
    /// the first draw). Returns how many draws it took.
    pub(super) fn redraw_within_limits(
        &mut self,
        share: f64,
        theta: &DVector<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Result<usize> {
        let mut draws = 1;
        while draws < MAX_DRAWS && self.limit_usage(&(theta + &self.eps))? > share {
            self.explorer.sample(rng, &mut self.eps);
            draws += 1;
        }
        Ok(draws)
    }

    /// [`Task::limit_usage`] of the commanded motion of `theta`.
    pub(super) fn limit_usage(&mut self, theta: &DVector<f64>) -> Result<f64> {
        limit_usage(
            self.policy.as_ref(),
            self.task.as_ref(),
            &mut self.trajectory,
            theta,
        )
    }
}
