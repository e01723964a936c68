//! Designs the shipped ball-in-cup demonstration (experiments/ball-in-cup/demo.csv).
//!
//! A human demonstration is a smooth cup motion. Here it is a uniform cubic
//! B-spline in x and z (control points every ~0.27 s, the first and last
//! repeated so the cup starts and ends at rest), found by a small evolution
//! strategy on the simulator: catch the ball, keep the commanded motion well
//! inside the robot's limits (80 %), and prefer small motions. Run with
//! `cargo run --release -p psearch-tasks --example ball_in_cup_demo -- OUT.csv [SEED]`.

use psearch_core::Trajectory;
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

const T: f64 = 3.5;
const DT: f64 = 0.01;
const N: usize = 14; // control points per dimension, the first and last fixed
const START: [f64; 2] = [0.0, 0.0];
/// Where the demonstration starts in the robot's base frame (x forward, z up).
const OFFSET: [f64; 2] = [0.5, 0.6];

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next().max(1e-300), self.next());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Control points (x then z, interior only) -> position, velocity at t.
fn spline(params: &[f64], t: f64) -> ([f64; 2], [f64; 2]) {
    let inner = N - 2;
    let mut out = ([0.0; 2], [0.0; 2]);
    for d in 0..2 {
        let mut pts = vec![START[d]; 3];
        pts.extend((0..inner).map(|i| START[d] + params[d * inner + i]));
        // The end: rest at the last interior point's neighbour, repeated.
        let last = START[d] + params[d * inner + inner - 1];
        pts.extend([last, last]);
        let segs = pts.len() - 3;
        let h = T / segs as f64;
        let s = (t / h).clamp(0.0, segs as f64 - 1e-12);
        let j = s.floor() as usize;
        let u = s - j as f64;
        let (p0, p1, p2, p3) = (pts[j], pts[j + 1], pts[j + 2], pts[j + 3]);
        let b = [
            (1.0 - u).powi(3) / 6.0,
            (3.0 * u.powi(3) - 6.0 * u * u + 4.0) / 6.0,
            (-3.0 * u.powi(3) + 3.0 * u * u + 3.0 * u + 1.0) / 6.0,
            u.powi(3) / 6.0,
        ];
        let db = [
            -(1.0 - u).powi(2) / 2.0,
            (9.0 * u * u - 12.0 * u) / 6.0,
            (-9.0 * u * u + 6.0 * u + 3.0) / 6.0,
            u * u / 2.0,
        ];
        out.0[d] = b[0] * p0 + b[1] * p1 + b[2] * p2 + b[3] * p3;
        out.1[d] = (db[0] * p0 + db[1] * p1 + db[2] * p2 + db[3] * p3) / h;
    }
    out
}

fn trajectory(params: &[f64]) -> Trajectory {
    let steps = (T / DT).round() as usize;
    let mut tr = Trajectory::zeros(steps, 2, DT);
    for j in 0..steps {
        let (p, v) = spline(params, (j + 1) as f64 * DT);
        for d in 0..2 {
            tr.positions[(j, d)] = p[d];
            tr.velocities[(j, d)] = v[d];
        }
    }
    tr
}

fn score(task: &BallInCup, params: &[f64]) -> (f64, f64, bool) {
    let tr = trajectory(params);
    let Ok(m) = task.evaluate(&tr) else {
        return (f64::NEG_INFINITY, f64::NAN, false);
    };
    let cfg = BallInCupConfig::default();
    let over_v = (m.peak_commanded_speed / (0.8 * cfg.max_velocity) - 1.0).max(0.0);
    let over_a = (m.peak_commanded_acceleration / (0.8 * cfg.max_acceleration) - 1.0).max(0.0);
    let size: f64 = params.iter().map(|p| p * p).sum::<f64>();
    let mut f =
        -0.01 * m.d_mm.abs().min(400.0).powi(2) / 10.0 - 1000.0 * (over_v + over_a) - 20.0 * size;
    // The catch should happen within the movement, not in the settle time.
    f -= 200.0 * (m.t_c - 3.1).max(0.0);
    if m.caught && m.catch_time.is_some_and(|t| t <= 3.3) {
        f += 100.0;
    }
    (f, m.d_mm, m.caught)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "demo.csv".into());
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let task = BallInCup::new(&BallInCupConfig::default()).expect("default config is valid");
    let inner = N - 2;
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
    // Start: pumping at the pendulum's frequency with a growing amplitude.
    let f0 = (9.81f64 / 0.34).sqrt() / (2.0 * std::f64::consts::PI);
    let seg = T / (N + 1 - 3) as f64;
    let mut best: Vec<f64> = (0..2 * inner)
        .map(|k| {
            let (d, i) = (k / inner, k % inner);
            let t = (i as f64 + 1.5) * seg;
            if d == 0 {
                0.02 * (1.0 + t) * (2.0 * std::f64::consts::PI * f0 * t).sin()
            } else {
                0.0
            }
        })
        .collect();
    let (mut fbest, mut dbest, mut cbest) = score(&task, &best);
    let mut sigma = 0.03;
    for it in 0..6000 {
        let cand: Vec<f64> = best.iter().map(|b| b + sigma * rng.normal()).collect();
        let (f, d, c) = score(&task, &cand);
        if f > fbest {
            best = cand;
            (fbest, dbest, cbest) = (f, d, c);
            sigma *= 1.5;
        } else {
            sigma *= 0.9;
        }
        sigma = sigma.clamp(0.002, 0.08);
        if it % 250 == 0 {
            eprintln!("{it:5} f {fbest:10.2} d {dbest:8.2} mm caught {cbest} sigma {sigma:.4}");
        }
    }
    eprintln!("final: f {fbest:.2} d {dbest:.2} mm caught {cbest}");
    let mut csv = String::from("t,x,z\n");
    let rows = (T / DT).round() as usize;
    for j in 0..=rows {
        let t = j as f64 * DT;
        let (p, _) = spline(&best, t);
        // Searched about the origin, written in the robot's frame.
        csv.push_str(&format!(
            "{t:.3},{:.6},{:.6}\n",
            p[0] + OFFSET[0],
            p[1] + OFFSET[1]
        ));
    }
    std::fs::write(&out, csv).expect("write the demo");
    eprintln!("wrote {out}");
}
