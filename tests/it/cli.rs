//! The `psearch` binary end to end: files, reproducibility, thread-count
//! independence, and failures that exit non-zero without losing work.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use psearch_test_support::{experiment, fig3, read, stderr, temp_dir};

fn psearch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn tmp(name: &str) -> PathBuf {
    temp_dir("cli", name)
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

#[test]
fn a_sweep_merged_from_3_shards_equals_the_unsharded_sweep() {
    let configs = [
        fig3("uncorrelated-updating.toml"),
        fig3("correlated-updating.toml"),
    ];
    let common = ["--seeds", "5", "--set", "rollouts=120"];
    let full = tmp("shards-full");
    let mut args = vec![
        "sweep",
        &configs[0],
        &configs[1],
        "--out",
        full.to_str().unwrap(),
    ];
    args.extend(common);
    assert!(psearch(&args).status.success());
    let mut shards = Vec::new();
    for i in 1..=3 {
        let dir = tmp(&format!("shard-{i}"));
        let spec = format!("{i}/3");
        let mut args = vec![
            "sweep",
            &configs[0],
            &configs[1],
            "--out",
            dir.to_str().unwrap(),
            "--shard",
            &spec,
        ];
        args.extend(common);
        let o = psearch(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            !dir.join("summary.csv").exists(),
            "a shard writes no summary of its own"
        );
        shards.push(dir);
    }
    // Each (config, seed) job ran in exactly one shard.
    let count = |d: &PathBuf, name: &str| {
        std::fs::read_dir(d.join("runs").join(name)).map_or(0, |r| r.count())
    };
    for name in ["uncorrelated-updating", "correlated-updating"] {
        assert_eq!(shards.iter().map(|d| count(d, name)).sum::<usize>(), 5);
    }
    let merged = tmp("shards-merged");
    let mut args = vec!["merge"];
    let names: Vec<String> = shards
        .iter()
        .map(|d| d.to_string_lossy().into_owned())
        .collect();
    args.extend(names.iter().map(String::as_str));
    args.extend(["--out", merged.to_str().unwrap()]);
    let o = psearch(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "summary.csv",
        "comparison.svg",
        "correlated-updating/curve.csv",
        "uncorrelated-updating/runs.csv",
    ] {
        assert_eq!(read(&full.join(f)), read(&merged.join(f)), "{f}");
    }
    // A missing shard, or one given twice, is refused.
    let o = psearch(&[
        "merge",
        &names[0],
        &names[1],
        "--out",
        tmp("merge-missing").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("shard 3/3 missing"),
        "{}",
        stderr(&o)
    );
    let o = psearch(&[
        "merge",
        &names[0],
        &names[0],
        &names[1],
        "--out",
        tmp("merge-twice").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("twice"),
        "{}",
        stderr(&o)
    );
    let o = psearch(&[
        "sweep",
        &configs[0],
        "--seeds",
        "2",
        "--out",
        tmp("bad-shard").to_str().unwrap(),
        "--shard",
        "4/3",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("4/3"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_grid_sweep_has_a_row_per_point_with_its_value_and_limits_and_merges_from_shards() {
    let cfg = experiment("fig7/eigen-lambda-far.toml");
    let cfg = cfg.to_str().unwrap();
    let common = [
        "--seeds",
        "2",
        "--set",
        "rollouts=6",
        "--grid",
        "explorer.beta_0=[2e-7,2e-4]",
    ];
    let full = tmp("grid-full");
    let mut args = vec!["sweep", cfg, "--out", full.to_str().unwrap()];
    args.extend(common);
    let o = psearch(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = read(&full.join("summary.csv"));
    let lines: Vec<&str> = summary.lines().collect();
    assert!(
        lines[0].starts_with("name,config,explorer.beta_0,seeds,")
            && lines[0].contains(",limits_hit_rate,"),
        "{}",
        lines[0]
    );
    assert_eq!(lines.len(), 3, "{summary}");
    assert!(
        lines[1].starts_with("eigen-lambda-far@explorer.beta_0=2e-7,eigen-lambda-far,2e-7,2,"),
        "{}",
        lines[1]
    );
    assert!(
        lines[2].starts_with("eigen-lambda-far@explorer.beta_0=0.0002,eigen-lambda-far,0.0002,2,"),
        "{}",
        lines[2]
    );
    // The two points really ran with their own beta_0: different curves.
    let curve = |p: &str| {
        read(
            &full
                .join(format!("eigen-lambda-far@explorer.beta_0={p}"))
                .join("runs.csv"),
        )
    };
    assert_ne!(curve("2e-7"), curve("0.0002"));
    assert!(read(&full.join("grid.svg")).contains("<svg"));

    let mut dirs = Vec::new();
    for i in 1..=2 {
        let d = tmp(&format!("grid-shard-{i}"));
        let shard = format!("{i}/2");
        let mut args = vec![
            "sweep",
            cfg,
            "--out",
            d.to_str().unwrap(),
            "--shard",
            &shard,
        ];
        args.extend(common);
        let o = psearch(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        dirs.push(d);
    }
    let merged = tmp("grid-merged");
    let o = psearch(&[
        "merge",
        dirs[0].to_str().unwrap(),
        dirs[1].to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&merged.join("summary.csv")), summary);
}

#[test]
fn a_grid_of_two_keys_quotes_the_run_name_so_every_row_has_the_header_s_columns() {
    let cfg = experiment("fig7/eigen-lambda-far.toml");
    let out = tmp("grid-two-keys");
    let o = psearch(&[
        "sweep",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--seeds",
        "1",
        "--set",
        "rollouts=3",
        "--grid",
        "explorer.beta_0=[2e-6]",
        "--grid",
        "updater.prior_weight=[1.0,2.0]",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = read(&out.join("summary.csv"));
    // RFC 4180 fields: a quoted field may hold commas.
    let fields = |line: &str| {
        let (mut n, mut quoted) = (1, false);
        for c in line.chars() {
            match c {
                '"' => quoted = !quoted,
                ',' if !quoted => n += 1,
                _ => {}
            }
        }
        n
    };
    let lines: Vec<&str> = summary.lines().collect();
    assert_eq!(lines.len(), 3, "{summary}");
    for l in &lines[1..] {
        assert_eq!(fields(l), fields(lines[0]), "{l}\nheader: {}", lines[0]);
        assert!(
            l.starts_with("\"eigen-lambda-far@explorer.beta_0=2e-6,updater.prior_weight="),
            "{l}"
        );
    }
}

#[test]
fn a_malformed_grid_names_the_flag_and_the_problem() {
    let o = psearch(&[
        "sweep",
        &fig3("correlated-updating"),
        "--seeds",
        "1",
        "--out",
        tmp("grid-bad").to_str().unwrap(),
        "--grid",
        "explorer.beta_0=[1,",
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("--grid") && e.contains("explorer.beta_0=[1,") && e.contains("TOML array"),
        "{e}"
    );
}

/// Every file under `dir` with its contents, to show a refused command changed nothing.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn sweep_and_merge_refuse_to_replace_results_without_force() {
    let cfg = fig3("uncorrelated-constant.toml");
    let out = tmp("no-overwrite");
    let o = psearch(&[
        "sweep",
        &cfg,
        "--seeds",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "rollouts=20",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = snapshot(&out);
    let o = psearch(&[
        "sweep",
        &cfg,
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "rollouts=20",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("already holds results") && stderr(&o).contains("--force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(snapshot(&out), before, "a refused sweep changed its folder");

    // --force replaces it whole: no seed-2 file is left beside a 2-seed manifest.
    let o = psearch(&[
        "sweep",
        &cfg,
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "rollouts=20",
        "--force",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let runs = out.join("runs/uncorrelated-constant");
    assert!(runs.join("seed-1.json").exists());
    assert!(!runs.join("seed-2.json").exists());

    // merge into an input shard, or over a sweep, is refused and changes nothing.
    let (a, b) = (tmp("shard-a"), tmp("shard-b"));
    for (dir, shard) in [(&a, "1/2"), (&b, "2/2")] {
        let o = psearch(&[
            "sweep",
            &cfg,
            "--seeds",
            "3",
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "rollouts=20",
            "--shard",
            shard,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let shard_a = snapshot(&a);
    let o = psearch(&[
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("one of the folders being merged"),
        "{}",
        stderr(&o)
    );
    assert_eq!(snapshot(&a), shard_a);
    let before = snapshot(&out);
    let o = psearch(&[
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert_eq!(snapshot(&out), before);
    let o = psearch(&[
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(runs.join("seed-2.json").exists());
}

#[test]
fn sizes_beyond_the_limits_are_refused_by_name_before_anything_is_allocated() {
    let cfg = fig3("correlated-updating.toml");
    for (set, key) in [
        ("rollouts=1000000000000000000", "rollouts:"),
        (
            "rollouts_per_update=1000000000000000000",
            "rollouts_per_update:",
        ),
        ("rollouts=9000000", "rollouts:"),
    ] {
        for cmd in ["check", "run"] {
            let out = tmp("limits");
            let mut args = vec![cmd, cfg.as_str(), "--set", set];
            let out_s = out.to_string_lossy().into_owned();
            if cmd == "run" {
                args.extend(["--out", out_s.as_str()]);
            }
            let o = psearch(&args);
            assert!(!o.status.success(), "{cmd} {set}");
            let e = stderr(&o);
            assert!(
                e.contains(key) && !e.contains("panicked"),
                "{cmd} {set}: {e}"
            );
            assert!(!out.exists(), "{cmd} {set}: a refused run made its folder");
        }
    }
    let o = psearch(&[
        "sweep",
        &cfg,
        "--seeds",
        "1000000000000000000",
        "--out",
        tmp("many-seeds").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--seeds") && !stderr(&o).contains("panicked"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn flags_and_overrides_that_are_not_valid_say_so() {
    let cfg = fig3("correlated-updating.toml");
    let o = psearch(&["check", &cfg, "--set", "explorer.beta_0=[1,"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("--set explorer.beta_0=[1,") && e.contains("not valid TOML"),
        "{e}"
    );
    assert!(
        !e.contains("correlated-updating.toml"),
        "the file is not to blame: {e}"
    );

    let out = tmp("big-seed");
    let o = psearch(&[
        "run",
        &cfg,
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "18446744073709551615",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--seed") && stderr(&o).contains("9223372036854775807"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    let o = psearch(&[
        "run",
        &cfg,
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "9223372036854775807",
        "--set",
        "rollouts=3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let o = psearch(&["check", &cfg, "--set", "explorer.clamp=[0.1]"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("explorer.clamp: invalid length 1"),
        "{}",
        stderr(&o)
    );
}
