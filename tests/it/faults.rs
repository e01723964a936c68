//! Faulted rollouts are not measured zero rewards: a task that faults on
//! chosen rollouts (a lost connection, as a robot's would) stops the run
//! without recording them, the journal and summary keep the faults, and
//! going on (run again, `resume`) redoes them with the same parameters, so
//! the run ends exactly as one that never faulted.

use std::path::{Path, PathBuf};

use psearch::run::{RunOptions, resume, run_experiment};
use psearch::{
    BuildContext, BuildOptions, Error, Experiment, Learner, Outcome, Result, Rewards, Task,
    TaskConfig, Trajectory,
};
use psearch_test_support::{read, temp_dir, toy_experiment};
use serde::{Deserialize, Serialize};

/// Scores like the benchmark (closeness to zero); the first attempt at each
/// rollout of `fault_at` faults instead. Attempts are remembered as files
/// in `marks` (so a resumed run, with a new task, knows which faulted).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultyConfig {
    fault_at: Vec<usize>,
    marks: PathBuf,
    #[serde(default)]
    clonable: bool,
}

#[typetag::serde(name = "test-faulty")]
impl TaskConfig for FaultyConfig {
    fn build(&self, _ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        std::fs::create_dir_all(&self.marks).map_err(|e| Error::io(&self.marks, e))?;
        Ok(Box::new(self.clone()))
    }
}

/// The robot's own error type, as a fault's source.
#[derive(Debug, thiserror::Error)]
#[error("connection to the test robot lost")]
struct Lost;

impl Task for FaultyConfig {
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        let mark = self.marks.join(rollout.to_string());
        if self.fault_at.contains(&rollout) && !mark.exists() {
            std::fs::write(&mark, "").map_err(|e| Error::io(&mark, e))?;
            return Err(Error::fault(
                rollout,
                "lost",
                "test robot: servoing failed",
                serde_json::json!({"samples_acknowledged": 3}),
                Lost,
            ));
        }
        let n = trajectory.steps();
        let r = (0..n)
            .map(|t| (-trajectory.positions[(t, 0)].powi(2)).exp() / n as f64)
            .collect();
        Ok(Outcome::new(Rewards::Linear(r)))
    }
    fn try_clone(&self) -> Option<Box<dyn Task>> {
        self.clonable
            .then(|| Box::new(self.clone()) as Box<dyn Task>)
    }
}

fn config(fault_at: &[usize], marks: &Path, extra: &str) -> String {
    toy_experiment(
        &format!("rollouts = 30\n{extra}"),
        &format!(
            "type = \"test-faulty\"\nfault_at = {fault_at:?}\nmarks = \"{}\"",
            marks.display()
        ),
    )
}

fn learner(text: &str) -> Learner {
    let l = Experiment::parse(text, &[], BuildOptions::default(), &crate::registry()).unwrap();
    l.experiment.build(&l.context).unwrap()
}

/// (index, theta bits, return bits) of one rollout.
type RolloutBits = (usize, Vec<u64>, u64);

/// Every rollout's [`RolloutBits`], and the final mean's bits.
fn fingerprint(l: &Learner) -> (Vec<RolloutBits>, Vec<u64>) {
    let bits = |v: &psearch::nalgebra::DVector<f64>| v.iter().map(|x| x.to_bits()).collect();
    (
        l.rollouts()
            .iter()
            .map(|r| (r.index, bits(&r.theta), r.ret().to_bits()))
            .collect(),
        bits(l.theta()),
    )
}

#[test]
fn a_fault_stops_the_run_records_no_rollout_and_running_on_redoes_it() {
    for extra in ["", "rollouts_per_update = 4"] {
        for clonable in [false, true] {
            let dir = temp_dir("faults", &format!("loop-{}-{clonable}", extra.len()));
            let marks = dir.join("marks");
            let flag = if clonable { "\nclonable = true" } else { "" };
            let text = config(&[3, 7, 8], &marks, extra) + flag;
            let clean = config(&[], &dir.join("clean-marks"), extra) + flag;
            let mut reference = learner(&clean);
            reference.run(&mut ()).unwrap();

            let mut l = learner(&text);
            let mut seen = Vec::new();
            for expected in [3, 7, 8] {
                let err = l.run(&mut ()).unwrap_err();
                let Error::Fault { rollout, .. } = &err else {
                    panic!("{err:?}")
                };
                assert_eq!(*rollout, expected, "{extra} {clonable}");
                // Nothing recorded for it: it neither fed the updates nor
                // used up the budget.
                assert_eq!(l.rollouts().len(), expected);
                assert!(!l.is_done());
                seen.push(expected);
                let record = l.record();
                let indices: Vec<usize> = record.faults.iter().map(|f| f.index).collect();
                assert_eq!(indices, seen);
                assert_eq!(record.pending_fault().map(|f| f.index), Some(expected));
                assert_eq!(record.faults.last().unwrap().reason, "lost");
                assert_eq!(
                    record.faults.last().unwrap().error,
                    format!(
                        "rollout {expected}: test robot: servoing failed: connection to the test robot lost"
                    )
                );
            }
            let record = l.run(&mut ()).unwrap();
            assert!(record.pending_fault().is_none());
            assert_eq!(record.returns.len(), 30);
            // The same proposals, rewards and means as the run that never faulted.
            assert_eq!(
                fingerprint(&l),
                fingerprint(&reference),
                "{extra} {clonable}"
            );
        }
    }
}

/// What `psearch run` and `resume` leave in their folder.
fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&dir.join("summary.json"))).unwrap()
}

fn journal_kinds(dir: &Path) -> Vec<String> {
    read(&dir.join("journal.jsonl"))
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["kind"].as_str().unwrap().to_string()
        })
        .collect()
}

#[test]
fn faults_are_journaled_summarized_and_redone_by_resume() {
    let dir = temp_dir("faults", "resume");
    let marks = dir.join("marks");
    let out = dir.join("run");
    let text = config(&[5, 6], &marks, "");
    let loaded =
        Experiment::parse(&text, &[], BuildOptions::default(), &crate::registry()).unwrap();
    let learner = loaded.experiment.build(&loaded.context).unwrap();
    let opts = RunOptions {
        out: out.clone(),
        force: false,
        progress: false,
        sync: None,
    };
    let err = run_experiment(&loaded, learner, &opts).unwrap_err();
    assert!(err.is_fault(), "{err:?}");
    let s = summary(&out);
    assert_eq!(s["status"], "faulted", "{s}");
    assert_eq!(s["rollouts"], 5);
    assert_eq!(s["faults"]["count"], 1);
    assert_eq!(s["faults"]["by_reason"]["lost"], 1);
    assert_eq!(s["faults"]["last_rollout"], 5);
    assert_eq!(s["faults"]["redone"], false);
    assert_eq!(s["error"], err.to_string());
    // The curve holds measured rollouts only.
    assert_eq!(read(&out.join("curve.csv")).lines().count(), 1 + 5);
    let kinds = journal_kinds(&out);
    assert_eq!(kinds.last().map(String::as_str), Some("fault"));
    let fault: serde_json::Value =
        serde_json::from_str(read(&out.join("journal.jsonl")).lines().last().unwrap()).unwrap();
    assert_eq!(fault["index"], 5);
    assert_eq!(fault["reason"], "lost");
    assert_eq!(fault["details"]["samples_acknowledged"], 3);

    // Resume redoes rollout 5, then rollout 6 faults.
    let err = resume(
        &out,
        BuildOptions::default(),
        false,
        None,
        &crate::registry(),
    )
    .unwrap_err();
    assert!(matches!(err, Error::Fault { rollout: 6, .. }), "{err:?}");
    let s = summary(&out);
    assert_eq!(
        (s["status"].as_str(), s["rollouts"].as_u64()),
        (Some("faulted"), Some(6))
    );
    assert_eq!(s["faults"]["count"], 2);
    assert_eq!(s["faults"]["by_reason"]["lost"], 2);

    // Then to the end: "ok", the faults still counted, redone.
    let done = resume(
        &out,
        BuildOptions::default(),
        false,
        None,
        &crate::registry(),
    )
    .unwrap();
    assert_eq!(done.status, "ok");
    assert_eq!(done.rollouts, 30);
    let s = summary(&out);
    assert_eq!(s["faults"]["count"], 2);
    assert_eq!(s["faults"]["redone"], true);
    assert!(s.get("error").is_none(), "{s}");
    assert_eq!(
        journal_kinds(&out)
            .iter()
            .filter(|k| *k == "rollout")
            .count(),
        30
    );

    // The same run left alone (no faults): the same curve and final mean.
    let clean_out = dir.join("clean");
    let clean = config(&[], &dir.join("clean-marks"), "");
    let loaded =
        Experiment::parse(&clean, &[], BuildOptions::default(), &crate::registry()).unwrap();
    let learner = loaded.experiment.build(&loaded.context).unwrap();
    let reference = run_experiment(
        &loaded,
        learner,
        &RunOptions {
            out: clean_out.clone(),
            ..opts
        },
    )
    .unwrap();
    assert_eq!(done.final_theta, reference.final_theta);
    assert_eq!(
        read(&out.join("curve.csv")),
        read(&clean_out.join("curve.csv"))
    );
}

#[test]
fn a_journal_whose_fault_does_not_match_the_run_is_refused() {
    let dir = temp_dir("faults", "mismatch");
    let out = dir.join("run");
    let text = config(&[4], &dir.join("marks"), "");
    let loaded =
        Experiment::parse(&text, &[], BuildOptions::default(), &crate::registry()).unwrap();
    let learner = loaded.experiment.build(&loaded.context).unwrap();
    let opts = RunOptions {
        out: out.clone(),
        force: false,
        progress: false,
        sync: None,
    };
    run_experiment(&loaded, learner, &opts).unwrap_err();
    let journal = out.join("journal.jsonl");
    let text = read(&journal);
    let edited = text.replace("\"index\":4,\"theta\":[", "\"index\":4,\"theta\":[1.5,");
    assert_ne!(edited, text);
    // A theta one longer than the policy's: not what this run proposed.
    std::fs::write(&journal, &edited).unwrap();
    let e = resume(
        &out,
        BuildOptions::default(),
        false,
        None,
        &crate::registry(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("the journal does not match this run") && e.contains("fault"),
        "{e}"
    );
    assert_eq!(
        read(&journal),
        edited,
        "a refused journal is left as it was"
    );
}

fn psearch(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(args)
        .output()
        .unwrap()
}

fn next(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&dir.join("next.json"))).unwrap()
}

fn tell(dir: &Path, body: serde_json::Value) -> std::process::Output {
    let file = dir.with_extension("result.json");
    std::fs::write(&file, body.to_string()).unwrap();
    psearch(&["tell", dir.to_str().unwrap(), file.to_str().unwrap()])
}

#[test]
fn a_told_fault_is_journaled_and_the_same_rollout_is_asked_again() {
    let dir = temp_dir("faults", "tell");
    let o = psearch(&[
        "ask",
        dir.to_str().unwrap(),
        "--config",
        &psearch_test_support::fig3("correlated-updating.toml"),
        "--set",
        "rollouts=4",
        "--set",
        "task={type=\"external\"}",
    ]);
    assert!(o.status.success(), "{}", psearch_test_support::stderr(&o));
    let rewards = |n: &serde_json::Value| vec![0.01; n["positions"].as_array().unwrap().len()];
    let first = next(&dir);
    let o = tell(
        &dir,
        serde_json::json!({"index": 0, "rewards": rewards(&first)}),
    );
    assert!(o.status.success(), "{}", psearch_test_support::stderr(&o));
    let second = next(&dir);
    assert_eq!(second["index"], 1);

    // The executor could not run rollout 1: a fault, not a reward.
    let o = tell(
        &dir,
        serde_json::json!({"index": 1, "fault": {"reason": "lost-tracking", "error": "camera lost the ball"},
                           "measurement": {"frames": 12}}),
    );
    assert!(o.status.success(), "{}", psearch_test_support::stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout)
            .contains("rollout 1: recorded as a fault (lost-tracking)"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(next(&dir), second, "the same rollout is asked again");
    let s = summary(&dir);
    assert_eq!(s["status"], "faulted", "{s}");
    assert_eq!(s["rollouts"], 1);
    assert_eq!(s["faults"]["by_reason"]["lost-tracking"], 1);
    assert_eq!(
        s["faults"]["last_error"],
        "rollout 1: told fault: camera lost the ball"
    );
    assert_eq!(
        journal_kinds(&dir).last().map(String::as_str),
        Some("fault")
    );
    // A fault with rewards is refused, and changes nothing.
    let before = read(&dir.join("journal.jsonl"));
    let o = tell(
        &dir,
        serde_json::json!({"index": 1, "fault": {"reason": "x"}, "rewards": rewards(&second)}),
    );
    assert!(!o.status.success());
    assert_eq!(read(&dir.join("journal.jsonl")), before);

    // Told again with its rewards, the run goes on and ends "ok".
    for k in 1..4 {
        let n = next(&dir);
        assert_eq!(n["index"], k);
        let o = tell(
            &dir,
            serde_json::json!({"index": k, "rewards": rewards(&n)}),
        );
        assert!(o.status.success(), "{}", psearch_test_support::stderr(&o));
    }
    let s = summary(&dir);
    assert_eq!(
        (s["status"].as_str(), s["rollouts"].as_u64()),
        (Some("ok"), Some(4)),
        "{s}"
    );
    assert_eq!(s["faults"]["count"], 1);
    assert_eq!(s["faults"]["redone"], true);
}

/// This file's component types, for the suite's registry.
pub fn register(registry: &mut psearch::Registry) {
    registry.task::<FaultyConfig>(
        "test-faulty",
        "faults at given rollouts",
        "fault_at = []\nmarks = \"marks\"",
    );
}
