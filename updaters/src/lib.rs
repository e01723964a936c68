//! psearch-updaters: the policy update rules, each an [`UpdaterConfig`]
//! registered under its `[updater] type` and the live [`Updater`] it builds.
//!
//! | type    | rule                                                        | module     |
//! |---------|-------------------------------------------------------------|------------|
//! | `power` | PoWER, the paper's Eq. (4): the reward-weighted lower bound | [`power`]  |
//! | `pi2`   | PI-squared: per-step costs, M_t projection, time-averaged   | [`pi2`]    |
//! | `pi-bb` | PI-BB: one weight per rollout from its total cost            | [`pi_bb`]  |
//!
//! `[updater] type = "cma-es"` (CMA-ES's weighted recombination of the
//! generation's best mu) is in `psearch_explorers::cma_es`, next to the
//! CMA-ES explorer it belongs with.
//!
//! The reward-to-cost mapping and the probabilities PI-squared and PI-BB
//! use are in [`psearch_core::weighting`] (re-exported here), because the
//! `pi-bb-covariance` explorer uses them too and an explorer does not
//! depend on an updater.
//!
//! [`UpdaterConfig`]: psearch_core::UpdaterConfig
//! [`Updater`]: psearch_core::Updater

#![deny(missing_docs)]

pub mod pi2;
pub mod pi_bb;
pub mod power;

pub use pi_bb::{PiBb, PiBbConfig};
pub use pi2::{Pi2, Pi2Config, Projection};
pub use power::{Power, PowerConfig, WeightForm};
pub use psearch_core::weighting::{CostMapping, pi_bb_weights, probabilities};

/// The default sensitivity h of PI-squared's and PI-BB's exponent.
fn default_h() -> f64 {
    10.0
}

/// Registers this crate's `[updater]` types. Calling it is also what links
/// their typetag registrations into a binary.
pub fn register(registry: &mut psearch_core::Registry) {
    registry
        .updater::<PowerConfig>(
            "power",
            "PoWER, the paper's Eq. (4): reward-weighted, with rollout reuse",
            "",
        )
        .updater::<Pi2Config>(
            "pi2",
            "PI-squared: probability-weighted per-step updates",
            "",
        )
        .updater::<PiBbConfig>(
            "pi-bb",
            "PI-BB: PI-squared's weighting of whole rollouts",
            "",
        );
}
