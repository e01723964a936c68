//! Physics and scoring of the ball-in-cup simulation, checked against closed
//! forms (pendulum period, energy, free fall), not against its own output.

use std::f64::consts::PI;
use std::path::Path;

use psearch_core::{Error, Rewards, Task, Trajectory};
use psearch_tasks::ball_in_cup::{
    ALPHA, BallInCup, BallInCupConfig, BallStart, EventKind, Measurement, Params, Recording,
    ScoredBy, Simulator, log_reward, measure, score,
};

const G: f64 = 9.81;

/// The cup held still at (x, z) for `seconds`.
fn still(x: f64, z: f64, seconds: f64, dt: f64) -> Trajectory {
    let steps = (seconds / dt).round() as usize;
    let mut tr = Trajectory::zeros(steps, 2, dt);
    for t in 0..steps {
        tr.positions[(t, 0)] = x;
        tr.positions[(t, 1)] = z;
    }
    tr
}

fn no_drag() -> BallInCupConfig {
    BallInCupConfig {
        drag_coefficient: 0.0,
        settle_time: 0.0,
        ..Default::default()
    }
}

fn sim(cfg: &BallInCupConfig) -> Simulator {
    Simulator::new(Params::new(cfg).unwrap())
}

/// Knot (string attachment) position for a cup rim at `cup`.
fn knot(cfg: &BallInCupConfig, cup: [f64; 2]) -> [f64; 2] {
    [cup[0], cup[1] - cfg.cup_depth - cfg.wall_thickness]
}

/// Centre-to-knot string reach.
fn reach(cfg: &BallInCupConfig) -> f64 {
    cfg.string_length + cfg.ball_diameter / 2.0
}

fn taut_at(cfg: &BallInCupConfig, angle: f64) -> BallStart {
    let k = knot(cfg, [0.0, 0.0]);
    let l = reach(cfg);
    BallStart::At {
        position: [k[0] + l * angle.sin(), k[1] - l * angle.cos()],
        velocity: [0.0, 0.0],
    }
}

/// Reads a `t,x,z` CSV as a trajectory (row 0 is t = 0).
fn csv_trajectory(path: &Path) -> Trajectory {
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|s| s.trim().parse().unwrap()).collect())
        .collect();
    let dt = rows[1][0] - rows[0][0];
    let steps = rows.len() - 1;
    let mut tr = Trajectory::zeros(steps, 2, dt);
    for j in 0..steps {
        for d in 0..2 {
            tr.positions[(j, d)] = rows[j + 1][d + 1];
            tr.velocities[(j, d)] = (rows[j + 1][d + 1] - rows[j][d + 1]) / dt;
        }
    }
    tr
}

fn demo() -> Trajectory {
    csv_trajectory(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/ball-in-cup/demo.csv"),
    )
}

/// Times at which `f` crosses zero upwards, linearly interpolated.
fn upward_crossings(
    rec: &Recording,
    f: impl Fn(&psearch_tasks::ball_in_cup::Sample) -> f64,
) -> Vec<f64> {
    let mut out = Vec::new();
    for w in rec.samples.windows(2) {
        let (a, b) = (f(&w[0]), f(&w[1]));
        if a < 0.0 && b >= 0.0 {
            out.push(w[0].t + (w[1].t - w[0].t) * (-a) / (b - a));
        }
    }
    out
}

#[test]
fn small_swings_have_the_pendulum_period() {
    let cfg = no_drag();
    let theta0: f64 = 0.02;
    let (_, rec) = sim(&cfg)
        .simulate_recorded(&still(0.0, 0.0, 30.0, 0.01), taut_at(&cfg, theta0))
        .unwrap();
    let ups = upward_crossings(&rec, |s| s.ball.x);
    assert!(ups.len() >= 20, "only {} periods", ups.len());
    let measured = (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64;
    let l = reach(&cfg);
    let small = 2.0 * PI * (l / G).sqrt();
    // Finite amplitude lengthens the period by theta0^2 / 16 (2.5e-5 here).
    let expected = small * (1.0 + theta0 * theta0 / 16.0);
    eprintln!(
        "period {measured} s, expected {expected} s, relative error {:e}",
        measured / expected - 1.0
    );
    assert!(
        (measured / expected - 1.0).abs() < 1e-7,
        "period {measured} s vs {expected} s"
    );
    assert!(
        (measured / small - 1.0).abs() < 1e-4,
        "period {measured} s vs 2 pi sqrt(L/g) = {small} s"
    );
    // The ball stayed on its string the whole time.
    assert!(rec.samples.iter().all(|s| s.taut));
}

#[test]
fn energy_is_conserved_without_damping() {
    let cfg = no_drag();
    let (summary, rec) = sim(&cfg)
        .simulate_recorded(&still(0.0, 0.0, 60.0, 0.01), taut_at(&cfg, 1.2))
        .unwrap();
    let energy = |s: &psearch_tasks::ball_in_cup::Sample| {
        0.5 * s.ball_velocity.norm_squared() + G * s.ball.y
    };
    let e0 = energy(&rec.samples[0]);
    let scale = G * reach(&cfg);
    let worst = rec
        .samples
        .iter()
        .map(|s| (energy(s) - e0).abs())
        .fold(0.0, f64::max);
    // About 50 swings of 69 degrees.
    let swings = upward_crossings(&rec, |s| s.ball.x).len();
    assert!(swings >= 45, "{swings} swings");
    eprintln!("energy drift over {swings} swings: {:e} g L", worst / scale);
    assert!(
        worst / scale < 1e-9,
        "energy drifted by {} of g L",
        worst / scale
    );
    assert_eq!(summary.string_snaps, 0);
}

#[test]
fn energy_is_conserved_through_slack_flights_with_an_elastic_string() {
    // A swing past the horizontal: the string goes slack near the top, the
    // ball flies, and the string snaps taut again (elastically here).
    let cfg = BallInCupConfig {
        string_restitution: 1.0,
        ..no_drag()
    };
    let k = knot(&cfg, [0.0, 0.0]);
    let l = reach(&cfg);
    // Speed at the bottom between sqrt(2 g L) and sqrt(5 g L).
    let v = (3.2 * G * l).sqrt();
    let start = BallStart::At {
        position: [k[0], k[1] - l],
        velocity: [v, 0.0],
    };
    let (summary, rec) = sim(&cfg)
        .simulate_recorded(&still(0.0, 0.0, 2.0, 0.01), start)
        .unwrap();
    let slack = rec
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Slack)
        .count();
    assert!(
        slack >= 1 && summary.string_snaps >= 1,
        "slack {slack}, snaps {}",
        summary.string_snaps
    );
    // Stop at the first cup contact, if any (contacts lose energy).
    let end = rec
        .events
        .iter()
        .find(|e| e.kind == EventKind::Contact)
        .map_or(f64::INFINITY, |e| e.t);
    let energy = |s: &psearch_tasks::ball_in_cup::Sample| {
        0.5 * s.ball_velocity.norm_squared() + G * s.ball.y
    };
    let e0 = energy(&rec.samples[0]);
    let worst = rec
        .samples
        .iter()
        .filter(|s| s.t < end)
        .map(|s| (energy(s) - e0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "energy change through slack flights: {:e} g L",
        worst / (G * l)
    );
    assert!(
        worst / (G * l) < 1e-9,
        "energy changed by {} of g L",
        worst / (G * l)
    );
}

#[test]
fn a_slack_ball_follows_the_free_fall_parabola() {
    let cfg = no_drag();
    let (p0, v0) = ([0.15, 0.10], [0.3, 1.0]);
    let start = BallStart::At {
        position: p0,
        velocity: v0,
    };
    let (_, rec) = sim(&cfg)
        .simulate_recorded(&still(0.0, 0.0, 1.0, 0.01), start)
        .unwrap();
    // Until the string snaps taut or the ball hits the cup (passing the
    // rim's height is an event too, but changes nothing).
    let changes =
        |k: EventKind| matches!(k, EventKind::Taut | EventKind::Slack | EventKind::Contact);
    let first = rec
        .events
        .iter()
        .find(|e| changes(e.kind))
        .copied()
        .expect("the flight ends");
    let first_event = first.t;
    assert!(first_event > 0.3, "the flight ended at {first_event} s");
    let mut checked = 0;
    for s in rec.samples.iter().filter(|s| s.t < first_event) {
        let t = s.t;
        let x = p0[0] + v0[0] * t;
        let z = p0[1] + v0[1] * t - 0.5 * G * t * t;
        assert!(
            (s.ball.x - x).abs() < 1e-10 && (s.ball.y - z).abs() < 1e-10,
            "t = {t}: {:?} vs ({x}, {z})",
            s.ball
        );
        assert!(!s.taut);
        checked += 1;
    }
    assert!(checked > 300);
    // The flight ends when the string reaches its length.
    assert_eq!(first.kind, EventKind::Taut);
    let e = first;
    let k = knot(&cfg, [0.0, 0.0]);
    let len = ((e.ball.x - k[0]).powi(2) + (e.ball.y - k[1]).powi(2)).sqrt();
    assert!((len - reach(&cfg)).abs() < 1e-9, "snapped taut at {len} m");
}

/// A vigorous, jerky shake of the cup (far beyond the robot's limits).
fn shake(seconds: f64) -> Trajectory {
    let dt = 0.01;
    let steps = (seconds / dt).round() as usize;
    let mut tr = Trajectory::zeros(steps, 2, dt);
    for j in 0..steps {
        let t = (j + 1) as f64 * dt;
        tr.positions[(j, 0)] =
            0.25 * (2.0 * PI * 1.3 * t).sin() + 0.05 * (2.0 * PI * 7.0 * t).sin();
        tr.positions[(j, 1)] = 0.2 * (2.0 * PI * 0.9 * t).sin() * (2.0 * PI * 2.1 * t).cos();
        if j % 37 == 0 {
            tr.positions[(j, 0)] += 0.1;
        }
    }
    tr
}

#[test]
fn the_string_never_stretches_past_its_length() {
    let cfg = BallInCupConfig::default();
    let (summary, rec) = sim(&cfg)
        .simulate_recorded(&shake(6.0), BallStart::Hanging)
        .unwrap();
    let l = reach(&cfg);
    let mut worst: f64 = 0.0;
    for s in &rec.samples {
        let k = knot(&cfg, [s.cup.x, s.cup.y]);
        worst = worst.max(((s.ball.x - k[0]).powi(2) + (s.ball.y - k[1]).powi(2)).sqrt() - l);
    }
    eprintln!(
        "string stretch at most {worst:e} m over {} snaps",
        summary.string_snaps
    );
    // Stated tolerance: 1 nm.
    assert!(worst < 1e-9, "the string stretched by {worst} m");
    assert!(
        summary.string_snaps > 5,
        "the shake should snap the string taut often ({})",
        summary.string_snaps
    );
    assert!(summary.limits_hit() && summary.max_tracking_deviation > 0.01);
}

#[test]
fn halving_the_time_step_changes_d_by_less_than_a_micrometre() {
    let tr = demo();
    let d = |h: f64| {
        let task = BallInCup::new(&BallInCupConfig {
            time_step: h,
            ..Default::default()
        })
        .unwrap();
        task.evaluate(&tr).unwrap()
    };
    let (a, b, c) = (d(0.001), d(0.0005), d(0.00025));
    eprintln!(
        "d at h = 1, 0.5, 0.25 ms: {} {} {} mm; t_c {} {} {}",
        a.d_mm, b.d_mm, c.d_mm, a.t_c, b.t_c, c.t_c
    );
    assert_eq!(a.scored_by, ScoredBy::RimCrossing);
    assert!(
        (a.d_mm - b.d_mm).abs() < 1e-3,
        "d {} vs {} mm",
        a.d_mm,
        b.d_mm
    );
    assert!(
        (b.d_mm - c.d_mm).abs() < 1e-3,
        "d {} vs {} mm",
        b.d_mm,
        c.d_mm
    );
    assert!((a.t_c - b.t_c).abs() < 1e-8, "t_c {} vs {} s", a.t_c, b.t_c);
    assert_eq!((a.caught, b.caught), (true, true));
}

#[test]
fn halving_the_time_step_keeps_a_bounce_off_the_rim() {
    // Dropped onto the rim's edge (wall centre line at 36 mm): it bounces
    // off the rim before its centre comes down through the rim height.
    let start = BallStart::At {
        position: [0.045, 0.12],
        velocity: [0.0, 0.0],
    };
    let run = |h: f64| {
        let cfg = BallInCupConfig {
            time_step: h,
            ..Default::default()
        };
        let (s, rec) = sim(&cfg)
            .simulate_recorded(&still(0.0, 0.0, 1.5, 0.01), start)
            .unwrap();
        assert_eq!(
            rec.events.first().map(|e| e.kind),
            Some(EventKind::Contact),
            "h = {h}"
        );
        measure(&s, &Params::new(&cfg).unwrap(), 150, 0.01)
    };
    let (a, b, c) = (run(0.001), run(0.0005), run(0.00025));
    eprintln!(
        "rim bounce: d at h = 1, 0.5, 0.25 ms: {} {} {} mm",
        a.d_mm, b.d_mm, c.d_mm
    );
    assert!(a.d_mm > 40.0, "bounced off outwards: d = {}", a.d_mm);
    assert!((a.d_mm - b.d_mm).abs() < 1e-3 && (b.d_mm - c.d_mm).abs() < 1e-3);
    assert_eq!((a.caught, b.caught, c.caught), (false, false, false));
    // Scored at the hit on the rim instead: d is the offset at the touch.
    let cfg = BallInCupConfig {
        score_at_rim_contact: true,
        ..Default::default()
    };
    let s = sim(&cfg)
        .simulate_with(&still(0.0, 0.0, 1.5, 0.01), start, &mut ())
        .unwrap();
    let m = measure(&s, &Params::new(&cfg).unwrap(), 150, 0.01);
    assert_eq!(m.scored_by, ScoredBy::RimContact);
    assert!((m.d_mm - 45.0).abs() < 1e-6, "d = {}", m.d_mm);
    assert!(m.t_c < a.t_c);
}

#[test]
fn a_ball_dropped_over_the_cup_is_caught() {
    let cfg = BallInCupConfig {
        settle_time: 1.0,
        ..no_drag()
    };
    let (x0, h) = (0.003, 0.15);
    let start = BallStart::At {
        position: [x0, h],
        velocity: [0.0, 0.0],
    };
    let (s, rec) = sim(&cfg)
        .simulate_recorded(&still(0.0, 0.0, 0.5, 0.01), start)
        .unwrap();
    let c = s.rim_crossing.expect("the ball comes down through the rim");
    assert!(
        (c.t - (2.0 * h / G).sqrt()).abs() < 1e-9,
        "t_c {} vs sqrt(2h/g)",
        c.t
    );
    assert!((c.ball[0] - x0).abs() < 1e-12 && c.ball[1].abs() < 1e-12);
    assert!(s.caught, "ball ended at {:?}", s.ball_final);
    assert_eq!(
        rec.events
            .iter()
            .find(|e| e.kind != EventKind::Taut)
            .map(|e| e.kind),
        Some(EventKind::Enter)
    );
    assert!(s.contacts >= 2, "it bounces on the bottom");
    let m = measure(&s, &Params::new(&cfg).unwrap(), 50, 0.01);
    assert!((m.d_mm - 3.0).abs() < 1e-6 && m.caught);
    // Resting on the bottom: ball centre one radius (plus nothing) above it.
    assert!((s.ball_final[1] - (-cfg.cup_depth + cfg.ball_diameter / 2.0)).abs() < 1e-6);
}

#[test]
fn a_ball_dropped_beside_the_cup_is_not_caught() {
    let cfg = BallInCupConfig {
        settle_time: 1.0,
        ..no_drag()
    };
    let start = BallStart::At {
        position: [-0.1, 0.05],
        velocity: [0.0, 0.0],
    };
    let s = sim(&cfg)
        .simulate_with(&still(0.0, 0.0, 0.5, 0.01), start, &mut ())
        .unwrap();
    assert!(!s.caught);
    let m = measure(&s, &Params::new(&cfg).unwrap(), 50, 0.01);
    assert!((m.d_mm + 100.0).abs() < 1e-6, "d = {}", m.d_mm);
}

#[test]
fn refuse_over_limits_zeroes_a_rollout_that_hit_the_limits_and_nothing_else() {
    let steps = 350;
    let cfg = no_drag();
    let start = BallStart::At {
        position: [0.0, 0.2],
        velocity: [0.0, 0.0],
    };
    // A ball dropped into a still cup: caught, d = 0, within every limit.
    let s = sim(&cfg)
        .simulate_with(&still(0.0, 0.0, 3.5, 0.01), start, &mut ())
        .unwrap();
    let m = measure(&s, &Params::new(&cfg).unwrap(), steps, 0.01);
    assert!(m.caught && !m.limits_hit);
    let finite = |o: &psearch_core::Outcome| match &o.rewards {
        Rewards::Log(r) => r.iter().filter(|v| v.is_finite()).count(),
        _ => panic!("log rewards"),
    };
    // Within the limits, refusing changes nothing.
    for refuse in [false, true] {
        let o = score::outcome(&m, steps, refuse);
        assert_eq!((o.success, finite(&o)), (Some(true), 1));
    }
    // Over them: scored as usual unless refused; refused, return 0 and no
    // success, with the measurement kept.
    let over = Measurement {
        limits_hit: true,
        ..m.clone()
    };
    let kept = score::outcome(&over, steps, false);
    assert_eq!((kept.success, finite(&kept)), (Some(true), 1));
    let refused = score::outcome(&over, steps, true);
    assert_eq!((refused.success, finite(&refused)), (Some(false), 0));
    assert_eq!(refused.measurement["caught"], true);
    assert_eq!(refused.measurement["limits_hit"], true);
}

#[test]
fn a_miss_by_80_mm_is_worth_exp_minus_64() {
    assert_eq!(log_reward(ALPHA, 80.0), -64.0);
    assert_eq!(log_reward(ALPHA, -80.0).exp(), (-64.0f64).exp());
    let steps = 350;
    let cfg = no_drag();
    let start = BallStart::At {
        position: [0.08, 0.2],
        velocity: [0.0, 0.0],
    };
    let s = sim(&cfg)
        .simulate_with(&still(0.0, 0.0, 3.5, 0.01), start, &mut ())
        .unwrap();
    let m = measure(&s, &Params::new(&cfg).unwrap(), steps, 0.01);
    assert!((m.d_mm - 80.0).abs() < 1e-9);
    let out = score::outcome(&m, steps, false);
    let Rewards::Log(r) = &out.rewards else {
        panic!("ball-in-cup reports log rewards")
    };
    assert_eq!(r.len(), steps);
    let t_c = (2.0 * 0.2 / G).sqrt();
    let nearest = ((t_c / 0.01).round() as usize) - 1;
    for (t, &v) in r.iter().enumerate() {
        if t == nearest {
            assert!((v + 64.0).abs() < 1e-6, "log r = {v}");
        } else {
            assert_eq!(v, f64::NEG_INFINITY);
        }
    }
    // Far misses stay finite in log form (exp(-0.01 d^2) is 0.0 beyond ~270 mm).
    assert_eq!(log_reward(ALPHA, 400.0), -1600.0);
    assert_eq!(out.success, Some(false));
    assert_eq!(
        out.measurement["d_mm"]
            .as_f64()
            .map(|d| (d - 80.0).abs() < 1e-9),
        Some(true)
    );
}

/// The one finite log-reward of an outcome, and where it is.
fn the_log_reward(out: &psearch_core::Outcome) -> (usize, f64) {
    let Rewards::Log(r) = &out.rewards else {
        panic!("ball-in-cup reports log rewards")
    };
    let finite: Vec<(usize, f64)> = r
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .collect();
    assert_eq!(finite.len(), 1, "{finite:?}");
    finite[0]
}

#[test]
fn the_configured_reward_alpha_scores_evaluate_record_execute_and_rescore() {
    // A miss by about 440 mm (the ball hangs under a cup held high) and the
    // shipped demonstration's catch (d = -0.09 mm): d^2 large and small.
    for tr in [still(0.5, 0.6, 3.5, 0.01), demo()] {
        let base = BallInCupConfig::default();
        let doubled = BallInCupConfig {
            reward_alpha: 2.0 * base.reward_alpha,
            ..base.clone()
        };
        assert_eq!(base.reward_alpha, ALPHA);
        let mut one = BallInCup::new(&base).unwrap();
        let mut two = BallInCup::new(&doubled).unwrap();
        let (a, b) = (one.evaluate(&tr).unwrap(), two.evaluate(&tr).unwrap());
        assert!(a.log_reward < 0.0, "d = {} mm", a.d_mm);
        // The same trajectory, the same physics: only the reward differs.
        assert_eq!((a.d_mm, a.reward_sample), (b.d_mm, b.reward_sample));
        // Closed form: log r = -alpha d^2 at the reward sample.
        assert_eq!(a.log_reward, -ALPHA * a.d_mm * a.d_mm);
        assert_eq!(b.log_reward, -(2.0 * ALPHA) * b.d_mm * b.d_mm);
        assert_eq!(b.log_reward, 2.0 * a.log_reward);
        // record() scores as evaluate() does.
        assert_eq!(one.record(&tr).unwrap().0, a);
        assert_eq!(two.record(&tr).unwrap().0, b);
        // The Task's execute agrees with both, in its rewards and its stored
        // measurement.
        let (out_a, out_b) = (one.execute(&tr, 0).unwrap(), two.execute(&tr, 0).unwrap());
        assert_eq!(the_log_reward(&out_a), (a.reward_sample, a.log_reward));
        assert_eq!(the_log_reward(&out_b), (b.reward_sample, b.log_reward));
        assert_eq!(out_b.measurement["log_reward"].as_f64(), Some(b.log_reward));
        assert_eq!(
            serde_json::from_value::<psearch_tasks::ball_in_cup::Measurement>(
                out_b.measurement.clone()
            )
            .unwrap(),
            b
        );
        // Rescoring a stored measurement uses the rescoring task's alpha.
        let rescored = two.score(&out_a.measurement, tr.steps()).unwrap();
        assert_eq!(rescored, out_b);
        let back = one.score(&out_b.measurement, tr.steps()).unwrap();
        assert_eq!(back, out_a);
    }
}

#[test]
fn a_ball_that_never_comes_up_is_scored_at_its_closest_approach() {
    let cfg = BallInCupConfig::default();
    let task = BallInCup::new(&cfg).unwrap();
    let m = task.evaluate(&still(0.5, 0.6, 3.5, 0.01)).unwrap();
    assert_eq!(m.scored_by, ScoredBy::ClosestApproach);
    // Hanging still: straight below the rim, depth + bottom + string + radius.
    let expected = -(cfg.cup_depth + cfg.wall_thickness + reach(&cfg)) * 1000.0;
    assert!(
        (m.d_mm - expected).abs() < 1e-6,
        "d {} vs {expected}",
        m.d_mm
    );
    assert!(!m.caught && !m.limits_hit && m.max_tracking_deviation_mm < 1e-9);
}

#[test]
fn the_robot_tracks_smooth_motions_and_lags_behind_jerky_ones() {
    let cfg = BallInCupConfig::default();
    // Smooth: 5 cm at 1 Hz (0.31 m/s, 2 m/s^2).
    let dt = 0.01;
    let mut smooth = Trajectory::zeros(300, 2, dt);
    for j in 0..300 {
        let t = (j + 1) as f64 * dt;
        smooth.positions[(j, 0)] = 0.05 * (1.0 - (2.0 * PI * t).cos());
        smooth.velocities[(j, 0)] = 0.05 * 2.0 * PI * (2.0 * PI * t).sin();
    }
    let s = sim(&cfg).simulate(&smooth).unwrap();
    assert!(!s.limits_hit());
    assert!(
        s.max_tracking_deviation < 5e-4,
        "deviation {} m",
        s.max_tracking_deviation
    );
    // Jerky: a 30 cm step.
    let mut step = still(0.0, 0.0, 2.0, dt);
    for j in 20..200 {
        step.positions[(j, 0)] = 0.3;
    }
    let (s, rec) = sim(&cfg)
        .simulate_recorded(&step, BallStart::Hanging)
        .unwrap();
    assert!(s.limits_hit() && s.acceleration_limited_time > 0.0 && s.velocity_limited_time > 0.0);
    assert!(s.max_tracking_deviation > 0.2);
    let period = cfg.control_period;
    let mut top_speed: f64 = 0.0;
    let mut top_acc: f64 = 0.0;
    for w in rec.samples.windows(3) {
        let v1 = (w[1].cup - w[0].cup) / period;
        let v2 = (w[2].cup - w[1].cup) / period;
        top_speed = top_speed.max(v2.norm());
        top_acc = top_acc.max(((v2 - v1) / period).norm());
    }
    assert!(
        top_speed <= cfg.max_velocity * (1.0 + 1e-6),
        "speed {top_speed}"
    );
    assert!(
        top_acc <= cfg.max_acceleration * (1.0 + 1e-6),
        "acceleration {top_acc}"
    );
    assert!(top_speed > 0.99 * cfg.max_velocity);
    // It gets there in the end.
    let end = rec.samples.last().unwrap();
    assert!((end.cup.x - 0.3).abs() < 1e-3, "ended at {}", end.cup.x);
}

/// A motion that starts from rest at 8 m/s^2, A (1 - cos wt) with A w^2 = 8
/// (peaks 1.27 m/s, 8 m/s^2, inside the 1.7 m/s and 12 m/s^2 limits), as
/// a DMP's start does. The robot stands still at t = 0, and so does the
/// reference: it follows on the feed-forward alone. (The first-order start
/// gave the reference a velocity of 8 dt = 0.08 m/s at t = 0; the PD loop's
/// answer to that drove the executed start to 11.9 m/s^2, next to the
/// 12 m/s^2 limit.)
#[test]
fn a_start_from_rest_at_constant_acceleration_is_tracked_without_a_kick() {
    let cfg = BallInCupConfig::default();
    let (dt, w, amp) = (0.01, 2.0 * PI, 8.0 / (4.0 * PI * PI));
    let mut tr = Trajectory::zeros(100, 2, dt);
    for j in 0..100 {
        let t = (j + 1) as f64 * dt;
        tr.positions[(j, 0)] = amp * (1.0 - (w * t).cos());
        tr.velocities[(j, 0)] = amp * w * (w * t).sin();
    }
    let (_, rec) = sim(&cfg)
        .simulate_recorded(&tr, BallStart::Hanging)
        .unwrap();
    // The first half second (the end, held still at 8 m/s^2, is a jerk).
    let first: Vec<_> = rec.samples.iter().take_while(|x| x.t < 0.5).collect();
    let period = cfg.control_period;
    let mut top_acc: f64 = 0.0;
    for w in first.windows(3) {
        let v1 = (w[1].cup - w[0].cup) / period;
        let v2 = (w[2].cup - w[1].cup) / period;
        top_acc = top_acc.max(((v2 - v1) / period).norm());
    }
    assert!(
        top_acc < 8.0 * 1.02,
        "the cup accelerates at {top_acc} m/s^2 in the first 0.5 s (the motion: at most 8)"
    );
    let deviation = first
        .iter()
        .map(|x| (x.cup - x.commanded).norm())
        .fold(0.0, f64::max);
    assert!(deviation < 1e-4, "deviation {deviation} m");
}

#[test]
fn bad_parameters_name_the_field() {
    let cases: Vec<(BallInCupConfig, &str)> = vec![
        (
            BallInCupConfig {
                gravity: -1.0,
                ..Default::default()
            },
            "gravity",
        ),
        (
            BallInCupConfig {
                ball_diameter: 0.08,
                ..Default::default()
            },
            "ball_diameter",
        ),
        (
            BallInCupConfig {
                cup_depth: 0.01,
                ..Default::default()
            },
            "cup_depth",
        ),
        (
            BallInCupConfig {
                string_length: 0.05,
                ..Default::default()
            },
            "string_length",
        ),
        (
            BallInCupConfig {
                wall_restitution: 1.5,
                ..Default::default()
            },
            "wall_restitution",
        ),
        (
            BallInCupConfig {
                time_step: 0.0007,
                ..Default::default()
            },
            "time_step",
        ),
        (
            BallInCupConfig {
                time_step: 0.002,
                control_period: 0.002,
                ..Default::default()
            },
            "time_step",
        ),
        (
            BallInCupConfig {
                control_period: 0.05,
                ..Default::default()
            },
            "control_period",
        ),
        (
            BallInCupConfig {
                tracking_frequency: 200.0,
                ..Default::default()
            },
            "tracking_frequency",
        ),
        (
            BallInCupConfig {
                max_velocity: f64::NAN,
                ..Default::default()
            },
            "max_velocity",
        ),
        (
            BallInCupConfig {
                settle_time: -1.0,
                ..Default::default()
            },
            "settle_time",
        ),
    ];
    for (cfg, key) in cases {
        let e = Params::new(&cfg).unwrap_err();
        assert!(
            matches!(&e, Error::InvalidParameter { key: k, .. } if k == key),
            "{key}: {e}"
        );
    }
    let e = toml::from_str::<BallInCupConfig>("cup_depht = 0.08")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cup_depht"), "{e}");
    let c: BallInCupConfig = toml::from_str("cup_depth = 0.09\nswing_direction = \"-x\"").unwrap();
    assert_eq!(c.cup_depth, 0.09);
    assert!(toml::from_str::<BallInCupConfig>("swing_direction = \"up\"").is_err());
}

#[test]
fn bad_trajectories_are_clear_errors_not_panics() {
    let mut task = BallInCup::new(&BallInCupConfig::default()).unwrap();
    let mut tr = still(0.5, 0.6, 1.0, 0.01);
    tr.positions[(42, 1)] = f64::NAN;
    let e = task.execute(&tr, 7).unwrap_err().to_string();
    assert!(
        e.contains("rollout 7")
            && e.contains("sample 42")
            && e.contains("NaN")
            && e.contains(" z "),
        "{e}"
    );
    let three = Trajectory::zeros(10, 3, 0.01);
    assert!(matches!(
        task.execute(&three, 0),
        Err(Error::Dimension {
            expected: 2,
            got: 3,
            ..
        })
    ));
    let empty = Trajectory::zeros(0, 2, 0.01);
    assert!(task.execute(&empty, 0).is_err());
    let mut bad_dt = still(0.0, 0.0, 1.0, 0.01);
    bad_dt.dt = f64::INFINITY;
    assert!(task.execute(&bad_dt, 0).is_err());
    let mut far = still(0.0, 0.0, 1.0, 0.01);
    far.positions[(0, 0)] = 1e300;
    assert!(
        task.execute(&far, 0)
            .unwrap_err()
            .to_string()
            .contains("start")
    );
    // Huge but finite targets later on: the robot runs into its limits.
    let mut wild = still(0.0, 0.0, 1.0, 0.01);
    wild.positions[(50, 0)] = 1e200;
    wild.velocities[(50, 0)] = -1e300;
    let out = task.execute(&wild, 0).unwrap();
    assert_eq!(out.measurement["limits_hit"], true);
    let long = Trajectory::zeros(10, 2, 1e3);
    assert!(
        task.execute(&long, 0)
            .unwrap_err()
            .to_string()
            .contains("lasts")
    );
}

#[test]
fn a_cloned_task_gives_the_same_outcome() {
    let mut task = BallInCup::new(&BallInCupConfig::default()).unwrap();
    let tr = demo();
    let mut copy = task.try_clone().expect("the simulation can be cloned");
    let a = task.execute(&tr, 0).unwrap();
    let b = copy.execute(&tr, 0).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.success, Some(true), "the shipped demonstration catches");
}

#[test]
fn a_rollout_that_would_take_too_many_steps_is_refused() {
    let cfg = BallInCupConfig {
        time_step: 2e-9,
        ..Default::default()
    };
    let e = BallInCup::new(&cfg)
        .unwrap()
        .evaluate(&demo())
        .unwrap_err()
        .to_string();
    assert!(e.contains("steps"), "{e}");
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    /// A random cup motion: a few sines in x and z plus random jerks.
    fn motion(amps: &[f64], freqs: &[f64], jerks: &[(usize, f64)]) -> Trajectory {
        let dt = 0.01;
        let steps = 350;
        let mut tr = Trajectory::zeros(steps, 2, dt);
        for j in 0..steps {
            let t = (j + 1) as f64 * dt;
            for d in 0..2 {
                let mut v = 0.0;
                for k in 0..3 {
                    v += amps[d * 3 + k] * (2.0 * PI * freqs[d * 3 + k] * t).sin();
                }
                tr.positions[(j, d)] = v;
            }
        }
        for &(j, a) in jerks {
            tr.positions[(j % steps, 0)] += a;
        }
        tr
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// Whatever the cup does: no error, the string never stretches, the
        /// ball never sinks into the cup's walls, and the rewards are one
        /// finite log-reward at the sample nearest t_c.
        #[test]
        fn any_motion_keeps_the_physics_admissible(
            amps in proptest::collection::vec(-0.3f64..0.3, 6),
            freqs in proptest::collection::vec(0.2f64..4.0, 6),
            jerks in proptest::collection::vec((0usize..350, -0.2f64..0.2), 0..4),
        ) {
            let cfg = BallInCupConfig::default();
            let task = BallInCup::new(&cfg).unwrap();
            let tr = motion(&amps, &freqs, &jerks);
            let (m, rec) = task.record(&tr).unwrap();
            let l = reach(&cfg);
            let p = Params::new(&cfg).unwrap();
            for s in &rec.samples {
                let k = knot(&cfg, [s.cup.x, s.cup.y]);
                let len = ((s.ball.x - k[0]).powi(2) + (s.ball.y - k[1]).powi(2)).sqrt();
                prop_assert!(len <= l + 1e-9, "string at {} m > {} m at t = {}", len, l, s.t);
                // Distance from the ball's centre to each wall's centre line
                // and to the bottom's, against ball radius + half the wall.
                let (rx, rz) = (s.ball.x - s.cup.x, s.ball.y - s.cup.y);
                let seg = |ax: f64, az: f64, bx: f64, bz: f64| {
                    let (dx, dz) = (bx - ax, bz - az);
                    let u = (((rx - ax) * dx + (rz - az) * dz) / (dx * dx + dz * dz)).clamp(0.0, 1.0);
                    ((rx - ax - u * dx).powi(2) + (rz - az - u * dz).powi(2)).sqrt()
                };
                let (wx, top, bz) = (p.wall_x(), -p.wall_half(), p.bottom_z());
                let clearance = seg(-wx, top, -wx, bz).min(seg(wx, top, wx, bz)).min(seg(-wx, bz, wx, bz));
                prop_assert!(clearance >= p.ball_radius() + p.wall_half() - 1e-6, "ball in a wall by {} m at t = {}",
                    p.ball_radius() + p.wall_half() - clearance, s.t);
            }
            prop_assert!(m.d_mm.is_finite() && m.t_c >= 0.0);
            let out = score::outcome(&m, tr.steps(), false);
            let Rewards::Log(r) = &out.rewards else { panic!("log rewards") };
            prop_assert_eq!(r.len(), tr.steps());
            prop_assert_eq!(r.iter().filter(|v| v.is_finite()).count(), 1);
            prop_assert_eq!(r[m.reward_sample], log_reward(ALPHA, m.d_mm));
        }
    }
}

/// A minimum-jerk move of `d` metres along x in `duration` seconds,
/// x = d (10 s^3 - 15 s^4 + 6 s^5) with s = t / duration, sampled every
/// `dt` and then held: at rest with zero acceleration at both ends, peak
/// speed 15 d / (8 duration) at s = 1/2 and peak acceleration
/// 10 d / (sqrt(3) duration^2) at s = 1/2 -+ sqrt(3) / 6.
fn minimum_jerk(d: f64, duration: f64, dt: f64) -> Trajectory {
    let steps = (duration / dt).round() as usize + 5;
    let mut tr = Trajectory::zeros(steps, 2, dt);
    for j in 0..steps {
        let s = ((j + 1) as f64 * dt / duration).min(1.0);
        tr.positions[(j, 0)] = d * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
        tr.velocities[(j, 0)] = d / duration * 30.0 * s * s * (1.0 - s) * (1.0 - s);
    }
    tr
}

/// The share of the limits a commanded motion uses is its peak speed over
/// `max_velocity` or its peak acceleration over `max_acceleration`,
/// whichever is larger (closed forms of a minimum-jerk move; the reference
/// interpolates the 2 ms samples, hence 1%).
#[test]
fn limit_usage_is_the_larger_of_peak_speed_and_acceleration_over_their_limits() {
    let cfg = BallInCupConfig::default();
    let task = BallInCup::new(&cfg).unwrap();
    // (d, duration): speed-bound (1.5 / 1.7 > 4.6 / 12), then
    // acceleration-bound (9.6 / 12 > 0.94 / 1.7).
    for (d, duration) in [(0.8, 1.0), (0.15, 0.3)] {
        let speed = 15.0 * d / (8.0 * duration);
        let acceleration = 10.0 * d / (3f64.sqrt() * duration * duration);
        let expected = (speed / cfg.max_velocity).max(acceleration / cfg.max_acceleration);
        let usage = task
            .limit_usage(&minimum_jerk(d, duration, 0.002))
            .unwrap()
            .unwrap();
        assert!(
            (usage - expected).abs() < 0.01 * expected,
            "d = {d}, duration = {duration}: usage {usage}, expected {expected}"
        );
    }
}
