//! The KUKA LBR iiwa 7 R800 as a psearch [`Task`](psearch_core::Task).

pub mod kinematics;
