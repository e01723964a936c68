use std::path::PathBuf;

/// Every failure psearch reports. Messages name what was wrong: the config
/// key, the rollout, the file or the dimension.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is invalid; `key` is its dotted path.
    #[error("{key}: {reason}")]
    InvalidParameter { key: String, reason: String },
    /// Two components disagree on a size.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    Dimension {
        what: String,
        expected: usize,
        got: usize,
    },
    /// A task reported a reward the updater cannot use.
    #[error("rollout {rollout}: {reason}")]
    Reward { rollout: usize, reason: String },
    /// A task could not execute a rollout.
    #[error("task: {0}")]
    Task(String),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A config file could not be parsed.
    #[error("{0}")]
    Config(String),
    /// A factorization failed (the matrix is named).
    #[error("numerical failure: {0}")]
    Numerical(String),
}

impl Error {
    pub fn param(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidParameter {
            key: key.into(),
            reason: reason.into(),
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Prefix an invalid-parameter key with the table it sits in
    /// (`variance` inside `[explorer]` becomes `explorer.variance`).
    pub fn within(self, table: &str) -> Self {
        match self {
            Error::InvalidParameter { key, reason } => Error::InvalidParameter {
                key: format!("{table}.{key}"),
                reason,
            },
            other => other,
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks shared by component `build()`s.
pub mod check {
    use super::{Error, Result};

    pub fn positive(key: &str, v: f64) -> Result<f64> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(Error::param(
                key,
                format!("must be a positive finite number, got {v}"),
            ))
        }
    }

    pub fn non_negative(key: &str, v: f64) -> Result<f64> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(Error::param(
                key,
                format!("must be a finite number >= 0, got {v}"),
            ))
        }
    }

    pub fn finite(key: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(Error::param(key, format!("must be finite, got {v}")))
        }
    }

    pub fn at_least(key: &str, v: usize, min: usize) -> Result<usize> {
        if v >= min {
            Ok(v)
        } else {
            Err(Error::param(
                key,
                format!("must be at least {min}, got {v}"),
            ))
        }
    }

    /// A `[low, high]` clamp relative to an initial value.
    pub fn clamp_range(key: &str, range: [f64; 2]) -> Result<[f64; 2]> {
        let [lo, hi] = range;
        if lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi {
            Ok(range)
        } else {
            Err(Error::param(
                key,
                format!("must be [low, high] with 0 < low <= high, got [{lo}, {hi}]"),
            ))
        }
    }

    pub fn length(key: &str, got: usize, expected: usize) -> Result<()> {
        if got == expected {
            Ok(())
        } else {
            Err(Error::param(
                key,
                format!("must have {expected} entries, got {got}"),
            ))
        }
    }
}
