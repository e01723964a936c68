//! `[updater] type = "pi-bb"`: PI-BB (Stulp and Sigaud), the episodic
//! black-box form of PI-squared, as a policy updater.
//!
//! Each reused rollout k gets one weight from its total cost S_0,k (its
//! return through the configured [`CostMapping`]), with the same exponent
//! and normalization as PI-squared's per-step probabilities
//! ([`pi_bb_weights`]):
//!
//!   P_k    = exp(-h (S_0,k - min_k S_0) / (max_k S_0 - min_k S_0)), normalized over k,
//!   theta' = sum_k P_k theta_k.
//!
//! PI-BB's covariance adaptation belongs to the explorer that owns Sigma
//! (`pi-bb-covariance` in psearch-explorers), which uses the same weights.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use psearch_core::error::check;
use psearch_core::weighting::{CostMapping, pi_bb_weights};
use psearch_core::{BuildContext, Error, Result, UpdateContext, Updater, UpdaterConfig};

/// `[updater] type = "pi-bb"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiBbConfig {
    /// Sensitivity h of the exponent (10): the weight ratio between the
    /// cheapest and the most expensive rollout is e^h.
    #[serde(default = "crate::default_h")]
    pub h: f64,
    /// How returns become costs: `"neg-log"` (default) or `"negated"`.
    #[serde(default)]
    pub cost: CostMapping,
}

impl Default for PiBbConfig {
    fn default() -> Self {
        PiBbConfig {
            h: crate::default_h(),
            cost: CostMapping::default(),
        }
    }
}

#[typetag::serde(name = "pi-bb")]
impl UpdaterConfig for PiBbConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Updater>> {
        Ok(Box::new(PiBb::new(self.h, self.cost)?))
    }
}

/// PI-BB: theta' = sum_k P_k theta_k (see the module docs).
#[derive(Debug, Clone)]
pub struct PiBb {
    h: f64,
    cost: CostMapping,
}

impl PiBb {
    /// `h` must be a positive finite number (the error names `h`).
    pub fn new(h: f64, cost: CostMapping) -> Result<Self> {
        check::positive("h", h)?;
        Ok(PiBb { h, cost })
    }
}

impl Updater for PiBb {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<DVector<f64>> {
        let n = ctx.theta.len();
        if let Some(r) = ctx.reused.iter().find(|r| r.theta.len() != n) {
            return Err(Error::Dimension {
                what: format!("PI-BB: theta of rollout {}", r.index),
                expected: n,
                got: r.theta.len(),
            });
        }
        if ctx.reused.is_empty() {
            return Ok(ctx.theta.clone());
        }
        let p = pi_bb_weights(ctx.reused, self.h, self.cost);
        let mut next = DVector::zeros(n);
        for (r, &w) in ctx.reused.iter().zip(&p) {
            if w > 0.0 {
                next.axpy(w, &r.theta, 1.0);
            }
        }
        Ok(next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_h_names_the_key() {
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = PiBb::new(h, CostMapping::Negated).unwrap_err().to_string();
            assert!(e.starts_with("h:"), "{e}");
        }
    }
}
