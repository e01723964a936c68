//! Finds the shipped initial policies: the weights learned from the
//! demonstration, scaled by a factor c (a stronger or weaker swing), with c
//! found by bisection so that the initial rollout misses by a target d.
//! `cargo run --release -p psearch-tasks --example ball_in_cup_initial --
//! CONFIG.toml TARGET_MM C_LOW C_HIGH` prints c, d and the weights.

use psearch_core::Experiment;

fn d_for(path: &str, weights: &[f64]) -> Result<(f64, bool), Box<dyn std::error::Error>> {
    let list: Vec<String> = weights.iter().map(|w| format!("{w:.6}")).collect();
    let set = vec![format!("policy.weights=[{}]", list.join(", "))];
    let l = Experiment::load(path.as_ref(), &set, &registry())?;
    let mut learner = l.experiment.build(&l.context)?;
    let r = learner.step()?;
    Ok((
        r.measurement["d_mm"].as_f64().unwrap_or(f64::NAN),
        r.measurement["caught"] == true,
    ))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let path = a
        .first()
        .ok_or("usage: CONFIG TARGET_MM C_LOW C_HIGH")?
        .clone();
    let target: f64 = a.get(1).map_or(Ok(80.0), |s| s.parse())?;
    let (mut lo, mut hi): (f64, f64) = (
        a.get(2).map_or(Ok(0.9), |s| s.parse())?,
        a.get(3).map_or(Ok(1.1), |s| s.parse())?,
    );
    let l = Experiment::load(path.as_ref(), &[], &registry())?;
    let learner = l.experiment.build(&l.context)?;
    let theta0: Vec<f64> = learner.theta().iter().copied().collect();
    let scaled = |c: f64| theta0.iter().map(|w| w * c).collect::<Vec<f64>>();
    for i in 0..=10 {
        let c = lo + (hi - lo) * i as f64 / 10.0;
        let (d, caught) = d_for(&path, &scaled(c))?;
        println!("c = {c:.4}: d = {d:8.2} mm caught {caught}");
    }
    let (dlo, _) = d_for(&path, &scaled(lo))?;
    let (dhi, _) = d_for(&path, &scaled(hi))?;
    if (dlo - target).signum() == (dhi - target).signum() {
        return Err(format!("d({lo}) = {dlo}, d({hi}) = {dhi} do not bracket {target}").into());
    }
    let rising = dhi > dlo;
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let (d, _) = d_for(&path, &scaled(mid))?;
        if (d < target) == rising {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let c = 0.5 * (lo + hi);
    let w = scaled(c);
    let (d, caught) = d_for(&path, &w)?;
    println!("c = {c:.6}: d = {d:.3} mm, caught {caught}");
    let list: Vec<String> = w.iter().map(|w| format!("{w:.6}")).collect();
    println!("weights = [{}]", list.join(", "));
    Ok(())
}

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
}
