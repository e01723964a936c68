//! `psearch run`: one experiment, one seed, its files.
//!
//! DIR/config.toml   the resolved config (after --set and --seed)
//! DIR/curve.csv     `rollout,return`, appended and flushed per rollout
//! DIR/summary.json  final_return, rollouts, seed, wall_seconds, ...
//! DIR/curve.svg     the learning curve
//!
//! Everything is validated and built before DIR is touched; a run that fails
//! midway keeps its curve and writes a summary with `"status": "failed"`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use psearch_core::config::LoadedExperiment;
use psearch_core::{Error, Learner, Result, Rollout, RunRecord, StopReason};
use serde::Serialize;

use crate::output::{CsvAppender, create_dir, write_atomic};
use crate::plot::{Series, learning_curves};
use crate::stats::spread;

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub name: String,
    pub status: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub seed: u64,
    pub rollouts: usize,
    pub final_return: Option<f64>,
    pub best_return: Option<f64>,
    pub stop: Option<StopReason>,
    /// Rollout index of the `stop_after_successes`-th consecutive success.
    pub success_at: Option<usize>,
    pub successes: usize,
    pub wall_seconds: f64,
    pub final_theta: Vec<f64>,
    pub psearch_version: &'static str,
}

impl Summary {
    pub fn new(
        name: &str,
        seed: u64,
        learner: &Learner,
        wall_seconds: f64,
        error: Option<&Error>,
    ) -> Self {
        let record = learner.record();
        Summary {
            name: name.to_string(),
            status: if error.is_some() { "failed" } else { "ok" },
            error: error.map(|e| e.to_string()),
            seed,
            rollouts: record.returns.len(),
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
            final_theta: record.final_theta.iter().copied().collect(),
            psearch_version: env!("CARGO_PKG_VERSION"),
        }
    }
}

/// Runs a loaded experiment to the end, or to its first error. The learner
/// comes back either way, holding every rollout made.
pub fn execute(
    learner: &mut Learner,
    mut observe: impl FnMut(&Rollout) -> Result<()>,
) -> Result<RunRecord> {
    while !learner.is_done() {
        let r = learner.step()?;
        observe(r)?;
    }
    Ok(learner.record())
}

pub struct RunOptions {
    pub out: PathBuf,
    /// Replace a previous run in `out`.
    pub force: bool,
    pub progress: bool,
}

/// `psearch run`, for a learner built (and so validated) from `loaded`.
/// Returns the summary of a finished run; a run that failed midway has
/// written its files and returns the error.
pub fn run(loaded: &LoadedExperiment, mut learner: Learner, opts: &RunOptions) -> Result<Summary> {
    let exp = &loaded.experiment;
    let out = &opts.out;
    if !opts.force && (out.join("summary.json").exists() || out.join("curve.csv").exists()) {
        return Err(Error::Config(format!(
            "{} already holds a run (curve.csv or summary.json); choose another --out or pass --force",
            out.display()
        )));
    }
    create_dir(out)?;
    write_atomic(&out.join("config.toml"), loaded.resolved_toml())?;
    let mut curve = CsvAppender::create(&out.join("curve.csv"), "rollout,return")?;
    let name = loaded.name();
    let bar = progress_bar(opts.progress, exp.rollouts as u64, &name);
    let start = Instant::now();
    let result = execute(&mut learner, |r| {
        bar.inc(1);
        curve.row(&format!("{},{}", r.index, r.ret()))
    });
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let summary = Summary::new(&name, exp.seed, &learner, wall, result.as_ref().err());
    write_summary(out, &summary)?;
    let returns = learner.record().returns;
    if !returns.is_empty() {
        let curve: Vec<_> = returns.iter().map(|&r| spread(&[r])).collect();
        learning_curves(
            &out.join("curve.svg"),
            &format!("{name} (seed {})", exp.seed),
            "return",
            &[Series {
                name: &name,
                curve: &curve,
            }],
        )?;
    }
    result.map(|_| summary)
}

pub fn write_summary(dir: &Path, summary: &Summary) -> Result<()> {
    let json = serde_json::to_string_pretty(summary).map_err(|e| Error::Config(e.to_string()))?;
    write_atomic(&dir.join("summary.json"), json + "\n")
}

/// A progress bar on stderr (drawn only when stderr is a terminal).
pub fn progress_bar(enabled: bool, len: u64, label: &str) -> ProgressBar {
    if !enabled {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(label.to_string());
    bar
}
