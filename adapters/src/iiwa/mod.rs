//! The KUKA LBR iiwa 7 R800 as a psearch [`Task`](psearch_core::Task).

pub mod error;
pub mod kinematics;
pub mod protocol;

pub use error::IiwaError;
pub mod client;
pub mod reward;
