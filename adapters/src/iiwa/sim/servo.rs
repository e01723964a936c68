//! The virtual arm's dynamics: DirectServo as a first-order lag capped at
//! the velocity limits, PTP durations at a relative speed, and the checks
//! the virtual controller makes on a target.

use std::time::{Duration, Instant};

use crate::iiwa::kinematics::{DOF, Joints, position_limits, velocity_limits};

/// The largest servo step the virtual controller accepts: 50 ms at full speed.
const MAX_SERVO_JUMP_S: f64 = 0.05;

/// One DirectServo session: the current target and what the arm did.
pub(super) struct Servo {
    /// The latest accepted target.
    pub(super) target: Joints,
    /// When the lag was last advanced.
    pub(super) last_update: Instant,
    /// `startDirectServoJoints`.
    pub(super) start: Instant,
    /// Servo samples received (accepted or not).
    pub(super) samples: usize,
    /// Seconds since `start` of each entry of `joints`.
    pub(super) times: Vec<f64>,
    /// The measured joints at those times.
    pub(super) joints: Vec<Joints>,
}

/// The virtual arm.
pub(super) struct Robot {
    /// The joint angles (rad).
    pub(super) q: Joints,
    /// The relative speed of the next PTP move (`jRelVel`).
    pub(super) rel_vel: f64,
    /// The target of the next `doPTPinJS` (`jp` while idle).
    pub(super) ptp_target: Option<Joints>,
    /// The DirectServo session, if one is running.
    pub(super) servo: Option<Servo>,
}

impl Robot {
    /// Advances the servo lag to `now`.
    pub(super) fn advance(&mut self, now: Instant, tau: f64) {
        let Some(s) = self.servo.as_mut() else {
            return;
        };
        let dt = now.saturating_duration_since(s.last_update).as_secs_f64();
        s.last_update = now;
        if dt <= 0.0 {
            return;
        }
        let a = 1.0 - (-dt / tau).exp();
        let vmax = velocity_limits();
        for i in 0..DOF {
            let step = (a * (s.target[i] - self.q[i])).clamp(-vmax[i] * dt, vmax[i] * dt);
            self.q[i] += step;
        }
    }

    /// How long a PTP move to `target` takes at the relative speed, times `scale`.
    pub(super) fn ptp_duration(&self, target: &Joints, scale: f64) -> Duration {
        let vmax = velocity_limits();
        let secs = (0..DOF)
            .map(|i| (target[i] - self.q[i]).abs() / (self.rel_vel * vmax[i]))
            .fold(0.0, f64::max);
        // Acceleration and deceleration phases make it ~ 1.5x the cruise time.
        Duration::from_secs_f64((1.5 * secs + 0.05) * scale)
    }

    /// Starts a servo session holding the current pose; `false` if one runs.
    pub(super) fn start_servo(&mut self, now: Instant) -> bool {
        if self.servo.is_some() {
            return false;
        }
        let q = self.q;
        self.servo = Some(Servo {
            target: q,
            last_update: now,
            start: now,
            samples: 0,
            times: vec![0.0],
            joints: vec![q],
        });
        true
    }
}

impl Servo {
    /// Whether the controller takes `target`: inside the joint limits and
    /// at most [`MAX_SERVO_JUMP_S`] at full speed from the previous target.
    pub(super) fn accepts(&self, target: &Joints) -> bool {
        let vmax = velocity_limits();
        let jump =
            (0..DOF).any(|i| (target[i] - self.target[i]).abs() > vmax[i] * MAX_SERVO_JUMP_S);
        within_limits(target) && !jump
    }

    /// Takes `target`, recording the arm at `q_now` at time `now`.
    pub(super) fn take(&mut self, target: Joints, now: Instant, q_now: Joints) {
        self.target = target;
        self.times
            .push(now.duration_since(self.start).as_secs_f64());
        self.joints.push(q_now);
    }
}

/// Every joint finite and inside its position limit (no margin: the
/// controller's own limits).
pub(super) fn within_limits(q: &Joints) -> bool {
    let lim = position_limits();
    (0..DOF).all(|i| q[i].is_finite() && q[i].abs() <= lim[i])
}
