//! `psearch eval`: parameter vectors from outside, executed and scored as
//! the loop does it, bit for bit.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use psearch_test_support::{experiment, read, stderr, temp_dir};

fn psearch() -> Command {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
}

/// `psearch eval CONFIG` with `input` on stdin: (exit ok, stdout lines, stderr).
fn eval(config: &Path, set: &[&str], input: &str) -> (bool, Vec<serde_json::Value>, String) {
    let mut cmd = psearch();
    cmd.arg("eval").arg(config);
    for s in set {
        cmd.args(["--set", s]);
    }
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A refused config exits without reading stdin: a broken pipe is fine.
    let _ = child.stdin.take().unwrap().write_all(input.as_bytes());
    let o = child.wait_with_output().unwrap();
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (o.status.success(), lines, stderr(&o))
}

/// The thetas a run executed, one JSON line each, and the returns it journaled.
fn journaled(dir: &Path) -> (String, Vec<f64>) {
    let mut input = String::new();
    for l in read(&dir.join("journal.jsonl")).lines() {
        let r: serde_json::Value = serde_json::from_str(l).unwrap();
        if r["kind"] == "rollout" {
            input.push_str(&r["theta"].to_string());
            input.push('\n');
        }
    }
    let returns = read(&dir.join("curve.csv"))
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    (input, returns)
}

#[test]
fn eval_reproduces_a_runs_returns_bit_for_bit() {
    for (config, rollouts) in [
        ("fig3/correlated-updating.toml", "rollouts=40"),
        ("fig7/eigen-lambda-short.toml", "rollouts=12"),
    ] {
        let config = experiment(config);
        let dir = temp_dir("eval", config.file_stem().unwrap().to_str().unwrap());
        let o = psearch()
            .arg("run")
            .arg(&config)
            .args(["--set", rollouts, "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let (input, returns) = journaled(&dir);
        let (ok, out, err) = eval(&config, &[rollouts], &input);
        assert!(ok, "{err}");
        assert_eq!(out.len(), returns.len());
        for (k, (o, r)) in out.iter().zip(&returns).enumerate() {
            assert_eq!(o["line"], k + 1);
            let got = o["return"].as_f64().unwrap();
            assert_eq!(
                got.to_bits(),
                r.to_bits(),
                "{}: rollout {k}",
                config.display()
            );
        }
    }
}

#[test]
fn bad_lines_are_answered_with_their_error_and_the_rest_go_on() {
    let config = experiment("fig3/correlated-updating.toml");
    let (input, returns) = {
        let dir = temp_dir("eval", "bad-lines");
        let o = psearch()
            .arg("run")
            .arg(&config)
            .args(["--set", "rollouts=3", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        journaled(&dir)
    };
    let first = input.lines().next().unwrap();
    let text = format!("[1, 2]\nnot json\n\n{first}\n[1,2,3,4,5,6,7,8,9,1e400]\n");
    let (ok, out, err) = eval(&config, &[], &text);
    assert!(!ok, "a failed line makes the exit non-zero");
    assert!(err.contains("3 line(s)"), "{err}");
    assert_eq!(out.len(), 4, "{out:?}");
    assert!(
        out[0]["error"]
            .as_str()
            .unwrap()
            .contains("expected 10, got 2")
    );
    assert!(
        out[1]["error"]
            .as_str()
            .unwrap()
            .contains("not a JSON array")
    );
    assert_eq!(out[2]["line"], 4);
    assert_eq!(
        out[2]["return"].as_f64().unwrap().to_bits(),
        returns[0].to_bits()
    );
    assert!(out[3]["error"].is_string(), "{out:?}");
}

#[test]
fn eval_refuses_a_robot_task_and_gives_the_initial_theta_and_sigma() {
    let (ok, out, err) = eval(&experiment("iiwa/ball-in-cup-virtual.toml"), &[], "[0]\n");
    assert!(!ok && out.is_empty());
    assert!(err.contains("--allow-robot"), "{err}");

    let o = psearch()
        .arg("eval")
        .arg(experiment("fig3/correlated-updating.toml"))
        .arg("--initial")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["theta"].as_array().unwrap().len(), 10);
    let sigma = v["sigma0"].as_array().unwrap();
    assert_eq!(sigma.len(), 10);
    // Sigma_0 is symmetric.
    for (i, row) in sigma.iter().enumerate() {
        for (j, v) in row.as_array().unwrap().iter().enumerate() {
            assert_eq!(*v, sigma[j][i]);
        }
    }
}

/// The initial theta of a config, from `psearch eval --initial`.
fn initial_theta(config: &Path) -> String {
    let o = psearch()
        .arg("eval")
        .arg(config)
        .arg("--initial")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["theta"].to_string()
}

#[test]
fn refuse_over_limits_gives_a_rollout_over_the_robots_limits_return_0() {
    let config = experiment("fig7/eigen-lambda-short.toml");
    let theta = format!("{}\n", initial_theta(&config));
    // The initial swing peaks at about 4.9 m/s^2: under a 3 m/s^2 limit it
    // is executed saturated, and refused only when asked.
    let low = "task.max_acceleration=3.0";
    let (ok, plain, err) = eval(&config, &[low], &theta);
    assert!(ok, "{err}");
    let (ok, refused, err) = eval(&config, &[low, "task.refuse_over_limits=true"], &theta);
    assert!(ok, "{err}");
    let (plain, refused) = (&plain[0], &refused[0]);
    assert_eq!(plain["measurement"]["limits_hit"], true);
    assert!(plain["return"].as_f64().unwrap() > 0.0, "{plain}");
    assert_eq!(refused["return"].as_f64(), Some(0.0), "{refused}");
    assert_eq!(refused["success"], false);
    assert_eq!(refused["measurement"], plain["measurement"]);
    // At the shipped limits the same swing is not refused.
    let (ok, shipped, err) = eval(&config, &["task.refuse_over_limits=true"], &theta);
    assert!(ok, "{err}");
    assert_eq!(shipped[0]["measurement"]["limits_hit"], false);
    assert!(shipped[0]["return"].as_f64().unwrap() > 0.0);
}
