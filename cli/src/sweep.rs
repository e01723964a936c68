//! `psearch sweep`: every config for seeds 0..N-1, in parallel.
//!
//! DIR/NAME/curve.csv   `rollout,mean,std,min,max` over seeds
//! DIR/NAME/runs.csv    `seed,rollout,return`, every run
//! DIR/summary.csv      one row per config
//! DIR/comparison.svg   every config's mean curve with its spread
//!
//! Each run's random draws depend only on (seed, rollout index), and results
//! are gathered in (config, seed) order, so the files are the same for any
//! thread count.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use psearch_core::config::LoadedExperiment;
use psearch_core::{Error, Experiment, Result, RunRecord};
use rayon::prelude::*;

use crate::output::{create_dir, num, write_atomic};
use crate::plot::{Series, learning_curves};
use crate::run::{execute, progress_bar};
use crate::stats::{Spread, curve_spread, first_reaching, quantile, spread};

pub struct SweepOptions {
    pub seeds: u64,
    pub out: PathBuf,
    pub overrides: Vec<String>,
    pub progress: bool,
}

/// One config's results over its seeds.
pub struct ConfigResult {
    pub name: String,
    pub runs: Vec<(u64, RunRecord)>,
    pub failures: Vec<(u64, Error)>,
}

impl ConfigResult {
    pub fn curve(&self) -> Vec<Spread> {
        let returns: Vec<Vec<f64>> = self.runs.iter().map(|(_, r)| r.returns.clone()).collect();
        curve_spread(&returns)
    }

    /// Whether the task reports success flags.
    pub fn has_success(&self) -> bool {
        self.runs
            .iter()
            .any(|(_, r)| r.successes.iter().any(Option::is_some))
    }
}

/// Loads and validates every config (building one learner each) before any
/// run starts.
pub fn load_all(configs: &[PathBuf], overrides: &[String]) -> Result<Vec<LoadedExperiment>> {
    let mut names = BTreeSet::new();
    let mut loaded = Vec::new();
    for path in configs {
        let l = Experiment::load(path, overrides)?;
        l.experiment
            .build(&l.context)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        if !names.insert(l.name()) {
            return Err(Error::Config(format!(
                "two configs are named `{}` (set `name` in one of them)",
                l.name()
            )));
        }
        loaded.push(l);
    }
    Ok(loaded)
}

/// Runs every (config, seed) job.
pub fn run_all(loaded: &[LoadedExperiment], seeds: u64, progress: bool) -> Vec<ConfigResult> {
    let jobs: Vec<(usize, u64)> = (0..loaded.len())
        .flat_map(|c| (0..seeds).map(move |s| (c, s)))
        .collect();
    let bar = progress_bar(progress, jobs.len() as u64, "sweep");
    let outcomes: Vec<(usize, u64, Result<RunRecord>)> = jobs
        .par_iter()
        .map(|&(c, seed)| {
            let l = &loaded[c];
            let result = l.experiment.build(&l.context).and_then(|mut learner| {
                learner.reseed(seed)?;
                execute(&mut learner, |_| Ok(()))
            });
            bar.inc(1);
            (c, seed, result)
        })
        .collect();
    bar.finish_and_clear();
    let mut results: Vec<ConfigResult> = loaded
        .iter()
        .map(|l| ConfigResult {
            name: l.name(),
            runs: Vec::new(),
            failures: Vec::new(),
        })
        .collect();
    for (c, seed, r) in outcomes {
        match r {
            Ok(rec) => results[c].runs.push((seed, rec)),
            Err(e) => results[c].failures.push((seed, e)),
        }
    }
    results
}

/// `psearch sweep`: runs and writes everything; returns the results (the
/// caller reports failures).
pub fn sweep(configs: &[PathBuf], opts: &SweepOptions) -> Result<Vec<ConfigResult>> {
    if opts.seeds == 0 {
        return Err(Error::param("--seeds", "must be at least 1"));
    }
    let loaded = load_all(configs, &opts.overrides)?;
    create_dir(&opts.out)?;
    let results = run_all(&loaded, opts.seeds, opts.progress);
    write_results(&opts.out, &results)?;
    Ok(results)
}

pub const SUMMARY_HEADER: &str = "name,seeds,final_mean,final_std,rollouts_to_0.9,rollouts_to_0.95";
pub const SUCCESS_HEADER: &str =
    "success_rate,rollouts_to_success_median,rollouts_to_success_q1,rollouts_to_success_q3";

/// Writes per-config curves, the summary table and the comparison plot.
pub fn write_results(out: &Path, results: &[ConfigResult]) -> Result<()> {
    let any_success = results.iter().any(ConfigResult::has_success);
    let mut summary = String::from(SUMMARY_HEADER);
    if any_success {
        summary += ",";
        summary += SUCCESS_HEADER;
    }
    summary += "\n";
    let mut curves = Vec::new();
    for r in results {
        let dir = out.join(&r.name);
        create_dir(&dir)?;
        let curve = r.curve();
        let mut text = String::from("rollout,mean,std,min,max\n");
        for (k, p) in curve.iter().enumerate() {
            let _ = writeln!(text, "{k},{},{},{},{}", p.mean, p.std, p.min, p.max);
        }
        write_atomic(&dir.join("curve.csv"), text)?;
        let mut runs = String::from("seed,rollout,return\n");
        for (seed, rec) in &r.runs {
            for (k, v) in rec.returns.iter().enumerate() {
                let _ = writeln!(runs, "{seed},{k},{v}");
            }
        }
        write_atomic(&dir.join("runs.csv"), runs)?;

        let finals: Vec<f64> = r
            .runs
            .iter()
            .filter_map(|(_, rec)| rec.returns.last().copied())
            .collect();
        let fin = (!finals.is_empty()).then(|| spread(&finals));
        let means: Vec<f64> = curve.iter().map(|p| p.mean).collect();
        let reach = |level: f64| {
            first_reaching(&means, level)
                .map(|k| k.to_string())
                .unwrap_or_default()
        };
        let _ = write!(
            summary,
            "{},{},{},{},{},{}",
            r.name,
            r.runs.len(),
            num(fin.map(|s| s.mean)),
            num(fin.map(|s| s.std)),
            reach(0.9),
            reach(0.95)
        );
        if any_success {
            let at: Vec<f64> = r
                .runs
                .iter()
                .filter_map(|(_, rec)| rec.success_at.map(|k| k as f64))
                .collect();
            let rate = if r.runs.is_empty() {
                None
            } else {
                Some(at.len() as f64 / r.runs.len() as f64)
            };
            let _ = write!(
                summary,
                ",{},{},{},{}",
                num(rate),
                num(quantile(&at, 0.5)),
                num(quantile(&at, 0.25)),
                num(quantile(&at, 0.75))
            );
        }
        summary += "\n";
        curves.push((r.name.clone(), curve));
    }
    write_atomic(&out.join("summary.csv"), summary)?;
    let series: Vec<Series<'_>> = curves
        .iter()
        .map(|(n, c)| Series { name: n, curve: c })
        .collect();
    learning_curves(
        &out.join("comparison.svg"),
        "mean return over seeds (band: +/- 1 std)",
        "return",
        &series,
    )
}
