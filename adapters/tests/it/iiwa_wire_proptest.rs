//! Random policies (random smooth x-z paths) never get a command outside the
//! limits onto the wire: every line the virtual robot receives is checked
//! here, independently of the adapter's own gate and guard.

use crate::common;

use std::sync::atomic::{AtomicUsize, Ordering};

use common::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, TestRunner};
use psearch_adapters::iiwa::config::SourceKind;
use psearch_adapters::iiwa::kinematics::{DOF, POSITION_LIMITS_DEG, VELOCITY_LIMITS_DEG_S};
use psearch_adapters::iiwa::protocol::Command;
use psearch_adapters::iiwa::{AutoOperator, IiwaTask};
use psearch_core::Task;

/// x(t) = sum a_i (1 - cos(2 pi f_i t)): starts at the origin, at rest.
fn path(terms: &[(f64, f64, f64)], duration: f64) -> psearch_core::Trajectory {
    let steps = (duration / DT).round() as usize;
    trajectory(steps, DT, |t| {
        let mut p = [0.0; 2];
        let mut v = [0.0; 2];
        for &(ax, az, f) in terms {
            let w = 2.0 * std::f64::consts::PI * f;
            p[0] += ax * (1.0 - (w * t).cos());
            p[1] += az * (1.0 - (w * t).cos());
            v[0] += ax * w * (w * t).sin();
            v[1] += az * w * (w * t).sin();
        }
        (p, v)
    })
}

#[test]
fn random_policies_never_put_an_unsafe_command_on_the_wire() {
    let sim = sim_for_tests();
    let mut cfg = config(sim.addr(), None);
    cfg.reward.source = SourceKind::Manual; // no waiting: the auto operator enters nothing
    let margin = cfg.safety.position_margin_deg;
    let fraction = cfg.safety.velocity_fraction;
    let period = cfg.servo_period_s;
    let task = std::cell::RefCell::new(
        IiwaTask::from_config(
            &cfg,
            std::path::Path::new("."),
            true,
            false,
            Box::new(AutoOperator { quiet: true }),
        )
        .unwrap(),
    );
    let accepted = AtomicUsize::new(0);
    let refused = AtomicUsize::new(0);
    let mut runner = TestRunner::new(Config {
        cases: 64,
        source_file: Some(file!()),
        failure_persistence: Some(Box::new(FileFailurePersistence::SourceParallel(
            "proptest-regressions",
        ))),
        ..Config::default()
    });
    let strategy = (
        prop::collection::vec((-0.08f64..0.08, -0.08f64..0.08, 0.2f64..2.0), 1..4),
        0.3f64..1.2,
    );
    let result = runner.run(&strategy, |(terms, duration)| {
        sim.clear_commands();
        let traj = path(&terms, duration);
        let out = task
            .borrow_mut()
            .execute(&traj, 0)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let lines = sim.commands();
        let st = status(&out);
        prop_assert!(
            matches!(st.as_str(), "refused" | "no-measurement"),
            "unexpected status {st}: {}",
            out.measurement
        );
        if st == "refused" {
            refused.fetch_add(1, Ordering::Relaxed);
            prop_assert!(
                lines.iter().all(|l| l == "getJointsPositions"),
                "a refused trajectory sent {lines:?}"
            );
            return Ok(());
        }
        accepted.fetch_add(1, Ordering::Relaxed);
        let mut last: Option<[f64; DOF]> = None;
        let mut servoing = false;
        for l in &lines {
            let cmd = Command::decode(l).map_err(|e| TestCaseError::fail(format!("{l}: {e}")))?;
            match cmd {
                Command::StartServo => {
                    servoing = true;
                    last = None;
                }
                Command::StopServo => servoing = false,
                Command::JointTarget(q) | Command::ServoTargetMeasured(q) => {
                    // Six decimals on the wire: allow the rounding.
                    for j in 0..DOF {
                        let lim = (POSITION_LIMITS_DEG[j] - margin).to_radians() + 5e-7;
                        prop_assert!(q[j].abs() <= lim, "A{} = {} on the wire ({l})", j + 1, q[j]);
                    }
                    if let (true, Some(prev)) = (servoing, last) {
                        for j in 0..DOF {
                            let step = (q[j] - prev[j]).abs();
                            let max =
                                VELOCITY_LIMITS_DEG_S[j].to_radians() * fraction * period + 1e-6;
                            prop_assert!(step <= max, "A{} steps {step} > {max} ({l})", j + 1);
                        }
                    }
                    if servoing {
                        last = Some(q);
                    }
                }
                Command::RelVel(v) => prop_assert!(v > 0.0 && v <= 0.5),
                Command::ServoTargetNoReply(_) | Command::End => prop_assert!(false, "{l} sent"),
                _ => {}
            }
        }
        prop_assert!(!servoing, "the servo was left running");
        prop_assert!(lines.iter().any(|l| l.starts_with("jpJP_")));
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let (a, r) = (
        accepted.load(Ordering::Relaxed),
        refused.load(Ordering::Relaxed),
    );
    eprintln!("wire proptest: {a} accepted, {r} refused");
    // Both branches were exercised.
    assert!(a >= 3 && r >= 3, "accepted {a}, refused {r}");
}
