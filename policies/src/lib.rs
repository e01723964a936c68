//! Movement primitives as policies: theta (the forcing-term weights) in,
//! desired trajectory out.
//!
//! - [`dmp`]: the paper's DMP, Eq. (1)-(2), learned from a demonstration.
//! - [`ijspeert`]: the 2007 Schaal-Ijspeert-Hoffmann primitive that the
//!   trajectory-fitting benchmark (Fig. 3) uses.
//! - [`demonstration`]: the CSV a primitive's initial weights, start, goal
//!   and duration can be learned from.
//!
//! Every size is checked before anything is allocated: samples
//! (`duration / dt`), `kernels` and dimensions against
//! [`psearch_core::limits`], and samples x kernels of the precomputed basis
//! against [`MAX_BASIS_ENTRIES`], samples x dimensions of a trajectory
//! against [`MAX_TRAJECTORY_ENTRIES`].
//!
//! Both report their configured duration and goal through
//! [`PolicyRepresentation::duration`](psearch_core::PolicyRepresentation::duration)
//! and [`goal`](psearch_core::PolicyRepresentation::goal).
#![deny(missing_docs)]

pub mod demonstration;
pub mod dmp;
pub mod ijspeert;
mod kernels;

pub use demonstration::Demonstration;
pub use dmp::{Dmp, DmpConfig};
pub use ijspeert::{Ijspeert, IjspeertConfig};
pub use kernels::{MAX_BASIS_ENTRIES, MAX_TRAJECTORY_ENTRIES};

/// Registers this crate's `[policy]` types. Calling it is also what links
/// their typetag registrations into a binary.
pub fn register(registry: &mut psearch_core::Registry) {
    registry
        .policy::<IjspeertConfig>(
            "ijspeert",
            "the Ijspeert/Schaal DMP with Euler steps (the Fig. 3 benchmark's)",
            "",
        )
        .policy::<DmpConfig>(
            "dmp",
            "the paper's DMP, Eq. (1)-(2), RK4; learned from a demonstration CSV",
            "",
        );
}
