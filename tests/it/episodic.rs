//! The episodic loop with components defined outside psearch (as a lab's
//! own would be), registered by typetag and chosen from TOML: a task that
//! turns bad at a given rollout, and a run that must lose nothing.

use psearch::BuildContext;
use psearch::nalgebra::DVector;
use psearch::run::{RunOptions, run_experiment};
use psearch::{
    BuildOptions, Error, Experiment, Outcome, Result, Rewards, Task, TaskConfig, Trajectory,
};
use psearch_test_support::{experiment, temp_dir, toy_experiment};
use serde::{Deserialize, Serialize};

/// Scores like the benchmark (return = mean closeness to zero) until
/// rollout `bad_at`, which reports `value` as a reward.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FlakyConfig {
    bad_at: usize,
    value: f64,
}

#[typetag::serde(name = "test-flaky")]
impl TaskConfig for FlakyConfig {
    fn build(&self, __ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        Ok(Box::new(self.clone()))
    }
}

impl Task for FlakyConfig {
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        let n = trajectory.steps();
        let mut r: Vec<f64> = (0..n)
            .map(|t| (-trajectory.positions[(t, 0)].powi(2)).exp() / n as f64)
            .collect();
        if rollout == self.bad_at {
            r[n / 2] = self.value;
        }
        Ok(Outcome::new(Rewards::Linear(r)))
    }
}

fn config(bad_at: usize, value: &str) -> String {
    toy_experiment(
        "rollouts = 30",
        &format!("type = \"test-flaky\"\nbad_at = {bad_at}\nvalue = {value}"),
    )
}

fn loaded(bad_at: usize, value: &str) -> psearch::config::LoadedExperiment {
    Experiment::parse(
        &config(bad_at, value),
        &[],
        BuildOptions::default(),
        &crate::registry(),
    )
    .unwrap()
}

#[test]
fn a_nan_reward_is_an_error_naming_the_rollout_and_nothing_before_it_is_lost() {
    for value in ["nan", "-0.5", "inf"] {
        let l = loaded(7, value);
        let mut learner = l.experiment.build(&l.context).unwrap();
        let mut err = None;
        while !learner.is_done() {
            if let Err(e) = learner.step() {
                err = Some(e);
                break;
            }
        }
        let e = err.unwrap_or_else(|| panic!("reward {value} was accepted"));
        assert!(
            matches!(e, Error::Reward { rollout: 7, .. }),
            "{value}: {e}"
        );
        assert!(e.to_string().contains("rollout 7"), "{e}");
        assert_eq!(
            learner.rollouts().len(),
            7,
            "{value}: rollouts 0..6 are kept"
        );
        // The loop is intact: the state before the bad rollout.
        assert_eq!(learner.state().ranking.len(), 7);
    }
}

#[test]
fn run_writes_what_was_done_when_a_rollout_fails() {
    let l = loaded(5, "nan");
    let learner = l.experiment.build(&l.context).unwrap();
    let out = temp_dir("episodic", "midway");
    let err = run_experiment(
        &l,
        learner,
        &RunOptions {
            out: out.clone(),
            force: false,
            progress: false,
            sync: None,
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("rollout 5"), "{err}");
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 1 + 5, "{curve}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "failed");
    assert_eq!(summary["rollouts"], 5);
    assert!(summary["error"].as_str().unwrap().contains("rollout 5"));
}

#[test]
fn the_benchmark_loop_follows_its_protocol() {
    // Rollout 0 and the last one are the unexplored mean; all others explored.
    let path = experiment("fig3/correlated-updating.toml");
    let l = Experiment::load(&path, &["rollouts=40".into()], &crate::registry()).unwrap();
    let mut learner = l.experiment.build(&l.context).unwrap();
    let theta0 = learner.theta().clone();
    learner.run(&mut ()).unwrap();
    let r = learner.rollouts();
    assert_eq!(r.len(), 40);
    assert!(!r[0].explored && r[0].theta == theta0);
    assert!(r[1..39].iter().all(|x| x.explored));
    assert!(!r[39].explored);
    // The final evaluation executes the mean that the 38 updates produced.
    assert_eq!(&r[39].theta, learner.theta());
    // Ranking: best first, every rollout once.
    let ranked = learner.best(40);
    assert_eq!(ranked.len(), 40);
    assert!(ranked.windows(2).all(|w| w[0].ret() >= w[1].ret()));
}

#[test]
fn one_seed_one_curve() {
    let path = experiment("fig3/uncorrelated-updating.toml");
    let run_once = |seed: u64| {
        let l = Experiment::load(
            &path,
            &["rollouts=200".into(), format!("seed={seed}")],
            &crate::registry(),
        )
        .unwrap();
        let mut learner = l.experiment.build(&l.context).unwrap();
        learner.run(&mut ()).unwrap().returns
    };
    assert_eq!(run_once(11), run_once(11));
    assert_ne!(run_once(11), run_once(12));
    let _ = DVector::<f64>::zeros(1);
}

// The guide's (cli/src/guide.md) explorer, in substance.
mod shrinking {
    use psearch::{
        AdaptContext, BuildContext, Covariance, Explorer, ExplorerConfig, Result, error::check,
        nalgebra::DVector,
    };
    use serde::{Deserialize, Serialize};

    #[derive(Debug, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Shrinking {
        variance: f64,
        factor: f64,
    }

    #[typetag::serde(name = "shrinking")]
    impl ExplorerConfig for Shrinking {
        fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Explorer>> {
            let policy = ctx.policy()?;
            check::positive("variance", self.variance)?;
            let v = DVector::from_element(policy.n_params(), self.variance);
            let cov = Covariance::diagonal(policy.dims(), policy.kernels(), v)?;
            Ok(Box::new(ShrinkingExplorer {
                cov,
                factor: self.factor,
            }))
        }
    }

    struct ShrinkingExplorer {
        cov: Covariance,
        factor: f64,
    }

    impl Explorer for ShrinkingExplorer {
        fn covariance(&self) -> &Covariance {
            &self.cov
        }
        fn adapt(&mut self, _: &AdaptContext<'_>) -> Result<()> {
            self.cov = self.cov.with_lambda(self.cov.lambda() * self.factor)?;
            Ok(())
        }
    }

    /// A lab crate's one registering call.
    pub fn register(registry: &mut psearch::Registry) {
        registry.explorer::<Shrinking>(
            "shrinking",
            "Sigma shrinks by `factor` after each update",
            "variance = 1.0\nfactor = 0.9",
        );
    }
}

#[test]
fn a_custom_explorer_runs_from_toml_next_to_the_built_in_components() {
    let path = experiment("fig3/uncorrelated-constant.toml");
    let overrides = [
        "rollouts=60".to_string(),
        "explorer.type=\"shrinking\"".to_string(),
        "explorer.factor=0.9".to_string(),
    ];
    let l = Experiment::load(&path, &overrides, &crate::registry()).unwrap();
    let mut learner = l.experiment.build(&l.context).unwrap();
    learner.run(&mut ()).unwrap();
    // One adaptation after each of rollouts 0..58; none after the final evaluation.
    let lambda = learner.explorer().covariance().lambda()[0];
    assert!(
        (lambda - 4000.0 * 0.9f64.powi(59)).abs() < 1e-6 * lambda,
        "{lambda}"
    );
    let e = Experiment::load(
        &path,
        &[
            "explorer.type=\"shrinking\"".to_string(),
            "explorer.factor=0.9".to_string(),
            "explorer.variance=-1".to_string(),
        ],
        &crate::registry(),
    )
    .unwrap()
    .experiment
    .build(&l.context)
    .err()
    .unwrap()
    .to_string();
    assert!(e.starts_with("explorer.variance"), "{e}");
}

#[test]
fn batches_run_in_parallel_and_give_the_same_curve_on_any_thread_count() {
    let path = experiment("fig3/correlated-updating.toml");
    let run_on = |threads: usize| {
        let l = Experiment::load(
            &path,
            &["rollouts=40".into(), "rollouts_per_update=4".into()],
            &crate::registry(),
        )
        .unwrap();
        let mut learner = l.experiment.build(&l.context).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let record = pool.install(|| learner.run(&mut ())).unwrap();
        (
            record.returns,
            learner.state().updates,
            learner.theta().clone(),
        )
    };
    let one = run_on(1);
    assert_eq!(one.0.len(), 40);
    // An update after rollouts 3, 7, ..., 35; rollout 39 ends the budget.
    assert_eq!(one.1, 9);
    assert_eq!(one, run_on(3));
    // Batches of one are the plain loop.
    let l = Experiment::load(&path, &["rollouts=40".into()], &crate::registry()).unwrap();
    let mut plain = l.experiment.build(&l.context).unwrap();
    assert_eq!(plain.run(&mut ()).unwrap().returns.len(), 40);
    assert_eq!(plain.state().updates, 39);
    assert_ne!(plain.record().returns, one.0);
}

#[test]
fn an_update_from_the_unexplored_mean_alone_leaves_eigen_lambda_as_it_was() {
    // After rollout 0 (the initial mean, eps = 0) Eq. (8) would give
    // Lambda = 0 and the clamp would pin it to its floor; it must not move.
    let path = experiment("fig3/correlated-updating.toml");
    let l = Experiment::load(&path, &[], &crate::registry()).unwrap();
    let mut learner = l.experiment.build(&l.context).unwrap();
    let initial = learner.explorer().covariance().lambda().clone();
    learner.step().unwrap();
    assert!(!learner.rollouts()[0].explored);
    assert_eq!(learner.explorer().covariance().lambda(), &initial);
    // The first explored rollout does adapt it.
    learner.step().unwrap();
    assert_ne!(learner.explorer().covariance().lambda(), &initial);
}

/// This file's component types, for the suite's registry.
pub fn register(registry: &mut psearch::Registry) {
    shrinking::register(registry);
    registry.task::<FlakyConfig>(
        "test-flaky",
        "benchmark scoring, one bad reward",
        "bad_at = 1\nvalue = 0.0",
    );
}
