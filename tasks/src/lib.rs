//! Tasks: what executes a trajectory and scores it.

pub mod ball_in_cup;
pub mod external;
pub mod trajectory_fit;

pub use external::{External, ExternalConfig};
pub use trajectory_fit::{Target, TrajectoryFit, TrajectoryFitConfig};
