//! Movement primitives as policies: theta (the forcing-term weights) in,
//! desired trajectory out.
//!
//! - [`dmp`]: the paper's DMP, Eq. (1)-(2), learned from a demonstration.
//! - [`ijspeert`]: the 2007 Schaal-Ijspeert-Hoffmann primitive that the
//!   trajectory-fitting benchmark (Fig. 3) uses.

pub mod demonstration;
pub mod dmp;
pub mod ijspeert;
mod kernels;

pub use demonstration::Demonstration;
pub use dmp::{Dmp, DmpConfig};
pub use ijspeert::{Ijspeert, IjspeertConfig};
