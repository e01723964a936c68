use std::time::Duration;

/// Everything that can go wrong between psearch and an iiwa (real or
/// virtual). Messages name the connection, the command and the reply.
#[derive(Debug, thiserror::Error)]
pub enum IiwaError {
    /// A configuration value is invalid; `key` is its name inside `[task]`.
    #[error("{key}: {reason}")]
    Config { key: String, reason: String },
    /// A socket or file operation failed.
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    /// The robot did not answer in time.
    #[error("{peer}: no reply to `{command}` within {:.3} s", after.as_secs_f64())]
    Timeout {
        peer: String,
        command: String,
        after: Duration,
    },
    /// The connection closed while waiting for a reply.
    #[error("{peer}: connection closed while waiting for the reply to `{command}`")]
    Disconnected { peer: String, command: String },
    /// The robot refused a command.
    #[error("{peer}: the robot refused `{command}` (nak)")]
    Nak { peer: String, command: String },
    /// The reply could not be understood.
    #[error("{peer}: malformed reply {reply:?} to `{command}`: {reason}")]
    Malformed {
        peer: String,
        command: String,
        reply: String,
        reason: String,
    },
    /// The robot's acknowledgements fell behind the servo schedule.
    #[error("{peer}: servo sample {sample} is {:.1} ms behind schedule (at most {:.1} ms allowed)", late.as_secs_f64() * 1e3, allowed.as_secs_f64() * 1e3)]
    Late {
        peer: String,
        sample: usize,
        late: Duration,
        allowed: Duration,
    },
    /// A command was stopped before it reached the wire because it is unsafe.
    #[error("unsafe command not sent: {0}")]
    Unsafe(String),
    /// A command does not fit the connection's state (servo while idle...).
    #[error("protocol state: {0}")]
    State(String),
    /// A reward measurement was missing or unusable.
    #[error("measurement: {0}")]
    Measurement(String),
}

impl IiwaError {
    pub fn config(key: impl Into<String>, reason: impl Into<String>) -> Self {
        IiwaError::Config {
            key: key.into(),
            reason: reason.into(),
        }
    }

    pub fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        IiwaError::Io {
            what: what.into(),
            source,
        }
    }

    /// Whether the connection can no longer be trusted (it must be resynced
    /// or dropped): everything that happens on the wire.
    pub fn is_connection_fault(&self) -> bool {
        matches!(
            self,
            IiwaError::Io { .. }
                | IiwaError::Timeout { .. }
                | IiwaError::Disconnected { .. }
                | IiwaError::Nak { .. }
                | IiwaError::Malformed { .. }
        )
    }
}

impl From<IiwaError> for psearch_core::Error {
    fn from(e: IiwaError) -> Self {
        match e {
            IiwaError::Config { key, reason } => psearch_core::Error::param(key, reason),
            other => psearch_core::Error::Task(format!("iiwa: {other}")),
        }
    }
}

pub type Result<T, E = IiwaError> = std::result::Result<T, E>;
