//! Policy update rules: PoWER (Eq. 4), PI-squared and PI-BB.

pub mod pi2;
pub mod power;

pub use pi2::{
    CostMapping, Pi2, Pi2Config, PiBb, PiBbConfig, Projection, pi_bb_weights, probabilities,
};
pub use power::{Power, PowerConfig, WeightForm};
