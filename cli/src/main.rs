//! The `psearch` command line.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use psearch::run::{RunOptions, run};
use psearch::sweep::{SweepOptions, sweep};
use psearch::{BuildContext, Experiment};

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
    Run {
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Overrides the config's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override a config value, e.g. --set explorer.beta_0=500 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Replace a run already in DIR.
        #[arg(long)]
        force: bool,
        /// Answer yes to every operator confirmation. Only for the virtual robot and tests:
        /// never use it with a real robot.
        #[arg(long)]
        yes: bool,
        /// Go through everything but the robot's motion.
        #[arg(long)]
        dry_run: bool,
    },
    /// Run every config for seeds 0..N-1 in parallel: DIR/NAME/curve.csv, DIR/summary.csv,
    /// DIR/comparison.svg.
    Sweep {
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        #[arg(long)]
        seeds: u64,
        #[arg(long)]
        out: PathBuf,
        /// Override a value in every config (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Validate configs (parse and build every component) without running anything.
    Check {
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
}

fn main() -> ExitCode {
    psearch::link_components();
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("psearch: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    let progress = std::io::stderr().is_terminal();
    match cli.command {
        Command::Run {
            config,
            out,
            seed,
            mut overrides,
            force,
            yes,
            dry_run,
        } => {
            if let Some(s) = seed {
                overrides.push(format!("seed={s}"));
            }
            let mut loaded = Experiment::load(&config, &overrides)?;
            loaded.context = BuildContext {
                assume_yes: yes,
                dry_run,
                ..loaded.context
            };
            let learner = loaded
                .experiment
                .build(&loaded.context)
                .with_context(|| format!("{}", config.display()))?;
            let summary = run(
                &loaded,
                learner,
                &RunOptions {
                    out: out.clone(),
                    force,
                    progress,
                },
            )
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
        }
        Command::Sweep {
            configs,
            seeds,
            out,
            overrides,
            threads,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()
                    .context("--threads")?;
            }
            let results = sweep(
                &configs,
                &SweepOptions {
                    seeds,
                    out: out.clone(),
                    overrides,
                    progress,
                },
            )?;
            let text = std::fs::read_to_string(out.join("summary.csv")).unwrap_or_default();
            print!("{text}");
            let failed: Vec<String> = results
                .iter()
                .flat_map(|r| {
                    r.failures
                        .iter()
                        .map(move |(s, e)| format!("{} seed {s}: {e}", r.name))
                })
                .collect();
            if !failed.is_empty() {
                bail!(
                    "{} run(s) failed (the others are written to {}):\n  {}",
                    failed.len(),
                    out.display(),
                    failed.join("\n  ")
                );
            }
        }
        Command::Check { configs, overrides } => {
            psearch::sweep::load_all(&configs, &overrides)?;
            for c in &configs {
                println!("ok: {}", c.display());
            }
        }
    }
    Ok(())
}
