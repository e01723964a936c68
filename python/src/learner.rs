//! `psearch.Learner`: ask/tell for rollouts executed in Python (pycma's
//! habit), with the refusals of `psearch tell` and, given a folder, the
//! same journal.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::PyArray1;
use psearch::journal::{FILE, Journal, reopen};
use psearch::run::write_folder;
use psearch::{BuildOptions, Error, Outcome, Rewards, SyncPolicy};
use pyo3::prelude::*;

use crate::convert::{array1, dvector, py_to_json, vector};
use crate::errors::{IntoPy, clear_task_exception, to_py};
use crate::experiment::summary_dict;
use crate::task::{Trajectory, with_callable};

struct Inner {
    name: String,
    learner: psearch::Learner,
    dir: Option<PathBuf>,
    journal: Option<Journal>,
}

/// A run driven from Python: `ask()` the next rollout, execute it, `tell()`
/// its rewards. Proposals are a pure function of the seed and the state, so
/// asking twice gives the same rollout.
#[pyclass(module = "psearch", frozen)]
pub struct Learner {
    inner: Mutex<Inner>,
}

/// The next rollout to execute: its `index`, parameters `theta`, whether
/// exploration was added (`explored`) and the desired `trajectory`.
#[pyclass(module = "psearch", frozen)]
pub struct Proposal {
    /// The rollout's index (tell it back with its rewards).
    #[pyo3(get)]
    index: usize,
    /// Its parameters theta (dimension-major: theta[d * kernels + i]).
    #[pyo3(get)]
    theta: Py<PyArray1<f64>>,
    /// False for an evaluation of the mean without exploration.
    #[pyo3(get)]
    explored: bool,
    /// The desired trajectory to execute (steps x dims arrays).
    #[pyo3(get)]
    trajectory: Py<Trajectory>,
}

#[pymethods]
impl Proposal {
    fn __repr__(&self) -> String {
        format!("Proposal(index={}, explored={})", self.index, self.explored)
    }
}

impl Learner {
    /// A learner over `learner`, journaling to `journal` in `dir` when given.
    pub fn new(
        name: String,
        learner: psearch::Learner,
        dir: Option<PathBuf>,
        journal: Option<Journal>,
    ) -> Self {
        Learner {
            inner: Mutex::new(Inner {
                name,
                learner,
                dir,
                journal,
            }),
        }
    }

    fn lock(&self, py: Python<'_>) -> PyResult<std::sync::MutexGuard<'_, Inner>> {
        // try_lock: a second Python thread waiting here would hold the GIL
        // that a Python task of the first one needs.
        self.inner.try_lock().map_err(|e| {
            let why = match e {
                std::sync::TryLockError::WouldBlock => "the learner is busy in another thread",
                std::sync::TryLockError::Poisoned(_) => "the learner was poisoned by a panic",
            };
            to_py(py, Error::Protocol(why.into()))
        })
    }
}

impl Inner {
    /// Records a told rollout: in the journal, and the folder's files at the end.
    fn record(&mut self, proposal: psearch::Proposal, outcome: Outcome) -> psearch::Result<()> {
        match &mut self.journal {
            Some(j) => {
                self.learner.tell(proposal, outcome, j)?;
                j.sync()?;
            }
            None => self.learner.tell(proposal, outcome, &mut ())?,
        }
        self.after_change()
    }

    fn after_change(&mut self) -> psearch::Result<()> {
        if let (Some(dir), true) = (&self.dir, self.learner.is_done()) {
            write_folder(dir, &self.name, &self.learner)?;
        }
        Ok(())
    }
}

#[pymethods]
impl Learner {
    /// Reopens the run journaled in `dir` (by `Experiment.learner(out=...)`
    /// or `psearch ask`), replayed to where it stopped; `task` is the
    /// callable of a `python` task.
    #[staticmethod]
    #[pyo3(signature = (dir, task=None))]
    fn open(py: Python<'_>, dir: PathBuf, task: Option<Py<PyAny>>) -> PyResult<Self> {
        let r = py
            .detach(|| {
                with_callable(task, || {
                    reopen(&dir, BuildOptions::default(), &crate::registry())
                })
            })
            .py_err(py)?;
        let journal = Journal::open(&dir.join(FILE), SyncPolicy::EveryRecord).py_err(py)?;
        Ok(Learner::new(r.name, r.learner, Some(dir), Some(journal)))
    }

    /// The next rollout to execute. Raises `ProtocolError` once the run has ended.
    fn ask(&self, py: Python<'_>) -> PyResult<Proposal> {
        let mut g = self.lock(py)?;
        let p = g.learner.propose().py_err(py)?;
        let traj = g.learner.trajectory(&p.theta).py_err(py)?;
        let trajectory = Py::new(py, Trajectory::new(py, traj, p.index))?;
        Ok(Proposal {
            index: p.index,
            theta: dvector(py, &p.theta).unbind(),
            explored: p.explored,
            trajectory,
        })
    }

    /// Records the result of the rollout asked last and updates: exactly
    /// one of `rewards` (r_t >= 0, one per sample), `log_rewards` (ln r_t,
    /// -inf for a zero reward) or, alone, a `measurement` the config's task
    /// scores; `success` where the task has a notion of it. The refusals of
    /// `psearch tell`: a rollout told twice, one not asked yet, a run that
    /// has ended (`ProtocolError`); a wrong number of rewards
    /// (`DimensionError`) or unusable ones (`RewardError`).
    #[pyo3(signature = (index, rewards=None, *, log_rewards=None, measurement=None, success=None))]
    fn tell(
        &self,
        py: Python<'_>,
        index: usize,
        rewards: Option<&Bound<'_, PyAny>>,
        log_rewards: Option<&Bound<'_, PyAny>>,
        measurement: Option<&Bound<'_, PyAny>>,
        success: Option<bool>,
    ) -> PyResult<()> {
        let mut g = self.lock(py)?;
        let inner = &mut *g;
        if inner.learner.is_done() {
            return Err(to_py(
                py,
                Error::Protocol("the run has ended; there is nothing to tell".into()),
            ));
        }
        let proposal = inner.learner.propose().py_err(py)?;
        let k = proposal.index;
        if index < k {
            return Err(to_py(
                py,
                Error::Protocol(format!("rollout {index} was already told; the next is {k}")),
            ));
        }
        if index > k {
            return Err(to_py(
                py,
                Error::Protocol(format!(
                    "rollout {index} has not been asked; the next is {k}"
                )),
            ));
        }
        let steps = inner.learner.policy().steps();
        let measurement = measurement
            .filter(|m| !m.is_none())
            .map(|m| py_to_json(m, "measurement"))
            .transpose()?;
        let outcome = match (rewards, log_rewards, measurement) {
            (Some(r), None, m) => Outcome {
                rewards: Rewards::Linear(vector(r, Some(steps), "rewards")?),
                success,
                measurement: m.unwrap_or_default(),
            },
            (None, Some(l), m) => Outcome {
                rewards: Rewards::Log(vector(l, Some(steps), "log_rewards")?),
                success,
                measurement: m.unwrap_or_default(),
            },
            (None, None, Some(m)) => {
                let mut o = inner.learner.score(&m).py_err(py)?;
                if success.is_some() {
                    o.success = success;
                }
                o
            }
            _ => {
                return Err(to_py(
                    py,
                    Error::Protocol(
                        "a result gives exactly one of `rewards`, `log_rewards`, or (alone) `measurement`"
                            .into(),
                    ),
                ));
            }
        };
        inner.record(proposal, outcome).py_err(py)
    }

    /// Executes the next rollout (a batch of `rollouts_per_update`) with
    /// the config's task, the GIL released (a `python` task's callable is
    /// called with it held), and records it. Returns how many rollouts
    /// were recorded.
    fn step(&self, py: Python<'_>) -> PyResult<usize> {
        let mut g = self.lock(py)?;
        let inner = &mut *g;
        if inner.learner.is_done() {
            return Err(to_py(
                py,
                Error::Protocol("the run has already ended".into()),
            ));
        }
        clear_task_exception();
        let done = py.detach(|| match &mut inner.journal {
            Some(j) => inner.learner.step_batch(j),
            None => inner.learner.step_batch(&mut ()),
        });
        let done = done.py_err(py)?;
        inner.after_change().py_err(py)?;
        Ok(done)
    }

    /// Whether the run has ended (budget, successes or convergence).
    #[getter]
    fn done(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.lock(py)?.learner.is_done())
    }

    /// The current mean theta_k.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(dvector(py, self.lock(py)?.learner.theta()))
    }

    /// Return of every rollout told so far.
    #[getter]
    fn returns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let g = self.lock(py)?;
        let r: Vec<f64> = g.learner.rollouts().iter().map(|r| r.ret()).collect();
        Ok(array1(py, &r))
    }

    /// Rollouts told so far.
    fn __len__(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(self.lock(py)?.learner.rollouts().len())
    }

    /// The run's summary so far (the keys of summary.json).
    fn summary(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let g = self.lock(py)?;
        let record = g.learner.record();
        let s = psearch::files::RunSummary::new(&g.name, &g.learner, &record, 0.0, None);
        summary_dict(py, &s)
    }

    /// The policy's sizes: (steps, dims, n_params).
    #[getter]
    fn shape(&self, py: Python<'_>) -> PyResult<(usize, usize, usize)> {
        let g = self.lock(py)?;
        let p = g.learner.policy();
        Ok((p.steps(), p.dims(), p.n_params()))
    }

    /// Writes the folder's curve.csv, summary.json and curve.svg for the
    /// run as it is (a learner with a folder; at the end of a run this
    /// happens by itself).
    fn write(&self, py: Python<'_>) -> PyResult<()> {
        let g = self.lock(py)?;
        match &g.dir {
            Some(dir) => write_folder(dir, &g.name, &g.learner).map(drop).py_err(py),
            None => Err(to_py(
                py,
                Error::Protocol("this learner has no folder (create it with out=)".into()),
            )),
        }
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let g = self.lock(py)?;
        Ok(format!(
            "Learner(name={:?}, rollouts={}, done={})",
            g.name,
            g.learner.rollouts().len(),
            g.learner.is_done()
        ))
    }
}
