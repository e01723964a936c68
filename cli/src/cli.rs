//! The `psearch` command line, as a library function: a lab's binary gets
//! every subcommand (run, resume, sweep, ask/tell, rescore, render, check,
//! ...) with its own components registered next to psearch's.
//!
//! ```no_run
//! // src/main.rs of a lab's crate that defines its own components.
//! fn main() -> std::process::ExitCode {
//!     psearch::cli::main()
//! }
//! ```
//!
//! Components defined in the binary crate itself are always registered. If
//! they live in a library crate, the binary must name something of that
//! library (for example call a `pub fn link() {}` of it before
//! `psearch::cli::main()`): the linker keeps a library's typetag
//! registrations only when the binary uses the library. A run's folder can
//! be resumed only by a binary that has its components.

use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use crate::run::{RunOptions, run_experiment};
use crate::sweep::{SweepOptions, sweep};
use crate::{BuildOptions, Experiment, Registry, SyncPolicy};

#[derive(Parser)]
#[command(
    name = "psearch",
    version,
    about = "Episodic policy search for robot trajectory learning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one experiment: writes DIR/curve.csv, summary.json, config.toml, curve.svg.
    Run(RunArgs),
    /// Continue a run that was stopped (killed, crashed, power cut) from its journal; it ends
    /// with the same curve and final theta as the run left alone.
    Resume(ResumeArgs),
    /// Write the next rollout of a run executed by other software to DIR/next.json and
    /// DIR/next.csv (starting the run from --config the first time).
    Ask(AskArgs),
    /// Read the result of the rollout asked last (JSON: {"index": K, "rewards": [...]} or
    /// "log_rewards" or "measurement"), update, and write the next rollout.
    Tell(TellArgs),
    /// Recompute a run's rewards from its stored measurements with another [task] (from FILE)
    /// and replay its updates, without executing any rollout.
    Rescore(RescoreArgs),
    /// Run every config for seeds 0..N-1 in parallel: DIR/NAME/curve.csv, DIR/summary.csv,
    /// DIR/comparison.svg.
    Sweep(SweepArgs),
    /// Evaluate parameter vectors from an outside optimizer: one JSON array per line on stdin,
    /// one JSON line per vector on stdout (return, log_return, success, measurement), in order.
    Eval(EvalArgs),
    /// Combine sweep folders (the shards of one sweep) into one sweep's tables and plot.
    Merge(MergeArgs),
    /// The virtual KUKA iiwa: answers the KST protocol on a loopback port like the robot's
    /// server, and plays the camera. Serves one client, then exits when it sends `end`. Like
    /// the real KST 1.7 server it accepts no one again after a client that closes without `end`,
    /// ignores servo samples in its start-up and moves by the server's saturating step.
    IiwaSim(IiwaSimArgs),
    /// Draw a ball-in-cup rollout: cup and ball paths, the string at a few instants and the
    /// catch point (DIR/rollout.svg and .png), and its time series (DIR/rollout.csv). The initial
    /// policy by default; --from RUN takes that run's final mean, or --rollout K of it.
    Render(RenderArgs),
    /// One self-contained HTML page (DIR/report.html) of a run or sweep folder: learning
    /// curves, success and smoothness figures, the config, and for tasks that can be drawn the
    /// first rollout and the final mean side by side as animations. Never executes a robot.
    Report(ReportArgs),
    /// Validate configs: parse them and check every value of every component, without running,
    /// connecting to or moving anything.
    Check(CheckArgs),
    /// Print every registered component type (policy, explorer, updater, task) with its one-line
    /// doc and its config keys with their defaults.
    List,
}

/// `psearch run`: see [`Command`].
#[derive(clap::Args)]
struct RunArgs {
    config: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Overrides the config's seed (0 to 2^63 - 1: TOML integers are signed 64-bit).
    #[arg(long, value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    seed: Option<u64>,
    #[command(flatten)]
    overrides: Overrides,
    /// Replace a run already in DIR.
    #[arg(long)]
    force: bool,
    /// Also write DIR/report.html (`psearch report DIR`) when the run ends.
    #[arg(long)]
    report: bool,
    #[command(flatten)]
    execution: Execution,
}

/// `psearch resume`: see [`Command`].
#[derive(clap::Args)]
struct ResumeArgs {
    dir: PathBuf,
    #[command(flatten)]
    execution: Execution,
}

/// `psearch ask`: see [`Command`].
#[derive(clap::Args)]
struct AskArgs {
    dir: PathBuf,
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
}

/// `psearch tell`: see [`Command`].
#[derive(clap::Args)]
struct TellArgs {
    dir: PathBuf,
    result: PathBuf,
}

/// `psearch rescore`: see [`Command`].
#[derive(clap::Args)]
struct RescoreArgs {
    dir: PathBuf,
    #[arg(long)]
    task: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

/// `psearch sweep`: see [`Command`].
#[derive(clap::Args)]
struct SweepArgs {
    #[arg(required = true)]
    configs: Vec<PathBuf>,
    #[arg(long)]
    seeds: u64,
    #[arg(long)]
    out: PathBuf,
    // --set / --unset apply to every config.
    #[command(flatten)]
    overrides: Overrides,
    /// Worker threads, 1 to 1024 (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_THREADS))]
    threads: Option<u64>,
    /// Run only shard I of N (1-based) of the (config, seed) jobs, e.g. for a Slurm job
    /// array; combine the shards' folders with `psearch merge`.
    #[arg(long, value_name = "I/N")]
    shard: Option<crate::sweep::Shard>,
    /// Run every config at each value of a key (repeatable: the product of all grids),
    /// e.g. `--grid explorer.beta_0=[2e-7,2e-6,2e-5]`. One summary row per (config, point).
    #[arg(long = "grid", value_name = "KEY=[V,...]")]
    grid: Vec<crate::sweep::GridAxis>,
    /// Replace a sweep already in DIR (its old files are removed first).
    #[arg(long)]
    force: bool,
    /// Also write DIR/report.html (`psearch report DIR`) when the sweep ends.
    #[arg(long)]
    report: bool,
}

/// `psearch eval`: see [`Command`].
#[derive(clap::Args)]
struct EvalArgs {
    config: PathBuf,
    #[command(flatten)]
    overrides: Overrides,
    /// Write the initial theta and Sigma_0 as one JSON line and exit.
    #[arg(long)]
    initial: bool,
    /// Execute on a task that is not a simulation (a real robot), line by line.
    #[arg(long)]
    allow_robot: bool,
}

/// `psearch merge`: see [`Command`].
#[derive(clap::Args)]
struct MergeArgs {
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    #[arg(long)]
    out: PathBuf,
    /// Replace a sweep already in the output folder.
    #[arg(long)]
    force: bool,
}

/// `psearch iiwasim`: see [`Command`].
#[derive(clap::Args)]
struct IiwaSimArgs {
    #[arg(long, default_value = "127.0.0.1:30001")]
    listen: std::net::SocketAddr,
    /// Where the simulated camera listens for episode announcements.
    #[arg(long, default_value = "127.0.0.1:30002")]
    camera: std::net::SocketAddr,
    /// Run without the simulated camera (rewards then come from the operator or a file).
    #[arg(long)]
    no_camera: bool,
    /// The iiwa experiment to serve: the robot takes its tool and nominal posture, and the
    /// camera simulates ball-in-cup on the executed cup path in its frame. Without it the
    /// camera is a stand-in that reports a fixed target.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Behave as the virtual robot did before it modelled the real server: accept a new
    /// client after any disconnect, follow from the first sample, first-order lag only,
    /// `nak` for bad servo targets.
    #[arg(long)]
    lenient: bool,
    /// After `end`, accept the next client (as if the operator restarted the application on
    /// the SmartPad) instead of exiting.
    #[arg(long)]
    keep_serving: bool,
    /// A fault on every servo stream, at servo sample N (from 0): `nak@N` refuses it,
    /// `drop@N` closes the connection, `silence@N` stops replying from it on.
    #[arg(long, value_name = "MODE@N", value_parser = sim_fault)]
    fault: Option<crate::adapters::iiwa::Faults>,
}

/// `psearch render`: see [`Command`].
#[derive(clap::Args)]
struct RenderArgs {
    config: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    from: Option<PathBuf>,
    #[arg(long, requires = "from")]
    rollout: Option<usize>,
    #[command(flatten)]
    overrides: Overrides,
    /// Also animate it: DIR/rollout.gif and DIR/rollout.html (a self-contained page with
    /// play/pause, a time slider and a speed control; no network needed).
    #[arg(long)]
    animate: bool,
}

/// `psearch report`: see [`Command`].
#[derive(clap::Args)]
struct ReportArgs {
    dir: PathBuf,
    /// Where to write the page (default DIR/report.html).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `psearch check`: see [`Command`].
#[derive(clap::Args)]
struct CheckArgs {
    #[arg(required = true)]
    configs: Vec<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
}

/// `--set KEY=VALUE` and `--unset KEY`, on every command that reads a config.
#[derive(clap::Args)]
struct Overrides {
    /// Override a config value, e.g. --set explorer.beta_0=500 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Remove a config key, e.g. --unset task.reward.announce (repeatable; an error if the key
    /// does not exist; applied before every --set).
    #[arg(long = "unset", value_name = "KEY")]
    unset: Vec<String>,
}

impl Overrides {
    /// The override list the config loader takes: the unsets, then the sets.
    fn list(&self) -> Vec<String> {
        self.unset
            .iter()
            .map(|k| psearch_core::config::unset(k))
            .chain(self.set.iter().cloned())
            .collect()
    }
}

/// How `run` and `resume` execute: the operator's answers, the robot's
/// motion, the journal's syncing.
#[derive(clap::Args)]
struct Execution {
    /// Answer yes to every operator confirmation. Only for the virtual robot and tests:
    /// never use it with a real robot.
    #[arg(long)]
    yes: bool,
    /// Go through everything but the robot's motion.
    #[arg(long)]
    dry_run: bool,
    /// When the journal is synced to disk (default: every rollout for a robot or an outside
    /// executor, batched for a simulation).
    #[arg(long, value_enum)]
    journal_sync: Option<JournalSync>,
}

impl Execution {
    fn options(&self, base: BuildOptions) -> BuildOptions {
        BuildOptions {
            assume_yes: self.yes,
            dry_run: self.dry_run,
            ..base
        }
    }

    fn sync(&self) -> Option<SyncPolicy> {
        self.journal_sync.map(SyncPolicy::from)
    }
}

/// `iiwa-sim --fault MODE@N`.
fn sim_fault(s: &str) -> std::result::Result<crate::adapters::iiwa::Faults, String> {
    let (mode, n) = s.split_once('@').ok_or("expected MODE@N, e.g. nak@5")?;
    let n: usize = n.parse().map_err(|e| format!("servo sample `{n}`: {e}"))?;
    let mut f = crate::adapters::iiwa::Faults::default();
    match mode {
        "nak" => f.nak_at_sample = Some(n),
        "drop" => f.disconnect_at_sample = Some(n),
        "silence" => f.silent_from_sample = Some(n),
        other => return Err(format!("unknown fault `{other}` (nak, drop or silence)")),
    }
    Ok(f)
}

/// The most worker threads `sweep --threads` starts (more only wait on
/// each other; 100000 took minutes just to spawn).
const MAX_THREADS: u64 = 1024;

/// `--journal-sync`.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum JournalSync {
    /// Sync after every record (robots, outside executors).
    EveryRollout,
    /// Sync at most every 100 ms and at the end (simulations).
    Batched,
}

impl From<JournalSync> for SyncPolicy {
    fn from(s: JournalSync) -> Self {
        match s {
            JournalSync::EveryRollout => SyncPolicy::EveryRecord,
            JournalSync::Batched => SyncPolicy::BATCHED,
        }
    }
}

/// The command line on this process's arguments, with psearch's own
/// components ([`crate::registry()`]); returns the exit code (errors are
/// printed to stderr).
pub fn main() -> ExitCode {
    main_with(&crate::registry())
}

/// The command line with the component types of `registry`: a lab's binary
/// passes `psearch::registry().with(my_lab::register)`.
pub fn main_with(registry: &Registry) -> ExitCode {
    main_from(std::env::args_os(), registry)
}

/// The command line on `args` (the first is the program name).
pub fn main_from<I, T>(args: I, registry: &Registry) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version are not errors.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    match execute(cli, registry) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("psearch: error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, `a: b: c`, skipping a cause whose text its
/// parent's message already ends with.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn report_asked(asked: crate::external::Asked, dir: &std::path::Path) {
    match asked {
        crate::external::Asked::Next(n) => println!(
            "rollout {}: trajectory in {} and {}",
            n.index,
            dir.join("next.json").display(),
            dir.join("next.csv").display()
        ),
        crate::external::Asked::Finished(s) => println!(
            "{}: finished after {} rollouts, final return {:.6}",
            s.name,
            s.rollouts,
            s.final_return.unwrap_or(f64::NAN)
        ),
    }
}

/// A run's error; a rollout's fault also says how to redo it.
fn stopped(e: crate::Error, dir: &std::path::Path) -> anyhow::Error {
    let redo = match &e {
        crate::Error::Fault { rollout, .. } => Some(format!(
            "rollout {rollout} faulted and is not recorded; once the cause is fixed, `psearch resume {}` redoes it with the same parameters",
            dir.display()
        )),
        _ => None,
    };
    let e = anyhow::Error::new(e);
    match redo {
        Some(r) => e.context(r),
        None => e,
    }
}

fn report_dry_run(report: &crate::run::DryRunReport, dir: &std::path::Path) {
    let counts: Vec<String> = report
        .by_status
        .iter()
        .map(|(s, n)| format!("{n} {s}"))
        .collect();
    println!(
        "dry run: {} rollouts rehearsed ({}), none recorded -> {}",
        report.rehearsed,
        counts.join(", "),
        dir.join(crate::run::DRY_RUN_FILE).display()
    );
}

/// A sweep exits non-zero when any run failed, after writing the others.
fn report_failures(results: &[crate::sweep::ConfigResult], out: &std::path::Path) -> Result<()> {
    let failed = crate::sweep::failure_lines(results);
    if !failed.is_empty() {
        bail!(
            "{} run(s) failed (the others are written to {}):\n  {}",
            failed.len(),
            out.display(),
            failed.join("\n  ")
        );
    }
    Ok(())
}

/// `--report`: DIR/report.html, with its notes.
fn write_report(dir: &std::path::Path, registry: &Registry) -> Result<()> {
    let path = crate::report::default_path(dir);
    for n in crate::report::write_report(dir, &path, registry)
        .with_context(|| format!("report {}", dir.display()))?
    {
        println!("note: {n}");
    }
    println!("report -> {}", path.display());
    Ok(())
}

fn execute(cli: Cli, registry: &Registry) -> Result<()> {
    match cli.command {
        Command::Run(args) => run_command(args, registry),
        Command::Resume(args) => resume_command(args, registry),
        Command::Sweep(args) => sweep_command(args, registry),
        Command::Ask(args) => ask_command(args, registry),
        Command::Tell(args) => tell_command(args, registry),
        Command::Rescore(args) => rescore_command(args, registry),
        Command::Eval(args) => eval_command(args, registry),
        Command::Merge(args) => merge_command(args),
        Command::IiwaSim(args) => iiwa_sim_command(args, registry),
        Command::Render(args) => render_command(args, registry),
        Command::Report(args) => report_command(args, registry),
        Command::List => {
            print!("{}", registry.describe()?);
            Ok(())
        }
        Command::Check(args) => check_command(args, registry),
    }
}

fn run_command(
    RunArgs {
        config,
        out,
        seed,
        overrides,
        force,
        report,
        execution,
    }: RunArgs,
    registry: &Registry,
) -> Result<()> {
    let progress = std::io::stderr().is_terminal();

    let mut overrides = overrides.list();
    if let Some(s) = seed {
        overrides.push(format!("seed={s}"));
    }
    let mut loaded = Experiment::load(&config, &overrides, registry)?;
    loaded.context = execution.options(loaded.context);
    let mut learner = loaded
        .experiment
        .build(&loaded.context)
        .with_context(|| format!("{}", config.display()))?;
    if execution.dry_run {
        let report = crate::run::dry_run(&mut learner, &out)
            .with_context(|| format!("dry run {}", config.display()))?;
        report_dry_run(&report, &out);
        return Ok(());
    }
    let summary = run_experiment(
        &loaded,
        learner,
        &RunOptions {
            out: out.clone(),
            force,
            progress,
            sync: execution.sync(),
        },
    )
    .map_err(|e| stopped(e, &out))
    .with_context(|| {
        format!(
            "run {} (files so far are in {})",
            config.display(),
            out.display()
        )
    })?;
    println!(
        "{}: {} rollouts, final return {:.6}, {:.3} s -> {}",
        summary.name,
        summary.rollouts,
        summary.final_return.unwrap_or(f64::NAN),
        summary.wall_seconds,
        out.display()
    );
    if report {
        write_report(&out, registry)?;
    }
    Ok(())
}

fn resume_command(ResumeArgs { dir, execution }: ResumeArgs, registry: &Registry) -> Result<()> {
    let progress = std::io::stderr().is_terminal();

    let options = execution.options(BuildOptions::default());
    if execution.dry_run {
        let report = crate::run::resume_dry_run(&dir, options, registry)
            .with_context(|| format!("dry run of {}", dir.display()))?;
        report_dry_run(&report, &dir);
        return Ok(());
    }
    let summary = crate::run::resume(&dir, options, progress, execution.sync(), registry)
        .map_err(|e| stopped(e, &dir))
        .with_context(|| format!("resume {}", dir.display()))?;
    println!(
        "{}: {} rollouts, final return {:.6} -> {}",
        summary.name,
        summary.rollouts,
        summary.final_return.unwrap_or(f64::NAN),
        dir.display()
    );
    Ok(())
}

fn sweep_command(
    SweepArgs {
        configs,
        seeds,
        out,
        overrides,
        threads,
        shard,
        grid,
        force,
        report,
    }: SweepArgs,
    registry: &Registry,
) -> Result<()> {
    let progress = std::io::stderr().is_terminal();

    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n as usize)
            .build_global()
            .context("--threads")?;
    }
    let results = sweep(
        &configs,
        &SweepOptions {
            seeds,
            out: out.clone(),
            overrides: overrides.list(),
            grid,
            progress,
            shard,
            force,
        },
        registry,
    )?;
    match shard {
        None => print!(
            "{}",
            std::fs::read_to_string(out.join("summary.csv")).unwrap_or_default()
        ),
        Some(s) => println!(
            "shard {}/{} written to {}; combine all shards with `psearch merge`",
            s.index,
            s.count,
            out.display()
        ),
    }
    if report && shard.is_none() {
        write_report(&out, registry)?;
    }
    report_failures(&results, &out)?;
    Ok(())
}

fn ask_command(
    AskArgs {
        dir,
        config,
        overrides,
    }: AskArgs,
    registry: &Registry,
) -> Result<()> {
    let loaded = config
        .map(|c| Experiment::load(&c, &overrides.list(), registry))
        .transpose()?;
    report_asked(crate::external::ask(&dir, loaded.as_ref(), registry)?, &dir);
    Ok(())
}

fn tell_command(TellArgs { dir, result }: TellArgs, registry: &Registry) -> Result<()> {
    let text = std::fs::read_to_string(&result).with_context(|| format!("{}", result.display()))?;
    // Through serde_path_to_error, so an error names the key (`index: ...`).
    let parsed: crate::external::TellResult = serde_path_to_error::deserialize(
        &mut serde_json::Deserializer::from_str(&text),
    )
    .map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        match path.as_str() {
            "" | "." | "?" => anyhow::anyhow!("{}: {inner}", result.display()),
            _ => anyhow::anyhow!("{}: {path}: {inner}", result.display()),
        }
    })?;
    let asked = crate::external::tell(&dir, &parsed, registry)?;
    if let Some(f) = &parsed.fault {
        println!(
            "rollout {}: recorded as a fault ({}), not as a rollout; execute it again",
            parsed.index, f.reason
        );
    }
    report_asked(asked, &dir);
    Ok(())
}

fn rescore_command(RescoreArgs { dir, task, out }: RescoreArgs, registry: &Registry) -> Result<()> {
    let s = crate::external::rescore(&dir, &task, &out, registry)?;
    println!(
        "{}: {} rollouts, final return {:.6} -> {}",
        s.name,
        s.rollouts,
        s.final_return.unwrap_or(f64::NAN),
        out.display()
    );
    Ok(())
}

fn eval_command(
    EvalArgs {
        config,
        overrides,
        initial,
        allow_robot,
    }: EvalArgs,
    registry: &Registry,
) -> Result<()> {
    let loaded = Experiment::load(&config, &overrides.list(), registry)?;
    if initial {
        println!("{}", crate::eval::initial(&loaded)?);
        return Ok(());
    }
    let failed = crate::eval::eval(
        &loaded,
        std::io::BufReader::new(std::io::stdin()),
        std::io::stdout().lock(),
        &crate::eval::EvalOptions { allow_robot },
    )?;
    if failed > 0 {
        bail!("{failed} line(s) could not be evaluated (each is answered with its error)");
    }
    Ok(())
}

fn merge_command(MergeArgs { dirs, out, force }: MergeArgs) -> Result<()> {
    let results = crate::sweep::merge(&dirs, &out, force)?;
    print!(
        "{}",
        std::fs::read_to_string(out.join("summary.csv")).unwrap_or_default()
    );
    report_failures(&results, &out)?;
    Ok(())
}

fn iiwa_sim_command(
    IiwaSimArgs {
        listen,
        camera,
        no_camera,
        config,
        lenient,
        keep_serving,
        fault,
    }: IiwaSimArgs,
    registry: &Registry,
) -> Result<()> {
    let mut options = match config {
        Some(c) => crate::virtual_camera::sim_options_for(&Experiment::load(&c, &[], registry)?)?,
        None => crate::adapters::iiwa::SimOptions::default(),
    };
    if lenient {
        options.behaviour = crate::adapters::iiwa::KstBehaviour::lenient();
    }
    options.behaviour.keep_serving = keep_serving;
    if let Some(f) = fault {
        options.faults = f;
    }
    if no_camera {
        options.camera = None;
        options.camera_listen = None;
    } else {
        options.camera_listen = Some(camera);
    }
    // `serve` says where it listens once it is bound: a refused
    // address or a busy port is then the only thing printed.
    crate::adapters::iiwa::sim::serve(listen, options).context("iiwa-sim")?;
    Ok(())
}

fn render_command(
    RenderArgs {
        config,
        out,
        from,
        rollout,
        overrides,
        animate,
    }: RenderArgs,
    registry: &Registry,
) -> Result<()> {
    let loaded = Experiment::load(&config, &overrides.list(), registry)?;
    let theta = match (&from, rollout) {
        (None, _) => None,
        (Some(run), Some(k)) => {
            let r = crate::run::reopen(run, BuildOptions::default(), registry)?;
            let theta = r.learner.rollouts().get(k).map(|r| r.theta.clone());
            Some(theta.with_context(|| format!("{} has no rollout {k}", run.display()))?)
        }
        (Some(run), None) => Some(
            crate::run::reopen(run, BuildOptions::default(), registry)?
                .learner
                .theta()
                .clone(),
        ),
    };
    // A render that is refused (wrong task, a theta of another
    // policy) leaves no folder it made behind.
    let made = !out.exists();
    std::fs::create_dir_all(&out).with_context(|| format!("{}", out.display()))?;
    let label = match (&from, rollout) {
        (None, _) => "the initial mean".to_string(),
        (Some(_), Some(k)) => format!("rollout {k}"),
        (Some(_), None) => "the final mean".to_string(),
    };
    let m = crate::report::render_files(&loaded, theta.as_ref(), &out, &label, animate)
        .with_context(|| match &from {
            Some(run) => format!("render {} from {}", config.display(), run.display()),
            None => format!("render {}", config.display()),
        });
    if m.is_err() && made {
        // Only removes the folder while it is still empty.
        let _ = std::fs::remove_dir(&out);
    }
    let m = m?;
    println!(
        "d = {:.1} mm at t_c = {:.3} s, caught: {} -> {} (.svg, .png, .csv{})",
        m.d_mm,
        m.t_c,
        m.caught,
        out.join("rollout").display(),
        if animate { ", .gif, .html" } else { "" }
    );
    Ok(())
}

fn report_command(ReportArgs { dir, out }: ReportArgs, registry: &Registry) -> Result<()> {
    let path = out.unwrap_or_else(|| crate::report::default_path(&dir));
    let notes = crate::report::write_report(&dir, &path, registry)
        .with_context(|| format!("report {}", dir.display()))?;
    for n in notes {
        println!("note: {n}");
    }
    println!("report -> {}", path.display());
    Ok(())
}

fn check_command(CheckArgs { configs, overrides }: CheckArgs, registry: &Registry) -> Result<()> {
    crate::sweep::load_all(&configs, &overrides.list(), registry)?;
    for c in &configs {
        println!("ok: {}", c.display());
    }
    Ok(())
}
