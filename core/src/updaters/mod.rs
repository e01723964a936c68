//! Policy update rules. PoWER lives here; PI-squared joins it later.

pub mod power;

pub use power::{Power, PowerConfig, WeightForm};
