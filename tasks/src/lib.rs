//! Tasks: what executes a trajectory and scores it.

pub mod ball_in_cup;
pub mod trajectory_fit;

pub use trajectory_fit::{Target, TrajectoryFit, TrajectoryFitConfig};
