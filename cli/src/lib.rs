//! psearch: episodic policy search for robot trajectory learning.
//!
//! This facade re-exports the parts, so a lab's own crate depends on one
//! name, and holds what the `psearch` binary does: single runs, sweeps over
//! configs and seeds, their files and plots.
//!
//! Naming every component crate here also keeps their typetag
//! registrations linked into whatever uses this crate.

pub use psearch_adapters as adapters;
/// The virtual iiwa's ball-in-cup camera (`psearch iiwa-sim --config`).
pub use psearch_adapters::iiwa::sim::virtual_camera;
pub use psearch_core::*;
pub use psearch_explorers as explorers;
pub use psearch_policies as policies;
pub use psearch_tasks as tasks;

pub mod cli;
pub mod external;
pub mod plot;
pub mod render;
pub mod run;
pub mod stats;
pub mod sweep;

/// Forces the component crates' registrations into the final binary: the
/// linker keeps an rlib's objects only when something in them is used.
#[doc(hidden)]
pub fn link_components() -> usize {
    std::hint::black_box(explorers::smoothness_metric as fn(usize) -> _) as usize
        ^ std::hint::black_box(policies::Demonstration::parse as fn(&str) -> _) as usize
        ^ std::hint::black_box(tasks::TrajectoryFit::new as fn(&_, usize, &_) -> _) as usize
        ^ adapters::link()
        ^ std::hint::black_box(tasks::ball_in_cup::BallInCup::new as fn(&_) -> _) as usize
}
