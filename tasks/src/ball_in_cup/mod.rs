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
//!
//! # Modules, and which way they depend
//!
//! Dependencies run one way (`a -> b`: `a` uses `b`; a module uses only
//! modules to its right, never one to its left):
//!
//! ```text
//! render -> BallInCup (this module) -> score -> sim -> tracking -> params
//! ```
//!
//! [`params`] (the config, its checked form and the default alpha) uses no
//! other module here; [`tracking`] (the robot's reference and control
//! loop) uses `params`; [`sim`] (the integrator) uses both; [`score`] (d,
//! t_c and the reward, with the configured alpha) uses `params` and `sim`'s
//! summary; the task ([`BallInCup`]) puts them together; [`render`] writes
//! what the task recorded as a table and, with the `render` feature, as
//! pictures.

pub mod params;
pub mod render;
pub mod score;
pub mod sim;
pub mod tracking;

use psearch_core::config::{BuildContext, TaskConfig};
use psearch_core::{Error, Outcome, Result, Task, Trajectory};

pub use params::{ALPHA, BallInCupConfig, MAX_DURATION, Params, SwingDirection};
pub use score::{Measurement, ScoredBy, log_reward, measure};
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

    /// The first rollout and the final mean, animated (re-simulated).
    fn report_section(
        &self,
        run: &psearch_core::report::RunView<'_>,
    ) -> Result<Option<psearch_core::report::ReportSection>> {
        render::report_section(run)
    }

    /// Builds the task and simulates the initial movement once (about a
    /// millisecond, no side effects): sizes that each pass their own check
    /// (a string of 1e308 m) can still make the simulation overflow, and
    /// that is a config error, not a failed run later.
    fn validate(&self, ctx: &BuildContext<'_>) -> Result<()> {
        let mut task = self.build(ctx)?;
        let policy = ctx.policy()?;
        let initial = policy.rollout(&policy.initial_theta())?;
        match task.execute(&initial, 0) {
            Err(Error::Task(why)) => Err(Error::Config(format!(
                "[task]: simulating the initial movement failed ({why}): a size of [task] is out of range"
            ))),
            other => other.map(drop),
        }
    }
}

/// The live task: the simulator for checked parameters. It scores every
/// rollout with the configured `reward_alpha`, whether through
/// [`Task::execute`], [`BallInCup::evaluate`] or [`BallInCup::record`].
#[derive(Debug, Clone)]
pub struct BallInCup {
    sim: Simulator,
}

impl BallInCup {
    /// Checks `config` and sets up its simulation.
    pub fn new(config: &BallInCupConfig) -> Result<Self> {
        Ok(BallInCup {
            sim: Simulator::new(Params::new(config)?),
        })
    }

    /// The simulator (for other start states and observers).
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The checked parameters.
    pub fn params(&self) -> &Params {
        self.sim.params()
    }

    /// Simulates and scores one trajectory.
    pub fn evaluate(&self, trajectory: &Trajectory) -> Result<Measurement> {
        let summary = self.sim.simulate(trajectory)?;
        Ok(measure(
            &summary,
            self.params(),
            trajectory.steps(),
            trajectory.dt,
        ))
    }

    /// Simulates one trajectory and returns its score with the full time
    /// series (commanded and executed cup, ball, string state, events).
    pub fn record(&self, trajectory: &Trajectory) -> Result<(Measurement, Recording)> {
        let (summary, rec) = self.sim.simulate_recorded(trajectory, BallStart::Hanging)?;
        let m = measure(&summary, self.params(), trajectory.steps(), trajectory.dt);
        Ok((m, rec))
    }
}

impl Task for BallInCup {
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        let m = self.evaluate(trajectory).map_err(|e| match e {
            Error::Task(msg) => Error::Task(format!("rollout {rollout}: {msg}")),
            other => other,
        })?;
        Ok(score::outcome(
            &m,
            trajectory.steps(),
            self.params().config().refuse_over_limits,
        ))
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
        let m = m.with_alpha(self.params().reward_alpha());
        Ok(score::outcome(
            &m,
            steps,
            self.params().config().refuse_over_limits,
        ))
    }

    /// Its measurement's `limits_hit`.
    fn limits_hit(&self, measurement: &psearch_core::serde_json::Value) -> Option<bool> {
        measurement.get("limits_hit")?.as_bool()
    }

    /// Its measurement's `peak_commanded_speed` and `peak_commanded_acceleration`.
    fn commanded_peaks(
        &self,
        measurement: &psearch_core::serde_json::Value,
    ) -> Option<psearch_core::Kinematics> {
        let get = |key: &str| measurement.get(key)?.as_f64();
        Some(psearch_core::Kinematics {
            peak_speed: get("peak_commanded_speed")?,
            peak_acceleration: get("peak_commanded_acceleration")?,
        })
    }

    /// The commanded reference's peak speed and acceleration over
    /// `max_velocity` and `max_acceleration`, whichever is larger (no
    /// physics is simulated).
    fn limit_usage(&self, trajectory: &Trajectory) -> Result<Option<f64>> {
        let c = self.params().config();
        let (v, a) = tracking::Reference::new(trajectory)?.peaks(c.control_period);
        Ok(Some((v / c.max_velocity).max(a / c.max_acceleration)))
    }

    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(self.clone()))
    }
}
