//! `psearch.sweep`: `psearch sweep` from Python, through the same code.

use std::path::PathBuf;

use psearch::sweep::{GridAxis, SweepOptions, sweep};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::to_toml;
use crate::errors::{raise, to_py};
use crate::experiment::{csv_rows, overrides};

/// Runs every config for seeds 0..seeds-1 (at every point of `grid`, a
/// dict of dotted keys to lists of values) on `threads` threads (default:
/// one per core), with the GIL released, and returns DIR/summary.csv's rows
/// as dicts. With `out`, writes everything `psearch sweep --out OUT`
/// writes; without it, the files go to a temporary folder that is removed.
/// Runs that failed raise `PsearchError` after the others are written
/// (the rows are its `rows` attribute).
#[pyfunction]
#[pyo3(signature = (configs, seeds=20, grid=None, set=None, threads=None, out=None, force=false))]
#[allow(clippy::too_many_arguments)]
pub fn sweep_summary<'py>(
    py: Python<'py>,
    configs: Vec<PathBuf>,
    seeds: u64,
    grid: Option<&Bound<'py, PyDict>>,
    set: Option<&Bound<'py, PyAny>>,
    threads: Option<usize>,
    out: Option<PathBuf>,
    force: bool,
) -> PyResult<Bound<'py, PyList>> {
    let mut axes = Vec::new();
    if let Some(g) = grid {
        for (k, v) in g.iter() {
            let key: String = k.extract()?;
            let values = match to_toml(&v, &key)? {
                toml::Value::Array(a) if !a.is_empty() => a,
                _ => {
                    return Err(raise(
                        py,
                        "ConfigError",
                        &format!("grid: `{key}`: expected a non-empty list of values"),
                        Some(&key),
                    ));
                }
            };
            axes.push(GridAxis { key, values });
        }
    }
    let (dir, temporary) = match out {
        Some(o) => (o, false),
        None => {
            static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let d = std::env::temp_dir().join(format!("psearch-sweep-{}-{n}", std::process::id()));
            (d, true)
        }
    };
    let opts = SweepOptions {
        seeds,
        out: dir.clone(),
        overrides: overrides(set, None)?,
        grid: axes,
        progress: false,
        shard: None,
        force: force || temporary,
    };
    let pool = threads
        .map(|n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n.max(1))
                .build()
                .map_err(|e| raise(py, "ConfigError", &format!("threads: {e}"), Some("threads")))
        })
        .transpose()?;
    let outcome = py.detach(|| match &pool {
        Some(p) => p.install(|| sweep(&configs, &opts, &crate::registry())),
        None => sweep(&configs, &opts, &crate::registry()),
    });
    let table = std::fs::read_to_string(dir.join("summary.csv"));
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let results = outcome.map_err(|e| to_py(py, e))?;
    let table = table.map_err(|e| to_py(py, psearch::Error::io(dir.join("summary.csv"), e)))?;
    let rows = csv_rows(py, &table)?;
    let failed = psearch::sweep::failure_lines(&results);
    if !failed.is_empty() {
        let where_ = if temporary {
            String::new()
        } else {
            format!(" (the others are written to {})", dir.display())
        };
        let err = raise(
            py,
            "PsearchError",
            &format!(
                "{} run(s) failed{where_}:\n  {}",
                failed.len(),
                failed.join("\n  ")
            ),
            None,
        );
        err.value(py).setattr("rows", &rows)?;
        return Err(err);
    }
    Ok(rows)
}
