//! Rollouts executed by other software, and replays with new rewards.
//!
//! `psearch ask DIR` writes the next rollout to DIR/next.json and
//! DIR/next.csv; `psearch tell DIR RESULT` reads its rewards (or raw
//! measurement) back, updates, and writes the next one. All state lives in
//! the run's journal, so nothing is lost when a process stops between ask
//! and tell, and asking twice gives the same rollout.
//!
//! A result may say instead that the rollout faulted (`"fault": {"reason":
//! ...}`): it is journaled as a fault, not a rollout, and the same rollout
//! is asked again.
//!
//! `psearch rescore DIR --task FILE --out NEW` recomputes every rollout's
//! rewards from its stored measurement with another task config and
//! replays the updates, without executing anything.

use std::fmt::Write as _;
use std::path::Path;

use psearch_core::config::LoadedExperiment;
use psearch_core::{BuildOptions, Error, Learner, Outcome, Proposal, Registry, Result, Rewards};
use serde::{Deserialize, Serialize};

use psearch_core::files::{RunSummary, create_dir, write_atomic};
use psearch_core::journal::{self, FILE, Journal, SyncPolicy};

use crate::run::{Reopened, create_run, holds_results, reopen, write_folder};

/// DIR/next.json: what to execute next.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NextRollout {
    /// The rollout to execute.
    pub index: usize,
    /// Whether exploration was added (false for an evaluation of the mean).
    pub explored: bool,
    /// Its parameters theta.
    pub theta: Vec<f64>,
    /// Seconds between samples.
    pub dt: f64,
    /// Sample times, seconds.
    pub time: Vec<f64>,
    /// One row per sample, one value per dimension.
    pub positions: Vec<Vec<f64>>,
    /// Desired velocities, one row per sample.
    pub velocities: Vec<Vec<f64>>,
    /// Desired accelerations, one row per sample.
    pub accelerations: Vec<Vec<f64>>,
}

/// What `psearch tell` reads: the rollout's index and either per-step
/// rewards, per-step log-rewards (`null` = zero reward), or a raw
/// measurement for the task to score.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TellResult {
    /// The rollout this result is for (the one asked last).
    pub index: usize,
    #[serde(default)]
    /// Per-step rewards r_t >= 0.
    pub rewards: Option<Vec<f64>>,
    #[serde(default)]
    /// Per-step ln r_t (`null` for a zero reward).
    pub log_rewards: Option<Vec<Option<f64>>>,
    #[serde(default)]
    /// A raw measurement for the task to score (alone), or kept with the rewards.
    pub measurement: Option<serde_json::Value>,
    #[serde(default)]
    /// Whether the rollout succeeded, where the task has a notion of it.
    pub success: Option<bool>,
    #[serde(default)]
    /// The rollout could not be executed or measured (alone, or with a
    /// `measurement` of the attempt): recorded as a fault, not a rollout.
    pub fault: Option<TellFault>,
}

/// A told fault: why the rollout could not be executed or measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TellFault {
    /// A short label faults are counted by (`"timeout"`, `"lost-tracking"`, ...).
    pub reason: String,
    #[serde(default)]
    /// What happened, for the journal and the summary (default: the reason).
    pub error: Option<String>,
}

/// What `ask` or `tell` leaves for the executor.
pub enum Asked {
    /// The next rollout to execute (also in DIR/next.json and next.csv).
    Next(NextRollout),
    /// The run has ended; its summary.
    Finished(RunSummary),
}

fn next_rollout(learner: &mut Learner, p: &Proposal) -> Result<NextRollout> {
    let traj = learner.trajectory(&p.theta)?;
    let rows = |m: &psearch_core::nalgebra::DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|t| m.row(t).iter().copied().collect())
            .collect()
    };
    Ok(NextRollout {
        index: p.index,
        explored: p.explored,
        theta: p.theta.iter().copied().collect(),
        dt: traj.dt,
        time: (0..traj.steps()).map(|t| traj.time(t)).collect(),
        positions: rows(&traj.positions),
        velocities: rows(&traj.velocities),
        accelerations: rows(&traj.accelerations),
    })
}

fn write_next(dir: &Path, next: &NextRollout) -> Result<()> {
    let dims = next.positions.first().map_or(0, Vec::len);
    let mut csv = String::from("t");
    for kind in ["x", "v", "a"] {
        for d in 0..dims {
            let _ = write!(csv, ",{kind}{d}");
        }
    }
    csv.push('\n');
    for t in 0..next.time.len() {
        let _ = write!(csv, "{}", next.time[t]);
        for m in [&next.positions, &next.velocities, &next.accelerations] {
            for v in &m[t] {
                let _ = write!(csv, ",{v}");
            }
        }
        csv.push('\n');
    }
    write_atomic(&dir.join("next.csv"), csv)?;
    let json = serde_json::to_string_pretty(next)?;
    write_atomic(&dir.join("next.json"), json + "\n")
}

/// `psearch ask DIR [--config CONFIG]`: starts the run from CONFIG if DIR
/// holds none, then writes the next rollout.
pub fn ask(dir: &Path, config: Option<&LoadedExperiment>, registry: &Registry) -> Result<Asked> {
    let has_run = dir.join(FILE).exists();
    match (has_run, config) {
        (false, None) => {
            return Err(Error::Protocol(format!(
                "{} holds no run; start one with `psearch ask {0} --config CONFIG`",
                dir.display()
            )));
        }
        (true, Some(_)) => {
            return Err(Error::Protocol(format!(
                "{} already holds a run; ask again without --config",
                dir.display()
            )));
        }
        (false, Some(loaded)) => {
            loaded.experiment.build(&loaded.context)?;
            create_run(loaded, dir, false, SyncPolicy::EveryRecord)?;
        }
        (true, None) => {}
    }
    let Reopened {
        name, mut learner, ..
    } = reopen(dir, BuildOptions::default(), registry)?;
    if learner.is_done() {
        let _ = std::fs::remove_file(dir.join("next.json"));
        return write_folder(dir, &name, &learner).map(Asked::Finished);
    }
    let p = learner.propose()?;
    let next = next_rollout(&mut learner, &p)?;
    write_next(dir, &next)?;
    Ok(Asked::Next(next))
}

/// `psearch tell DIR RESULT`: records the result of the rollout asked last,
/// updates, and writes the next rollout (or the summary at the end).
pub fn tell(dir: &Path, result: &TellResult, registry: &Registry) -> Result<Asked> {
    let Reopened {
        name, mut learner, ..
    } = reopen(dir, BuildOptions::default(), registry)?;
    if learner.is_done() {
        return Err(Error::Protocol(format!(
            "the run in {} has ended; there is nothing to tell",
            dir.display()
        )));
    }
    let proposal = learner.propose()?;
    let k = proposal.index;
    if result.index < k {
        return Err(Error::Protocol(format!(
            "rollout {} was already told; the next is {k}",
            result.index
        )));
    }
    if result.index > k {
        return Err(Error::Protocol(format!(
            "rollout {} has not been asked; the next is {k}",
            result.index
        )));
    }
    if let Some(f) = &result.fault {
        if result.rewards.is_some() || result.log_rewards.is_some() || result.success.is_some() {
            return Err(Error::Protocol(
                "a result with a `fault` gives no `rewards`, `log_rewards` or `success`".into(),
            ));
        }
        let fault = psearch_core::FaultRecord {
            index: k,
            reason: f.reason.clone(),
            error: format!(
                "rollout {k}: told fault: {}",
                f.error.as_deref().unwrap_or(&f.reason)
            ),
            details: result.measurement.clone().unwrap_or_default(),
        };
        let mut journal = Journal::open(&dir.join(FILE), SyncPolicy::EveryRecord)?;
        learner.record_fault(&proposal, fault, &mut journal)?;
        write_folder(dir, &name, &learner)?;
        // The same rollout, asked again.
        let next = next_rollout(&mut learner, &proposal)?;
        write_next(dir, &next)?;
        return Ok(Asked::Next(next));
    }
    let outcome = match (&result.rewards, &result.log_rewards, &result.measurement) {
        (Some(r), None, m) => Outcome {
            rewards: Rewards::Linear(r.clone()),
            success: result.success,
            measurement: m.clone().unwrap_or_default(),
        },
        (None, Some(l), m) => Outcome {
            rewards: Rewards::Log(l.iter().map(|x| x.unwrap_or(f64::NEG_INFINITY)).collect()),
            success: result.success,
            measurement: m.clone().unwrap_or_default(),
        },
        (None, None, Some(m)) => {
            let mut o = learner.score(m)?;
            if result.success.is_some() {
                o.success = result.success;
            }
            o
        }
        _ => {
            return Err(Error::Protocol(
                "a result gives exactly one of `rewards`, `log_rewards`, or (alone) `measurement`"
                    .into(),
            ));
        }
    };
    let mut journal = Journal::open(&dir.join(FILE), SyncPolicy::EveryRecord)?;
    learner.tell(proposal, outcome, &mut journal)?;
    journal.sync()?;
    let summary = write_folder(dir, &name, &learner)?;
    if learner.is_done() {
        let _ = std::fs::remove_file(dir.join("next.json"));
        let _ = std::fs::remove_file(dir.join("next.csv"));
        return Ok(Asked::Finished(summary));
    }
    let p = learner.propose()?;
    let next = next_rollout(&mut learner, &p)?;
    write_next(dir, &next)?;
    Ok(Asked::Next(next))
}

/// `psearch rescore DIR --task FILE --out NEW`: FILE holds a `[task]` table
/// (a whole experiment config is fine: only its task is used).
pub fn rescore(
    dir: &Path,
    task_file: &Path,
    out: &Path,
    registry: &Registry,
) -> Result<RunSummary> {
    // The replay is a result, not a run to continue: no journal.
    if holds_results(out) {
        return Err(Error::Protocol(format!(
            "{} already holds results; choose another --out",
            out.display()
        )));
    }
    let Reopened {
        name,
        loaded,
        records,
        ..
    } = reopen(dir, BuildOptions::default(), registry)?;
    let text = std::fs::read_to_string(task_file).map_err(|e| Error::io(task_file, e))?;
    let new: toml::Table = toml::from_str(&text)
        .map_err(|e| Error::Config(format!("{}: {e}", task_file.display())))?;
    let task = new
        .get("task")
        .cloned()
        .ok_or_else(|| Error::Config(format!("{}: no [task] table", task_file.display())))?;
    let mut table = loaded.table.clone();
    table.insert("task".into(), task);
    let text = toml::to_string(&table)?;
    let context = BuildOptions {
        base_dir: task_file
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default(),
        ..Default::default()
    };
    let mut rescored = psearch_core::Experiment::parse(&text, &[], context, registry)
        .map_err(|e| Error::Config(format!("{}: {e}", task_file.display())))?;
    rescored.experiment.name = Some(format!("{name}-rescored"));
    let in_task_file = |e: Error| {
        Error::Config(format!(
            "{}: its [task] does not fit the run in {}: {e}",
            task_file.display(),
            dir.display()
        ))
    };
    let mut learner = rescored
        .experiment
        .build(&rescored.context)
        .map_err(in_task_file)?;
    // The rescoring task scores; a second learner keeps the borrow simple.
    let scorer_learner = rescored
        .experiment
        .build(&rescored.context)
        .map_err(in_task_file)?;
    let mut score = |m: &serde_json::Value, index: usize| {
        scorer_learner.score(m).map_err(|e| Error::Reward {
            rollout: index,
            reason: e.to_string(),
        })
    };
    journal::replay(&mut learner, &records, Some(&mut score))?;
    create_dir(out)?;
    write_atomic(&out.join("config.toml"), rescored.resolved_toml()?)?;
    write_folder(out, &rescored.name(), &learner)
}
