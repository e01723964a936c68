//! Loads experiment configs and prints what the initial policy does on the
//! ball-in-cup task (rollout 0, the initial mean): `cargo run --release -p
//! psearch-tasks --example ball_in_cup_check -- experiments/fig7/*.toml`.
//! With `--runs N` it also runs N seeds of each and prints the rollout of
//! the 5th consecutive catch.

use psearch_core::Experiment;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut runs = 0usize;
    let mut sets = Vec::new();
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--runs" {
            runs = args[i + 1].parse()?;
            args.drain(i..i + 2);
        } else if args[i] == "--set" {
            sets.push(args[i + 1].clone());
            args.drain(i..i + 2);
        } else {
            i += 1;
        }
    }
    for path in &args {
        let loaded = Experiment::load(path.as_ref(), &sets, &registry())?;
        let mut learner = loaded.experiment.build(&loaded.context)?;
        let r = learner.step()?;
        let m = &r.measurement;
        println!(
            "{path}: d = {:.2} mm, t_c = {:.3} s, caught {}, dev {:.2} mm, limits {}, contacts {}, snaps {}",
            m["d_mm"].as_f64().unwrap_or(f64::NAN),
            m["t_c"].as_f64().unwrap_or(f64::NAN),
            m["caught"],
            m["max_tracking_deviation_mm"].as_f64().unwrap_or(f64::NAN),
            m["limits_hit"],
            m["contacts"],
            m["string_snaps"],
        );
        if runs > 0 {
            let mut at = Vec::new();
            for seed in 0..runs {
                let mut s = sets.clone();
                s.push(format!("seed={seed}"));
                let l = Experiment::load(path.as_ref(), &s, &registry())?;
                let mut learner = l.experiment.build(&l.context)?;
                let rec = learner.run(&mut ())?;
                let ds: Vec<String> = learner
                    .rollouts()
                    .iter()
                    .step_by(
                        std::env::var("EVERY")
                            .ok()
                            .and_then(|s| s.parse().ok())
                            .unwrap_or(10),
                    )
                    .map(|r| format!("{:.0}", r.measurement["d_mm"].as_f64().unwrap_or(f64::NAN)))
                    .collect();
                println!(
                    "  seed {seed}: success at {:?} (of {}); d every 10: {}",
                    rec.success_at,
                    rec.returns.len(),
                    ds.join(" ")
                );
                at.push(rec.success_at);
            }
            let mut ok: Vec<usize> = at.iter().flatten().map(|k| k + 1).collect();
            ok.sort();
            let median = if ok.is_empty() {
                f64::NAN
            } else {
                ok[ok.len() / 2] as f64
            };
            println!(
                "  {} of {runs} succeeded; median rollouts to the 5th catch {median}",
                ok.len()
            );
        }
    }
    Ok(())
}

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
}
