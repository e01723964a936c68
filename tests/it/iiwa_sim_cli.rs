//! `psearch iiwa-sim` refuses a non-loopback address before it says it
//! listens anywhere, and reports a busy port once.

use std::net::{TcpListener, UdpSocket};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use psearch_test_support::stderr;

/// Runs `psearch iiwa-sim ARGS`, which must exit by itself within 20 s (a
/// refused start); a server that keeps running is killed and fails the test.
fn iiwa_sim(args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_psearch"))
        .arg("iiwa-sim")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let start = Instant::now();
    while child.try_wait().expect("waits").is_none() {
        if start.elapsed() > Duration::from_secs(20) {
            child.kill().ok();
            let o = child.wait_with_output().unwrap();
            panic!("iiwa-sim {args:?} kept running: {}", stderr(&o));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn refused(args: &[&str]) -> String {
    let o = iiwa_sim(args);
    assert!(!o.status.success(), "{args:?} was accepted");
    let e = stderr(&o);
    assert!(
        !e.contains("listening on") && !e.contains("KST server on"),
        "{args:?} said it listens before it was refused: {e}"
    );
    e
}

#[test]
fn a_non_loopback_address_is_refused_before_anything_is_printed() {
    let e = refused(&["--listen", "0.0.0.0:0", "--no-camera"]);
    assert!(
        e.contains("loopback only") && e.contains("0.0.0.0:0"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    // The camera's address too, before the robot's port is bound.
    let e = refused(&["--listen", "127.0.0.1:0", "--camera", "0.0.0.0:0"]);
    assert!(
        e.contains("camera_listen") && e.contains("loopback only"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
}

#[test]
fn a_busy_port_is_reported_once() {
    let busy = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().to_string();
    let e = refused(&["--listen", &port, "--no-camera"]);
    assert!(e.contains(&format!("binding {port}")), "{e}");
    assert_eq!(e.matches("os error").count(), 1, "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    // A busy camera port likewise.
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    let camera = udp.local_addr().unwrap().to_string();
    let e = refused(&["--listen", "127.0.0.1:0", "--camera", &camera]);
    assert!(e.contains(&format!("binding UDP {camera}")), "{e}");
    assert_eq!(e.matches("os error").count(), 1, "{e}");
    drop((busy, udp));
}
