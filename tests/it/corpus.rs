//! The corpus of bad (and a few legitimate) inputs in `tests/corpus/`: one
//! folder per case, holding its input files and a `case.toml`:
//!
//! ```toml
//! args = ["run", "config.toml", "--out", "out"]   # the command under test
//! exit = "failure"                 # "success", "failure" (1) or "usage" (2)
//! stderr = "rollouts:"             # substring(s) stderr must contain
//! stderr_any = ["a", "b"]         # it must contain at least one of these
//! stderr_not = ["config.toml"]     # substring(s) it must not contain
//! stdout = "ok:"                   # substring(s) stdout must contain
//! cwd = "elsewhere"                # working dir of the command (default: the case)
//! setup = [["run", "config.toml", "--out", "out"]]   # commands run first
//! unchanged = ["out"]              # files (or folders) byte-identical across the command
//! absent = ["out"]                 # paths that must not exist afterwards
//! present = ["out/summary.json"]   # paths that must exist afterwards
//! known = "why it fails today"     # an expected failure, reported when it passes
//!
//! [[prepare]]                      # file edits after setup, before the command
//! truncate = "out/journal.jsonl"
//! drop = 1
//! ```
//!
//! Each case is copied to a temp dir and run there with a timeout (a hang
//! fails). Every case also checks that nothing panicked or aborted. A
//! setup command is a list of arguments (it must succeed) or a table
//! `{ args = [...], exit = "failure" }`. `{port}` in any argument is
//! replaced by a loopback TCP port this runner holds open (a busy port).
//! `CORPUS=NAME` runs only the cases whose folder name contains NAME.

use std::collections::BTreeMap;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    args: Vec<String>,
    exit: Exit,
    #[serde(default)]
    stderr: Strings,
    #[serde(default)]
    stderr_any: Strings,
    #[serde(default)]
    stderr_not: Strings,
    #[serde(default)]
    stdout: Strings,
    #[serde(default)]
    cwd: Option<String>,
    #[serde(default)]
    setup: Vec<Setup>,
    #[serde(default)]
    prepare: Vec<Edit>,
    #[serde(default)]
    unchanged: Vec<String>,
    #[serde(default)]
    absent: Vec<String>,
    #[serde(default)]
    present: Vec<String>,
    #[serde(default)]
    known: Option<String>,
    /// Seconds before the command counts as hung (default 20).
    #[serde(default)]
    timeout: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Exit {
    Success,
    Failure,
    Usage,
}

impl Exit {
    fn code(self) -> i32 {
        match self {
            Exit::Success => 0,
            Exit::Failure => 1,
            Exit::Usage => 2,
        }
    }
}

fn success() -> Exit {
    Exit::Success
}

#[derive(Debug, Default, Deserialize)]
#[serde(untagged)]
enum Strings {
    #[default]
    None,
    One(String),
    Many(Vec<String>),
}

impl Strings {
    fn list(&self) -> Vec<&str> {
        match self {
            Strings::None => vec![],
            Strings::One(s) => vec![s.as_str()],
            Strings::Many(v) => v.iter().map(String::as_str).collect(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Setup {
    Args(Vec<String>),
    Command {
        args: Vec<String>,
        #[serde(default = "success")]
        exit: Exit,
        #[serde(default)]
        cwd: Option<String>,
    },
}

/// One file edit; exactly one of the path keys is given.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Edit {
    /// Replace the file's contents with `text` (repeated `repeat` times).
    write: Option<String>,
    /// Append `text` (repeated `repeat` times).
    append: Option<String>,
    /// Drop the last `drop` bytes, keep the first `keep` bytes, or keep the
    /// first `lines` lines (each with its newline).
    truncate: Option<String>,
    /// Replace the first occurrence of `from` by `to` (it must occur).
    replace: Option<String>,
    /// Copy this file to `to`.
    copy: Option<String>,
    /// Remove this file or folder.
    remove: Option<String>,
    /// Create this folder.
    mkdir: Option<String>,
    /// Create a symbolic link at `at` pointing to this target.
    symlink: Option<String>,
    /// Set this path's permission bits to `mode`.
    chmod: Option<String>,
    /// Repeat line `line` (1-based) of this file right after itself.
    duplicate: Option<String>,
    text: Option<String>,
    repeat: Option<usize>,
    drop: Option<usize>,
    keep: Option<usize>,
    lines: Option<usize>,
    from: Option<String>,
    to: Option<String>,
    at: Option<String>,
    mode: Option<u32>,
    line: Option<usize>,
}

impl Edit {
    fn apply(&self, root: &Path) -> Result<(), String> {
        let p = |s: &String| root.join(s);
        let err = |what: &str, e: std::io::Error| format!("edit {what}: {e}");
        let text = || {
            self.text
                .clone()
                .unwrap_or_default()
                .repeat(self.repeat.unwrap_or(1))
        };
        if let Some(f) = &self.write {
            std::fs::write(p(f), text()).map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.append {
            use std::io::Write as _;
            std::fs::OpenOptions::new()
                .append(true)
                .create(true)
                .open(p(f))
                .and_then(|mut h| h.write_all(text().as_bytes()))
                .map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.truncate {
            let mut bytes = std::fs::read(p(f)).map_err(|e| err(f, e))?;
            let keep = match (self.drop, self.keep, self.lines) {
                (Some(d), None, None) => bytes.len().checked_sub(d).ok_or("drop > file length")?,
                (None, Some(k), None) => k.min(bytes.len()),
                (None, None, Some(n)) => bytes
                    .iter()
                    .enumerate()
                    .filter(|(_, b)| **b == b'\n')
                    .nth(n.wrapping_sub(1))
                    .map_or(if n == 0 { 0 } else { bytes.len() }, |(i, _)| i + 1),
                _ => return Err(format!("truncate {f}: give one of `drop`, `keep`, `lines`")),
            };
            bytes.truncate(keep);
            std::fs::write(p(f), bytes).map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.replace {
            let old = std::fs::read_to_string(p(f)).map_err(|e| err(f, e))?;
            let from = self.from.as_deref().ok_or("replace needs `from`")?;
            if !old.contains(from) {
                return Err(format!("replace {f}: `{from}` does not occur"));
            }
            let new = old.replacen(from, self.to.as_deref().unwrap_or(""), 1);
            std::fs::write(p(f), new).map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.copy {
            let to = self.to.as_ref().ok_or("copy needs `to`")?;
            std::fs::copy(p(f), p(to)).map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.remove {
            let path = p(f);
            if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            }
            .map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.mkdir {
            std::fs::create_dir_all(p(f)).map_err(|e| err(f, e))?;
        } else if let Some(target) = &self.symlink {
            let at = self.at.as_ref().ok_or("symlink needs `at`")?;
            std::os::unix::fs::symlink(target, p(at)).map_err(|e| err(at, e))?;
        } else if let Some(f) = &self.chmod {
            use std::os::unix::fs::PermissionsExt as _;
            let mode = self.mode.ok_or("chmod needs `mode`")?;
            std::fs::set_permissions(p(f), std::fs::Permissions::from_mode(mode))
                .map_err(|e| err(f, e))?;
        } else if let Some(f) = &self.duplicate {
            let old = std::fs::read_to_string(p(f)).map_err(|e| err(f, e))?;
            let n = self.line.ok_or("duplicate needs `line`")?;
            let mut lines: Vec<&str> = old.split_inclusive('\n').collect();
            let l = *lines.get(n.wrapping_sub(1)).ok_or("no such line")?;
            lines.insert(n, l);
            std::fs::write(p(f), lines.concat()).map_err(|e| err(f, e))?;
        } else {
            return Err("an edit without an operation".into());
        }
        Ok(())
    }
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// Every file under `path` (or the file itself) with its bytes; a missing
/// path is recorded as missing.
fn snapshot(path: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut out = BTreeMap::new();
    fn walk(p: &Path, out: &mut BTreeMap<PathBuf, Option<Vec<u8>>>) {
        match std::fs::symlink_metadata(p) {
            Err(_) => {
                out.insert(p.to_path_buf(), None);
            }
            Ok(m) if m.is_dir() => {
                let mut names: Vec<_> = std::fs::read_dir(p)
                    .map(|d| d.flatten().map(|e| e.path()).collect())
                    .unwrap_or_default();
                names.sort();
                out.insert(p.to_path_buf(), Some(b"<dir>".to_vec()));
                for n in names {
                    walk(&n, out);
                }
            }
            Ok(_) => {
                out.insert(p.to_path_buf(), std::fs::read(p).ok());
            }
        }
    }
    walk(path, &mut out);
    out
}

struct Ran {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    hung: bool,
}

fn run(args: &[String], cwd: &Path, port: u16, timeout: Duration) -> Ran {
    let args: Vec<String> = args
        .iter()
        .map(|a| a.replace("{port}", &port.to_string()))
        .collect();
    let err_path = std::env::temp_dir().join(format!(
        "psearch-corpus-stderr-{}-{}",
        std::process::id(),
        port
    ));
    let out_file = std::fs::File::create(err_path.with_extension("out")).unwrap();
    let err_file = std::fs::File::create(&err_path).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_psearch"))
        .args(&args)
        .current_dir(cwd)
        .env_remove("RUST_BACKTRACE")
        .stdin(Stdio::null())
        .stdout(out_file)
        .stderr(err_file)
        .spawn()
        .expect("the psearch binary starts");
    let start = Instant::now();
    let mut hung = false;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            hung = true;
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let stdout = String::from_utf8_lossy(&std::fs::read(err_path.with_extension("out")).unwrap())
        .into_owned();
    let stderr = String::from_utf8_lossy(&std::fs::read(&err_path).unwrap()).into_owned();
    let _ = std::fs::remove_file(err_path.with_extension("out"));
    let _ = std::fs::remove_file(&err_path);
    Ran {
        code: status.and_then(|s| s.code()),
        stdout,
        stderr,
        hung,
    }
}

/// What went wrong with a case (empty: it behaved as expected).
fn check_case(dir: &Path, work: &Path) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(dir.join("case.toml")).map_err(|e| e.to_string())?;
    let case: Case = toml::from_str(&text).map_err(|e| format!("case.toml: {e}"))?;
    copy_tree(dir, work);
    std::fs::remove_file(work.join("case.toml")).unwrap();
    // Held open for the whole case: `{port}` is a busy loopback port.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let timeout = Duration::from_secs(case.timeout.unwrap_or(20));
    for s in &case.setup {
        let (args, exit, cwd) = match s {
            Setup::Args(a) => (a, Exit::Success, None),
            Setup::Command { args, exit, cwd } => (args, *exit, cwd.as_ref()),
        };
        let r = run(
            args,
            &cwd.map_or(work.to_path_buf(), |c| work.join(c)),
            port,
            timeout,
        );
        if r.code != Some(exit.code()) {
            return Err(format!(
                "setup {args:?} exited {:?} (expected {exit:?}): {}",
                r.code, r.stderr
            ));
        }
    }
    for e in &case.prepare {
        e.apply(work)?;
    }
    let before: Vec<_> = case
        .unchanged
        .iter()
        .map(|u| snapshot(&work.join(u)))
        .collect();
    let cwd = case
        .cwd
        .as_ref()
        .map_or(work.to_path_buf(), |c| work.join(c));
    let started = Instant::now();
    let r = run(&case.args, &cwd, port, timeout);
    drop(listener);
    let mut wrong = Vec::new();
    let secs = started.elapsed().as_secs_f64();
    if r.hung {
        wrong.push(format!("hung: killed after {secs:.0} s"));
    } else if r.code != Some(case.exit.code()) {
        wrong.push(format!(
            "exited {:?}, expected {:?} ({})",
            r.code,
            case.exit,
            if r.code.is_none() {
                "killed by a signal: an abort"
            } else {
                "wrong exit"
            }
        ));
    }
    for bad in ["panicked", "RUST_BACKTRACE", "memory allocation of"] {
        if r.stderr.contains(bad) {
            wrong.push(format!("stderr contains {bad:?}"));
        }
    }
    for s in case.stderr.list() {
        // `{port}` in a pattern is the busy port, as in the arguments.
        let s = s.replace("{port}", &port.to_string());
        if !r.stderr.contains(&s) {
            wrong.push(format!("stderr lacks {s:?}"));
        }
    }
    let any = case.stderr_any.list();
    if !any.is_empty() && !any.iter().any(|s| r.stderr.contains(s)) {
        wrong.push(format!("stderr has none of {any:?}"));
    }
    for s in case.stderr_not.list() {
        if r.stderr.contains(s) {
            wrong.push(format!("stderr contains {s:?}, which it must not"));
        }
    }
    for s in case.stdout.list() {
        if !r.stdout.contains(s) {
            wrong.push(format!("stdout lacks {s:?}"));
        }
    }
    for (u, b) in case.unchanged.iter().zip(before) {
        let after = snapshot(&work.join(u));
        if after != b {
            let changed: Vec<_> = b
                .keys()
                .chain(after.keys())
                .filter(|k| b.get(*k) != after.get(*k))
                .map(|k| k.strip_prefix(work).unwrap_or(k).display().to_string())
                .collect();
            wrong.push(format!("changed: {}", changed.join(", ")));
        }
    }
    for a in &case.absent {
        if std::fs::symlink_metadata(work.join(a)).is_ok() {
            wrong.push(format!("{a} exists"));
        }
    }
    for p in &case.present {
        if std::fs::symlink_metadata(work.join(p)).is_err() {
            wrong.push(format!("{p} is missing"));
        }
    }
    if !wrong.is_empty() {
        wrong.push(format!(
            "stderr was: {}",
            r.stderr.chars().take(600).collect::<String>()
        ));
    }
    match &case.known {
        None => Ok(wrong),
        Some(why) if wrong.is_empty() => Ok(vec![format!(
            "marked known ({why}) but now behaves as expected: remove its `known`"
        )]),
        Some(_) => Ok(vec![]),
    }
}

#[test]
fn every_case_of_the_corpus_behaves_as_its_case_toml_says() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let filter = std::env::var("CORPUS").ok();
    let mut cases: Vec<PathBuf> = std::fs::read_dir(&corpus)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("case.toml").is_file())
        .filter(|p| {
            filter
                .as_deref()
                .is_none_or(|f| p.file_name().unwrap().to_string_lossy().contains(f))
        })
        .collect();
    cases.sort();
    if filter.is_none() {
        assert!(cases.len() >= 150, "only {} cases", cases.len());
    }
    let scratch = std::env::temp_dir().join(format!("psearch-corpus-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let queue = Mutex::new(cases.iter());
    let failures = Mutex::new(Vec::new());
    let known = Mutex::new(Vec::new());
    let started = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..3 {
            s.spawn(|| {
                loop {
                    let Some(dir) = queue.lock().unwrap().next() else {
                        break;
                    };
                    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
                    let work = scratch.join(&name);
                    let is_known = std::fs::read_to_string(dir.join("case.toml"))
                        .is_ok_and(|t| t.lines().any(|l| l.starts_with("known")));
                    let result = check_case(dir, &work);
                    match result {
                        Ok(w) if w.is_empty() => {
                            if is_known {
                                known.lock().unwrap().push(name.clone());
                            }
                            let _ = std::fs::remove_dir_all(&work);
                        }
                        Ok(w) => failures
                            .lock()
                            .unwrap()
                            .push(format!("{name}:\n    {}", w.join("\n    "))),
                        Err(e) => failures
                            .lock()
                            .unwrap()
                            .push(format!("{name}: the case itself is broken: {e}")),
                    }
                }
            });
        }
    });
    let _ = std::fs::remove_dir_all(&scratch);
    let known = known.into_inner().unwrap();
    eprintln!(
        "corpus: {} cases in {:.1} s; {} known failures still failing: {}",
        cases.len(),
        started.elapsed().as_secs_f64(),
        known.len(),
        known.join(", ")
    );
    let failures = failures.into_inner().unwrap();
    assert!(
        failures.is_empty(),
        "{} of {} corpus cases misbehaved:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
