//! Policy update rules: PoWER (Eq. 4), PI-squared and PI-BB.

pub mod pi2;
pub mod power;

pub use pi2::{Pi2, Pi2Config, PiBb, PiBbConfig, Projection};
pub use power::{Power, PowerConfig, WeightForm};
pub use psearch_core::weighting::{CostMapping, pi_bb_weights, probabilities};
