//! psearch-adapters: tasks that run on real robots, and the virtual robots
//! that stand in for them in tests.
//!
//! - [`iiwa`]: the KUKA LBR iiwa 7 R800 over the KUKA Sunrise Toolbox (KST)
//!   TCP protocol (`[task] type = "iiwa"`), and [`iiwa::sim`], a virtual iiwa
//!   that speaks the same protocol on loopback.

#![deny(missing_docs)]

pub mod iiwa;

/// Registers this crate's `[task]` types (the KUKA iiwa). Calling it is
/// also what links their typetag registrations into a binary.
pub fn register(registry: &mut psearch_core::Registry) {
    registry.task::<iiwa::IiwaTaskConfig>(
        "iiwa",
        "a KUKA LBR iiwa 7 R800 over KST (real or `psearch iiwa-sim`), behind a safety gate",
        "",
    );
}
