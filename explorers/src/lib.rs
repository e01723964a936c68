//! Exploration distributions eps ~ N(0, Sigma) and their updates.
//!
//! Every shipped explorer holds Sigma in eigen form, Sigma = Psi Lambda
//! Psi^T per dimension (Eq. 7), and differs in Psi and in how Lambda (and,
//! for `pi-bb-covariance`, Psi) changes after an update:
//!
//! | type                | Psi               | Lambda after update k            |
//! |---------------------|-------------------|----------------------------------|
//! | `diagonal-constant` | I                 | unchanged                        |
//! | `diagonal-adaptive` | I                 | Eq. (6), clamped                 |
//! | `correlated`        | eigvecs of R^-1   | beta_k Lambda_R (a schedule)     |
//! | `eigen-lambda`      | eigvecs of R^-1   | Eq. (8), clamped                 |
//! | `pi-bb-covariance`  | eigvecs of Sigma' | eigvals of Sigma' = PI-BB's weighted sample covariance, low-passed, clamped |
//! | `cma-es`            | diagonal blocks of sigma^2 C | CMA-ES: cumulative step-size adaptation, rank-one and rank-mu updates of a full C ([`cma_es`]) |
//!
//! [`cma_es`] also holds the `cma-es` *updater* (the mean's weighted
//! recombination), so that the whole of CMA-ES is in one file.
//!
//! Eq. (6) is Eq. (8) with Psi = I, so both are one function,
//! [`lower_bound_eigenvalues`].
//!
//! Each `type` is a config struct named after it (`EigenLambdaConfig` for
//! `eigen-lambda`) whose `build()` validates it and returns the live
//! explorer: [`EigenExplorer`] with a [`Rule`] for the first four,
//! [`PiBbCovariance`] for the last.

#![deny(missing_docs)]

pub mod cma_es;
mod explorer;
pub mod pi_bb;
pub mod smoothness;

pub use cma_es::{CmaEs, CmaEsConfig, CmaEsMean, CmaEsUpdaterConfig};
pub use explorer::{
    CorrelatedConfig, DiagonalAdaptiveConfig, DiagonalConstantConfig, EigenExplorer,
    EigenLambdaConfig, MAX_SIGMA_ENTRIES, Noise, Rule, Schedule, StepSize, lower_bound_eigenvalues,
    lower_bound_eigenvalues_with, scaled_r_inverse,
};
pub use pi_bb::{PiBbCovariance, PiBbCovarianceConfig};
pub use smoothness::{second_difference, smoothness_metric};

/// Registers this crate's `[explorer]` types and CMA-ES's `[updater]`.
/// Calling it is also what links their typetag registrations into a binary.
pub fn register(registry: &mut psearch_core::Registry) {
    registry
        .explorer::<DiagonalConstantConfig>(
            "diagonal-constant",
            "Sigma = diag(variance), never updated",
            "variance = 1.0",
        )
        .explorer::<DiagonalAdaptiveConfig>(
            "diagonal-adaptive",
            "Sigma diagonal, updated by the paper's Eq. (6)",
            "variance = 1.0",
        )
        .explorer::<CorrelatedConfig>(
            "correlated",
            "Sigma_k = beta_k R^-1 with a schedule for beta_k",
            "beta_0 = 1.0",
        )
        .explorer::<EigenLambdaConfig>(
            "eigen-lambda",
            "the paper's method: Sigma = Psi Lambda Psi^T, Lambda by Eq. (8)",
            "",
        )
        .explorer::<PiBbCovarianceConfig>(
            "pi-bb-covariance",
            "PI-BB's reward-weighted covariance estimate",
            "beta_0 = 1.0",
        )
        .explorer::<CmaEsConfig>(
            "cma-es",
            "CMA-ES's step size, covariance and evolution paths (Hansen's tutorial)",
            "sigma_0 = 1.0",
        )
        .updater::<CmaEsUpdaterConfig>(
            "cma-es",
            "CMA-ES's weighted recombination of the generation's best mu",
            "",
        );
}
