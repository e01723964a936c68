//! PoWER, the paper's Eq. (4):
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

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::config::{BuildContext, UpdaterConfig};
use crate::rollout::relative_weights;
use crate::traits::{UpdateContext, Updater};
use crate::{Covariance, Error, Result, Rollout, RolloutStats, linalg};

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
    #[serde(default)]
    pub weights: WeightForm,
}

#[typetag::serde(name = "power")]
impl UpdaterConfig for PowerConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn Updater>> {
        Ok(Box::new(Power { form: self.weights }))
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Power {
    pub form: WeightForm,
}

impl Power {
    fn full_for(&self, cov: &Covariance) -> bool {
        match self.form {
            WeightForm::Auto => !cov.is_diagonal(),
            WeightForm::Full => true,
            WeightForm::Diagonal => false,
        }
    }
}

/// phi^T Sigma_d phi for every sample of the basis.
fn quadratic_forms(basis: &DMatrix<f64>, cov: &Covariance, d: usize) -> Vec<f64> {
    let sigma = cov.block(d);
    let projected = basis * &sigma; // row t: phi_t^T Sigma
    (0..basis.nrows())
        .map(|t| projected.row(t).dot(&basis.row(t)))
        .collect()
}

impl Updater for Power {
    fn prepare(&self, rollout: &Rollout, basis: &DMatrix<f64>) -> Result<RolloutStats> {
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
        let mut stats = RolloutStats::default();
        if self.full_for(cov) {
            for d in 0..dims {
                let phi_sigma_phi = quadratic_forms(basis, cov, d);
                // G = Phi^T diag(q_t / phi_t^T Sigma phi_t) Phi
                let mut weighted = basis.clone();
                for t in 0..basis.nrows() {
                    let w = if phi_sigma_phi[t] > 0.0 { q[t] / phi_sigma_phi[t] } else { 0.0 };
                    weighted.row_mut(t).scale_mut(w);
                }
                let gram = basis.tr_mul(&weighted);
                let theta_d = rollout.theta.rows(d * k, k);
                stats.vectors.push(&gram * theta_d);
                stats.matrices.push(gram);
            }
        } else {
            // g_i = sum_t q_t phi_ti^2 / (phi_t^T Sigma phi_t)
            let mut g = DVector::zeros(dims * k);
            for d in 0..dims {
                let phi_sigma_phi = quadratic_forms(basis, cov, d);
                for t in 0..basis.nrows() {
                    if phi_sigma_phi[t] <= 0.0 {
                        continue;
                    }
                    let w = q[t] / phi_sigma_phi[t];
                    for i in 0..k {
                        g[d * k + i] += w * basis[(t, i)] * basis[(t, i)];
                    }
                }
            }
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
                        lhs += &r.stats.matrices[d] * w;
                        rhs += &r.stats.vectors[d] * w;
                    }
                }
                let theta_d = theta.rows(d * k, k);
                rhs -= &lhs * theta_d;
                let step = linalg::solve_psd(&lhs, &rhs, "PoWER's sum_j G_j")?;
                let mut out = next.rows_mut(d * k, k);
                out += step;
            }
        } else {
            let n = theta.len();
            let mut num = DVector::zeros(n);
            let mut den = DVector::zeros(n);
            for (r, &w) in ctx.reused.iter().zip(&a) {
                if w > 0.0 {
                    den += &r.stats.vectors[0] * w;
                    num += &r.stats.vectors[1] * w;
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
