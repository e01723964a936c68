//! The checked form of `[task] type = "iiwa"`: [`IiwaSettings`], the only
//! settings an [`IiwaTask`](super::IiwaTask) runs with.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use nalgebra::UnitQuaternion;
use psearch_core::BuildOptions;
use psearch_core::error::check;

use super::client::{Envelope, Timeouts};
use super::config::{
    IiwaTaskConfig, RewardConfig, ServoConfig, SourceKind, TimeoutsConfig, checked, finite3,
    in_open_closed, socket_addr,
};
use super::error::{IiwaError, Result};
use super::kinematics::{Chain, IkSettings, POSITION_LIMITS_DEG, joints_from_deg, rotation_rpy};
use super::plan::{Geometry, JointPlan, PlanReport, Refusal, SafetyLimits};

/// The validated settings: only these can run. Every field is private and
/// [`IiwaSettings::new`] is the only way to make one, so a task never sees
/// a value that skipped the checks.
#[derive(Debug, Clone)]
pub struct IiwaSettings {
    address: SocketAddr,
    period: f64,
    ptp_relative_velocity: f64,
    geometry: Geometry,
    limits: SafetyLimits,
    envelope: Envelope,
    timeouts: Timeouts,
    confirm_each_rollout: bool,
    realtime: bool,
    max_lateness: Duration,
    servo: ServoSettings,
    joint_log_dir: Option<PathBuf>,
    reward: ValidReward,
    last_plan: LastPlan,
}

/// The result of [`IiwaSettings::plan`].
type Planned = std::result::Result<(JointPlan, PlanReport), Refusal>;

/// The last trajectory [`IiwaSettings::plan`] planned, with its plan. The
/// loop asks for an exploration's limit usage and then executes the same
/// trajectory; planning (IK at every servo sample) is most of an offline
/// rollout's time, so the second call reuses the first one's plan.
#[derive(Debug, Default)]
struct LastPlan(Mutex<Option<(psearch_core::Trajectory, Planned)>>);

impl Clone for LastPlan {
    /// A copy starts empty (a cache, not a setting).
    fn clone(&self) -> Self {
        LastPlan::default()
    }
}

/// The checked `[task.servo]`: settle times and the watch on the measured
/// joints that tells a servo that stopped following (radians, durations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSettings {
    /// Wait after `startDirectServoJoints` before the first sample.
    pub start_settle: Duration,
    /// Wait after the last sample before `stopDirectServoJoints`.
    pub stop_settle: Duration,
    /// Largest |commanded - measured| of any joint before the rollout stops (rad).
    pub max_tracking_error: f64,
    /// Tracking error (rad) above which joints that stand still mean a stopped servo.
    pub stall_error: f64,
    /// How long joints may stand still behind the target.
    pub stall_time: Duration,
    /// SCHED_FIFO priority the servo thread asks for (0: none), 1-99.
    pub thread_priority: u8,
}

impl ServoSettings {
    /// Checks `[task.servo]`: settle times in [0, 5] s, the error bounds
    /// positive (at most 90 deg), the stall time in (0, 1] s.
    pub fn new(c: &ServoConfig) -> Result<Self> {
        let secs = |key: &str, v: f64| -> Result<Duration> {
            Ok(Duration::from_secs_f64(checked(check::in_range(
                key, v, 0.0, 5.0,
            ))?))
        };
        let deg = |key: &str, v: f64| -> Result<f64> {
            in_open_closed(key, v, 0.0, 90.0).map(f64::to_radians)
        };
        Ok(ServoSettings {
            start_settle: secs("servo.start_settle_s", c.start_settle_s)?,
            stop_settle: secs("servo.stop_settle_s", c.stop_settle_s)?,
            max_tracking_error: deg("servo.max_tracking_error_deg", c.max_tracking_error_deg)?,
            stall_error: deg("servo.stall_error_deg", c.stall_error_deg)?,
            stall_time: Duration::from_secs_f64(in_open_closed(
                "servo.stall_time_s",
                c.stall_time_s,
                0.0,
                1.0,
            )?),
            thread_priority: match c.thread_priority {
                p @ 0..=99 => p,
                p => {
                    return Err(IiwaError::config(
                        "servo.thread_priority",
                        format!("must be in [0, 99], got {p}"),
                    ));
                }
            },
        })
    }
}

/// The checked `[task.reward]`: addresses parsed, the folder resolved.
#[derive(Debug, Clone)]
pub struct ValidReward {
    source: SourceKind,
    listen: Option<SocketAddr>,
    announce: Option<SocketAddr>,
    dir: Option<PathBuf>,
    timeout: Duration,
    alpha: f64,
    success_distance_mm: f64,
    default_t_c_s: Option<f64>,
}

impl IiwaSettings {
    /// Checks every value of `config` without connecting to anything;
    /// errors name the key inside `[task]`. `options.assume_yes` (`--yes`)
    /// and `realtime = false` are allowed on loopback only; relative
    /// `joint_log_dir` and `reward.dir` resolve against `options.base_dir`.
    pub fn new(config: &IiwaTaskConfig, options: &BuildOptions) -> Result<Self> {
        let address = socket_addr("address", &config.address)?;
        let loopback = address.ip().is_loopback();
        if options.assume_yes && !loopback {
            return Err(IiwaError::config(
                "address",
                format!(
                    "--yes confirms motions unseen: allowed for the virtual robot on loopback only, not {address}"
                ),
            ));
        }
        if !config.realtime && !loopback {
            return Err(IiwaError::config(
                "realtime",
                format!(
                    "false streams faster than planned: allowed on loopback only, not {address}"
                ),
            ));
        }
        let period = checked(check::in_range(
            "servo_period_s",
            config.servo_period_s,
            0.001,
            0.05,
        ))?;
        let rel = in_open_closed(
            "ptp_relative_velocity",
            config.ptp_relative_velocity,
            0.0,
            0.5,
        )?;
        let geometry_parts = GeometryParts::check(config)?;
        let limits = SafetyLimits::new(&config.safety)?;
        let geometry = geometry_parts.finish(config)?;
        let timeouts = timeouts(&config.timeouts)?;
        let max_lateness = Duration::from_secs_f64(
            checked(check::positive("max_lateness_s", config.max_lateness_s))?.min(10.0),
        );
        let servo = ServoSettings::new(&config.servo)?;
        let reward = ValidReward::new(&config.reward, options)?;
        let envelope =
            Envelope::iiwa7(limits.position_margin(), limits.velocity_fraction(), period)?;
        Ok(IiwaSettings {
            address,
            period,
            ptp_relative_velocity: rel,
            geometry,
            limits,
            envelope,
            timeouts,
            confirm_each_rollout: config.confirm_each_rollout,
            realtime: config.realtime,
            max_lateness,
            servo,
            joint_log_dir: config.joint_log_dir.as_deref().map(|d| options.resolve(d)),
            reward,
            last_plan: LastPlan::default(),
        })
    }

    /// The KST server's address.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The servo period (s), in [0.001, 0.05].
    pub fn period(&self) -> f64 {
        self.period
    }

    /// KUKA's relative joint speed for the PTP move to the start, in (0, 0.5].
    pub fn ptp_relative_velocity(&self) -> f64 {
        self.ptp_relative_velocity
    }

    /// The mapping from the policy's x-z path to the arm.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// The limits the safety gate enforces.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Plans `traj` for the arm and gates the plan (no robot needed): what
    /// the iiwa task, and its offline stand-in, execute.
    /// Planning the trajectory planned last returns that plan again.
    pub fn plan(&self, traj: &psearch_core::Trajectory) -> Planned {
        // A poisoned lock only means a panic elsewhere mid-plan: plan afresh.
        let last = || self.last_plan.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((t, planned)) = last().as_ref()
            && t == traj
        {
            return planned.clone();
        }
        // Planned without the lock held, so tasks shared across threads do
        // not plan one at a time.
        let planned = self.plan_uncached(traj);
        *last() = Some((traj.clone(), planned.clone()));
        planned
    }

    fn plan_uncached(&self, traj: &psearch_core::Trajectory) -> Planned {
        let p = super::plan::plan(traj, &self.geometry, &self.limits, self.period())?;
        let report = super::plan::check(&p, &self.geometry.chain, &self.limits)?;
        Ok((p, report))
    }

    /// The client's wire guard: positions inside the limits less the
    /// margin, servo steps within the velocity share over one period.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// The connection's time-outs.
    pub fn timeouts(&self) -> Timeouts {
        self.timeouts
    }

    /// Whether the operator confirms every rollout, not only the first motion.
    pub fn confirm_each_rollout(&self) -> bool {
        self.confirm_each_rollout
    }

    /// Whether servo samples go out on the servo schedule (always, off loopback).
    pub fn realtime(&self) -> bool {
        self.realtime
    }

    /// How far a servo sample may fall behind its schedule before the rollout fails.
    pub fn max_lateness(&self) -> Duration {
        self.max_lateness
    }

    /// Settle times and the watch on the measured joints while servoing.
    pub fn servo(&self) -> &ServoSettings {
        &self.servo
    }

    /// Where each episode's commanded and measured joints go as CSV, if anywhere.
    pub fn joint_log_dir(&self) -> Option<&Path> {
        self.joint_log_dir.as_deref()
    }

    /// The checked reward measurement settings.
    pub fn reward(&self) -> &ValidReward {
        &self.reward
    }
}

/// The geometry's parts that need no safety limits, checked in the order
/// the keys are reported: tool, then origin.
struct GeometryParts {
    chain: Chain,
    origin: nalgebra::Vector3<f64>,
}

impl GeometryParts {
    fn check(config: &IiwaTaskConfig) -> Result<Self> {
        let tool = finite3("tool_offset_m", &config.tool_offset_m)?;
        if tool.norm() > 0.5 {
            return Err(IiwaError::config(
                "tool_offset_m",
                format!("{:.3} m is longer than 0.5 m", tool.norm()),
            ));
        }
        let origin = finite3("origin_m", &config.origin_m)?;
        Ok(GeometryParts {
            chain: Chain::new(tool),
            origin,
        })
    }

    /// The nominal posture (inside the limits less the margin, which the
    /// safety table has passed by now) and the tool orientation.
    fn finish(self, config: &IiwaTaskConfig) -> Result<Geometry> {
        let margin_deg = config.safety.position_margin_deg;
        for (i, &a) in config.nominal_posture_deg.iter().enumerate() {
            if !(a.is_finite() && a.abs() <= POSITION_LIMITS_DEG[i] - margin_deg) {
                return Err(IiwaError::config(
                    "nominal_posture_deg",
                    format!(
                        "A{} = {a} deg is outside the limit less the margin (+/-{} deg)",
                        i + 1,
                        POSITION_LIMITS_DEG[i] - margin_deg
                    ),
                ));
            }
        }
        let nominal = joints_from_deg(&config.nominal_posture_deg);
        let orientation: UnitQuaternion<f64> = match config.orientation_rpy_deg {
            Some(rpy) => {
                let r = finite3("orientation_rpy_deg", &rpy)?;
                rotation_rpy([r.x.to_radians(), r.y.to_radians(), r.z.to_radians()])
            }
            None => self.chain.flange(&nominal).rotation,
        };
        Ok(Geometry {
            chain: self.chain,
            origin: self.origin,
            orientation,
            nominal,
            ik: IkSettings::default(),
        })
    }
}

/// `[task.timeouts]`, each positive and capped (10 min to connect or reply,
/// an hour of PTP margin).
fn timeouts(t: &TimeoutsConfig) -> Result<Timeouts> {
    let secs = |key: &str, v: f64, cap: f64| -> Result<Duration> {
        Ok(Duration::from_secs_f64(
            checked(check::positive(key, v))?.min(cap),
        ))
    };
    Ok(Timeouts {
        connect: secs("timeouts.connect_s", t.connect_s, 600.0)?,
        reply: secs("timeouts.reply_s", t.reply_s, 600.0)?,
        ptp_margin: secs("timeouts.ptp_margin_s", t.ptp_margin_s, 3600.0)?,
    })
}

impl ValidReward {
    /// Checks `[task.reward]`: the addresses its source needs, a folder for
    /// `file` (resolved against `options.base_dir`), positive numbers.
    fn new(r: &RewardConfig, options: &BuildOptions) -> Result<Self> {
        let listen = match r.source {
            SourceKind::Udp => Some(socket_addr("reward.listen", &r.listen)?),
            _ => None,
        };
        let announce = match (&r.announce, r.source) {
            (Some(a), SourceKind::Udp) => Some(socket_addr("reward.announce", a)?),
            (Some(_), _) => {
                return Err(IiwaError::config(
                    "reward.announce",
                    "needs source = \"udp\"",
                ));
            }
            (None, _) => None,
        };
        if r.source == SourceKind::File && r.dir.is_none() {
            return Err(IiwaError::config(
                "reward.dir",
                "source = \"file\" needs the folder of the episode files",
            ));
        }
        if let Some(t) = r.default_t_c_s {
            checked(check::non_negative("reward.default_t_c_s", t))?;
        }
        Ok(ValidReward {
            source: r.source,
            listen,
            announce,
            dir: r.dir.as_deref().map(|d| options.resolve(d)),
            timeout: Duration::from_secs_f64(
                checked(check::positive("reward.timeout_s", r.timeout_s))?.min(3600.0),
            ),
            alpha: checked(check::positive("reward.alpha_per_mm2", r.alpha_per_mm2))?,
            success_distance_mm: checked(check::positive(
                "reward.success_distance_mm",
                r.success_distance_mm,
            ))?,
            default_t_c_s: r.default_t_c_s,
        })
    }

    /// Where measurements come from.
    pub fn source(&self) -> SourceKind {
        self.source
    }

    /// UDP: where measurements arrive (`None` for the other sources).
    pub fn listen(&self) -> Option<SocketAddr> {
        self.listen
    }

    /// UDP: where episode start and stop announcements go, if anywhere.
    pub fn announce(&self) -> Option<SocketAddr> {
        self.announce
    }

    /// File: the folder of `episode-<N>.json` (resolved against the config's folder).
    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// How long to wait for a measurement before asking the operator.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// alpha in r = exp(-alpha d^2), d in mm (1/mm^2).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// |d| at or below this (mm) is a catch when the tracker does not say.
    pub fn success_distance_mm(&self) -> f64 {
        self.success_distance_mm
    }

    /// t_c (s from servo start) for measurements without one; `None`: the
    /// last trajectory sample.
    pub fn default_t_c_s(&self) -> Option<f64> {
        self.default_t_c_s
    }
}
