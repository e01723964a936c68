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
use serde::{Deserialize, Serialize};

use crate::output::{create_dir, num, write_atomic};
use crate::plot::{Series, learning_curves};
use crate::run::{execute, progress_bar};
use crate::stats::{Spread, curve_spread, first_reaching, quantile, spread};

pub struct SweepOptions {
    pub seeds: u64,
    pub out: PathBuf,
    pub overrides: Vec<String>,
    pub progress: bool,
    /// Run only shard I of N (1-based): the jobs j = I-1, I-1+N, ... of the
    /// (config, seed) list in config-then-seed order.
    pub shard: Option<Shard>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = || format!("`{s}`: expected I/N with 1 <= I <= N, e.g. 2/8");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// What a sweep folder holds: which configs and seeds, and which shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub names: Vec<String>,
    pub seeds: u64,
    pub shard: Option<Shard>,
}

/// One run's result as stored in DIR/runs/NAME/seed-S.json.
#[derive(Debug, Serialize, Deserialize)]
struct StoredRun {
    seed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    record: Option<RunRecord>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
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

    /// Whether the task reports whether its rollouts hit the robot's limits.
    pub fn has_limits(&self) -> bool {
        self.runs
            .iter()
            .any(|(_, r)| r.limits_hit.iter().any(Option::is_some))
    }

    /// The limit and smoothness figures over this config's seeds.
    pub fn kinematics(&self) -> KinematicsSummary {
        let (mut hit, mut known) = (0usize, 0usize);
        for (_, r) in &self.runs {
            for h in r.limits_hit.iter().flatten() {
                known += 1;
                hit += usize::from(*h);
            }
        }
        let finals: Vec<_> = self.runs.iter().filter_map(|(_, r)| r.final_kinematics).collect();
        let speeds: Vec<f64> = finals.iter().map(|k| k.peak_speed).collect();
        let accels: Vec<f64> = finals.iter().map(|k| k.peak_acceleration).collect();
        KinematicsSummary {
            limits_hit_rate: (known > 0).then(|| hit as f64 / known as f64),
            initial: self.runs.iter().find_map(|(_, r)| r.initial_kinematics),
            final_peak_speed: quantile(&speeds, 0.5),
            final_peak_acceleration: quantile(&accels, 0.5),
        }
    }

    /// Whether the task reports success flags.
    pub fn has_success(&self) -> bool {
        self.runs
            .iter()
            .any(|(_, r)| r.successes.iter().any(Option::is_some))
    }
}

/// See [`ConfigResult::kinematics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicsSummary {
    pub limits_hit_rate: Option<f64>,
    pub initial: Option<psearch_core::Kinematics>,
    pub final_peak_speed: Option<f64>,
    pub final_peak_acceleration: Option<f64>,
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
pub fn run_all(
    loaded: &[LoadedExperiment],
    seeds: u64,
    shard: Option<Shard>,
    progress: bool,
) -> Vec<ConfigResult> {
    let jobs: Vec<(usize, u64)> = (0..loaded.len())
        .flat_map(|c| (0..seeds).map(move |s| (c, s)))
        .enumerate()
        .filter(|(j, _)| shard.is_none_or(|sh| j % sh.count == sh.index - 1))
        .map(|(_, job)| job)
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
    let results = run_all(&loaded, opts.seeds, opts.shard, opts.progress);
    let manifest = Manifest {
        names: loaded.iter().map(LoadedExperiment::name).collect(),
        seeds: opts.seeds,
        shard: opts.shard,
    };
    write_runs(&opts.out, &manifest, &results)?;
    // A shard holds part of the sweep: `psearch merge` writes the tables.
    if opts.shard.is_none() {
        write_results(&opts.out, &results)?;
    }
    Ok(results)
}

fn json_error(path: &Path, e: serde_json::Error) -> Error {
    Error::Config(format!("{}: {e}", path.display()))
}

/// DIR/sweep.json and one DIR/runs/NAME/seed-S.json per run.
fn write_runs(out: &Path, manifest: &Manifest, results: &[ConfigResult]) -> Result<()> {
    let path = out.join("sweep.json");
    write_atomic(
        &path,
        serde_json::to_string_pretty(manifest).map_err(|e| json_error(&path, e))?,
    )?;
    for r in results {
        let dir = out.join("runs").join(&r.name);
        create_dir(&dir)?;
        let stored = r
            .runs
            .iter()
            .map(|(seed, rec)| StoredRun {
                seed: *seed,
                record: Some(rec.clone()),
                error: None,
            })
            .chain(r.failures.iter().map(|(seed, e)| StoredRun {
                seed: *seed,
                record: None,
                error: Some(e.to_string()),
            }));
        for s in stored {
            let path = dir.join(format!("seed-{}.json", s.seed));
            write_atomic(
                &path,
                serde_json::to_string(&s).map_err(|e| json_error(&path, e))?,
            )?;
        }
    }
    Ok(())
}

/// `psearch merge`: combines sweep folders (the shards of one sweep) into
/// the tables and plot a single-machine sweep writes. Every (config, seed)
/// must be present exactly once.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Vec<ConfigResult>> {
    let mut manifest: Option<Manifest> = None;
    let mut shards_seen = BTreeSet::new();
    for d in dirs {
        let path = d.join("sweep.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| json_error(&path, e))?;
        if let Some(first) = &manifest
            && (first.names != m.names
                || first.seeds != m.seeds
                || first.shard.map(|s| s.count) != m.shard.map(|s| s.count))
        {
            return Err(Error::Config(format!(
                "{}: from a different sweep than {}",
                d.display(),
                dirs[0].display()
            )));
        }
        if let Some(sh) = m.shard
            && !shards_seen.insert(sh.index)
        {
            return Err(Error::Config(format!(
                "{}: shard {}/{} given twice",
                d.display(),
                sh.index,
                sh.count
            )));
        }
        manifest.get_or_insert(m);
    }
    let manifest =
        manifest.ok_or_else(|| Error::Config("merge needs at least one sweep folder".into()))?;
    let mut results: Vec<ConfigResult> = manifest
        .names
        .iter()
        .map(|n| ConfigResult {
            name: n.clone(),
            runs: Vec::new(),
            failures: Vec::new(),
        })
        .collect();
    for r in &mut results {
        for seed in 0..manifest.seeds {
            let found: Vec<PathBuf> = dirs
                .iter()
                .map(|d| {
                    d.join("runs")
                        .join(&r.name)
                        .join(format!("seed-{seed}.json"))
                })
                .filter(|p| p.exists())
                .collect();
            let path = match found.as_slice() {
                [one] => one,
                [] => {
                    return Err(Error::Config(format!(
                        "{} seed {seed}: in none of the folders (a shard missing?)",
                        r.name
                    )));
                }
                _ => {
                    return Err(Error::Config(format!(
                        "{} seed {seed}: in more than one folder",
                        r.name
                    )));
                }
            };
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let s: StoredRun = serde_json::from_str(&text).map_err(|e| json_error(path, e))?;
            match (s.record, s.error) {
                (Some(rec), _) => r.runs.push((seed, rec)),
                (None, e) => r.failures.push((seed, Error::Task(e.unwrap_or_default()))),
            }
        }
    }
    create_dir(out)?;
    write_runs(
        out,
        &Manifest {
            shard: None,
            ..manifest
        },
        &results,
    )?;
    write_results(out, &results)?;
    Ok(results)
}

pub const SUMMARY_HEADER: &str = "name,seeds,final_mean,final_std,rollouts_to_0.9,rollouts_to_0.95";
pub const SUCCESS_HEADER: &str =
    "success_rate,rollouts_to_success_median,rollouts_to_success_q1,rollouts_to_success_q3";
/// Columns for tasks that report the robot's limits (ball-in-cup, iiwa):
/// the share of executed rollouts at the limits over all seeds, and the
/// peaks of the commanded motion of the initial and (median over seeds)
/// the final mean.
pub const LIMITS_HEADER: &str = "limits_hit_rate,initial_peak_speed,initial_peak_acceleration,final_peak_speed_median,final_peak_acceleration_median";

/// Writes per-config curves, the summary table and the comparison plot.
pub fn write_results(out: &Path, results: &[ConfigResult]) -> Result<()> {
    let any_success = results.iter().any(ConfigResult::has_success);
    let any_limits = results.iter().any(ConfigResult::has_limits);
    let mut summary = String::from(SUMMARY_HEADER);
    if any_success {
        summary += ",";
        summary += SUCCESS_HEADER;
    }
    if any_limits {
        summary += ",";
        summary += LIMITS_HEADER;
    }
    summary += "\n";
    let mut curves = Vec::new();
    for r in results {
        let dir = out.join(&r.name);
        create_dir(&dir)?;
        let curve = r.curve();
        let mut text = String::from("rollout,mean,std,min,max\n");
        for (k, p) in curve.iter().enumerate() {
            let _ = writeln!(text, "{k},{:?},{:?},{:?},{:?}", p.mean, p.std, p.min, p.max);
        }
        write_atomic(&dir.join("curve.csv"), text)?;
        let mut runs = String::from("seed,rollout,return\n");
        for (seed, rec) in &r.runs {
            for (k, v) in rec.returns.iter().enumerate() {
                let _ = writeln!(runs, "{seed},{k},{v:?}");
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
        if any_limits {
            let k = r.kinematics();
            let _ = write!(
                summary,
                ",{},{},{},{},{}",
                num(k.limits_hit_rate),
                num(k.initial.map(|k| k.peak_speed)),
                num(k.initial.map(|k| k.peak_acceleration)),
                num(k.final_peak_speed),
                num(k.final_peak_acceleration)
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
