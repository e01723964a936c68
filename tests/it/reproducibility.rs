//! The whole loop is a function of its seed: the same seed gives
//! bit-identical runs, another seed another run.

use psearch::Experiment;
use psearch_test_support::{bits, experiment};

/// The whole loop: the same seed gives bit-identical runs, another seed a
/// different one.
#[test]
fn runs_are_reproducible_from_the_seed() {
    let path = experiment("fig3/correlated-updating.toml");
    let run = |seed: u64| {
        let loaded = Experiment::load(
            &path,
            &["rollouts=40".into(), format!("seed={seed}")],
            &crate::registry(),
        )
        .unwrap();
        let mut learner = loaded.experiment.build(&loaded.context).unwrap();
        let record = learner.run(&mut ()).unwrap();
        let returns: Vec<u64> = record.returns.iter().map(|r| r.to_bits()).collect();
        (
            returns,
            bits(&record.final_theta),
            learner
                .rollouts()
                .iter()
                .map(|r| bits(&r.theta))
                .collect::<Vec<_>>(),
        )
    };
    let a = run(3);
    let b = run(3);
    assert_eq!(a, b, "same seed, different runs");
    let c = run(4);
    assert_ne!(a.0[1..], c.0[1..], "another seed gave the same returns");
    assert_eq!(
        a.0[0], c.0[0],
        "rollout 0 is the initial mean, whatever the seed"
    );
}
