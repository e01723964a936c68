//! CMA-ES from a config: the population defaults to 4 + floor(3 ln n) when
//! `rollouts_per_update` is unset, an explicit value wins, every other
//! config keeps one rollout per update, and a generation is one batch.

use psearch::{BuildOptions, Experiment};
use psearch_test_support::experiment;

fn batch(relative: &str, sets: &[&str]) -> usize {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let loaded = Experiment::load(&experiment(relative), &sets, &crate::registry()).unwrap();
    let learner = loaded.experiment.build(&loaded.context).unwrap();
    learner.settings().rollouts_per_update
}

#[test]
fn an_unset_rollouts_per_update_is_the_evolution_strategys_population() {
    // n = 10 (Fig. 3) and n = 34 (ball-in-cup: 2 x 17 kernels).
    assert_eq!(batch("cma-es/fig3-cma-es-cma-es.toml", &[]), 10);
    assert_eq!(batch("cma-es/fig7-far-cma-es-cma-es.toml", &[]), 14);
    // Either component's preference: the cma-es explorer under PoWER, the
    // cma-es updater over eigen-Lambda.
    assert_eq!(batch("cma-es/fig3-power-cma-es.toml", &[]), 10);
    assert_eq!(batch("cma-es/fig7-short-cma-es-eigen-lambda.toml", &[]), 14);
    assert_eq!(
        batch(
            "cma-es/fig3-cma-es-cma-es.toml",
            &["rollouts_per_update=20"]
        ),
        20
    );
    assert_eq!(batch("fig3/correlated-updating.toml", &[]), 1);
    assert_eq!(batch("fig7/eigen-lambda-far.toml", &[]), 1);
}

#[test]
fn a_generation_of_one_sample_is_refused_by_name() {
    let sets = vec![
        "rollouts_per_update=1".to_string(),
        "rollouts=20".to_string(),
    ];
    let loaded = Experiment::load(
        &experiment("cma-es/fig3-cma-es-cma-es.toml"),
        &sets,
        &crate::registry(),
    )
    .unwrap();
    let e = loaded
        .experiment
        .validate(&loaded.context)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("rollouts_per_update") && e.contains("at least 2"),
        "{e}"
    );
    let mut learner = loaded
        .experiment
        .build(&BuildOptions {
            base_dir: loaded.context.base_dir.clone(),
            ..Default::default()
        })
        .unwrap();
    let e = learner.run(&mut ()).unwrap_err().to_string();
    assert!(e.contains("at least 2 samples per generation"), "{e}");
}

#[test]
fn cma_es_learns_fig3_and_its_runs_repeat_exactly() {
    let sets = vec!["rollouts=201".to_string()];
    let run = || {
        let loaded = Experiment::load(
            &experiment("cma-es/fig3-cma-es-cma-es.toml"),
            &sets,
            &crate::registry(),
        )
        .unwrap();
        let mut learner = loaded.experiment.build(&loaded.context).unwrap();
        learner.run(&mut ()).unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    // 20 generations of 10 from the zero weights (return 0.5918): the final
    // mean is well past it.
    let last = *a.returns.last().unwrap();
    assert!(last > 0.9, "{last}");
}
