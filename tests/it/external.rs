//! Rollouts executed outside psearch (ask/tell) and replays with new
//! rewards (rescore).

use psearch::BuildContext;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use psearch::run::{RunOptions, run_experiment};
use psearch::{BuildOptions, Experiment, Outcome, Result, Rewards, Task, TaskConfig, Trajectory};
use psearch_test_support::{fig3, stderr, temp_dir, toy_experiment};
use serde::{Deserialize, Serialize};

fn psearch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    temp_dir("external", name)
}

/// The benchmark's reward, computed here from next.json the way a lab's
/// own software would: r_i = exp(-(sin(i/23) - x_i)^2) * (1/N).
fn score_next(dir: &Path) -> (usize, Vec<f64>) {
    let next: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("next.json")).unwrap()).unwrap();
    let positions = next["positions"].as_array().unwrap();
    let n = positions.len() as f64;
    let rewards = positions
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let x = row[0].as_f64().unwrap();
            (-((((i + 1) as f64) / 23.0).sin() - x).powi(2)).exp() * (1.0 / n)
        })
        .collect();
    (next["index"].as_u64().unwrap() as usize, rewards)
}

fn tell(dir: &Path, body: &serde_json::Value) -> Output {
    let file = dir.with_extension("result.json");
    std::fs::write(&file, body.to_string()).unwrap();
    psearch(&["tell", dir.to_str().unwrap(), file.to_str().unwrap()])
}

#[test]
fn ask_tell_reproduces_the_in_process_run() {
    let rollouts = "rollouts=40";
    let reference = tmp("ask-reference");
    assert!(
        psearch(&[
            "run",
            &fig3("correlated-updating.toml"),
            "--out",
            reference.to_str().unwrap(),
            "--set",
            rollouts
        ])
        .status
        .success()
    );

    let dir = tmp("ask");
    let o = psearch(&[
        "ask",
        dir.to_str().unwrap(),
        "--config",
        &fig3("correlated-updating.toml"),
        "--set",
        rollouts,
        "--set",
        "task={type=\"external\"}",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Asking again (a process that stopped before telling) gives the same rollout.
    let first = std::fs::read_to_string(dir.join("next.json")).unwrap();
    assert!(psearch(&["ask", dir.to_str().unwrap()]).status.success());
    assert_eq!(
        first,
        std::fs::read_to_string(dir.join("next.json")).unwrap()
    );
    assert!(
        std::fs::read_to_string(dir.join("next.csv"))
            .unwrap()
            .starts_with("t,x0,v0,a0\n")
    );
    // Misuse before anything is told.
    let o = tell(&dir, &serde_json::json!({"index": 3, "rewards": [0.0]}));
    assert!(
        !o.status.success() && stderr(&o).contains("has not been asked"),
        "{}",
        stderr(&o)
    );
    let o = tell(
        &dir,
        &serde_json::json!({"index": 0, "rewards": [0.5], "log_rewards": [0.0]}),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("exactly one"),
        "{}",
        stderr(&o)
    );
    let o = tell(
        &dir,
        &serde_json::json!({"index": 0, "rewards": [0.5, 0.5]}),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("rollout 0"),
        "{}",
        stderr(&o)
    );
    let o = tell(
        &dir,
        &serde_json::json!({"index": 0, "measurement": {"d": 1.0}}),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("cannot score"),
        "{}",
        stderr(&o)
    );

    for k in 0..40 {
        let (index, rewards) = score_next(&dir);
        assert_eq!(index, k);
        let o = tell(
            &dir,
            &serde_json::json!({"index": index, "rewards": rewards}),
        );
        assert!(o.status.success(), "rollout {k}: {}", stderr(&o));
        if k == 5 {
            let o = tell(&dir, &serde_json::json!({"index": 5, "rewards": rewards}));
            assert!(
                !o.status.success() && stderr(&o).contains("already told"),
                "{}",
                stderr(&o)
            );
        }
    }
    assert!(!dir.join("next.json").exists(), "the run has ended");
    let curve = std::fs::read_to_string(dir.join("curve.csv")).unwrap();
    assert_eq!(
        curve,
        std::fs::read_to_string(reference.join("curve.csv")).unwrap()
    );
    let o = tell(&dir, &serde_json::json!({"index": 40, "rewards": [0.0]}));
    assert!(!o.status.success() && stderr(&o).contains("ended"));
    // Executing an external run in-process is a clear error.
    let o = psearch(&["resume", dir.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "a finished run resumes to its end: {}",
        stderr(&o)
    );
}

static EXECUTED: AtomicUsize = AtomicUsize::new(0);

/// A task whose reward comes from a raw measurement d (as ball-in-cup's
/// does): r = exp(-alpha d^2) at the last sample, d = the final position's
/// distance to 0.7.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Measured {
    alpha: f64,
}

#[typetag::serde(name = "test-measured")]
impl TaskConfig for Measured {
    fn build(&self, _: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        Ok(Box::new(self.clone()))
    }
}

impl Task for Measured {
    fn execute(&mut self, trajectory: &Trajectory, _rollout: usize) -> Result<Outcome> {
        EXECUTED.fetch_add(1, Ordering::SeqCst);
        let d = trajectory.positions[(trajectory.steps() - 1, 0)] - 0.7;
        self.score(&serde_json::json!({ "d": d }), trajectory.steps())
    }

    fn score(&self, m: &serde_json::Value, steps: usize) -> Result<Outcome> {
        let d = m["d"]
            .as_f64()
            .ok_or_else(|| psearch::Error::Task("measurement without d".into()))?;
        let mut log_r = vec![f64::NEG_INFINITY; steps];
        log_r[steps - 1] = -self.alpha * d * d;
        Ok(Outcome {
            rewards: Rewards::Log(log_r),
            success: None,
            measurement: m.clone(),
        })
    }
}

#[test]
fn rescore_recomputes_rewards_from_measurements_without_executing() {
    let config = &toy_experiment("rollouts = 25", "type = \"test-measured\"\nalpha = 1.0");
    let dir = tmp("rescore-run");
    let l = Experiment::parse(config, &[], BuildOptions::default(), &crate::registry()).unwrap();
    let learner = l.experiment.build(&l.context).unwrap();
    run_experiment(
        &l,
        learner,
        &RunOptions {
            out: dir.clone(),
            force: false,
            progress: false,
            sync: None,
        },
    )
    .unwrap();
    let executed = EXECUTED.load(Ordering::SeqCst);

    let task_file = tmp("rescore-task.toml");
    std::fs::write(
        &task_file,
        "[task]\ntype = \"test-measured\"\nalpha = 4.0\n",
    )
    .unwrap();
    let out = tmp("rescored");
    let s = psearch::external::rescore(&dir, &task_file, &out, &crate::registry()).unwrap();
    assert_eq!(
        EXECUTED.load(Ordering::SeqCst),
        executed,
        "rescore executed a rollout"
    );
    assert_eq!(s.rollouts, 25);
    // Rollout 0 is the same trajectory under both: its return is exp(-4 d^2) = (exp(-d^2))^4.
    let first = |p: &Path| -> f64 {
        let c = std::fs::read_to_string(p.join("curve.csv")).unwrap();
        c.lines()
            .nth(1)
            .unwrap()
            .split(',')
            .nth(1)
            .unwrap()
            .parse()
            .unwrap()
    };
    let (old, new) = (first(&dir), first(&out));
    assert!(
        (new - old.powi(4)).abs() <= 1e-12 * old.powi(4).max(1e-300),
        "{new} vs {old}^4"
    );
    // The replayed updates moved the mean differently.
    let theta = |p: &Path| -> serde_json::Value {
        serde_json::from_str::<serde_json::Value>(
            &std::fs::read_to_string(p.join("summary.json")).unwrap(),
        )
        .unwrap()["final_theta"]
            .clone()
    };
    assert_ne!(theta(&dir), theta(&out));
    // With the same alpha, the replay is the run itself.
    std::fs::write(
        &task_file,
        "[task]\ntype = \"test-measured\"\nalpha = 1.0\n",
    )
    .unwrap();
    let same = tmp("rescored-same");
    psearch::external::rescore(&dir, &task_file, &same, &crate::registry()).unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("curve.csv")).unwrap(),
        std::fs::read_to_string(same.join("curve.csv")).unwrap()
    );
    assert_eq!(theta(&dir), theta(&same));
    // A task file without [task] is named.
    std::fs::write(&task_file, "[policy]\n").unwrap();
    let e = psearch::external::rescore(&dir, &task_file, &tmp("rescored-bad"), &crate::registry())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no [task]"), "{e}");
}

/// This file's component types, for the suite's registry.
pub fn register(registry: &mut psearch::Registry) {
    registry.task::<Measured>(
        "test-measured",
        "a reward from a measurement",
        "alpha = 1.0",
    );
}
