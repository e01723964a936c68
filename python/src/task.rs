//! `[task] type = "python"`: a task whose rollouts a Python callable
//! executes, once per rollout, with the desired trajectory.
//!
//! The callable is not part of the config (a config is data): the caller
//! passes it to `Experiment.run(task=...)` or `Experiment.learner(task=...)`,
//! which hand it to the build through [`with_callable`]. An exception in the
//! callable, or a result that is not per-step rewards, is the rollout's
//! `Error::Task`, with the Python traceback in its message.

use std::cell::RefCell;

use numpy::PyArray2;
use psearch::nalgebra::DMatrix;
use psearch::{
    BuildContext, Error, Outcome, Result, Rewards, Task, TaskConfig, Trajectory as CoreTrajectory,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::{Deserialize, Serialize};

use crate::convert::{array2, py_to_json, vector};
use crate::errors::stash_task_exception;

thread_local! {
    /// The callable the next build of a `python` task on this thread gets.
    static PENDING: RefCell<Option<Py<PyAny>>> = const { RefCell::new(None) };
}

/// Runs `f` (a build) with `callable` as the callable of any `python` task
/// it builds on this thread.
pub fn with_callable<R>(callable: Option<Py<PyAny>>, f: impl FnOnce() -> R) -> R {
    let previous = PENDING.with(|p| p.replace(callable));
    let out = f();
    PENDING.with(|p| *p.borrow_mut() = previous);
    out
}

/// Registers `[task] type = "python"` (and so keeps its typetag impl linked).
pub fn register(registry: &mut psearch::Registry) {
    registry.task::<PythonTaskConfig>(
        "python",
        "rollouts executed by the Python callable given to run(task=...)",
        "",
    );
}

/// `[task] type = "python"`: no keys; the rollouts are executed by the
/// callable given to `run(task=...)` or `learner(task=...)`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonTaskConfig {}

#[typetag::serde(name = "python")]
impl TaskConfig for PythonTaskConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        let policy = ctx.policy()?;
        Ok(Box::new(PythonTask {
            callable: PENDING.with(|p| {
                p.borrow()
                    .as_ref()
                    .map(|c| Python::attach(|py| c.clone_ref(py)))
            }),
            steps: policy.steps(),
        }))
    }

    /// Nothing to check: the callable arrives with the run.
    fn validate(&self, _ctx: &BuildContext<'_>) -> Result<()> {
        Ok(())
    }
}

/// The live Python task: the callable (if one was given) and the number of
/// rewards it must return.
pub struct PythonTask {
    callable: Option<Py<PyAny>>,
    steps: usize,
}

/// What the task's callable is called with: the desired trajectory of one
/// rollout, as new numpy arrays (steps x dims, Fortran order: one copy of
/// the engine's column-major matrices, the callable may keep them), and the
/// rollout's index.
#[pyclass(module = "psearch", frozen, name = "Trajectory")]
pub struct Trajectory {
    /// Index of the rollout this trajectory is executed for.
    #[pyo3(get)]
    index: usize,
    /// Seconds between samples.
    #[pyo3(get)]
    dt: f64,
    positions: Py<PyArray2<f64>>,
    velocities: Py<PyArray2<f64>>,
    accelerations: Py<PyArray2<f64>>,
}

impl Trajectory {
    /// A Python copy of `t`, for rollout `index`.
    pub fn new(py: Python<'_>, t: &CoreTrajectory, index: usize) -> Trajectory {
        let m = |x: &DMatrix<f64>| array2(py, x).unbind();
        Trajectory {
            index,
            dt: t.dt,
            positions: m(&t.positions),
            velocities: m(&t.velocities),
            accelerations: m(&t.accelerations),
        }
    }
}

#[pymethods]
impl Trajectory {
    /// Desired positions, steps x dims (sample j at time (j + 1) dt).
    #[getter]
    fn positions(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.positions.clone_ref(py)
    }
    /// Desired velocities, steps x dims.
    #[getter]
    fn velocities(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.velocities.clone_ref(py)
    }
    /// Desired accelerations, steps x dims.
    #[getter]
    fn accelerations(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.accelerations.clone_ref(py)
    }
    /// Number of samples (rewards the task returns).
    #[getter]
    fn steps(&self, py: Python<'_>) -> usize {
        numpy::PyUntypedArrayMethods::shape(self.positions.bind(py))[0]
    }
    /// Number of dimensions (columns).
    #[getter]
    fn dims(&self, py: Python<'_>) -> usize {
        numpy::PyUntypedArrayMethods::shape(self.positions.bind(py))[1]
    }
    /// Sample times in seconds: dt, 2 dt, ..., steps dt.
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        let n = self.steps(py);
        let t: Vec<f64> = (0..n).map(|j| (j + 1) as f64 * self.dt).collect();
        numpy::PyArray1::from_vec(py, t)
    }
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "Trajectory(index={}, steps={}, dims={}, dt={})",
            self.index,
            self.steps(py),
            self.dims(py),
            self.dt
        )
    }
}

/// The outcome a callable returned: per-step rewards (any 1-D array-like),
/// or a dict with `rewards` or `log_rewards` and optionally `success` and
/// `measurement` (JSON-serializable, kept in the journal).
pub fn outcome_from_py(ret: &Bound<'_, PyAny>, steps: usize) -> PyResult<Outcome> {
    let Ok(d) = ret.cast::<PyDict>() else {
        return Ok(Outcome::new(Rewards::Linear(vector(
            ret,
            Some(steps),
            "the rewards",
        )?)));
    };
    for k in d.keys() {
        let k: String = k.extract()?;
        if !["rewards", "log_rewards", "success", "measurement"].contains(&k.as_str()) {
            return Err(pyo3::exceptions::PyKeyError::new_err(format!(
                "unknown key `{k}` in a task's result (expected rewards or log_rewards, success, measurement)"
            )));
        }
    }
    let rewards = match (d.get_item("rewards")?, d.get_item("log_rewards")?) {
        (Some(r), None) => Rewards::Linear(vector(&r, Some(steps), "rewards")?),
        (None, Some(l)) => Rewards::Log(vector(&l, Some(steps), "log_rewards")?),
        _ => {
            return Err(pyo3::exceptions::PyKeyError::new_err(
                "a task's result gives exactly one of `rewards` and `log_rewards`",
            ));
        }
    };
    let success = match d.get_item("success")? {
        Some(s) if !s.is_none() => Some(s.is_truthy()?),
        _ => None,
    };
    let measurement = match d.get_item("measurement")? {
        Some(m) => py_to_json(&m, "measurement")?,
        None => Default::default(),
    };
    Ok(Outcome {
        rewards,
        success,
        measurement,
    })
}

/// A Python exception with its traceback, as `traceback.format_exception` prints it.
pub fn format_exception(py: Python<'_>, e: &PyErr) -> String {
    let formatted = py
        .import("traceback")
        .and_then(|tb| {
            tb.call_method1(
                "format_exception",
                (e.get_type(py), e.value(py), e.traceback(py)),
            )
        })
        .and_then(|lines| lines.extract::<Vec<String>>());
    match formatted {
        Ok(lines) => lines.concat().trim_end().to_string(),
        Err(_) => e.to_string(),
    }
}

impl Task for PythonTask {
    fn execute(&mut self, trajectory: &CoreTrajectory, rollout: usize) -> Result<Outcome> {
        let Some(callable) = &self.callable else {
            return Err(Error::Task(format!(
                "rollout {rollout}: this run's task is a Python callable; pass it as run(task=...) or learner(task=...)"
            )));
        };
        Python::attach(|py| {
            let fail = |e: PyErr| {
                let text = format_exception(py, &e);
                stash_task_exception(e);
                Error::Task(format!(
                    "rollout {rollout}: the Python task failed:\n{text}"
                ))
            };
            let t = Py::new(py, Trajectory::new(py, trajectory, rollout)).map_err(fail)?;
            let ret = callable.call1(py, (t,)).map_err(fail)?;
            outcome_from_py(ret.bind(py), self.steps).map_err(fail)
        })
    }
}

/// Seconds per call of a `python` task's `execute` with `callable` on a
/// fixed trajectory of `steps` x `dims`, called `n` times from Rust with the
/// GIL released (as the loop calls it): the crossing into Python (three
/// numpy arrays, the call, the rewards read back) plus the callable itself.
/// For `python/bench/overhead.py`.
#[pyfunction]
pub fn _time_task_execute(
    py: Python<'_>,
    callable: Py<PyAny>,
    steps: usize,
    dims: usize,
    n: usize,
) -> PyResult<f64> {
    let mut task = PythonTask {
        callable: Some(callable),
        steps,
    };
    let traj = CoreTrajectory::zeros(steps, dims, 0.01);
    let outcome = py.detach(|| {
        let start = std::time::Instant::now();
        for k in 0..n {
            task.execute(&traj, k)?;
        }
        Ok(start.elapsed().as_secs_f64() / n.max(1) as f64)
    });
    outcome.map_err(|e| crate::errors::to_py(py, e))
}
