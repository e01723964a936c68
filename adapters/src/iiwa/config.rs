//! `[task] type = "iiwa"`: the config table, its defaults and its checks.
//!
//! ```toml
//! [task]
//! type = "iiwa"
//! address = "172.31.1.147:30001"      # the KST server on the Sunrise cabinet
//! servo_period_s = 0.005
//! ptp_relative_velocity = 0.1
//! tool_offset_m = [0.0, 0.0, 0.161]    # tool point (cup) in the flange frame
//! origin_m = [0.0, 0.0, 0.0]           # base-frame point of the path's (0, 0)
//! nominal_posture_deg = [0, -10, 0, -90, 0, -80, 0]
//! [task.safety]
//! velocity_fraction = 0.5
//! [task.reward]
//! source = "udp"
//! listen = "0.0.0.0:30003"
//! ```

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::client::{Envelope, Timeouts};
use super::error::{IiwaError, Result};
use super::kinematics::{
    Chain, DOF, IkSettings, POSITION_LIMITS_DEG, joints_from_deg, rotation_rpy,
};
use super::plan::{Geometry, SafetyLimits};

/// The robot's default address (KST's documented default).
pub const DEFAULT_ADDRESS: &str = "172.31.1.147:30001";
/// A posture in front of the robot with the flange (and cup) upright.
pub const DEFAULT_NOMINAL_POSTURE_DEG: [f64; DOF] = [0.0, -10.0, 0.0, -90.0, 0.0, -80.0, 0.0];
/// Pneumatic media flange (61 mm) plus a 100 mm cup holder: measure yours.
pub const DEFAULT_TOOL_OFFSET_M: [f64; 3] = [0.0, 0.0, 0.161];

fn d_address() -> String {
    DEFAULT_ADDRESS.into()
}
fn d_period() -> f64 {
    0.005
}
fn d_rel_vel() -> f64 {
    0.1
}
fn d_tool() -> [f64; 3] {
    DEFAULT_TOOL_OFFSET_M
}
fn d_nominal() -> [f64; DOF] {
    DEFAULT_NOMINAL_POSTURE_DEG
}
fn d_true() -> bool {
    true
}
fn d_lateness() -> f64 {
    0.05
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeoutsConfig {
    #[serde(default = "TimeoutsConfig::d_connect")]
    pub connect_s: f64,
    /// Every ordinary reply, each servo sample included.
    #[serde(default = "TimeoutsConfig::d_reply")]
    pub reply_s: f64,
    /// How much longer than planned a PTP move may take.
    #[serde(default = "TimeoutsConfig::d_ptp")]
    pub ptp_margin_s: f64,
}

impl TimeoutsConfig {
    fn d_connect() -> f64 {
        5.0
    }
    fn d_reply() -> f64 {
        0.5
    }
    fn d_ptp() -> f64 {
        10.0
    }
}

impl Default for TimeoutsConfig {
    fn default() -> Self {
        TimeoutsConfig {
            connect_s: Self::d_connect(),
            reply_s: Self::d_reply(),
            ptp_margin_s: Self::d_ptp(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    #[serde(default = "SafetyConfig::d_margin")]
    pub position_margin_deg: f64,
    #[serde(default = "SafetyConfig::d_half")]
    pub velocity_fraction: f64,
    #[serde(default = "SafetyConfig::d_acc")]
    pub acceleration_limit_rad_s2: f64,
    #[serde(default = "SafetyConfig::d_half")]
    pub acceleration_fraction: f64,
    #[serde(default = "SafetyConfig::d_ik_mm")]
    pub ik_position_tolerance_mm: f64,
    #[serde(default = "SafetyConfig::d_ik_deg")]
    pub ik_orientation_tolerance_deg: f64,
    #[serde(default = "SafetyConfig::d_min")]
    pub workspace_min_m: [f64; 3],
    #[serde(default = "SafetyConfig::d_max")]
    pub workspace_max_m: [f64; 3],
}

impl SafetyConfig {
    fn d_margin() -> f64 {
        5.0
    }
    fn d_half() -> f64 {
        0.5
    }
    fn d_acc() -> f64 {
        10.0
    }
    fn d_ik_mm() -> f64 {
        0.1
    }
    fn d_ik_deg() -> f64 {
        0.1
    }
    fn d_min() -> [f64; 3] {
        [-0.3, -0.6, 0.15]
    }
    fn d_max() -> [f64; 3] {
        [1.0, 0.6, 1.6]
    }
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            position_margin_deg: Self::d_margin(),
            velocity_fraction: Self::d_half(),
            acceleration_limit_rad_s2: Self::d_acc(),
            acceleration_fraction: Self::d_half(),
            ik_position_tolerance_mm: Self::d_ik_mm(),
            ik_orientation_tolerance_deg: Self::d_ik_deg(),
            workspace_min_m: Self::d_min(),
            workspace_max_m: Self::d_max(),
        }
    }
}

/// Where the reward measurement comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    Udp,
    File,
    Manual,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    #[serde(default = "RewardConfig::d_source")]
    pub source: SourceKind,
    /// UDP: where measurements arrive.
    #[serde(default = "RewardConfig::d_listen")]
    pub listen: String,
    /// UDP: where episode start/stop announcements go (the tracker).
    #[serde(default)]
    pub announce: Option<String>,
    /// File: the folder of `episode-<N>.json`.
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// How long to wait for a measurement before asking the operator.
    #[serde(default = "RewardConfig::d_timeout")]
    pub timeout_s: f64,
    /// r = exp(-alpha d^2), d in mm.
    #[serde(default = "RewardConfig::d_alpha")]
    pub alpha_per_mm2: f64,
    /// |d| at or below this counts as a catch when the tracker does not say.
    #[serde(default = "RewardConfig::d_success")]
    pub success_distance_mm: f64,
    /// t_c when the measurement has none (s from servo start); default: the
    /// last trajectory sample.
    #[serde(default)]
    pub default_t_c_s: Option<f64>,
}

impl RewardConfig {
    fn d_source() -> SourceKind {
        SourceKind::Udp
    }
    fn d_listen() -> String {
        "0.0.0.0:30003".into()
    }
    fn d_timeout() -> f64 {
        20.0
    }
    fn d_alpha() -> f64 {
        0.01
    }
    fn d_success() -> f64 {
        15.0
    }
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            source: Self::d_source(),
            listen: Self::d_listen(),
            announce: None,
            dir: None,
            timeout_s: Self::d_timeout(),
            alpha_per_mm2: Self::d_alpha(),
            success_distance_mm: Self::d_success(),
            default_t_c_s: None,
        }
    }
}

/// The `[task]` table of `type = "iiwa"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IiwaTaskConfig {
    /// host:port of the KST server.
    #[serde(default = "d_address")]
    pub address: String,
    #[serde(default = "d_period")]
    pub servo_period_s: f64,
    /// Relative speed of the PTP move to the start, (0, 0.5].
    #[serde(default = "d_rel_vel")]
    pub ptp_relative_velocity: f64,
    #[serde(default = "d_tool")]
    pub tool_offset_m: [f64; 3],
    #[serde(default)]
    pub origin_m: [f64; 3],
    #[serde(default = "d_nominal")]
    pub nominal_posture_deg: [f64; DOF],
    /// The constant tool orientation (roll, pitch, yaw in deg); default: the
    /// flange orientation at the nominal posture.
    #[serde(default)]
    pub orientation_rpy_deg: Option<[f64; 3]>,
    /// Ask before every rollout, not only before the first motion.
    #[serde(default)]
    pub confirm_each_rollout: bool,
    /// Send servo samples at the servo period. `false` (as fast as the robot
    /// acknowledges) is allowed on loopback only: for tests of the virtual robot.
    #[serde(default = "d_true")]
    pub realtime: bool,
    /// A servo sample later than this behind its schedule fails the rollout.
    #[serde(default = "d_lateness")]
    pub max_lateness_s: f64,
    /// Commanded and measured joints of every episode as CSV.
    #[serde(default)]
    pub joint_log_dir: Option<PathBuf>,
    #[serde(default)]
    pub timeouts: TimeoutsConfig,
    #[serde(default)]
    pub safety: SafetyConfig,
    #[serde(default)]
    pub reward: RewardConfig,
}

impl Default for IiwaTaskConfig {
    fn default() -> Self {
        IiwaTaskConfig {
            address: d_address(),
            servo_period_s: d_period(),
            ptp_relative_velocity: d_rel_vel(),
            tool_offset_m: d_tool(),
            origin_m: [0.0; 3],
            nominal_posture_deg: d_nominal(),
            orientation_rpy_deg: None,
            confirm_each_rollout: false,
            realtime: true,
            max_lateness_s: d_lateness(),
            joint_log_dir: None,
            timeouts: TimeoutsConfig::default(),
            safety: SafetyConfig::default(),
            reward: RewardConfig::default(),
        }
    }
}

/// The validated settings: only these can run.
#[derive(Debug, Clone)]
pub struct IiwaSettings {
    pub address: SocketAddr,
    pub period: f64,
    pub ptp_relative_velocity: f64,
    pub geometry: Geometry,
    pub limits: SafetyLimits,
    pub envelope: Envelope,
    pub timeouts: Timeouts,
    pub confirm_each_rollout: bool,
    pub realtime: bool,
    pub max_lateness: Duration,
    pub joint_log_dir: Option<PathBuf>,
    pub reward: ValidReward,
}

#[derive(Debug, Clone)]
pub struct ValidReward {
    pub source: SourceKind,
    pub listen: Option<SocketAddr>,
    pub announce: Option<SocketAddr>,
    pub dir: Option<PathBuf>,
    pub timeout: Duration,
    pub alpha: f64,
    pub success_distance_mm: f64,
    pub default_t_c_s: Option<f64>,
}

fn positive(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(IiwaError::config(
            key,
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

fn fraction(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(IiwaError::config(
            key,
            format!("must be in (0, 1], got {v}"),
        ))
    }
}

fn finite3(key: &str, v: [f64; 3]) -> Result<Vector3<f64>> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::from(v))
    } else {
        Err(IiwaError::config(key, format!("must be finite, got {v:?}")))
    }
}

/// An IP:port literal (no name look-ups).
fn socket_addr(key: &str, s: &str) -> Result<SocketAddr> {
    s.trim().parse().map_err(|_| {
        IiwaError::config(
            key,
            format!("{s:?} is not an IP:port address such as 127.0.0.1:30001"),
        )
    })
}

impl IiwaTaskConfig {
    /// Checks every value; errors name the key inside `[task]`.
    pub fn validate(&self, assume_yes: bool) -> Result<IiwaSettings> {
        let address = socket_addr("address", &self.address)?;
        let loopback = address.ip().is_loopback();
        if assume_yes && !loopback {
            return Err(IiwaError::config(
                "address",
                format!(
                    "--yes confirms motions unseen: allowed for the virtual robot on loopback only, not {address}"
                ),
            ));
        }
        if !self.realtime && !loopback {
            return Err(IiwaError::config(
                "realtime",
                format!(
                    "false streams faster than planned: allowed on loopback only, not {address}"
                ),
            ));
        }
        let period = self.servo_period_s;
        if !(period.is_finite() && (0.001..=0.05).contains(&period)) {
            return Err(IiwaError::config(
                "servo_period_s",
                format!("must be in [0.001, 0.05] s, got {period}"),
            ));
        }
        let rel = self.ptp_relative_velocity;
        if !(rel.is_finite() && rel > 0.0 && rel <= 0.5) {
            return Err(IiwaError::config(
                "ptp_relative_velocity",
                format!("must be in (0, 0.5], got {rel}"),
            ));
        }
        let tool = finite3("tool_offset_m", self.tool_offset_m)?;
        if tool.norm() > 0.5 {
            return Err(IiwaError::config(
                "tool_offset_m",
                format!("{:.3} m is longer than 0.5 m", tool.norm()),
            ));
        }
        let origin = finite3("origin_m", self.origin_m)?;
        let s = &self.safety;
        let margin_deg = s.position_margin_deg;
        if !(margin_deg.is_finite() && (0.5..=30.0).contains(&margin_deg)) {
            return Err(IiwaError::config(
                "safety.position_margin_deg",
                format!("must be in [0.5, 30] deg, got {margin_deg}"),
            ));
        }
        let lo = finite3("safety.workspace_min_m", s.workspace_min_m)?;
        let hi = finite3("safety.workspace_max_m", s.workspace_max_m)?;
        if (0..3).any(|i| lo[i] >= hi[i]) {
            return Err(IiwaError::config(
                "safety.workspace_max_m",
                format!(
                    "must exceed workspace_min_m in x, y and z: {:?} vs {:?}",
                    s.workspace_max_m, s.workspace_min_m
                ),
            ));
        }
        let limits = SafetyLimits {
            position_margin: margin_deg.to_radians(),
            velocity_fraction: fraction("safety.velocity_fraction", s.velocity_fraction)?,
            acceleration_limit: positive(
                "safety.acceleration_limit_rad_s2",
                s.acceleration_limit_rad_s2,
            )?,
            acceleration_fraction: fraction(
                "safety.acceleration_fraction",
                s.acceleration_fraction,
            )?,
            ik_position_tolerance: positive(
                "safety.ik_position_tolerance_mm",
                s.ik_position_tolerance_mm,
            )? * 1e-3,
            ik_orientation_tolerance: positive(
                "safety.ik_orientation_tolerance_deg",
                s.ik_orientation_tolerance_deg,
            )?
            .to_radians(),
            workspace_min: lo,
            workspace_max: hi,
        };
        for (i, &a) in self.nominal_posture_deg.iter().enumerate() {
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
        let nominal = joints_from_deg(&self.nominal_posture_deg);
        let chain = Chain::new(tool);
        let orientation = match self.orientation_rpy_deg {
            Some(rpy) => {
                let r = finite3("orientation_rpy_deg", rpy)?;
                rotation_rpy([r.x.to_radians(), r.y.to_radians(), r.z.to_radians()])
            }
            None => chain.flange(&nominal).rotation,
        };
        let orientation: UnitQuaternion<f64> = orientation;
        let t = &self.timeouts;
        let timeouts = Timeouts {
            connect: Duration::from_secs_f64(
                positive("timeouts.connect_s", t.connect_s)?.min(600.0),
            ),
            reply: Duration::from_secs_f64(positive("timeouts.reply_s", t.reply_s)?.min(600.0)),
            ptp_margin: Duration::from_secs_f64(
                positive("timeouts.ptp_margin_s", t.ptp_margin_s)?.min(3600.0),
            ),
        };
        let max_lateness =
            Duration::from_secs_f64(positive("max_lateness_s", self.max_lateness_s)?.min(10.0));
        let r = &self.reward;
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
        if let Some(t) = r.default_t_c_s
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(IiwaError::config(
                "reward.default_t_c_s",
                format!("must be a time >= 0, got {t}"),
            ));
        }
        let reward = ValidReward {
            source: r.source,
            listen,
            announce,
            dir: r.dir.clone(),
            timeout: Duration::from_secs_f64(
                positive("reward.timeout_s", r.timeout_s)?.min(3600.0),
            ),
            alpha: positive("reward.alpha_per_mm2", r.alpha_per_mm2)?,
            success_distance_mm: positive("reward.success_distance_mm", r.success_distance_mm)?,
            default_t_c_s: r.default_t_c_s,
        };
        let envelope = Envelope::iiwa7(limits.position_margin, limits.velocity_fraction, period);
        Ok(IiwaSettings {
            address,
            period,
            ptp_relative_velocity: rel,
            geometry: Geometry {
                chain,
                origin,
                orientation,
                nominal,
                ik: IkSettings::default(),
            },
            limits,
            envelope,
            timeouts,
            confirm_each_rollout: self.confirm_each_rollout,
            realtime: self.realtime,
            max_lateness,
            joint_log_dir: self.joint_log_dir.clone(),
            reward,
        })
    }
}
