//! The robot between the policy and the cup: the commanded trajectory is
//! interpolated into a smooth reference, and a PD tracking loop with
//! feed-forward, limited in Cartesian speed and acceleration, moves the
//! end-effector (the cup's rim centre) after it.
//!
//! Depends on `params` only; `sim` uses it.

use nalgebra::Vector2;
use psearch_core::{Error, Result, Trajectory};

use super::params::{MAX_DURATION, Params};

/// A point or vector in the x-z plane (x horizontal, z up), m or m/s.
pub type V2 = Vector2<f64>;

/// Largest start coordinate accepted, m.
pub const START_BOUND: f64 = 1e6;
/// Tracking errors beyond this (m, m/s) saturate: the limits act long before.
const ERROR_CAP: f64 = 1e3;

/// The commanded trajectory as a C1 cubic spline (Catmull-Rom tangents from
/// the sample positions): the robot is sent positions; a jerky sample shows
/// up as large reference accelerations, not as inconsistent velocities.
///
/// Node 0 is the start at t = 0, where the robot stands still: at rest at
/// `p_0 - v_0 dt / 2` (exact when the acceleration is constant over the
/// first step, as it is for a DMP leaving rest; the iiwa planner starts the
/// same way). Node j + 1 is trajectory sample j at (j + 1) dt. After the
/// last sample the reference holds still.
///
/// Why at rest: the first-order start `p_0 - v_0 dt` with the chord
/// tangent v_0 gave the reference a velocity of a dt at t = 0 while the
/// robot stood still. The PD loop answered that velocity error with about
/// 2 zeta omega dt a (= 1.0 a at the defaults) on top of the feed-forward,
/// doubling the start acceleration: a learned start at 9 m/s^2 ran into the
/// 12 m/s^2 limit.
#[derive(Debug, Clone, Copy)]
pub struct Reference<'a> {
    traj: &'a Trajectory,
    dt: f64,
    start: V2,
    nodes: usize,
}

/// Position, velocity and acceleration of the reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefState {
    /// Position, m.
    pub p: V2,
    /// Velocity, m/s.
    pub v: V2,
    /// Acceleration, m/s^2.
    pub a: V2,
}

impl<'a> Reference<'a> {
    /// Checks the trajectory (2 dimensions, finite values, sensible dt and
    /// length) and wraps it.
    pub fn new(traj: &'a Trajectory) -> Result<Self> {
        if traj.dims() != 2 {
            return Err(Error::Dimension {
                what: "ball-in-cup trajectory (x, z)".into(),
                expected: 2,
                got: traj.dims(),
            });
        }
        let steps = traj.steps();
        if steps == 0 {
            return Err(Error::Task(
                "ball-in-cup: the trajectory has no samples".into(),
            ));
        }
        if !(traj.dt.is_finite() && traj.dt > 0.0) {
            return Err(Error::Task(format!(
                "ball-in-cup: the trajectory's dt must be positive, got {}",
                traj.dt
            )));
        }
        let duration = traj.dt * steps as f64;
        if duration > MAX_DURATION {
            return Err(Error::Task(format!(
                "ball-in-cup: the trajectory lasts {duration} s; at most {MAX_DURATION} s can be simulated"
            )));
        }
        if traj.velocities.shape() != traj.positions.shape() {
            return Err(Error::Dimension {
                what: "ball-in-cup trajectory velocities (rows)".into(),
                expected: steps,
                got: traj.velocities.nrows(),
            });
        }
        // Every value must be finite. Far-off targets are fine (the robot
        // runs into its limits and the tracking error saturates), but the
        // start is where the robot stands and must be sensible.
        for (name, m) in [
            ("position", &traj.positions),
            ("velocity", &traj.velocities),
        ] {
            for d in 0..2 {
                for t in 0..steps {
                    let v = m[(t, d)];
                    if !v.is_finite() {
                        let axis = if d == 0 { "x" } else { "z" };
                        return Err(Error::Task(format!(
                            "ball-in-cup: trajectory {name} {axis} at sample {t} (t = {:.4} s) is {v}; it must be finite",
                            traj.time(t)
                        )));
                    }
                }
            }
        }
        let v0 = V2::new(traj.velocities[(0, 0)], traj.velocities[(0, 1)]);
        let start = V2::new(traj.positions[(0, 0)], traj.positions[(0, 1)]) - v0 * (traj.dt / 2.0);
        if !start
            .iter()
            .all(|x| x.is_finite() && x.abs() <= START_BOUND)
        {
            return Err(Error::Task(format!(
                "ball-in-cup: the trajectory starts at ({}, {}) m (first sample minus velocity * dt / 2); \
                 the start must be within {START_BOUND:e} m of the origin",
                start.x, start.y
            )));
        }
        Ok(Reference {
            traj,
            dt: traj.dt,
            start,
            nodes: steps + 1,
        })
    }

    /// End of the commanded movement (time of the last sample).
    pub fn duration(&self) -> f64 {
        self.dt * (self.nodes - 1) as f64
    }

    /// The start position (node 0).
    pub fn start(&self) -> V2 {
        self.start
    }

    #[inline]
    fn node(&self, j: usize) -> V2 {
        if j == 0 {
            self.start
        } else {
            let t = (j - 1).min(self.nodes - 2);
            V2::new(self.traj.positions[(t, 0)], self.traj.positions[(t, 1)])
        }
    }

    #[inline]
    fn tangent(&self, j: usize) -> V2 {
        let last = self.nodes - 1;
        if last == 0 {
            V2::zeros()
        } else if j == 0 {
            // At rest: the robot stands still at t = 0.
            V2::zeros()
        } else if j >= last {
            (self.node(last) - self.node(last - 1)) / self.dt
        } else {
            (self.node(j + 1) - self.node(j - 1)) / (2.0 * self.dt)
        }
    }

    /// The reference at time t (held at the last node after the end).
    #[inline]
    pub fn at(&self, t: f64) -> RefState {
        let last = self.nodes - 1;
        let s = t / self.dt;
        if s >= last as f64 || last == 0 {
            return RefState {
                p: self.node(last),
                v: V2::zeros(),
                a: V2::zeros(),
            };
        }
        let s = s.max(0.0);
        let j = (s.floor() as usize).min(last - 1);
        let u = s - j as f64;
        let (p0, p1) = (self.node(j), self.node(j + 1));
        let (m0, m1) = (self.tangent(j) * self.dt, self.tangent(j + 1) * self.dt);
        // Cubic Hermite basis and its derivatives in u.
        let (u2, u3) = (u * u, u * u * u);
        let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
        let h10 = u3 - 2.0 * u2 + u;
        let h01 = -2.0 * u3 + 3.0 * u2;
        let h11 = u3 - u2;
        let d00 = 6.0 * u2 - 6.0 * u;
        let d10 = 3.0 * u2 - 4.0 * u + 1.0;
        let d01 = -6.0 * u2 + 6.0 * u;
        let d11 = 3.0 * u2 - 2.0 * u;
        let a00 = 12.0 * u - 6.0;
        let a10 = 6.0 * u - 4.0;
        let a01 = -12.0 * u + 6.0;
        let a11 = 6.0 * u - 2.0;
        let inv = 1.0 / self.dt;
        RefState {
            p: p0 * h00 + m0 * h10 + p1 * h01 + m1 * h11,
            v: (p0 * d00 + m0 * d10 + p1 * d01 + m1 * d11) * inv,
            a: (p0 * a00 + m0 * a10 + p1 * a01 + m1 * a11) * (inv * inv),
        }
    }

    /// Peak speed and peak acceleration of the reference, m/s and m/s^2,
    /// sampled every `period` from t = 0 (the instants the tracking loop
    /// reads it at; it holds still after the end).
    pub fn peaks(&self, period: f64) -> (f64, f64) {
        let periods = (self.duration() / period).ceil() as usize;
        let (mut v, mut a) = (0.0f64, 0.0f64);
        for k in 0..=periods {
            let now = self.at(k as f64 * period);
            v = v.max(now.v.norm_squared());
            a = a.max(now.a.norm_squared());
        }
        (v.sqrt(), a.sqrt())
    }
}

/// `e` scaled down to norm `cap` if longer (without overflowing for huge e).
#[inline]
fn saturate(e: V2, cap: f64) -> V2 {
    let m = e.x.abs().max(e.y.abs());
    if m <= cap * std::f64::consts::FRAC_1_SQRT_2 {
        return e;
    }
    let u = e / m;
    let n = u.norm();
    if m * n > cap { u * (cap / n) } else { e }
}

/// The end-effector's state and the tracking loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracker {
    /// The end-effector's (rim centre's) position, m.
    pub p: V2,
    /// Its velocity, m/s.
    pub v: V2,
    kp: f64,
    kd: f64,
    v_max: f64,
    a_max: f64,
}

/// Which limits one control step ran into.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LimitFlags {
    /// The speed limit cut the commanded acceleration.
    pub velocity: bool,
    /// The acceleration limit clipped it.
    pub acceleration: bool,
}

impl Tracker {
    /// At rest at `p`.
    pub fn new(p: V2, params: &Params) -> Self {
        Tracker {
            p,
            v: V2::zeros(),
            kp: params.kp(),
            kd: params.kd(),
            v_max: params.config().max_velocity,
            a_max: params.config().max_acceleration,
        }
    }

    /// The acceleration held over the next control period of length `period`:
    /// PD on the reference at the period's start plus the reference's
    /// acceleration at its middle, clipped to the acceleration limit, then
    /// reduced so the speed stays within its limit.
    #[inline]
    pub fn command(&self, now: &RefState, mid_acc: V2, period: f64) -> (V2, LimitFlags) {
        let mut flags = LimitFlags::default();
        let mut a = saturate(mid_acc, ERROR_CAP * self.kp)
            + saturate(now.p - self.p, ERROR_CAP) * self.kp
            + saturate(now.v - self.v, ERROR_CAP) * self.kd;
        let n2 = a.norm_squared();
        if n2 > self.a_max * self.a_max {
            a *= self.a_max / n2.sqrt();
            flags.acceleration = true;
        }
        let v_next = self.v + a * period;
        let s2 = v_next.norm_squared();
        if s2 > self.v_max * self.v_max {
            flags.velocity = true;
            let capped = v_next * (self.v_max / s2.sqrt());
            a = (capped - self.v) / period;
            let n = a.norm();
            if n > self.a_max {
                a *= self.a_max / n;
                flags.acceleration = true;
            }
        }
        (a, flags)
    }
}
