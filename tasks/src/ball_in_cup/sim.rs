//! The simulation: tracking loop, ball on a string, cup contacts, events.
//!
//! Per control period the end-effector's acceleration is constant (zero-order
//! hold), so within it the cup (and the knot beneath it) follows an exact
//! quadratic. The ball is integrated with classic RK4 in `time_step` steps:
//!
//! - slack string: free flight in Cartesian coordinates under gravity and
//!   quadratic air drag;
//! - taut string: a pendulum on the moving knot, in polar coordinates
//!   (angle, angular rate) relative to the knot, so the string's length is
//!   exact by construction.
//!
//! Events are located inside the step by root finding (Illinois) on the
//! step's own RK4 solution from the step start, then the step is split there:
//! the string snapping taut (|ball - knot| reaches its length; the outward
//! radial speed is absorbed, or reflected with `string_restitution`), going
//! slack (the tension crosses zero), an impact with the cup (ball-to-wall
//! distance reaches zero; impulse with restitution and Coulomb friction),
//! and the ball's centre crossing the rim's height (down: the moment t_c of
//! the reward; within the rim: the ball enters or leaves the cup).
//! Slow impacts (< `REST_SPEED`) are inelastic and a ball resting on the cup
//! is kept out of its walls by projection, which avoids the endless
//! bouncing (Zeno) of an exact event scheme.
//!
//! Depends on `params` and `tracking`; `score` and the task use it.

use serde::{Deserialize, Serialize};

use psearch_core::{Error, Result, Trajectory};

use super::params::Params;
use super::tracking::{Reference, Tracker, V2};

/// Approach speeds below this (m/s) make impacts and string snaps inelastic.
pub const REST_SPEED: f64 = 0.02;
/// Most events handled inside one step before the rest of it is integrated
/// without splitting (then projections keep the state admissible).
const MAX_EVENTS_PER_STEP: usize = 8;
/// Root-finding tolerance on time, s.
const TIME_TOL: f64 = 1e-12;
/// Overshoot of the string's reach below which a slack ball is left alone
/// (rounding level), m.
const LENGTH_TOL: f64 = 1e-12;
/// Most physics steps one rollout may take.
pub const MAX_STEPS: f64 = 1e8;

/// State of the string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Slack: the ball flies freely under gravity and drag.
    Slack,
    /// Taut, with the ball in the unit direction `u` from the knot and
    /// angular rate `omega` about it (positive: counter-clockwise in x-z,
    /// i.e. from straight down towards +x).
    Taut {
        /// Unit vector from the knot to the ball's centre.
        u: V2,
        /// Angular rate about the knot, rad/s.
        omega: f64,
    },
}

/// The ball's state in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ball {
    /// Position of the ball's centre, m.
    pub p: V2,
    /// Its velocity, m/s.
    pub v: V2,
    /// Whether the string is taut (and the pendulum state if so).
    pub mode: Mode,
}

/// The cup's rim centre and its (constant, within a control period)
/// acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cup {
    /// Position of the rim centre, m.
    pub p: V2,
    /// Its velocity, m/s.
    pub v: V2,
    /// Its acceleration over the current control period, m/s^2.
    pub a: V2,
}

impl Cup {
    #[inline]
    fn after(&self, tau: f64) -> Cup {
        Cup {
            p: self.p + self.v * tau + self.a * (0.5 * tau * tau),
            v: self.v + self.a * tau,
            a: self.a,
        }
    }
}

/// How the ball starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BallStart {
    /// At rest, hanging straight down from the knot (the real start).
    Hanging,
    /// At a given world position and velocity. The string is taut if the
    /// ball is at full reach and not moving inwards, slack otherwise.
    At {
        /// The ball centre's (x, z), m.
        position: [f64; 2],
        /// Its velocity, m/s.
        velocity: [f64; 2],
    },
}

/// What happened, at its exact time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// The string snapped taut.
    Taut,
    /// The string went slack (tension reached zero).
    Slack,
    /// The ball hit the cup.
    Contact,
    /// The ball's centre came down through the rim's height (outside the rim).
    RimDown,
    /// The ball's centre went up through the rim's height (outside the rim).
    RimUp,
    /// The ball came down into the cup through the rim.
    Enter,
    /// The ball left the cup upwards through the rim.
    Exit,
}

/// One event with the state at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// When it happened, s from the start.
    pub t: f64,
    /// What happened.
    pub kind: EventKind,
    /// The ball's centre then, m.
    pub ball: V2,
    /// The rim centre then, m.
    pub cup: V2,
}

/// What an observer sees once per control period (at its start) and once
/// at the end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s from the start.
    pub t: f64,
    /// The commanded (reference) rim centre, m.
    pub commanded: V2,
    /// The executed rim centre, m.
    pub cup: V2,
    /// The ball's centre, m.
    pub ball: V2,
    /// The ball's velocity, m/s.
    pub ball_velocity: V2,
    /// The string is taut.
    pub taut: bool,
}

/// Receives the time series; `()` ignores it (the learning loop's case).
pub trait Observer {
    /// Called at the start of every control period and once at the end.
    fn sample(&mut self, _s: &Sample) {}
    /// Called at every event, in time order.
    fn event(&mut self, _e: &Event) {}
}

impl Observer for () {}

/// The full time series of one rollout (for rendering and CSV export).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// One sample per control period, plus the end.
    pub samples: Vec<Sample>,
    /// Every event, in time order.
    pub events: Vec<Event>,
}

impl Observer for Recording {
    fn sample(&mut self, s: &Sample) {
        self.samples.push(*s);
    }
    fn event(&mut self, e: &Event) {
        self.events.push(*e);
    }
}

/// The state at t_c: the ball's first downward pass through the rim height
/// or, with `score_at_rim_contact`, its first touch of the cup while its
/// centre is above the rim height (a hit on the rim), whichever is first.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    /// t_c, s from the start.
    pub t: f64,
    /// The ball's centre at t_c, m.
    pub ball: [f64; 2],
    /// The ball's velocity at t_c, m/s.
    pub ball_velocity: [f64; 2],
    /// The rim centre at t_c, m.
    pub cup: [f64; 2],
    /// t_c is a hit on the rim (the centre had not come down through it yet).
    pub rim_contact: bool,
}

/// The closest the ball's centre came to the rim centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Approach {
    /// When, s from the start.
    pub t: f64,
    /// The distance between the ball's centre and the rim centre, m.
    pub distance: f64,
    /// The ball's centre then, m.
    pub ball: [f64; 2],
    /// The rim centre then, m.
    pub cup: [f64; 2],
}

/// Everything a rollout measured (SI units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// t_c: the first downward pass of the ball's centre through the rim
    /// height (or the first hit on the rim, see [`Crossing`]).
    pub rim_crossing: Option<Crossing>,
    /// Closest approach of the ball's centre to the rim centre.
    pub closest: Approach,
    /// The ball is inside the cup at the end.
    pub caught: bool,
    /// When the ball last came down into the cup, if it ended there.
    pub catch_time: Option<f64>,
    /// End of the simulation (movement plus settle time), s.
    pub end_time: f64,
    /// The ball's centre at the end, m.
    pub ball_final: [f64; 2],
    /// The rim centre at the end, m.
    pub cup_final: [f64; 2],
    /// Largest |executed - commanded| rim position, m.
    pub max_tracking_deviation: f64,
    /// When that largest deviation occurred, s.
    pub max_tracking_deviation_time: f64,
    /// Time spent at the speed limit, s.
    pub velocity_limited_time: f64,
    /// Time spent at the acceleration limit, s.
    pub acceleration_limited_time: f64,
    /// Peak speed of the commanded (reference) motion, m/s.
    pub peak_commanded_speed: f64,
    /// Peak acceleration of the commanded motion, m/s^2.
    pub peak_commanded_acceleration: f64,
    /// Ball-cup impacts.
    pub contacts: usize,
    /// Times the string snapped taut.
    pub string_snaps: usize,
    /// Largest excess of |ball - knot| over the string's reach seen at a
    /// step end, m (a diagnostic; 0 up to root-finding accuracy).
    pub max_string_excess: f64,
}

impl Summary {
    /// The robot ran into its speed or acceleration limit at some point.
    pub fn limits_hit(&self) -> bool {
        self.velocity_limited_time > 0.0 || self.acceleration_limited_time > 0.0
    }
}

/// u rotated by +90 degrees in x-z: the direction of increasing angle.
#[inline]
fn perp(u: V2) -> V2 {
    V2::new(-u.y, u.x)
}

fn arr(v: V2) -> [f64; 2] {
    [v.x, v.y]
}

/// The integrator and its constants (built once per task).
#[derive(Debug, Clone)]
pub struct Simulator {
    params: Params,
    g: V2,
    knot: V2,
    reach: f64,
    rho: f64,
    wall_top: f64,
    rim_inner: f64,
}

/// Mutable per-rollout bookkeeping.
struct Run<'o, O: Observer> {
    t: f64,
    ball: Ball,
    cup: Cup,
    first_down: Option<Crossing>,
    last_entry: Option<f64>,
    closest: Approach,
    contacts: usize,
    snaps: usize,
    max_excess: f64,
    obs: &'o mut O,
}

impl Simulator {
    /// The integrator for checked parameters.
    pub fn new(params: Params) -> Self {
        let knot = V2::new(params.knot()[0], params.knot()[1]);
        Simulator {
            g: V2::new(0.0, -params.gravity()),
            knot,
            reach: params.reach(),
            rho: params.ball_radius() + params.wall_half(),
            wall_top: -params.wall_half(),
            rim_inner: params.config().rim_diameter / 2.0,
            params,
        }
    }

    /// The parameters it simulates.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Simulates one commanded trajectory from the hanging start.
    pub fn simulate(&self, traj: &Trajectory) -> Result<Summary> {
        self.simulate_with(traj, BallStart::Hanging, &mut ())
    }

    /// Simulates and records the full time series.
    pub fn simulate_recorded(
        &self,
        traj: &Trajectory,
        start: BallStart,
    ) -> Result<(Summary, Recording)> {
        let mut rec = Recording::default();
        let s = self.simulate_with(traj, start, &mut rec)?;
        Ok((s, rec))
    }

    /// Simulates with an observer of the time series.
    pub fn simulate_with<O: Observer>(
        &self,
        traj: &Trajectory,
        start: BallStart,
        obs: &mut O,
    ) -> Result<Summary> {
        let reference = Reference::new(traj)?;
        let par = &self.params;
        let period = par.config().control_period;
        let h = par.physics_step();
        let end = reference.duration() + par.config().settle_time;
        let periods = ((end / period) - 1e-9).ceil().max(1.0);
        if periods * par.substeps() as f64 > MAX_STEPS {
            return Err(Error::Task(format!(
                "ball-in-cup: {end} s at time_step {h} s would take more than {MAX_STEPS:e} steps"
            )));
        }
        let periods = periods as usize;

        let mut tracker = Tracker::new(reference.start(), par);
        let cup0 = Cup {
            p: tracker.p,
            v: V2::zeros(),
            a: V2::zeros(),
        };
        let ball = self.initial_ball(&cup0, start)?;
        let d0 = (ball.p - cup0.p).norm();
        let mut run = Run {
            t: 0.0,
            ball,
            cup: cup0,
            first_down: None,
            last_entry: None,
            closest: Approach {
                t: 0.0,
                distance: d0,
                ball: arr(ball.p),
                cup: arr(cup0.p),
            },
            contacts: 0,
            snaps: 0,
            max_excess: 0.0,
            obs,
        };

        let mut max_dev = 0.0f64;
        let mut max_dev_t = 0.0;
        let (mut v_lim, mut a_lim) = (0usize, 0usize);
        let mut now = reference.at(0.0);
        for k in 0..periods {
            let t = k as f64 * period;
            // Squared here, rooted at the end.
            let dev = (tracker.p - now.p).norm_squared();
            if dev > max_dev {
                max_dev = dev;
                max_dev_t = t;
            }
            run.obs.sample(&Sample {
                t,
                commanded: now.p,
                cup: tracker.p,
                ball: run.ball.p,
                ball_velocity: run.ball.v,
                taut: matches!(run.ball.mode, Mode::Taut { .. }),
            });
            let mid = reference.at(t + 0.5 * period);
            let (a, flags) = tracker.command(&now, mid.a, period);
            v_lim += flags.velocity as usize;
            a_lim += flags.acceleration as usize;
            run.cup = Cup {
                p: tracker.p,
                v: tracker.v,
                a,
            };
            for _ in 0..par.substeps() {
                self.step(&mut run, h);
            }
            tracker.p = run.cup.p;
            tracker.v = run.cup.v;
            // Re-anchor the clock to avoid drift from summing h.
            run.t = (k + 1) as f64 * period;
            if !(run.ball.p.iter().all(|x| x.is_finite())
                && run.ball.v.iter().all(|x| x.is_finite()))
            {
                return Err(Error::Task(format!(
                    "ball-in-cup: the simulation became non-finite at t = {:.4} s",
                    run.t
                )));
            }
            now = reference.at(run.t);
        }
        let end_t = run.t;
        run.obs.sample(&Sample {
            t: end_t,
            commanded: now.p,
            cup: run.cup.p,
            ball: run.ball.p,
            ball_velocity: run.ball.v,
            taut: matches!(run.ball.mode, Mode::Taut { .. }),
        });
        let caught = self.inside(run.ball.p - run.cup.p);
        let (peak_v, peak_a) = reference.peaks(period);
        Ok(Summary {
            rim_crossing: run.first_down,
            closest: run.closest,
            caught,
            catch_time: if caught { run.last_entry } else { None },
            end_time: end_t,
            ball_final: arr(run.ball.p),
            cup_final: arr(run.cup.p),
            max_tracking_deviation: max_dev.sqrt(),
            max_tracking_deviation_time: max_dev_t,
            velocity_limited_time: v_lim as f64 * period,
            acceleration_limited_time: a_lim as f64 * period,
            peak_commanded_speed: peak_v,
            peak_commanded_acceleration: peak_a,
            contacts: run.contacts,
            string_snaps: run.snaps,
            max_string_excess: run.max_excess,
        })
    }

    fn initial_ball(&self, cup: &Cup, start: BallStart) -> Result<Ball> {
        let knot = cup.p + self.knot;
        match start {
            BallStart::Hanging => Ok(Ball {
                p: knot + V2::new(0.0, -self.reach),
                v: V2::zeros(),
                mode: Mode::Taut {
                    u: V2::new(0.0, -1.0),
                    omega: 0.0,
                },
            }),
            BallStart::At { position, velocity } => {
                let p = V2::new(position[0], position[1]);
                let v = V2::new(velocity[0], velocity[1]);
                if !(p.iter().chain(v.iter()).all(|x| x.is_finite())) {
                    return Err(Error::Task(
                        "ball-in-cup: the ball's start must be finite".into(),
                    ));
                }
                let r = p - knot;
                let len = r.norm();
                if len > self.reach * (1.0 + 1e-9) {
                    return Err(Error::Task(format!(
                        "ball-in-cup: the ball starts {len} m from the knot, beyond the string's reach {}",
                        self.reach
                    )));
                }
                if self.distance(p - cup.p).0 < 0.0 {
                    return Err(Error::Task(
                        "ball-in-cup: the ball starts inside the cup's wall".into(),
                    ));
                }
                let mut ball = Ball {
                    p,
                    v,
                    mode: Mode::Slack,
                };
                if len >= self.reach * (1.0 - 1e-9) {
                    let u = r / len;
                    let rel = v - cup.v;
                    if rel.dot(&u) >= -1e-12 {
                        let omega = rel.dot(&perp(u)) / self.reach;
                        let candidate = self.taut_ball(cup, u, omega);
                        if self.tension(&candidate, cup) >= 0.0 {
                            ball = candidate;
                        }
                    }
                }
                Ok(ball)
            }
        }
    }

    /// Cartesian state of a taut ball at (u, omega) about the knot.
    #[inline]
    fn taut_ball(&self, cup: &Cup, u: V2, omega: f64) -> Ball {
        Ball {
            p: cup.p + self.knot + u * self.reach,
            v: cup.v + perp(u) * (self.reach * omega),
            mode: Mode::Taut { u, omega },
        }
    }

    #[inline]
    fn drag_acc(&self, v: V2) -> V2 {
        if self.params.drag() == 0.0 {
            V2::zeros()
        } else {
            v * (-self.params.drag() * v.norm())
        }
    }

    /// String tension per unit mass of a taut ball (negative: it would go slack).
    #[inline]
    fn tension(&self, ball: &Ball, cup: &Cup) -> f64 {
        match ball.mode {
            Mode::Slack => 0.0,
            Mode::Taut { u, omega } => {
                let f = self.g + self.drag_acc(ball.v) - cup.a;
                f.dot(&u) + self.reach * omega * omega
            }
        }
    }

    /// One RK4 step of length `tau` from `ball` with the cup at `cup`.
    #[inline]
    fn advance(&self, ball: &Ball, cup: &Cup, tau: f64) -> Ball {
        match ball.mode {
            Mode::Slack => {
                let acc = |v: V2| self.g + self.drag_acc(v);
                let (p, v) = (ball.p, ball.v);
                let k1v = acc(v);
                let v2 = v + k1v * (0.5 * tau);
                let k2v = acc(v2);
                let v3 = v + k2v * (0.5 * tau);
                let k3v = acc(v3);
                let v4 = v + k3v * tau;
                let k4v = acc(v4);
                Ball {
                    p: p + (v + v2 * 2.0 + v3 * 2.0 + v4) * (tau / 6.0),
                    v: v + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (tau / 6.0),
                    mode: Mode::Slack,
                }
            }
            Mode::Taut { u, omega } => {
                // The pendulum on the moving knot in (u, omega), u the unit
                // vector knot -> ball: u' = omega perp(u),
                // omega' = (g + drag - a_knot) . perp(u) / L. The same ODE
                // as in the angle, without trigonometry; u is renormalized
                // after the step (its length drifts by O(tau^5)).
                let l = self.reach;
                let deriv = |s: f64, u: V2, om: f64| -> (V2, f64) {
                    let ut = perp(u);
                    let vb = cup.v + cup.a * s + ut * (l * om);
                    (ut * om, (self.g + self.drag_acc(vb) - cup.a).dot(&ut) / l)
                };
                let (k1u, k1o) = deriv(0.0, u, omega);
                let (k2u, k2o) = deriv(0.5 * tau, u + k1u * (0.5 * tau), omega + 0.5 * tau * k1o);
                let (k3u, k3o) = deriv(0.5 * tau, u + k2u * (0.5 * tau), omega + 0.5 * tau * k2o);
                let (k4u, k4o) = deriv(tau, u + k3u * tau, omega + tau * k3o);
                let u = u + (k1u + k2u * 2.0 + k3u * 2.0 + k4u) * (tau / 6.0);
                let omega = omega + tau / 6.0 * (k1o + 2.0 * k2o + 2.0 * k3o + k4o);
                self.taut_ball(&cup.after(tau), u / u.norm(), omega)
            }
        }
    }

    /// Signed distance from the ball's surface to the cup (negative: it
    /// penetrates) and the contact normal, from the ball's position relative
    /// to the rim centre.
    #[inline]
    fn distance(&self, rel: V2) -> (f64, V2) {
        let wx = self.params.wall_x();
        let bz = self.params.bottom_z();
        let top = self.wall_top;
        let rho = self.rho;
        // Far from the cup: no need for the exact distance.
        if rel.x.abs() > wx + rho + 0.05 || rel.y > top + rho + 0.05 || rel.y < bz - rho - 0.05 {
            return (f64::INFINITY, V2::zeros());
        }
        let zc = rel.y.clamp(bz, top);
        let candidates = [
            V2::new(-wx, zc),
            V2::new(wx, zc),
            V2::new(rel.x.clamp(-wx, wx), bz),
        ];
        let mut best = (f64::INFINITY, V2::zeros());
        for q in candidates {
            let d = rel - q;
            let n = d.norm();
            if n < best.0 {
                best = (n, d);
            }
        }
        let (n, d) = best;
        let normal = if n > 1e-12 {
            d / n
        } else if rel.y > bz + 1e-9 {
            // On a wall's centre line: push towards the cup's axis.
            V2::new(-rel.x.signum(), 0.0)
        } else {
            V2::new(0.0, 1.0)
        };
        (n - rho, normal)
    }

    /// The ball's centre is inside the cup (between the walls, below the rim,
    /// above the bottom).
    fn inside(&self, rel: V2) -> bool {
        rel.x.abs() < self.rim_inner && rel.y < 0.0 && rel.y > self.params.bottom_z()
    }

    #[inline]
    fn string_excess(&self, ball: &Ball, cup: &Cup) -> f64 {
        (ball.p - cup.p - self.knot).norm() - self.reach
    }

    /// Root of `f(advance(start, tau))` in (0, hi], given f(0) = f0 and
    /// f(hi) = f1 of opposite signs (Illinois false position).
    fn root(
        &self,
        start: &Ball,
        cup: &Cup,
        hi: f64,
        f0: f64,
        f1: f64,
        f: impl Fn(&Ball, &Cup) -> f64,
    ) -> f64 {
        let (mut a, mut b, mut fa, mut fb) = (0.0, hi, f0, f1);
        let mut side = 0i8;
        for _ in 0..100 {
            if (b - a) <= TIME_TOL {
                break;
            }
            let mut c = (a * fb - b * fa) / (fb - fa);
            if !(c > a && c < b) {
                c = 0.5 * (a + b);
            }
            let fc = f(&self.advance(start, cup, c), &cup.after(c));
            if fc == 0.0 {
                return c;
            }
            if (fc > 0.0) == (fb > 0.0) {
                b = c;
                fb = fc;
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            } else {
                a = c;
                fa = fc;
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            }
        }
        // The side past the event, so the event's condition holds there.
        b
    }

    /// Integrates one physics step of length `h`, splitting it at events.
    fn step<O: Observer>(&self, run: &mut Run<'_, O>, h: f64) {
        let mut rem = h;
        let mut events = 0;
        while rem > 0.0 {
            let start = run.ball;
            let cup = run.cup;
            let end = self.advance(&start, &cup, rem);
            let cup_end = cup.after(rem);
            // Earliest state-changing event in (0, rem].
            let mut hit: Option<(f64, EventKind)> = None;
            if events < MAX_EVENTS_PER_STEP {
                match start.mode {
                    Mode::Slack => {
                        let e1 = self.string_excess(&end, &cup_end);
                        if e1 > LENGTH_TOL {
                            let e0 = self.string_excess(&start, &cup);
                            let tau = if e0 >= -LENGTH_TOL {
                                0.0
                            } else {
                                self.root(&start, &cup, rem, e0, e1, |b, c| {
                                    self.string_excess(b, c)
                                })
                            };
                            hit = Some((tau, EventKind::Taut));
                        }
                        let s1 = self.distance(end.p - cup_end.p).0;
                        if s1 < 0.0 {
                            let s0 = self.distance(start.p - cup.p).0;
                            if s0 > 1e-9 {
                                let tau = self.root(&start, &cup, rem, s0, s1, |b, c| {
                                    self.distance(b.p - c.p).0
                                });
                                if hit.is_none_or(|(t, _)| tau < t) {
                                    hit = Some((tau, EventKind::Contact));
                                }
                            }
                        }
                    }
                    Mode::Taut { .. } => {
                        let t1 = self.tension(&end, &cup_end);
                        if t1 < 0.0 {
                            let t0 = self.tension(&start, &cup);
                            let tau = if t0 <= 0.0 {
                                0.0
                            } else {
                                self.root(&start, &cup, rem, t0, t1, |b, c| self.tension(b, c))
                            };
                            hit = Some((tau, EventKind::Slack));
                        }
                    }
                }
            }
            let Some((tau, kind)) = hit else {
                self.rim_events(run, &start, &cup, &end, &cup_end, rem);
                run.ball = end;
                run.cup = cup_end;
                run.t += rem;
                break;
            };
            events += 1;
            let (at, cup_at) = if tau > 0.0 {
                let at = self.advance(&start, &cup, tau);
                let cup_at = cup.after(tau);
                self.rim_events(run, &start, &cup, &at, &cup_at, tau);
                (at, cup_at)
            } else {
                (start, cup)
            };
            run.t += tau;
            run.cup = cup_at;
            run.ball = match kind {
                EventKind::Taut => {
                    run.snaps += 1;
                    self.snap_taut(&at, &cup_at)
                }
                EventKind::Contact => {
                    run.contacts += 1;
                    if run.first_down.is_none()
                        && self.params.config().score_at_rim_contact
                        && at.p.y > cup_at.p.y
                    {
                        run.first_down = Some(Crossing {
                            t: run.t,
                            ball: arr(at.p),
                            ball_velocity: arr(at.v),
                            cup: arr(cup_at.p),
                            rim_contact: true,
                        });
                    }
                    self.collide(&at, &cup_at, self.params.config().wall_restitution)
                }
                _ => Ball {
                    mode: Mode::Slack,
                    ..at
                },
            };
            run.obs.event(&Event {
                t: run.t,
                kind,
                ball: run.ball.p,
                cup: run.cup.p,
            });
            rem -= tau;
        }
        self.constrain(run);
        let rel = run.ball.p - run.cup.p;
        let d2 = rel.norm_squared();
        if d2 < run.closest.distance * run.closest.distance {
            let dist = d2.sqrt();
            run.closest = Approach {
                t: run.t,
                distance: dist,
                ball: arr(run.ball.p),
                cup: arr(run.cup.p),
            };
        }
    }

    /// Keeps the state admissible at a step end: a slack ball that ended
    /// inside a wall (a resting contact, or a contact the event cap left) is
    /// pushed out and loses its inward speed; a slack ball past the string's
    /// reach is pulled back.
    fn constrain<O: Observer>(&self, run: &mut Run<'_, O>) {
        let cup = run.cup;
        if let Mode::Slack = run.ball.mode {
            // A ball in a corner touches two segments: push it out of each.
            for _ in 0..3 {
                let (s, n) = self.distance(run.ball.p - cup.p);
                if s >= 0.0 {
                    break;
                }
                run.ball.p -= n * s;
                run.ball = self.collide(&run.ball, &cup, 0.0);
            }
            let excess = self.string_excess(&run.ball, &cup);
            if excess > 0.0 {
                run.max_excess = run.max_excess.max(excess);
                if excess > LENGTH_TOL {
                    run.ball = self.snap_taut(&run.ball, &cup);
                }
            }
        }
    }

    /// The string snaps taut: the ball is put at the string's reach and its
    /// outward radial speed relative to the knot is absorbed (or reflected
    /// by `string_restitution` when fast).
    fn snap_taut(&self, ball: &Ball, cup: &Cup) -> Ball {
        let knot = cup.p + self.knot;
        let r = ball.p - knot;
        let len = r.norm();
        if len <= 0.0 {
            return *ball;
        }
        let n = r / len;
        let rel = ball.v - cup.v;
        let vr = rel.dot(&n);
        let e = self.params.config().string_restitution;
        let p = knot + n * self.reach;
        if vr > REST_SPEED && e > 0.0 {
            return Ball {
                p,
                v: ball.v - n * ((1.0 + e) * vr),
                mode: Mode::Slack,
            };
        }
        let v = ball.v - n * vr.max(0.0);
        let omega = (v - cup.v).dot(&perp(n)) / self.reach;
        let taut = self.taut_ball(cup, n, omega);
        if vr >= 0.0 && self.tension(&taut, cup) >= 0.0 {
            taut
        } else {
            Ball {
                p,
                v,
                mode: Mode::Slack,
            }
        }
    }

    /// An impact with the cup: restitution along the normal (none below
    /// `REST_SPEED`) and Coulomb friction along the wall.
    fn collide(&self, ball: &Ball, cup: &Cup, restitution: f64) -> Ball {
        let (_, n) = self.distance(ball.p - cup.p);
        let rel = ball.v - cup.v;
        let vn = rel.dot(&n);
        if vn >= 0.0 {
            return *ball;
        }
        let e = if -vn > REST_SPEED { restitution } else { 0.0 };
        let jn = -(1.0 + e) * vn;
        let vt = rel - n * vn;
        let st = vt.norm();
        let friction = if st > 0.0 {
            vt * (-(self.params.config().wall_friction * jn).min(st) / st)
        } else {
            V2::zeros()
        };
        Ball {
            p: ball.p,
            v: ball.v + n * jn + friction,
            mode: ball.mode,
        }
    }

    /// Rim-height crossings of the ball's centre between `a` and `b`
    /// (a span `tau` long from `start`).
    fn rim_events<O: Observer>(
        &self,
        run: &mut Run<'_, O>,
        start: &Ball,
        cup: &Cup,
        b: &Ball,
        cup_b: &Cup,
        tau: f64,
    ) {
        let z0 = start.p.y - cup.p.y;
        let z1 = b.p.y - cup_b.p.y;
        let down = z0 > 0.0 && z1 <= 0.0;
        let up = z0 <= 0.0 && z1 > 0.0;
        if !(down || up) {
            return;
        }
        let s = if z1 == 0.0 {
            tau
        } else {
            self.root(start, cup, tau, z0, z1, |b, c| b.p.y - c.p.y)
        };
        let at = self.advance(start, cup, s);
        let cup_at = cup.after(s);
        let t = run.t + s;
        let within = (at.p.x - cup_at.p.x).abs() < self.rim_inner;
        let kind = match (down, within) {
            (true, true) => EventKind::Enter,
            (true, false) => EventKind::RimDown,
            (false, true) => EventKind::Exit,
            (false, false) => EventKind::RimUp,
        };
        if down && run.first_down.is_none() {
            run.first_down = Some(Crossing {
                t,
                ball: arr(at.p),
                ball_velocity: arr(at.v),
                cup: arr(cup_at.p),
                rim_contact: false,
            });
        }
        if kind == EventKind::Enter {
            run.last_entry = Some(t);
        }
        run.obs.event(&Event {
            t,
            kind,
            ball: at.p,
            cup: cup_at.p,
        });
    }
}
