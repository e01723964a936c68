//! Runs that survive: kill -9 at random moments and resume, torn journals,
//! and journals that do not belong to the run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use psearch_test_support::{fig3, read, temp_dir};

const ROLLOUTS: &str = "rollouts=300";

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
}

fn config() -> String {
    fig3("correlated-updating.toml")
}

fn tmp(name: &str) -> PathBuf {
    temp_dir("resume", name)
}

fn run_to_end(out: &Path) -> Output {
    bin()
        .args([
            "run",
            &config(),
            "--out",
            out.to_str().unwrap(),
            "--set",
            ROLLOUTS,
        ])
        .output()
        .unwrap()
}

fn resume(dir: &Path) -> Output {
    bin()
        .args(["resume", dir.to_str().unwrap()])
        .output()
        .unwrap()
}

fn final_theta(dir: &Path) -> serde_json::Value {
    let s: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    s["final_theta"].clone()
}

fn reference(name: &str) -> PathBuf {
    let out = tmp(&format!("reference-{name}"));
    let o = run_to_end(&out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Deterministic "random" delays (a small LCG), so a failure reproduces.
fn delays(n: usize) -> Vec<u64> {
    let mut x: u64 = 0x9e37_79b9;
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            5 + (x >> 33) % 400
        })
        .collect()
}

/// Kills `psearch run` (and sometimes its resume) after deterministic
/// "random" delays divided by `slow_down`, then resumes to the end; the
/// curve and final mean must be the uninterrupted run's.
fn kill_9_then_resume(sync: &str, rollouts: &str, slow_down: u64) {
    let args = |cmd: &str, dir: &Path| -> Vec<String> {
        let mut a = vec![cmd.to_string()];
        if cmd == "run" {
            a.extend([config(), "--set".into(), rollouts.into(), "--out".into()]);
        }
        a.extend([
            dir.to_string_lossy().into_owned(),
            "--journal-sync".into(),
            sync.into(),
        ]);
        a
    };
    let reference = tmp(&format!("reference-{sync}"));
    let o = bin().args(args("run", &reference)).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let curve = read(&reference.join("curve.csv"));
    let theta = final_theta(&reference);
    let mut interrupted = 0;
    for (i, ms) in delays(8).into_iter().enumerate() {
        let ms = ms / slow_down;
        let dir = tmp(&format!("killed-{sync}-{i}"));
        let mut child = bin().args(args("run", &dir)).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        if !dir.join("journal.jsonl").exists() {
            // Killed before the run began: nothing to resume, and nothing lost.
            assert!(!dir.join("curve.csv").exists());
            continue;
        }
        if !dir.join("summary.json").exists() {
            interrupted += 1;
        }
        // Kill the resume too, sometimes, before letting one finish.
        if i % 3 == 0 {
            let mut again = bin().args(args("resume", &dir)).spawn().unwrap();
            std::thread::sleep(Duration::from_millis(ms / 2));
            let _ = again.kill();
            let _ = again.wait();
        }
        let o = bin().args(args("resume", &dir)).output().unwrap();
        assert!(
            o.status.success(),
            "{sync}, kill after {ms} ms: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(
            read(&dir.join("curve.csv")),
            curve,
            "{sync}, kill after {ms} ms"
        );
        assert_eq!(final_theta(&dir), theta, "{sync}, kill after {ms} ms");
    }
    assert!(interrupted > 0, "{sync}: no kill landed inside a run");
}

#[test]
fn kill_9_at_random_moments_then_resume_gives_the_uninterrupted_run() {
    kill_9_then_resume("every-rollout", ROLLOUTS, 1);
}

#[test]
fn kill_9_with_a_batched_journal_then_resume_gives_the_uninterrupted_run() {
    // A batched journal makes a run about 10x faster: a longer budget and
    // shorter delays, so that kills land inside it.
    kill_9_then_resume("batched", "rollouts=3000", 4);
}

#[test]
fn a_torn_last_record_is_dropped_and_the_run_completes() {
    let reference = reference("torn");
    let full = std::fs::read(reference.join("journal.jsonl")).unwrap();
    let curve = read(&reference.join("curve.csv"));
    // Cut inside the last record, inside one in the middle, and right after a newline.
    let newline_at: Vec<usize> = full
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .map(|(i, _)| i)
        .collect();
    let mid = newline_at[newline_at.len() / 2];
    for cut in [full.len() - 7, mid + 40, mid + 1, newline_at[0] + 1] {
        let dir = tmp(&format!("torn-{cut}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
        std::fs::write(dir.join("journal.jsonl"), &full[..cut]).unwrap();
        let o = resume(&dir);
        assert!(
            o.status.success(),
            "cut at {cut}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(read(&dir.join("curve.csv")), curve, "cut at {cut}");
        // The repaired journal holds complete lines only.
        assert!(read(&dir.join("journal.jsonl")).ends_with('\n'));
    }
}

#[test]
fn journals_that_do_not_belong_to_the_run_are_refused() {
    let reference = reference("foreign");
    // An edited config.toml.
    let dir = tmp("edited");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("journal.jsonl"), dir.join("journal.jsonl")).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        read(&reference.join("config.toml")).replace("seed = 0", "seed = 1"),
    )
    .unwrap();
    let o = resume(&dir);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("config.toml differs"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // A journal whose rollouts came from another seed (header patched to match).
    let other = tmp("other-seed");
    bin()
        .args([
            "run",
            &config(),
            "--out",
            other.to_str().unwrap(),
            "--set",
            ROLLOUTS,
            "--seed",
            "5",
        ])
        .output()
        .unwrap();
    let dir = tmp("foreign");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
    let ours = read(&reference.join("journal.jsonl"));
    let theirs = read(&other.join("journal.jsonl"));
    let header = ours.lines().next().unwrap();
    let spliced: String = std::iter::once(header)
        .chain(theirs.lines().skip(1))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.join("journal.jsonl"), spliced).unwrap();
    let o = resume(&dir);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("does not match"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // Another version's journal.
    let dir = tmp("version");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
    std::fs::write(
        dir.join("journal.jsonl"),
        ours.replacen("\"psearch_version\":\"", "\"psearch_version\":\"9.", 1),
    )
    .unwrap();
    let o = resume(&dir);
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("written by psearch 9.")
    );

    // A damaged record in the middle is not silently dropped.
    let dir = tmp("damaged");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
    let mut lines: Vec<&str> = ours.lines().collect();
    lines[10] = "{\"kind\":\"rollout\",";
    std::fs::write(dir.join("journal.jsonl"), lines.join("\n") + "\n").unwrap();
    let o = resume(&dir);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("line 11"));

    // A directory without a run.
    let o = resume(&tmp("nothing"));
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("journal.jsonl"));
}

#[test]
fn run_refuses_to_overwrite_a_journal() {
    let reference = reference("overwrite");
    let o = run_to_end(&reference);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("psearch resume"));
}

#[test]
fn a_batched_run_resumes_from_the_middle_of_a_batch() {
    let set = ["--set", ROLLOUTS, "--set", "rollouts_per_update=6"];
    let full = tmp("batch-full");
    let mut args = vec![
        "run".to_string(),
        config(),
        "--out".into(),
        full.to_string_lossy().into_owned(),
    ];
    args.extend(set.iter().map(|s| s.to_string()));
    assert!(bin().args(&args).output().unwrap().status.success());
    let journal = read(&full.join("journal.jsonl"));
    let lines: Vec<&str> = journal.lines().collect();
    // Keep the header and the first 100 rollout/update records: mid-batch.
    for keep in [60, 101, 150] {
        let dir = tmp(&format!("batch-cut-{keep}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(full.join("config.toml"), dir.join("config.toml")).unwrap();
        std::fs::write(dir.join("journal.jsonl"), lines[..keep].join("\n") + "\n").unwrap();
        let o = resume(&dir);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(
            read(&dir.join("curve.csv")),
            read(&full.join("curve.csv")),
            "cut after {keep} lines"
        );
        assert_eq!(final_theta(&dir), final_theta(&full));
    }
}

#[test]
fn a_complete_last_record_without_its_newline_is_kept() {
    let reference = reference("no-newline");
    let full = std::fs::read(reference.join("journal.jsonl")).unwrap();
    let curve = read(&reference.join("curve.csv"));
    let dir = tmp("no-newline");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
    // Cut the run short after a complete record, then drop that record's newline.
    let newline_at: Vec<usize> = full
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .map(|(i, _)| i)
        .collect();
    let end = newline_at[newline_at.len() / 2];
    std::fs::write(dir.join("journal.jsonl"), &full[..end]).unwrap();
    let o = resume(&dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(read(&dir.join("curve.csv")), curve);
    // Nothing journaled was dropped: the old bytes are a prefix, newline restored.
    let after = std::fs::read(dir.join("journal.jsonl")).unwrap();
    assert_eq!(&after[..=end], &full[..=end]);
}

#[test]
fn a_refused_resume_changes_nothing_on_disk() {
    let reference = reference("refused");
    let full = read(&reference.join("journal.jsonl"));
    let dir = tmp("refused");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(reference.join("config.toml"), dir.join("config.toml")).unwrap();
    // An edited rollout in the middle, and a torn record at the end.
    let lines: Vec<&str> = full.lines().collect();
    let mut edited: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    let k = lines.len() / 2;
    let v: serde_json::Value = serde_json::from_str(lines[k]).unwrap();
    let mut v = v;
    if v["kind"] == "rollout" {
        v["theta"][0] = serde_json::json!(v["theta"][0].as_f64().unwrap() + 1.0);
    } else {
        v["theta"][0] = serde_json::json!(123.0);
    }
    edited[k] = v.to_string();
    let text = edited.join("\n") + "\n{\"kind\":\"rollout\",\"ind";
    std::fs::write(dir.join("journal.jsonl"), &text).unwrap();
    let o = resume(&dir);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("journal"), "{stderr}");
    assert_eq!(
        read(&dir.join("journal.jsonl")),
        text,
        "a refused resume touched the journal"
    );
    assert!(!dir.join("summary.json").exists());
}

#[test]
fn a_run_started_with_a_bare_file_name_resumes_from_anywhere() {
    // A config beside its demonstration, run from its own folder by bare name.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = tmp("bare-name");
    std::fs::create_dir_all(&work).unwrap();
    std::fs::copy(
        root.join("experiments/ball-in-cup/demo.csv"),
        work.join("demo.csv"),
    )
    .unwrap();
    let config = read(&root.join("experiments/fig7/eigen-lambda-short.toml"))
        .replace("../ball-in-cup/demo.csv", "demo.csv");
    std::fs::write(work.join("cup.toml"), config).unwrap();
    let o = bin()
        .current_dir(&work)
        .args(["run", "cup.toml", "--out", "run", "--set", "rollouts=6"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let theta = final_theta(&work.join("run"));
    // Resume (and render --from) from another folder.
    let o = bin()
        .current_dir(std::env::temp_dir())
        .args(["resume", work.join("run").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(final_theta(&work.join("run")), theta);
    // An edited demonstration is named, before anything is replayed.
    let demo = read(&work.join("demo.csv"));
    let last = demo.trim_end().rsplit('\n').next().unwrap().to_string();
    std::fs::write(work.join("demo.csv"), format!("{demo}{last}\n")).unwrap();
    let journal = read(&work.join("run/journal.jsonl"));
    let o = bin()
        .args(["resume", work.join("run").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("demo.csv: this input file changed"), "{e}");
    assert_eq!(read(&work.join("run/journal.jsonl")), journal);
    std::fs::write(work.join("demo.csv"), &demo).unwrap();
    let o = bin()
        .current_dir(std::env::temp_dir())
        .args([
            "render",
            work.join("cup.toml").to_str().unwrap(),
            "--from",
            work.join("run").to_str().unwrap(),
            "--out",
            work.join("render").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
