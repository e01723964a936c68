//! The shipped virtual experiment through the command line when the robot
//! faults: no server listening, and `psearch iiwa-sim --fault` (nak, drop,
//! silence). A faulted run never reports "ok" with exit 0, its rollouts
//! never count, and `psearch resume` redoes the faulted one. Also: `--unset`
//! switches the shipped config to the file reward source, and `--dry-run`
//! records nothing.

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use psearch_test_support::{experiment, read, stderr, temp_dir};

fn config() -> String {
    experiment("iiwa/ball-in-cup-virtual.toml")
        .to_string_lossy()
        .into_owned()
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The virtual robot on `port` (no camera), killed when dropped.
struct Sim(Child);

impl Sim {
    fn start(port: u16, fault: Option<&str>) -> Sim {
        let listen = format!("127.0.0.1:{port}");
        let mut args = vec![
            "iiwa-sim".to_string(),
            "--config".into(),
            config(),
            "--listen".into(),
            listen,
            "--no-camera".into(),
        ];
        if let Some(f) = fault {
            args.extend(["--fault".into(), f.into()]);
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_psearch"))
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Listening once it says so.
        let mut line = String::new();
        BufReader::new(child.stderr.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(line.contains("KST server on"), "{line}");
        Sim(child)
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The settings every run here uses: the robot on `port`, the file reward
/// source (the shipped config's UDP announce removed with --unset), three
/// rollouts, servo samples sent as fast as they are acknowledged (so a
/// loaded test machine does not fault by lateness).
fn settings(port: u16, rewards: &Path) -> Vec<String> {
    [
        format!("task.address=\"127.0.0.1:{port}\""),
        "task.reward.source=\"file\"".into(),
        format!("task.reward.dir={:?}", rewards.display().to_string()),
        "task.reward.timeout_s=0.05".into(),
        "task.realtime=false".into(),
        "task.timeouts={ reply_s = 1.0 }".into(),
        "rollouts=3".into(),
    ]
    .into_iter()
    .flat_map(|s| ["--set".to_string(), s])
    .chain(["--unset".into(), "task.reward.announce".into()])
    .collect()
}

fn psearch(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn run(out: &Path, port: u16, extra: &[&str]) -> Output {
    let mut args = vec![
        "run".to_string(),
        config(),
        "--out".into(),
        out.display().to_string(),
        "--yes".into(),
    ];
    args.extend(settings(port, &out.with_extension("rewards")));
    args.extend(extra.iter().map(|s| s.to_string()));
    psearch(&args)
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&dir.join("summary.json"))).unwrap()
}

fn journal(dir: &Path) -> Vec<serde_json::Value> {
    read(&dir.join("journal.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn tmp(name: &str) -> PathBuf {
    temp_dir("iiwa-faults", name)
}

/// A faulted run: exit 1, the fault and how to redo it on stderr,
/// summary.json "faulted" with the reason counted, no rollout anywhere.
fn assert_faulted(o: &Output, out: &Path, reason: &str, faults: u64) {
    assert_eq!(o.status.code(), Some(1), "{}", stderr(o));
    let e = stderr(o);
    assert!(
        e.contains("rollout 0 faulted and is not recorded")
            && e.contains(&format!("psearch resume {}", out.display())),
        "{e}"
    );
    let s = summary(out);
    assert_eq!(s["status"], "faulted", "{s}");
    assert_eq!(s["rollouts"], 0, "{s}");
    assert_eq!(s["faults"]["count"], faults, "{s}");
    assert_eq!(s["faults"]["by_reason"][reason], 1, "{s}");
    assert_eq!(s["faults"]["redone"], false);
    assert!(s["final_return"].is_null());
    assert_eq!(read(&out.join("curve.csv")), "rollout,return\n");
    assert!(journal(out).iter().all(|r| r["kind"] != "rollout"));
}

#[test]
fn with_no_server_the_run_run_sweep_and_dry_run_fault_and_say_so() {
    let port = free_tcp_port(); // nobody listens on it
    let out = tmp("no-server");
    let o = run(&out, port, &[]);
    assert_faulted(&o, &out, "io", 1);
    assert!(stderr(&o).contains("Connection refused"), "{}", stderr(&o));

    // A dry run faults the same way and records nothing.
    let dry = tmp("no-server-dry");
    let o = run(&dry, port, &["--dry-run"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!dry.join("journal.jsonl").exists());

    // A sweep job that faulted is a failed job, not a finished run.
    let sweep = tmp("no-server-sweep");
    let mut args = vec![
        "sweep".to_string(),
        config(),
        "--seeds".into(),
        "1".into(),
        "--out".into(),
        sweep.display().to_string(),
    ];
    args.extend(settings(port, &sweep.join("rewards")));
    let o = psearch(&args);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("1 run(s) failed") && e.contains("seed 0: rollout 0: iiwa"),
        "{e}"
    );
    let table = read(&sweep.join("summary.csv"));
    let row = table.lines().nth(1).unwrap();
    assert!(
        row.starts_with("ball-in-cup-virtual,0,"),
        "no finished seed: {table}"
    );
}

#[test]
fn robot_faults_stop_the_run_and_resume_redoes_the_rollout() {
    let mut dirs = Vec::new();
    for (mode, reason) in [
        ("nak@5", "nak"),
        ("drop@5", "disconnected"),
        ("silence@5", "timeout"),
    ] {
        let port = free_tcp_port();
        let out = tmp(&format!("fault-{reason}"));
        let sim = Sim::start(port, Some(mode));
        let o = run(&out, port, &[]);
        drop(sim);
        assert_faulted(&o, &out, reason, 1);
        let fault = journal(&out).pop().unwrap();
        assert_eq!(fault["kind"], "fault");
        assert_eq!(fault["index"], 0);
        // A nak is an answer: the stop is acknowledged. A dropped or silent
        // connection cannot acknowledge it (the operator is told to check).
        assert_eq!(
            fault["details"]["servo_stopped"],
            reason == "nak",
            "{fault}"
        );
        dirs.push((port, out, fault));
    }

    // The same fault again on resume: counted twice, still nothing recorded.
    let (port, out, fault) = &dirs[0];
    let sim = Sim::start(*port, Some("nak@5"));
    let o = psearch(&["resume".into(), out.display().to_string(), "--yes".into()]);
    drop(sim);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let s = summary(out);
    assert_eq!(s["faults"]["count"], 2);
    assert_eq!(s["faults"]["by_reason"]["nak"], 2);

    // The robot fixed: resume redoes rollout 0 with the faulted parameters
    // and runs to the end.
    let sim = Sim::start(*port, None);
    let o = psearch(&["resume".into(), out.display().to_string(), "--yes".into()]);
    drop(sim);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(out);
    assert_eq!(
        (s["status"].as_str(), s["rollouts"].as_u64()),
        (Some("ok"), Some(3)),
        "{s}"
    );
    assert_eq!(s["faults"]["count"], 2);
    assert_eq!(s["faults"]["redone"], true);
    let records = journal(out);
    let first = records.iter().find(|r| r["kind"] == "rollout").unwrap();
    assert_eq!(first["index"], 0);
    assert_eq!(first["theta"], fault["theta"]);
    assert_eq!(first["measurement"]["status"], "no-measurement");
    assert_eq!(read(&out.join("curve.csv")).lines().count(), 1 + 3);
}

#[test]
fn a_dry_run_records_no_rollout() {
    let port = free_tcp_port();
    let out = tmp("dry-run");
    let sim = Sim::start(port, None);
    // Rollout 0 the unexplored initial mean (the shipped config explores it).
    let o = run(&out, port, &["--dry-run", "--set", "evaluate_initial=true"]);
    drop(sim);
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("dry run: 3 rollouts rehearsed (3 dry-run), none recorded"),
        "{said}"
    );
    for f in ["journal.jsonl", "curve.csv", "summary.json"] {
        assert!(!out.join(f).exists(), "a dry run wrote {f}");
    }
    let lines: Vec<serde_json::Value> = read(&out.join("dry-run.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert!(lines.iter().all(|l| l["status"] == "dry-run"));
    assert_eq!(lines[0]["explored"], false);
}

#[test]
fn unset_names_a_key_that_does_not_exist() {
    let out = tmp("unset-missing");
    let o = psearch(&[
        "check".into(),
        config(),
        "--unset".into(),
        "task.reward.nothing".into(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("--unset task.reward.nothing: the config has no such key"),
        "{}",
        stderr(&o)
    );
    // Without --unset the shipped config cannot take the file source.
    let o = psearch(&[
        "check".into(),
        config(),
        "--set".into(),
        "task.reward.source=\"file\"".into(),
        "--set".into(),
        "task.reward.dir=\"x\"".into(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("announce"), "{}", stderr(&o));
    let o = psearch(&[
        "check".into(),
        config(),
        "--set".into(),
        "task.reward.source=\"file\"".into(),
        "--set".into(),
        "task.reward.dir=\"x\"".into(),
        "--unset".into(),
        "task.reward.announce".into(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.exists());
}
