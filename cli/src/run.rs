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
use psearch_core::{
    BuildContext, Error, Experiment, Learner, Result, Rollout, RunRecord, StopReason,
};
use serde::Serialize;

use crate::journal::{self, FILE, Journal, Record};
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
    /// Share of executed rollouts at the robot's limits (tasks that report it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits_hit_rate: Option<f64>,
    /// Peaks of the initial and final means' commanded motion, as the task
    /// measures them (simulated tasks that report them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_kinematics: Option<psearch_core::Kinematics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_kinematics: Option<psearch_core::Kinematics>,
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
            limits_hit_rate: record.limits_hit_rate(),
            initial_kinematics: record.initial_kinematics,
            final_kinematics: record.final_kinematics,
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
    let (mut journal, mut curve) = create_run(loaded, &opts.out, opts.force)?;
    drive(
        &loaded.name(),
        &mut learner,
        &mut journal,
        &mut curve,
        &opts.out,
        opts.progress,
    )
}

/// A run's folder reopened: its name and a learner replayed to where the
/// journal ends (a torn last record dropped from the file).
pub struct Reopened {
    pub name: String,
    pub learner: Learner,
    pub loaded: LoadedExperiment,
    pub records: Vec<Record>,
}

/// Reads DIR's journal and replays it through a learner built from the
/// config the run started with. `context` carries --yes / --dry-run.
pub fn reopen(dir: &Path, context: BuildContext) -> Result<Reopened> {
    let contents = journal::read(dir)?;
    let Record::Header {
        name,
        config,
        base_dir,
        ..
    } = &contents.header
    else {
        return Err(Error::Config("journal without a header".into()));
    };
    let on_disk = std::fs::read_to_string(dir.join("config.toml"))
        .map_err(|e| Error::io(dir.join("config.toml"), e))?;
    if on_disk != *config {
        return Err(Error::Config(format!(
            "{}: config.toml differs from the config this run started with (in its journal); a run resumes only with its own config",
            dir.display()
        )));
    }
    let context = BuildContext {
        base_dir: base_dir.clone(),
        ..context
    };
    let loaded = Experiment::parse(config, &[], context)?;
    let mut learner = loaded.experiment.build(&loaded.context)?;
    journal::repair(dir, &contents)?;
    journal::replay(&mut learner, &contents.records, None)?;
    Ok(Reopened {
        name: name.clone(),
        learner,
        loaded,
        records: contents.records,
    })
}

/// Rewrites DIR/curve.csv from the learner's rollouts; returns it open for appending.
pub fn rewrite_curve(dir: &Path, learner: &Learner) -> Result<CsvAppender> {
    let mut curve = CsvAppender::create(&dir.join("curve.csv"), "rollout,return")?;
    for r in learner.rollouts() {
        curve.row(&format!("{},{:?}", r.index, r.ret()))?;
    }
    Ok(curve)
}

/// `psearch resume DIR`: replays the journal (dropping a torn last record)
/// and runs on to the end. A run that already ended just rewrites its files.
pub fn resume(dir: &Path, context: BuildContext, progress: bool) -> Result<Summary> {
    let Reopened {
        name, mut learner, ..
    } = reopen(dir, context)?;
    let mut curve = rewrite_curve(dir, &learner)?;
    let mut journal = Journal::open(&dir.join(FILE))?;
    drive(&name, &mut learner, &mut journal, &mut curve, dir, progress)
}

/// Whether `dir` already holds a run's files (journal, summary or curve).
pub fn holds_results(dir: &Path) -> bool {
    [FILE, "summary.json", "curve.csv"]
        .iter()
        .any(|f| dir.join(f).exists())
}

/// Creates a run's folder: journal header, resolved config, empty curve.
pub fn create_run(
    loaded: &LoadedExperiment,
    out: &Path,
    force: bool,
) -> Result<(Journal, CsvAppender)> {
    if !force && holds_results(out) {
        return Err(Error::Config(format!(
            "{} already holds a run; resume it with `psearch resume {0}`, choose another --out, or pass --force",
            out.display()
        )));
    }
    create_dir(out)?;
    let config = loaded.resolved_toml();
    let journal = Journal::create(
        out,
        &Record::header(&loaded.name(), &config, &loaded.context.base_dir),
    )?;
    write_atomic(&out.join("config.toml"), &config)?;
    let curve = CsvAppender::create(&out.join("curve.csv"), "rollout,return")?;
    Ok((journal, curve))
}

/// Runs the learner to its end, journaling and plotting as it goes.
fn drive(
    name: &str,
    learner: &mut Learner,
    journal: &mut Journal,
    curve: &mut CsvAppender,
    out: &Path,
    progress: bool,
) -> Result<Summary> {
    // A robot task prompts the operator on the terminal: no bar over it.
    let bar = progress_bar(
        progress && learner.task_is_simulated(),
        learner.settings().rollouts as u64,
        name,
    );
    bar.set_position(learner.rollouts().len() as u64);
    let start = Instant::now();
    let mut result = Ok(());
    while !learner.is_done() && result.is_ok() {
        let (before, updates) = (learner.rollouts().len(), learner.state().updates);
        result = learner.step_batch().map(drop);
        // Journal what was recorded, even when the batch stopped on an error;
        // the new mean (a batch updates once, after its last rollout) goes
        // after the last one.
        let updated = learner.state().updates > updates;
        let recorded = &learner.rollouts()[before..];
        for (i, r) in recorded.iter().enumerate() {
            let last = i + 1 == recorded.len();
            if let Err(e) = journal
                .append_step(r, learner, updated && last)
                .and_then(|_| curve.row(&format!("{},{:?}", r.index, r.ret())))
            {
                result = Err(e);
                break;
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let summary = finish(
        name,
        learner,
        out,
        start.elapsed().as_secs_f64(),
        result.as_ref().err(),
    )?;
    result.map(|_| summary)
}

/// Writes DIR/summary.json and DIR/curve.svg for the run so far.
pub fn finish(
    name: &str,
    learner: &Learner,
    out: &Path,
    wall: f64,
    error: Option<&Error>,
) -> Result<Summary> {
    let seed = learner.settings().seed;
    let summary = Summary::new(name, seed, learner, wall, error);
    write_summary(out, &summary)?;
    // Not learner.record(): that re-executes the initial and final means.
    let returns: Vec<f64> = learner.rollouts().iter().map(Rollout::ret).collect();
    if !returns.is_empty() {
        let curve: Vec<_> = returns.iter().map(|&r| spread(&[r])).collect();
        learning_curves(
            &out.join("curve.svg"),
            &format!("{name} (seed {seed})"),
            "return",
            &[Series {
                name,
                curve: &curve,
            }],
        )?;
    }
    Ok(summary)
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
