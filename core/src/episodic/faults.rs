//! Faults: a rollout that could not be executed or measured is recorded as
//! a fault (journaled, counted), never as a rollout, and redone when the
//! run goes on.

use serde::{Deserialize, Serialize};

use super::{Learner, Proposal};
use crate::{Error, Observer, Result};

/// A faulted attempt at a rollout ([`Error::Fault`]): journaled and counted
/// in the summary, never a rollout of the run (no reward, no update, no
/// budget), and redone with the same parameters when the run goes on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// The rollout that faulted.
    pub index: usize,
    /// The short label faults are counted by (`"io"`, `"timeout"`, ...).
    pub reason: String,
    /// The error as it was reported.
    pub error: String,
    /// What the task knew of the attempt (JSON).
    #[serde(default)]
    pub details: serde_json::Value,
}

impl FaultRecord {
    /// The record of `e` if it is a fault ([`Error::Fault`]), else `None`.
    pub fn of(e: &Error) -> Option<Self> {
        match e {
            Error::Fault {
                rollout,
                reason,
                details,
                ..
            } => Some(FaultRecord {
                index: *rollout,
                reason: reason.clone(),
                error: e.to_string(),
                details: details.clone(),
            }),
            _ => None,
        }
    }
}

impl Learner {
    /// The task failed at `proposal`: a fault is recorded (and told to
    /// `observer`, so the journal keeps it) before its error is returned;
    /// any other error is returned as it is. Nothing else changes.
    pub(super) fn task_failed(
        &mut self,
        proposal: &Proposal,
        e: Error,
        observer: &mut dyn Observer,
    ) -> Error {
        match FaultRecord::of(&e) {
            Some(mut fault) => {
                fault.index = proposal.index;
                match self.push_fault(proposal, fault, observer) {
                    Ok(()) => e,
                    Err(journal) => journal,
                }
            }
            None => e,
        }
    }

    fn push_fault(
        &mut self,
        proposal: &Proposal,
        fault: FaultRecord,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        self.state.faults.push(fault);
        let fault = self.state.faults.last().expect("just pushed");
        observer.on_fault(proposal, fault)
    }

    /// Records that the next proposal faulted (a fault replayed from a
    /// journal, or told by an outside executor): counted and observed, not
    /// a rollout, so the same proposal comes next again. Refuses a proposal
    /// that is not the next one, like [`Learner::tell`].
    pub fn record_fault(
        &mut self,
        proposal: &Proposal,
        fault: FaultRecord,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let expected = self.propose()?;
        if !proposal.same_rollout(&expected) || fault.index != expected.index {
            return Err(Error::Protocol(format!(
                "a fault of rollout {} with parameters that are not the ones this run proposed for rollout {}",
                fault.index, expected.index
            )));
        }
        self.push_fault(proposal, fault, observer)
    }
}
