//! The KST wire, byte by byte: the virtual robot driven by a raw socket, and
//! the client driven by a scripted fake server.

use crate::common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use psearch_adapters::iiwa::IiwaError;
use psearch_adapters::iiwa::client::{Envelope, KstClient, Timeouts};
use psearch_adapters::iiwa::kinematics::Joints;
use psearch_adapters::iiwa::protocol::{Command, Reply, parse_reply};

fn jp(prefix: &str, q: &Joints) -> String {
    let mut a = [0.0; 7];
    a.copy_from_slice(q.as_slice());
    let c = match prefix {
        "jp" => Command::JointTarget(a),
        _ => Command::ServoTargetMeasured(a),
    };
    c.encode().unwrap()
}

#[test]
fn the_virtual_robot_answers_the_kst_subset() {
    let sim = sim_for_tests();
    let mut raw = Raw::connect(sim.addr(), Duration::from_secs(3));
    let q0 = raw.joints("getJointsPositions\n");
    assert!((q0 - sim.joints()).amax() < 1e-15);
    let mut far = q0;
    far[1] = 2.2; // beyond A2's 120 deg
    assert_eq!(raw.ask(&jp("jp", &far)), "nak\n");
    assert_eq!(
        raw.ask(&jp("jpJP", &q0)),
        "nak\n",
        "servo target while idle"
    );
    assert_eq!(raw.ask("doPTPinJS\n"), "nak\n", "PTP without a target");
    assert_eq!(raw.ask("jRelVel_2.0_\n"), "nak\n");
    assert_eq!(raw.ask("jRelVel_0.200000_\n"), "done\n");
    assert_eq!(raw.ask("bogus_1_\n"), "nak\n");
    assert_eq!(raw.ask("startDirectServoJoints\n"), "done\n");
    assert_eq!(raw.ask("startDirectServoJoints\n"), "nak\n");
    let mut near = q0;
    near[0] += 0.001;
    assert_eq!(raw.ask(&jp("jp", &near)), "done\n");
    let m = raw.joints(&jp("jpJP", &near));
    assert!((m - q0).amax() < 0.001 + 1e-12);
    let mut jump = q0;
    jump[0] += 0.5;
    assert_eq!(raw.ask(&jp("jpJP", &jump)), "nak\n", "a jump is refused");
    assert_eq!(raw.ask("stopDirectServoJoints\n"), "done\n");
    assert_eq!(raw.ask("stopDirectServoJoints\n"), "nak\n");
    // PTP: done at once, done again at the end.
    let mut target = q0;
    target[6] += 0.1;
    assert_eq!(raw.ask(&jp("jp", &target)), "done\n");
    assert_eq!(raw.ask("doPTPinJS\n"), "done\n");
    let mut second = String::new();
    raw.reader.read_line(&mut second).unwrap();
    assert_eq!(second, "done\n");
    assert!((raw.joints("getJointsPositions\n") - target).amax() <= 5e-7);
    // `end` shuts the server down.
    raw.writer.write_all(b"end\n").unwrap();
    let mut rest = String::new();
    assert_eq!(raw.reader.read_line(&mut rest).unwrap(), 0);
    let deadline = Instant::now() + Duration::from_secs(2);
    while !sim.is_shut_down() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(sim.is_shut_down());
}

#[test]
fn the_virtual_servo_lags_like_a_first_order_filter() {
    let sim = sim_for_tests(); // tau = 40 ms
    let mut raw = Raw::connect(sim.addr(), Duration::from_secs(3));
    let q0 = raw.joints("getJointsPositions\n");
    assert_eq!(raw.ask("startDirectServoJoints\n"), "done\n");
    let mut target = q0;
    target[0] += 0.01;
    let t0 = Instant::now();
    let first = raw.joints(&jp("jpJP", &target));
    assert!((first[0] - q0[0]).abs() < 1e-3, "no instant jump");
    std::thread::sleep(Duration::from_millis(40));
    let later = raw.joints(&jp("jpJP", &target));
    let elapsed = t0.elapsed().as_secs_f64();
    let share = (later[0] - q0[0]) / 0.01;
    // The sim saw the two targets at least 40 ms (the sleep) and at most
    // `elapsed` apart: 1 - exp(-dt / tau) lies between.
    let lo = 1.0 - (-1.0f64).exp();
    let hi = 1.0 - (-elapsed / 0.04f64).exp();
    assert!(
        share > lo - 0.01 && share < hi + 0.01,
        "moved {share} of the step after {elapsed} s ({lo} .. {hi})"
    );
    assert_eq!(raw.ask("stopDirectServoJoints\n"), "done\n");
}

#[test]
fn the_virtual_robot_is_loopback_only() {
    let e = psearch_adapters::iiwa::sim::spawn("0.0.0.0:0".parse().unwrap(), Default::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("loopback only"), "{e}");
}

/// A fake KST server: answers each received line with the next scripted
/// reply (raw bytes), records the lines.
fn fake_server(replies: Vec<&'static [u8]>) -> (std::net::SocketAddr, Arc<Mutex<Vec<String>>>) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let s2 = seen.clone();
    std::thread::spawn(move || {
        let (s, _) = l.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut r = BufReader::new(s.try_clone().unwrap());
        let mut w = s;
        for reply in replies {
            let mut line = String::new();
            if r.read_line(&mut line).unwrap_or(0) == 0 {
                return;
            }
            s2.lock().unwrap().push(line);
            // Split every reply in two writes: the client must reassemble.
            let (a, b) = reply.split_at(reply.len() / 2);
            let _ = w.write_all(a);
            let _ = w.flush();
            std::thread::sleep(Duration::from_millis(2));
            let _ = w.write_all(b);
        }
        // Then stay silent until the client goes.
        let mut sink = Vec::new();
        let _ = r.read_to_end(&mut sink);
    });
    (addr, seen)
}

fn client(addr: std::net::SocketAddr) -> KstClient {
    let t = Timeouts {
        connect: Duration::from_secs(1),
        reply: Duration::from_millis(300),
        ptp_margin: Duration::from_millis(300),
    };
    KstClient::connect(
        addr,
        t,
        Envelope::iiwa7(5f64.to_radians(), 0.5, 0.005).unwrap(),
    )
    .unwrap()
}

#[test]
fn the_client_reads_java_replies_and_names_what_is_wrong() {
    let (addr, seen) = fake_server(vec![
        b"1.0E-4_-0.0_0.5_-1.2_1.0E-10_0.25_3.0_\n",
        b"1.0_2.0_\n",
        b"0.1_x_0.1_0.1_0.1_0.1_0.1_\n",
        b"nak\n",
        b"done\n",
    ]);
    let mut c = client(addr);
    let q = c.joints().unwrap();
    assert_eq!(q.as_slice(), &[1e-4, -0.0, 0.5, -1.2, 1e-10, 0.25, 3.0]);
    let e = c.joints().unwrap_err().to_string();
    assert!(
        e.contains(&addr.to_string())
            && e.contains("getJointsPositions")
            && e.contains("expected 7 joint angles, got 2"),
        "{e}"
    );
    let e = c.joints().unwrap_err().to_string();
    assert!(e.contains("field 2 (\"x\") is not a number"), "{e}");
    let e = c.set_relative_velocity(0.1).unwrap_err();
    assert!(
        matches!(e, IiwaError::Nak { .. }) && e.to_string().contains("refused `jRelVel` (nak)"),
        "{e}"
    );
    c.set_relative_velocity(0.1).unwrap();
    // Then the server says nothing: a time-out naming the command.
    let t = Instant::now();
    let e = c.joints().unwrap_err();
    assert!(matches!(e, IiwaError::Timeout { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("no reply to `getJointsPositions` within 0.300 s")
    );
    assert!(t.elapsed() >= Duration::from_millis(300) && t.elapsed() < Duration::from_secs(2));
    let lines = seen.lock().unwrap().clone();
    assert_eq!(lines[0], "getJointsPositions\n");
    assert_eq!(lines[3], "jRelVel_0.100000_\n");
}

#[test]
fn the_client_refuses_overlong_lines_and_notices_a_closed_connection() {
    static LONG: [u8; 5000] = [b'1'; 5000];
    let (addr, _) = fake_server(vec![&LONG]);
    let mut c = client(addr);
    let e = c.joints().unwrap_err().to_string();
    assert!(e.contains("no newline"), "{e}");

    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    std::thread::spawn(move || {
        let (s, _) = l.accept().unwrap();
        let mut line = String::new();
        let _ = BufReader::new(&s).read_line(&mut line);
        drop(s); // hang up without answering
    });
    let mut c = client(addr);
    let e = c.joints().unwrap_err();
    assert!(matches!(e, IiwaError::Disconnected { .. }), "{e}");
}

#[test]
fn the_wire_guard_stops_unsafe_targets_before_they_are_sent() {
    let (addr, seen) = fake_server(vec![b"done\n", b"0_0_0_0_0_0_0_\n", b"done\n"]);
    let mut c = client(addr);
    let q0 = Joints::zeros();
    // Not servoing yet.
    assert!(matches!(c.servo(&q0), Err(IiwaError::State(_))));
    // PTP target beyond the limit less the margin (A2: 120 - 5 = 115 deg).
    let mut bad = q0;
    bad[1] = 116f64.to_radians();
    let e = c.ptp(&bad, Duration::from_secs(1)).unwrap_err();
    assert!(
        matches!(e, IiwaError::Unsafe(_)) && e.to_string().contains("A2 target"),
        "{e}"
    );
    c.start_servo(&q0).unwrap();
    // A step of more than half A1's speed over one 5 ms period.
    let mut step = q0;
    step[0] = 98f64.to_radians() * 0.5 * 0.005 * 1.01;
    let e = c.servo(&step).unwrap_err();
    assert!(e.to_string().contains("A1 would move"), "{e}");
    let mut nan = q0;
    nan[3] = f64::NAN;
    assert!(matches!(c.servo(&nan), Err(IiwaError::Unsafe(_))));
    // A step just inside is sent.
    step[0] = 98f64.to_radians() * 0.5 * 0.005 * 0.99;
    c.servo(&step).unwrap();
    c.stop_servo().unwrap();
    let lines = seen.lock().unwrap().clone();
    assert_eq!(
        lines,
        [
            "startDirectServoJoints\n",
            "jpJP_0.004233_0.000000_0.000000_0.000000_0.000000_0.000000_0.000000_\n",
            "stopDirectServoJoints\n"
        ]
    );
    assert!(
        c.set_relative_velocity(0.9).is_err(),
        "relative speeds above 0.5 are refused"
    );
}

#[test]
fn serve_runs_in_the_foreground_until_end() {
    let e = psearch_adapters::iiwa::sim::serve(
        "192.0.2.1:30001".parse().unwrap(),
        SimOptionsForTests::get(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("loopback only"), "{e}");
    // A free port (bound, then released), served in a thread.
    let addr = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let h = std::thread::spawn(move || {
        psearch_adapters::iiwa::sim::serve(addr, SimOptionsForTests::get())
    });
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut raw = loop {
        if let Ok(s) = TcpStream::connect(addr) {
            s.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
            break Raw {
                reader: BufReader::new(s.try_clone().unwrap()),
                writer: s,
            };
        }
        assert!(Instant::now() < deadline, "serve did not listen");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(
        matches!(parse_reply(&raw.ask("getJointsPositions\n")).unwrap(), Reply::Values(v) if v.len() == 7)
    );
    raw.writer.write_all(b"end\n").unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    while !h.is_finished() {
        assert!(
            Instant::now() < deadline,
            "serve did not return after `end`"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    h.join().unwrap().unwrap();
}

struct SimOptionsForTests;
impl SimOptionsForTests {
    fn get() -> psearch_adapters::iiwa::SimOptions {
        psearch_adapters::iiwa::SimOptions::for_tests()
    }
}
