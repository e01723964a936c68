//! `psearch.Experiment`: a config loaded (or given as a dict) and validated
//! exactly as the command line does, and its runs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use numpy::PyArray1;
use psearch::files::{CurveFile, RunSummary};
use psearch::journal::{self, Record};
use psearch::run::{RunOptions, run_experiment};
use psearch::{BuildOptions, Experiment as CoreExperiment, LoadedExperiment, RunRecord};
use psearch::{SyncPolicy, serde_json};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{array1, json_to_py, to_toml};
use crate::errors::{IntoPy, clear_task_exception, raise, to_py};
use crate::task::with_callable;

/// `set=` as the command line's `--set KEY=VALUE` list: a dict's values are
/// written as TOML (so `{"explorer.beta_0": 500}` is `explorer.beta_0=500`),
/// a list's strings are taken as they are.
pub fn overrides(set: Option<&Bound<'_, PyAny>>, seed: Option<u64>) -> PyResult<Vec<String>> {
    let mut out = Vec::new();
    if let Some(set) = set {
        if let Ok(d) = set.cast::<PyDict>() {
            for (k, v) in d.iter() {
                let k: String = k.extract()?;
                let value = to_toml(&v, &k)?;
                out.push(format!("{k}={value}"));
            }
        } else {
            for item in set.try_iter()? {
                out.push(item?.extract::<String>()?);
            }
        }
    }
    if let Some(s) = seed {
        out.push(format!("seed={s}"));
    }
    Ok(out)
}

/// The `[task] type` of a loaded config.
fn task_type(loaded: &LoadedExperiment) -> Option<&str> {
    loaded.table.get("task")?.get("type")?.as_str()
}

/// Refuses a callable for a task that is not `python`, and no callable for
/// one that is, before anything runs.
pub fn check_callable(
    py: Python<'_>,
    loaded: &LoadedExperiment,
    task: Option<&Py<PyAny>>,
    needed: bool,
) -> PyResult<()> {
    let is_python = task_type(loaded) == Some("python");
    match (is_python, task) {
        (false, Some(_)) => Err(raise(
            py,
            "ConfigError",
            &format!(
                "task=: a callable is given, but this config's [task] type is `{}`, not `python`",
                task_type(loaded).unwrap_or("?")
            ),
            Some("task.type"),
        )),
        (true, None) if needed => Err(raise(
            py,
            "ConfigError",
            "[task] type = \"python\": pass the callable that executes a rollout as task=",
            Some("task"),
        )),
        (_, Some(t)) if !t.bind(py).is_callable() => Err(raise(
            py,
            "ConfigError",
            "task=: the task must be callable (trajectory -> rewards)",
            Some("task"),
        )),
        _ => Ok(()),
    }
}

/// A validated experiment config: `psearch.Experiment.load(path)` or
/// `psearch.Experiment.from_dict({...})`.
#[pyclass(module = "psearch", frozen)]
pub struct Experiment {
    pub(crate) loaded: LoadedExperiment,
}

impl Experiment {
    fn new(py: Python<'_>, loaded: LoadedExperiment) -> PyResult<Self> {
        loaded.experiment.validate(&loaded.context).py_err(py)?;
        Ok(Experiment { loaded })
    }

    /// The learner of this config, with `task` as a Python task's callable.
    pub fn build(&self, py: Python<'_>, task: Option<&Py<PyAny>>) -> PyResult<psearch::Learner> {
        let callable = task.map(|t| t.clone_ref(py));
        with_callable(callable, || {
            self.loaded.experiment.build(&self.loaded.context)
        })
        .py_err(py)
    }
}

#[pymethods]
impl Experiment {
    /// Reads the TOML config at `path`, applies `set` (a dict of dotted
    /// keys, or `--set`-style "KEY=VALUE" strings) and `seed`, and checks
    /// every value: the same loading, validation and messages as
    /// `psearch run PATH --set ... --seed ...`.
    #[staticmethod]
    #[pyo3(signature = (path, set=None, seed=None))]
    fn load(
        py: Python<'_>,
        path: PathBuf,
        set: Option<&Bound<'_, PyAny>>,
        seed: Option<u64>,
    ) -> PyResult<Self> {
        let o = overrides(set, seed)?;
        let loaded = CoreExperiment::load(&path, &o, &crate::registry()).py_err(py)?;
        Self::new(py, loaded)
    }

    /// The same from a dict shaped like the TOML file (`{"rollouts": 100,
    /// "policy": {"type": "dmp", ...}, ...}`); relative paths in it (a
    /// demonstration) resolve against `base_dir` (default: the current folder).
    #[staticmethod]
    #[pyo3(signature = (config, set=None, seed=None, base_dir=None))]
    fn from_dict(
        py: Python<'_>,
        config: &Bound<'_, PyDict>,
        set: Option<&Bound<'_, PyAny>>,
        seed: Option<u64>,
        base_dir: Option<PathBuf>,
    ) -> PyResult<Self> {
        let o = overrides(set, seed)?;
        let table = to_toml(config.as_any(), "")?;
        let text = toml::to_string(&table)
            .map_err(|e| raise(py, "ConfigError", &format!("the config dict: {e}"), None))?;
        let base = base_dir.unwrap_or_else(|| PathBuf::from("."));
        let base_dir =
            std::path::absolute(&base).map_err(|e| to_py(py, psearch::Error::io(&base, e)))?;
        let loaded = CoreExperiment::parse(
            &text,
            &o,
            BuildOptions {
                base_dir,
                ..Default::default()
            },
            &crate::registry(),
        )
        .py_err(py)?;
        Self::new(py, loaded)
    }

    /// The experiment's name (its `name` key, or the file's stem).
    #[getter]
    fn name(&self) -> String {
        self.loaded.name()
    }

    /// The seed its runs use.
    #[getter]
    fn seed(&self) -> u64 {
        self.loaded.experiment.seed
    }

    /// The rollout budget.
    #[getter]
    fn rollouts(&self) -> usize {
        self.loaded.experiment.rollouts
    }

    /// The resolved config (overrides applied) as the TOML text a run
    /// writes to its config.toml.
    #[getter]
    fn toml(&self, py: Python<'_>) -> PyResult<String> {
        self.loaded.resolved_toml().py_err(py)
    }

    /// The resolved config as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.loaded.table)
            .map_err(|e| to_py(py, psearch::Error::from(e)))?;
        json_to_py(py, &v)
    }

    /// Runs the experiment to its end in this process, with the GIL
    /// released while Rust computes (a Python task takes it back for each
    /// rollout). `task`: the callable of a `[task] type = "python"`
    /// (trajectory -> per-step rewards). With `out`, writes what
    /// `psearch run CONFIG --out OUT` writes (config.toml, journal.jsonl,
    /// curve.csv, summary.json, curve.svg) through the same code, so
    /// `psearch resume OUT` (or `psearch.resume(OUT, task=...)`) goes on from
    /// it; `force` replaces a run already there; `sync` ("every-rollout" or
    /// "batched") is `--journal-sync`. A run that fails midway raises the
    /// error, with what it did so far as the exception's `result`.
    #[pyo3(signature = (out=None, task=None, force=false, sync=None))]
    fn run(
        &self,
        py: Python<'_>,
        out: Option<PathBuf>,
        task: Option<Py<PyAny>>,
        force: bool,
        sync: Option<&str>,
    ) -> PyResult<RunResult> {
        check_callable(py, &self.loaded, task.as_ref(), true)?;
        let sync = parse_sync(py, sync)?;
        let learner = self.build(py, task.as_ref())?;
        clear_task_exception();
        let loaded = &self.loaded;
        match out {
            Some(out) => {
                let outcome = py.detach(|| {
                    run_experiment(
                        loaded,
                        learner,
                        &RunOptions {
                            out: out.clone(),
                            force,
                            progress: false,
                            sync,
                        },
                    )
                });
                finish(py, outcome.map(drop), || RunResult::from_folder(py, &out))
            }
            None => {
                let mut learner = learner;
                let start = Instant::now();
                let outcome = py.detach(|| learner.run(&mut Interruptible(Instant::now())));
                let record = match &outcome {
                    Ok(r) => r.clone(),
                    Err(_) => learner.record(),
                };
                let summary = RunSummary::new(
                    &loaded.name(),
                    &learner,
                    &record,
                    start.elapsed().as_secs_f64(),
                    outcome.as_ref().err(),
                );
                finish(py, outcome.map(drop), || {
                    RunResult::from_record(py, &record, &summary)
                })
            }
        }
    }

    /// A learner for rollouts executed by the caller (ask/tell), starting
    /// from this config. With `out`, its state is journaled there as
    /// `psearch ask OUT --config CONFIG` would start it (`force` replaces a
    /// run already there). `task`: the callable of a `python` task, used
    /// by `Learner.step()`.
    #[pyo3(signature = (task=None, out=None, force=false))]
    fn learner(
        &self,
        py: Python<'_>,
        task: Option<Py<PyAny>>,
        out: Option<PathBuf>,
        force: bool,
    ) -> PyResult<crate::learner::Learner> {
        check_callable(py, &self.loaded, task.as_ref(), false)?;
        let learner = self.build(py, task.as_ref())?;
        let journal = match &out {
            Some(dir) => Some(
                psearch::journal::create_run(&self.loaded, dir, force, SyncPolicy::EveryRecord)
                    .py_err(py)?,
            ),
            None => None,
        };
        Ok(crate::learner::Learner::new(
            self.loaded.name(),
            learner,
            out,
            journal,
        ))
    }

    /// The config's policy alone, built (for drawing or rolling out a movement).
    fn policy(&self, py: Python<'_>) -> PyResult<crate::policy::Policy> {
        let p = self
            .loaded
            .experiment
            .build_policy(&self.loaded.context)
            .py_err(py)?;
        Ok(crate::policy::Policy::from_box(p))
    }

    fn __repr__(&self) -> String {
        format!(
            "Experiment(name={:?}, seed={}, rollouts={})",
            self.loaded.name(),
            self.loaded.experiment.seed,
            self.loaded.experiment.rollouts
        )
    }
}

/// An observer that lets Ctrl-C stop an in-memory run: every 50 ms it
/// takes the GIL and runs Python's signal handlers; a `KeyboardInterrupt`
/// ends the run and is raised again as itself.
struct Interruptible(Instant);

impl psearch::Observer for Interruptible {
    fn on_rollout(&mut self, _: &psearch::Rollout) -> psearch::Result<()> {
        if self.0.elapsed().as_millis() < 50 {
            return Ok(());
        }
        self.0 = Instant::now();
        Python::attach(|py| py.check_signals()).map_err(|e| {
            crate::errors::stash_task_exception(e);
            psearch::Error::Protocol("interrupted".into())
        })
    }
}

/// `sync=` as `--journal-sync`.
pub fn parse_sync(py: Python<'_>, sync: Option<&str>) -> PyResult<Option<SyncPolicy>> {
    match sync {
        None => Ok(None),
        Some("every-rollout") => Ok(Some(SyncPolicy::EveryRecord)),
        Some("batched") => Ok(Some(SyncPolicy::BATCHED)),
        Some(other) => Err(raise(
            py,
            "ConfigError",
            &format!("sync: expected \"every-rollout\" or \"batched\", got {other:?}"),
            Some("sync"),
        )),
    }
}

/// The result of a run that ended, or the error of one that failed (with
/// the partial result as its `result` attribute).
fn finish(
    py: Python<'_>,
    outcome: psearch::Result<()>,
    result: impl FnOnce() -> PyResult<RunResult>,
) -> PyResult<RunResult> {
    match outcome {
        Ok(()) => result(),
        Err(e) => {
            let err = to_py(py, e);
            if let Ok(r) = result() {
                let _ = err.value(py).setattr("result", Py::new(py, r)?);
            }
            Err(err)
        }
    }
}

/// `psearch resume DIR` from Python: replays the run's journal and runs on
/// to its end, writing the same files; `task` is the callable of a
/// `python` task (the journal cannot hold it).
#[pyfunction]
#[pyo3(signature = (dir, task=None, sync=None))]
pub fn resume(
    py: Python<'_>,
    dir: PathBuf,
    task: Option<Py<PyAny>>,
    sync: Option<&str>,
) -> PyResult<RunResult> {
    let sync = parse_sync(py, sync)?;
    clear_task_exception();
    let outcome = py.detach(|| {
        with_callable(task, || {
            psearch::run::resume(
                &dir,
                BuildOptions::default(),
                false,
                sync,
                &crate::registry(),
            )
        })
    });
    finish(py, outcome.map(drop), || RunResult::from_folder(py, &dir))
}

/// What a run produced: `returns` and `successes` per rollout and the
/// final mean `final_theta` (numpy arrays), and `summary` (the dict
/// summary.json holds).
#[pyclass(module = "psearch", frozen)]
pub struct RunResult {
    /// Return of every rollout, in order.
    #[pyo3(get)]
    returns: Py<PyArray1<f64>>,
    /// Whether each rollout succeeded (False where the task reports no success).
    #[pyo3(get)]
    successes: Py<PyArray1<bool>>,
    /// The final mean theta.
    #[pyo3(get)]
    final_theta: Py<PyArray1<f64>>,
    /// The run's summary, as summary.json has it.
    #[pyo3(get)]
    summary: Py<PyAny>,
    /// The run's folder (None for a run without `out`).
    #[pyo3(get)]
    out: Option<PathBuf>,
}

impl RunResult {
    fn from_record(py: Python<'_>, record: &RunRecord, summary: &RunSummary) -> PyResult<Self> {
        let successes: Vec<bool> = record.successes.iter().map(|s| *s == Some(true)).collect();
        Ok(RunResult {
            returns: array1(py, &record.returns).unbind(),
            successes: PyArray1::from_vec(py, successes).unbind(),
            final_theta: array1(py, record.final_theta.as_slice()).unbind(),
            summary: summary_dict(py, summary)?,
            out: None,
        })
    }

    /// Read back from the files a run wrote: curve.csv (returns, in the
    /// shortest exact form), the journal (success flags), summary.json.
    pub fn from_folder(py: Python<'_>, dir: &Path) -> PyResult<Self> {
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read_to_string(&p).map_err(|e| to_py(py, psearch::Error::io(&p, e)))
        };
        let bad = |what: String| to_py(py, psearch::Error::Journal(what));
        let mut returns = Vec::new();
        for line in read(CurveFile::FILE)?.lines().skip(1) {
            let v = line
                .split_once(',')
                .and_then(|(_, r)| r.parse::<f64>().ok())
                .ok_or_else(|| bad(format!("{}: bad line {line:?}", CurveFile::FILE)))?;
            returns.push(v);
        }
        let contents = journal::read(dir).py_err(py)?;
        let successes: Vec<bool> = contents
            .records
            .iter()
            .filter_map(|r| match r {
                Record::Rollout { success, .. } => Some(*success == Some(true)),
                _ => None,
            })
            .collect();
        let summary: RunSummary = serde_json::from_str(&read(RunSummary::FILE)?)
            .map_err(|e| bad(format!("{}: {e}", RunSummary::FILE)))?;
        Ok(RunResult {
            returns: array1(py, &returns).unbind(),
            successes: PyArray1::from_vec(py, successes).unbind(),
            final_theta: array1(py, &summary.final_theta).unbind(),
            summary: summary_dict(py, &summary)?,
            out: Some(dir.to_path_buf()),
        })
    }
}

/// A summary as a dict (the keys of summary.json).
pub fn summary_dict(py: Python<'_>, s: &RunSummary) -> PyResult<Py<PyAny>> {
    let v = serde_json::to_value(s).map_err(|e| to_py(py, psearch::Error::from(e)))?;
    Ok(json_to_py(py, &v)?.unbind())
}

#[pymethods]
impl RunResult {
    /// Rollouts executed.
    fn __len__(&self, py: Python<'_>) -> usize {
        numpy::PyUntypedArrayMethods::len(self.returns.bind(py))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let s = self.summary.bind(py);
        let get = |k: &str| -> PyResult<String> { Ok(s.get_item(k)?.repr()?.to_string()) };
        Ok(format!(
            "RunResult(name={}, status={}, rollouts={}, final_return={})",
            get("name")?,
            get("status")?,
            get("rollouts")?,
            get("final_return")?
        ))
    }
}

/// Rows of a CSV table (header first) as dicts: numbers as float (or int),
/// empty cells as None.
pub fn csv_rows<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyList>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let rows = PyList::empty(py);
    for line in lines.filter(|l| !l.is_empty()) {
        let d = PyDict::new(py);
        for (k, v) in header.iter().zip(line.split(',')) {
            if v.is_empty() {
                d.set_item(k, py.None())?;
            } else if let Ok(i) = v.parse::<i64>() {
                d.set_item(k, i)?;
            } else if let Ok(f) = v.parse::<f64>() {
                d.set_item(k, f)?;
            } else {
                d.set_item(k, v)?;
            }
        }
        rows.append(d)?;
    }
    Ok(rows)
}
