//! Ball-in-cup (the paper's Section IV-B) as a planar physics simulation.
//!
//! The policy's trajectory (2 dimensions: x and z of the cup's rim centre,
//! metres; gravity along -z) is sent to a model of the robot: a PD tracking
//! loop with feed-forward and Cartesian speed and acceleration limits, so a
//! jerky exploration sample is executed with a lag, as on the real robot.
//! The cup carries a ball on a string tied beneath its bottom; the string is
//! inextensible when taut and slack otherwise; the ball bounces off the
//! cup's walls, rim and bottom and can come to rest inside. See [`sim`] for
//! the integrator and events, [`score`] for the reward and the rule for a
//! ball that never comes down.
//!
//! ```toml
//! [task]
//! type = "ball-in-cup"
//! cup_depth = 0.08        # every field is optional; see BallInCupConfig
//! ```

pub mod params;
pub mod score;
pub mod sim;
pub mod tracking;

use psearch_core::config::{BuildContext, TaskConfig};
use psearch_core::{Error, Outcome, Result, Task, Trajectory};

pub use params::{BallInCupConfig, Params, SwingDirection};
pub use score::{ALPHA, Measurement, ScoredBy, log_reward, measure};
pub use sim::{BallStart, Event, EventKind, Recording, Sample, Simulator, Summary};

#[typetag::serde(name = "ball-in-cup")]
impl TaskConfig for BallInCupConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        let policy = ctx.policy()?;
        if policy.dims() != 2 {
            return Err(Error::Dimension {
                what: "ball-in-cup policy dimensions (x, z)".into(),
                expected: 2,
                got: policy.dims(),
            });
        }
        Ok(Box::new(BallInCup::new(self)?))
    }
}

/// The live task.
#[derive(Debug, Clone)]
pub struct BallInCup {
    sim: Simulator,
    alpha: f64,
}

impl BallInCup {
    pub fn new(config: &BallInCupConfig) -> Result<Self> {
        Ok(BallInCup {
            alpha: config.reward_alpha,
            sim: Simulator::new(config.validate()?),
        })
    }

    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// Simulates and scores one trajectory.
    pub fn evaluate(&self, trajectory: &Trajectory) -> Result<Measurement> {
        let summary = self.sim.simulate(trajectory)?;
        Ok(measure(
            &summary,
            self.sim.params().config.swing_direction,
            trajectory.steps(),
            trajectory.dt,
        ))
    }

    /// Simulates one trajectory and returns its score with the full time
    /// series (commanded and executed cup, ball, string state, events).
    pub fn record(&self, trajectory: &Trajectory) -> Result<(Measurement, Recording)> {
        let (summary, rec) = self.sim.simulate_recorded(trajectory, BallStart::Hanging)?;
        let m = measure(
            &summary,
            self.sim.params().config.swing_direction,
            trajectory.steps(),
            trajectory.dt,
        );
        Ok((m, rec))
    }
}

impl BallInCup {
    /// The outcome of a measurement under this task's alpha:
    /// log r = -alpha d^2 at the reward sample.
    fn outcome(&self, m: Measurement, steps: usize) -> Outcome {
        let m = Measurement {
            log_reward: -self.alpha * m.d_mm * m.d_mm,
            ..m
        };
        score::outcome(&m, steps)
    }
}

impl Task for BallInCup {
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        let m = self.evaluate(trajectory).map_err(|e| match e {
            Error::Task(msg) => Error::Task(format!("rollout {rollout}: {msg}")),
            other => other,
        })?;
        Ok(self.outcome(m, trajectory.steps()))
    }

    /// Rewards from a stored measurement (its d_mm, reward sample and
    /// catch), with this task's alpha.
    fn score(
        &self,
        measurement: &psearch_core::serde_json::Value,
        steps: usize,
    ) -> Result<Outcome> {
        let m: Measurement = psearch_core::serde_json::from_value(measurement.clone())
            .map_err(|e| Error::Task(format!("not a ball-in-cup measurement: {e}")))?;
        if !m.d_mm.is_finite() {
            return Err(Error::Task(format!("measurement with d_mm = {}", m.d_mm)));
        }
        Ok(self.outcome(m, steps))
    }

    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(self.clone()))
    }
}
