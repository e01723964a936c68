//! The real KST 1.7 server's ways, reproduced by the virtual robot
//! (`KstBehaviour::real`), and how psearch copes with them: `end` before
//! closing, settle times around DirectServo, a servo that stops silently,
//! the saturating servo step.

use crate::common;

use std::io::Write;
use std::time::{Duration, Instant};

use common::*;
use psearch_adapters::iiwa::client::{Envelope, KstClient, Timeouts};
use psearch_adapters::iiwa::kinematics::Joints;
use psearch_adapters::iiwa::protocol::Command;
use psearch_adapters::iiwa::{
    Faults, IiwaError, KstBehaviour, ServoStep, SimOptions, TargetCamera,
};
use psearch_core::Task;

fn strict() -> SimOptions {
    SimOptions::for_tests().with_behaviour(KstBehaviour::real())
}

/// The real server with the operator restarting its application after `end`.
fn strict_restarting() -> SimOptions {
    SimOptions::for_tests().with_behaviour(KstBehaviour::real().keep_serving())
}

/// A config whose settle times suit the strict sim (its start-up is 0.2 s).
fn strict_config(
    sim: &psearch_adapters::iiwa::SimHandle,
) -> psearch_adapters::iiwa::IiwaTaskConfig {
    let mut cfg = config(sim.addr(), sim.camera_addr());
    cfg.servo.start_settle_s = 0.3;
    cfg.servo.stop_settle_s = 0.05;
    cfg.timeouts.reply_s = 0.1;
    cfg.reward.timeout_s = 0.1;
    cfg
}

fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(3);
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn jpjp(q: &Joints) -> String {
    let mut a = [0.0; 7];
    a.copy_from_slice(q.as_slice());
    Command::ServoTargetMeasured(a).encode().unwrap()
}

// ---- 1. `end` --------------------------------------------------------------

#[test]
fn a_run_ends_with_end_and_the_strict_server_exits_cleanly() {
    let sim = sim_with(strict());
    let cfg = strict_config(&sim);
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.03, 0.0, 0.3, 0.4);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    for k in 0..2 {
        let out = t.execute(&traj, k).unwrap();
        assert_eq!(status(&out), "no-measurement", "{}", out.measurement);
    }
    assert_eq!(sim.connections(), 1, "one connection for the whole run");
    drop(t);
    wait_for("the sim to end", || sim.is_shut_down());
    assert_eq!(sim.commands().last().map(String::as_str), Some("end"));
    assert!(!sim.is_stuck());
}

#[test]
fn psearch_reconnects_across_rollouts_against_the_strict_server() {
    // A fault that drops the connection (no reply in time) sends `end`
    // first, so the strict server is not left spinning: after the
    // application restarts the next rollout connects and runs.
    let sim = sim_with(strict_restarting());
    let cfg = strict_config(&sim);
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.03, 0.0, 0.3, 0.4);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    sim.set_faults(Faults {
        silent_from_sample: Some(3),
        ..Default::default()
    });
    let out = fault_of(t.execute(&traj, 0), 0);
    assert!(
        matches!(out.iiwa(), IiwaError::Timeout { .. }),
        "{}",
        out.measurement
    );
    wait_for("the servo to stop", || !sim.is_servoing());
    sim.set_faults(Faults::default());
    for k in 1..3 {
        let out = t.execute(&traj, k).unwrap();
        assert_eq!(status(&out), "no-measurement", "{}", out.measurement);
    }
    assert_eq!(sim.connections(), 2);
    assert!(!sim.is_stuck(), "the client closed without `end`");
    let lines = sim.commands();
    let stop = lines
        .iter()
        .position(|l| l == "stopDirectServoJoints")
        .unwrap();
    assert_eq!(
        lines[stop + 1],
        "end",
        "end right after the stop: {lines:?}"
    );
    drop(t);
    wait_for("`end`", || {
        sim.commands().last().map(String::as_str) == Some("end")
    });
}

#[test]
fn a_client_that_closes_without_end_leaves_the_strict_server_stuck() {
    let sim = sim_with(strict_restarting());
    {
        let mut raw = Raw::connect(sim.addr(), Duration::from_secs(2));
        raw.joints("getJointsPositions\n");
        assert_eq!(raw.ask("startDirectServoJoints\n"), "done\n");
    } // closed without `end`
    wait_for("the sim to notice", || sim.is_stuck());
    assert!(sim.is_servoing(), "the real server's servo keeps running");
    // The port still takes connections, but no one answers.
    let timeouts = Timeouts {
        connect: Duration::from_secs(1),
        reply: Duration::from_millis(200),
        ptp_margin: Duration::from_secs(1),
    };
    let mut c = KstClient::connect(
        sim.addr(),
        timeouts,
        Envelope::iiwa7(0.1, 0.5, 0.005).unwrap(),
    )
    .expect("the kernel accepts the connection");
    let e = c.joints().unwrap_err();
    assert!(matches!(e, IiwaError::Timeout { .. }), "{e}");
    // The lenient sim (as before) serves the next client.
    let lenient = sim_for_tests();
    drop(Raw::connect(lenient.addr(), Duration::from_secs(2)));
    wait_for("the lenient sim to see the first client", || {
        lenient.connections() == 1
    });
    let mut raw = Raw::connect(lenient.addr(), Duration::from_secs(2));
    raw.joints("getJointsPositions\n");
    assert!(!lenient.is_stuck());
}

// ---- 2. settle times -------------------------------------------------------

/// One realtime rollout against a stand-in camera with a fixed t_c; returns
/// (d_mm, reward_sample).
fn scored(start_settle: f64, stop_settle: f64) -> (f64, u64) {
    let o = nominal_tool();
    let cam = TargetCamera {
        target_mm: [(o.x + 0.05) * 1e3 - 20.0, 0.0, o.z * 1e3],
        t_c_s: 0.25,
        catch_radius_mm: 5.0,
    };
    let opts = SimOptions::for_tests().with_camera(Box::new(cam), "127.0.0.1:0".parse().unwrap());
    let sim = sim_with(opts);
    let mut cfg = config(sim.addr(), sim.camera_addr());
    cfg.realtime = true;
    cfg.max_lateness_s = 0.5;
    cfg.servo.start_settle_s = start_settle;
    cfg.servo.stop_settle_s = stop_settle;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    // Moving fast at t_c = 0.25 s: a shifted reference would show in d.
    let traj = min_jerk(0.05, 0.0, 0.4, 0.5);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    let out = t.execute(&traj, 1).unwrap();
    assert_eq!(status(&out), "ok", "{}", out.measurement);
    (
        out.measurement["d_mm"].as_f64().unwrap(),
        out.measurement["reward_sample"].as_u64().unwrap(),
    )
}

#[test]
fn settle_times_leave_t_c_and_the_reward_where_they_were() {
    let (d0, k0) = scored(0.0, 0.0);
    let (d1, k1) = scored(0.4, 0.3);
    assert_eq!(k0, k1);
    assert_eq!(k0, 24, "t_c = 0.25 s is sample 24");
    // The cup moves ~0.2 mm per ms at t_c: a settle time leaking into the
    // reference would move d by ~80 mm.
    assert!((d0 - d1).abs() < 3.0, "d without settle {d0}, with {d1}");
}

#[test]
fn a_client_without_settle_loses_the_first_samples_on_the_strict_sim() {
    for (settle, lost) in [(0.0, true), (0.5, false)] {
        let sim = sim_with(strict());
        let mut cfg = strict_config(&sim);
        cfg.realtime = true;
        cfg.max_lateness_s = 0.5;
        cfg.servo.start_settle_s = settle;
        let op = operator(10);
        let mut t = task(&cfg, &op, false);
        let traj = min_jerk(0.03, 0.0, 0.5, 0.6);
        sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
        let result = t.execute(&traj, 0);
        let n = sim.ignored_samples();
        if lost {
            // 0.2 s of 5 ms samples arrive before the motion exists.
            assert!(n >= 20, "{n} samples ignored: {result:?}");
            // The arm standing still while the targets move may be seen
            // as a servo that stopped following: a fault, not a reward.
            if result.is_err() {
                let f = fault_of(result, 0);
                assert!(
                    matches!(f.iiwa(), IiwaError::NotFollowing { .. }),
                    "{}",
                    f.measurement
                );
            }
        } else {
            let out = result.unwrap();
            assert_eq!(n, 0, "{}", out.measurement);
            assert_eq!(status(&out), "no-measurement", "{}", out.measurement);
        }
    }
}

// ---- 3. a servo that stops silently ----------------------------------------

#[test]
fn a_servo_that_stops_silently_is_a_fault() {
    for options in [strict_restarting(), SimOptions::for_tests()] {
        let sim = sim_with(options);
        let mut cfg = strict_config(&sim);
        // The stall time runs on the wall clock the arm moves by.
        cfg.realtime = true;
        cfg.max_lateness_s = 0.5;
        let op = operator(10);
        let mut t = task(&cfg, &op, false);
        let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
        sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
        sim.set_faults(Faults {
            servo_stops_at_sample: Some(10),
            ..Default::default()
        });
        let out = fault_of(t.execute(&traj, 3), 3);
        assert!(
            matches!(out.iiwa(), IiwaError::NotFollowing { .. }),
            "{}",
            out.measurement
        );
        let reason = out.measurement["reason"].as_str().unwrap();
        assert!(reason.contains("stopped following"), "{reason}");
        let acked = out.measurement["servo"]["samples_acknowledged"]
            .as_u64()
            .unwrap();
        let samples = t.plan(&traj).unwrap().0.joints.len() as u64;
        assert!(acked < samples / 2, "stopped late: {acked} of {samples}");
        assert_eq!(out.measurement["servo_stopped"], true);
        wait_for("the servo to stop", || !sim.is_servoing());
        // The connection is fine: the next rollout runs on it.
        sim.set_faults(Faults::default());
        let out = t.execute(&traj, 4).unwrap();
        assert_eq!(status(&out), "no-measurement", "{}", out.measurement);
        assert_eq!(sim.connections(), 1);
    }
}

#[test]
fn a_tracking_error_over_the_bound_is_a_fault() {
    let sim = sim_for_tests();
    let mut cfg = config(sim.addr(), None);
    cfg.servo.max_tracking_error_deg = 0.05;
    cfg.realtime = true; // faster than planned, the bound is off
    cfg.max_lateness_s = 0.5;
    cfg.reward.timeout_s = 0.1;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    let out = fault_of(t.execute(&traj, 0), 0);
    assert!(
        matches!(out.iiwa(), IiwaError::NotFollowing { .. }),
        "{}",
        out.measurement
    );
    let reason = out.measurement["reason"].as_str().unwrap();
    assert!(
        reason.contains("from its target (at most 0.05 deg"),
        "{reason}"
    );
    wait_for("the servo to stop", || !sim.is_servoing());
}

#[test]
fn the_strict_server_never_naks_a_servo_target_it_stops_instead() {
    let sim = sim_with(strict());
    let mut raw = Raw::connect(sim.addr(), Duration::from_secs(2));
    let q0 = raw.joints("getJointsPositions\n");
    assert_eq!(raw.ask("startDirectServoJoints\n"), "done\n");
    std::thread::sleep(Duration::from_millis(250));
    let mut jump = q0;
    jump[0] += 0.5;
    let a = raw.joints(&jpjp(&jump));
    assert!((a - q0).amax() < 1e-9);
    std::thread::sleep(Duration::from_millis(30));
    let b = raw.joints(&jpjp(&q0));
    assert_eq!(a, b, "the arm stands after the safety stop");
    assert_eq!(raw.ask("stopDirectServoJoints\n"), "done\n");
    raw.writer.write_all(b"end\n").unwrap();
}

// ---- 4. the saturating step ------------------------------------------------

#[test]
fn the_kst_step_saturates_and_is_small_for_small_errors() {
    let s = ServoStep::KST;
    assert!((s.step(1.0) - 0.07).abs() < 1e-12);
    assert!((s.step(-1.0) + 0.07).abs() < 1e-12);
    assert_eq!(s.step(0.0), 0.0);
    for e in [1e-4, 1e-3, 0.01, 0.03] {
        let st = s.step(e);
        assert!(st > 0.0 && st < e, "step({e}) = {st}");
    }
    // Monotone.
    let mut last = 0.0;
    for i in 1..200 {
        let st = s.step(i as f64 * 1e-3);
        assert!(st >= last);
        last = st;
    }
}

/// Share of a 0.01 rad step of A1 covered after ~40 ms, and the elapsed time.
fn moved_share(options: SimOptions) -> (f64, f64) {
    let sim = sim_with(options);
    let mut raw = Raw::connect(sim.addr(), Duration::from_secs(2));
    let q0 = raw.joints("getJointsPositions\n");
    assert_eq!(raw.ask("startDirectServoJoints\n"), "done\n");
    std::thread::sleep(Duration::from_millis(250)); // past the strict start-up
    let mut target = q0;
    target[0] += 0.01;
    let t0 = Instant::now();
    raw.joints(&jpjp(&target));
    std::thread::sleep(Duration::from_millis(40));
    let later = raw.joints(&jpjp(&target));
    let elapsed = t0.elapsed().as_secs_f64();
    assert_eq!(raw.ask("stopDirectServoJoints\n"), "done\n");
    ((later[0] - q0[0]) / 0.01, elapsed)
}

/// The model's share after `t` s, integrated the way the server steps (1 ms).
fn model_share(t: f64) -> f64 {
    let (tau, s) = (0.04, ServoStep::KST);
    let a = 1.0 - (-0.001f64 / tau).exp();
    let mut e = 0.01;
    for _ in 0..(t * 1000.0).round() as usize {
        e -= a * s.step(e);
    }
    1.0 - e / 0.01
}

#[test]
fn the_strict_servo_lags_more_than_a_first_order_filter() {
    let (share, elapsed) = moved_share(strict());
    let (lo, hi) = (model_share(0.04), model_share(elapsed));
    assert!(
        share > lo - 0.02 && share < hi + 0.02,
        "moved {share} after {elapsed} s ({lo} .. {hi})"
    );
    // A first-order lag of 40 ms would have covered 63% by now.
    assert!(share < 0.5, "{share}");
    let (lenient, _) = moved_share(SimOptions::for_tests());
    assert!(lenient > 0.6, "{lenient}");
}

// ---- 5. timing -------------------------------------------------------------

#[test]
fn the_send_jitter_is_in_the_measurement() {
    let sim = sim_for_tests();
    let mut cfg = config(sim.addr(), None);
    cfg.realtime = true;
    cfg.max_lateness_s = 0.5;
    cfg.reward.timeout_s = 0.1;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.02, 0.0, 0.2, 0.3);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    let out = t.execute(&traj, 0).unwrap();
    let j = &out.measurement["servo"]["send_lateness_ms"];
    let (p50, p99, max) = (
        j["p50"].as_f64().unwrap(),
        j["p99"].as_f64().unwrap(),
        j["max"].as_f64().unwrap(),
    );
    assert!(0.0 <= p50 && p50 <= p99 && p99 <= max, "{j}");
    assert!(
        (max - out.measurement["servo"]["max_lateness_ms"]
            .as_f64()
            .unwrap())
        .abs()
            < 1e-9
    );
    // And the robot's reply times beside it: each at least the loopback
    // round trip (> 0), the percentiles ordered.
    let r = &out.measurement["servo"]["reply_ms"];
    let (p50, p99, max) = (
        r["p50"].as_f64().unwrap(),
        r["p99"].as_f64().unwrap(),
        r["max"].as_f64().unwrap(),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{r}");
}
