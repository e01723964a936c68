//! The `psearch` Python package's native module (`psearch._psearch`): the
//! Rust engine behind `psearch.Experiment`, `psearch.Learner`,
//! `psearch.sweep` and `psearch.Policy`, built by maturin.
//!
//! Everything a run computes happens in psearch's own crates (the facade
//! `psearch`, with its command line's `run` and `sweep` modules), so a run
//! started here computes and writes exactly what `psearch run` does. This
//! crate only converts between Python and Rust, releases the GIL while Rust
//! computes, and registers the `[task] type = "python"` component.

#![deny(missing_docs)]

use pyo3::prelude::*;

mod convert;
mod errors;
mod experiment;
mod learner;
mod policy;
mod sweep;
mod task;

/// The native module: its classes and functions, re-exported (with
/// docstrings and type stubs) by `psearch/__init__.py`.
#[pymodule]
fn _psearch(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<experiment::Experiment>()?;
    m.add_class::<experiment::RunResult>()?;
    m.add_class::<learner::Learner>()?;
    m.add_class::<learner::Proposal>()?;
    m.add_class::<task::Trajectory>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(experiment::resume, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::sweep_summary, m)?)?;
    m.add_function(wrap_pyfunction!(task::_time_task_execute, m)?)?;
    Ok(())
}

/// psearch's component types and the `python` task: what every config
/// loaded from Python is checked against.
pub(crate) fn registry() -> psearch::Registry {
    psearch::registry().with(task::register)
}
