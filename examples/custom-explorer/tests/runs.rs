//! CI builds and runs the example: a lab's binary whose `main` is
//! `psearch::cli::main()` has every subcommand, with the crate's own
//! `one-fifth` explorer beside psearch's components.

use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_custom-explorer"))
        .args(args)
        .output()
        .expect("the example binary runs")
}

fn config() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("one-fifth.toml")
        .to_string_lossy()
        .into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("custom-explorer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn the_example_runs_its_own_explorer_from_toml_and_learns() {
    let dir = tmp("run");
    let out = run(&[
        "run",
        &config(),
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "rollouts=300",
    ]);
    ok(&out);
    let s = summary(&dir);
    assert_eq!(s["rollouts"], 300);
    let initial = s["initial_return"].as_f64().unwrap();
    let last = s["final_return"].as_f64().unwrap();
    // The initial mean's return on the Fig. 3 target (as experiments/fig3).
    assert!((initial - 0.59180).abs() < 5e-6, "{s}");
    assert!(last > 0.9, "{s}");
}

#[test]
fn the_lab_binary_has_sweep_and_resume_with_its_own_explorer() {
    let out_dir = tmp("sweep");
    let out = run(&[
        "sweep",
        &config(),
        "--seeds",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
        "--set",
        "rollouts=100",
    ]);
    ok(&out);
    let table = std::fs::read_to_string(out_dir.join("summary.csv")).unwrap();
    assert!(
        table.lines().any(|l| l.starts_with("one-fifth,")),
        "{table}"
    );

    // A finished run resumes to the same files (its journal replays through
    // this binary's explorer).
    let dir = tmp("resume");
    ok(&run(&[
        "run",
        &config(),
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "rollouts=50",
    ]));
    let before = summary(&dir)["final_theta"].clone();
    ok(&run(&["resume", dir.to_str().unwrap()]));
    assert_eq!(summary(&dir)["final_theta"], before);
}

#[test]
fn the_example_reports_bad_values_by_key() {
    let out = run(&["check", &config(), "--set", "explorer.gain=0.5"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("explorer.gain"), "{stderr}");
}

#[test]
fn list_prints_the_labs_explorer_beside_psearchs_types() {
    let out = run(&["list"]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    let explorers = text
        .split("[explorer]")
        .nth(1)
        .and_then(|s| s.split("[updater]").next())
        .expect("an [explorer] section before [updater]");
    assert!(explorers.contains("one-fifth"), "{text}");
    assert!(explorers.contains("eigen-lambda"), "{text}");
    // Its keys with their defaults, as its config type serializes them.
    assert!(explorers.contains("gain = 1.05"), "{text}");
}

#[test]
fn a_misspelt_type_names_the_labs_one_as_the_closest() {
    let out = run(&["check", &config(), "--set", "explorer.type=\"one-fith\""]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("did you mean `one-fifth`?"), "{err}");
    assert!(err.contains("`eigen-lambda`"), "{err}");
}

#[test]
fn the_labs_task_and_updater_run_and_the_report_has_the_labs_section() {
    let dir = tmp("via-point");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("via-point.toml");
    ok(&run(&[
        "run",
        config.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]));
    let s = summary(&dir);
    let (initial, last) = (
        s["initial_return"].as_f64().unwrap(),
        s["best_return"].as_f64().unwrap(),
    );
    // r = exp(-(miss / 0.1)^2) at t = 0.5 s: the best rollout passes closer.
    assert!(last > initial && last > 0.9, "{s}");
    ok(&run(&["report", dir.to_str().unwrap()]));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("<h2>Via-point miss</h2>"), "no lab section");
    assert!(html.contains("<th>initial mean</th>") && html.contains("<th>final mean</th>"));
    let listed = run(&["list"]);
    let text = String::from_utf8_lossy(&listed.stdout);
    assert!(
        text.contains("via-point") && text.contains("elitist"),
        "{text}"
    );
    assert!(text.contains("width = 0.1"), "{text}");
}
