//! Executing parameters outside the loop's own rollouts: parallel batches
//! on clones of a simulated task, `psearch eval`, the means' kinematics.

use nalgebra::DVector;

use super::{Evaluation, Learner};
use crate::{Error, Kinematics, Outcome, PolicyRepresentation, Result, Rollout, Task};

/// Executes `(index, theta)` jobs in parallel on clones of a simulated task
/// (one clone and one trajectory buffer per worker); outcomes in job order.
pub(super) fn execute_on_clones(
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

impl Learner {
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
    /// ([`Task::commanded_peaks`]), for simulated tasks that report them; a
    /// robot is never moved for this.
    pub fn kinematics(&self, theta: &DVector<f64>) -> Option<Kinematics> {
        let mut task = self.task.try_clone()?;
        let mut traj = self.policy.new_trajectory();
        self.policy.rollout_into(theta, &mut traj).ok()?;
        let out = task.execute(&traj, self.state.rollouts.len()).ok()?;
        task.commanded_peaks(&out.measurement)
    }
}
