//! `[updater] type = "power"`: PoWER, the paper's Eq. (4):
//!
//!   theta' = theta + E{ sum_t W_t Q_t }^-1 E{ sum_t W_t eps Q_t },
//!   W_t = phi(t) phi(t)^T / (phi(t)^T Sigma_j phi(t)),
//!
//! with eps_j = theta_j - theta measured from the current mean and Sigma_j
//! the exploration rollout j was sampled with. Per dimension d, the sums of a
//! rollout reduce to one Gram matrix G_jd = sum_t Q_jt W_jt,d, computed once
//! when the rollout is made, so
//!
//!   theta'_d = theta_d + (sum_j G_jd)^-1 sum_j G_jd (theta_jd - theta_d),
//!
//! the G-weighted mean of the reused theta_j. The diagonal form keeps only
//! diag(W_t) (Kober's "one basis active at a time"), a per-parameter ratio.
//! Rollouts are weighted by Q_j0 / max Q0 (log space), so the update is
//! unchanged when all rewards are scaled by c > 0 and survives rewards far
//! below 1e-300.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use psearch_core::rollout::relative_weights;
use psearch_core::{
    BuildContext, Covariance, Error, Result, Rollout, RolloutStats, UpdateContext, Updater,
    UpdaterConfig, linalg,
};

/// Which form of W_t to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeightForm {
    /// Diagonal W_t when Sigma is diagonal, full W_t when it is correlated
    /// (what the paper's benchmark scripts do).
    #[default]
    Auto,
    /// The full matrix W_t.
    Full,
    /// Only diag(W_t): a per-parameter weighted mean.
    Diagonal,
}

/// `[updater] type = "power"`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowerConfig {
    /// Which W_t: `"auto"` (default), `"full"` or `"diagonal"`.
    #[serde(default)]
    pub weights: WeightForm,
    /// kappa: weight of the search distribution N(theta, Sigma) as a prior
    /// on the new mean, in rewarded steps of the best rollout (full W_t only).
    #[serde(default = "default_prior_weight")]
    pub prior_weight: f64,
}

fn default_prior_weight() -> f64 {
    1.0
}

#[typetag::serde(name = "power")]
impl UpdaterConfig for PowerConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Updater>> {
        Ok(Box::new(
            Power::new(self.weights).with_prior_weight(self.prior_weight)?,
        ))
    }
}

/// The live PoWER updater: per-rollout Gram statistics in `prepare`, the
/// G-weighted mean (or, with a prior, its MAP step) in `update`.
#[derive(Debug, Clone)]
pub struct Power {
    /// Which form of W_t the statistics and the update use.
    form: WeightForm,
    /// kappa >= 0, the weight of the prior N(theta, Sigma / kappa) on the
    /// new mean (full W_t only); 0 is Eq. (4) as written.
    prior_weight: f64,
    /// Scratch for the weighted basis (steps x kernels), reused across rollouts.
    scratch: DMatrix<f64>,
    /// (Phi Psi_d)^2 elementwise, per dimension, for the basis and
    /// eigenvectors it was computed from: with it phi_t^T Sigma_d phi_t =
    /// sum_k lambda_dk (Phi Psi_d)_tk^2 costs `kernels` operations per step.
    /// The shipped explorers never change Psi, so it is computed once a run.
    projections: Option<Projections>,
}

#[derive(Debug, Clone)]
struct Projections {
    basis: DMatrix<f64>,
    psi: Option<Arc<Vec<DMatrix<f64>>>>,
    squared: Vec<DMatrix<f64>>,
}

impl Power {
    /// PoWER with the given W_t and no prior (kappa = 0, Eq. (4) as
    /// written; the `power` config's default is kappa = 1).
    pub fn new(form: WeightForm) -> Self {
        Power {
            form,
            prior_weight: 0.0,
            scratch: DMatrix::zeros(0, 0),
            projections: None,
        }
    }

    /// The same updater with prior weight kappa (checked: finite, >= 0).
    pub fn with_prior_weight(self, kappa: f64) -> Result<Self> {
        psearch_core::check::non_negative("prior_weight", kappa)?;
        Ok(Power {
            prior_weight: kappa,
            ..self
        })
    }

    /// Which form of W_t it uses.
    pub fn form(&self) -> WeightForm {
        self.form
    }

    /// Its prior weight kappa.
    pub fn prior_weight(&self) -> f64 {
        self.prior_weight
    }

    /// Fills the cache of squared projections if it is stale.
    fn refresh_projections(&mut self, basis: &DMatrix<f64>, cov: &Covariance) {
        let psi = cov.shared_psi();
        let fresh = self.projections.as_ref().is_some_and(|p| {
            let same_psi = match (&p.psi, psi) {
                (None, None) => true,
                (Some(a), Some(b)) => Arc::ptr_eq(a, b),
                _ => false,
            };
            same_psi
                && p.squared.len() == cov.dims()
                && p.basis.shape() == basis.shape()
                && p.basis.as_slice() == basis.as_slice()
        });
        if !fresh {
            let squared = (0..cov.dims())
                .map(|d| match cov.psi(d) {
                    None => basis.map(|x| x * x),
                    Some(p) => (basis * p).map(|x| x * x),
                })
                .collect();
            self.projections = Some(Projections {
                basis: basis.clone(),
                psi: psi.cloned(),
                squared,
            });
        }
    }

    fn full_for(&self, cov: &Covariance) -> bool {
        match self.form {
            WeightForm::Auto => !cov.is_diagonal(),
            WeightForm::Full => true,
            WeightForm::Diagonal => false,
        }
    }
}

/// sum_t a_t b_t with four independent accumulators, so the compiler can
/// keep it in SIMD registers (a plain fold is a strict sequential chain).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    acc[0] + acc[1] + acc[2] + acc[3] + tail
}

/// phi_t^T Sigma_d phi_t = sum_k lambda_dk (Phi Psi_d)_tk^2 for every
/// sample t, into `out`, from the squared projections of block d.
fn quadratic_forms(
    squared: &DMatrix<f64>,
    lambda: nalgebra::DVectorView<'_, f64>,
    out: &mut Vec<f64>,
) {
    let steps = squared.nrows();
    out.clear();
    out.resize(steps, 0.0);
    for (col, &l) in squared.as_slice().chunks_exact(steps).zip(lambda.iter()) {
        for (o, x) in out.iter_mut().zip(col) {
            *o += l * x;
        }
    }
}

/// The step of block d with the prior N(theta, Sigma / kappa) on the new
/// mean: in whitened coordinates (B = Psi_d Lambda_d^1/2, M = B^T A B),
/// step = B (M + kappa I)^-1 B^T r.
fn map_step(
    a: &DMatrix<f64>,
    r: &DVector<f64>,
    cov: &Covariance,
    d: usize,
    kappa: f64,
) -> Result<DVector<f64>> {
    let k = cov.kernels();
    let sqrt_l = cov.lambda_block(d).map(f64::sqrt);
    let b = match cov.psi(d) {
        Some(p) => DMatrix::from_fn(k, k, |i, j| p[(i, j)] * sqrt_l[j]),
        None => DMatrix::from_diagonal(&sqrt_l),
    };
    let mut m = b.tr_mul(a) * &b;
    for i in 0..k {
        m[(i, i)] += kappa;
    }
    let x = linalg::solve_psd(&m, &b.tr_mul(r), "PoWER's whitened sum_j G_j + kappa I")?;
    Ok(b * x)
}

impl Updater for Power {
    fn prepare(&mut self, rollout: &Rollout, basis: &DMatrix<f64>) -> Result<RolloutStats> {
        let cov = &rollout.covariance;
        let (k, dims) = (cov.kernels(), cov.dims());
        if basis.ncols() != k {
            return Err(Error::Dimension {
                what: "PoWER: basis columns vs. kernels per dimension".into(),
                expected: k,
                got: basis.ncols(),
            });
        }
        if basis.nrows() != rollout.log_q.len() {
            return Err(Error::Dimension {
                what: "PoWER: basis rows vs. rewards".into(),
                expected: rollout.log_q.len(),
                got: basis.nrows(),
            });
        }
        let q: Vec<f64> = rollout.relative_q().collect();
        let steps = basis.nrows();
        if self.scratch.shape() != basis.shape() {
            self.scratch = DMatrix::zeros(steps, k);
        }
        let mut phi_sigma_phi = Vec::with_capacity(steps);
        let b = basis.as_slice();
        // w_t = q_t / (phi_t^T Sigma_d phi_t): the scalar in Q_t W_t.
        let mut weights = vec![0.0; steps];
        let mut stats = RolloutStats::default();
        let full = self.full_for(cov);
        self.refresh_projections(basis, cov);
        let mut g = DVector::zeros(if full { 0 } else { dims * k });
        for d in 0..dims {
            let squared = &self.projections.as_ref().expect("refreshed above").squared[d];
            quadratic_forms(squared, cov.lambda_block(d), &mut phi_sigma_phi);
            for t in 0..steps {
                weights[t] = if phi_sigma_phi[t] > 0.0 {
                    q[t] / phi_sigma_phi[t]
                } else {
                    0.0
                };
            }
            if full {
                // G = Phi^T diag(w) Phi, symmetric: the upper triangle, mirrored.
                let wb = self.scratch.as_mut_slice();
                for (o, x) in wb.chunks_exact_mut(steps).zip(b.chunks_exact(steps)) {
                    for ((o, x), w) in o.iter_mut().zip(x).zip(&weights) {
                        *o = x * w;
                    }
                }
                let mut gram = DMatrix::zeros(k, k);
                for i in 0..k {
                    let wi = &wb[i * steps..(i + 1) * steps];
                    for j in i..k {
                        let v = dot(wi, &b[j * steps..(j + 1) * steps]);
                        gram[(i, j)] = v;
                        gram[(j, i)] = v;
                    }
                }
                let theta_d = rollout.theta.rows(d * k, k);
                stats.vectors.push(&gram * theta_d);
                stats.matrices.push(gram);
            } else {
                // g_i = sum_t w_t phi_ti^2
                let wb = self.scratch.as_mut_slice();
                for (i, (o, x)) in wb
                    .chunks_exact_mut(steps)
                    .zip(b.chunks_exact(steps))
                    .enumerate()
                {
                    for ((o, x), w) in o.iter_mut().zip(x).zip(&weights) {
                        *o = x * w;
                    }
                    g[d * k + i] = dot(o, x);
                }
            }
        }
        if !full {
            let g_theta = g.component_mul(&rollout.theta);
            stats.vectors.push(g);
            stats.vectors.push(g_theta);
        }
        Ok(stats)
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<DVector<f64>> {
        let theta = ctx.theta;
        let cov = ctx.covariance;
        let (k, dims) = (cov.kernels(), cov.dims());
        if theta.len() != dims * k {
            return Err(Error::Dimension {
                what: "PoWER: theta".into(),
                expected: dims * k,
                got: theta.len(),
            });
        }
        let logs: Vec<f64> = ctx.reused.iter().map(|r| r.log_return()).collect();
        let a = relative_weights(&logs);
        if a.iter().all(|&w| w == 0.0) {
            // No reused rollout carries any reward: nothing to move toward.
            return Ok(theta.clone());
        }
        let full = self.full_for(cov);
        for r in ctx.reused {
            let ok = if full {
                r.stats.matrices.len() == dims && r.stats.vectors.len() == dims
            } else {
                r.stats.matrices.is_empty() && r.stats.vectors.len() == 2
            };
            if !ok {
                return Err(Error::Numerical(format!(
                    "PoWER: rollout {} has no statistics of the {} form (was it prepared by this updater?)",
                    r.index,
                    if full { "full" } else { "diagonal" }
                )));
            }
        }
        let mut next = theta.clone();
        if full {
            for d in 0..dims {
                let mut lhs = DMatrix::zeros(k, k);
                let mut rhs = DVector::zeros(k);
                for (r, &w) in ctx.reused.iter().zip(&a) {
                    if w > 0.0 {
                        for (a, g) in lhs
                            .as_mut_slice()
                            .iter_mut()
                            .zip(r.stats.matrices[d].as_slice())
                        {
                            *a += w * g;
                        }
                        rhs.axpy(w, &r.stats.vectors[d], 1.0);
                    }
                }
                let theta_d = theta.rows(d * k, k);
                rhs -= &lhs * theta_d;
                let step = if self.prior_weight > 0.0 {
                    map_step(&lhs, &rhs, cov, d, self.prior_weight)?
                } else {
                    linalg::solve_psd(&lhs, &rhs, "PoWER's sum_j G_j")?
                };
                let mut out = next.rows_mut(d * k, k);
                out += step;
            }
        } else {
            let n = theta.len();
            let mut num = DVector::zeros(n);
            let mut den = DVector::zeros(n);
            for (r, &w) in ctx.reused.iter().zip(&a) {
                if w > 0.0 {
                    den.axpy(w, &r.stats.vectors[0], 1.0);
                    num.axpy(w, &r.stats.vectors[1], 1.0);
                }
            }
            for i in 0..n {
                // Where no reused rollout informs parameter i, it stays.
                if den[i] > 0.0 {
                    next[i] = num[i] / den[i];
                }
            }
        }
        Ok(next)
    }
}
