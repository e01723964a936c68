//! `psearch run`: one experiment, one seed, its files.
//!
//! DIR/config.toml   the resolved config (after --set and --seed)
//! DIR/curve.csv     `rollout,return`, appended and flushed per rollout
//! DIR/summary.json  final_return, rollouts, seed, wall_seconds, ...
//! DIR/curve.svg     the learning curve
//!
//! Everything is validated and built before DIR is touched; a run that fails
//! midway keeps its curve and writes a summary with `"status": "failed"`.
//!
//! A rollout's fault (a robot or connection error, [`Error::Fault`]) stops
//! the run: nothing is recorded for that rollout, the journal keeps the
//! fault, summary.json says `"status": "faulted"` with the faults counted by
//! reason, and the command exits non-zero. `psearch resume DIR` redoes the
//! rollout with the same parameters, so the run ends as an uninterrupted one.
//!
//! A dry run (`--dry-run`) records nothing: it rehearses the rollouts left
//! in the budget ([`dry_run`]) and writes only DIR/dry-run.jsonl.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use psearch_core::files::{CurveFile, RunSummary, SummaryFile, create_dir};
use psearch_core::journal::{FILE, Journal, SyncPolicy};
pub use psearch_core::journal::{Reopened, create_run, holds_results, reopen};
use psearch_core::{
    BuildOptions, Error, Learner, LoadedExperiment, Observer, Registry, Result, Rollout, RunRecord,
};

use crate::plot::{Series, learning_curves};
use crate::stats::spread;

/// How `psearch run` writes its folder.
pub struct RunOptions {
    /// The run's folder.
    pub out: PathBuf,
    /// Replace a previous run in `out`.
    pub force: bool,
    /// Draw a progress bar (simulated tasks only).
    pub progress: bool,
    /// When the journal is synced; `None`: [`SyncPolicy::for_task`].
    pub sync: Option<SyncPolicy>,
}

/// `psearch run`, for a learner built (and so validated) from `loaded`.
/// Returns the summary of a finished run; a run that failed midway has
/// written its files and returns the error.
pub fn run_experiment(
    loaded: &LoadedExperiment,
    mut learner: Learner,
    opts: &RunOptions,
) -> Result<RunSummary> {
    if loaded.context.dry_run {
        return Err(Error::Protocol(
            "a dry run records no rollout: call run::dry_run, not run_experiment".into(),
        ));
    }
    let sync = opts
        .sync
        .unwrap_or_else(|| SyncPolicy::for_task(learner.task_is_simulated()));
    let journal = create_run(loaded, &opts.out, opts.force, sync)?;
    drive(
        &loaded.name(),
        &mut learner,
        journal,
        &opts.out,
        opts.progress,
    )
}

/// `psearch resume DIR`: replays the journal (dropping a torn last record)
/// and runs on to the end. A run that already ended just rewrites its files.
pub fn resume(
    dir: &Path,
    options: BuildOptions,
    progress: bool,
    sync: Option<SyncPolicy>,
    registry: &Registry,
) -> Result<RunSummary> {
    let Reopened {
        name, mut learner, ..
    } = reopen(dir, options, registry)?;
    let sync = sync.unwrap_or_else(|| SyncPolicy::for_task(learner.task_is_simulated()));
    let journal = Journal::open(&dir.join(FILE), sync)?;
    drive(&name, &mut learner, journal, dir, progress)
}

/// What a dry run rehearsed, per status (the task's measurement's
/// `"status"`, e.g. `"dry-run"` or `"refused"`; `"executed"` for a task that
/// reports none).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DryRunReport {
    /// Rollouts rehearsed.
    pub rehearsed: usize,
    /// How many ended with each status.
    pub by_status: BTreeMap<String, usize>,
}

/// The dry run's file inside a run's folder.
pub const DRY_RUN_FILE: &str = "dry-run.jsonl";

/// `--dry-run`: executes every proposal left in the learner's budget, all
/// from its current state ([`Learner::remaining_proposals`]), one after
/// the other, recording none of them: no journal record, no curve point, no
/// summary, no update. A robot task goes through connecting, reading the
/// arm, planning, the safety gate and the operator's confirmation and moves
/// nothing. Writes DIR/dry-run.jsonl (one line per rehearsed rollout:
/// index, explored, theta, status, measurement) and nothing else; stops at
/// the first error (a fault), keeping the lines before it.
pub fn dry_run(learner: &mut Learner, out: &Path) -> Result<DryRunReport> {
    create_dir(out)?;
    let path = out.join(DRY_RUN_FILE);
    let mut file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
    let mut report = DryRunReport::default();
    for p in learner.remaining_proposals()? {
        let eval = learner
            .evaluate(&[(p.index, p.theta.clone())])
            .pop()
            .unwrap_or_else(|| Err(Error::Protocol("no evaluation".into())))?;
        let status = eval
            .measurement
            .get("status")
            .and_then(|v| v.as_str())
            .unwrap_or("executed")
            .to_string();
        let line = serde_json::json!({
            "index": p.index,
            "explored": p.explored,
            "theta": p.theta.as_slice(),
            "status": status,
            "measurement": eval.measurement,
        });
        writeln!(file, "{line}").map_err(|e| Error::io(&path, e))?;
        report.rehearsed += 1;
        *report.by_status.entry(status).or_insert(0) += 1;
    }
    Ok(report)
}

/// `psearch resume DIR --dry-run`: [`dry_run`] from where DIR's journal
/// ends; the journal is replayed and left as it is.
pub fn resume_dry_run(
    dir: &Path,
    options: BuildOptions,
    registry: &Registry,
) -> Result<DryRunReport> {
    let Reopened { mut learner, .. } = reopen(dir, options, registry)?;
    dry_run(&mut learner, dir)
}

/// Runs the learner to its end, journaling and plotting as it goes.
fn drive(
    name: &str,
    learner: &mut Learner,
    journal: Journal,
    out: &Path,
    progress: bool,
) -> Result<RunSummary> {
    let (curve, mut summary, plot) = folder_observers(out, name, learner)?;
    // A robot task prompts the operator on the terminal: no bar over it.
    let bar = Progress(progress_bar(
        progress && learner.task_is_simulated(),
        learner.settings().rollouts as u64,
        name,
    ));
    bar.0.set_position(learner.rollouts().len() as u64);
    learner.run(&mut (journal, curve, &mut summary, plot, bar))?;
    summary
        .written
        .ok_or_else(|| Error::Protocol("the run ended without a summary".into()))
}

/// The observers of a run's folder besides the journal: curve.csv (from
/// the rollouts recorded so far), summary.json and curve.svg at the end.
fn folder_observers(
    dir: &Path,
    name: &str,
    learner: &Learner,
) -> Result<(CurveFile, SummaryFile, CurvePlot)> {
    Ok((
        CurveFile::create(dir, learner.rollouts())?,
        SummaryFile::new(dir, name),
        CurvePlot {
            path: dir.join("curve.svg"),
            name: name.to_string(),
        },
    ))
}

/// DIR/curve.svg, drawn from the rollouts when the run ends.
pub struct CurvePlot {
    path: PathBuf,
    name: String,
}

impl Observer for CurvePlot {
    fn on_end(&mut self, learner: &Learner, _: &RunRecord, _: Option<&Error>) -> Result<()> {
        let curve: Vec<_> = learner
            .rollouts()
            .iter()
            .map(|r| spread(&[r.ret()]))
            .collect();
        if curve.is_empty() {
            return Ok(());
        }
        let seed = learner.settings().seed;
        learning_curves(
            &self.path,
            &format!("{} (seed {seed})", self.name),
            "return",
            &[Series {
                name: &self.name,
                curve: &curve,
            }],
        )
    }
}

/// The progress bar as an observer.
struct Progress(ProgressBar);

impl Observer for Progress {
    fn on_rollout(&mut self, _: &Rollout) -> Result<()> {
        self.0.inc(1);
        Ok(())
    }
    fn on_end(&mut self, _: &Learner, _: &RunRecord, _: Option<&Error>) -> Result<()> {
        self.0.finish_and_clear();
        Ok(())
    }
}

/// Writes a run folder's curve.csv, summary.json and curve.svg for the
/// learner as it is (runs driven from outside, replays).
pub fn write_folder(dir: &Path, name: &str, learner: &Learner) -> Result<RunSummary> {
    let (_curve, mut summary, mut plot) = folder_observers(dir, name, learner)?;
    let record = learner.record();
    summary.on_end(learner, &record, None)?;
    plot.on_end(learner, &record, None)?;
    summary
        .written
        .ok_or_else(|| Error::Protocol("no summary was written".into()))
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
