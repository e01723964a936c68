//! The `psearch` binary end to end: files, reproducibility, thread-count
//! independence, and failures that exit non-zero without losing work.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn psearch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn fig3(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/fig3")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("psearch-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn run_writes_curve_summary_config_and_plot() {
    let out = tmp("run");
    let o = psearch(&[
        "run",
        &fig3("correlated-updating.toml"),
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let curve = read(&out.join("curve.csv"));
    let lines: Vec<&str> = curve.lines().collect();
    assert_eq!(lines[0], "rollout,return");
    assert_eq!(lines.len(), 1 + 1201);
    assert!(lines[1].starts_with("0,0.5918"), "{}", lines[1]);
    let summary: serde_json::Value =
        serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(summary["rollouts"], 1201);
    assert_eq!(summary["seed"], 3);
    assert_eq!(summary["status"], "ok");
    let final_return = summary["final_return"].as_f64().unwrap();
    assert!(
        final_return > 0.95,
        "eigen-Lambda should fit the sine well, got {final_return}"
    );
    assert!(summary["wall_seconds"].as_f64().unwrap() >= 0.0);
    assert!(read(&out.join("config.toml")).contains("seed = 3"));
    assert!(read(&out.join("curve.svg")).contains("<svg"));

    // The same seed gives the same curve, bit for bit.
    let again = tmp("run-again");
    let o = psearch(&[
        "run",
        &fig3("correlated-updating.toml"),
        "--out",
        again.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    assert!(o.status.success());
    assert_eq!(curve, read(&again.join("curve.csv")));
    // ...and another seed a different one.
    let other = tmp("run-other");
    psearch(&[
        "run",
        &fig3("correlated-updating.toml"),
        "--out",
        other.to_str().unwrap(),
        "--seed",
        "4",
    ]);
    assert_ne!(curve, read(&other.join("curve.csv")));

    // A finished run is not overwritten without --force.
    let o = psearch(&[
        "run",
        &fig3("correlated-updating.toml"),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(curve, read(&out.join("curve.csv")));
}

#[test]
fn set_overrides_reach_the_run_and_the_resolved_config() {
    let out = tmp("set");
    let o = psearch(&[
        "run",
        &fig3("correlated-constant.toml"),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "rollouts=50",
        "--set",
        "explorer.beta_0=500",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&out.join("curve.csv")).lines().count(), 51);
    let cfg = read(&out.join("config.toml"));
    assert!(
        cfg.contains("beta_0 = 500") && cfg.contains("rollouts = 50"),
        "{cfg}"
    );
}

#[test]
fn invalid_configs_exit_non_zero_and_write_nothing() {
    let out = tmp("invalid");
    for set in [
        "explorer.variance=-1",
        "explorer.varience=1",
        "policy.kernels=0",
        "explorer.type=\"nope\"",
    ] {
        let o = psearch(&[
            "run",
            &fig3("uncorrelated-updating.toml"),
            "--out",
            out.to_str().unwrap(),
            "--set",
            set,
        ]);
        assert!(!o.status.success(), "{set} was accepted");
        let key = set.split('=').next().unwrap().rsplit('.').next().unwrap();
        let err = stderr(&o);
        assert!(err.contains("uncorrelated-updating.toml"), "{set}: {err}");
        assert!(err.contains(key) || err.contains("nope"), "{set}: {err}");
        assert!(!out.exists(), "{set}: the output folder was created");
    }
    let o = psearch(&[
        "run",
        "/no/such/config.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("/no/such/config.toml"));
}

#[test]
fn sweeps_are_identical_for_any_thread_count() {
    let configs = [
        fig3("uncorrelated-updating.toml"),
        fig3("correlated-updating.toml"),
    ];
    let mut outputs = Vec::new();
    for threads in ["1", "2", "3"] {
        let out = tmp(&format!("sweep-{threads}"));
        let mut args = vec![
            "sweep",
            &configs[0],
            &configs[1],
            "--seeds",
            "4",
            "--threads",
            threads,
        ];
        let o_str = out.to_str().unwrap().to_string();
        args.extend(["--out", &o_str, "--set", "rollouts=300"]);
        let o = psearch(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        outputs.push(out);
    }
    let summary = read(&outputs[0].join("summary.csv"));
    let mut lines = summary.lines();
    assert_eq!(
        lines.next(),
        Some("name,seeds,final_mean,final_std,rollouts_to_0.9,rollouts_to_0.95")
    );
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("uncorrelated-updating,4,")
    );
    assert!(lines.next().unwrap().starts_with("correlated-updating,4,"));
    let curve = read(&outputs[0].join("correlated-updating/curve.csv"));
    assert!(curve.starts_with("rollout,mean,std,min,max\n"));
    assert_eq!(curve.lines().count(), 301);
    assert!(read(&outputs[0].join("comparison.svg")).contains("<svg"));
    for other in &outputs[1..] {
        assert_eq!(summary, read(&other.join("summary.csv")));
        for name in ["uncorrelated-updating", "correlated-updating"] {
            for f in ["curve.csv", "runs.csv"] {
                assert_eq!(
                    read(&outputs[0].join(name).join(f)),
                    read(&other.join(name).join(f)),
                    "{name}/{f}"
                );
            }
        }
    }
    // The sweep's seed-s run is the single run with --seed s.
    let single = tmp("sweep-single");
    psearch(&[
        "run",
        &configs[1],
        "--out",
        single.to_str().unwrap(),
        "--seed",
        "2",
        "--set",
        "rollouts=300",
    ]);
    let runs = read(&outputs[0].join("correlated-updating/runs.csv"));
    let seed2: Vec<String> = runs
        .lines()
        .filter(|l| l.starts_with("2,"))
        .map(|l| l.split_once(',').unwrap().1.to_string())
        .collect();
    let run_lines: Vec<String> = read(&single.join("curve.csv"))
        .lines()
        .skip(1)
        .map(str::to_string)
        .collect();
    assert_eq!(seed2, run_lines);
}

#[test]
fn check_validates_without_running() {
    let o = psearch(&[
        "check",
        &fig3("correlated-updating.toml"),
        &fig3("uncorrelated-constant.toml"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = psearch(&[
        "check",
        &fig3("correlated-updating.toml"),
        "--set",
        "explorer.clamp=[0.0, 1.0]",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("explorer.clamp"),
        "{}",
        stderr(&o)
    );
}
