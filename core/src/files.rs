//! Files a run writes, and the observers that write them.
//!
//! Files a run writes. Final files are written whole (temporary file, then
//! rename), so a crash never leaves a half-written summary; the curve is
//! appended and flushed rollout by rollout, so it never loses a rollout.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::{Error, Kinematics, Learner, Observer, Result, Rollout, RunRecord, StopReason};

/// Writes `contents` to `path` atomically.
pub fn write_atomic(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Creates `path` and its parents.
pub fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))
}

/// A CSV that grows one flushed line at a time.
pub struct CsvAppender {
    path: PathBuf,
    file: File,
}

impl CsvAppender {
    /// Creates (or truncates) `path` with its header line.
    pub fn create(path: &Path, header: &str) -> Result<Self> {
        let mut file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        writeln!(file, "{header}").map_err(|e| Error::io(path, e))?;
        Ok(CsvAppender {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends one line and flushes it.
    pub fn row(&mut self, line: &str) -> Result<()> {
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// A float as CSV text: shortest exact form (exponent for tiny rewards), empty for "none".
pub fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x:?}")).unwrap_or_default()
}

/// DIR/curve.csv, `rollout,return`, one flushed line per rollout: an [`Observer`].
pub struct CurveFile(CsvAppender);

impl CurveFile {
    /// The file's name inside a run's folder.
    pub const FILE: &str = "curve.csv";
    const HEADER: &str = "rollout,return";

    /// Creates DIR/curve.csv holding the rollouts recorded so far (none for a new run).
    pub fn create(dir: &Path, rollouts: &[Rollout]) -> Result<Self> {
        let mut csv = CsvAppender::create(&dir.join(Self::FILE), Self::HEADER)?;
        for r in rollouts {
            csv.row(&Self::line(r))?;
        }
        Ok(CurveFile(csv))
    }

    fn line(r: &Rollout) -> String {
        format!("{},{:?}", r.index, r.ret())
    }
}

impl Observer for CurveFile {
    fn on_rollout(&mut self, rollout: &Rollout) -> Result<()> {
        self.0.row(&Self::line(rollout))
    }
}

/// DIR/summary.json: what a run produced, finished or not.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    /// The experiment's name.
    pub name: String,
    /// `"ok"`; `"faulted"` for a run stopped at a rollout's fault (nothing
    /// recorded for it: `psearch resume` redoes it); `"failed"` for a run
    /// that stopped on any other error.
    pub status: String,
    /// The error that stopped it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The faulted attempts of the whole run, over all its resumes (none of
    /// them is among `rollouts`); absent when nothing faulted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults: Option<Box<FaultSummary>>,
    /// The run's seed.
    pub seed: u64,
    /// Rollouts executed.
    pub rollouts: usize,
    /// Return of rollout 0 (the initial mean when `evaluate_initial`).
    #[serde(default)]
    pub initial_return: Option<f64>,
    /// Return of the last rollout executed.
    pub final_return: Option<f64>,
    /// The best return of any rollout.
    pub best_return: Option<f64>,
    /// Why the run ended (`None` while it has not).
    pub stop: Option<StopReason>,
    /// Rollout index of the `stop_after_successes`-th consecutive success.
    pub success_at: Option<usize>,
    /// Rollouts that succeeded.
    pub successes: usize,
    /// Wall-clock seconds of this execution (since the start or the resume).
    pub wall_seconds: f64,
    /// Share of executed rollouts at the robot's limits (tasks that report it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits_hit_rate: Option<f64>,
    /// Peaks of the initial mean's commanded motion, as the task measures
    /// them (simulated tasks that report them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_kinematics: Option<Kinematics>,
    /// The same of the final mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_kinematics: Option<Kinematics>,
    /// Rollouts whose exploration was drawn again to stay within
    /// `explore_within_limits` (absent when none was).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub redrawn_explorations: usize,
    /// Updates whose step was shortened to keep the mean within
    /// `mean_within_limits` (absent when none was).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shortened_updates: usize,
    /// The final mean theta.
    pub final_theta: Vec<f64>,
    /// The psearch version that wrote it.
    pub psearch_version: String,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl RunSummary {
    /// The file's name inside a run's folder.
    pub const FILE: &str = "summary.json";

    /// The summary of `learner` as it is, from its `record` (`error`: what
    /// stopped it).
    pub fn new(
        name: &str,
        learner: &Learner,
        record: &RunRecord,
        wall_seconds: f64,
        error: Option<&Error>,
    ) -> Self {
        let status = match error {
            Some(e) if e.is_fault() => "faulted",
            Some(_) => "failed",
            None if record.pending_fault().is_some() => "faulted",
            None => "ok",
        };
        RunSummary {
            name: name.to_string(),
            status: status.into(),
            error: error
                .map(|e| e.to_string())
                .or_else(|| record.pending_fault().map(|f| f.error.clone())),
            faults: FaultSummary::new(record).map(Box::new),
            seed: learner.settings().seed,
            rollouts: record.returns.len(),
            initial_return: record.returns.first().copied(),
            final_return: record.returns.last().copied(),
            best_return: record.returns.iter().copied().reduce(f64::max),
            stop: record.stop,
            success_at: record.success_at,
            successes: record
                .successes
                .iter()
                .filter(|s| **s == Some(true))
                .count(),
            wall_seconds,
            limits_hit_rate: record.limits_hit_rate(),
            initial_kinematics: record.initial_kinematics,
            final_kinematics: record.final_kinematics,
            redrawn_explorations: record.redrawn_explorations,
            shortened_updates: record.shortened_updates,
            final_theta: record.final_theta.iter().copied().collect(),
            psearch_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Writes DIR/summary.json atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self)?;
        write_atomic(&dir.join(Self::FILE), json + "\n")
    }
}

/// How many attempts faulted and why, in a run's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultSummary {
    /// Faulted attempts (each journaled; none is a rollout).
    pub count: usize,
    /// How many faulted for each reason (`"io"`, `"timeout"`, `"nak"`, ...).
    pub by_reason: BTreeMap<String, usize>,
    /// The rollout of the last fault.
    pub last_rollout: usize,
    /// The last fault's error.
    pub last_error: String,
    /// Whether the last fault's rollout has been redone since (false: the
    /// run stopped there and `psearch resume` redoes it).
    pub redone: bool,
}

impl FaultSummary {
    /// The faults of `record`, `None` when there are none.
    pub fn new(record: &RunRecord) -> Option<Self> {
        let last = record.faults.last()?;
        let mut by_reason = BTreeMap::new();
        for f in &record.faults {
            *by_reason.entry(f.reason.clone()).or_insert(0) += 1;
        }
        Some(FaultSummary {
            count: record.faults.len(),
            by_reason,
            last_rollout: last.index,
            last_error: last.error.clone(),
            redone: record.pending_fault().is_none(),
        })
    }
}

/// Writes DIR/summary.json when the run ends (also when it failed): an [`Observer`].
pub struct SummaryFile {
    dir: PathBuf,
    name: String,
    start: Instant,
    /// The summary written last.
    pub written: Option<RunSummary>,
}

impl SummaryFile {
    /// A summary of experiment `name` in `dir`, timed from now.
    pub fn new(dir: &Path, name: &str) -> Self {
        SummaryFile {
            dir: dir.to_path_buf(),
            name: name.to_string(),
            start: Instant::now(),
            written: None,
        }
    }
}

impl Observer for SummaryFile {
    fn on_end(
        &mut self,
        learner: &Learner,
        record: &RunRecord,
        error: Option<&Error>,
    ) -> Result<()> {
        let summary = RunSummary::new(
            &self.name,
            learner,
            record,
            self.start.elapsed().as_secs_f64(),
            error,
        );
        summary.write(&self.dir)?;
        self.written = Some(summary);
        Ok(())
    }
}
