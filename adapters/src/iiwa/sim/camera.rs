//! The virtual camera: what the arm executed (the cup's path by forward
//! kinematics), the [`Camera`] that looks at it, and the datagram a tracker
//! would send with the measurement.

use std::net::UdpSocket;
use std::sync::atomic::Ordering;

use nalgebra::Vector3;

use super::{Servo, ServoStep, Shared, lock};
use crate::iiwa::kinematics::{Chain, Joints};
use crate::iiwa::plan::JointPlan;
use crate::iiwa::reward::{Announcement, Measurement};

/// Where the virtual camera listens for episode announcements by default.
pub const DEFAULT_CAMERA_ADDR: &str = "127.0.0.1:30002";
/// The motion the virtual robot executed during one servo session.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedMotion {
    /// The episode announced for it, if any.
    pub episode: Option<u64>,
    /// Seconds since the first servo sample the arm followed (where the
    /// motion starts, as psearch's t = 0 does); the first entry is 0, the
    /// arm there, then one entry per followed sample.
    pub times_s: Vec<f64>,
    /// Measured joints at those times.
    pub joints: Vec<Joints>,
    /// The cup (tool point) in the base frame (m), by forward kinematics.
    pub cup_m: Vec<Vector3<f64>>,
}

impl ExecutedMotion {
    /// The motion the virtual arm makes following `plan` from its first
    /// target, computed offline (no server, no real time): every servo
    /// period, `step`'s cycles behind the lag `tau` (s) towards the next
    /// target ([`ServoStep::follow`], what the virtual arm's servo runs),
    /// the cup by `chain`'s forward kinematics.
    pub fn followed(plan: &JointPlan, chain: &Chain, step: &ServoStep, tau: f64) -> ExecutedMotion {
        let cycles = (plan.period / step.cycle_s).round().max(1.0) as usize;
        let h = plan.period / cycles as f64;
        let mut q = plan.joints.first().copied().unwrap_or_default();
        let mut motion = ExecutedMotion {
            episode: None,
            times_s: Vec::with_capacity(plan.joints.len()),
            joints: Vec::with_capacity(plan.joints.len()),
            cup_m: Vec::with_capacity(plan.joints.len()),
        };
        for (k, target) in plan.joints.iter().enumerate() {
            motion.times_s.push(k as f64 * plan.period);
            motion.joints.push(q);
            motion.cup_m.push(chain.tool(&q).translation.vector);
            step.follow(&mut q, target, cycles, h, tau);
        }
        motion
    }

    /// The cup position at `t` (s), linearly interpolated, clamped to the ends.
    pub fn cup_at(&self, t: f64) -> Option<Vector3<f64>> {
        let n = self.times_s.len();
        if n == 0 {
            return None;
        }
        if t <= self.times_s[0] {
            return Some(self.cup_m[0]);
        }
        for k in 1..n {
            if t <= self.times_s[k] {
                let (t0, t1) = (self.times_s[k - 1], self.times_s[k]);
                let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 };
                return Some(self.cup_m[k - 1] * (1.0 - w) + self.cup_m[k] * w);
            }
        }
        Some(self.cup_m[n - 1])
    }
}

impl ExecutedMotion {
    /// The cup's executed path as a policy-space trajectory for a task
    /// simulation: x and z of `cup - origin` (the task config's `origin_m`),
    /// sampled at (t + 1) dt from servo start until the motion's end, with
    /// central-difference velocities and accelerations. `None` without motion.
    pub fn to_trajectory(&self, origin: Vector3<f64>, dt: f64) -> Option<psearch_core::Trajectory> {
        let end = *self.times_s.last()?;
        if !(dt > 0.0 && dt.is_finite()) || end <= 0.0 {
            return None;
        }
        let steps = (end / dt + 1e-9).floor() as usize;
        if steps < 2 {
            return None;
        }
        let mut traj = psearch_core::Trajectory::zeros(steps, 2, dt);
        let at = |t: f64| self.cup_at(t).map(|p| p - origin);
        for k in 0..steps {
            let p = at((k + 1) as f64 * dt)?;
            traj.positions[(k, 0)] = p.x;
            traj.positions[(k, 1)] = p.z;
        }
        for k in 0..steps {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(steps - 1));
            let span = (b - a) as f64 * dt;
            for d in 0..2 {
                traj.velocities[(k, d)] = (traj.positions[(b, d)] - traj.positions[(a, d)]) / span;
            }
        }
        for k in 0..steps {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(steps - 1));
            let span = (b - a) as f64 * dt;
            for d in 0..2 {
                traj.accelerations[(k, d)] =
                    (traj.velocities[(b, d)] - traj.velocities[(a, d)]) / span;
            }
        }
        Some(traj)
    }
}

/// What a tracker reports for one episode (mm, s from servo start).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// t_c: when the ball is caught or passes the cup (s from servo start).
    pub t_c_s: f64,
    /// The ball centre at t_c (base frame, mm).
    pub ball_mm: [f64; 3],
    /// The cup at t_c (base frame, mm).
    pub cup_mm: [f64; 3],
    /// Whether the ball ended in the cup, if the camera can tell.
    pub caught: Option<bool>,
}

/// The virtual camera: sees the executed motion, reports the measurement.
///
/// The ball-in-cup physics simulation plugs in here: it receives the cup's
/// path (`motion.cup_m` at `motion.times_s`) and returns where ball and cup
/// were at t_c.
pub trait Camera: Send {
    /// `None`: the camera saw nothing (no datagram is sent).
    fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation>;
}

/// A stand-in camera: the "ball" sits still at `target_mm`, t_c is fixed,
/// and d is the distance from the cup at t_c to the target.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetCamera {
    /// Where the still "ball" is (base frame, mm).
    pub target_mm: [f64; 3],
    /// The fixed t_c reported (s from servo start).
    pub t_c_s: f64,
    /// |d| below this counts as caught.
    pub catch_radius_mm: f64,
}

impl Default for TargetCamera {
    fn default() -> Self {
        TargetCamera {
            // 80 mm beyond (+x) where the demonstration of
            // experiments/iiwa/ball-in-cup-virtual.toml puts the cup at 2 s,
            // like the paper's initial policies that miss by ~80 mm.
            target_mm: [400.0, 0.0, 1112.0],
            t_c_s: 2.0,
            catch_radius_mm: 15.0,
        }
    }
}

impl Camera for TargetCamera {
    fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation> {
        let cup = motion.cup_at(self.t_c_s)? * 1000.0;
        let d = (cup - Vector3::from(self.target_mm)).norm();
        Some(Observation {
            t_c_s: self.t_c_s,
            ball_mm: self.target_mm,
            cup_mm: [cup.x, cup.y, cup.z],
            caught: Some(d < self.catch_radius_mm),
        })
    }
}

/// Listens for episode announcements until shutdown; a `start` makes that
/// episode the one the next servo session is reported for.
pub(super) fn camera_loop(socket: UdpSocket, shared: std::sync::Arc<Shared>) {
    let mut buf = [0u8; 2048];
    while !shared.shutdown.load(Ordering::SeqCst) {
        if let Ok((n, from)) = socket.recv_from(&mut buf)
            && let Ok(a) = serde_json::from_slice::<Announcement>(&buf[..n])
            && a.event == "start"
        {
            let reply_to = a
                .reply_to
                .as_deref()
                .and_then(|r| r.parse().ok())
                .or(Some(from));
            *lock(&shared.pending) = Some((a.episode, reply_to));
        }
    }
}

/// The camera's report on one ended servo session: the executed motion is
/// observed and, when an episode was announced with a reply address, the
/// measurement is sent there and kept for [`super::SimHandle::observations`].
pub(super) fn report(shared: &Shared, s: Servo) {
    let pending = lock(&shared.pending).take();
    let motion = ExecutedMotion {
        episode: pending.map(|p| p.0),
        cup_m: s
            .joints
            .iter()
            .map(|q| shared.chain.tool(q).translation.vector)
            .collect(),
        times_s: s.times,
        joints: s.joints,
    };
    let obs = lock(&shared.camera)
        .as_mut()
        .and_then(|c| c.observe(&motion));
    if let (Some(o), Some((episode, Some(to)))) = (obs, pending) {
        let b = nalgebra::Vector3::from(o.ball_mm);
        let c = nalgebra::Vector3::from(o.cup_mm);
        let d = (b - c).norm();
        let m = Measurement {
            episode,
            t_c_s: Some(o.t_c_s),
            d_mm: Some(if o.ball_mm[0] < o.cup_mm[0] { -d } else { d }),
            ball_mm: Some(o.ball_mm),
            cup_mm: Some(o.cup_mm),
            caught: o.caught,
        };
        if let (Ok(bytes), Ok(sock)) = (serde_json::to_vec(&m), UdpSocket::bind("127.0.0.1:0")) {
            let _ = sock.send_to(&bytes, to);
        }
        lock(&shared.observations).push(m);
    }
}
