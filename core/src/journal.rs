//! The rollout journal: DIR/journal.jsonl, one JSON record per line.
//!
//! - a header (format, psearch version, the resolved config, where its
//!   relative paths resolve),
//! - for every rollout: its index, theta, whether it was explored, the
//!   rewards as the task reported them, the raw measurement, the success flag
//!   and the time,
//! - after every update: the new mean theta,
//! - for every faulted attempt ([`crate::Error::Fault`]): its index, theta,
//!   reason, error and details, and the time. A fault is not a rollout:
//!   replay counts it and goes on, so the rollout after it is the same
//!   proposal again (the redo).
//!
//! How often the file is synced to disk is the [`SyncPolicy`]: after every
//! record for a robot (a rollout is expensive and must survive a power
//! cut), at most every 100 ms for a simulation (a lost tail is recomputed
//! in milliseconds). A killed process loses nothing either way beyond what
//! was not yet written. A run is resumed by replaying the records through a freshly
//! built learner: proposals are a function of (seed, state), so replay
//! re-proposes every rollout and checks it against the journal, and the
//! updates it recomputes must land on the journaled means bit for bit.
//! A record cut off by a crash (no final newline) is dropped; anything
//! else that does not parse, or does not match, is refused.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::files::{CurveFile, RunSummary, create_dir, write_atomic};
use crate::registry::Registry;
use crate::{
    BuildOptions, Error, Experiment, FaultRecord, Learner, LoadedExperiment, Observer, Outcome,
    Proposal, Result, Rewards, Rollout, RunRecord,
};

/// The journal's file name inside a run's folder.
pub const FILE: &str = "journal.jsonl";
const FORMAT: u32 = 1;

/// A rollout's rewards as journaled.
///
/// JSON has no infinities; a log-reward of -inf (a zero reward) is `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JournalRewards {
    /// Per-step rewards r_t.
    Linear(Vec<f64>),
    /// Per-step ln r_t; `None` for ln 0.
    Log(Vec<Option<f64>>),
}

impl From<&Rewards> for JournalRewards {
    fn from(r: &Rewards) -> Self {
        match r {
            Rewards::Linear(v) => JournalRewards::Linear(v.clone()),
            Rewards::Log(v) => {
                JournalRewards::Log(v.iter().map(|x| x.is_finite().then_some(*x)).collect())
            }
        }
    }
}

impl From<&JournalRewards> for Rewards {
    fn from(r: &JournalRewards) -> Self {
        match r {
            JournalRewards::Linear(v) => Rewards::Linear(v.clone()),
            JournalRewards::Log(v) => {
                Rewards::Log(v.iter().map(|x| x.unwrap_or(f64::NEG_INFINITY)).collect())
            }
        }
    }
}

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[allow(missing_docs)] // the fields are described in the module docs
pub enum Record {
    /// The first line.
    Header {
        format: u32,
        psearch_version: String,
        /// The experiment's name.
        name: String,
        /// The resolved config (TOML text).
        config: String,
        /// Where the config's relative paths resolve.
        base_dir: PathBuf,
        /// The input files the components read (a demonstration, a target),
        /// with a hash of their contents, so a resume can say which changed.
        #[serde(default)]
        inputs: Vec<InputFile>,
    },
    /// An executed rollout.
    Rollout {
        index: usize,
        theta: Vec<f64>,
        explored: bool,
        rewards: JournalRewards,
        success: Option<bool>,
        measurement: serde_json::Value,
        /// Explorations drawn for it (written when more than 1), so a
        /// replay of the executed rollouts (`psearch rescore`) counts the
        /// redrawn ones as the run did.
        #[serde(
            default = "crate::episodic::one",
            skip_serializing_if = "crate::episodic::is_one"
        )]
        draws: usize,
        unix_time: f64,
    },
    /// The mean after an update.
    Update { after: usize, theta: Vec<f64> },
    /// A faulted attempt at rollout `index` (not a rollout).
    Fault {
        index: usize,
        theta: Vec<f64>,
        explored: bool,
        /// The short label faults are counted by.
        reason: String,
        /// The error as reported.
        error: String,
        /// What the task knew of the attempt.
        details: serde_json::Value,
        unix_time: f64,
    },
}

impl Record {
    /// The header of a new run's journal; `inputs`: the paths its
    /// components resolved (the files among them are hashed).
    pub fn header(name: &str, config: &str, base_dir: &Path, inputs: &[PathBuf]) -> Result<Self> {
        Ok(Record::Header {
            format: FORMAT,
            psearch_version: env!("CARGO_PKG_VERSION").into(),
            name: name.into(),
            config: config.into(),
            base_dir: std::path::absolute(base_dir).unwrap_or_else(|_| base_dir.to_path_buf()),
            inputs: inputs
                .iter()
                .filter(|p| p.is_file())
                .map(|p| InputFile::read(p))
                .collect::<Result<_>>()?,
        })
    }

    /// The record of a rollout, stamped with the current time.
    pub fn rollout(r: &Rollout) -> Self {
        Record::Rollout {
            index: r.index,
            theta: r.theta.iter().copied().collect(),
            explored: r.explored,
            rewards: (&r.rewards).into(),
            success: r.success,
            measurement: r.measurement.clone(),
            draws: r.draws,
            unix_time: now(),
        }
    }

    /// The record of a faulted attempt at `proposal`, stamped with the current time.
    pub fn fault(proposal: &Proposal, fault: &FaultRecord) -> Self {
        Record::Fault {
            index: proposal.index,
            theta: proposal.theta.iter().copied().collect(),
            explored: proposal.explored,
            reason: fault.reason.clone(),
            error: fault.error.clone(),
            details: fault.details.clone(),
            unix_time: now(),
        }
    }
}

/// Seconds since the Unix epoch (0 if the clock is before it).
fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// An input file of a run and a hash of its contents (64-bit FNV-1a, hex).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputFile {
    /// The file, absolute.
    pub path: PathBuf,
    /// FNV-1a of its bytes: enough to notice an edit, not a security measure.
    pub fnv1a: String,
}

impl InputFile {
    /// Reads and hashes `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        Ok(InputFile {
            path: std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()),
            fnv1a: format!("{h:016x}"),
        })
    }

    /// An error naming the file if it is missing or no longer what the run read.
    pub fn check_unchanged(&self) -> Result<()> {
        if !self.path.is_file() {
            return Err(Error::Journal(format!(
                "{}: an input file of this run is missing; a run resumes only with the inputs it started from",
                self.path.display()
            )));
        }
        if InputFile::read(&self.path)?.fnv1a != self.fnv1a {
            return Err(Error::Journal(format!(
                "{}: this input file changed since the run started (its contents differ); a run resumes only with the inputs it started from",
                self.path.display()
            )));
        }
        Ok(())
    }
}

/// When the journal is forced to disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SyncPolicy {
    /// Every record is written and synced before the loop goes on: for a
    /// robot or an outside executor, where a rollout is expensive.
    #[default]
    EveryRecord,
    /// Records are buffered and synced at most every `Duration` (and at the
    /// end): for simulations, where a tail lost to a crash is simply redone.
    Interval(Duration),
}

impl SyncPolicy {
    /// The default for simulations: sync at most every 100 ms.
    pub const BATCHED: SyncPolicy = SyncPolicy::Interval(Duration::from_millis(100));

    /// The safe default for a task: every record unless it can be
    /// duplicated (a simulation).
    pub fn for_task(simulated: bool) -> Self {
        if simulated {
            Self::BATCHED
        } else {
            Self::EveryRecord
        }
    }
}

/// An open journal, appended record by record. It is an [`Observer`]: run a
/// learner with it to journal every rollout and update.
pub struct Journal {
    path: PathBuf,
    file: BufWriter<File>,
    policy: SyncPolicy,
    last_sync: Instant,
}

impl Journal {
    /// Creates DIR/journal.jsonl holding only its header, atomically: the
    /// journal either does not exist or has a complete header.
    pub fn create(dir: &Path, header: &Record, policy: SyncPolicy) -> Result<Self> {
        let path = dir.join(FILE);
        let line = to_line(header)?;
        crate::files::write_atomic(&path, line.as_bytes())?;
        Self::open(&path, policy)
    }

    /// Opens an existing journal for appending.
    pub fn open(path: &Path, policy: SyncPolicy) -> Result<Self> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(Journal {
            path: path.to_path_buf(),
            file: BufWriter::with_capacity(1 << 16, file),
            policy,
            last_sync: Instant::now(),
        })
    }

    /// Appends one record; syncs it as the policy says.
    pub fn append(&mut self, record: &Record) -> Result<()> {
        let line = to_line(record)?;
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        let due = match self.policy {
            SyncPolicy::EveryRecord => true,
            SyncPolicy::Interval(d) => self.last_sync.elapsed() >= d,
        };
        if due { self.sync() } else { Ok(()) }
    }

    /// Writes out everything buffered and syncs it to disk.
    pub fn sync(&mut self) -> Result<()> {
        self.file
            .flush()
            .and_then(|_| self.file.get_ref().sync_data())
            .map_err(|e| Error::io(&self.path, e))?;
        self.last_sync = Instant::now();
        Ok(())
    }
}

impl Observer for Journal {
    fn on_rollout(&mut self, rollout: &Rollout) -> Result<()> {
        self.append(&Record::rollout(rollout))
    }
    fn on_update(&mut self, after: usize, theta: &DVector<f64>) -> Result<()> {
        self.append(&Record::Update {
            after,
            theta: theta.iter().copied().collect(),
        })
    }
    fn on_fault(&mut self, proposal: &Proposal, fault: &FaultRecord) -> Result<()> {
        // A fault stops the run: on disk at once, whatever the policy.
        self.append(&Record::fault(proposal, fault))?;
        self.sync()
    }
    fn on_end(&mut self, _: &Learner, _: &RunRecord, _: Option<&Error>) -> Result<()> {
        self.sync()
    }
}

impl Drop for Journal {
    fn drop(&mut self) {
        // A journal dropped on an error path still writes what it holds.
        let _ = self.file.flush();
    }
}

fn to_line(record: &Record) -> Result<String> {
    let mut s = serde_json::to_string(record)
        .map_err(|e| Error::Journal(format!("cannot serialize a record: {e}")))?;
    s.push('\n');
    Ok(s)
}

/// A journal as read back.
pub struct Contents {
    /// The first line.
    pub header: Record,
    /// The rest, in order.
    pub records: Vec<Record>,
    /// Bytes of a torn last record that [`read`] dropped (0 when intact).
    pub torn_bytes: usize,
    /// The last record is complete but its line has no final newline
    /// (an editor, or a crash between the record and its newline).
    pub missing_newline: bool,
    /// Length of the journal's intact part.
    pub intact_len: u64,
}

/// Reads DIR/journal.jsonl without changing it. Only an unterminated last
/// line that does not parse is taken for a torn record (a record that
/// parses is complete, final newline or not); every other defect is an
/// error naming the line.
pub fn read(dir: &Path) -> Result<Contents> {
    let path = dir.join(FILE);
    let text = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let mut intact = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut missing_newline = false;
    let tail = &text[intact..];
    if !tail.is_empty()
        && std::str::from_utf8(tail)
            .ok()
            .and_then(|t| serde_json::from_str::<Record>(t).ok())
            .is_some()
    {
        intact = text.len();
        missing_newline = true;
    }
    let torn_bytes = text.len() - intact;
    let body = std::str::from_utf8(&text[..intact])
        .map_err(|_| Error::Journal(format!("{}: not UTF-8 text", path.display())))?;
    let mut records = Vec::new();
    for (no, line) in body.lines().enumerate() {
        let r: Record = serde_json::from_str(line)
            .map_err(|e| Error::Journal(format!("{}: line {}: {e}", path.display(), no + 1)))?;
        records.push(r);
    }
    if records.is_empty() {
        return Err(Error::Journal(format!(
            "{}: no header (the run never started)",
            path.display()
        )));
    }
    let header = records.remove(0);
    match &header {
        Record::Header {
            format,
            psearch_version,
            ..
        } => {
            if *format != FORMAT || psearch_version != env!("CARGO_PKG_VERSION") {
                return Err(Error::Journal(format!(
                    "{}: written by psearch {psearch_version} (journal format {format}); this is psearch {} (format {FORMAT})",
                    path.display(),
                    env!("CARGO_PKG_VERSION")
                )));
            }
        }
        _ => {
            return Err(Error::Journal(format!(
                "{}: line 1 is not a header",
                path.display()
            )));
        }
    }
    Ok(Contents {
        header,
        records,
        torn_bytes,
        missing_newline,
        intact_len: intact as u64,
    })
}

/// Makes the file what [`read`] read: drops a torn last record, ends a
/// complete last record with its newline. Call it only once the records
/// have been replayed and accepted, so a refused journal is left as it was.
pub fn repair(dir: &Path, contents: &Contents) -> Result<()> {
    if contents.torn_bytes == 0 && !contents.missing_newline {
        return Ok(());
    }
    let path = dir.join(FILE);
    let mut f = OpenOptions::new()
        .write(true)
        .open(&path)
        .map_err(|e| Error::io(&path, e))?;
    f.set_len(contents.intact_len)
        .and_then(|_| {
            if contents.missing_newline {
                use std::io::Seek;
                f.seek(std::io::SeekFrom::End(0))?;
                f.write_all(b"\n")?;
            }
            f.sync_data()
        })
        .map_err(|e| Error::io(&path, e))
}

/// Turns a rollout's stored measurement (and its index) into new rewards.
pub type Scorer<'a> = &'a mut dyn FnMut(&serde_json::Value, usize) -> Result<Outcome>;

/// Replays journal records through a freshly built learner, checking every
/// proposal and every recomputed mean against the journal. `rescore`, when
/// given, replaces each rollout's rewards (from its stored measurement).
pub fn replay(
    learner: &mut Learner,
    records: &[Record],
    mut rescore: Option<Scorer<'_>>,
) -> Result<()> {
    let mismatch =
        |what: String| Error::Journal(format!("the journal does not match this run: {what}"));
    // The index of the rollout the previous record holds (an update follows
    // its rollout's record directly, once).
    let mut after_rollout: Option<usize> = None;
    for record in records {
        let follows = after_rollout.take();
        // New rewards may end a run sooner (success); the rest is moot.
        if rescore.is_some() && learner.is_done() {
            break;
        }
        match record {
            Record::Header { .. } => return Err(mismatch("a second header".into())),
            Record::Rollout {
                index,
                theta,
                explored,
                rewards,
                success,
                measurement,
                draws,
                ..
            } => {
                let proposal = Proposal {
                    index: *index,
                    theta: DVector::from_column_slice(theta),
                    explored: *explored,
                    draws: *draws,
                };
                let outcome = match rescore.as_mut() {
                    Some(score) => score(measurement, *index)?,
                    None => Outcome {
                        rewards: rewards.into(),
                        success: *success,
                        measurement: measurement.clone(),
                    },
                };
                after_rollout = Some(*index);
                match rescore {
                    // The executed parameters stand; only their scores change.
                    Some(_) => learner.record_executed(proposal, outcome, &mut ())?,
                    None => learner
                        .tell(proposal, outcome, &mut ())
                        .map_err(|e| mismatch(e.to_string()))?,
                }
            }
            Record::Fault {
                index,
                theta,
                explored,
                reason,
                error,
                details,
                ..
            } => {
                let proposal = Proposal {
                    index: *index,
                    theta: DVector::from_column_slice(theta),
                    explored: *explored,
                    draws: 1,
                };
                let fault = FaultRecord {
                    index: *index,
                    reason: reason.clone(),
                    error: error.clone(),
                    details: details.clone(),
                };
                // A rescore replays measured rollouts only (its proposals
                // legitimately differ from the faulted attempt's).
                if rescore.is_none() {
                    learner
                        .record_fault(&proposal, fault, &mut ())
                        .map_err(|e| mismatch(e.to_string()))?;
                }
            }
            Record::Update { after, theta } => {
                if follows != Some(*after) {
                    return Err(mismatch(format!(
                        "an update after rollout {after} that does not follow that rollout's record (a line repeated or moved?)"
                    )));
                }
                // With new rewards the means legitimately differ.
                if rescore.is_none() && learner.theta().as_slice() != theta.as_slice() {
                    return Err(mismatch(format!(
                        "the mean after rollout {after} differs from the journal's"
                    )));
                }
            }
        }
    }
    Ok(())
}

/// A run's folder reopened: its name and a learner replayed to where the
/// journal ends (a torn last record dropped from the file).
pub struct Reopened {
    /// The experiment's name.
    pub name: String,
    /// The learner, replayed.
    pub learner: Learner,
    /// The config the run started with.
    pub loaded: LoadedExperiment,
    /// The journal's records after its header.
    pub records: Vec<Record>,
}

/// Reads DIR's journal and replays it through a learner built from the
/// config the run started with. `options` carries --yes / --dry-run.
pub fn reopen(dir: &Path, options: BuildOptions, registry: &Registry) -> Result<Reopened> {
    let contents = read(dir)?;
    let Record::Header {
        name,
        config,
        base_dir,
        inputs,
        ..
    } = &contents.header
    else {
        return Err(Error::Journal("journal without a header".into()));
    };
    let on_disk = std::fs::read_to_string(dir.join("config.toml"))
        .map_err(|e| Error::io(dir.join("config.toml"), e))?;
    if on_disk != *config {
        return Err(Error::Journal(format!(
            "{}: config.toml differs from the config this run started with (in its journal); a run resumes only with its own config",
            dir.display()
        )));
    }
    // Before anything is rebuilt: a changed demonstration would otherwise
    // show up only as rollouts that do not match.
    for input in inputs {
        input.check_unchanged()?;
    }
    let options = BuildOptions {
        base_dir: base_dir.clone(),
        ..options
    };
    let loaded = Experiment::parse(config, &[], options, registry)?;
    let mut learner = loaded.experiment.build(&loaded.context)?;
    replay(&mut learner, &contents.records, None)?;
    // Only a journal that replayed is repaired: a refused one stays as it was.
    repair(dir, &contents)?;
    Ok(Reopened {
        name: name.clone(),
        learner,
        loaded,
        records: contents.records,
    })
}

/// Whether `dir` already holds a run's files (journal, summary or curve).
pub fn holds_results(dir: &Path) -> bool {
    [FILE, RunSummary::FILE, CurveFile::FILE]
        .iter()
        .any(|f| dir.join(f).exists())
}

/// Creates a run's folder: journal header, resolved config. Refuses a
/// folder that holds a run unless `force`.
pub fn create_run(
    loaded: &LoadedExperiment,
    out: &Path,
    force: bool,
    sync: SyncPolicy,
) -> Result<Journal> {
    if !force && holds_results(out) {
        return Err(Error::Protocol(format!(
            "{} already holds a run; resume it with `psearch resume {0}`, choose another --out, or pass --force",
            out.display()
        )));
    }
    let config = loaded.resolved_toml()?;
    create_dir(out)?;
    let journal = Journal::create(
        out,
        &Record::header(
            &loaded.name(),
            &config,
            &loaded.context.base_dir,
            &loaded.context.resolved.paths(),
        )?,
        sync,
    )?;
    write_atomic(&out.join("config.toml"), &config)?;
    Ok(journal)
}
