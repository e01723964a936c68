//! psearch: episodic policy search for robot trajectory learning.
//!
//! A movement is a Dynamic Movement Primitive learned from one
//! demonstration; policy search improves it rollout by rollout from a
//! reward. An experiment is a TOML file naming a policy, an explorer, an
//! updater and a task ([`Experiment`]); [`Learner::run`] is the episodic
//! loop, and [`cli::main`] is the whole `psearch` command line.
//!
//! - **Extend it**: [`guide`] shows a new explorer, updater, task, observer
//!   and a lab binary with every subcommand, as tested examples.
//! - The parts: [`policies`] (DMPs), [`explorers`] (the paper's eigen-Lambda
//!   update and the baselines), [`updaters`] (PoWER, PI-squared), [`tasks`]
//!   (trajectory fitting, ball-in-cup), [`adapters`] (the KUKA iiwa);
//!   [`journal`] and [`files`] (a run's folder, resumable), [`run`],
//!   [`sweep`], [`external`] (ask/tell) behind the command line.
//!
//! This facade re-exports the component crates, so a lab's crate depends on
//! one name; [`registry()`] registers
//! their component types (and so keeps their typetag impls linked).

#![deny(missing_docs)]

pub use psearch_adapters as adapters;
/// The virtual iiwa's ball-in-cup camera (`psearch iiwa-sim --config`).
#[cfg(feature = "cli")]
pub use psearch_adapters::iiwa::sim::virtual_camera;
pub use psearch_core::*;
pub use psearch_explorers as explorers;
pub use psearch_policies as policies;
pub use psearch_tasks as tasks;
pub use psearch_updaters as updaters;

// The command line and what only it needs (feature `cli`, on by default;
// without it the facade links no clap, plotters or indicatif).
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "cli")]
pub mod eval;
#[cfg(feature = "cli")]
pub mod external;
#[cfg(feature = "cli")]
pub mod plot;
/// Ball-in-cup rollouts as SVG/PNG pictures and CSV tables (`psearch render`):
/// the tasks crate's renderer, with its `render` feature on.
#[cfg(feature = "cli")]
pub use psearch_tasks::ball_in_cup::render;
#[cfg(feature = "cli")]
pub mod report;
#[cfg(feature = "cli")]
pub mod run;
#[cfg(feature = "cli")]
pub mod sweep;

#[doc = include_str!("guide.md")]
pub mod guide {}
pub mod stats;

/// Every component type psearch ships, from each component crate's
/// `register`: what [`cli::main`] loads configs with. A lab adds its own
/// with [`Registry::with`] (or the typed calls) and passes the result to
/// [`cli::main_with`] or [`Experiment::load`].
pub fn registry() -> Registry {
    Registry::new()
        .with(policies::register)
        .with(explorers::register)
        .with(updaters::register)
        .with(tasks::register)
        .with(adapters::register)
}
