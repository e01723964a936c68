//! Reproduces a PoWER divergence seen on the virtual iiwa (for the core's
//! owner): with the ball-in-cup DMP (17 kernels, 3.5 s) and eigen-Lambda
//! exploration, a single log-reward at sample `idx` (t_c) and zero reward
//! elsewhere, theta explodes (|theta| ~ 1e148) after the first updates when
//! t_c is before the end (the kernels active only after t_c get no weight, so
//! sum_t W_t Q_t is numerically singular); with idx = 349 (the last sample)
//! it stays put. The iiwa gate then refuses every later rollout (the path
//! goes to ~100 m after t_c).
//!
//! `cargo run -p psearch-adapters --example power_tc_repro -- 199`
use psearch_core::BuildContext;
use psearch_core::config::Experiment;
use psearch_core::{BuildOptions, Outcome, Rewards, Task, TaskConfig, Trajectory};
use serde::{Deserialize, Serialize};

#[derive(Debug, Serialize, Deserialize)]
struct AtTc {
    idx: usize,
}
struct AtTcTask {
    idx: usize,
}
impl Task for AtTcTask {
    fn execute(&mut self, t: &Trajectory, _r: usize) -> psearch_core::Result<Outcome> {
        let mut v = vec![f64::NEG_INFINITY; t.steps()];
        let d = 1000.0 * (t.positions[(self.idx, 0)] - 0.55);
        v[self.idx] = -0.01 * d * d;
        Ok(Outcome::new(Rewards::Log(v)))
    }
}
#[typetag::serde(name = "at-tc-repro")]
impl TaskConfig for AtTc {
    fn build(&self, _ctx: &BuildContext<'_>) -> psearch_core::Result<Box<dyn Task>> {
        Ok(Box::new(AtTcTask { idx: self.idx }))
    }
}
fn main() {
    std::hint::black_box(psearch_policies::Demonstration::parse as fn(&str) -> _);
    std::hint::black_box(psearch_explorers::smoothness_metric as fn(usize) -> _);
    std::hint::black_box(psearch_updaters::Power::new as fn(_) -> _);
    let idx: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(199);
    let text = std::fs::read_to_string("experiments/iiwa/ball-in-cup-virtual.toml").unwrap();
    let i = text.find("[task]").unwrap();
    let text = format!(
        "{}[task]\ntype = \"at-tc-repro\"\nidx = {idx}\n",
        &text[..i]
    );
    let loaded = Experiment::parse(
        &text,
        &["rollouts=8".into()],
        BuildOptions {
            base_dir: "experiments/iiwa".into(),
            ..Default::default()
        },
        &registry(),
    )
    .unwrap();
    let mut l = loaded.experiment.build(&loaded.context).unwrap();
    l.run(&mut psearch_core::on_rollout(|r| {
        println!(
            "rollout {} |theta| = {:.4e} log return {:.3}",
            r.index,
            r.theta.norm(),
            r.log_return()
        )
    }))
    .unwrap();
}

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
        .with(psearch_adapters::register)
}
