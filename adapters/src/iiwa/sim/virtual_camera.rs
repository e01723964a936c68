//! The virtual iiwa's camera, played by the ball-in-cup simulation: it
//! simulates the ball on the cup path the virtual arm actually executed
//! (forward kinematics to the cup, including the servo's lag) and reports
//! ball and cup at t_c, as the tracker on the real setup would.
//!
//! [`OfflineVirtualIiwa`] is the same virtual arm and camera as a task in
//! process, without the socket or real time: for screening a config's
//! learning over many seeds before running it against `psearch iiwa-sim`.
//!
//! Behind the `ball-in-cup-camera` feature, which adds the dependency on
//! psearch-tasks.

use nalgebra::Vector3;
use psearch_core::config::LoadedExperiment;
use psearch_core::serde_json::json;
use psearch_core::{Outcome, Result, Rewards, Task, Trajectory};
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

use super::{Camera, ExecutedMotion, Observation, ServoStep, SimOptions};
use crate::iiwa::reward::Measurement;
use crate::iiwa::task::{failed, rewards_for};
use crate::iiwa::{IiwaSettings, IiwaTaskConfig};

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

/// An iiwa ball-in-cup experiment's task played offline: each trajectory
/// is planned and gated as [`crate::iiwa::IiwaTask`] plans it, followed as
/// the virtual arm's servo follows it ([`ExecutedMotion::followed`] with
/// KST's step behind `psearch iiwa-sim`'s lag), seen by the experiment's
/// virtual camera ([`camera_for`]) and rewarded as the task rewards a
/// measurement. A refused plan is a failed rollout, as on the robot.
///
/// What the real-time run adds is left out: the PTP to the start (the
/// servo starts exactly there), the settle times, the send jitter. The
/// default-gate experiment's initial mean misses by -83.9 mm here and by
/// -83.8 mm through `psearch iiwa-sim`; learning runs diverge seed by seed
/// (a near-rim miss is sensitive to a millimetre), so compare rates over
/// seeds, not single runs.
pub struct OfflineVirtualIiwa {
    settings: IiwaSettings,
    camera: BallInCupCamera,
    servo_time_constant_s: f64,
}

impl OfflineVirtualIiwa {
    /// The offline task for an iiwa experiment (its `[task]` table).
    pub fn for_experiment(loaded: &LoadedExperiment) -> Result<Self> {
        let config = IiwaTaskConfig::from_experiment(loaded)?;
        Ok(OfflineVirtualIiwa {
            settings: IiwaSettings::new(&config, &loaded.context)?,
            camera: camera_for(loaded)?,
            servo_time_constant_s: SimOptions::default().servo_time_constant_s,
        })
    }
}

impl Task for OfflineVirtualIiwa {
    /// The measurement holds `status` ("ok", "refused" or
    /// "no-measurement"), and for "ok" `d_mm`, `t_c_s` and `caught`.
    fn execute(&mut self, traj: &Trajectory, _rollout: usize) -> Result<Outcome> {
        let steps = traj.steps();
        let p = match self.settings.plan(traj) {
            Ok((p, _)) => p,
            Err(e) => {
                return Ok(failed(
                    steps,
                    json!({"status": "refused", "reason": e.to_string()}),
                ));
            }
        };
        let chain = &self.settings.geometry().chain;
        let motion =
            ExecutedMotion::followed(&p, chain, &ServoStep::KST, self.servo_time_constant_s);
        let Some(o) = self.camera.observe(&motion) else {
            return Ok(failed(steps, json!({"status": "no-measurement"})));
        };
        let m = Measurement {
            episode: 0,
            t_c_s: Some(o.t_c_s),
            d_mm: None,
            ball_mm: Some(o.ball_mm),
            cup_mm: Some(o.cup_mm),
            caught: o.caught,
        };
        let d = m.distance_mm().map_err(psearch_core::Error::Task)?;
        let r = self.settings.reward();
        let (rewards, _) = rewards_for(d, o.t_c_s, r.alpha(), steps, traj.dt);
        let caught = o.caught.unwrap_or(d.abs() <= r.success_distance_mm());
        Ok(Outcome {
            rewards: Rewards::Log(rewards),
            success: Some(caught),
            measurement: json!({"status": "ok", "d_mm": d, "t_c_s": o.t_c_s, "caught": caught}),
        })
    }

    /// As [`crate::iiwa::IiwaTask`]'s: the gate's allowance used, +inf for a
    /// refused plan.
    fn limit_usage(&self, traj: &Trajectory) -> Result<Option<f64>> {
        Ok(Some(match self.settings.plan(traj) {
            Ok((_, report)) => report.limit_usage(self.settings.limits()),
            Err(_) => f64::INFINITY,
        }))
    }
}
