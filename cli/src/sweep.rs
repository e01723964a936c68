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
use psearch_core::{Error, Experiment, Registry, Result, RunRecord};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::plot::{Series, learning_curves};
use crate::run::progress_bar;
use crate::stats::{Spread, curve_spread, first_reaching, quantile, spread};
use psearch_core::files::{create_dir, num, write_atomic};

/// What `psearch sweep` runs and where it writes.
pub struct SweepOptions {
    /// Seeds 0..seeds-1 of every config.
    pub seeds: u64,
    /// The sweep folder.
    pub out: PathBuf,
    /// `--set KEY=VALUE` overrides applied to every config.
    pub overrides: Vec<String>,
    /// `KEY=[v1, v2, ...]`: every config runs at every point of the
    /// product of these value lists.
    pub grid: Vec<GridAxis>,
    /// Draw a progress bar.
    pub progress: bool,
    /// Run only shard I of N (1-based): the jobs j = I-1, I-1+N, ... of the
    /// (config, seed) list in config-then-seed order.
    pub shard: Option<Shard>,
    /// Replace a sweep (or run) already in `out`.
    pub force: bool,
}

/// Whether `dir` holds a sweep's or a run's results.
pub fn holds_sweep(dir: &Path) -> bool {
    ["sweep.json", "summary.csv", "runs"]
        .iter()
        .any(|f| dir.join(f).exists())
        || crate::run::holds_results(dir)
}

/// Whether `name`, joined to a sweep's folder, names a folder inside it:
/// not empty, relative, and without `.` or `..` components.
fn stays_inside(name: &str) -> bool {
    !name.is_empty()
        && Path::new(name)
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// Refuses to write a sweep into a folder that holds results, unless
/// `force`; with `force`, removes the old sweep's files first so no stale
/// seed is left beside the new tables.
fn prepare_out(out: &Path, force: bool, command: &str) -> Result<()> {
    if !holds_sweep(out) {
        return create_dir(out);
    }
    if !force {
        return Err(Error::Protocol(format!(
            "{} already holds results; choose another --out, or pass --force to replace them (`psearch {command} ... --force`)",
            out.display()
        )));
    }
    if let Ok(text) = std::fs::read_to_string(out.join("sweep.json"))
        && let Ok(old) = serde_json::from_str::<Manifest>(&text)
    {
        // Only folders inside `out`: a manifest edited by hand must not
        // make --force remove anything else.
        for name in old.names.iter().filter(|n| stays_inside(n)) {
            remove(&out.join(name))?;
        }
    }
    for f in [
        "runs",
        "sweep.json",
        "summary.csv",
        "comparison.svg",
        "comparison.png",
        "grid.svg",
    ] {
        remove(&out.join(f))?;
    }
    create_dir(out)
}

fn remove(path: &Path) -> Result<()> {
    let r = if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else if path.exists() {
        std::fs::remove_file(path)
    } else {
        Ok(())
    };
    r.map_err(|e| Error::io(path, e))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
/// Shard `index` of `count` (1-based) of a sweep's (config, seed) jobs.
pub struct Shard {
    /// This shard, 1..=count.
    pub index: usize,
    /// How many shards the sweep is split into.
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

/// One `--grid KEY=[v1, v2, ...]`: a dotted config key and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct GridAxis {
    /// The dotted config key, e.g. `explorer.beta_0`.
    pub key: String,
    /// Its values, in order.
    pub values: Vec<toml::Value>,
}

impl std::str::FromStr for GridAxis {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = |why: &str| format!("`{s}`: {why} (expected KEY=[v1, v2, ...])");
        let (key, raw) = s.split_once('=').ok_or_else(|| bad("no `=`"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(bad("empty key"));
        }
        let doc: toml::Table = toml::from_str(&format!("v = {}", raw.trim()))
            .map_err(|e| bad(&format!("the values are not a TOML array: {}", e.message())))?;
        let values = match doc.get("v") {
            Some(toml::Value::Array(a)) if !a.is_empty() => a.clone(),
            Some(toml::Value::Array(_)) => return Err(bad("no values")),
            _ => return Err(bad("the values are not a TOML array")),
        };
        Ok(GridAxis {
            key: key.to_string(),
            values,
        })
    }
}

/// A grid value as it appears in run names and table cells: numbers in
/// their shortest exact form (2e-7), strings bare.
pub fn grid_label(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => format!("{f:?}"),
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The grid point of one row: the config it came from and its values, one
/// per `Manifest::grid_keys`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridPoint {
    /// The config's name (without the grid suffix).
    pub config: String,
    /// The value of each grid key, as written in the row.
    pub values: Vec<String>,
}

/// What a sweep folder holds: which configs and seeds, and which shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Every row's name, in order.
    pub names: Vec<String>,
    /// Seeds per config.
    pub seeds: u64,
    /// The shard this folder holds, if it is one.
    pub shard: Option<Shard>,
    /// For a grid sweep: the keys, and each name's grid point.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid_keys: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    /// Each grid row's config and values, in the order of `names`.
    pub grid_points: Vec<GridPoint>,
    /// Whether every job of the folder finished: false while it runs, and
    /// in a folder whose sweep was killed (rerun it with the same arguments
    /// to finish it; the runs it finished are kept).
    #[serde(default = "finished")]
    pub complete: bool,
}

fn finished() -> bool {
    true
}

impl Manifest {
    /// Whether `other` describes the same jobs (its completion aside).
    fn same_jobs(&self, other: &Manifest) -> bool {
        Manifest {
            complete: true,
            ..self.clone()
        } == Manifest {
            complete: true,
            ..other.clone()
        }
    }

    fn write(&self, out: &Path) -> Result<()> {
        let path = out.join("sweep.json");
        write_atomic(
            &path,
            serde_json::to_string_pretty(self).map_err(|e| json_error(&path, e))?,
        )
    }
}

/// DIR/runs/NAME/seed-S.json.
fn stored_run_path(out: &Path, name: &str, seed: u64) -> PathBuf {
    out.join("runs")
        .join(name)
        .join(format!("seed-{seed}.json"))
}

fn write_stored(path: &Path, stored: &StoredRun) -> Result<()> {
    if let Some(dir) = path.parent() {
        create_dir(dir)?;
    }
    write_atomic(
        path,
        serde_json::to_string(stored).map_err(|e| json_error(path, e))?,
    )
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
    /// The row's name (`NAME` or `NAME@KEY=V`).
    pub name: String,
    /// Each finished seed's record.
    pub runs: Vec<(u64, RunRecord)>,
    /// Each failed seed's error.
    pub failures: Vec<(u64, Error)>,
}

/// One line per failed run of a sweep, `NAME seed S: ERROR`, in order.
pub fn failure_lines(results: &[ConfigResult]) -> Vec<String> {
    results
        .iter()
        .flat_map(|r| {
            r.failures
                .iter()
                .map(move |(s, e)| format!("{} seed {s}: {e}", r.name))
        })
        .collect()
}

impl ConfigResult {
    /// Mean, spread and range of the returns per rollout, over seeds.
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
        let finals: Vec<_> = self
            .runs
            .iter()
            .filter_map(|(_, r)| r.final_kinematics)
            .collect();
        let speeds: Vec<f64> = finals.iter().map(|k| k.peak_speed).collect();
        let accels: Vec<f64> = finals.iter().map(|k| k.peak_acceleration).collect();
        KinematicsSummary {
            limits_hit_rate: (known > 0).then(|| hit as f64 / known as f64),
            initial: self.runs.iter().find_map(|(_, r)| r.initial_kinematics),
            final_peak_speed: quantile(&speeds, 0.5),
            final_peak_acceleration: quantile(&accels, 0.5),
            final_peak_speed_max: quantile(&speeds, 1.0),
            final_peak_acceleration_max: quantile(&accels, 1.0),
            redrawn_rate: {
                let redrawn: usize = self.runs.iter().map(|(_, r)| r.redrawn_explorations).sum();
                let rollouts: usize = self.runs.iter().map(|(_, r)| r.returns.len()).sum();
                redrawn as f64 / rollouts.max(1) as f64
            },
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
    /// Share of executed rollouts at the robot's limits, over all seeds.
    pub limits_hit_rate: Option<f64>,
    /// Peaks of the initial mean (the same for every seed).
    pub initial: Option<psearch_core::Kinematics>,
    /// Median over seeds of the final mean's peak speed, m/s.
    pub final_peak_speed: Option<f64>,
    /// Median over seeds of its peak acceleration, m/s^2.
    pub final_peak_acceleration: Option<f64>,
    /// Largest final peak speed of any seed, m/s.
    pub final_peak_speed_max: Option<f64>,
    /// Largest final peak acceleration of any seed, m/s^2.
    pub final_peak_acceleration_max: Option<f64>,
    /// Share of rollouts, over all seeds, whose exploration was drawn
    /// again to stay within `explore_within_limits`.
    pub redrawn_rate: f64,
}

/// Loads and validates every config (building one learner each) before any
/// run starts.
pub fn load_all(
    configs: &[PathBuf],
    overrides: &[String],
    registry: &Registry,
) -> Result<Vec<LoadedExperiment>> {
    Ok(load_grid(configs, overrides, &[], registry)?.0)
}

/// [`load_all`] at every point of the grid (config-major, the last axis
/// fastest). A grid point's name is `NAME@KEY=VALUE,...`.
pub fn load_grid(
    configs: &[PathBuf],
    overrides: &[String],
    grid: &[GridAxis],
    registry: &Registry,
) -> Result<(Vec<LoadedExperiment>, Vec<GridPoint>)> {
    let mut points: Vec<Vec<&toml::Value>> = vec![Vec::new()];
    for axis in grid {
        points = points
            .into_iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(v);
                    q
                })
            })
            .collect();
    }
    let mut names = BTreeSet::new();
    let mut loaded = Vec::new();
    let mut labels = Vec::new();
    for path in configs {
        for point in &points {
            let mut all = overrides.to_vec();
            all.extend(
                grid.iter()
                    .zip(point)
                    .map(|(a, v)| format!("{}={v}", a.key)),
            );
            let mut l = Experiment::load(path, &all, registry)?;
            let values: Vec<String> = point.iter().map(|v| grid_label(v)).collect();
            let config = l.name();
            if !grid.is_empty() {
                let tags: Vec<String> = grid
                    .iter()
                    .zip(&values)
                    .map(|(a, v)| format!("{}={v}", a.key))
                    .collect();
                l.experiment.name = Some(format!("{config}@{}", tags.join(",")));
            }
            l.experiment.validate(&l.context).map_err(|e| {
                let at = if grid.is_empty() {
                    String::new()
                } else {
                    format!(" at {}", l.name())
                };
                Error::Config(format!("{}{at}: {e}", path.display()))
            })?;
            if !stays_inside(&l.name()) {
                return Err(Error::Config(format!(
                    "{}: name `{}`: a sweep writes each config's runs to a folder of this name inside --out, so it must be a relative path without `..` (set another `name`)",
                    path.display(),
                    l.name()
                )));
            }
            if !names.insert(l.name()) {
                return Err(Error::Config(format!(
                    "two configs are named `{}` (set `name` in one of them)",
                    l.name()
                )));
            }
            labels.push(GridPoint { config, values });
            loaded.push(l);
        }
    }
    if grid.is_empty() {
        labels.clear();
    }
    Ok((loaded, labels))
}

/// Runs every (config, seed) job.
pub fn run_all(
    loaded: &[LoadedExperiment],
    seeds: u64,
    shard: Option<Shard>,
    progress: bool,
) -> Vec<ConfigResult> {
    run_jobs(loaded, seeds, shard, progress, None).unwrap_or_default()
}

/// [`run_all`], writing each job's DIR/runs/NAME/seed-S.json as soon as it
/// finishes when `out` is given, and keeping (not rerunning) the
/// successful runs already stored there.
fn run_jobs(
    loaded: &[LoadedExperiment],
    seeds: u64,
    shard: Option<Shard>,
    progress: bool,
    out: Option<&Path>,
) -> Result<Vec<ConfigResult>> {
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
            let path = out.map(|o| stored_run_path(o, &l.name(), seed));
            let kept = path
                .as_ref()
                .and_then(|p| std::fs::read_to_string(p).ok())
                .and_then(|t| serde_json::from_str::<StoredRun>(&t).ok())
                .and_then(|s| s.record);
            let result = match kept {
                Some(rec) => Ok(rec),
                None => {
                    let result = l.experiment.build(&l.context).and_then(|mut learner| {
                        learner.reseed(seed)?;
                        learner.run(&mut ())
                    });
                    let stored = StoredRun {
                        seed,
                        record: result.as_ref().ok().cloned(),
                        error: result.as_ref().err().map(|e| e.to_string()),
                    };
                    match path.map(|p| write_stored(&p, &stored)) {
                        Some(Err(e)) => Err(e),
                        _ => result,
                    }
                }
            };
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
            // A run that could not be stored is an error of the sweep itself.
            Err(e @ Error::Io { .. }) => return Err(e),
            Err(e) => results[c].failures.push((seed, e)),
        }
    }
    Ok(results)
}

/// `psearch sweep`: runs and writes everything; returns the results (the
/// caller reports failures).
pub fn sweep(
    configs: &[PathBuf],
    opts: &SweepOptions,
    registry: &Registry,
) -> Result<Vec<ConfigResult>> {
    use psearch_core::limits::{MAX_SEEDS, MAX_SWEEP_JOBS};
    if opts.seeds == 0 || opts.seeds > MAX_SEEDS {
        return Err(Error::param(
            "--seeds",
            format!(
                "must be in 1..={MAX_SEEDS} (see psearch_core::limits), got {}",
                opts.seeds
            ),
        ));
    }
    let jobs = opts
        .grid
        .iter()
        .try_fold(configs.len() as u64, |n, a| {
            n.checked_mul(a.values.len() as u64)
        })
        .and_then(|n| n.checked_mul(opts.seeds))
        .filter(|&n| n <= MAX_SWEEP_JOBS);
    if jobs.is_none() {
        return Err(Error::param(
            "--seeds",
            format!(
                "{} configs x {} grid points x {} seeds is over psearch's limit of {MAX_SWEEP_JOBS} jobs (see psearch_core::limits)",
                configs.len(),
                opts.grid
                    .iter()
                    .map(|a| a.values.len().to_string())
                    .collect::<Vec<_>>()
                    .join(" x "),
                opts.seeds
            ),
        ));
    }
    let (loaded, grid_points) = load_grid(configs, &opts.overrides, &opts.grid, registry)?;
    let mut manifest = Manifest {
        names: loaded.iter().map(LoadedExperiment::name).collect(),
        seeds: opts.seeds,
        shard: opts.shard,
        grid_keys: opts.grid.iter().map(|a| a.key.clone()).collect(),
        grid_points,
        complete: false,
    };
    // The same sweep again, unfinished (a killed shard rerun with the same
    // arguments), goes on from the runs it finished; a finished one, or
    // anything else, is not replaced without --force.
    let unfinished_same_sweep = !opts.force
        && std::fs::read_to_string(opts.out.join("sweep.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Manifest>(&t).ok())
            .is_some_and(|old| !old.complete && old.same_jobs(&manifest));
    if !unfinished_same_sweep {
        prepare_out(&opts.out, opts.force, "sweep")?;
    }
    manifest.write(&opts.out)?;
    let results = run_jobs(
        &loaded,
        opts.seeds,
        opts.shard,
        opts.progress,
        Some(&opts.out),
    )?;
    manifest.complete = true;
    manifest.write(&opts.out)?;
    // A shard holds part of the sweep: `psearch merge` writes the tables.
    if opts.shard.is_none() {
        write_results(&opts.out, &results, &manifest)?;
    }
    Ok(results)
}

fn json_error(path: &Path, e: serde_json::Error) -> Error {
    Error::Config(format!("{}: {e}", path.display()))
}

/// DIR/sweep.json and one DIR/runs/NAME/seed-S.json per run.
fn write_runs(out: &Path, manifest: &Manifest, results: &[ConfigResult]) -> Result<()> {
    manifest.write(out)?;
    for r in results {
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
        for st in stored {
            write_stored(&stored_run_path(out, &r.name, st.seed), &st)?;
        }
    }
    Ok(())
}

/// `psearch merge`: combines sweep folders (the shards of one sweep) into
/// the tables and plot a single-machine sweep writes. Every (config, seed)
/// must be present exactly once.
pub fn merge(dirs: &[PathBuf], out: &Path, force: bool) -> Result<Vec<ConfigResult>> {
    let same = |a: &Path, b: &Path| match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if let Some(d) = dirs.iter().find(|d| same(d, out)) {
        return Err(Error::Protocol(format!(
            "--out {} is one of the folders being merged; merge into a new folder",
            d.display()
        )));
    }
    let mut manifest: Option<Manifest> = None;
    let mut shards_seen = BTreeSet::new();
    for d in dirs {
        let path = d.join("sweep.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| json_error(&path, e))?;
        if let Some(n) = m.names.iter().find(|n| !stays_inside(n)) {
            return Err(Error::Config(format!(
                "{}: names a config `{n}`, which is not a folder inside the sweep",
                path.display()
            )));
        }
        if let Some(first) = &manifest
            && (first.names != m.names
                || first.seeds != m.seeds
                || first.grid_points != m.grid_points
                || first.shard.map(|s| s.count) != m.shard.map(|s| s.count))
        {
            return Err(Error::Config(format!(
                "{}: from a different sweep than {}",
                d.display(),
                dirs[0].display()
            )));
        }
        if !m.complete {
            let what = m.shard.map_or("the sweep".to_string(), |sh| {
                format!("shard {}/{}", sh.index, sh.count)
            });
            return Err(Error::Protocol(format!(
                "{}: {what} did not finish; rerun it with the same arguments (the runs it finished are kept), then merge",
                d.display()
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
    if let Some(count) = manifest.shard.map(|s| s.count) {
        let missing: Vec<String> = (1..=count)
            .filter(|i| !shards_seen.contains(i))
            .map(|i| format!("{i}/{count}"))
            .collect();
        if !missing.is_empty() {
            return Err(Error::Protocol(format!(
                "shard {} missing: none of the folders given holds it (the folder `psearch sweep --shard I/{count} --out DIR` wrote)",
                missing.join(", ")
            )));
        }
    }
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
    prepare_out(out, force, "merge")?;
    let manifest = Manifest {
        shard: None,
        ..manifest
    };
    write_runs(out, &manifest, &results)?;
    write_results(out, &results, &manifest)?;
    Ok(results)
}

/// A CSV field as RFC 4180 writes it: quoted (with quotes doubled) when it
/// holds a comma, a quote or a line break, as a run name of several grid
/// keys (`config@a=1,b=2`) does.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// summary.csv columns of every sweep.
pub const SUMMARY_HEADER: &str = "name,seeds,final_mean,final_std,rollouts_to_0.9,rollouts_to_0.95";
/// summary.csv columns of tasks with a success flag.
pub const SUCCESS_HEADER: &str =
    "success_rate,rollouts_to_success_median,rollouts_to_success_q1,rollouts_to_success_q3";
/// Columns for tasks that report the robot's limits (ball-in-cup, iiwa):
/// the share of executed rollouts at the limits over all seeds, and the
/// peaks of the commanded motion of the initial and (median over seeds)
/// the final mean (and its largest over seeds), and the share of rollouts
/// whose exploration `explore_within_limits` drew again.
pub const LIMITS_HEADER: &str = "limits_hit_rate,initial_peak_speed,initial_peak_acceleration,final_peak_speed_median,final_peak_acceleration_median,final_peak_speed_max,final_peak_acceleration_max,redrawn_rate";

/// Writes per-config curves, the summary table and the comparison plot
/// (and for a grid sweep, DIR/grid.svg: success rate or final return
/// against the first grid key's value).
pub fn write_results(out: &Path, results: &[ConfigResult], manifest: &Manifest) -> Result<()> {
    let any_success = results.iter().any(ConfigResult::has_success);
    let any_limits = results.iter().any(ConfigResult::has_limits);
    let grid = !manifest.grid_keys.is_empty() && manifest.grid_points.len() == results.len();
    let mut summary = String::from("name");
    if grid {
        summary += ",config";
        for k in &manifest.grid_keys {
            summary += ",";
            summary += k;
        }
    }
    summary += &SUMMARY_HEADER["name".len()..];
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
    for (row, r) in results.iter().enumerate() {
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
        let mut name = csv_field(&r.name);
        if grid {
            let p = &manifest.grid_points[row];
            name += &format!(",{}", csv_field(&p.config));
            for v in &p.values {
                name += &format!(",{}", csv_field(v));
            }
        }
        let _ = write!(
            summary,
            "{},{},{},{},{},{}",
            name,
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
                ",{},{},{},{},{},{},{},{}",
                num(k.limits_hit_rate),
                num(k.initial.map(|k| k.peak_speed)),
                num(k.initial.map(|k| k.peak_acceleration)),
                num(k.final_peak_speed),
                num(k.final_peak_acceleration),
                num(k.final_peak_speed_max),
                num(k.final_peak_acceleration_max),
                num(Some(k.redrawn_rate))
            );
        }
        summary += "\n";
        curves.push((r.name.clone(), curve));
    }
    write_atomic(&out.join("summary.csv"), summary)?;
    if grid {
        grid_plot(out, results, manifest, any_success)?;
    }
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

/// DIR/grid.svg: one line per config (and values of the other grid keys),
/// success rate (or the final mean return) against the first key's value.
fn grid_plot(
    out: &Path,
    results: &[ConfigResult],
    manifest: &Manifest,
    any_success: bool,
) -> Result<()> {
    let mut lines: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for (r, p) in results.iter().zip(&manifest.grid_points) {
        let Ok(x) = p.values[0].parse::<f64>() else {
            return Ok(()); // a non-numeric first key: no plot
        };
        let y = if any_success {
            let n = r
                .runs
                .iter()
                .filter(|(_, rec)| rec.success_at.is_some())
                .count();
            (!r.runs.is_empty()).then(|| n as f64 / r.runs.len() as f64)
        } else {
            let finals: Vec<f64> = r
                .runs
                .iter()
                .filter_map(|(_, rec)| rec.returns.last().copied())
                .collect();
            (!finals.is_empty()).then(|| spread(&finals).mean)
        };
        let Some(y) = y else { continue };
        let mut label = p.config.clone();
        for (k, v) in manifest.grid_keys.iter().zip(&p.values).skip(1) {
            label += &format!(" {k}={v}");
        }
        match lines.iter_mut().find(|(l, _)| *l == label) {
            Some((_, pts)) => pts.push((x, y)),
            None => lines.push((label, vec![(x, y)])),
        }
    }
    let y_label = if any_success {
        "success rate"
    } else {
        "final mean return"
    };
    crate::plot::grid_lines(
        &out.join("grid.svg"),
        &manifest.grid_keys[0],
        y_label,
        &lines,
    )
}
