//! `type = "pi-bb-covariance"`: PI-BB's covariance adaptation (Stulp and
//! Sigaud's PI^2-CMA / PI-BB), as an explorer, because in psearch the
//! explorer owns Sigma: the updater moves the mean, the explorer reshapes
//! the exploration, and so it composes with any updater.
//!
//! After each update, per dimension block d, with P_k the PI-BB weights of
//! the best m rollouts (exp(-h normalized total cost), as the `pi-bb`
//! updater computes them) and eps_k = theta_k - theta measured from the
//! mean *before* the update (as CMA does):
//!
//!   Sigma_new,d = sum_k P_k eps_k,d eps_k,d^T,
//!   Sigma'_d    = (1 - rate) Sigma_d + rate Sigma_new,d,
//!
//! then Sigma'_d is re-eigendecomposed (Sigma = Psi Lambda Psi^T, full
//! within the block) and every eigenvalue is clamped to
//! [low x the smallest initial eigenvalue, high x the largest], which keeps
//! Sigma symmetric positive definite even when fewer rollouts than
//! parameters are reused. Blocks of different dimensions stay uncorrelated
//! (psearch's Covariance is block-diagonal).
//!
//! Sigma is always held with explicit eigenvectors (identity for a diagonal
//! start), so PoWER's `weights = "auto"` uses the full W_t from the first
//! rollout on and does not switch form mid-run.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use psearch_core::error::check;
use psearch_core::linalg::symmetric_eigen;
use psearch_core::weighting::{CostMapping, pi_bb_weights};
use psearch_core::{
    AdaptContext, BuildContext, Covariance, Error, Explorer, ExplorerConfig, Result,
};
use serde::{Deserialize, Serialize};

use crate::explorer::scaled_r_inverse;

fn default_h() -> f64 {
    10.0
}
fn one() -> f64 {
    1.0
}
fn default_clamp() -> [f64; 2] {
    [0.01, 10.0]
}

/// `[explorer] type = "pi-bb-covariance"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiBbCovarianceConfig {
    /// Sigma_0 = variance I (give this or `beta_0`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variance: Option<f64>,
    /// Sigma_0 = beta_0 R^-1 (give this or `variance`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_0: Option<f64>,
    /// Sensitivity of the weights (10).
    #[serde(default = "default_h")]
    pub h: f64,
    /// Reward-to-cost mapping of the weights (`"neg-log"` or `"negated"`).
    #[serde(default)]
    pub cost: CostMapping,
    /// Low-pass rate in (0, 1] (1: Sigma' = Sigma_new).
    #[serde(default = "one")]
    pub learning_rate: f64,
    /// Eigenvalues stay within [low x smallest, high x largest] initial eigenvalue.
    #[serde(default = "default_clamp")]
    pub clamp: [f64; 2],
}

#[typetag::serde(name = "pi-bb-covariance")]
impl ExplorerConfig for PiBbCovarianceConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Explorer>> {
        let policy = ctx.policy()?;
        let (dims, k) = (policy.dims(), policy.kernels());
        crate::explorer::check_sigma_size(policy)?;
        let initial = match (self.variance, self.beta_0) {
            (Some(v), None) => {
                check::positive("variance", v)?;
                let eye = Arc::new(vec![DMatrix::identity(k, k); dims]);
                Covariance::eigen(dims, k, eye, DVector::from_element(dims * k, v))?
            }
            (None, Some(b)) => scaled_r_inverse(policy, check::positive("beta_0", b)?)?,
            (Some(_), Some(_)) => {
                return Err(Error::param(
                    "variance",
                    "give either `variance` (Sigma_0 = variance I) or `beta_0` (Sigma_0 = beta_0 R^-1), not both",
                ));
            }
            (None, None) => {
                return Err(Error::param(
                    "variance",
                    "missing: give `variance` (Sigma_0 = variance I) or `beta_0` (Sigma_0 = beta_0 R^-1)",
                ));
            }
        };
        let explorer =
            PiBbCovariance::new(initial, self.h, self.cost, self.learning_rate, self.clamp)?;
        Ok(Box::new(explorer))
    }
}

/// The live explorer (see the module docs).
#[derive(Debug, Clone)]
pub struct PiBbCovariance {
    current: Covariance,
    h: f64,
    cost: CostMapping,
    rate: f64,
    floor: f64,
    ceiling: f64,
}

impl PiBbCovariance {
    /// Validates the parameters (errors name `h`, `learning_rate`, `clamp`).
    /// `initial` must be positive definite; the eigenvalue bounds are
    /// `clamp` times its smallest and largest eigenvalue.
    pub fn new(
        initial: Covariance,
        h: f64,
        cost: CostMapping,
        learning_rate: f64,
        clamp: [f64; 2],
    ) -> Result<Self> {
        check::positive("h", h)?;
        if learning_rate.is_nan() || learning_rate <= 0.0 || learning_rate > 1.0 {
            return Err(Error::param(
                "learning_rate",
                format!("must be in (0, 1], got {learning_rate}"),
            ));
        }
        let [lo, hi] = check::clamp_range("clamp", clamp)?;
        let min = initial
            .lambda()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let max = initial.lambda().iter().copied().fold(0.0, f64::max);
        if min.is_nan() || min <= 0.0 {
            return Err(Error::Numerical(
                "pi-bb-covariance: the initial Sigma must be positive definite".into(),
            ));
        }
        // lo <= hi (checked) and min <= max, so floor <= ceiling.
        let (floor, ceiling) = (lo * min, hi * max);
        let current = if initial.is_diagonal() {
            let k = initial.kernels();
            let eye = Arc::new(vec![DMatrix::identity(k, k); initial.dims()]);
            Covariance::eigen(initial.dims(), k, eye, initial.lambda().clone())?
        } else {
            initial
        };
        Ok(PiBbCovariance {
            current,
            h,
            cost,
            rate: learning_rate,
            floor,
            ceiling,
        })
    }

    /// The eigenvalue floor and ceiling.
    pub fn bounds(&self) -> [f64; 2] {
        [self.floor, self.ceiling]
    }
}

impl Explorer for PiBbCovariance {
    fn covariance(&self) -> &Covariance {
        &self.current
    }

    fn adapt(&mut self, ctx: &AdaptContext<'_>) -> Result<()> {
        let cov = &self.current;
        let (dims, k) = (cov.dims(), cov.kernels());
        let n = dims * k;
        if ctx.theta.len() != n {
            return Err(Error::Dimension {
                what: "pi-bb-covariance: theta".into(),
                expected: n,
                got: ctx.theta.len(),
            });
        }
        if let Some(r) = ctx.reused.iter().find(|r| r.theta.len() != n) {
            return Err(Error::Dimension {
                what: format!("pi-bb-covariance: theta of rollout {}", r.index),
                expected: n,
                got: r.theta.len(),
            });
        }
        if ctx.reused.is_empty() {
            return Ok(());
        }
        let p = pi_bb_weights(ctx.reused, self.h, self.cost);
        let mut psis = Vec::with_capacity(dims);
        let mut lambda = DVector::zeros(n);
        let mut eps = DVector::zeros(k);
        for d in 0..dims {
            let mut sampled = DMatrix::zeros(k, k);
            for (r, &w) in ctx.reused.iter().zip(&p) {
                if w > 0.0 {
                    r.theta
                        .rows(d * k, k)
                        .sub_to(&ctx.theta.rows(d * k, k), &mut eps);
                    sampled.ger(w, &eps, &eps, 1.0);
                }
            }
            let mut next = cov.block(d) * (1.0 - self.rate) + sampled * self.rate;
            // Exactly symmetric before the eigendecomposition.
            next = (&next + next.transpose()) * 0.5;
            let (vals, vecs) = symmetric_eigen(&next, "pi-bb-covariance's Sigma")?;
            for (i, v) in vals.iter().enumerate() {
                lambda[d * k + i] = v.clamp(self.floor, self.ceiling);
            }
            psis.push(vecs);
        }
        // Built fully before it replaces the current Sigma: an error above
        // leaves the explorer as it was.
        self.current = Covariance::eigen(dims, k, Arc::new(psis), lambda)?;
        Ok(())
    }
}
