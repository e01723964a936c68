//! `[updater] type = "pi2"`: PI-squared (Theodorou, Buchli, Schaal 2010)
//! as a policy updater; its episodic black-box form PI-BB is
//! [`crate::pi_bb`].
//!
//! Rewards become costs by a configurable mapping ([`CostMapping`]), per
//! time step t and reused rollout k (eps_k = theta_k - theta, measured from
//! the current mean like every psearch update):
//!
//!   S_t,k    = cost-to-go of rollout k from t: -log Q_t,k ("neg-log") or -Q_t,k ("negated"),
//!   P_t,k    = exp(-h (S_t,k - min_k S_t) / (max_k S_t - min_k S_t)), normalized over k,
//!   M_t      = Sigma_d phi_t phi_t^T / (phi_t^T Sigma_d phi_t)   per dimension block d,
//!   delta_t  = sum_k P_t,k M_t eps_k,
//!   delta_j  = sum_t (T - t) a_t,j delta_t,j / sum_t (T - t) a_t,j,
//!   theta'   = theta + delta,
//!
//! with a_t,j = |phi_t,j| the activation of kernel j at step t (the same
//! for every dimension) and T the number of steps (t = 0..T-1, so the last
//! step has weight 1). Equal costs at a step give equal probabilities.
//!
//! Sigma in M_t is the explorer's *current* Sigma, for every reused
//! rollout. M_t is not a weight: it is the projection that maps eps_k to
//! the smallest parameter change (in the metric Sigma^-1, PI-squared's
//! control-cost metric R = Sigma^-1 up to scale) with the same effect
//! phi_t^T eps_k on the movement at t. The metric belongs to the current
//! problem, not to the rollout's history, so all reused rollouts are
//! projected alike, delta_t = M_t (sum_k P_t,k eps_k) stays the projection
//! of one weighted exploration, and M_t is computed once per update and
//! not once per rollout. M_t does not change when Sigma is scaled, so under
//! the beta_k R^-1 schedules the rollout's own Sigma would give the same
//! update; the two differ only when an explorer changes Sigma's shape.
//! (PoWER, by contrast, weights each rollout by 1 / phi^T Sigma_j phi with
//! the Sigma_j it was sampled with: there Sigma is a weight.)
//!
//! `projection = "none"` drops M_t (delta_t = sum_k P_t,k eps_k), the form
//! Stulp and Sigaud found to do as well in practice.
//!
//! The control-cost term 0.5 (theta + M eps)^T R (theta + M eps) of the
//! original S_t is not included: psearch tasks report rewards, and a task
//! that wants to penalize the parameters can put that into its rewards.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use psearch_core::error::check;
use psearch_core::weighting::{CostMapping, probabilities};
use psearch_core::{
    BuildContext, Covariance, Error, Result, Rollout, RolloutStats, UpdateContext, Updater,
    UpdaterConfig,
};

/// Whether PI-squared projects the exploration with M_t.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Projection {
    /// M_t with the explorer's current Sigma (see the module docs).
    #[default]
    Current,
    /// No projection: delta_t = sum_k P_t,k eps_k.
    None,
}

/// `[updater] type = "pi2"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pi2Config {
    /// Sensitivity h of the exponent (10).
    #[serde(default = "crate::default_h")]
    pub h: f64,
    /// `"neg-log"` (default) or `"negated"`.
    #[serde(default)]
    pub cost: CostMapping,
    /// `"current"` (default) or `"none"`.
    #[serde(default)]
    pub projection: Projection,
}

impl Default for Pi2Config {
    fn default() -> Self {
        Pi2Config {
            h: crate::default_h(),
            cost: CostMapping::default(),
            projection: Projection::default(),
        }
    }
}

#[typetag::serde(name = "pi2")]
impl UpdaterConfig for Pi2Config {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Updater>> {
        Ok(Box::new(Pi2::new(self.h, self.cost, self.projection)?))
    }
}

/// PI-squared, per time step (see the module docs).
#[derive(Debug, Clone)]
pub struct Pi2 {
    h: f64,
    cost: CostMapping,
    projection: Projection,
    /// Time-averaging weights for the basis they were computed from.
    averaging: Option<Averaging>,
    /// C_d[t, j] = A[t, j] (Sigma_d phi_t)_j / (phi_t^T Sigma_d phi_t), for
    /// the Sigma (and basis) they were computed from.
    projected: Option<Projected>,
    /// P_t,k, steps x reused (scratch).
    prob: DMatrix<f64>,
    log_q: Vec<f64>,
    costs: Vec<f64>,
    p_row: Vec<f64>,
}

#[derive(Debug, Clone)]
struct Averaging {
    basis: DMatrix<f64>,
    /// A[t, j] = (T - t) |phi_t,j| / sum_s (T - s) |phi_s,j| (a column of
    /// zeros where kernel j is never active).
    weights: DMatrix<f64>,
}

#[derive(Debug, Clone)]
struct Projected {
    lambda: DVector<f64>,
    psi: Option<Arc<Vec<DMatrix<f64>>>>,
    /// One steps x kernels matrix per dimension.
    c: Vec<DMatrix<f64>>,
}

impl Pi2 {
    /// `h` must be a positive finite number (the error names `h`).
    pub fn new(h: f64, cost: CostMapping, projection: Projection) -> Result<Self> {
        check::positive("h", h)?;
        Ok(Pi2 {
            h,
            cost,
            projection,
            averaging: None,
            projected: None,
            prob: DMatrix::zeros(0, 0),
            log_q: Vec::new(),
            costs: Vec::new(),
            p_row: Vec::new(),
        })
    }

    fn refresh_averaging(&mut self, basis: &DMatrix<f64>) {
        let fresh = self.averaging.as_ref().is_some_and(|a| {
            a.basis.shape() == basis.shape() && a.basis.as_slice() == basis.as_slice()
        });
        if fresh {
            return;
        }
        let (steps, k) = basis.shape();
        let mut w = DMatrix::from_fn(steps, k, |t, j| (steps - t) as f64 * basis[(t, j)].abs());
        for mut col in w.column_iter_mut() {
            let s = col.sum();
            if s > 0.0 && s.is_finite() {
                col /= s;
            } else {
                col.fill(0.0);
            }
        }
        self.averaging = Some(Averaging {
            basis: basis.clone(),
            weights: w,
        });
        self.projected = None;
    }

    /// Fills C_d for the current Sigma (after `refresh_averaging`).
    fn refresh_projected(&mut self, basis: &DMatrix<f64>, cov: &Covariance) {
        let fresh = self.projected.as_ref().is_some_and(|p| {
            let same_psi = match (&p.psi, cov.shared_psi()) {
                (None, None) => true,
                (Some(a), Some(b)) => Arc::ptr_eq(a, b) || a == b,
                _ => false,
            };
            same_psi && &p.lambda == cov.lambda()
        });
        if fresh {
            return;
        }
        let a = &self.averaging.as_ref().expect("refreshed first").weights;
        let (steps, k) = basis.shape();
        let c = (0..cov.dims())
            .map(|d| {
                // Row t of Phi Sigma_d is (Sigma_d phi_t)^T (Sigma_d symmetric).
                let u = basis * cov.block(d);
                DMatrix::from_fn(steps, k, |t, j| {
                    let quad = u.row(t).dot(&basis.row(t));
                    if quad > 0.0 {
                        a[(t, j)] * u[(t, j)] / quad
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        self.projected = Some(Projected {
            lambda: cov.lambda().clone(),
            psi: cov.shared_psi().cloned(),
            c,
        });
    }

    /// P_t,k for every step and reused rollout, into `self.prob`.
    fn fill_probabilities(&mut self, reused: &[&Rollout], steps: usize) {
        let n = reused.len();
        if self.prob.shape() != (steps, n) {
            self.prob = DMatrix::zeros(steps, n);
        }
        self.log_q.resize(n, 0.0);
        self.costs.resize(n, 0.0);
        self.p_row.resize(n, 0.0);
        for t in 0..steps {
            for (l, r) in self.log_q.iter_mut().zip(reused) {
                *l = r.log_q[t];
            }
            self.cost.costs(&self.log_q, &mut self.costs);
            probabilities(&self.costs, self.h, &mut self.p_row);
            for (i, &p) in self.p_row.iter().enumerate() {
                self.prob[(t, i)] = p;
            }
        }
    }
}

impl Updater for Pi2 {
    /// Keeps phi_t^T theta_k,d (steps x dims) for the projected form;
    /// nothing for `projection = "none"`.
    fn prepare(&mut self, rollout: &Rollout, basis: &DMatrix<f64>) -> Result<RolloutStats> {
        let cov = &rollout.covariance;
        let (k, dims) = (cov.kernels(), cov.dims());
        check_shapes(basis, k, rollout)?;
        if self.projection == Projection::None {
            return Ok(RolloutStats::default());
        }
        let mut g = DMatrix::zeros(basis.nrows(), dims);
        for d in 0..dims {
            g.set_column(d, &(basis * rollout.theta.rows(d * k, k)));
        }
        Ok(RolloutStats {
            matrices: vec![g],
            vectors: Vec::new(),
        })
    }

    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<DVector<f64>> {
        let theta = ctx.theta;
        let cov = ctx.covariance;
        let basis = ctx.basis;
        let (k, dims) = (cov.kernels(), cov.dims());
        if theta.len() != dims * k {
            return Err(Error::Dimension {
                what: "PI-squared: theta".into(),
                expected: dims * k,
                got: theta.len(),
            });
        }
        for r in ctx.reused {
            check_shapes(basis, k, r)?;
            if r.theta.len() != dims * k {
                return Err(Error::Dimension {
                    what: format!("PI-squared: theta of rollout {}", r.index),
                    expected: dims * k,
                    got: r.theta.len(),
                });
            }
            if self.projection == Projection::Current {
                let ok = r.stats.matrices.len() == 1
                    && r.stats.matrices[0].shape() == (basis.nrows(), dims);
                if !ok {
                    return Err(Error::Numerical(format!(
                        "PI-squared: rollout {} has no phi^T theta statistics (was it prepared by this updater?)",
                        r.index
                    )));
                }
            }
        }
        if ctx.reused.is_empty() {
            return Ok(theta.clone());
        }
        let steps = basis.nrows();
        self.refresh_averaging(basis);
        self.fill_probabilities(ctx.reused, steps);
        let mut next = theta.clone();
        match self.projection {
            Projection::None => {
                // delta_dj = sum_t A_tj sum_k P_tk theta_kdj - theta_dj
                //          = sum_k B_kj theta_kdj - theta_dj, B = P^T A.
                let a = &self.averaging.as_ref().expect("refreshed above").weights;
                let b = self.prob.tr_mul(a);
                for j in 0..k {
                    if a.column(j).sum() == 0.0 {
                        continue; // kernel j never active: it stays
                    }
                    for d in 0..dims {
                        let i = d * k + j;
                        next[i] = ctx
                            .reused
                            .iter()
                            .enumerate()
                            .map(|(r, x)| b[(r, j)] * x.theta[i])
                            .sum();
                    }
                }
            }
            Projection::Current => {
                self.refresh_projected(basis, cov);
                let c = &self.projected.as_ref().expect("refreshed above").c;
                let mut e = DVector::zeros(steps);
                for (d, c_d) in c.iter().enumerate() {
                    // e_t = sum_k P_tk phi_t^T theta_kd - phi_t^T theta_d
                    //     = phi_t^T sum_k P_tk eps_kd   (sum_k P_tk = 1).
                    e.copy_from(&(basis * theta.rows(d * k, k)));
                    e.neg_mut();
                    for (i, r) in ctx.reused.iter().enumerate() {
                        let g = r.stats.matrices[0].column(d);
                        for t in 0..steps {
                            e[t] += self.prob[(t, i)] * g[t];
                        }
                    }
                    // delta_dj = sum_t C_d[t, j] e_t.
                    let delta = c_d.tr_mul(&e);
                    let mut out = next.rows_mut(d * k, k);
                    out += delta;
                }
            }
        }
        Ok(next)
    }
}

fn check_shapes(basis: &DMatrix<f64>, k: usize, rollout: &Rollout) -> Result<()> {
    if basis.ncols() != k {
        return Err(Error::Dimension {
            what: "PI-squared: basis columns vs. kernels per dimension".into(),
            expected: k,
            got: basis.ncols(),
        });
    }
    if basis.nrows() != rollout.log_q.len() {
        return Err(Error::Dimension {
            what: format!(
                "PI-squared: basis rows vs. rewards of rollout {}",
                rollout.index
            ),
            expected: rollout.log_q.len(),
            got: basis.nrows(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_h_names_the_key() {
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = Pi2::new(h, CostMapping::NegLog, Projection::Current)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("h:"), "{e}");
        }
    }
}
