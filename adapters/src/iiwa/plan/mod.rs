//! From the policy's end-effector path in the x-z plane to joint targets at
//! the servo rate ([`plan`]), the safety gate every plan passes before
//! anything moves ([`check`], [`check_ptp`], with the limits in
//! [`SafetyLimits`]), and the summary the operator confirms
//! ([`PlanReport::summary`]).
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

use super::kinematics::{Chain, DOF, IkSettings, Joints, velocity_limits};

mod gate;
mod summary;

pub use gate::{PlanReport, PtpPlan, SafetyLimits, check, check_ptp, check_workspace};

/// The fixed geometry of the mapping from policy space to the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// The arm's kinematics with the tool offset.
    pub chain: Chain,
    /// The base-frame point that the trajectory's (0, 0) maps to (m).
    pub origin: Vector3<f64>,
    /// The constant tool orientation.
    pub orientation: UnitQuaternion<f64>,
    /// The redundancy resolution: IK pulls towards this posture.
    pub nominal: Joints,
    /// Settings of the IK solver that turns tool targets into joints.
    pub ik: IkSettings,
}

impl Geometry {
    /// The tool target for trajectory coordinates (x, z) in m.
    pub fn target(&self, x: f64, z: f64) -> Isometry3<f64> {
        let p = self.origin + Vector3::new(x, 0.0, z);
        Isometry3::from_parts(Translation3::from(p), self.orientation)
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
    /// What was wrong, with the numbers.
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

pub(crate) fn refuse(kind: &'static str, sample: Option<usize>, reason: String) -> Refusal {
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
    /// Largest IK position error over the motion samples (m).
    pub max_ik_position_error: f64,
    /// Largest IK orientation error over the motion samples (rad).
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
        if !(sol.position_error <= limits.ik_position_tolerance()
            && sol.orientation_error <= limits.ik_orientation_tolerance())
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
                    limits.ik_position_tolerance() * 1e3,
                    limits.ik_orientation_tolerance().to_degrees()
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

#[cfg(test)]
pub(crate) mod test_support {
    use crate::iiwa::config::{DEFAULT_NOMINAL_POSTURE_DEG, DEFAULT_TOOL_OFFSET_M, IiwaTaskConfig};
    use crate::iiwa::kinematics::{Chain, joints_from_deg};
    use crate::iiwa::settings::IiwaSettings;
    use nalgebra::Vector3;
    use psearch_core::{BuildOptions, Trajectory};

    /// The default settings on loopback with the path's origin at the tool
    /// point of the nominal posture.
    pub(crate) fn settings() -> IiwaSettings {
        let nominal = joints_from_deg(&DEFAULT_NOMINAL_POSTURE_DEG);
        let tool = Chain::new(Vector3::from(DEFAULT_TOOL_OFFSET_M))
            .tool(&nominal)
            .translation
            .vector;
        let cfg = IiwaTaskConfig {
            address: "127.0.0.1:30001".into(),
            origin_m: [tool.x, tool.y, tool.z],
            ..Default::default()
        };
        IiwaSettings::new(&cfg, &BuildOptions::default()).unwrap()
    }

    /// A 2-D trajectory from position and velocity functions at (t + 1) dt.
    pub(crate) fn traj(
        steps: usize,
        dt: f64,
        f: impl Fn(f64) -> ([f64; 2], [f64; 2]),
    ) -> Trajectory {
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
}

#[cfg(test)]
mod tests {
    use super::test_support::{settings, traj};
    use super::*;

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

    #[test]
    fn refusals_name_the_problem() {
        let s = settings();
        let t = Trajectory::zeros(10, 3, 0.01);
        assert_eq!(
            plan(&t, s.geometry(), s.limits(), 0.005).unwrap_err().kind,
            "trajectory"
        );
        let mut t = traj(10, 0.01, |_| ([0.0, 0.0], [0.0, 0.0]));
        t.positions[(4, 1)] = f64::NAN;
        let e = plan(&t, s.geometry(), s.limits(), 0.005).unwrap_err();
        assert!(
            e.reason.contains("position entry 1 of sample 4 is NaN"),
            "{e}"
        );
        let far = traj(10, 0.01, |_| ([2.0, 0.0], [0.0, 0.0]));
        assert_eq!(
            plan(&far, s.geometry(), s.limits(), 0.005)
                .unwrap_err()
                .kind,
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
        let p = plan(&t, s.geometry(), s.limits(), 0.005).unwrap();
        assert_eq!(p.motion_samples, 701);
        assert!(p.max_ik_position_error < 1e-7);
        let report = check(&p, &s.geometry().chain, s.limits()).unwrap();
        eprintln!(
            "IK for a 3.5 s path: {} samples in {:.1} ms ({:.1} us per sample)",
            p.motion_samples,
            report.ik_ms,
            report.ik_ms * 1e3 / p.motion_samples as f64
        );
        assert!(report.ik_ms < 1000.0, "IK took {} ms", report.ik_ms);
        // Round trip: every planned pose puts the tool on its target.
        for (q, target) in p.joints.iter().zip(&p.tool_targets) {
            assert!((s.geometry().chain.tool(q).translation.vector - target).norm() < 1e-7);
        }
    }
}
