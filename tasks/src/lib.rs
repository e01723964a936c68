//! Tasks: what executes a trajectory and scores it.
//!
//! - [`trajectory_fit`]: the trajectory-fitting benchmark of the paper's
//!   Fig. 3 (`[task] type = "trajectory-fit"`).
//! - [`ball_in_cup`]: the ball-in-cup simulation of Section IV-B
//!   (`type = "ball-in-cup"`), with its CSV time series and, behind the
//!   `render` feature, its pictures.
//! - [`external`]: rollouts executed by other software through
//!   `psearch ask` / `psearch tell` (`type = "external"`).
//!
//! [`register`] adds these types to a registry (and keeps their typetag
//! impls linked into the binary that calls it).
#![deny(missing_docs)]

pub mod ball_in_cup;
pub mod external;
pub mod trajectory_fit;

pub use external::{External, ExternalConfig};
pub use trajectory_fit::{Target, TrajectoryFit, TrajectoryFitConfig};

/// Registers this crate's `[task]` types. Calling it is also what links
/// their typetag registrations into a binary.
pub fn register(registry: &mut psearch_core::Registry) {
    registry
        .task::<TrajectoryFitConfig>(
            "trajectory-fit",
            "the paper's Fig. 3 benchmark: fit a target trajectory",
            "",
        )
        .task::<ball_in_cup::BallInCupConfig>(
            "ball-in-cup",
            "planar ball-in-cup physics (the paper's Fig. 6/7)",
            "",
        )
        .task::<ExternalConfig>(
            "external",
            "rewards from outside psearch (`psearch ask` / `psearch tell`)",
            "",
        );
}
