//! The paper's DMP, Eq. (1)-(2), one independent system per dimension:
//!
//!   tau v' = K (x_g - x) - D v - K (x_g - x_0) s + K f(s),    tau x' = v,
//!   tau s' = -alpha s,     f(s) = sum_i w_i psi_i(s) s / sum_i psi_i(s),
//!   psi_i(s) = exp(-h_i (s - c_i)^2),
//!
//! with tau = alpha = 1 by default (as in the paper) and critical damping
//! D = 2 sqrt(K) unless given. Learning from a demonstration minimizes the
//! paper's J(w) = sum_s (f_target(s) - f(s))^2 with
//!
//!   f_target(s) = (tau v' + D v) / K - (x_g - x) + (x_g - x_0) s.
//!
//! The phase has the closed form s(t) = exp(-alpha t / tau), so the forcing
//! features are precomputed and a rollout is a fixed-step RK4 integration of
//! a linear system. Samples are at t = dt, 2 dt, ..., duration; phi(t) is the
//! normalized basis at the phase before each step.

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use psearch_core::error::check;
use psearch_core::limits;
use psearch_core::{
    BuildContext, BuildOptions, Error, PolicyConfig, PolicyRepresentation, Result, Trajectory,
};
use serde::{Deserialize, Serialize};

use crate::ijspeert::least_squares;
use crate::{Demonstration, kernels};

fn d_kernels() -> usize {
    10
}
fn d_stiffness() -> f64 {
    100.0
}
fn one() -> f64 {
    1.0
}

/// `[policy] type = "dmp"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpConfig {
    /// Kernels per dimension.
    #[serde(default = "d_kernels")]
    pub kernels: usize,
    /// CSV (time, positions) the weights, start, goal and duration are learned from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demonstration: Option<PathBuf>,
    /// Movement length, seconds (default: the demonstration's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Sample time, seconds (default: the demonstration's mean, else 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// K.
    #[serde(default = "d_stiffness")]
    pub stiffness: f64,
    /// D (default 2 sqrt(K): critical damping).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// Temporal scaling tau (1: the movement takes `duration`).
    #[serde(default = "one")]
    pub tau: f64,
    /// Phase decay rate.
    #[serde(default = "one")]
    pub alpha: f64,
    /// x_0 per dimension (default: the demonstration's first sample).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Vec<f64>>,
    /// x_g per dimension (default: the demonstration's last sample).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Vec<f64>>,
    /// Initial weights, dimension-major (overrides the learned ones).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
}

impl Default for DmpConfig {
    fn default() -> Self {
        DmpConfig {
            kernels: d_kernels(),
            demonstration: None,
            duration: None,
            dt: None,
            stiffness: d_stiffness(),
            damping: None,
            tau: 1.0,
            alpha: 1.0,
            start: None,
            goal: None,
            weights: None,
        }
    }
}

#[typetag::serde(name = "dmp")]
impl PolicyConfig for DmpConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn PolicyRepresentation>> {
        let ctx = ctx.options;
        Ok(Box::new(Dmp::new(self, ctx)?))
    }
}

/// The live DMP: start, goal and gains checked, the initial weights fitted,
/// the basis and forcing features precomputed.
#[derive(Debug, Clone)]
pub struct Dmp {
    kernels: usize,
    dt: f64,
    /// The configured (or demonstrated) movement length, s.
    duration: f64,
    k: f64,
    d: f64,
    tau: f64,
    start: Vec<f64>,
    goal: Vec<f64>,
    theta0: DVector<f64>,
    basis: DMatrix<f64>,
    /// Columns 0, 1, ..., 2 steps (contiguous): s psi / sum psi at t = column * dt / 2
    /// (the RK4 stages).
    features: DMatrix<f64>,
    /// s at the same half-step times.
    phase: Vec<f64>,
}

fn vector_key(key: &str, v: &[f64], dims: usize) -> Result<()> {
    check::length(key, v.len(), dims)?;
    check::all_finite(key, v).map(drop)
}

impl Dmp {
    /// Checks `cfg`, loads its demonstration (relative to `ctx.base_dir`)
    /// if it has one and fits the initial weights to it.
    pub fn new(cfg: &DmpConfig, ctx: &BuildOptions) -> Result<Self> {
        limits::count("kernels", cfg.kernels, limits::MAX_KERNELS)?;
        check::positive("stiffness", cfg.stiffness)?;
        check::positive("tau", cfg.tau)?;
        check::positive("alpha", cfg.alpha)?;
        let damping = match cfg.damping {
            Some(d) => check::non_negative("damping", d)?,
            None => 2.0 * cfg.stiffness.sqrt(),
        };
        // The sizes the config alone sets are checked before a
        // demonstration is read; the rest as soon as they are known.
        if let Some(duration) = cfg.duration
            && (cfg.dt.is_some() || cfg.demonstration.is_none())
        {
            let duration = check::positive("duration", duration)?;
            limits::steps(duration, check::positive("dt", cfg.dt.unwrap_or(0.01))?)?;
        }
        if let Some(s) = &cfg.start {
            limits::count("start", s.len(), limits::MAX_DIMS)?;
        }
        let demo = match &cfg.demonstration {
            Some(p) => Some(Demonstration::load(&ctx.resolve(p))?),
            None => None,
        };
        if let Some(d) = &demo {
            kernels::check_design_size(d, cfg.kernels)?;
        }
        let endpoint = |row: usize| -> Option<Vec<f64>> {
            demo.as_ref()
                .map(|d| (0..d.dims()).map(|j| d.positions()[(row, j)]).collect())
        };
        let start = cfg
            .start
            .clone()
            .or_else(|| endpoint(0))
            .ok_or_else(|| Error::param("start", "needed when there is no demonstration"))?;
        let last = demo.as_ref().map_or(0, |d| d.positions().nrows() - 1);
        let goal = cfg
            .goal
            .clone()
            .or_else(|| endpoint(last))
            .ok_or_else(|| Error::param("goal", "needed when there is no demonstration"))?;
        let dims = limits::count("start", start.len(), limits::MAX_DIMS)?;
        vector_key("start", &start, dims)?;
        vector_key("goal", &goal, dims)?;
        if let Some(d) = &demo
            && d.dims() != dims
        {
            return Err(Error::param(
                "demonstration",
                format!("has {} position columns, start/goal have {dims}", d.dims()),
            ));
        }
        let (duration, dt, steps) = timing(cfg, demo.as_ref())?;
        // The basis (steps rows) and the RK4 features (2 steps + 1 rows).
        kernels::check_basis_size(steps, cfg.kernels, 3)?;
        kernels::check_trajectory_size(steps, dims)?;
        let (c, h) = kernels::centres_and_widths(cfg.kernels, cfg.alpha / cfg.tau, duration);
        let phase_at = |t: f64| (-cfg.alpha * t / cfg.tau).exp();
        let phase: Vec<f64> = (0..=2 * steps)
            .map(|i| phase_at(i as f64 * dt / 2.0))
            .collect();
        let before_step: Vec<f64> = (0..steps).map(|t| phase[2 * t]).collect();
        let basis = kernels::normalized_basis(&before_step, &c, &h, 0.5);
        // Kernels whose centres merge (a fast phase decay over a long
        // movement) get infinite widths.
        let merged = || {
            format!(
                "{} with tau {} over {duration} s: the kernel centres merge and their widths are not finite",
                cfg.alpha, cfg.tau
            )
        };
        kernels::check_finite_basis(&basis, "alpha", merged)?;
        let mut features = kernels::normalized_basis(&phase, &c, &h, 0.5);
        kernels::check_finite_basis(&features, "alpha", merged)?;
        for (i, &s) in phase.iter().enumerate() {
            features.row_mut(i).scale_mut(s);
        }
        let mut dmp = Dmp {
            kernels: cfg.kernels,
            dt,
            duration,
            k: cfg.stiffness,
            d: damping,
            tau: cfg.tau,
            start,
            goal,
            theta0: DVector::zeros(dims * cfg.kernels),
            basis,
            features: features.transpose(),
            phase,
        };
        if let Some(d) = &demo {
            let phases: Vec<f64> = d.times().iter().map(|&t| phase_at(t)).collect();
            let mut design = kernels::normalized_basis(&phases, &c, &h, 0.5);
            for (i, &s) in phases.iter().enumerate() {
                design.row_mut(i).scale_mut(s);
            }
            dmp.theta0 = dmp.fit(d, &design, &phases)?;
        }
        if let Some(w) = &cfg.weights {
            vector_key("weights", w, dims * cfg.kernels)?;
            dmp.theta0 = DVector::from_column_slice(w);
        }
        Ok(dmp)
    }

    /// Minimizes J(w) per dimension. The demonstration's own start and goal
    /// define f_target; the fitted weights then generalize to any x_0, x_g.
    fn fit(
        &self,
        demo: &Demonstration,
        design: &DMatrix<f64>,
        phases: &[f64],
    ) -> Result<DVector<f64>> {
        let mut theta = DVector::zeros(self.theta0.len());
        let n = demo.positions().nrows();
        for dim in 0..self.start.len() {
            let x: Vec<f64> = demo.positions().column(dim).iter().copied().collect();
            let (x0, xg) = (x[0], x[n - 1]);
            let (xd, xdd) = demo.derivatives(dim)?;
            // v = tau x', tau v' = tau^2 x''
            let target = DVector::from_fn(n, |t, _| {
                (self.tau * self.tau * xdd[t] + self.d * self.tau * xd[t]) / self.k - (xg - x[t])
                    + (xg - x0) * phases[t]
            });
            let w = least_squares(design, &target, demo, dim)?;
            theta
                .rows_mut(dim * self.kernels, self.kernels)
                .copy_from(&w);
        }
        Ok(theta)
    }

    /// x_0 per dimension.
    pub fn start(&self) -> &[f64] {
        &self.start
    }
}

impl PolicyRepresentation for Dmp {
    fn dims(&self) -> usize {
        self.start.len()
    }
    fn kernels(&self) -> usize {
        self.kernels
    }
    fn steps(&self) -> usize {
        self.basis.nrows()
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    /// The configured `duration` (else the demonstration's), not
    /// `steps * dt`: steps is `duration / dt` rounded.
    fn duration(&self) -> f64 {
        self.duration
    }
    /// x_g.
    fn goal(&self) -> Option<DVector<f64>> {
        Some(DVector::from_column_slice(&self.goal))
    }
    fn initial_theta(&self) -> DVector<f64> {
        self.theta0.clone()
    }
    fn basis(&self) -> &DMatrix<f64> {
        &self.basis
    }

    fn rollout_into(&self, theta: &DVector<f64>, out: &mut Trajectory) -> Result<()> {
        let (dims, nk, steps) = (self.dims(), self.kernels, self.steps());
        kernels::check_rollout("dmp", theta, out, dims, nk, steps)?;
        let (k, dmp_d, tau, h) = (self.k, self.d, self.tau, self.dt);
        for dim in 0..dims {
            let w = theta.rows(dim * nk, nk);
            let (x0, g) = (self.start[dim], self.goal[dim]);
            // Forcing input K f(s) - K (g - x0) s at each half-step time.
            let drive =
                |i: usize| k * self.features.column(i).dot(&w) - k * (g - x0) * self.phase[i];
            // dx/dt = v / tau,  dv/dt = (K (g - x) - D v + drive) / tau
            let accel = |x: f64, v: f64, u: f64| (k * (g - x) - dmp_d * v + u) / tau;
            let (mut x, mut v) = (x0, 0.0);
            let mut u0 = drive(0);
            for t in 0..steps {
                let (uh, u1) = (drive(2 * t + 1), drive(2 * t + 2));
                let (k1x, k1v) = (v / tau, accel(x, v, u0));
                let (k2x, k2v) = (
                    (v + 0.5 * h * k1v) / tau,
                    accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v, uh),
                );
                let (k3x, k3v) = (
                    (v + 0.5 * h * k2v) / tau,
                    accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v, uh),
                );
                let (k4x, k4v) = ((v + h * k3v) / tau, accel(x + h * k3x, v + h * k3v, u1));
                x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
                out.positions[(t, dim)] = x;
                out.velocities[(t, dim)] = v / tau;
                out.accelerations[(t, dim)] = accel(x, v, u1) / tau;
                u0 = u1;
            }
        }
        Ok(())
    }
}

/// The movement's duration, sample time and number of samples: the
/// config's, else the demonstration's (a DMP without one needs a duration).
fn timing(cfg: &DmpConfig, demo: Option<&Demonstration>) -> Result<(f64, f64, usize)> {
    let duration = match (cfg.duration, demo) {
        (Some(t), _) => check::positive("duration", t)?,
        (None, Some(d)) => d.duration(),
        (None, None) => {
            return Err(Error::param(
                "duration",
                "needed when there is no demonstration",
            ));
        }
    };
    let dt = match (cfg.dt, demo) {
        (Some(dt), _) => check::positive("dt", dt)?,
        (None, Some(d)) => d.mean_dt(),
        (None, None) => 0.01,
    };
    // DMP samples are at dt, 2 dt, ..., duration: one fewer than
    // limits::steps counts (it includes t = 0).
    let steps = limits::steps(duration, dt).map_err(|e| match (e, cfg.dt, demo) {
        (Error::InvalidParameter { key, reason }, None, Some(_)) => Error::param(
            key,
            format!("{reason}; dt is the demonstration's mean sample time, give a larger one"),
        ),
        (e, ..) => e,
    })? - 1;
    if steps < 2 {
        return Err(Error::param(
            "dt",
            format!("{dt} leaves fewer than 2 samples in {duration} s"),
        ));
    }
    Ok((duration, dt, steps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn plain(duration: f64, kernels: usize, start: f64, goal: f64) -> DmpConfig {
        DmpConfig {
            kernels,
            duration: Some(duration),
            dt: Some(0.002),
            start: Some(vec![start]),
            goal: Some(vec![goal]),
            ..Default::default()
        }
    }

    #[test]
    fn zero_weights_match_the_closed_form() {
        // e = x - g solves e'' + D e' + K e = -K (g - x0) e^{-alpha t} (tau = 1):
        // e = A e^{-alpha t} + (C1 + C2 t) e^{-w t}, w = sqrt(K), D = 2 w,
        // A = -K (g - x0) / (alpha^2 - D alpha + K), C1 = e0 - A, C2 = alpha A + w C1.
        let (x0, g, kk, alpha) = (0.2f64, 1.5f64, 100.0f64, 1.0f64);
        let p = Dmp::new(&plain(3.0, 8, x0, g), &BuildOptions::default()).unwrap();
        let tr = p.rollout(&DVector::zeros(8)).unwrap();
        let w = kk.sqrt();
        let a = -kk * (g - x0) / (alpha * alpha - 2.0 * w * alpha + kk);
        let c1 = (x0 - g) - a;
        let c2 = alpha * a + w * c1;
        for t in 0..tr.steps() {
            let time = tr.time(t);
            let e = a * (-alpha * time).exp() + (c1 + c2 * time) * (-w * time).exp();
            assert!((tr.positions[(t, 0)] - (g + e)).abs() < 1e-8, "t={time}");
        }
    }

    #[test]
    fn learning_from_a_demonstration_reproduces_it() {
        // A minimum-jerk reach with a dip, at rest at both ends (as a
        // demonstration is): not produced by a DMP.
        let dur = 2.0;
        let mut csv = String::from("t,x,z\n");
        for i in 0..=400 {
            let t = i as f64 * dur / 400.0;
            let s = t / dur;
            let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            csv += &format!(
                "{t},{},{}\n",
                0.1 + 0.5 * mj,
                0.8 - 0.2 * (std::f64::consts::PI * s).sin().powi(2)
            );
        }
        let dir = std::env::temp_dir().join(format!("psearch-dmp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("demo.csv"), &csv).unwrap();
        let cfg = DmpConfig {
            kernels: 25,
            demonstration: Some("demo.csv".into()),
            ..Default::default()
        };
        let p = Dmp::new(
            &cfg,
            &BuildOptions {
                base_dir: dir,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!((p.dims(), p.steps()), (2, 400));
        let tr = p.rollout(&p.initial_theta()).unwrap();
        let demo = Demonstration::parse(&csv).unwrap();
        // Without a configured duration and goal: the demonstration's.
        assert_eq!(p.duration(), demo.duration());
        assert_eq!(p.duration(), dur);
        let last = demo.positions().row(400).transpose();
        assert_eq!(p.goal(), Some(last));
        let mut worst: f64 = 0.0;
        for t in 0..tr.steps() {
            for d in 0..2 {
                worst = worst.max((tr.positions[(t, d)] - demo.positions()[(t + 1, d)]).abs());
            }
        }
        assert!(worst < 2e-3, "worst deviation {worst} m");
    }

    #[test]
    fn duration_and_goal_are_the_configured_ones() {
        // 1 s in 3 ms steps: 333 samples, the last at 0.999 s.
        let cfg = DmpConfig {
            duration: Some(1.0),
            dt: Some(0.003),
            start: Some(vec![0.2, -0.1]),
            goal: Some(vec![1.5, 0.4]),
            ..Default::default()
        };
        let p: Box<dyn PolicyRepresentation> = cfg.build(&BuildContext::standalone()).unwrap();
        assert_eq!(p.steps(), 333);
        assert!((p.steps() as f64 * p.dt() - 0.999).abs() < 1e-12);
        assert_eq!(p.duration(), 1.0);
        assert_eq!(p.goal(), Some(DVector::from_vec(vec![1.5, 0.4])));
    }

    #[test]
    fn missing_start_without_demonstration_names_the_key() {
        let cfg = DmpConfig {
            duration: Some(1.0),
            ..Default::default()
        };
        let e = Dmp::new(&cfg, &BuildOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("start"), "{e}");
        let e = Dmp::new(
            &DmpConfig {
                stiffness: -1.0,
                ..plain(1.0, 3, 0.0, 1.0)
            },
            &BuildOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("stiffness"), "{e}");
    }

    #[test]
    fn sizes_are_refused_before_anything_is_allocated() {
        for (cfg, key) in [
            (
                DmpConfig {
                    dt: Some(1e-300),
                    ..plain(1.0, 10, 0.0, 1.0)
                },
                "dt: ",
            ),
            (
                DmpConfig {
                    dt: Some(1e-12),
                    ..plain(1.0, 10, 0.0, 1.0)
                },
                "dt: ",
            ),
            (plain(1e9, 10, 0.0, 1.0), "dt: "),
            (
                DmpConfig {
                    dt: None,
                    ..plain(1e9, 10, 0.0, 1.0)
                },
                "dt: ",
            ),
            (plain(1.0, 1_000_000, 0.0, 1.0), "kernels: 1000000 is over"),
            (plain(1.0, 3000, 0.0, 1.0), "kernels: 3000 is over"),
            (
                DmpConfig {
                    dt: Some(1e-5),
                    ..plain(1.0, 1000, 0.0, 1.0)
                },
                "kernels: 1000 kernels x 100000 samples",
            ),
            (
                DmpConfig {
                    start: Some(vec![0.0; 1001]),
                    goal: Some(vec![1.0; 1001]),
                    ..plain(1.0, 10, 0.0, 1.0)
                },
                "start: 1001 is over",
            ),
        ] {
            let t = std::time::Instant::now();
            let e = Dmp::new(&cfg, &BuildOptions::default())
                .unwrap_err()
                .to_string();
            assert!(t.elapsed().as_millis() < 500, "{e}");
            assert!(e.starts_with(key), "{e}");
        }
    }

    #[test]
    fn a_demonstration_too_finely_sampled_says_dt_came_from_it() {
        let mut csv = String::from("t,x\n");
        for i in 0..=1_000_001 {
            csv += &format!("{},0\n", i as f64 * 1e-3);
        }
        let dir = std::env::temp_dir().join(format!("psearch-dmp-fine-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("demo.csv"), &csv).unwrap();
        let cfg = DmpConfig {
            kernels: 1,
            demonstration: Some("demo.csv".into()),
            ..Default::default()
        };
        let options = BuildOptions {
            base_dir: dir,
            ..Default::default()
        };
        let e = Dmp::new(&cfg, &options).unwrap_err().to_string();
        assert!(
            e.starts_with("dt: ") && e.contains("the demonstration's mean sample time"),
            "{e}"
        );
    }

    #[test]
    fn merged_kernel_centres_are_refused_not_run() {
        let cfg = DmpConfig {
            alpha: 1000.0,
            ..plain(1.0, 10, 0.0, 1.0)
        };
        let e = Dmp::new(&cfg, &BuildOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("alpha: 1000 with tau 1"), "{e}");
        // A fast but representable decay still builds.
        Dmp::new(
            &DmpConfig {
                alpha: 20.0,
                ..plain(1.0, 10, 0.0, 1.0)
            },
            &BuildOptions::default(),
        )
        .unwrap();
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The forcing term vanishes with the phase, so any weights end at
        /// the goal, and a new start and goal are reached the same way.
        #[test]
        fn reaches_its_goal_for_any_weights(
            w in proptest::collection::vec(-300.0f64..300.0, 6),
            x0 in -1.0f64..1.0,
            g in -1.0f64..1.0,
        ) {
            let p = Dmp::new(&plain(16.0, 6, x0, g), &BuildOptions::default()).unwrap();
            let tr = p.rollout(&DVector::from_vec(w)).unwrap();
            let end = tr.positions[(tr.steps() - 1, 0)];
            prop_assert!((end - g).abs() < 1e-3, "ended at {} for goal {}", end, g);
        }
    }
}
