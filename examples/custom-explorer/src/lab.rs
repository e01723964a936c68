//! The lab's other components: a task with its own report section and an
//! updater, registered beside the explorer with the same one call.

use psearch::nalgebra::DVector;
use psearch::{
    BuildContext, Error, Outcome, ReportSection, Result, Rewards, RunView, SectionBody, Task,
    TaskConfig, Trajectory, UpdateContext, Updater, UpdaterConfig, check,
};
use serde::{Deserialize, Serialize};

/// `[task] type = "via-point"`: pass through `position` at `time` (the
/// first dimension); the reward is exp(-(x(t) - position)^2 / width^2) at
/// the sample nearest `time`, 0 elsewhere.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViaPointConfig {
    /// When, in seconds from the start.
    pub time: f64,
    /// Where.
    pub position: f64,
    /// How far off still earns a reward (default 0.1).
    #[serde(default = "default_width")]
    pub width: f64,
}

fn default_width() -> f64 {
    0.1
}

impl ViaPointConfig {
    /// The sample the via-point is scored at, and its miss for `trajectory`.
    fn miss(&self, trajectory: &Trajectory) -> (usize, f64) {
        let steps = trajectory.steps();
        let at = ((self.time / trajectory.dt).round() as usize).clamp(1, steps) - 1;
        (at, trajectory.positions[(at, 0)] - self.position)
    }
}

#[typetag::serde(name = "via-point")]
impl TaskConfig for ViaPointConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        let duration = ctx.policy()?.duration();
        check::in_range("time", self.time, 0.0, duration)?;
        check::finite("position", self.position)?;
        check::positive("width", self.width)?;
        Ok(Box::new(ViaPoint(self.clone())))
    }

    /// The lab's own section of `psearch report`: the miss of the initial
    /// and the final mean, re-rolled out from the journal's theta.
    fn report_section(&self, run: &RunView<'_>) -> Result<Option<ReportSection>> {
        let policy = run.loaded.experiment.build_policy(&run.loaded.context)?;
        let mut rows = String::new();
        let initial = policy.initial_theta();
        let means = [
            ("initial mean", Some(initial.as_slice())),
            ("final mean", run.final_theta),
        ];
        for (label, theta) in means {
            if let Some(theta) = theta {
                let traj = policy.rollout(&DVector::from_column_slice(theta))?;
                let (_, miss) = self.miss(&traj);
                rows += &format!("<tr><th>{label}</th><td>{miss:+.4}</td></tr>\n");
            }
        }
        Ok(Some(ReportSection {
            heading: "Via-point miss".into(),
            body: SectionBody::Html(format!("<table>\n{rows}</table>")),
            style: None,
            script: None,
        }))
    }
}

/// The live task.
struct ViaPoint(ViaPointConfig);

impl Task for ViaPoint {
    fn execute(&mut self, trajectory: &Trajectory, _rollout: usize) -> Result<Outcome> {
        let (at, miss) = self.0.miss(trajectory);
        let mut rewards = vec![0.0; trajectory.steps()];
        rewards[at] = (-(miss / self.0.width).powi(2)).exp();
        Ok(Outcome::new(Rewards::Linear(rewards)))
    }

    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(ViaPoint(self.0.clone())))
    }
}

/// `[updater] type = "elitist"`: the new mean is the best rollout so far
/// (a (1+1)-style hill climber, for comparison).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElitistConfig {}

#[typetag::serde(name = "elitist")]
impl UpdaterConfig for ElitistConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Updater>> {
        Ok(Box::new(Elitist))
    }
}

/// The live updater.
struct Elitist;

impl Updater for Elitist {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<DVector<f64>> {
        let best = ctx
            .reused
            .first()
            .ok_or_else(|| Error::Protocol("elitist: no rollout to update from".into()))?;
        Ok(best.theta.clone())
    }
}
