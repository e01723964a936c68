//! A lab's own explorer, outside psearch: Rechenberg's 1/5 success rule on
//! top of the smooth beta R^-1 (or a diagonal) starting Sigma.
//!
//! After each update the newest rollout is a success if it is the best so
//! far; the whole Sigma is then scaled by gain^4, otherwise by 1 / gain, so
//! the scale settles where one rollout in five is a new best and shrinks
//! once learning stalls. The scale stays within `clamp` x Sigma_0.
//!
//! The crate also has a task of its own (`via-point`, with its own section
//! of `psearch report`) and an updater (`elitist`), in `lab.rs`. The binary
//! is psearch's whole command line with the three added:
//!
//! ```sh
//! cargo run -p custom-explorer --release -- run examples/custom-explorer/one-fifth.toml --out out/one-fifth
//! cargo run -p custom-explorer --release -- sweep examples/custom-explorer/one-fifth.toml --seeds 20 --out out/one-fifth-sweep
//! ```

use std::process::ExitCode;

mod lab;

use psearch::check;
use psearch::nalgebra::DVector;
use psearch::{AdaptContext, BuildContext, Covariance, Error, Explorer, ExplorerConfig, Result};
use serde::{Deserialize, Serialize};

fn default_gain() -> f64 {
    1.05
}
fn default_clamp() -> [f64; 2] {
    [0.01, 10.0]
}

/// `[explorer] type = "one-fifth"`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OneFifthConfig {
    /// Sigma_0 = beta_0 R^-1 (give this or `variance`).
    #[serde(default)]
    beta_0: Option<f64>,
    /// Sigma_0 = variance I.
    #[serde(default)]
    variance: Option<f64>,
    /// Variance factor: x gain^4 after a success, / gain after a failure.
    #[serde(default = "default_gain")]
    gain: f64,
    /// The scale of Sigma stays within [low, high] x Sigma_0.
    #[serde(default = "default_clamp")]
    clamp: [f64; 2],
}

#[typetag::serde(name = "one-fifth")]
impl ExplorerConfig for OneFifthConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Explorer>> {
        let policy = ctx.policy()?;
        // Errors name the key; psearch prefixes the table ("explorer.gain").
        let initial = match (self.beta_0, self.variance) {
            (Some(b), None) => {
                psearch::explorers::scaled_r_inverse(policy, check::positive("beta_0", b)?)?
            }
            (None, Some(v)) => Covariance::diagonal(
                policy.dims(),
                policy.kernels(),
                DVector::from_element(policy.n_params(), check::positive("variance", v)?),
            )?,
            _ => {
                return Err(Error::param(
                    "beta_0",
                    "give exactly one of `beta_0` and `variance`",
                ));
            }
        };
        if !self.gain.is_finite() || self.gain <= 1.0 {
            return Err(Error::param(
                "gain",
                format!("must be a finite number > 1, got {}", self.gain),
            ));
        }
        let clamp = check::clamp_range("clamp", self.clamp)?;
        Ok(Box::new(OneFifth {
            current: initial.clone(),
            initial,
            scale: 1.0,
            gain: self.gain,
            clamp,
        }))
    }
}

struct OneFifth {
    initial: Covariance,
    current: Covariance,
    /// Sigma = scale Sigma_0.
    scale: f64,
    gain: f64,
    clamp: [f64; 2],
}

impl Explorer for OneFifth {
    fn covariance(&self) -> &Covariance {
        &self.current
    }

    fn adapt(&mut self, ctx: &AdaptContext<'_>) -> Result<()> {
        // `reused` is best first; the newest rollout has index rollouts_done - 1.
        let newest = ctx.rollouts_done.checked_sub(1);
        let success = ctx.reused.first().map(|r| Some(r.index)) == Some(newest);
        let factor = if success {
            self.gain.powi(4)
        } else {
            1.0 / self.gain
        };
        let scale = (self.scale * factor).clamp(self.clamp[0], self.clamp[1]);
        self.current = self.initial.with_lambda(self.initial.lambda() * scale)?;
        self.scale = scale;
        Ok(())
    }
}

/// This crate's component types: what a lab crate registers, with one call.
fn register(registry: &mut psearch::Registry) {
    registry
        .explorer::<OneFifthConfig>(
            "one-fifth",
            "Rechenberg's 1/5 success rule on the smooth beta R^-1 Sigma",
            "beta_0 = 1.0",
        )
        .task::<lab::ViaPointConfig>(
            "via-point",
            "pass through a position at a time (the lab's task, with its own report section)",
            "time = 0.5\nposition = 0.8",
        )
        .updater::<lab::ElitistConfig>("elitist", "the best rollout so far is the new mean", "");
}

/// psearch's whole command line, with psearch's components and this crate's.
fn main() -> ExitCode {
    psearch::cli::main_with(&psearch::registry().with(register))
}
