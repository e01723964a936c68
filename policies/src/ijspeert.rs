//! The Schaal-Ijspeert-Hoffmann (2007) discrete movement primitive ("dcp"),
//! exactly as the trajectory-fitting benchmark uses it
//! (../shared/benchmarks/trajectory-fit.md), per dimension:
//!
//!   z' = tau (alpha_z (beta_z (g - y) - z) + f),   y' = tau z,
//!   x' = -tau alpha_x x,                           g' = alpha_g (G - g),
//!   f  = s x sum_k w_k psi_k(x) / (sum_k psi_k(x) + 1e-10),  s = 1,
//!   psi_k(x) = exp(-0.5 h_k (x - c_k)^2),
//!
//! with alpha_z = 25, beta_z = alpha_z / 4, alpha_x = alpha_z / 3,
//! alpha_g = alpha_z / 2 and tau = 0.5 / T. Explicit Euler, in that order,
//! psi at the current phase; sample i is the state after the i-th step and
//! phi(i) the normalized basis at the phase before it.

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use psearch_core::error::check;
use psearch_core::limits;
use psearch_core::{
    BuildContext, BuildOptions, Error, PolicyConfig, PolicyRepresentation, Result, Trajectory,
};
use serde::{Deserialize, Serialize};

use crate::Demonstration;
use crate::demonstration::show;
use crate::kernels;

fn d_kernels() -> usize {
    10
}
fn d_duration() -> f64 {
    1.0
}
fn d_dt() -> f64 {
    0.005
}
fn d_alpha_z() -> f64 {
    25.0
}
fn d_nominal() -> f64 {
    0.5
}

/// `[policy] type = "ijspeert"`. Defaults are the benchmark's.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IjspeertConfig {
    /// Kernels per dimension (default 10).
    #[serde(default = "d_kernels")]
    pub kernels: usize,
    /// Episode length T, seconds.
    #[serde(default = "d_duration")]
    pub duration: f64,
    /// Integration and sample step, seconds (default 0.005).
    #[serde(default = "d_dt")]
    pub dt: f64,
    /// y0 per dimension (default: the demonstration's first sample, else `[0]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Vec<f64>>,
    /// G per dimension (default: the demonstration's last sample, else `[1]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Vec<f64>>,
    /// alpha_z, the transformation system's gain (default 25);
    /// beta_z, alpha_x and alpha_g follow from it.
    #[serde(default = "d_alpha_z")]
    pub alpha_z: f64,
    /// The primitive's nominal length; tau = nominal_duration / duration.
    #[serde(default = "d_nominal")]
    pub nominal_duration: f64,
    /// Initial weights, dimension-major (default: zeros, or fitted to the demonstration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
    /// Fit the initial weights to this CSV (time, positions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demonstration: Option<PathBuf>,
}

impl Default for IjspeertConfig {
    fn default() -> Self {
        IjspeertConfig {
            kernels: d_kernels(),
            duration: d_duration(),
            dt: d_dt(),
            start: None,
            goal: None,
            alpha_z: d_alpha_z(),
            nominal_duration: d_nominal(),
            weights: None,
            demonstration: None,
        }
    }
}

#[typetag::serde(name = "ijspeert")]
impl PolicyConfig for IjspeertConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn PolicyRepresentation>> {
        let ctx = ctx.options;
        Ok(Box::new(Ijspeert::new(self, ctx)?))
    }
}

/// The live primitive, with its basis and forcing features precomputed
/// (the phase is the same for every rollout, so only the weights vary).
#[derive(Debug, Clone)]
pub struct Ijspeert {
    kernels: usize,
    dt: f64,
    /// The configured episode length T, s.
    duration: f64,
    tau: f64,
    alpha_z: f64,
    beta_z: f64,
    alpha_g: f64,
    start: Vec<f64>,
    goal: Vec<f64>,
    theta0: DVector<f64>,
    /// phi(t) = psi / sum psi at the phase before step t+1.
    basis: DMatrix<f64>,
    /// x psi / (sum psi + 1e-10), one column per step (contiguous): f = features_t . w.
    features: DMatrix<f64>,
    centres: Vec<f64>,
    widths: Vec<f64>,
}

impl Ijspeert {
    /// Checks `cfg`, loads its demonstration (relative to `ctx.base_dir`)
    /// if it has one and fits the initial weights to it.
    pub fn new(cfg: &IjspeertConfig, ctx: &BuildOptions) -> Result<Self> {
        limits::count("kernels", cfg.kernels, limits::MAX_KERNELS)?;
        check::positive("duration", cfg.duration)?;
        check::positive("dt", cfg.dt)?;
        check::positive("alpha_z", cfg.alpha_z)?;
        check::positive("nominal_duration", cfg.nominal_duration)?;
        if cfg.dt > cfg.duration {
            return Err(Error::param(
                "dt",
                format!("{} is longer than duration {}", cfg.dt, cfg.duration),
            ));
        }
        // Every size is checked before anything is allocated.
        let steps = limits::steps(cfg.duration, cfg.dt)?;
        kernels::check_basis_size(steps, cfg.kernels, 2)?;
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
        // Explicit start/goal generalize a demonstration to new end points.
        let endpoint = |last: bool, fallback: f64| -> Vec<f64> {
            match &demo {
                Some(d) => {
                    let row = if last { d.positions().nrows() - 1 } else { 0 };
                    (0..d.dims()).map(|j| d.positions()[(row, j)]).collect()
                }
                None => vec![fallback],
            }
        };
        let start = cfg.start.clone().unwrap_or_else(|| endpoint(false, 0.0));
        let goal = cfg.goal.clone().unwrap_or_else(|| endpoint(true, 1.0));
        let dims = limits::count("start", start.len(), limits::MAX_DIMS)?;
        kernels::check_trajectory_size(steps, dims)?;
        check::length("goal", goal.len(), dims)?;
        check::all_finite("start", &start)?;
        check::all_finite("goal", &goal)?;
        let alpha_z = cfg.alpha_z;
        let alpha_x = alpha_z / 3.0;
        let tau = cfg.nominal_duration / cfg.duration;
        let (c, h) = kernels::centres_and_widths(cfg.kernels, alpha_x, cfg.nominal_duration);
        // Phase before each step: x_t = (1 - dt tau alpha_x)^t (explicit Euler).
        let phases: Vec<f64> = (0..steps)
            .scan(1.0, |x, _| {
                let now = *x;
                *x += -tau * alpha_x * *x * cfg.dt;
                Some(now)
            })
            .collect();
        let basis = kernels::normalized_basis(&phases, &c, &h, 0.5);
        // Explicit Euler on the phase is unstable for dt tau alpha_x > 2.
        kernels::check_finite_basis(&basis, "alpha_z", || {
            format!(
                "{alpha_z} with dt {} and tau {tau}: the phase x or a kernel width is not finite",
                cfg.dt
            )
        })?;
        let mut features = basis.clone();
        for (t, &x) in phases.iter().enumerate() {
            features.row_mut(t).scale_mut(x);
        }
        let mut p = Ijspeert {
            kernels: cfg.kernels,
            dt: cfg.dt,
            duration: cfg.duration,
            tau,
            alpha_z,
            beta_z: alpha_z / 4.0,
            alpha_g: alpha_z / 2.0,
            start,
            goal,
            theta0: DVector::zeros(dims * cfg.kernels),
            basis,
            features: features.transpose(),
            centres: c,
            widths: h,
        };
        if let Some(d) = &demo {
            check::length("start (the demonstration's dimensions)", d.dims(), dims)?;
            p.theta0 = p.fit(d)?;
        }
        if let Some(w) = &cfg.weights {
            check::length("weights", w.len(), dims * cfg.kernels)?;
            check::all_finite("weights", w)?;
            p.theta0 = DVector::from_column_slice(w);
        }
        Ok(p)
    }

    /// Least-squares weights for a demonstration: f_target = y''/tau^2 -
    /// alpha_z (beta_z (G - y) - y'/tau) regressed on x psi / sum psi,
    /// sampled at the demonstration's times (the goal filter is ignored:
    /// g = G from the start).
    fn fit(&self, demo: &Demonstration) -> Result<DVector<f64>> {
        let alpha_x = self.alpha_z / 3.0;
        let phases: Vec<f64> = demo
            .times()
            .iter()
            .map(|t| (-self.tau * alpha_x * t).exp())
            .collect();
        let mut design = kernels::normalized_basis(&phases, &self.centres, &self.widths, 0.5);
        for (t, &x) in phases.iter().enumerate() {
            design.row_mut(t).scale_mut(x);
        }
        let mut theta = DVector::zeros(self.theta0.len());
        for d in 0..self.start.len() {
            let y: Vec<f64> = demo.positions().column(d).iter().copied().collect();
            let (yd, ydd) = demo.derivatives(d)?;
            let target = DVector::from_fn(y.len(), |t, _| {
                ydd[t] / self.tau.powi(2)
                    - self.alpha_z * (self.beta_z * (self.goal[d] - y[t]) - yd[t] / self.tau)
            });
            let w = least_squares(&design, &target, demo, d)?;
            theta.rows_mut(d * self.kernels, self.kernels).copy_from(&w);
        }
        Ok(theta)
    }
}

/// argmin_w |A w - b|^2 through the normal equations, with a ridge of
/// 1e-10 relative to the Gram matrix's trace for kernels the data barely
/// reaches. `b` is the forcing target of position column `dim` of `demo`,
/// one entry per sample: a non-finite entry, or one so large that A^T b
/// overflows, is named by its line.
pub(crate) fn least_squares(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    demo: &Demonstration,
    dim: usize,
) -> Result<DVector<f64>> {
    let column = dim + 1;
    // The forcing target at sample t uses the positions up to two samples
    // away (through the second derivative): name the largest of them when
    // it is huge, else the sample itself (the gains or the spacing made it).
    let blame = |t: usize, what: String| {
        let near = demo.largest_near(dim, t, 2);
        let c = if demo.positions()[(near, dim)].abs() > 1e100 {
            near
        } else {
            t
        };
        demo.error_at(
            c,
            format!(
                "position column {column} = {} makes the forcing target {what} (at line {})",
                show(demo.positions()[(c, dim)]),
                demo.line(t)
            ),
        )
    };
    if let Some(t) = b.iter().position(|v| !v.is_finite()) {
        return Err(blame(t, format!("non-finite ({})", b[t])));
    }
    let rhs = a.tr_mul(b);
    if !rhs.iter().all(|v| v.is_finite()) {
        let t = b.iamax();
        return Err(blame(
            t,
            format!("{} too large: the normal equations overflow", show(b[t])),
        ));
    }
    let mut gram = a.tr_mul(a);
    let ridge = 1e-10 * gram.trace() / gram.nrows() as f64;
    for i in 0..gram.nrows() {
        gram[(i, i)] += ridge;
    }
    psearch_core::linalg::solve_psd(&gram, &rhs, "the demonstration's normal equations")
}

impl PolicyRepresentation for Ijspeert {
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
    /// The configured T, not `steps * dt`: the primitive takes
    /// `T / dt + 1` steps (1.005 s of samples for the benchmark's T = 1 s).
    fn duration(&self) -> f64 {
        self.duration
    }
    /// G.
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
        let (dims, k, steps) = (self.dims(), self.kernels, self.steps());
        kernels::check_rollout("ijspeert", theta, out, dims, k, steps)?;
        let (dt, tau) = (self.dt, self.tau);
        for d in 0..dims {
            let w = theta.rows(d * k, k);
            let goal = self.goal[d];
            let (mut y, mut z, mut g) = (self.start[d], 0.0, goal);
            for t in 0..steps {
                let f = self.features.column(t).dot(&w);
                let zd = tau * (self.alpha_z * (self.beta_z * (g - y) - z) + f);
                let yd = tau * z;
                let gd = self.alpha_g * (goal - g);
                z += zd * dt;
                y += yd * dt;
                g += gd * dt;
                out.positions[(t, d)] = y;
                out.velocities[(t, d)] = tau * z;
                out.accelerations[(t, d)] = tau * zd;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn benchmark() -> Ijspeert {
        Ijspeert::new(&IjspeertConfig::default(), &BuildOptions::default()).unwrap()
    }

    #[test]
    fn benchmark_shape_and_basis_rows_sum_to_one() {
        let p = benchmark();
        assert_eq!((p.steps(), p.kernels(), p.dims()), (201, 10, 1));
        for t in 0..p.steps() {
            let s: f64 = p.basis().row(t).sum();
            assert!((s - 1.0).abs() < 1e-8, "row {t} sums to {s}");
        }
    }

    #[test]
    fn duration_and_goal_are_the_configured_ones() {
        // The benchmark's T = 1 s takes 201 steps of 5 ms: 1.005 s of samples.
        let p = benchmark();
        assert_eq!(p.steps(), 201);
        assert!((p.steps() as f64 * p.dt() - 1.005).abs() < 1e-12);
        assert_eq!(p.duration(), 1.0);
        assert_eq!(p.goal(), Some(DVector::from_vec(vec![1.0])));
        let cfg = IjspeertConfig {
            duration: 0.7,
            start: Some(vec![0.3, 0.0]),
            goal: Some(vec![-1.2, 0.5]),
            ..Default::default()
        };
        let p: Box<dyn PolicyRepresentation> = cfg.build(&BuildContext::standalone()).unwrap();
        assert_eq!(p.duration(), 0.7);
        assert_eq!(p.goal(), Some(DVector::from_vec(vec![-1.2, 0.5])));
    }

    #[test]
    fn zero_weights_follow_the_critically_damped_closed_form() {
        // y'' = tau^2 alpha_z (beta_z (G - y)) - tau alpha_z y': critically
        // damped with omega = tau alpha_z / 2, so
        // y(t) = G - (G - y0)(1 + omega t) e^{-omega t}.
        let cfg = IjspeertConfig {
            dt: 1e-5,
            start: Some(vec![0.3]),
            goal: Some(vec![-1.2]),
            ..Default::default()
        };
        let p = Ijspeert::new(&cfg, &BuildOptions::default()).unwrap();
        let tr = p.rollout(&DVector::zeros(10)).unwrap();
        let omega = 0.5 * 25.0 / 2.0;
        for t in (0..tr.steps()).step_by(5000) {
            let time = tr.time(t);
            let expect = -1.2 - (-1.2 - 0.3) * (1.0 + omega * time) * (-omega * time).exp();
            assert!(
                (tr.positions[(t, 0)] - expect).abs() < 1e-4,
                "t={time}: {} vs {expect}",
                tr.positions[(t, 0)]
            );
        }
    }

    #[test]
    fn fits_a_demonstration_it_can_represent() {
        // A demonstration made by the primitive itself is reproduced.
        let p = benchmark();
        let w = DVector::from_fn(10, |i, _| 200.0 * ((i as f64) * 0.7).sin());
        let tr = p.rollout(&w).unwrap();
        let mut csv = String::from("t,y\n0,0\n");
        for t in 0..tr.steps() {
            csv += &format!("{},{}\n", tr.time(t), tr.positions[(t, 0)]);
        }
        let dir = std::env::temp_dir().join(format!("psearch-ijs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("demo.csv"), csv).unwrap();
        let cfg = IjspeertConfig {
            demonstration: Some("demo.csv".into()),
            ..Default::default()
        };
        let fitted = Ijspeert::new(
            &cfg,
            &BuildOptions {
                base_dir: dir,
                ..Default::default()
            },
        )
        .unwrap();
        let back = fitted.rollout(&fitted.initial_theta()).unwrap();
        let err = (back.positions - &tr.positions).abs().max();
        assert!(err < 0.02, "max deviation {err}");
    }

    #[test]
    fn invalid_values_name_the_key() {
        let e = Ijspeert::new(
            &IjspeertConfig {
                kernels: 0,
                ..Default::default()
            },
            &BuildOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("kernels"), "{e}");
        let e = Ijspeert::new(
            &IjspeertConfig {
                goal: Some(vec![1.0, 2.0]),
                ..Default::default()
            },
            &BuildOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("goal"), "{e}");
        let e = Ijspeert::new(
            &IjspeertConfig {
                demonstration: Some("/nonexistent/demo.csv".into()),
                ..Default::default()
            },
            &BuildOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("/nonexistent/demo.csv"), "{e}");
    }

    #[test]
    fn sizes_are_refused_before_anything_is_allocated() {
        for (cfg, key) in [
            (
                IjspeertConfig {
                    dt: 2e-6,
                    start: Some(vec![0.0; 100]),
                    goal: Some(vec![1.0; 100]),
                    ..Default::default()
                },
                "dt: 500001 samples (duration / dt) x 100 dimensions",
            ),
            (
                IjspeertConfig {
                    dt: 1e-300,
                    ..Default::default()
                },
                "dt: ",
            ),
            (
                IjspeertConfig {
                    dt: 1e-9,
                    ..Default::default()
                },
                "dt: ",
            ),
            (
                IjspeertConfig {
                    duration: 1e9,
                    ..Default::default()
                },
                "dt: ",
            ),
            (
                IjspeertConfig {
                    kernels: 1_000_000,
                    ..Default::default()
                },
                "kernels: 1000000 is over",
            ),
            (
                IjspeertConfig {
                    kernels: 3000,
                    ..Default::default()
                },
                "kernels: 3000 is over",
            ),
            (
                IjspeertConfig {
                    kernels: 1000,
                    dt: 1e-5,
                    ..Default::default()
                },
                "kernels: 1000 kernels x 100001 samples",
            ),
            (
                IjspeertConfig {
                    start: Some(vec![0.0; 1001]),
                    goal: Some(vec![1.0; 1001]),
                    ..Default::default()
                },
                "start: 1001 is over",
            ),
        ] {
            let t = std::time::Instant::now();
            let e = Ijspeert::new(&cfg, &BuildOptions::default())
                .unwrap_err()
                .to_string();
            assert!(t.elapsed().as_millis() < 500, "{e}");
            assert!(e.starts_with(key), "{e}");
        }
    }

    #[test]
    fn an_unstable_phase_is_refused_not_run() {
        let cfg = IjspeertConfig {
            alpha_z: 1e6,
            ..Default::default()
        };
        let e = Ijspeert::new(&cfg, &BuildOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("alpha_z: 1000000 with dt 0.005"), "{e}");
    }

    fn demo(csv: &str) -> Demonstration {
        Demonstration::parse(csv).unwrap()
    }

    #[test]
    fn a_forcing_target_that_overflows_names_its_line() {
        // Derivatives of 1e302 over 0.05 s stay finite; / tau^2 with tau =
        // 0.5 / 100 does not.
        let mut csv = String::from("t,y\n");
        for i in 0..21 {
            let v = if i == 10 {
                "1e302".into()
            } else {
                format!("{}", i as f64 / 20.0)
            };
            csv += &format!("{},{v}\n", i as f64 * 0.05);
        }
        let dir = std::env::temp_dir().join(format!("psearch-ijs-big-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("demo.csv"), &csv).unwrap();
        assert!(demo(&csv).derivatives(0).is_ok());
        let cfg = IjspeertConfig {
            duration: 100.0,
            dt: 0.01,
            demonstration: Some("demo.csv".into()),
            ..Default::default()
        };
        let options = BuildOptions {
            base_dir: dir.clone(),
            ..Default::default()
        };
        let e = Ijspeert::new(&cfg, &options).unwrap_err().to_string();
        let file = dir.join("demo.csv").display().to_string();
        assert!(e.contains(&file) && e.contains("forcing target"), "{e}");
        assert!(e.contains("line ") && e.contains("1e302"), "{e}");
    }

    #[test]
    fn normal_equations_that_overflow_name_the_largest_target() {
        let d = demo("t,y\n0,0\n0.1,1\n0.2,2\n0.3,3\n");
        let a = DMatrix::from_element(4, 2, 1.0);
        let b = DVector::from_vec(vec![1.0, 1.5e308, 1.6e308, 1.0]);
        let e = least_squares(&a, &b, &d, 0).unwrap_err().to_string();
        assert!(
            e.starts_with("demonstration: line 4: ") && e.contains("overflow"),
            "{e}"
        );
        let b = DVector::from_vec(vec![1.0, f64::NAN, 1.0, 1.0]);
        let e = least_squares(&a, &b, &d, 0).unwrap_err().to_string();
        assert!(
            e.starts_with("demonstration: line 3: ") && e.contains("non-finite"),
            "{e}"
        );
    }
}
