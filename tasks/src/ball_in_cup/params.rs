//! The `[task] type = "ball-in-cup"` table ([`BallInCupConfig`], plain
//! data) and its validated form ([`Params`], the only thing the simulation
//! accepts).
//!
//! This module is the root of the ball-in-cup modules' dependencies: it
//! uses nothing else in `ball_in_cup`, and `tracking`, `sim`, `score` and
//! the task use it.

use psearch_core::error::check;
use psearch_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// The paper's alpha of the reward r = exp(-alpha d^2), per mm^2: the
/// default of [`BallInCupConfig::reward_alpha`].
pub const ALPHA: f64 = 0.01;

/// Which way along x the ball is swung over the cup: a positive `d` means
/// the ball came down beyond the cup in this direction ("too far").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum SwingDirection {
    /// `"+x"`: the ball is swung towards +x; landing at larger x is too far.
    #[default]
    #[serde(rename = "+x")]
    PlusX,
    /// `"-x"`: the ball is swung towards -x; landing at smaller x is too far.
    #[serde(rename = "-x")]
    MinusX,
}

impl SwingDirection {
    /// +1 or -1: the factor that turns an x offset into a signed d
    /// (positive: too far).
    pub fn sign(self) -> f64 {
        match self {
            SwingDirection::PlusX => 1.0,
            SwingDirection::MinusX => -1.0,
        }
    }
}

/// Physical and numerical parameters of the simulation, all in SI units
/// (metres, seconds, kilograms). Every field has a default; unknown fields
/// are refused. This is unchecked data: [`Params::new`] checks it, and
/// only a [`Params`] can be simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BallInCupConfig {
    /// alpha of the reward r = exp(-alpha d^2), per mm^2 (paper: 0.01).
    /// Changing it and `psearch rescore` replays a run under another alpha.
    pub reward_alpha: f64,
    /// Gravity along -z, m/s^2.
    pub gravity: f64,
    /// Ball diameter (paper: 40 mm).
    pub ball_diameter: f64,
    /// Ball mass (paper: 33.3 g). Only drag depends on it.
    pub ball_mass: f64,
    /// String length from the knot beneath the cup's bottom to the ball's
    /// surface (paper: 320 mm). The ball's centre is at most
    /// `string_length + ball_diameter / 2` from the knot.
    pub string_length: f64,
    /// Inner diameter of the rim (paper: 70 mm).
    pub rim_diameter: f64,
    /// Inner depth of the cup, rim to bottom (not in the paper).
    pub cup_depth: f64,
    /// Thickness of the cup's walls and bottom.
    pub wall_thickness: f64,
    /// Coefficient of restitution of ball-cup impacts, in [0, 1].
    pub wall_restitution: f64,
    /// Coulomb friction coefficient of ball-cup impacts.
    pub wall_friction: f64,
    /// Coefficient of restitution of the string when it snaps taut, in [0, 1]
    /// (0: the ball's outward radial speed is absorbed).
    pub string_restitution: f64,
    /// Drag coefficient of the ball (0 turns air drag off).
    pub drag_coefficient: f64,
    /// Air density, kg/m^3.
    pub air_density: f64,
    /// Cartesian speed limit of the end-effector, m/s.
    pub max_velocity: f64,
    /// Cartesian acceleration limit of the end-effector, m/s^2.
    pub max_acceleration: f64,
    /// Natural frequency of the end-effector's tracking loop, Hz.
    pub tracking_frequency: f64,
    /// Damping ratio of the tracking loop.
    pub tracking_damping: f64,
    /// Period of the tracking controller (the robot's command rate), s.
    pub control_period: f64,
    /// Integration step of the ball; must divide `control_period`.
    pub time_step: f64,
    /// Time the cup is held at the trajectory's last sample after the
    /// movement, before the catch is judged, s.
    pub settle_time: f64,
    /// `"+x"` or `"-x"`: the direction in which a positive d is "too far".
    pub swing_direction: SwingDirection,
    /// `false` (the benchmark's definition): t_c is when the ball's centre
    /// passes down through the rim height, so a ball that bounces off the
    /// rim is scored where it comes down afterwards. `true`: t_c is also the
    /// moment the ball first touches the cup while its centre is above the
    /// rim height (a hit on the rim), when that comes first.
    pub score_at_rim_contact: bool,
    /// `false` (default): a command over `max_velocity` or
    /// `max_acceleration` is executed saturated, and scored like any other.
    /// `true`: such a rollout is refused, as the robot's safety gate refuses
    /// it before anything moves: return 0 and no success (its measurement
    /// still says what the saturated execution would have done).
    pub refuse_over_limits: bool,
}

impl Default for BallInCupConfig {
    fn default() -> Self {
        BallInCupConfig {
            reward_alpha: ALPHA,
            gravity: 9.81,
            ball_diameter: 0.040,
            ball_mass: 0.0333,
            string_length: 0.320,
            rim_diameter: 0.070,
            cup_depth: 0.080,
            wall_thickness: 0.002,
            wall_restitution: 0.4,
            wall_friction: 0.3,
            string_restitution: 0.0,
            drag_coefficient: 0.47,
            air_density: 1.2,
            max_velocity: 1.7,
            max_acceleration: 12.0,
            tracking_frequency: 8.0,
            tracking_damping: 1.0,
            control_period: 0.001,
            time_step: 0.001,
            settle_time: 0.5,
            swing_direction: SwingDirection::PlusX,
            score_at_rim_contact: false,
            refuse_over_limits: false,
        }
    }
}

/// Longest movement (trajectory plus settle time) simulated, s.
pub const MAX_DURATION: f64 = 3600.0;

/// The parameters after validation, with the derived quantities the
/// integrator uses. The fields are private: a `Params` exists only if
/// [`Params::new`] accepted its config, and deserializing one (from the
/// same keys as [`BallInCupConfig`]) runs the same checks.
///
/// ```
/// use psearch_tasks::ball_in_cup::{BallInCupConfig, Params};
/// let bad = BallInCupConfig { gravity: -9.81, ..Default::default() };
/// assert!(Params::new(&bad).is_err());
/// let p: Result<Params, _> = toml::from_str("gravity = -9.81");
/// assert!(p.unwrap_err().to_string().contains("gravity"));
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "BallInCupConfig", into = "BallInCupConfig")]
pub struct Params {
    config: BallInCupConfig,
    ball_radius: f64,
    reach: f64,
    wall_x: f64,
    wall_half: f64,
    bottom_z: f64,
    knot: [f64; 2],
    drag: f64,
    kp: f64,
    kd: f64,
    substeps: usize,
    h: f64,
}

impl Params {
    /// Checks every value of `config` (errors name the field) and derives
    /// the integrator's constants.
    pub fn new(config: &BallInCupConfig) -> Result<Params> {
        let c = config;
        check::positive("reward_alpha", c.reward_alpha)?;
        check::positive("gravity", c.gravity)?;
        check::positive("ball_diameter", c.ball_diameter)?;
        check::positive("ball_mass", c.ball_mass)?;
        check::positive("string_length", c.string_length)?;
        check::positive("rim_diameter", c.rim_diameter)?;
        check::positive("cup_depth", c.cup_depth)?;
        check::non_negative("wall_thickness", c.wall_thickness)?;
        check::in_range("wall_restitution", c.wall_restitution, 0.0, 1.0)?;
        check::non_negative("wall_friction", c.wall_friction)?;
        check::in_range("string_restitution", c.string_restitution, 0.0, 1.0)?;
        check::non_negative("drag_coefficient", c.drag_coefficient)?;
        check::non_negative("air_density", c.air_density)?;
        check::positive("max_velocity", c.max_velocity)?;
        check::positive("max_acceleration", c.max_acceleration)?;
        check::positive("tracking_frequency", c.tracking_frequency)?;
        check::positive("tracking_damping", c.tracking_damping)?;
        check::positive("control_period", c.control_period)?;
        check::positive("time_step", c.time_step)?;
        check::non_negative("settle_time", c.settle_time)?;
        let substeps = check_timing(c)?;
        let omega = 2.0 * std::f64::consts::PI * c.tracking_frequency;
        // The discrete PD loop (zero-order hold) needs omega * period well
        // below 1 to behave like its continuous model.
        if omega * c.control_period > 0.5 {
            return Err(Error::param(
                "tracking_frequency",
                format!(
                    "{} Hz is too high for control_period {} s (2 pi f T must be <= 0.5)",
                    c.tracking_frequency, c.control_period
                ),
            ));
        }
        let ball_radius = c.ball_diameter / 2.0;
        if c.ball_diameter >= c.rim_diameter {
            return Err(Error::param(
                "ball_diameter",
                format!(
                    "the ball ({} m) must be narrower than the rim (rim_diameter {} m) to fit in the cup",
                    c.ball_diameter, c.rim_diameter
                ),
            ));
        }
        if c.cup_depth < c.ball_diameter {
            return Err(Error::param(
                "cup_depth",
                format!(
                    "must be at least the ball's diameter ({} m) to hold it, got {}",
                    c.ball_diameter, c.cup_depth
                ),
            ));
        }
        let wall_half = c.wall_thickness / 2.0;
        let wall_x = c.rim_diameter / 2.0 + wall_half;
        let bottom_z = -(c.cup_depth + wall_half);
        let knot = [0.0, -(c.cup_depth + c.wall_thickness)];
        let reach = c.string_length + ball_radius;
        // A taut string must keep the ball clear of the cup: the integrator
        // handles cup contacts only while the string is slack.
        let far_corner = (wall_x.powi(2) + (knot[1]).powi(2)).sqrt();
        if reach - ball_radius - wall_half <= far_corner * 1.05 {
            return Err(Error::param(
                "string_length",
                format!(
                    "must be longer than the cup ({:.3} m from the knot to the rim), got {}",
                    far_corner, c.string_length
                ),
            ));
        }
        // The ball must not cross a wall (plus ball) in one step at a
        // speed of 20 m/s.
        if 20.0 * c.time_step > ball_radius + wall_half {
            return Err(Error::param(
                "time_step",
                format!(
                    "{} s is too long: a ball at 20 m/s would move farther than its radius in one step",
                    c.time_step
                ),
            ));
        }
        let area = std::f64::consts::PI * ball_radius * ball_radius;
        let drag = 0.5 * c.air_density * c.drag_coefficient * area / c.ball_mass;
        Ok(Params {
            config: c.clone(),
            ball_radius,
            reach,
            wall_x,
            wall_half,
            bottom_z,
            knot,
            drag,
            kp: omega * omega,
            kd: 2.0 * c.tracking_damping * omega,
            substeps: substeps as usize,
            h: c.control_period / substeps,
        })
    }

    /// The config these parameters were checked from.
    #[inline]
    pub fn config(&self) -> &BallInCupConfig {
        &self.config
    }

    /// alpha of the reward r = exp(-alpha d^2), per mm^2.
    #[inline]
    pub fn reward_alpha(&self) -> f64 {
        self.config.reward_alpha
    }

    /// Gravity along -z, m/s^2.
    #[inline]
    pub fn gravity(&self) -> f64 {
        self.config.gravity
    }

    /// Ball radius, m.
    #[inline]
    pub fn ball_radius(&self) -> f64 {
        self.ball_radius
    }

    /// Largest distance from the knot to the ball's centre (string length
    /// plus ball radius), m.
    #[inline]
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// Half the distance between the centre lines of the cup's two walls, m.
    #[inline]
    pub fn wall_x(&self) -> f64 {
        self.wall_x
    }

    /// Half the wall thickness, m.
    #[inline]
    pub fn wall_half(&self) -> f64 {
        self.wall_half
    }

    /// Height of the bottom's centre line relative to the rim (negative), m.
    #[inline]
    pub fn bottom_z(&self) -> f64 {
        self.bottom_z
    }

    /// The knot (where the string is tied, beneath the bottom) relative to
    /// the rim centre, (x, z) in m.
    #[inline]
    pub fn knot(&self) -> [f64; 2] {
        self.knot
    }

    /// Quadratic air drag per unit mass, 1/m: a_drag = -drag |v| v.
    #[inline]
    pub fn drag(&self) -> f64 {
        self.drag
    }

    /// Proportional gain of the tracking loop, omega^2 in 1/s^2.
    #[inline]
    pub fn kp(&self) -> f64 {
        self.kp
    }

    /// Derivative gain of the tracking loop, 2 zeta omega in 1/s.
    #[inline]
    pub fn kd(&self) -> f64 {
        self.kd
    }

    /// Physics steps per control period.
    #[inline]
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The physics step actually integrated, `control_period / substeps`, s
    /// (equal to `time_step` up to rounding).
    #[inline]
    pub fn physics_step(&self) -> f64 {
        self.h
    }
}

impl TryFrom<BallInCupConfig> for Params {
    type Error = Error;

    fn try_from(config: BallInCupConfig) -> Result<Params> {
        Params::new(&config)
    }
}

impl From<Params> for BallInCupConfig {
    fn from(params: Params) -> BallInCupConfig {
        params.config
    }
}

/// The settle time, control period and time step: the step divides the
/// period into a whole number of substeps (returned), at most a million.
fn check_timing(c: &BallInCupConfig) -> Result<f64> {
    if c.settle_time > MAX_DURATION {
        return Err(Error::param(
            "settle_time",
            format!("must be at most {MAX_DURATION} s, got {}", c.settle_time),
        ));
    }
    if c.control_period > 0.01 {
        return Err(Error::param(
            "control_period",
            format!(
                "must be at most 0.01 s (a robot's command period), got {}",
                c.control_period
            ),
        ));
    }
    if c.time_step > c.control_period * (1.0 + 1e-9) {
        return Err(Error::param(
            "time_step",
            format!(
                "must not exceed control_period ({} s), got {}",
                c.control_period, c.time_step
            ),
        ));
    }
    let ratio = c.control_period / c.time_step;
    let substeps = ratio.round();
    if (ratio - substeps).abs() > 1e-6 * ratio || substeps < 1.0 {
        return Err(Error::param(
            "time_step",
            format!(
                "must divide control_period ({} s) into a whole number of steps, got {} ({ratio:.4} steps)",
                c.control_period, c.time_step
            ),
        ));
    }
    if substeps > 1e6 {
        return Err(Error::param(
            "time_step",
            format!(
                "is too small ({} s): over a million steps per control period",
                c.time_step
            ),
        ));
    }
    Ok(substeps)
}
