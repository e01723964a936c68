//! The safety gate every plan passes before anything moves: joint limits
//! less a margin, velocity and acceleration under their shares of the
//! limits, and a workspace box for elbow, flange and tool; the same box
//! along a PTP move to the start.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{JointPlan, Refusal, refuse};
use crate::iiwa::config::{SafetyConfig, checked, finite3, in_open_closed};
use crate::iiwa::error::{IiwaError, Result as IiwaResult};
use crate::iiwa::kinematics::{Chain, DOF, Joints, position_limits, velocity_limits};
use psearch_core::error::check;

/// The limits the gate enforces, in SI units (rad, rad/s^2, m). Only
/// [`SafetyLimits::new`] (or `TryFrom<SafetyConfig>`, which deserializing
/// goes through) makes one, so every instance passed the checks of
/// `[task.safety]`.
///
/// ```
/// use psearch_adapters::iiwa::config::SafetyConfig;
/// use psearch_adapters::iiwa::plan::SafetyLimits;
///
/// let limits = SafetyLimits::new(&SafetyConfig::default()).unwrap();
/// assert_eq!(limits.velocity_fraction(), 0.5);
///
/// // Out of range: refused, and the error names the key inside `[task]`.
/// let raw = SafetyConfig { velocity_fraction: 1.5, ..SafetyConfig::default() };
/// let e = SafetyLimits::new(&raw).unwrap_err();
/// assert_eq!(e.to_string(), "safety.velocity_fraction: must be in (0, 1], got 1.5");
///
/// // Deserializing checks too.
/// let e = serde_json::from_str::<SafetyLimits>(r#"{"position_margin_deg": 0.0}"#).unwrap_err();
/// assert!(e.to_string().starts_with("safety.position_margin_deg:"), "{e}");
/// ```
///
/// The fields are private: outside this crate a struct literal does not
/// compile ...
///
/// ```compile_fail,E0451
/// use psearch_adapters::iiwa::plan::SafetyLimits;
/// use nalgebra::Vector3;
///
/// let unchecked = SafetyLimits {
///     position_margin: 0.0,
///     velocity_fraction: 2.0,
///     acceleration_limit: 1e9,
///     acceleration_fraction: 1.0,
///     ik_position_tolerance: 1.0,
///     ik_orientation_tolerance: 1.0,
///     workspace_min: Vector3::repeat(-1e9),
///     workspace_max: Vector3::repeat(1e9),
/// };
/// ```
///
/// ... and neither does loosening checked limits afterwards:
///
/// ```compile_fail,E0616
/// use psearch_adapters::iiwa::config::SafetyConfig;
/// use psearch_adapters::iiwa::plan::SafetyLimits;
///
/// let mut limits = SafetyLimits::new(&SafetyConfig::default()).unwrap();
/// limits.velocity_fraction = 2.0;
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "SafetyConfig")]
pub struct SafetyLimits {
    /// Joint positions stay this far inside the limits (rad).
    position_margin: f64,
    /// Share of the velocity limits allowed.
    velocity_fraction: f64,
    /// Joint acceleration limit (rad/s^2; KUKA publishes none).
    acceleration_limit: f64,
    /// Share of the acceleration limit allowed.
    acceleration_fraction: f64,
    /// Largest IK position error accepted (m).
    ik_position_tolerance: f64,
    /// Largest IK orientation error accepted (rad).
    ik_orientation_tolerance: f64,
    /// Lower corner of the box (base frame, m) that the elbow, flange and
    /// tool must stay in.
    workspace_min: Vector3<f64>,
    /// Upper corner of that box (base frame, m).
    workspace_max: Vector3<f64>,
}

impl SafetyLimits {
    /// Checks `[task.safety]` and converts it to SI units. Errors name the
    /// key inside `[task]` (`safety.velocity_fraction`): the margin in
    /// [0.5, 30] deg, the fractions in (0, 1], the acceleration limit and
    /// IK tolerances positive, the workspace box finite with min < max on
    /// every axis.
    pub fn new(config: &SafetyConfig) -> IiwaResult<Self> {
        let margin_deg = checked(check::in_range(
            "safety.position_margin_deg",
            config.position_margin_deg,
            0.5,
            30.0,
        ))?;
        let lo = finite3("safety.workspace_min_m", &config.workspace_min_m)?;
        let hi = finite3("safety.workspace_max_m", &config.workspace_max_m)?;
        if (0..3).any(|i| lo[i] >= hi[i]) {
            return Err(IiwaError::config(
                "safety.workspace_max_m",
                format!(
                    "must exceed workspace_min_m in x, y and z: {:?} vs {:?}",
                    config.workspace_max_m, config.workspace_min_m
                ),
            ));
        }
        Ok(SafetyLimits {
            position_margin: margin_deg.to_radians(),
            velocity_fraction: in_open_closed(
                "safety.velocity_fraction",
                config.velocity_fraction,
                0.0,
                1.0,
            )?,
            acceleration_limit: checked(check::positive(
                "safety.acceleration_limit_rad_s2",
                config.acceleration_limit_rad_s2,
            ))?,
            acceleration_fraction: in_open_closed(
                "safety.acceleration_fraction",
                config.acceleration_fraction,
                0.0,
                1.0,
            )?,
            ik_position_tolerance: checked(check::positive(
                "safety.ik_position_tolerance_mm",
                config.ik_position_tolerance_mm,
            ))? * 1e-3,
            ik_orientation_tolerance: checked(check::positive(
                "safety.ik_orientation_tolerance_deg",
                config.ik_orientation_tolerance_deg,
            ))?
            .to_radians(),
            workspace_min: lo,
            workspace_max: hi,
        })
    }

    /// How far inside the joint position limits every target stays (rad).
    pub fn position_margin(&self) -> f64 {
        self.position_margin
    }

    /// The share of each joint's velocity limit a plan may use, in (0, 1].
    pub fn velocity_fraction(&self) -> f64 {
        self.velocity_fraction
    }

    /// The joint acceleration limit the fraction applies to (rad/s^2).
    pub fn acceleration_limit(&self) -> f64 {
        self.acceleration_limit
    }

    /// The share of [`SafetyLimits::acceleration_limit`] a plan may use, in (0, 1].
    pub fn acceleration_fraction(&self) -> f64 {
        self.acceleration_fraction
    }

    /// The largest IK position error a plan may have (m).
    pub fn ik_position_tolerance(&self) -> f64 {
        self.ik_position_tolerance
    }

    /// The largest IK orientation error a plan may have (rad).
    pub fn ik_orientation_tolerance(&self) -> f64 {
        self.ik_orientation_tolerance
    }

    /// The lower corner of the workspace box (base frame, m).
    pub fn workspace_min(&self) -> &Vector3<f64> {
        &self.workspace_min
    }

    /// The upper corner of the workspace box (base frame, m).
    pub fn workspace_max(&self) -> &Vector3<f64> {
        &self.workspace_max
    }

    /// The allowed speed of each joint: its velocity limit times the fraction (rad/s).
    pub fn max_velocity(&self) -> Joints {
        velocity_limits() * self.velocity_fraction
    }

    /// The allowed joint acceleration: the limit times the fraction (rad/s^2).
    pub fn max_acceleration(&self) -> f64 {
        self.acceleration_limit * self.acceleration_fraction
    }

    /// Braking after the last sample uses half the allowed acceleration.
    pub fn braking_acceleration(&self) -> f64 {
        0.5 * self.max_acceleration()
    }

    /// The largest |angle| of each joint: its position limit less the margin (rad).
    pub fn upper(&self) -> Joints {
        position_limits().map(|l| l - self.position_margin)
    }
}

impl TryFrom<SafetyConfig> for SafetyLimits {
    type Error = IiwaError;

    /// [`SafetyLimits::new`] on an owned table (what deserializing calls).
    fn try_from(config: SafetyConfig) -> IiwaResult<Self> {
        SafetyLimits::new(&config)
    }
}

/// What the gate measured on an accepted plan (shown to the operator).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanReport {
    /// Servo targets in the plan, braking tail included.
    pub servo_samples: usize,
    /// Duration of the motion that follows the trajectory (s).
    pub motion_s: f64,
    /// Duration of the braking tail after it (s).
    pub braking_s: f64,
    /// The servo period (s).
    pub period_s: f64,
    /// Smallest angle of each joint over the plan (deg).
    pub joint_min_deg: [f64; DOF],
    /// Largest angle of each joint over the plan (deg).
    pub joint_max_deg: [f64; DOF],
    /// Peak speed of each joint (deg/s).
    pub peak_velocity_deg_s: [f64; DOF],
    /// Peak velocity over the velocity limit.
    pub peak_velocity_share: [f64; DOF],
    /// Peak |acceleration| of each joint (rad/s^2).
    pub peak_acceleration_rad_s2: [f64; DOF],
    /// Lower corner of the tool targets' bounding box (base frame, m).
    pub tool_min_m: [f64; 3],
    /// Upper corner of the tool targets' bounding box (base frame, m).
    pub tool_max_m: [f64; 3],
    /// Largest IK position error over the motion samples (mm).
    pub max_ik_error_mm: f64,
    /// Wall time IK took (ms).
    pub ik_ms: f64,
}

impl PlanReport {
    /// The share of what `limits` allow that the plan uses: the largest of
    /// each joint's peak speed over its allowed speed and its peak
    /// acceleration over the allowed acceleration (at most 1 for a plan
    /// the gate passed).
    pub fn limit_usage(&self, limits: &SafetyLimits) -> f64 {
        let amax = limits.max_acceleration();
        (0..DOF)
            .map(|j| {
                let v = self.peak_velocity_share[j] / limits.velocity_fraction();
                v.max(self.peak_acceleration_rad_s2[j] / amax)
            })
            .fold(0.0, f64::max)
    }
}

fn in_box(p: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>) -> bool {
    (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i])
}

fn fmt_p(p: &Vector3<f64>) -> String {
    format!("({:.3}, {:.3}, {:.3}) m", p.x, p.y, p.z)
}

/// Checks that `q` keeps elbow, flange and tool in the box.
pub fn check_workspace(chain: &Chain, q: &Joints, limits: &SafetyLimits) -> Result<(), String> {
    let pts = chain.points(q);
    for (name, p) in [
        ("elbow", pts.elbow),
        ("flange", pts.flange.translation.vector),
        ("tool", pts.tool.translation.vector),
    ] {
        if !in_box(&p, &limits.workspace_min, &limits.workspace_max) {
            return Err(format!(
                "the {name} would be at {} outside the workspace box {} .. {}",
                fmt_p(&p),
                fmt_p(&limits.workspace_min),
                fmt_p(&limits.workspace_max)
            ));
        }
    }
    Ok(())
}

/// The safety gate: joint limits with the margin, velocity and acceleration
/// under their shares of the limits (the arm at rest before the first and
/// after the last sample), the workspace box.
pub fn check(
    plan: &JointPlan,
    chain: &Chain,
    limits: &SafetyLimits,
) -> Result<PlanReport, Refusal> {
    let p = plan.period;
    let upper = limits.upper();
    let vlim = velocity_limits();
    let vmax = limits.max_velocity();
    let amax = limits.max_acceleration();
    let n = plan.joints.len();
    let mut lo = [f64::INFINITY; DOF];
    let mut hi = [f64::NEG_INFINITY; DOF];
    let mut peak_v = [0.0f64; DOF];
    let mut peak_a = [0.0f64; DOF];
    let mut prev_v = Joints::zeros();
    for k in 0..=n {
        if k < n {
            let q = &plan.joints[k];
            for j in 0..DOF {
                if !q[j].is_finite() || q[j].abs() > upper[j] {
                    return Err(refuse(
                        "position",
                        Some(k),
                        format!(
                            "A{} at {:.2} deg is beyond {:.2} deg (the limit less the margin)",
                            j + 1,
                            q[j].to_degrees(),
                            upper[j].to_degrees()
                        ),
                    ));
                }
                lo[j] = lo[j].min(q[j]);
                hi[j] = hi[j].max(q[j]);
            }
            // The braking tail is joint-space; check the box on every sample.
            check_workspace(chain, q, limits).map_err(|r| refuse("workspace", Some(k), r))?;
        }
        // Velocity from sample k to k+1 (zero after the last: at rest).
        let v = if k + 1 < n {
            (plan.joints[k + 1] - plan.joints[k]) / p
        } else {
            Joints::zeros()
        };
        let a = (v - prev_v) / p;
        for j in 0..DOF {
            if v[j].abs() > vmax[j] + 1e-12 {
                return Err(refuse(
                    "velocity",
                    Some(k),
                    format!(
                        "A{} at {:.1} deg/s is {:.0}% of its limit (allowed: {:.0}%)",
                        j + 1,
                        v[j].abs().to_degrees(),
                        100.0 * v[j].abs() / vlim[j],
                        100.0 * limits.velocity_fraction
                    ),
                ));
            }
            if a[j].abs() > amax + 1e-9 {
                return Err(refuse(
                    "acceleration",
                    Some(k),
                    format!(
                        "A{} accelerates at {:.2} rad/s^2 (allowed: {:.2} rad/s^2){}",
                        j + 1,
                        a[j].abs(),
                        amax,
                        if k == 0 {
                            ": the trajectory does not start at rest"
                        } else {
                            ""
                        }
                    ),
                ));
            }
            peak_v[j] = peak_v[j].max(v[j].abs());
            peak_a[j] = peak_a[j].max(a[j].abs());
        }
        prev_v = v;
    }
    let mut tmin = [f64::INFINITY; 3];
    let mut tmax = [f64::NEG_INFINITY; 3];
    for t in &plan.tool_targets {
        for i in 0..3 {
            tmin[i] = tmin[i].min(t[i]);
            tmax[i] = tmax[i].max(t[i]);
        }
    }
    Ok(PlanReport {
        servo_samples: n,
        motion_s: (plan.motion_samples.saturating_sub(1)) as f64 * p,
        braking_s: (n - plan.motion_samples) as f64 * p,
        period_s: p,
        joint_min_deg: lo.map(f64::to_degrees),
        joint_max_deg: hi.map(f64::to_degrees),
        peak_velocity_deg_s: peak_v.map(f64::to_degrees),
        peak_velocity_share: std::array::from_fn(|j| peak_v[j] / vlim[j]),
        peak_acceleration_rad_s2: peak_a,
        tool_min_m: tmin,
        tool_max_m: tmax,
        max_ik_error_mm: plan.max_ik_position_error * 1e3,
        ik_ms: plan.ik_time.as_secs_f64() * 1e3,
    })
}

/// A checked point-to-point move to the start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PtpPlan {
    /// The largest joint move of the PTP (deg).
    pub largest_move_deg: f64,
    /// KUKA's relative joint speed for the move, (0, 0.5].
    pub relative_velocity: f64,
    /// Expected duration (s): 1.5x the cruise time of the slowest joint.
    pub expected_s: f64,
}

/// Checks a joint-space PTP from `from` to `to`: the end inside the limits,
/// elbow, flange and tool inside the box along the (joint-linear) way.
pub fn check_ptp(
    chain: &Chain,
    from: &Joints,
    to: &Joints,
    limits: &SafetyLimits,
    relative_velocity: f64,
) -> Result<PtpPlan, Refusal> {
    let upper = limits.upper();
    for j in 0..DOF {
        if to[j].abs() > upper[j] {
            return Err(refuse(
                "start",
                None,
                format!("PTP target A{} beyond the limit less the margin", j + 1),
            ));
        }
    }
    const STEPS: usize = 50;
    for k in 1..=STEPS {
        let q = from + (to - from) * (k as f64 / STEPS as f64);
        check_workspace(chain, &q, limits).map_err(|r| {
            refuse(
                "start",
                None,
                format!(
                    "the PTP move to the start leaves the workspace {:.0}% of the way: {r}",
                    100.0 * k as f64 / STEPS as f64
                ),
            )
        })?;
    }
    let vlim = velocity_limits();
    let cruise = (0..DOF)
        .map(|j| (to[j] - from[j]).abs() / (relative_velocity * vlim[j]))
        .fold(0.0, f64::max);
    Ok(PtpPlan {
        largest_move_deg: (to - from).amax().to_degrees(),
        relative_velocity,
        expected_s: 1.5 * cruise + 0.05,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iiwa::plan::test_support::settings;
    use std::time::Duration;

    /// The default limits with `edit` applied to `[task.safety]` first.
    fn limits_with(edit: impl FnOnce(&mut SafetyConfig)) -> SafetyLimits {
        let mut raw = SafetyConfig::default();
        edit(&mut raw);
        SafetyLimits::new(&raw).unwrap()
    }

    #[test]
    fn safety_limits_are_checked_and_converted_to_si_units() {
        let l = SafetyLimits::new(&SafetyConfig::default()).unwrap();
        assert_eq!(l.position_margin(), 5f64.to_radians());
        assert_eq!(l.ik_position_tolerance(), 0.1 * 1e-3);
        assert_eq!(l.ik_orientation_tolerance(), 0.1f64.to_radians());
        assert_eq!(l.max_acceleration(), 10.0 * 0.5);
        for (edit, key) in [
            (
                (|c: &mut SafetyConfig| c.acceleration_fraction = 0.0) as fn(&mut SafetyConfig),
                "safety.acceleration_fraction: must be in (0, 1], got 0",
            ),
            (
                |c| c.acceleration_limit_rad_s2 = f64::INFINITY,
                "safety.acceleration_limit_rad_s2: must be a positive finite number, got inf",
            ),
            (
                |c| c.workspace_min_m[1] = f64::NAN,
                "safety.workspace_min_m[1]: must be finite, got NaN",
            ),
            (
                |c| c.position_margin_deg = 45.0,
                "safety.position_margin_deg: must be in [0.5, 30], got 45",
            ),
        ] {
            let mut raw = SafetyConfig::default();
            edit(&mut raw);
            assert_eq!(SafetyLimits::new(&raw).unwrap_err().to_string(), key);
        }
    }

    fn linear_plan(speed: f64, samples: usize) -> JointPlan {
        let s = settings();
        let q0 = s.geometry().nominal;
        let p = 0.005;
        let joints: Vec<Joints> = (0..samples)
            .map(|k| {
                let mut q = q0;
                q[0] += speed * p * k as f64;
                q
            })
            .collect();
        JointPlan {
            period: p,
            start_time: 0.0,
            tool_targets: joints
                .iter()
                .map(|q| s.geometry().chain.tool(q).translation.vector)
                .collect(),
            motion_samples: samples,
            joints,
            max_ik_position_error: 0.0,
            max_ik_orientation_error: 0.0,
            ik_time: Duration::ZERO,
        }
    }

    #[test]
    fn the_gate_measures_velocity_against_the_closed_form() {
        let s = settings();
        let limits = limits_with(|c| c.acceleration_limit_rad_s2 = 1e6); // only velocity matters here
        let vmax1 = 98f64.to_radians();
        let plan = linear_plan(0.4 * vmax1, 50);
        let r = check(&plan, &s.geometry().chain, &limits).unwrap();
        assert!(
            (r.peak_velocity_share[0] - 0.4).abs() < 1e-9,
            "{}",
            r.peak_velocity_share[0]
        );
        assert!(r.peak_velocity_share[1..].iter().all(|&v| v == 0.0));
        assert!(
            (r.joint_max_deg[0] - r.joint_min_deg[0] - (0.4 * 98.0 * 0.005 * 49.0)).abs() < 1e-9
        );
        let e = check(&linear_plan(0.55 * vmax1, 50), &s.geometry().chain, &limits).unwrap_err();
        assert_eq!(e.kind, "velocity");
        assert!(
            e.reason.contains("A1") && e.reason.contains("55%") && e.reason.contains("50%"),
            "{e}"
        );
        // With the default acceleration limit the same plan cannot start from rest.
        let e = check(&plan, &s.geometry().chain, s.limits()).unwrap_err();
        assert_eq!((e.kind, e.sample), ("acceleration", Some(0)));
        assert!(e.reason.contains("does not start at rest"));
        let summary = r.summary(None);
        assert!(
            summary.contains("A1") && summary.contains("( 40%)"),
            "{summary}"
        );
    }

    #[test]
    fn the_gate_refuses_limits_and_the_workspace() {
        let s = settings();
        let mut plan = linear_plan(0.0, 5);
        for q in &mut plan.joints {
            q[3] = -116f64.to_radians(); // A4 limit 120 - 5 deg margin
        }
        let e = check(&plan, &s.geometry().chain, s.limits()).unwrap_err();
        assert_eq!((e.kind, e.sample), ("position", Some(0)));
        assert!(e.reason.contains("A4 at -116.00 deg"), "{e}");
        let limits = limits_with(|c| c.workspace_min_m[2] = 0.8); // above the nominal elbow (0.726 m)
        let e = check(&linear_plan(0.0, 5), &s.geometry().chain, &limits).unwrap_err();
        assert_eq!(e.kind, "workspace");
        assert!(e.reason.contains("elbow"), "{e}");
    }

    #[test]
    fn ptp_moves_are_checked_along_the_way_and_timed() {
        let s = settings();
        let from = s.geometry().nominal;
        let mut to = from;
        to[0] += 0.3;
        let p = check_ptp(&s.geometry().chain, &from, &to, s.limits(), 0.1).unwrap();
        assert!((p.expected_s - (1.5 * 0.3 / (0.1 * 98f64.to_radians()) + 0.05)).abs() < 1e-12);
        assert!((p.largest_move_deg - 0.3f64.to_degrees()).abs() < 1e-9);
        // Tipping the arm forward to horizontal drags the flange below 0.5 m.
        let limits = limits_with(|c| c.workspace_min_m[2] = 0.5);
        let mut down = from;
        down[1] = 100f64.to_radians();
        down[3] = 0.0;
        down[5] = -100f64.to_radians();
        let e = check_ptp(&s.geometry().chain, &from, &down, &limits, 0.1).unwrap_err();
        assert_eq!(e.kind, "start");
        assert!(e.reason.contains("leaves the workspace"), "{e}");
    }
}
