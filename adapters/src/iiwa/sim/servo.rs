//! The virtual arm's dynamics: DirectServo as a first-order lag capped at
//! the velocity limits (optionally behind the KST server's saturating step,
//! [`ServoStep`]), PTP durations at a relative speed, and the checks the
//! virtual controller makes on a target.

use std::time::{Duration, Instant};

use crate::iiwa::kinematics::{DOF, Joints, position_limits, velocity_limits};

/// The largest servo step the virtual controller accepts: 50 ms at full speed.
const MAX_SERVO_JUMP_S: f64 = 0.05;

/// The KST server's DirectServo loop (MatlabToolboxServer.directServoStartJoints):
/// every cycle (`Thread.sleep(1)`, about 1 ms) it sets the DirectServo
/// destination to the measured pose plus `step(target - measured)`, where
/// step(e) = sign(e) max (1 - exp(-(e / width)^2)): never more than `max`
/// per cycle, and much less than `e` for small errors. KST 1.7 ships
/// max = 0.07 rad, width = 0.75 max (`getTheDisplacment`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoStep {
    /// The largest step per cycle (rad).
    pub max_rad: f64,
    /// The error at which the step reaches 63% of `max_rad` (rad).
    pub width_rad: f64,
    /// The server's cycle (s).
    pub cycle_s: f64,
}

impl ServoStep {
    /// KST 1.7's step: 0.07 rad at most, width 0.0525 rad, 1 ms cycles.
    pub const KST: ServoStep = ServoStep {
        max_rad: 0.07,
        width_rad: 0.07 * 0.75,
        cycle_s: 0.001,
    };

    /// The step towards an error `e` (rad).
    pub fn step(&self, e: f64) -> f64 {
        e.signum() * self.max_rad * (1.0 - (-(e / self.width_rad).powi(2)).exp())
    }

    /// `n` server cycles of `h` s each, moving `q` towards `target`: every
    /// cycle each joint moves by its step behind a first-order lag of `tau`
    /// s, capped at its velocity limit. This is how the virtual arm follows
    /// a servo target; it is public so that offline tools move the same way.
    pub fn follow(&self, q: &mut Joints, target: &Joints, n: usize, h: f64, tau: f64) {
        let vmax = velocity_limits();
        let a = 1.0 - (-h / tau).exp();
        for _ in 0..n {
            for i in 0..DOF {
                let dest = self.step(target[i] - q[i]);
                q[i] += (a * dest).clamp(-vmax[i] * h, vmax[i] * h);
            }
        }
    }
}

/// How the virtual arm follows a servo target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Dynamics {
    /// First-order lag of the DirectServo motion towards its destination (s).
    pub(super) tau: f64,
    /// The server's saturating step, or `None`: the destination is the target.
    pub(super) step: Option<ServoStep>,
}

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
    /// Samples before this instant find no DirectServo motion yet: they
    /// are answered but not followed (the real server's start-up).
    pub(super) ignore_until: Instant,
    /// Samples that arrived before `ignore_until`.
    pub(super) ignored: usize,
    /// Whether a sample has been followed (the motion's record starts there).
    pub(super) moving: bool,
    /// The servo stopped (a safety stop): the arm stands, samples are still answered.
    pub(super) stopped: bool,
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
    /// Advances the servo to `now` (a stopped servo does not move).
    pub(super) fn advance(&mut self, now: Instant, dynamics: &Dynamics) {
        let Some(s) = self.servo.as_mut() else {
            return;
        };
        let dt = now.saturating_duration_since(s.last_update).as_secs_f64();
        s.last_update = now;
        if dt <= 0.0 || s.stopped {
            return;
        }
        let vmax = velocity_limits();
        let tau = dynamics.tau;
        match dynamics.step {
            None => {
                let a = 1.0 - (-dt / tau).exp();
                for i in 0..DOF {
                    let step = (a * (s.target[i] - self.q[i])).clamp(-vmax[i] * dt, vmax[i] * dt);
                    self.q[i] += step;
                }
            }
            Some(sat) => {
                // The server's cycles since the last update (at least one,
                // of equal length, so the result does not depend on how
                // often the sim is asked).
                let n = (dt / sat.cycle_s).ceil().max(1.0) as usize;
                sat.follow(&mut self.q, &s.target, n, dt / n as f64, tau);
            }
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

    /// Starts a servo session holding the current pose, ignoring samples
    /// for `settle`; `false` if one runs.
    pub(super) fn start_servo(&mut self, now: Instant, settle: Duration) -> bool {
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
            ignore_until: now + settle,
            ignored: 0,
            moving: false,
            stopped: false,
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

    /// Takes `target`, recording the arm at `q_now` at time `now`. The
    /// first sample followed starts the record: the executed motion's
    /// t = 0 is where the samples really start, as psearch's is.
    pub(super) fn take(&mut self, target: Joints, now: Instant, q_now: Joints) {
        if !self.moving {
            // The record starts with the arm where the motion starts.
            self.moving = true;
            self.start = now;
            self.times.clear();
            self.joints.clear();
            self.times.push(0.0);
            self.joints.push(q_now);
        }
        if !self.stopped {
            self.target = target;
        }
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
