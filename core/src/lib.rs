//! psearch-core: the traits that policies, explorers, updaters and tasks
//! implement, the episodic loop that composes them, a run's journal and files.
//!
//! The loop is one dynamic call per rollout per component; everything inside a
//! rollout (integration, rewards, per-step sums) is concrete code.

#![deny(missing_docs)]

pub mod config;
pub mod covariance;
pub mod episodic;
pub mod error;
pub mod files;
pub mod journal;
pub mod limits;
pub mod linalg;
pub mod observer;
pub mod registry;
pub mod report;
pub mod rollout;
pub mod traits;
/// Desired trajectories and the kinematics tasks report of them.
pub mod trajectory;
pub mod weighting;

pub use config::{
    BuildContext, BuildOptions, Experiment, ExplorerConfig, LoadedExperiment, PolicyConfig,
    TaskConfig, UpdaterConfig,
};
pub use covariance::Covariance;
pub use episodic::{
    Evaluation, FaultRecord, Learner, LoopSettings, LoopState, Proposal, RunRecord, StopReason,
};
pub use error::{BoxError, Error, Result, check};
pub use journal::{Journal, SyncPolicy};
pub use observer::{Observer, on_rollout};
pub use registry::{Kind, Registry};
pub use report::{RecordedTheta, ReportSection, RunView, SectionBody};
pub use rollout::{Outcome, Rewards, Rollout, RolloutStats};
pub use traits::{AdaptContext, Explorer, PolicyRepresentation, Task, UpdateContext, Updater};
pub use trajectory::{Kinematics, Trajectory};

/// Re-exported so components and tests name the same versions.
pub use nalgebra;
pub use rand_chacha;
pub use serde;
pub use serde_json;
pub use typetag;

/// The random stream of one rollout: a pure function of (seed, rollout index),
/// so a run gives the same draws whatever the thread count or order, and a
/// checkpoint needs no RNG state.
pub fn rollout_rng(seed: u64, rollout: usize) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(rollout as u64);
    rng
}
