//! From the policy's end-effector path in the x-z plane to joint targets at
//! the servo rate, and the safety gate every plan passes before anything
//! moves.
//!
//! The trajectory's sample t (time (t+1) dt) gives the tool point
//! `origin + (x, 0, z)` in the robot's base frame. The path is resampled at
//! the servo period from the movement's start at rest (time 0) with cubic
//! Hermite interpolation (positions and velocities of the trajectory), so
//! servo time equals trajectory time; each sample is solved by IK warm-started
//! from the previous one with the redundancy pulled to the nominal posture,
//! and a braking tail brings every joint to rest after the last sample.

use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use psearch_core::Trajectory;
use serde::Serialize;

use super::kinematics::{Chain, DOF, IkSettings, Joints, position_limits, velocity_limits};

/// The fixed geometry of the mapping from policy space to the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    pub chain: Chain,
    /// The base-frame point that the trajectory's (0, 0) maps to (m).
    pub origin: Vector3<f64>,
    /// The constant tool orientation.
    pub orientation: UnitQuaternion<f64>,
    /// The redundancy resolution: IK pulls towards this posture.
    pub nominal: Joints,
    pub ik: IkSettings,
}

impl Geometry {
    /// The tool target for trajectory coordinates (x, z) in m.
    pub fn target(&self, x: f64, z: f64) -> Isometry3<f64> {
        let p = self.origin + Vector3::new(x, 0.0, z);
        Isometry3::from_parts(Translation3::from(p), self.orientation)
    }
}

/// The limits the gate enforces (validated from `[task.safety]`).
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyLimits {
    /// Joint positions stay this far inside the limits (rad).
    pub position_margin: f64,
    /// Share of the velocity limits allowed.
    pub velocity_fraction: f64,
    /// Joint acceleration limit (rad/s^2; KUKA publishes none).
    pub acceleration_limit: f64,
    /// Share of the acceleration limit allowed.
    pub acceleration_fraction: f64,
    /// Largest IK position error accepted (m).
    pub ik_position_tolerance: f64,
    /// Largest IK orientation error accepted (rad).
    pub ik_orientation_tolerance: f64,
    /// Box (base frame, m) that the elbow, flange and tool must stay in.
    pub workspace_min: Vector3<f64>,
    pub workspace_max: Vector3<f64>,
}

impl SafetyLimits {
    pub fn max_velocity(&self) -> Joints {
        velocity_limits() * self.velocity_fraction
    }

    pub fn max_acceleration(&self) -> f64 {
        self.acceleration_limit * self.acceleration_fraction
    }

    /// Braking after the last sample uses half the allowed acceleration.
    pub fn braking_acceleration(&self) -> f64 {
        0.5 * self.max_acceleration()
    }

    pub fn upper(&self) -> Joints {
        position_limits().map(|l| l - self.position_margin)
    }
}

/// Why a trajectory was refused. A refusal is a failed rollout, never a motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Refusal {
    /// "trajectory", "ik", "ik-jump", "position", "velocity",
    /// "acceleration", "workspace", "start".
    pub kind: &'static str,
    /// The servo sample concerned, if any.
    pub sample: Option<usize>,
    pub reason: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.sample {
            Some(s) => write!(
                f,
                "refused ({}) at servo sample {s}: {}",
                self.kind, self.reason
            ),
            None => write!(f, "refused ({}): {}", self.kind, self.reason),
        }
    }
}

fn refuse(kind: &'static str, sample: Option<usize>, reason: String) -> Refusal {
    Refusal {
        kind,
        sample,
        reason,
    }
}

/// Joint targets at the servo rate.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPlan {
    /// Servo period (s).
    pub period: f64,
    /// Trajectory time of servo sample 0 (0: the movement's rest start).
    pub start_time: f64,
    /// Servo targets: the motion, then the braking tail.
    pub joints: Vec<Joints>,
    /// How many of `joints` follow the trajectory (the rest brake).
    pub motion_samples: usize,
    /// The tool targets of the motion samples (base frame, m).
    pub tool_targets: Vec<Vector3<f64>>,
    pub max_ik_position_error: f64,
    pub max_ik_orientation_error: f64,
    /// Wall time spent in IK.
    pub ik_time: Duration,
}

/// Cubic Hermite resampling of the x-z path at `period`, from the start of
/// the movement (time 0) to the last sample (time steps * dt).
///
/// The trajectory's first sample is at time dt; the movement starts at rest
/// at time 0 at `y(dt) - v(dt) dt / 2` (exact when the acceleration is
/// constant over the first step, as it is for a DMP leaving rest). Starting
/// there, rather than at y(dt) with velocity v(dt), keeps the servo stream
/// free of a velocity step.
pub fn resample(traj: &Trajectory, period: f64) -> Vec<(f64, f64)> {
    let n = traj.steps();
    let dt = traj.dt;
    if n == 0 {
        return Vec::new();
    }
    let p = &traj.positions;
    let v = &traj.velocities;
    // Knot i is at time i * dt: knot 0 the rest start, knot i >= 1 sample i - 1.
    let pos = |i: usize, d: usize| {
        if i == 0 {
            p[(0, d)] - 0.5 * dt * v[(0, d)]
        } else {
            p[(i - 1, d)]
        }
    };
    let vel = |i: usize, d: usize| if i == 0 { 0.0 } else { v[(i - 1, d)] };
    let span = n as f64 * dt;
    let count = (span / period + 1e-9).floor() as usize + 1;
    (0..count)
        .map(|k| {
            let t = k as f64 * period;
            let i = ((t / dt).floor() as usize).min(n - 1);
            let s = ((t - i as f64 * dt) / dt).clamp(0.0, 1.0);
            let (h00, h10, h01, h11) = (
                2.0 * s.powi(3) - 3.0 * s * s + 1.0,
                s.powi(3) - 2.0 * s * s + s,
                -2.0 * s.powi(3) + 3.0 * s * s,
                s.powi(3) - s * s,
            );
            let f = |d: usize| {
                h00 * pos(i, d)
                    + h10 * dt * vel(i, d)
                    + h01 * pos(i + 1, d)
                    + h11 * dt * vel(i + 1, d)
            };
            (f(0), f(1))
        })
        .collect()
}

/// Plans the joint motion for `traj` (2 dims: x, z in m).
pub fn plan(
    traj: &Trajectory,
    geometry: &Geometry,
    limits: &SafetyLimits,
    period: f64,
) -> Result<JointPlan, Refusal> {
    if traj.dims() != 2 {
        return Err(refuse(
            "trajectory",
            None,
            format!("needs 2 dimensions (x, z), got {}", traj.dims()),
        ));
    }
    if traj.steps() < 2 {
        return Err(refuse(
            "trajectory",
            None,
            format!("needs at least 2 samples, got {}", traj.steps()),
        ));
    }
    for (name, m) in [
        ("position", &traj.positions),
        ("velocity", &traj.velocities),
    ] {
        if let Some((k, v)) = m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(refuse(
                "trajectory",
                None,
                format!(
                    "{name} entry {} of sample {} is {v}",
                    k / traj.steps(),
                    k % traj.steps()
                ),
            ));
        }
    }
    let path = resample(traj, period);
    let started = Instant::now();
    let mut joints = Vec::with_capacity(path.len() + 64);
    let mut tool_targets = Vec::with_capacity(path.len());
    let mut q = geometry.nominal;
    let (mut max_pe, mut max_oe) = (0.0f64, 0.0f64);
    let jump_bound = velocity_limits() * period;
    for (k, &(x, z)) in path.iter().enumerate() {
        let target = geometry.target(x, z);
        let sol = geometry
            .chain
            .solve(&target, &q, &geometry.nominal, &geometry.ik);
        max_pe = max_pe.max(sol.position_error);
        max_oe = max_oe.max(sol.orientation_error);
        if !(sol.position_error <= limits.ik_position_tolerance
            && sol.orientation_error <= limits.ik_orientation_tolerance)
        {
            return Err(refuse(
                "ik",
                Some(k),
                format!(
                    "no IK solution for the tool at ({:.4}, {:.4}, {:.4}) m: error {:.3} mm / {:.4} deg \
                     (tolerance {:.3} mm / {:.4} deg); out of reach?",
                    target.translation.x,
                    target.translation.y,
                    target.translation.z,
                    sol.position_error * 1e3,
                    sol.orientation_error.to_degrees(),
                    limits.ik_position_tolerance * 1e3,
                    limits.ik_orientation_tolerance.to_degrees()
                ),
            ));
        }
        if k > 0 {
            // A jump between solutions: the step differs from the first-order
            // prediction J^+ dx by much more than the path explains.
            let (jac, pose) = geometry.chain.jacobian(&q);
            let dx = super::kinematics::pose_error(&target, &pose);
            let jjt = jac * jac.transpose() + nalgebra::Matrix6::identity() * 1e-6;
            let predicted = jjt.cholesky().map(|c| jac.transpose() * c.solve(&dx));
            for j in 0..DOF {
                let step = sol.q[j] - q[j];
                let pred = predicted.map(|p| p[j]).unwrap_or(0.0);
                let off = (step - pred).abs();
                if off > 0.02 + 0.5 * pred.abs() && step.abs() > jump_bound[j] * 0.1 {
                    return Err(refuse(
                        "ik-jump",
                        Some(k),
                        format!(
                            "A{} jumps {:.4} rad between IK solutions where the path asks for {:.4} rad: \
                             near a singularity or switching branch",
                            j + 1,
                            step,
                            pred
                        ),
                    ));
                }
            }
        }
        q = sol.q;
        joints.push(q);
        tool_targets.push(target.translation.vector);
    }
    let ik_time = started.elapsed();
    let motion_samples = joints.len();
    append_braking(&mut joints, period, limits.braking_acceleration());
    Ok(JointPlan {
        period,
        start_time: 0.0,
        joints,
        motion_samples,
        tool_targets,
        max_ik_position_error: max_pe,
        max_ik_orientation_error: max_oe,
        ik_time,
    })
}

/// Continues from the last velocity to rest at constant deceleration `brake`
/// (rad/s^2), all joints together.
fn append_braking(joints: &mut Vec<Joints>, period: f64, brake: f64) {
    let n = joints.len();
    if n < 2 {
        return;
    }
    let v = (joints[n - 1] - joints[n - 2]) / period;
    let vmax = v.amax();
    if vmax == 0.0 {
        return;
    }
    let steps = (vmax / (brake * period)).ceil().max(1.0) as usize;
    let mut q = joints[n - 1];
    for i in 1..steps {
        let vi = v * (1.0 - i as f64 / steps as f64);
        q += vi * period;
        joints.push(q);
    }
}

/// What the gate measured on an accepted plan (shown to the operator).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanReport {
    pub servo_samples: usize,
    pub motion_s: f64,
    pub braking_s: f64,
    pub period_s: f64,
    pub joint_min_deg: [f64; DOF],
    pub joint_max_deg: [f64; DOF],
    pub peak_velocity_deg_s: [f64; DOF],
    /// Peak velocity over the velocity limit.
    pub peak_velocity_share: [f64; DOF],
    pub peak_acceleration_rad_s2: [f64; DOF],
    pub tool_min_m: [f64; 3],
    pub tool_max_m: [f64; 3],
    pub max_ik_error_mm: f64,
    pub ik_ms: f64,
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
    pub largest_move_deg: f64,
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

impl PlanReport {
    /// The summary the operator confirms.
    pub fn summary(&self, ptp: Option<&PtpPlan>) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  motion {:.2} s + braking {:.2} s, {} servo samples at {:.1} ms; IK error <= {:.4} mm (IK took {:.1} ms)",
            self.motion_s,
            self.braking_s,
            self.servo_samples,
            self.period_s * 1e3,
            self.max_ik_error_mm,
            self.ik_ms
        );
        match ptp {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "  first a PTP move to the start: largest joint move {:.1} deg at relative speed {:.2}, ~{:.1} s",
                    p.largest_move_deg, p.relative_velocity, p.expected_s
                );
            }
            None => {
                let _ = writeln!(s, "  the arm is already at the start");
            }
        }
        let _ = writeln!(
            s,
            "  tool x {:.3} .. {:.3} m, z {:.3} .. {:.3} m",
            self.tool_min_m[0], self.tool_max_m[0], self.tool_min_m[2], self.tool_max_m[2]
        );
        let _ = writeln!(
            s,
            "  axis   range (deg)          peak velocity          peak acc."
        );
        for j in 0..DOF {
            let _ = writeln!(
                s,
                "  A{}   {:>8.2} .. {:>8.2}   {:>6.1} deg/s ({:>3.0}%)   {:>5.2} rad/s^2",
                j + 1,
                self.joint_min_deg[j],
                self.joint_max_deg[j],
                self.peak_velocity_deg_s[j],
                100.0 * self.peak_velocity_share[j],
                self.peak_acceleration_rad_s2[j]
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::iiwa::config::IiwaTaskConfig;

    fn settings() -> crate::iiwa::config::IiwaSettings {
        let cfg = IiwaTaskConfig {
            address: "127.0.0.1:30001".into(),
            ..Default::default()
        };
        let mut s = cfg.validate(false).unwrap();
        s.geometry.origin = s
            .geometry
            .chain
            .tool(&s.geometry.nominal)
            .translation
            .vector;
        s
    }

    fn traj(steps: usize, dt: f64, f: impl Fn(f64) -> ([f64; 2], [f64; 2])) -> Trajectory {
        let mut t = Trajectory::zeros(steps, 2, dt);
        for k in 0..steps {
            let (p, v) = f((k + 1) as f64 * dt);
            for d in 0..2 {
                t.positions[(k, d)] = p[d];
                t.velocities[(k, d)] = v[d];
            }
        }
        t
    }

    #[test]
    fn resampling_is_exact_for_a_constant_acceleration_start_and_cubics() {
        // x = 0.3 t^2, z = -0.2 t^2: at rest at t = 0, constant acceleration,
        // so the rest start and every Hermite piece are exact.
        let t = traj(35, 0.01, |t| {
            ([0.3 * t * t, -0.2 * t * t], [0.6 * t, -0.4 * t])
        });
        let r = resample(&t, 0.004);
        assert_eq!(r.len(), (0.35f64 / 0.004 + 1e-9).floor() as usize + 1);
        for (k, &(x, z)) in r.iter().enumerate() {
            let s = k as f64 * 0.004;
            assert!(
                (x - 0.3 * s * s).abs() < 1e-14 && (z + 0.2 * s * s).abs() < 1e-14,
                "k {k}"
            );
        }
        // A cubic after the first sample is reproduced exactly too.
        let c = |t: f64| 0.1 + 0.05 * t - 0.4 * t * t + 0.7 * t * t * t;
        let dc = |t: f64| 0.05 - 0.8 * t + 2.1 * t * t;
        let t = traj(50, 0.01, |t| ([c(t), 0.0], [dc(t), 0.0]));
        for (k, &(x, _)) in resample(&t, 0.005).iter().enumerate().skip(2) {
            let s = k as f64 * 0.005;
            assert!((x - c(s)).abs() < 1e-13, "k {k}: {x} vs {}", c(s));
        }
    }

    #[test]
    fn braking_ends_at_rest_within_the_braking_acceleration() {
        let p = 0.005;
        let v = Joints::from_column_slice(&[0.4, -0.2, 0.0, 0.1, 0.0, 0.0, 0.3]);
        let mut joints: Vec<Joints> = (0..3).map(|k| v * (k as f64 * p)).collect();
        let brake = 2.0;
        append_braking(&mut joints, p, brake);
        let n = joints.len();
        let steps = (0.4f64 / (brake * p)).ceil() as usize; // 40
        assert_eq!(n, 3 + steps - 1);
        let mut prev_v = v;
        for k in 2..n - 1 {
            let vk = (joints[k + 1] - joints[k]) / p;
            assert!(((vk - prev_v) / p).amax() <= brake + 1e-9);
            prev_v = vk;
        }
        // The last step moves at v / steps: one more step of braking reaches rest.
        assert!(((joints[n - 1] - joints[n - 2]) / p - v / steps as f64).amax() < 1e-12);
        // Distance covered while braking: v p (steps - 1) / 2, about v^2 / (2 a).
        let d = joints[n - 1] - joints[2];
        assert!((d - v * (p * (steps - 1) as f64 / 2.0)).amax() < 1e-12);
    }

    fn linear_plan(speed: f64, samples: usize) -> JointPlan {
        let s = settings();
        let q0 = s.geometry.nominal;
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
                .map(|q| s.geometry.chain.tool(q).translation.vector)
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
        let mut limits = s.limits.clone();
        limits.acceleration_limit = 1e6; // only velocity matters here
        let vmax1 = 98f64.to_radians();
        let plan = linear_plan(0.4 * vmax1, 50);
        let r = check(&plan, &s.geometry.chain, &limits).unwrap();
        assert!(
            (r.peak_velocity_share[0] - 0.4).abs() < 1e-9,
            "{}",
            r.peak_velocity_share[0]
        );
        assert!(r.peak_velocity_share[1..].iter().all(|&v| v == 0.0));
        assert!(
            (r.joint_max_deg[0] - r.joint_min_deg[0] - (0.4 * 98.0 * 0.005 * 49.0)).abs() < 1e-9
        );
        let e = check(&linear_plan(0.55 * vmax1, 50), &s.geometry.chain, &limits).unwrap_err();
        assert_eq!(e.kind, "velocity");
        assert!(
            e.reason.contains("A1") && e.reason.contains("55%") && e.reason.contains("50%"),
            "{e}"
        );
        // With the default acceleration limit the same plan cannot start from rest.
        let e = check(&plan, &s.geometry.chain, &s.limits).unwrap_err();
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
        let e = check(&plan, &s.geometry.chain, &s.limits).unwrap_err();
        assert_eq!((e.kind, e.sample), ("position", Some(0)));
        assert!(e.reason.contains("A4 at -116.00 deg"), "{e}");
        let mut limits = s.limits.clone();
        limits.workspace_min.z = 0.8; // above the nominal elbow (0.726 m)
        let e = check(&linear_plan(0.0, 5), &s.geometry.chain, &limits).unwrap_err();
        assert_eq!(e.kind, "workspace");
        assert!(e.reason.contains("elbow"), "{e}");
    }

    #[test]
    fn ptp_moves_are_checked_along_the_way_and_timed() {
        let s = settings();
        let from = s.geometry.nominal;
        let mut to = from;
        to[0] += 0.3;
        let p = check_ptp(&s.geometry.chain, &from, &to, &s.limits, 0.1).unwrap();
        assert!((p.expected_s - (1.5 * 0.3 / (0.1 * 98f64.to_radians()) + 0.05)).abs() < 1e-12);
        assert!((p.largest_move_deg - 0.3f64.to_degrees()).abs() < 1e-9);
        // Tipping the arm forward to horizontal drags the flange below 0.5 m.
        let mut limits = s.limits.clone();
        limits.workspace_min.z = 0.5;
        let mut down = from;
        down[1] = 100f64.to_radians();
        down[3] = 0.0;
        down[5] = -100f64.to_radians();
        let e = check_ptp(&s.geometry.chain, &from, &down, &limits, 0.1).unwrap_err();
        assert_eq!(e.kind, "start");
        assert!(e.reason.contains("leaves the workspace"), "{e}");
    }

    #[test]
    fn refusals_name_the_problem() {
        let s = settings();
        let t = Trajectory::zeros(10, 3, 0.01);
        assert_eq!(
            plan(&t, &s.geometry, &s.limits, 0.005).unwrap_err().kind,
            "trajectory"
        );
        let mut t = traj(10, 0.01, |_| ([0.0, 0.0], [0.0, 0.0]));
        t.positions[(4, 1)] = f64::NAN;
        let e = plan(&t, &s.geometry, &s.limits, 0.005).unwrap_err();
        assert!(
            e.reason.contains("position entry 1 of sample 4 is NaN"),
            "{e}"
        );
        let far = traj(10, 0.01, |_| ([2.0, 0.0], [0.0, 0.0]));
        assert_eq!(
            plan(&far, &s.geometry, &s.limits, 0.005).unwrap_err().kind,
            "ik"
        );
    }

    #[test]
    fn a_three_and_a_half_second_path_plans_in_well_under_a_second() {
        let s = settings();
        // The paper's duration: 3.5 s, here a 0.1 m x 0.08 m ellipse at 0.5 Hz
        // entered smoothly, sampled every 5 ms (701 IK solves).
        let w = std::f64::consts::PI;
        let t = traj(350, 0.01, |t| {
            let e = (t / 3.5).min(1.0);
            let g = e * e * (3.0 - 2.0 * e);
            let dg = 6.0 * e * (1.0 - e) / 3.5;
            let (x, dx) = (0.05 * (1.0 - (w * t).cos()), 0.05 * w * (w * t).sin());
            let (z, dz) = (0.04 * (w * t).sin(), 0.04 * w * (w * t).cos());
            ([g * x, g * z], [dg * x + g * dx, dg * z + g * dz])
        });
        let p = plan(&t, &s.geometry, &s.limits, 0.005).unwrap();
        assert_eq!(p.motion_samples, 701);
        assert!(p.max_ik_position_error < 1e-7);
        let report = check(&p, &s.geometry.chain, &s.limits).unwrap();
        eprintln!(
            "IK for a 3.5 s path: {} samples in {:.1} ms ({:.1} us per sample)",
            p.motion_samples,
            report.ik_ms,
            report.ik_ms * 1e3 / p.motion_samples as f64
        );
        assert!(report.ik_ms < 1000.0, "IK took {} ms", report.ik_ms);
        // Round trip: every planned pose puts the tool on its target.
        for (q, target) in p.joints.iter().zip(&p.tool_targets) {
            assert!((s.geometry.chain.tool(q).translation.vector - target).norm() < 1e-7);
        }
    }
}
