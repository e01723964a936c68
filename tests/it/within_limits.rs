//! The loop's `explore_within_limits` (rejection sampling of the
//! exploration against the task's limits) and `mean_within_limits` (an
//! update's step shortened along its own direction), on a task outside
//! psearch whose limit is a bound on the position, so every check here is
//! computed from the trajectory by the test itself.

use psearch::journal::{Record, replay};
use psearch::nalgebra::DVector;
use psearch::{
    BuildContext, BuildOptions, Error, Experiment, Learner, Outcome, Result, Rewards, Task,
    TaskConfig, Trajectory,
};
use psearch_test_support::toy_experiment;
use serde::{Deserialize, Serialize};

/// Rewards closeness to `target` at every sample; the robot's limit is
/// `|y| <= bound` (the usage is max_t |y_t| / bound).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReachConfig {
    target: f64,
    bound: f64,
}

#[typetag::serde(name = "test-bounded-reach")]
impl TaskConfig for ReachConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        Ok(Box::new(self.clone()))
    }
}

fn peak(trajectory: &Trajectory) -> f64 {
    trajectory.positions.column(0).amax()
}

impl Task for ReachConfig {
    fn execute(&mut self, trajectory: &Trajectory, _rollout: usize) -> Result<Outcome> {
        let n = trajectory.steps();
        let r = (0..n)
            .map(|t| (-(trajectory.positions[(t, 0)] - self.target).powi(2)).exp() / n as f64)
            .collect();
        Ok(Outcome::new(Rewards::Linear(r)))
    }
    fn limit_usage(&self, trajectory: &Trajectory) -> Result<Option<f64>> {
        Ok(Some(peak(trajectory) / self.bound))
    }
    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(self.clone()))
    }
}

/// An Ijspeert primitive from 0 to 1 (its trajectory is affine in theta)
/// pulled towards y = 2 while its limit is |y| <= `bound`.
fn learner(bound: f64, settings: &str) -> Learner {
    let text = toy_experiment(
        &format!("rollouts = 60\nevaluate_initial = false\n{settings}"),
        &format!("type = \"test-bounded-reach\"\ntarget = 2.0\nbound = {bound}"),
    );
    let loaded =
        Experiment::parse(&text, &[], BuildOptions::default(), &crate::registry()).unwrap();
    loaded.experiment.build(&loaded.context).unwrap()
}

fn usage(learner: &Learner, theta: &DVector<f64>, bound: f64) -> f64 {
    peak(&learner.policy().rollout(theta).unwrap()) / bound
}

/// Every explored rollout (theta, and the usage of its trajectory).
fn explored(learner: &mut Learner, bound: f64) -> Vec<(DVector<f64>, f64)> {
    let mut out = Vec::new();
    while !learner.is_done() {
        let r = learner.step().unwrap().clone();
        if r.explored {
            let u = usage(learner, &r.theta, bound);
            out.push((r.theta, u));
        }
    }
    out
}

#[test]
fn explorations_within_the_limits_are_the_only_ones_executed_when_asked() {
    let bound = 1.5;
    let free = explored(&mut learner(bound, ""), bound);
    let over = free.iter().filter(|(_, u)| *u > 1.0).count();
    assert!(
        over > 10,
        "the test needs a run that explores past the limit: {over} of 60"
    );

    let mut within = learner(bound, "explore_within_limits = 1.0");
    let kept = explored(&mut within, bound);
    assert_eq!(kept.len(), 60);
    for (k, (_, u)) in kept.iter().enumerate() {
        assert!(*u <= 1.0, "rollout {k} uses {u} of the limit");
    }
    let record = within.record();
    assert!(record.redrawn_explorations > 0);
    assert!(record.redrawn_explorations <= 60);
    // Rejection sampling from the rollout's own stream: the same seed
    // proposes the same rollouts again, and rollout 0 (whose first draw is
    // within) is the draw the unrestricted run took.
    let again = explored(&mut learner(bound, "explore_within_limits = 1.0"), bound);
    assert!(kept.iter().zip(&again).all(|(a, b)| a.0 == b.0));
    if free[0].1 <= 1.0 {
        assert_eq!(free[0].0, kept[0].0);
    }
}

#[test]
fn the_journal_keeps_each_rollouts_draws_so_a_rescore_counts_the_redrawn_as_the_run_did() {
    let bound = 1.5;
    let mut run = learner(bound, "explore_within_limits = 1.0");
    while !run.is_done() {
        run.step().unwrap();
    }
    let redrawn = run.record().redrawn_explorations;
    assert!(redrawn > 0, "the test needs explorations drawn again");
    // The run's rollout records as the journal writes and reads them.
    let records: Vec<Record> = run
        .rollouts()
        .iter()
        .map(|r| {
            serde_json::from_str(&serde_json::to_string(&Record::rollout(r)).unwrap()).unwrap()
        })
        .collect();
    let journaled = records
        .iter()
        .filter(|r| matches!(r, Record::Rollout { draws, .. } if *draws > 1))
        .count();
    assert_eq!(journaled, redrawn);
    // A rescore replays the executed rollouts (here with their own rewards).
    let rewards: Vec<Rewards> = run.rollouts().iter().map(|r| r.rewards.clone()).collect();
    let mut same = |_: &serde_json::Value, k: usize| Ok(Outcome::new(rewards[k].clone()));
    let mut replayed = learner(bound, "explore_within_limits = 1.0");
    replay(&mut replayed, &records, Some(&mut same)).unwrap();
    assert_eq!(replayed.record().redrawn_explorations, redrawn);
    assert_eq!(replayed.theta(), run.theta());
}

#[test]
fn a_step_past_the_limits_is_shortened_along_itself_onto_them() {
    let (bound, share) = (1.5, 0.8);
    let mut free = learner(bound, "");
    let mut held = learner(bound, &format!("mean_within_limits = {share}"));
    let mut shortened = 0;
    while !held.is_done() {
        let before = held.theta().clone();
        let same_state = free.theta() == &before;
        free.step().unwrap();
        held.step().unwrap();
        let u = usage(&held, held.theta(), bound);
        assert!(u <= share + 1e-9, "the mean uses {u} of the limit");
        if same_state && free.theta() != held.theta() {
            // The first shortened step: from the same state as the run
            // without the setting, along the same direction, onto the
            // boundary (the usage is convex along it).
            shortened += 1;
            let full = free.theta() - &before;
            let taken = held.theta() - &before;
            let cos = full.dot(&taken) / (full.norm() * taken.norm());
            assert!((cos - 1.0).abs() < 1e-9, "direction changed: cos {cos}");
            assert!(taken.norm() < full.norm());
            assert!((u - share).abs() < 1e-6, "stopped at {u}, not at {share}");
            assert!(usage(&free, free.theta(), bound) > share);
        }
    }
    assert_eq!(shortened, 1, "the two runs part at exactly one update");
    assert!(held.record().shortened_updates >= 1);
}

#[test]
fn a_mean_over_the_limits_may_only_come_back() {
    // The initial mean (0 to 1) already uses 1 / 0.9 of this limit.
    let bound = 0.9;
    let mut held = learner(bound, "mean_within_limits = 0.5");
    let mut last = usage(&held, held.theta(), bound);
    assert!(last > 1.0);
    while !held.is_done() {
        held.step().unwrap();
        let u = usage(&held, held.theta(), bound);
        assert!(u <= last + 1e-9, "the mean went from {last} to {u}");
        last = u;
    }
}

#[test]
fn a_task_without_limits_is_a_config_error_naming_the_key() {
    for key in ["mean_within_limits", "explore_within_limits"] {
        let loaded = Experiment::load(
            &psearch_test_support::experiment("fig3/correlated-updating.toml"),
            &[format!("{key}=0.9")],
            &crate::registry(),
        )
        .unwrap();
        match loaded.experiment.build(&loaded.context) {
            Err(e @ Error::Config(_)) => assert!(e.to_string().contains("mean_within_limits")),
            Err(e) => panic!("{key}: not a config error: {e}"),
            Ok(_) => panic!("{key}: built a run that cannot keep it"),
        }
    }
}

#[test]
fn a_share_that_is_not_positive_is_refused() {
    for bad in ["0.0", "-1.0", "nan"] {
        let loaded = Experiment::load(
            &psearch_test_support::experiment("fig7/eigen-lambda-far.toml"),
            &[format!("explore_within_limits={bad}")],
            &crate::registry(),
        );
        let err = match loaded {
            Ok(l) => l.experiment.build(&l.context).err(),
            Err(e) => Some(e),
        };
        let err = err.unwrap_or_else(|| panic!("{bad} accepted")).to_string();
        assert!(err.contains("explore_within_limits"), "{err}");
    }
}

/// The measured case (issue: learned movements a real arm can execute):
/// the shipped Fig. 7 eigen-Lambda config from -80 mm at beta_0 = 2e-4,
/// seed 17, learns a catch that commands more than the robot model's
/// 12 m/s^2. Without the limits in the loop some of its rollouts are
/// executed at the limits; with the shipped settings none is, it still
/// catches, and its final mean keeps 10% of each limit in reserve.
#[test]
fn the_measured_ball_in_cup_seed_no_longer_runs_into_the_robots_limits() {
    let path = psearch_test_support::experiment("fig7/eigen-lambda-short.toml");
    let run = |extra: &[String]| {
        let mut overrides = vec!["seed=17".to_string(), "explorer.beta_0=2e-4".to_string()];
        overrides.extend_from_slice(extra);
        let loaded = Experiment::load(&path, &overrides, &crate::registry()).unwrap();
        let mut learner = loaded.experiment.build(&loaded.context).unwrap();
        learner.run(&mut ()).unwrap()
    };
    let without = [
        psearch::config::unset("explore_within_limits"),
        psearch::config::unset("mean_within_limits"),
    ];
    let free = run(&without);
    let hits = free.limits_hit.iter().filter(|h| **h == Some(true)).count();
    assert!(
        hits > 0,
        "the case no longer reproduces: no rollout hit the limits"
    );

    let held = run(&[]);
    let fin = held.final_kinematics.unwrap();
    let hits = held.limits_hit.iter().filter(|h| **h == Some(true)).count();
    assert_eq!(hits, 0, "{hits} rollouts hit the limits");
    assert_eq!(held.stop, Some(psearch::StopReason::Success));
    assert!(held.redrawn_explorations > 0);
    // The robot model's defaults: 1.7 m/s, 12 m/s^2.
    assert!(fin.peak_speed <= 0.9 * 1.7 + 1e-6, "{fin:?}");
    assert!(fin.peak_acceleration <= 0.9 * 12.0 + 1e-6, "{fin:?}");
}

/// This file's component types, for the suite's registry.
pub fn register(registry: &mut psearch::Registry) {
    registry.task::<ReachConfig>(
        "test-bounded-reach",
        "reach a target within a bound",
        "target = 0.5\nbound = 1.0",
    );
}
