//! The rollout journal: DIR/journal.jsonl, one JSON record per line.
//!
//! - a header (format, psearch version, the resolved config, where its
//!   relative paths resolve),
//! - for every rollout: its index, theta, whether it was explored, the
//!   rewards as the task reported them, the raw measurement, the success flag
//!   and the time,
//! - after every update: the new mean theta.
//!
//! Each record is written, flushed and synced before the next rollout
//! starts. A run is resumed by replaying the records through a freshly
//! built learner: proposals are a function of (seed, state), so replay
//! re-proposes every rollout and checks it against the journal, and the
//! updates it recomputes must land on the journaled means bit for bit.
//! A record cut off by a crash (no final newline) is dropped; anything
//! else that does not parse, or does not match, is refused.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use psearch_core::nalgebra::DVector;
use psearch_core::{Error, Learner, Outcome, Proposal, Result, Rewards, Rollout};
use serde::{Deserialize, Serialize};

pub const FILE: &str = "journal.jsonl";
const FORMAT: u32 = 1;

/// JSON has no infinities; a log-reward of -inf (a zero reward) is `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JournalRewards {
    Linear(Vec<f64>),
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    Header {
        format: u32,
        psearch_version: String,
        /// The experiment's name.
        name: String,
        /// The resolved config (TOML text).
        config: String,
        /// Where the config's relative paths resolve.
        base_dir: PathBuf,
    },
    Rollout {
        index: usize,
        theta: Vec<f64>,
        explored: bool,
        rewards: JournalRewards,
        success: Option<bool>,
        measurement: serde_json::Value,
        unix_time: f64,
    },
    Update {
        after: usize,
        theta: Vec<f64>,
    },
}

impl Record {
    pub fn header(name: &str, config: &str, base_dir: &Path) -> Self {
        Record::Header {
            format: FORMAT,
            psearch_version: env!("CARGO_PKG_VERSION").into(),
            name: name.into(),
            config: config.into(),
            base_dir: std::path::absolute(base_dir).unwrap_or_else(|_| base_dir.to_path_buf()),
        }
    }

    pub fn rollout(r: &Rollout) -> Self {
        Record::Rollout {
            index: r.index,
            theta: r.theta.iter().copied().collect(),
            explored: r.explored,
            rewards: (&r.rewards).into(),
            success: r.success,
            measurement: r.measurement.clone(),
            unix_time: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs_f64())
                .unwrap_or(0.0),
        }
    }
}

/// An open journal, appended record by record.
pub struct Journal {
    path: PathBuf,
    file: File,
}

impl Journal {
    /// Creates DIR/journal.jsonl holding only its header, atomically: the
    /// journal either does not exist or has a complete header.
    pub fn create(dir: &Path, header: &Record) -> Result<Self> {
        let path = dir.join(FILE);
        let line = to_line(header)?;
        crate::output::write_atomic(&path, line.as_bytes())?;
        Self::open(&path)
    }

    /// Opens an existing journal for appending.
    pub fn open(path: &Path) -> Result<Self> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(Journal {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends one record and syncs it to disk.
    pub fn append(&mut self, record: &Record) -> Result<()> {
        let line = to_line(record)?;
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.sync_data())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Appends a rollout and, when the loop updated after it, the new mean.
    pub fn append_step(
        &mut self,
        rollout: &Rollout,
        learner: &Learner,
        updated: bool,
    ) -> Result<()> {
        self.append(&Record::rollout(rollout))?;
        if updated {
            self.append(&Record::Update {
                after: rollout.index,
                theta: learner.theta().iter().copied().collect(),
            })?;
        }
        Ok(())
    }
}

fn to_line(record: &Record) -> Result<String> {
    let mut s =
        serde_json::to_string(record).map_err(|e| Error::Config(format!("journal record: {e}")))?;
    s.push('\n');
    Ok(s)
}

/// A journal as read back.
pub struct Contents {
    pub header: Record,
    pub records: Vec<Record>,
    /// Bytes of a torn last record that [`read`] dropped (0 when intact).
    pub torn_bytes: usize,
    /// Length of the journal's intact part.
    pub intact_len: u64,
}

/// Reads DIR/journal.jsonl. Only an unterminated last line is taken for a
/// torn record; every other defect is an error naming the line.
pub fn read(dir: &Path) -> Result<Contents> {
    let path = dir.join(FILE);
    let text = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let intact = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let torn_bytes = text.len() - intact;
    let body = std::str::from_utf8(&text[..intact])
        .map_err(|_| Error::Config(format!("{}: not UTF-8 text", path.display())))?;
    let mut records = Vec::new();
    for (no, line) in body.lines().enumerate() {
        let r: Record = serde_json::from_str(line)
            .map_err(|e| Error::Config(format!("{}: line {}: {e}", path.display(), no + 1)))?;
        records.push(r);
    }
    if records.is_empty() {
        return Err(Error::Config(format!(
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
                return Err(Error::Config(format!(
                    "{}: written by psearch {psearch_version} (journal format {format}); this is psearch {} (format {FORMAT})",
                    path.display(),
                    env!("CARGO_PKG_VERSION")
                )));
            }
        }
        _ => {
            return Err(Error::Config(format!(
                "{}: line 1 is not a header",
                path.display()
            )));
        }
    }
    Ok(Contents {
        header,
        records,
        torn_bytes,
        intact_len: intact as u64,
    })
}

/// Drops a torn last record from the file itself.
pub fn repair(dir: &Path, contents: &Contents) -> Result<()> {
    if contents.torn_bytes == 0 {
        return Ok(());
    }
    let path = dir.join(FILE);
    let f = OpenOptions::new()
        .write(true)
        .open(&path)
        .map_err(|e| Error::io(&path, e))?;
    f.set_len(contents.intact_len)
        .and_then(|_| f.sync_data())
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
        |what: String| Error::Config(format!("the journal does not match this run: {what}"));
    for record in records {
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
                ..
            } => {
                let proposal = Proposal {
                    index: *index,
                    theta: DVector::from_column_slice(theta),
                    explored: *explored,
                };
                let outcome = match rescore.as_mut() {
                    Some(score) => score(measurement, *index)?,
                    None => Outcome {
                        rewards: rewards.into(),
                        success: *success,
                        measurement: measurement.clone(),
                    },
                };
                match rescore {
                    // The executed parameters stand; only their scores change.
                    Some(_) => learner.record_executed(proposal, outcome).map(drop)?,
                    None => learner
                        .tell(proposal, outcome)
                        .map(drop)
                        .map_err(|e| mismatch(e.to_string()))?,
                }
            }
            Record::Update { after, theta } => {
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
