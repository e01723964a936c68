//! The virtual iiwa's camera, played by the ball-in-cup simulation: it
//! simulates the ball on the cup path the virtual arm actually executed
//! (forward kinematics to the cup, including the servo's lag) and reports
//! ball and cup at t_c, as the tracker on the real setup would.
//!
//! Behind the `ball-in-cup-camera` feature, which adds the dependency on
//! psearch-tasks.

use nalgebra::Vector3;
use psearch_core::Result;
use psearch_core::config::LoadedExperiment;
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

use super::{Camera, ExecutedMotion, Observation, SimOptions};
use crate::iiwa::IiwaTaskConfig;

/// A [`Camera`] that runs the ball-in-cup simulation on the executed cup
/// path and reports where ball and cup were at t_c (base frame, mm).
pub struct BallInCupCamera {
    task: BallInCup,
    /// Base-frame point of the policy path's (0, 0): the task's `origin_m`.
    origin: Vector3<f64>,
    dt: f64,
}

impl BallInCupCamera {
    /// A camera with the ball-in-cup `physics`, for a path whose (0, 0) is
    /// `origin_m` in the base frame (m), resampled at the policy's `dt` (s).
    pub fn new(physics: &BallInCupConfig, origin_m: [f64; 3], dt: f64) -> Result<Self> {
        Ok(BallInCupCamera {
            task: BallInCup::new(physics)?,
            origin: Vector3::from(origin_m),
            dt,
        })
    }
}

impl Camera for BallInCupCamera {
    fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation> {
        let trajectory = motion.to_trajectory(self.origin, self.dt)?;
        let m = self.task.evaluate(&trajectory).ok()?;
        let o = self.origin * 1000.0;
        let base = |p: [f64; 2]| [p[0] * 1000.0 + o.x, o.y, p[1] * 1000.0 + o.z];
        Some(Observation {
            t_c_s: m.t_c,
            ball_mm: base(m.ball_at_tc),
            cup_mm: base(m.cup_at_tc),
            caught: Some(m.caught),
        })
    }
}

/// The virtual camera of an iiwa experiment: the ball-in-cup simulation
/// in the experiment's frame, at its policy's `dt`.
pub fn camera_for(loaded: &LoadedExperiment) -> Result<BallInCupCamera> {
    let task = IiwaTaskConfig::from_experiment(loaded)?;
    let policy = loaded.experiment.build_policy(&loaded.context)?;
    // Scored as the shipped Fig. 7 configs score: a ball that hits the rim
    // is missed there (t_c is "the moment the cup catches or misses the
    // ball"). With the literal rim-height crossing a near miss bounces off
    // the rim and reads about -59 mm wherever it hit, a plateau the learner
    // sat on for 70 rollouts after catching at rollout 3.
    let physics = BallInCupConfig {
        score_at_rim_contact: true,
        ..BallInCupConfig::default()
    };
    BallInCupCamera::new(&physics, task.origin_m, policy.dt())
}

/// The virtual robot set up for an iiwa experiment: its tool and nominal
/// posture, and its ball-in-cup camera ([`camera_for`]).
pub fn sim_options_for(loaded: &LoadedExperiment) -> Result<SimOptions> {
    let task = IiwaTaskConfig::from_experiment(loaded)?;
    let mut options = SimOptions::for_task(&task);
    options.camera = Some(Box::new(camera_for(loaded)?));
    Ok(options)
}
