//! Benchmarks of the trajectory-fitting benchmark (Fig. 3): one rollout, one
//! PoWER update, one whole 1200-update run, and that run as `psearch run`
//! does it (journal, curve.csv, summary.json, curve.svg on disk) under each
//! journal sync policy.
//!
//! cargo bench --bench fig3

use psearch::run::{RunOptions, run_experiment};
use psearch::{BuildContext, LoopSettings, SyncPolicy};
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use psearch::nalgebra::DVector;
use psearch::updaters::Power;
use psearch::updaters::power::WeightForm;
use psearch::{Experiment, UpdateContext, Updater, rollout_rng};

fn config(name: &str) -> psearch::config::LoadedExperiment {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/fig3")
        .join(name);
    Experiment::load(&path, &[], &psearch::registry()).expect("shipped config loads")
}

fn benches(c: &mut Criterion) {
    let loaded = config("correlated-updating.toml");
    let exp = &loaded.experiment;

    let policy = exp.build_policy(&loaded.context).unwrap();
    let mut task = exp
        .task
        .build(
            &BuildContext::new(&loaded.context, &LoopSettings::DEFAULT)
                .with_policy(policy.as_ref()),
        )
        .unwrap();
    let mut traj = policy.new_trajectory();
    let theta = DVector::from_fn(10, |i, _| 50.0 * (i as f64).sin());
    c.bench_function("fig3/one rollout (primitive + reward)", |b| {
        b.iter(|| {
            policy.rollout_into(&theta, &mut traj).unwrap();
            task.execute(&traj, 1).unwrap()
        })
    });

    // A learner part-way through a run, to time one update on its rollouts.
    let mut learner = exp.build(&loaded.context).unwrap();
    for _ in 0..200 {
        learner.step().unwrap();
    }
    let cov = learner.explorer().covariance().clone();
    let mut power = Power::new(WeightForm::Auto);
    c.bench_function("fig3/one PoWER update (best 10, full W_t)", |b| {
        b.iter(|| {
            let reused = learner.best(10);
            power
                .update(&UpdateContext {
                    theta: learner.theta(),
                    reused: &reused,
                    covariance: &cov,
                    basis: learner.policy().basis(),
                    generation: &[],
                })
                .unwrap()
        })
    });

    let outcome = {
        let p = exp.build_policy(&loaded.context).unwrap();
        let mut t = exp
            .task
            .build(
                &BuildContext::new(&loaded.context, &LoopSettings::DEFAULT).with_policy(p.as_ref()),
            )
            .unwrap();
        t.execute(&p.rollout(&theta).unwrap(), 1).unwrap()
    };
    c.bench_function(
        "fig3/record one rollout (log Q_t + PoWER Gram, full W_t)",
        |b| {
            b.iter(|| {
                let r = psearch::Rollout::new(
                    1,
                    theta.clone(),
                    true,
                    outcome.clone(),
                    201,
                    cov.clone(),
                )
                .unwrap();
                power.prepare(&r, learner.policy().basis()).unwrap()
            })
        },
    );

    let mut eps = DVector::zeros(10);
    c.bench_function("fig3/one correlated sample", |b| {
        b.iter(|| {
            let mut rng = rollout_rng(0, 7);
            cov.sample(&mut rng, &mut eps);
        })
    });

    let mut group = c.benchmark_group("fig3/whole run (1201 rollouts)");
    group.sample_size(20);
    for name in ["correlated-updating.toml", "uncorrelated-updating.toml"] {
        let loaded = config(name);
        group.bench_function(name.trim_end_matches(".toml"), |b| {
            b.iter(|| {
                let mut l = loaded.experiment.build(&loaded.context).unwrap();
                l.run(&mut ()).unwrap()
            })
        });
    }
    group.finish();

    // The same run as a sweep job (in memory) and as `psearch run` writes
    // it (in target/, on the same disk as the build).
    let mut group = c.benchmark_group("fig3/run files (1201 rollouts)");
    group.sample_size(10);
    let loaded = config("correlated-updating.toml");
    group.bench_function("sweep job (no files)", |b| {
        b.iter(|| {
            let mut l = loaded.experiment.build(&loaded.context).unwrap();
            l.run(&mut ()).unwrap()
        })
    });
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench-run");
    for (label, sync) in [
        ("psearch run, batched journal", SyncPolicy::BATCHED),
        (
            "psearch run, journal synced every rollout",
            SyncPolicy::EveryRecord,
        ),
    ] {
        group.bench_function(label, |b| {
            b.iter(|| {
                let l = loaded.experiment.build(&loaded.context).unwrap();
                let opts = RunOptions {
                    out: out.clone(),
                    force: true,
                    progress: false,
                    sync: Some(sync),
                };
                run_experiment(&loaded, l, &opts).unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(fig3, benches);
criterion_main!(fig3);
