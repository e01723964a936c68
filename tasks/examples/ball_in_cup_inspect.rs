//! Simulates a cup path from a CSV (`t,x,z`, uniform t) and prints the
//! measurement and the events: `cargo run -p psearch-tasks --example
//! ball_in_cup_inspect -- demo.csv [--set field=value ...]`.

use psearch_core::Trajectory;
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or("usage: ball_in_cup_inspect FILE.csv [field=value ...]")?;
    let text = std::fs::read_to_string(path)?;
    let rows: Vec<[f64; 3]> = text
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|s| s.trim().parse().unwrap_or(f64::NAN))
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let dt = rows[1][0] - rows[0][0];
    // Row 0 is t = 0; trajectory sample j is row j + 1.
    let steps = rows.len() - 1;
    let mut tr = Trajectory::zeros(steps, 2, dt);
    for j in 0..steps {
        for d in 0..2 {
            tr.positions[(j, d)] = rows[j + 1][d + 1];
            tr.velocities[(j, d)] = (rows[j + 1][d + 1] - rows[j][d + 1]) / dt;
        }
    }
    let mut table = toml::Table::new();
    for a in &args[2..] {
        let (k, v) = a.split_once('=').ok_or("expected field=value")?;
        let v: toml::Value = toml::from_str::<toml::Table>(&format!("v = {v}"))?["v"].clone();
        table.insert(k.to_string(), v);
    }
    let cfg: BallInCupConfig = toml::Value::Table(table).try_into()?;
    let task = BallInCup::new(&cfg)?;
    let (m, rec) = task.record(&tr)?;
    println!("{}", serde_json::to_string_pretty(&m)?);
    for e in &rec.events {
        println!(
            "{:8.4} {:>9?} ball ({:7.3}, {:7.3}) cup ({:7.3}, {:7.3})",
            e.t, e.kind, e.ball.x, e.ball.y, e.cup.x, e.cup.y
        );
    }
    let (mut xmin, mut xmax, mut zmin, mut zmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &rec.samples {
        xmin = xmin.min(s.commanded.x);
        xmax = xmax.max(s.commanded.x);
        zmin = zmin.min(s.commanded.y);
        zmax = zmax.max(s.commanded.y);
    }
    println!("commanded x in [{xmin:.3}, {xmax:.3}], z in [{zmin:.3}, {zmax:.3}]");
    Ok(())
}
