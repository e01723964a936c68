//! Screens an iiwa ball-in-cup config's learning offline: CONFIG's policy,
//! explorer, updater and loop settings, run against
//! [`OfflineVirtualIiwa`] (the task's planner and gate, the virtual arm's
//! servo and camera, in process, not in real time) instead of over the
//! socket, so 10 seeds of 100 rollouts take 1-2 min on 2 cores instead of an hour.
//! Confirm a setting found here with `experiments/iiwa/seeds.sh`.
//!
//! `cargo run --release -p psearch-adapters --features ball-in-cup-camera --example iiwa_offline_learn -- CONFIG FIRST_SEED SEEDS [KEY=VALUE | --unset KEY ...]`
//!
//! Prints one line per seed (first catch, rollouts run, best |d|, explorations
//! drawn again) and the count of seeds that caught, with the 95% interval
//! of that rate; `OFFLINE_TRACE=1` adds every rollout's d and the share of
//! the gate's allowance it used, `OFFLINE_THREADS=N` runs N seeds at a time.
use std::path::Path;

use psearch_adapters::iiwa::sim::virtual_camera::OfflineVirtualIiwa;
use psearch_core::{Experiment, Learner, Task};

/// One seed's learner, its task replaced by the offline arm.
fn learner(config: &Path, seed: u64, overrides: &[String]) -> psearch_core::Result<Learner> {
    let mut overrides = overrides.to_vec();
    overrides.push(format!("seed={seed}"));
    let loaded = Experiment::load(config, &overrides, &registry())?;
    let task = OfflineVirtualIiwa::for_experiment(&loaded)?;
    loaded
        .experiment
        .build_with_task(&loaded.context, Box::new(task))
}

fn d_of(m: &psearch_core::serde_json::Value) -> f64 {
    m["d_mm"].as_f64().unwrap_or(f64::NAN)
}

fn main() -> psearch_core::Result<()> {
    // Keep the component crates' typetag registrations linked.
    std::hint::black_box(psearch_policies::Demonstration::parse as fn(&str) -> _);
    std::hint::black_box(psearch_explorers::smoothness_metric as fn(usize) -> _);
    std::hint::black_box(psearch_updaters::Power::new as fn(_) -> _);
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: iiwa_offline_learn CONFIG FIRST_SEED SEEDS [KEY=VALUE | --unset KEY ...]";
    let (Some(config), Some(first), Some(n)) = (args.get(1), args.get(2), args.get(3)) else {
        return Err(psearch_core::Error::Config(usage.into()));
    };
    let parse = |s: &str| {
        s.parse::<u64>()
            .map_err(|_| psearch_core::Error::Config(format!("{usage}: {s} is not a count")))
    };
    let (first, n) = (parse(first)?, parse(n)?);
    // KEY=VALUE as `psearch run --set`, `--unset KEY` as `psearch run --unset`.
    let mut overrides = Vec::new();
    let mut rest = args[4..].iter();
    while let Some(a) = rest.next() {
        match (a.as_str(), rest.clone().next()) {
            ("--unset", Some(key)) => {
                overrides.insert(0, psearch_core::config::unset(key));
                rest.next();
            }
            _ => overrides.push(a.clone()),
        }
    }
    let overrides = &overrides;
    let trace = std::env::var("OFFLINE_TRACE").is_ok_and(|v| v == "1");
    let seeds: Vec<u64> = (first..first + n).collect();
    // OFFLINE_THREADS=N: N seeds at a time (default: one per core).
    let threads = std::env::var("OFFLINE_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let results: Vec<(u64, psearch_core::Result<String>)> = std::thread::scope(|scope| {
        let chunks: Vec<_> = seeds
            .chunks(seeds.len().div_ceil(threads).max(1))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&seed| (seed, run_seed(Path::new(config), seed, overrides, trace)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        chunks
            .into_iter()
            .flat_map(|h| h.join().expect("a seed's thread panicked"))
            .collect()
    });
    let mut caught = 0;
    for (seed, r) in results {
        let line = r?;
        caught += line.contains("first catch at") as usize;
        println!("seed {seed}: {line}");
    }
    let (lo, hi) = wilson_95(caught, n as usize);
    println!(
        "{caught} of {n} seeds caught (95% interval of the rate: {:.0}-{:.0}%)",
        lo * 100.0,
        hi * 100.0
    );
    Ok(())
}

/// The Wilson score interval (95%) of a success rate from `k` of `n`: how
/// far apart two screens' counts must be before they say different things
/// (26 of 30: 70-95%).
fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z2) = (k as f64, n as f64, 1.96f64 * 1.96);
    let p = k / n;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = (z2 * (p * (1.0 - p) / n + z2 / (4.0 * n * n))).sqrt() / (1.0 + z2 / n);
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

fn run_seed(
    config: &Path,
    seed: u64,
    overrides: &[String],
    trace: bool,
) -> psearch_core::Result<String> {
    let mut l = learner(config, seed, overrides)?;
    l.run(&mut ())?;
    let rollouts = l.rollouts();
    let first = rollouts.iter().find(|r| r.success == Some(true));
    let best = rollouts
        .iter()
        .map(|r| d_of(&r.measurement).abs())
        .fold(f64::INFINITY, f64::min);
    let mut line = match first {
        Some(r) => format!("first catch at {}", r.index),
        None => "no catch".to_string(),
    };
    line += &format!(
        ", {} rollouts, {} caught, best |d| {best:.1} mm, {} redrawn",
        rollouts.len(),
        rollouts.iter().filter(|r| r.success == Some(true)).count(),
        l.state().redrawn_explorations()
    );
    if trace {
        // What the initial mean uses of the gate, as the loop measures it.
        let loaded = Experiment::load(config, overrides, &registry())?;
        let policy = loaded.experiment.build_policy(&loaded.context)?;
        let task = OfflineVirtualIiwa::for_experiment(&loaded)?;
        let usage = task.limit_usage(&policy.rollout(&policy.initial_theta())?)?;
        line += &format!(
            "\n  the initial mean uses {:.3} of the gate",
            usage.unwrap_or(f64::NAN)
        );
        let ds: Vec<String> = rollouts
            .iter()
            .map(|r| format!("{:.0}", d_of(&r.measurement)))
            .collect();
        line += &format!("\n  d: {}", ds.join(" "));
        let mut usages = Vec::new();
        for r in rollouts {
            let u = task.limit_usage(&policy.rollout(&r.theta)?)?;
            usages.push(format!("{:.2}", u.unwrap_or(f64::NAN)));
        }
        line += &format!("\n  usage: {}", usages.join(" "));
    }
    Ok(line)
}

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
        .with(psearch_adapters::register)
}
