//! `[task] type = "external"`: rollouts are executed by other software
//! (`psearch ask` writes the trajectory, `psearch tell` reads the rewards
//! back), so psearch itself never executes one.

use psearch_core::{BuildContext, Error, Outcome, Result, Task, TaskConfig, Trajectory};
use serde::{Deserialize, Serialize};

/// `[task] type = "external"`: no fields; the rollouts' executor is
/// whatever answers `psearch ask`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalConfig {}

#[typetag::serde(name = "external")]
impl TaskConfig for ExternalConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        Ok(Box::new(External))
    }
}

/// The task of an externally executed run: it refuses to execute a
/// rollout itself, naming the commands that do.
#[derive(Debug, Clone)]
pub struct External;

impl Task for External {
    fn execute(&mut self, _trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        Err(Error::Task(format!(
            "rollout {rollout}: this run's rollouts are executed outside psearch; use `psearch ask DIR` and `psearch tell DIR RESULT`"
        )))
    }
}
