//! Ball-in-cup throughput: one rollout = the 17-kernel DMP integrated for
//! 3.5 s (350 samples) + the simulation (3.5 s movement + 0.5 s settle at
//! 1 kHz) + scoring. `cargo bench -p psearch-tasks --bench ball_in_cup`;
//! criterion reports rollouts per second ("elem/s").

use psearch_core::{BuildContext, LoopSettings};
use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use psearch_core::{Experiment, nalgebra::DVector};
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

fn rollouts(c: &mut Criterion) {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/fig7/eigen-lambda-far.toml");
    let loaded = Experiment::load(&path, &[], &registry()).expect("the fig7 config loads");
    let policy = loaded
        .experiment
        .build_policy(&loaded.context)
        .expect("the DMP builds");
    let mut task = loaded
        .experiment
        .task
        .build(
            &BuildContext::new(&loaded.context, &LoopSettings::DEFAULT)
                .with_policy(policy.as_ref()),
        )
        .expect("the task builds");
    let theta0 = policy.initial_theta();
    // A few fixed, smooth perturbations, so the benchmark is not one path.
    let thetas: Vec<DVector<f64>> = (0..8)
        .map(|i| {
            theta0.map_with_location(|r, _, w| w * (1.0 + 0.01 * ((r * 7 + i * 3) as f64).sin()))
        })
        .collect();
    let mut traj = policy.new_trajectory();
    let mut group = c.benchmark_group("ball-in-cup");
    group.throughput(Throughput::Elements(1));
    let mut i = 0;
    group.bench_function("dmp + simulation + score", |b| {
        b.iter(|| {
            i = (i + 1) % thetas.len();
            policy.rollout_into(&thetas[i], &mut traj).expect("rollout");
            task.execute(&traj, i).expect("execute")
        })
    });
    let sim = BallInCup::new(&BallInCupConfig::default()).expect("defaults are valid");
    policy.rollout_into(&theta0, &mut traj).expect("rollout");
    group.bench_function("simulation only", |b| {
        b.iter(|| sim.simulator().simulate(&traj).expect("simulate"))
    });
    group.bench_function("dmp only", |b| {
        b.iter(|| policy.rollout_into(&theta0, &mut traj).expect("rollout"))
    });
    group.finish();
}

criterion_group!(benches, rollouts);
criterion_main!(benches);

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
}
