//! experiments/slurm/fig3-array.sh under a fake `sbatch` (the SLURM_*
//! variables a real array task gets, set by hand): submitted from another
//! folder, its two shards merge into exactly the unsharded sweep; a killed
//! shard rerun alone skips the runs it finished; merge names a missing or
//! unfinished shard.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

use psearch_test_support::{read, stderr, temp_dir, workspace};

const FAKE_SBATCH: &str = r#"#!/bin/bash
# Runs each array task of the job in turn, as Slurm would on one node.
set -euo pipefail
echo "$@" >> "$FAKE_SBATCH_LOG"
for a in "$@"; do
    case $a in
        --chdir=*) chdir=${a#*=} ;;
        --array=*) array=${a#*=} ;;
        --export=*) exports=${a#*=} ;;
        --output=*) ;;
        *) script=$a ;;
    esac
done
IFS=, read -ra vars <<< "$exports"
for v in "${vars[@]}"; do [ "$v" = ALL ] || export "$v"; done
case $array in
    *-*) first=${array%-*}; last=${array#*-} ;;
    *) first=$array; last=$array ;;
esac
for i in $(seq "$first" "$last"); do
    (cd "$chdir" && SLURM_JOB_ID=7 SLURM_ARRAY_TASK_ID=$i SLURM_CPUS_PER_TASK=1 bash "$script")
done
"#;

struct Cluster {
    root: PathBuf,
    out: PathBuf,
}

impl Cluster {
    fn new(name: &str) -> Self {
        let root = temp_dir("slurm", name);
        let bin = root.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        let sbatch = bin.join("sbatch");
        std::fs::write(&sbatch, FAKE_SBATCH).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).unwrap();
        Cluster {
            out: root.join("out"),
            root,
        }
    }

    /// `bash fig3-array.sh ARGS` from a folder outside the repository.
    fn submit(&self, args: &[&str]) -> Output {
        let path = format!(
            "{}:{}",
            self.root.join("bin").display(),
            std::env::var("PATH").unwrap_or_default()
        );
        Command::new("bash")
            .arg(workspace().join("experiments/slurm/fig3-array.sh"))
            .args(args)
            .current_dir(&self.root)
            .env("PATH", path)
            .env("SHARDS", "2")
            .env("SEEDS", "2")
            .env("OUT", &self.out)
            .env("PSEARCH", env!("CARGO_BIN_EXE_psearch"))
            .env("FAKE_SBATCH_LOG", self.root.join("sbatch.log"))
            .env_remove("SLURM_JOB_ID")
            .env_remove("SLURM_ARRAY_TASK_ID")
            .output()
            .unwrap()
    }

    fn shard(&self, i: usize) -> PathBuf {
        self.out.join(format!("shard-{i}"))
    }

    fn merge(&self, shards: &[usize], into: &Path) -> Output {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_psearch"));
        cmd.arg("merge");
        for &i in shards {
            cmd.arg(self.shard(i));
        }
        cmd.arg("--out").arg(into).output().unwrap()
    }
}

fn files_with_times(dir: &Path) -> Vec<(PathBuf, Vec<u8>, SystemTime)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let t = std::fs::metadata(&p).unwrap().modified().unwrap();
            (p.clone(), std::fs::read(&p).unwrap(), t)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn the_shipped_array_script_runs_merges_and_reruns_a_killed_shard() {
    let cluster = Cluster::new("array");
    let o = cluster.submit(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&cluster.root.join("sbatch.log")).contains("--array=1-2"));

    // The merged shards are the unsharded sweep.
    let full = cluster.root.join("full");
    let configs: Vec<PathBuf> = [
        "correlated-constant",
        "correlated-updating",
        "uncorrelated-constant",
        "uncorrelated-updating",
    ]
    .iter()
    .map(|n| workspace().join(format!("experiments/fig3/{n}.toml")))
    .collect();
    let o = Command::new(env!("CARGO_BIN_EXE_psearch"))
        .arg("sweep")
        .args(&configs)
        .args(["--seeds", "2", "--out"])
        .arg(&full)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let merged = cluster.root.join("merged");
    let o = cluster.merge(&[1, 2], &merged);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        read(&merged.join("summary.csv")),
        read(&full.join("summary.csv"))
    );

    // Merge names a missing shard.
    let o = cluster.merge(&[1], &cluster.root.join("half"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("shard 2/2 missing"), "{}", stderr(&o));

    // Shard 2 killed midway: one run not stored, the manifest not complete.
    let runs = cluster.shard(2).join("runs/correlated-updating");
    let lost = std::fs::read_dir(&runs)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::remove_file(&lost).unwrap();
    let manifest = cluster.shard(2).join("sweep.json");
    let killed = read(&manifest).replace("\"complete\": true", "\"complete\": false");
    assert!(killed.contains("\"complete\": false"), "{killed}");
    std::fs::write(&manifest, killed).unwrap();
    let o = cluster.merge(&[1, 2], &cluster.root.join("early"));
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("shard 2/2 did not finish"),
        "{}",
        stderr(&o)
    );

    // Rerun shard 2 alone: its finished runs are kept as they were, the lost one is redone.
    let kept: Vec<_> = ["correlated-constant", "uncorrelated-updating"]
        .iter()
        .flat_map(|n| files_with_times(&cluster.shard(2).join("runs").join(n)))
        .collect();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let o = cluster.submit(&["2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&cluster.root.join("sbatch.log")).contains("--array=2 "));
    assert!(lost.exists());
    let after: Vec<_> = ["correlated-constant", "uncorrelated-updating"]
        .iter()
        .flat_map(|n| files_with_times(&cluster.shard(2).join("runs").join(n)))
        .collect();
    assert_eq!(after, kept, "a finished run was redone");
    let merged_again = cluster.root.join("merged-again");
    let o = cluster.merge(&[1, 2], &merged_again);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        read(&merged_again.join("summary.csv")),
        read(&full.join("summary.csv"))
    );
}

#[test]
fn a_job_that_is_not_an_array_task_or_runs_elsewhere_says_how_to_submit_it() {
    let o = Command::new("bash")
        .arg(workspace().join("experiments/slurm/fig3-array.sh"))
        .env("SLURM_JOB_ID", "7")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an array task"), "{}", stderr(&o));
    // An array task outside the repository says where it should run.
    let o = Command::new("bash")
        .arg(workspace().join("experiments/slurm/fig3-array.sh"))
        .current_dir(std::env::temp_dir())
        .env("SLURM_JOB_ID", "7")
        .env("SLURM_ARRAY_TASK_ID", "1")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--chdir"), "{}", stderr(&o));
}
