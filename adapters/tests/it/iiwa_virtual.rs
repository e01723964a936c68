//! The whole adapter against the virtual iiwa over real loopback sockets.

use crate::common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::*;
use psearch_adapters::iiwa::kinematics::{Joints, joints_from_deg};
use psearch_adapters::iiwa::reward::Announcement;
use psearch_adapters::iiwa::{Faults, IiwaError, KstBehaviour, SimOptions, TargetCamera};
use psearch_core::{Rewards, Task};

#[test]
fn a_rollout_moves_the_arm_and_scores_the_camera_measurement() {
    // The cup moves 100 mm forward in 0.6 s and stays; the stand-in camera's
    // "ball" is 30 mm behind the final cup position, t_c = 0.75 s.
    let o = nominal_tool();
    let target_mm = [(o.x + 0.1) * 1e3 - 30.0, 0.0, o.z * 1e3];
    let cam = TargetCamera {
        target_mm,
        t_c_s: 0.75,
        catch_radius_mm: 15.0,
    };
    let opts = SimOptions::for_tests().with_camera(Box::new(cam), "127.0.0.1:0".parse().unwrap());
    let sim = sim_with(opts);
    let mut cfg = config(sim.addr(), sim.camera_addr());
    cfg.realtime = true; // the camera's t_c is on the wall clock
    cfg.max_lateness_s = 0.5; // a loaded test machine may wake the sender late
    let op = operator(10);
    let mut task = task(&cfg, &op, false);
    let traj = min_jerk(0.1, 0.0, 0.6, 0.9);
    let out = task.execute(&traj, 7).unwrap();
    assert_eq!(status(&out), "ok", "{}", out.measurement);
    let d = out.measurement["d_mm"].as_f64().unwrap();
    // Independent: the cup settled on the planned end point (40 ms lag, 150 ms after the move).
    assert!((d.abs() - 30.0).abs() < 1.5, "d = {d}");
    assert_eq!(out.success, Some(false));
    assert_eq!(out.measurement["raw"]["episode"], 7);
    assert_eq!(out.measurement["source"], "udp");
    let Rewards::Log(r) = &out.rewards else {
        panic!("log rewards expected")
    };
    assert_eq!(r.len(), traj.steps());
    // t_c = 0.75 s from servo start is trajectory time 0.75 s: sample 74.
    assert_eq!(out.measurement["reward_sample"], 74);
    assert!((r[74] - (-0.01 * d * d)).abs() < 1e-12);
    assert_eq!(r.iter().filter(|v| v.is_finite()).count(), 1);
    // The arm ended where the plan ended.
    let end = task.plan(&traj).unwrap().0.joints.last().copied().unwrap();
    assert!((sim.joints() - end).amax() <= 5e-7);
    // State machine on the wire.
    let seq = command_sequence(&sim.commands());
    assert_eq!(
        seq,
        [
            "getJointsPositions",
            "getJointsPositions",
            "startDirectServoJoints",
            "jpJP...",
            "stopDirectServoJoints"
        ],
        "{seq:?}"
    );
    // The operator saw the summary before the first motion.
    let op = op.lock().unwrap();
    assert!(
        op.shown[0].contains("peak velocity") && op.shown[0].contains("A7"),
        "{}",
        op.shown[0]
    );
    assert_eq!(op.asked, ["Move the robot?"]);
}

#[test]
fn a_far_start_gets_a_slow_ptp_move_first() {
    let sim = sim_for_tests();
    sim.set_joints(Joints::zeros()); // the arm straight up
    let cfg = config(sim.addr(), None);
    let op = operator(10);
    let mut task = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.05, 0.6, 0.7);
    let out = task.execute(&traj, 0).unwrap();
    // No camera: the measurement times out, the operator enters none.
    assert_eq!(status(&out), "no-measurement", "{}", out.measurement);
    assert_eq!(out.success, Some(false));
    let lines = sim.commands();
    let seq = command_sequence(&lines);
    assert_eq!(
        seq,
        [
            "getJointsPositions",
            "jRelVel",
            "jp",
            "doPTPinJS",
            "getJointsPositions",
            "startDirectServoJoints",
            "jpJP...",
            "stopDirectServoJoints"
        ],
        "{seq:?}"
    );
    assert_eq!(lines[1], "jRelVel_0.100000_");
    // The PTP target is the plan's first sample, and the first servo sample too.
    let first = task.plan(&traj).unwrap().0.joints[0];
    let jp: Vec<f64> = lines[2]
        .trim_start_matches("jp_")
        .trim_end_matches('_')
        .split('_')
        .map(|v| v.parse().unwrap())
        .collect();
    for j in 0..7 {
        assert!((jp[j] - first[j]).abs() <= 5e-7);
    }
    assert!(
        lines[6].starts_with("jpJP_") && lines[6][5..] == lines[2][3..],
        "{} vs {}",
        lines[6],
        lines[2]
    );
    assert!(out.measurement["ptp"]["largest_move_deg"].as_f64().unwrap() > 50.0);
    assert_eq!(out.measurement["servo"]["ptp_to_start"], true);
}

#[test]
fn ptp_moves_take_the_time_the_speed_implies() {
    let mut opts = SimOptions::for_tests();
    opts.ptp_time_scale = 1.0;
    let sim = sim_with(opts);
    let start = sim.joints();
    let mut c = psearch_adapters::iiwa::client::KstClient::connect(
        sim.addr(),
        Default::default(),
        psearch_adapters::iiwa::client::Envelope::iiwa7(0.1, 0.5, 0.005).unwrap(),
    )
    .unwrap();
    c.set_relative_velocity(0.5).unwrap();
    let mut target = start;
    target[0] += 0.2; // A1 at 0.5 x 98 deg/s: 0.234 s cruise, the sim takes 1.5x + 50 ms
    let t = Instant::now();
    c.ptp(&target, Duration::from_secs(1)).unwrap();
    let el = t.elapsed().as_secs_f64();
    assert!((0.38..1.0).contains(&el), "PTP took {el} s");
    // The target went out with 6 decimals.
    assert!((c.joints().unwrap() - target).amax() <= 5e-7);
}

#[test]
fn an_arm_already_at_the_start_goes_straight_to_servoing_and_the_lag_shows() {
    let sim = sim_for_tests();
    let cfg = config(sim.addr(), None);
    let op = operator(10);
    let task = task(&cfg, &op, false);
    let mut cfg2 = cfg.clone();
    cfg2.realtime = true;
    cfg2.max_lateness_s = 0.5;
    let mut rt = common::task(&cfg2, &op, false);
    let traj = min_jerk(0.1, -0.05, 0.6, 0.7);
    let first = task.plan(&traj).unwrap().0.joints[0];
    sim.set_joints(first);
    let out = rt.execute(&traj, 1).unwrap();
    let seq = command_sequence(&sim.commands());
    assert_eq!(
        seq[..3],
        [
            "getJointsPositions",
            "getJointsPositions",
            "startDirectServoJoints"
        ]
    );
    // DirectServo lags: tracking error of tens of ms at the peak speed.
    let err = out.measurement["servo"]["max_tracking_error_deg"]
        .as_f64()
        .unwrap();
    assert!(err > 0.1 && err < 10.0, "tracking error {err} deg");
}

#[test]
fn refused_trajectories_never_move_the_arm() {
    let sim = sim_for_tests();
    let cfg = config(sim.addr(), None);
    let op = operator(10);
    let mut task = task(&cfg, &op, false);
    let mut boxed = cfg.clone();
    boxed.safety.workspace_max_m[0] = nominal_tool().x + 0.05;
    let mut boxed = common::task(&boxed, &op, false);
    let mut brisk = cfg.clone();
    brisk.safety.acceleration_limit_rad_s2 = 1e4;
    let mut brisk = common::task(&brisk, &op, false);
    // Out of reach, too fast, out of the box.
    for (traj, kind) in [
        (min_jerk(1.0, 0.0, 0.5, 0.6), "ik"),
        (min_jerk(0.0, -0.15, 0.05, 0.2), "velocity"),
        (min_jerk(0.1, 0.0, 0.5, 0.6), "workspace"),
    ] {
        let t = match kind {
            "workspace" => &mut boxed,
            "velocity" => &mut brisk,
            _ => &mut task,
        };
        let out = t.execute(&traj, 0).unwrap();
        assert_eq!(status(&out), "refused", "{kind}: {}", out.measurement);
        assert_eq!(
            out.measurement["refusal"]["kind"], kind,
            "{}",
            out.measurement
        );
        assert_eq!(out.success, Some(false));
        assert!(all_zero(&out));
    }
    // A jerky start: the path does not start at rest.
    let jerky = trajectory(20, DT, |t| ([0.3 * t, 0.0], [0.3, 0.0]));
    let out = task.execute(&jerky, 0).unwrap();
    assert_eq!(
        out.measurement["refusal"]["kind"], "acceleration",
        "{}",
        out.measurement
    );
    assert!(sim.commands().is_empty(), "{:?}", sim.commands());
    assert_eq!(sim.connections(), 0);
}

#[test]
fn a_dry_run_goes_through_everything_but_the_motion() {
    let sim = sim_for_tests();
    sim.set_joints(Joints::zeros());
    let cfg = config(sim.addr(), None);
    let op = operator(10);
    let mut task = task(&cfg, &op, true);
    let out = task.execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 0).unwrap();
    assert_eq!(status(&out), "dry-run");
    assert_eq!(out.success, None);
    assert!(out.measurement["ptp"]["expected_s"].as_f64().unwrap() > 1.0);
    assert_eq!(sim.commands(), ["getJointsPositions"]);
    assert_eq!(sim.joints(), Joints::zeros());
    assert!(op.lock().unwrap().shown[0].contains("DRY RUN"));
}

#[test]
fn declining_the_summary_stops_the_run_before_any_motion() {
    let sim = sim_for_tests();
    let cfg = config(sim.addr(), None);
    let op = operator(0);
    let mut task = task(&cfg, &op, false);
    let e = task
        .execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("declined rollout 3"), "{e}");
    assert_eq!(sim.commands(), ["getJointsPositions"]);
}

#[test]
fn confirmation_is_asked_once_or_before_each_rollout() {
    // The sim serves the second task after the first one's `end`.
    let sim =
        sim_with(SimOptions::for_tests().with_behaviour(KstBehaviour::lenient().keep_serving()));
    let mut cfg = config(sim.addr(), None);
    cfg.reward.timeout_s = 0.05;
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    t.execute(&traj, 0).unwrap();
    t.execute(&traj, 1).unwrap();
    assert_eq!(
        op.lock()
            .unwrap()
            .asked
            .iter()
            .filter(|q| q.as_str() == "Move the robot?")
            .count(),
        1
    );
    // Like the real server, the sim serves one client at a time.
    drop(t);
    cfg.confirm_each_rollout = true;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    t.execute(&traj, 0).unwrap();
    t.execute(&traj, 1).unwrap();
    assert_eq!(
        op.lock()
            .unwrap()
            .asked
            .iter()
            .filter(|q| q.as_str() == "Move the robot?")
            .count(),
        2
    );
}

/// Runs one rollout under `faults`; returns its fault and the sim. The
/// sim keeps serving after `end`, which psearch sends before it drops a
/// connection it no longer trusts.
fn faulty_rollout(
    faults: Faults,
    tweak: impl FnOnce(&mut psearch_adapters::iiwa::IiwaTaskConfig),
) -> (Faulted, psearch_adapters::iiwa::SimHandle, SharedOperator) {
    faulty_rollout_on(
        SimOptions::for_tests().with_behaviour(KstBehaviour::lenient().keep_serving()),
        faults,
        tweak,
    )
}

/// [`faulty_rollout`] against a virtual robot with `options`.
fn faulty_rollout_on(
    options: SimOptions,
    faults: Faults,
    tweak: impl FnOnce(&mut psearch_adapters::iiwa::IiwaTaskConfig),
) -> (Faulted, psearch_adapters::iiwa::SimHandle, SharedOperator) {
    let sim = sim_with(options);
    let mut cfg = config(sim.addr(), None);
    cfg.timeouts.reply_s = 0.1;
    cfg.reward.timeout_s = 0.1;
    tweak(&mut cfg);
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let first = t.plan(&traj).unwrap().0.joints[0];
    sim.set_joints(first);
    sim.set_faults(faults);
    let start = Instant::now();
    let out = fault_of(t.execute(&traj, 4), 4);
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "the fault took {:?}",
        start.elapsed()
    );
    // The sim must not be servoing any more.
    let deadline = Instant::now() + Duration::from_secs(2);
    while sim.is_servoing() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!sim.is_servoing(), "the virtual robot still servoes");
    // Recovery: with the faults cleared the next rollout runs (reconnecting if needed).
    sim.set_faults(Faults::default());
    let out2 = t.execute(&traj, 5).unwrap();
    assert_eq!(status(&out2), "no-measurement", "{}", out2.measurement);
    (out, sim, op)
}

fn stop_sent_after_fault(sim: &psearch_adapters::iiwa::SimHandle) -> bool {
    let lines = sim.commands();
    let start = lines
        .iter()
        .position(|l| l == "startDirectServoJoints")
        .unwrap();
    lines[start..].iter().any(|l| l == "stopDirectServoJoints")
}

#[test]
fn a_nak_while_servoing_stops_the_servo_and_fails_the_rollout() {
    let (out, sim, op) = faulty_rollout(
        Faults {
            nak_at_sample: Some(5),
            ..Default::default()
        },
        |_| {},
    );
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("refused `jpJP` (nak)"),
        "{}",
        out.measurement
    );
    assert_eq!(out.measurement["servo_stopped"], true);
    assert_eq!(out.measurement["servo"]["samples_acknowledged"], 5);
    assert!(stop_sent_after_fault(&sim));
    let lines = sim.commands();
    let start = lines
        .iter()
        .position(|l| l == "startDirectServoJoints")
        .unwrap();
    // No servo target after the refused one: the next command is the stop.
    assert_eq!(lines[start + 7], "stopDirectServoJoints");
    // The connection was kept (a nak is an answer).
    assert_eq!(sim.connections(), 1);
    // Counted as a nak, with the robot's typed error as its source.
    assert!(matches!(out.iiwa(), IiwaError::Nak { .. }));
    let psearch_core::Error::Fault { reason, .. } = &out.error else {
        unreachable!()
    };
    assert_eq!(reason, "nak");
    // A fault asks nothing (the run stops): the summary once, then the
    // recovery rollout's request for a measurement.
    assert_eq!(
        op.lock().unwrap().asked,
        ["Move the robot?", "measurement for episode 5"]
    );
}

#[test]
fn missing_replies_time_out_stop_the_servo_and_drop_the_connection() {
    let (out, sim, _) = faulty_rollout(
        Faults {
            silent_from_sample: Some(3),
            ..Default::default()
        },
        |_| {},
    );
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("no reply to `jpJP` within 0.100 s"),
        "{}",
        out.measurement
    );
    assert!(stop_sent_after_fault(&sim));
    assert_eq!(sim.connections(), 2, "the next rollout reconnects");
}

#[test]
fn a_dropped_connection_fails_the_rollout_and_the_next_one_reconnects() {
    let (out, sim, _) = faulty_rollout(
        Faults {
            disconnect_at_sample: Some(4),
            ..Default::default()
        },
        |_| {},
    );
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("connection closed"),
        "{}",
        out.measurement
    );
    assert_eq!(sim.connections(), 2);
}

#[test]
fn slow_replies_time_out() {
    let (out, sim, _) = faulty_rollout(
        Faults {
            reply_delay: Duration::from_millis(300),
            delay_from_sample: Some(2),
            ..Default::default()
        },
        |_| {},
    );
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("no reply to `jpJP`"),
        "{}",
        out.measurement
    );
    // The late reply may still be in flight: the connection is replaced.
    assert_eq!(sim.connections(), 2);
}

#[test]
fn replies_slower_than_the_servo_rate_fail_by_lateness() {
    let (out, sim, _) = faulty_rollout(
        Faults {
            reply_delay: Duration::from_millis(20),
            delay_from_sample: Some(2),
            ..Default::default()
        },
        |c| {
            c.realtime = true;
            c.max_lateness_s = 0.03;
        },
    );
    let reason = out.measurement["reason"].as_str().unwrap();
    assert!(reason.contains("behind schedule"), "{}", out.measurement);
    // The stall was the robot's: its reply to the sample before took at
    // least the 20 ms delay, and the message says so.
    let reply_ms: f64 = reason
        .rsplit("the sample before took ")
        .next()
        .and_then(|t| t.strip_suffix(" ms"))
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no reply time in {reason:?}"));
    assert!(reply_ms >= 20.0, "{reason}");
    assert_eq!(out.measurement["servo_stopped"], true);
    assert!(stop_sent_after_fault(&sim));
    assert_eq!(sim.connections(), 1);
}

#[test]
fn every_fault_ends_in_a_stopped_servo_on_the_strict_server_too() {
    // The real server's ways (the operator restarting its application
    // after `end`): nak, drop, silence and delay still end in a stopped
    // servo, and the next rollout runs.
    let faults = [
        Faults {
            nak_at_sample: Some(5),
            ..Default::default()
        },
        Faults {
            disconnect_at_sample: Some(4),
            ..Default::default()
        },
        Faults {
            silent_from_sample: Some(3),
            ..Default::default()
        },
        Faults {
            reply_delay: Duration::from_millis(300),
            delay_from_sample: Some(2),
            ..Default::default()
        },
    ];
    for f in faults {
        let options = SimOptions::for_tests().with_behaviour(KstBehaviour::real().keep_serving());
        let (out, sim, _) = faulty_rollout_on(options, f.clone(), |c| {
            c.servo.start_settle_s = 0.3;
        });
        if f.disconnect_at_sample.is_none() {
            assert!(stop_sent_after_fault(&sim), "{f:?}: {}", out.measurement);
        }
        assert!(!sim.is_stuck(), "{f:?}: closed without `end`");
    }
}

#[test]
fn a_ptp_that_never_ends_times_out() {
    let sim = sim_for_tests();
    let mut cfg = config(sim.addr(), None);
    cfg.timeouts.ptp_margin_s = 0.3;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let mut near = t.plan(&min_jerk(0.05, 0.0, 0.5, 0.6)).unwrap().0.joints[0];
    near[0] += 0.05; // a PTP of ~0.5 s
    sim.set_joints(near);
    sim.set_faults(Faults {
        ptp_never_finishes: true,
        ..Default::default()
    });
    let out = fault_of(t.execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 0), 0);
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("doPTPinJS (end of motion)"),
        "{}",
        out.measurement
    );
    assert!(
        !sim.commands()
            .iter()
            .any(|l| l.starts_with("startDirectServoJoints"))
    );
}

#[test]
fn a_fault_ends_the_rollout_with_the_robots_typed_error() {
    let sim = sim_for_tests();
    let cfg = config(sim.addr(), None);
    let op = operator(1); // yes to the summary, and nothing else is asked
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    sim.set_joints(t.plan(&traj).unwrap().0.joints[0]);
    sim.set_faults(Faults {
        nak_at_sample: Some(1),
        ..Default::default()
    });
    let out = fault_of(t.execute(&traj, 2), 2);
    let e = out.error.to_string();
    assert!(
        e.starts_with("rollout 2: iiwa: servoing failed: ") && e.contains("nak"),
        "{e}"
    );
    assert!(!sim.is_servoing());
    // The robot's refusal reaches the caller with its type.
    assert!(matches!(out.iiwa(), IiwaError::Nak { .. }));
    assert_eq!(op.lock().unwrap().asked, ["Move the robot?"]);
    let shown = op.lock().unwrap().shown.join("\n");
    assert!(
        shown.contains("nothing is recorded for rollout 2") && shown.contains("psearch resume"),
        "{shown}"
    );
}

#[test]
fn a_refused_connection_reaches_the_caller_as_a_typed_iiwa_error() {
    // A port nobody listens on; the operator is asked nothing.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let cfg = config(port, None);
    let op = operator(0);
    let mut t = task(&cfg, &op, false);
    let err = t
        .execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 3)
        .expect_err("a refused connection is a fault");
    let psearch_core::Error::Fault {
        context,
        source,
        reason,
        ..
    } = &err
    else {
        panic!("expected Error::Fault, got {err:?}")
    };
    assert_eq!(context, "iiwa: reading the joint positions failed");
    assert_eq!(reason, "io");
    let iiwa = source
        .downcast_ref::<IiwaError>()
        .unwrap_or_else(|| panic!("the source is not an IiwaError: {source:?}"));
    assert!(
        matches!(iiwa, IiwaError::Io { .. }) && iiwa.is_connection_fault(),
        "{iiwa:?}"
    );
    assert!(iiwa.to_string().contains(&port.to_string()), "{iiwa}");
    assert_eq!(err.to_string(), format!("rollout 3: {context}: {iiwa}"));
    assert!(op.lock().unwrap().asked.is_empty());
}

#[test]
fn no_robot_is_a_fault_not_a_panic() {
    // A port nobody listens on.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let cfg = config(port, None);
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let out = fault_of(t.execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 0), 0);
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains(&port.to_string()),
        "{}",
        out.measurement
    );
}

/// A stand-in tracker: on each "start" announcement it sends a datagram for
/// the wrong episode, then (after `delay`) the right one.
fn tracker(reply_right: bool) -> (std::net::SocketAddr, std::thread::JoinHandle<()>) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = sock.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            let a: Announcement = serde_json::from_slice(&buf[..n]).unwrap();
            let to = a.reply_to.unwrap();
            let wrong = format!(r#"{{"episode": {}, "d_mm": 1.0}}"#, a.episode + 1);
            sock.send_to(wrong.as_bytes(), &to).unwrap();
            sock.send_to(b"{not json", &to).unwrap();
            if reply_right {
                let right = format!(
                    r#"{{"episode": {}, "t_c_s": 0.12, "ball_mm": [10, 0, 0], "cup_mm": [0, 0, 0]}}"#,
                    a.episode
                );
                sock.send_to(right.as_bytes(), &to).unwrap();
            }
        }
    });
    (addr, h)
}

#[test]
fn measurements_for_the_wrong_episode_are_rejected() {
    let sim = sim_for_tests();
    let (tracker_addr, h) = tracker(true);
    let cfg = config(sim.addr(), Some(tracker_addr));
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let out = t.execute(&traj, 11).unwrap();
    h.join().unwrap();
    assert_eq!(status(&out), "ok", "{}", out.measurement);
    let rejected = out.measurement["rejected"].as_array().unwrap();
    assert_eq!(rejected.len(), 2, "{rejected:?}");
    assert!(
        rejected[0]
            .as_str()
            .unwrap()
            .contains("episode 12 (expected 11)")
    );
    // d = 10 mm, r = exp(-1) at trajectory time 0.12 s: sample 11.
    let Rewards::Log(r) = &out.rewards else {
        panic!()
    };
    assert!((r[11] + 1.0).abs() < 1e-12);
    assert_eq!(out.measurement["raw"]["ball_mm"][0], 10);
    assert_eq!(out.success, Some(true));
}

#[test]
fn a_missing_measurement_times_out_into_manual_entry() {
    let sim = sim_for_tests();
    let (tracker_addr, h) = tracker(false);
    let mut cfg = config(sim.addr(), Some(tracker_addr));
    cfg.reward.timeout_s = 0.2;
    let op = operator(10);
    op.lock()
        .unwrap()
        .measurements
        .push_back(Some("-12.5 0.2 missed".into()));
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let started = Instant::now();
    let out = t.execute(&traj, 3).unwrap();
    h.join().unwrap();
    assert!(started.elapsed() >= Duration::from_millis(200));
    assert_eq!(status(&out), "ok", "{}", out.measurement);
    assert_eq!(out.measurement["source"], "operator");
    let Rewards::Log(r) = &out.rewards else {
        panic!()
    };
    assert!((r[19] - (-0.01 * 12.5 * 12.5)).abs() < 1e-12);
    assert_eq!(out.success, Some(false));
    assert!(
        op.lock()
            .unwrap()
            .asked
            .contains(&"measurement for episode 3".to_string())
    );
}

#[test]
fn without_t_c_the_reward_sits_at_the_configured_or_last_sample() {
    // The sim serves the second task after the first one's `end`.
    let sim =
        sim_with(SimOptions::for_tests().with_behaviour(KstBehaviour::lenient().keep_serving()));
    let mut cfg = config(sim.addr(), None);
    cfg.reward.source = psearch_adapters::iiwa::config::SourceKind::Manual;
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let op = operator(10);
    op.lock()
        .unwrap()
        .measurements
        .extend([Some("3".to_string()), Some("3".to_string())]);
    let mut t = task(&cfg, &op, false);
    let out = t.execute(&traj, 0).unwrap();
    let Rewards::Log(r) = &out.rewards else {
        panic!()
    };
    assert!((r[traj.steps() - 1] + 0.09).abs() < 1e-12);
    assert_eq!(
        out.success,
        Some(true),
        "|d| = 3 mm is under the 15 mm default"
    );
    cfg.reward.default_t_c_s = Some(0.1);
    drop(t); // one client at a time
    let mut t = task(&cfg, &op, false);
    let out = t.execute(&traj, 1).unwrap();
    let Rewards::Log(r) = &out.rewards else {
        panic!()
    };
    assert!((r[9] + 0.09).abs() < 1e-12, "{}", out.measurement);
}

#[test]
fn joint_logs_hold_commanded_and_measured_joints() {
    let dir = tempfile::tempdir().unwrap();
    let sim = sim_for_tests();
    let mut cfg = config(sim.addr(), None);
    cfg.joint_log_dir = Some(dir.path().to_path_buf());
    cfg.reward.timeout_s = 0.05;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.05, 0.0, 0.5, 0.6);
    let n = t.plan(&traj).unwrap().0.joints.len();
    t.execute(&traj, 9).unwrap();
    let text = std::fs::read_to_string(dir.path().join("episode-9.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("t_s,cmd_a1") && lines[0].ends_with("meas_a7"));
    assert_eq!(lines.len(), n + 1);
    assert_eq!(lines[1].split(',').count(), 15);
}

#[test]
fn the_virtual_camera_gets_the_executed_cup_path() {
    use psearch_adapters::iiwa::{Camera, ExecutedMotion, Observation};
    use std::sync::{Arc, Mutex};
    struct Spy(Arc<Mutex<Option<ExecutedMotion>>>);
    impl Camera for Spy {
        fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation> {
            *self.0.lock().unwrap() = Some(motion.clone());
            None
        }
    }
    let seen = Arc::new(Mutex::new(None));
    let opts = SimOptions::for_tests()
        .with_camera(Box::new(Spy(seen.clone())), "127.0.0.1:0".parse().unwrap());
    let sim = sim_with(opts);
    let mut cfg = config(sim.addr(), sim.camera_addr());
    cfg.reward.timeout_s = 0.05;
    let op = operator(10);
    let mut t = task(&cfg, &op, false);
    let traj = min_jerk(0.08, 0.04, 0.6, 0.7);
    let plan = t.plan(&traj).unwrap().0;
    sim.set_joints(plan.joints[0]);
    t.execute(&traj, 6).unwrap();
    let m = seen
        .lock()
        .unwrap()
        .clone()
        .expect("the camera saw the motion");
    assert_eq!(m.episode, Some(6));
    assert_eq!(m.times_s.len(), plan.joints.len() + 1);
    assert_eq!(m.times_s[0], 0.0);
    assert!(m.times_s.windows(2).all(|w| w[1] >= w[0]));
    // The cup starts where the plan starts, and passes through the
    // trajectory's samples (the executed path lags, so compare the plan).
    let o = nominal_tool();
    assert!((m.cup_m[0] - plan.tool_targets[0]).norm() < 1e-6);
    let at = |t: usize| {
        o + psearch_core::nalgebra::Vector3::new(
            traj.positions[(t, 0)],
            0.0,
            traj.positions[(t, 1)],
        )
    };
    // Servo sample 2k (5 ms) is trajectory time 0.01 k: sample k - 1.
    for k in [1usize, 10, 25] {
        assert!((plan.tool_targets[2 * k] - at(k - 1)).norm() < 1e-12);
    }
    let _ = joints_from_deg(&[0.0; 7]);
}

#[test]
fn the_executed_motion_converts_back_to_a_policy_trajectory() {
    use psearch_adapters::iiwa::ExecutedMotion;
    use psearch_core::nalgebra::Vector3;
    // A cup moving at constant velocity (0.2, 0, -0.1) m/s from (1, 0, 2) m.
    let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.005).collect();
    let m = ExecutedMotion {
        episode: Some(1),
        cup_m: times
            .iter()
            .map(|&t| Vector3::new(1.0 + 0.2 * t, 0.0, 2.0 - 0.1 * t))
            .collect(),
        joints: vec![Joints::zeros(); times.len()],
        times_s: times,
    };
    let origin = Vector3::new(0.5, 0.0, 1.4);
    let t = m.to_trajectory(origin, 0.01).unwrap();
    assert_eq!((t.steps(), t.dims()), (50, 2));
    for k in 0..50 {
        let s = (k + 1) as f64 * 0.01;
        assert!((t.positions[(k, 0)] - (0.5 + 0.2 * s)).abs() < 1e-12);
        assert!((t.positions[(k, 1)] - (0.6 - 0.1 * s)).abs() < 1e-12);
        assert!(
            (t.velocities[(k, 0)] - 0.2).abs() < 1e-9 && (t.velocities[(k, 1)] + 0.1).abs() < 1e-9
        );
        assert!(t.accelerations[(k, 0)].abs() < 1e-6);
    }
    let empty = ExecutedMotion {
        episode: None,
        times_s: vec![0.0],
        joints: vec![Joints::zeros()],
        cup_m: vec![Vector3::zeros()],
    };
    assert!(empty.to_trajectory(origin, 0.01).is_none());
}

#[test]
fn an_arm_moved_during_the_confirmation_is_caught_before_servoing() {
    use psearch_adapters::iiwa::Operator;
    use std::sync::Arc;
    struct Nudger(Arc<psearch_adapters::iiwa::SimHandle>);
    impl Operator for Nudger {
        fn inform(&mut self, _: &str) {}
        fn confirm(&mut self, q: &str) -> bool {
            if q == "Move the robot?" {
                let mut j = self.0.joints();
                j[0] += 0.05; // someone pushes the arm in hand-guiding mode
                self.0.set_joints(j);
            }
            true
        }
        fn enter_measurement(
            &mut self,
            _: u64,
        ) -> Option<psearch_adapters::iiwa::reward::Measurement> {
            None
        }
    }
    let sim = Arc::new(sim_for_tests());
    let cfg = config(sim.addr(), None);
    let mut t = psearch_adapters::iiwa::IiwaTask::from_config(
        &cfg,
        std::path::Path::new("."),
        true,
        false,
        Box::new(Nudger(sim.clone())),
    )
    .unwrap();
    let out = fault_of(t.execute(&min_jerk(0.05, 0.0, 0.5, 0.6), 0), 0);
    assert!(matches!(out.iiwa(), IiwaError::Unsafe(_)));
    assert!(
        out.measurement["reason"]
            .as_str()
            .unwrap()
            .contains("not at the start"),
        "{}",
        out.measurement
    );
    assert!(!sim.commands().iter().any(|l| l == "startDirectServoJoints"));
}
