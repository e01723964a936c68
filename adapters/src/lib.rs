//! psearch-adapters: tasks that run on real robots, and the virtual robots
//! that stand in for them in tests.
//!
//! - [`iiwa`]: the KUKA LBR iiwa 7 R800 over the KUKA Sunrise Toolbox (KST)
//!   TCP protocol (`[task] type = "iiwa"`), and [`iiwa::sim`], a virtual iiwa
//!   that speaks the same protocol on loopback.

#![deny(missing_docs)]

pub mod iiwa;

/// Keeps this crate's typetag registration (`[task] type = "iiwa"`) in a
/// binary: call it (or name any function of this crate) from the binary,
/// like the facade's `link_components`.
#[doc(hidden)]
pub fn link() -> usize {
    std::hint::black_box(iiwa::IiwaSettings::new as fn(&_, &_) -> _) as usize
}
