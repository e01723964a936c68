//! `psearch eval CONFIG`: parameter vectors from any outside optimizer
//! (pycma, nevergrad, a script), executed and scored as the loop would.
//!
//! stdin: one JSON array of numbers per line (a theta of the config's
//! policy). stdout: one JSON object per line, in input order:
//! `{"line": N, "return": Q0, "log_return": lnQ0, "success": ..., "measurement": ...}`,
//! or `{"line": N, "error": "..."}` for a line that could not be evaluated
//! (the others go on). The pipe stays open: lines already read are
//! evaluated together (in parallel on clones of a simulated task) and
//! answered before the next are awaited, so an optimizer can write a
//! population and read its returns back.

use std::io::{BufRead, Write};
use std::sync::mpsc;

use psearch_core::nalgebra::DVector;
use psearch_core::{Error, LoadedExperiment, Result};
use serde_json::json;

/// How `psearch eval` runs.
pub struct EvalOptions {
    /// Execute on a task that is not a simulation (a robot), one line after the other.
    pub allow_robot: bool,
}

/// The first line of `psearch eval --initial`: the initial theta and Sigma_0.
pub fn initial(loaded: &LoadedExperiment) -> Result<serde_json::Value> {
    let learner = loaded.experiment.build(&loaded.context)?;
    let sigma = learner.explorer().covariance().dense();
    // Psi Lambda Psi^T is symmetric up to rounding; an optimizer expects it exactly.
    let sigma = (&sigma + sigma.transpose()) * 0.5;
    Ok(json!({
        "theta": learner.theta().iter().collect::<Vec<_>>(),
        "sigma0": (0..sigma.nrows())
            .map(|i| sigma.row(i).iter().copied().collect::<Vec<_>>())
            .collect::<Vec<_>>(),
    }))
}

/// Evaluates every line of `input` and answers on `output`; returns how many
/// lines failed (each answered with its error).
pub fn eval(
    loaded: &LoadedExperiment,
    input: impl BufRead + Send + 'static,
    mut output: impl Write,
    opts: &EvalOptions,
) -> Result<usize> {
    let mut learner = loaded.experiment.build(&loaded.context)?;
    if !learner.task_is_simulated() && !opts.allow_robot {
        return Err(Error::Protocol(format!(
            "{}: its task is not a simulation (a robot): eval would execute every line on it; pass --allow-robot to do that",
            loaded.name()
        )));
    }
    // A reader thread, so lines that have arrived are evaluated as one batch.
    let (tx, rx) = mpsc::channel::<std::io::Result<String>>();
    std::thread::spawn(move || {
        for line in input.lines() {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let simulated = learner.task_is_simulated();
    let mut line_no = 0usize;
    let mut failed = 0usize;
    let write = |out: &mut dyn Write, v: serde_json::Value| -> Result<()> {
        writeln!(out, "{v}")
            .and_then(|_| out.flush())
            .map_err(|e| Error::with_source("eval: writing stdout", e))
    };
    while let Ok(first) = rx.recv() {
        let mut lines = vec![first];
        // A robot executes one line at a time; a simulation takes what has arrived.
        while simulated && lines.len() < 4096 {
            match rx.try_recv() {
                Ok(l) => lines.push(l),
                Err(_) => break,
            }
        }
        let mut parsed: Vec<(usize, std::result::Result<DVector<f64>, String>)> = Vec::new();
        for l in lines {
            line_no += 1;
            let l = l.map_err(|e| Error::with_source("eval: reading stdin", e))?;
            if l.trim().is_empty() {
                continue;
            }
            parsed.push((line_no, parse_theta(&l)));
        }
        let thetas: Vec<(usize, DVector<f64>)> = parsed
            .iter()
            .filter_map(|(n, t)| t.as_ref().ok().map(|t| (*n, t.clone())))
            .collect();
        let mut results = learner.evaluate(&thetas).into_iter();
        for (n, t) in parsed {
            let answer = match t {
                Err(why) => Err(why),
                Ok(_) => results
                    .next()
                    .expect("one result per parsed theta")
                    .map_err(|e| e.to_string()),
            };
            let v = match answer {
                Ok(e) => json!({
                    "line": n,
                    "return": e.log_return.exp(),
                    "log_return": e.log_return.is_finite().then_some(e.log_return),
                    "success": e.success,
                    "measurement": e.measurement,
                }),
                Err(why) => {
                    failed += 1;
                    json!({ "line": n, "error": why })
                }
            };
            write(&mut output, v)?;
        }
    }
    Ok(failed)
}

fn parse_theta(line: &str) -> std::result::Result<DVector<f64>, String> {
    let v: Vec<f64> =
        serde_json::from_str(line).map_err(|e| format!("not a JSON array of numbers: {e}"))?;
    Ok(DVector::from_vec(v))
}
