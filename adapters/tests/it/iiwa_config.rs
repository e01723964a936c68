//! `[task] type = "iiwa"` as configs: the shipped experiments load, build and
//! pass the safety gate; bad values fail with errors naming the key; the
//! virtual experiment runs end to end through the episodic loop.

use psearch_core::{BuildContext, LoopSettings};
use std::path::{Path, PathBuf};
use std::time::Duration;

use psearch_adapters::iiwa::plan::{JointPlan, PlanReport, Refusal};
use psearch_adapters::iiwa::{
    IiwaTask, IiwaTaskConfig, ScriptedOperator, SimOptions, TargetCamera, sim,
};
use psearch_core::config::Experiment;
use psearch_core::{BuildOptions, PolicyConfig, PolicyRepresentation, TaskConfig, Trajectory};

/// Keeps the component crates' typetag registrations linked into this test.
fn link() {
    std::hint::black_box(psearch_policies::Demonstration::parse as fn(&str) -> _);
    std::hint::black_box(psearch_explorers::smoothness_metric as fn(usize) -> _);
    std::hint::black_box(psearch_updaters::Power::new as fn(_) -> _);
}

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/iiwa")
}

fn shipped() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(experiments())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn task_table(path: &Path) -> IiwaTaskConfig {
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut t = table["task"].as_table().unwrap().clone();
    assert_eq!(t.remove("type").unwrap().as_str(), Some("iiwa"));
    toml::Value::Table(t).try_into().unwrap()
}

#[test]
fn the_shipped_experiments_load_and_build() {
    link();
    let files = shipped();
    let names: Vec<_> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "ball-in-cup-virtual-default-gate.toml",
            "ball-in-cup-virtual.toml",
            "ball-in-cup.toml"
        ]
    );
    for f in &files {
        let loaded = Experiment::load(f, &[], &crate::registry())
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let virtual_robot = f.to_string_lossy().contains("virtual");
        let ctx = BuildOptions {
            assume_yes: virtual_robot,
            ..loaded.context.clone()
        };
        loaded
            .experiment
            .build(&ctx)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let cfg = task_table(f);
        assert_eq!(
            cfg.address,
            if virtual_robot {
                "127.0.0.1:30001"
            } else {
                "172.31.1.147:30001"
            }
        );
        if virtual_robot {
            assert_eq!(loaded.experiment.rollouts, 100);
        } else {
            // --yes is refused for the real robot, naming the key.
            let ctx = BuildOptions {
                assume_yes: true,
                ..loaded.context.clone()
            };
            let e = loaded
                .experiment
                .build(&ctx)
                .err()
                .expect("--yes refused")
                .to_string();
            assert!(e.contains("task.address") && e.contains("--yes"), "{e}");
        }
    }
}

/// The policy of a shipped iiwa config.
fn shipped_policy(path: &Path) -> Box<dyn PolicyRepresentation> {
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let ctx = BuildOptions {
        base_dir: experiments(),
        ..Default::default()
    };
    let policy: Box<dyn PolicyConfig> = table["policy"].clone().try_into().unwrap();
    policy
        .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT))
        .unwrap()
}

/// The task of `cfg` as a dry run (nothing connects).
fn dry_run_task(cfg: &IiwaTaskConfig) -> IiwaTask {
    IiwaTask::from_config(
        cfg,
        &experiments(),
        false,
        true,
        Box::new(ScriptedOperator::default()),
    )
    .unwrap()
}

#[test]
fn the_shipped_initial_policies_pass_the_safety_gate() {
    link();
    for f in shipped() {
        let policy = shipped_policy(&f);
        // The default-gate swing takes 5 s, the others the paper's 3.5 s.
        let motion_s = if f.to_string_lossy().contains("default-gate") {
            5.0
        } else {
            3.5
        };
        assert_eq!(policy.dims(), 2);
        assert_eq!(policy.steps(), (motion_s * 100.0) as usize);
        let mut cfg = task_table(&f);
        cfg.address = "127.0.0.1:1".into();
        let task = dry_run_task(&cfg);
        let traj = policy.rollout(&policy.initial_theta()).unwrap();
        let (plan, report) = task
            .plan(&traj)
            .unwrap_or_else(|r| panic!("{}: {r}", f.display()));
        // It starts at the nominal posture: no PTP needed on the virtual robot.
        let nominal = task.settings().geometry().nominal;
        assert!(
            (plan.joints[0] - nominal).amax() < 1e-3,
            "{}",
            (plan.joints[0] - nominal).amax()
        );
        assert!(report.peak_velocity_share.iter().all(|&s| s <= 0.85));
        assert!((report.motion_s - motion_s).abs() < 1e-9);
    }
}

/// The default-gate virtual config keeps the gate at its defaults, and its
/// initial mean and the stronger means that catch through the virtual arm
/// (x 1.05 and x 1.07 of it: the measured x 1.02 / x 1.04 of the learned
/// weights, which it scales by 0.97) pass it with the shares of the
/// allowance the config's comments give.
#[test]
fn the_default_gate_config_passes_the_gates_defaults_with_room_to_learn() {
    use psearch_core::Task;
    link();
    let f = experiments().join("ball-in-cup-virtual-default-gate.toml");
    let cfg = task_table(&f);
    let defaults = psearch_adapters::iiwa::config::SafetyConfig::default();
    let s = &cfg.safety;
    assert_eq!(
        (
            s.velocity_fraction,
            s.acceleration_limit_rad_s2,
            s.acceleration_fraction
        ),
        (
            defaults.velocity_fraction,
            defaults.acceleration_limit_rad_s2,
            defaults.acceleration_fraction
        )
    );
    let policy = shipped_policy(&f);
    let task = dry_run_task(&cfg);
    let usage = |scale: f64| {
        let traj = policy.rollout(&(policy.initial_theta() * scale)).unwrap();
        task.limit_usage(&traj).unwrap().unwrap()
    };
    let start = usage(1.0);
    assert!(start > 0.85 && start <= 0.9, "{start}");
    for scale in [1.02 / 0.97, 1.04 / 0.97] {
        let u = usage(scale);
        assert!(u > start && u <= 0.95, "x {scale}: {u}");
    }
}

/// The task's limit usage is the gate's verdict on speeds and
/// accelerations as a number: at most 1 exactly for the plans the gate
/// passes, +inf for the ones it refuses (the virtual config's initial mean
/// with its weights scaled up until the gate refuses them).
#[test]
fn limit_usage_is_at_most_one_exactly_when_the_gate_passes_the_plan() {
    use psearch_core::Task;
    link();
    let f = experiments().join("ball-in-cup-virtual.toml");
    let policy = shipped_policy(&f);
    let task = dry_run_task(&task_table(&f));
    let (mut passed, mut refused) = (0, 0);
    for scale in [0.5, 1.0, 1.03, 1.06, 1.1, 1.15, 1.25] {
        let traj = policy.rollout(&(policy.initial_theta() * scale)).unwrap();
        let usage = task.limit_usage(&traj).unwrap().unwrap();
        match task.plan(&traj) {
            Ok(_) => {
                assert!(usage > 0.0 && usage <= 1.0, "scale {scale}: {usage}");
                passed += 1;
            }
            Err(r) => {
                assert_eq!(usage, f64::INFINITY, "scale {scale}: {r}");
                refused += 1;
            }
        }
    }
    assert!(
        passed >= 2 && refused >= 1,
        "{passed} passed, {refused} refused"
    );

    // And it is the gate's own threshold: with both allowed shares scaled
    // by c, the initial mean's plan passes for c just above its usage and
    // is refused just below.
    let traj = policy.rollout(&policy.initial_theta()).unwrap();
    let usage = task.limit_usage(&traj).unwrap().unwrap();
    assert!(usage < 0.99, "{usage}");
    for (c, passes) in [(usage * 1.001, true), (usage * 0.999, false)] {
        let mut cfg = task_table(&f);
        cfg.safety.velocity_fraction *= c;
        cfg.safety.acceleration_fraction *= c;
        let tight = dry_run_task(&cfg);
        assert_eq!(tight.plan(&traj).is_ok(), passes, "c = {c} (usage {usage})");
    }
}

struct Stub(usize);

impl PolicyRepresentation for Stub {
    fn dims(&self) -> usize {
        self.0
    }
    fn kernels(&self) -> usize {
        1
    }
    fn steps(&self) -> usize {
        10
    }
    fn dt(&self) -> f64 {
        0.01
    }
    fn initial_theta(&self) -> psearch_core::nalgebra::DVector<f64> {
        psearch_core::nalgebra::DVector::zeros(self.0)
    }
    fn basis(&self) -> &psearch_core::nalgebra::DMatrix<f64> {
        unimplemented!("not needed")
    }
    fn rollout_into(
        &self,
        _: &psearch_core::nalgebra::DVector<f64>,
        _: &mut Trajectory,
    ) -> psearch_core::Result<()> {
        Ok(())
    }
}

fn build_err(text: &str, assume_yes: bool) -> String {
    let cfg: Box<dyn TaskConfig> = match toml::from_str::<toml::Value>(text).unwrap().try_into() {
        Ok(c) => c,
        Err(e) => return e.to_string(),
    };
    let ctx = BuildOptions {
        assume_yes,
        ..Default::default()
    };
    let ctx = BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&Stub(2));
    let built = match cfg.build(&ctx) {
        Ok(_) => String::new(),
        Err(e) => e.to_string(),
    };
    // `psearch check` (validate) reports exactly what building reports.
    let validated = match cfg.validate(&ctx) {
        Ok(()) => String::new(),
        Err(e) => e.to_string(),
    };
    assert_eq!(validated, built, "{text}");
    built
}

#[test]
fn validating_checks_without_connecting_to_the_robot() {
    // A KST server that would see any connection attempt.
    let server = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    server.set_nonblocking(true).unwrap();
    let text = format!(
        "type = \"iiwa\"\naddress = \"{}\"\n",
        server.local_addr().unwrap()
    );
    let cfg: Box<dyn TaskConfig> = toml::from_str::<toml::Value>(&text)
        .unwrap()
        .try_into()
        .unwrap();
    let options = BuildOptions {
        assume_yes: true,
        ..Default::default()
    };
    let ctx = BuildContext::new(&options, &LoopSettings::DEFAULT);
    cfg.validate(&ctx.with_policy(&Stub(2))).unwrap();
    let e = cfg.validate(&ctx.with_policy(&Stub(3))).unwrap_err();
    assert!(e.to_string().contains("expected 2, got 3"), "{e}");
    // Building does not connect either: the first rollout does.
    drop(cfg.build(&ctx.with_policy(&Stub(2))).unwrap());
    std::thread::sleep(std::time::Duration::from_millis(50));
    assert_eq!(
        server.accept().err().map(|e| e.kind()),
        Some(std::io::ErrorKind::WouldBlock),
        "something connected"
    );
}

#[test]
fn bad_values_fail_with_errors_that_name_the_key() {
    let base = "type = \"iiwa\"\naddress = \"127.0.0.1:30001\"\n";
    assert_eq!(build_err(base, true), "");
    for (extra, key, what) in [
        ("servo_period_s = 0.5", "servo_period_s", "[0.001, 0.05]"),
        (
            "ptp_relative_velocity = 0.9",
            "ptp_relative_velocity",
            "(0, 0.5]",
        ),
        (
            "tool_offset_m = [0.0, 0.0, 2.0]",
            "tool_offset_m",
            "longer than 0.5 m",
        ),
        (
            "nominal_posture_deg = [0, 118, 0, 0, 0, 0, 0]",
            "nominal_posture_deg",
            "A2",
        ),
        (
            "[safety]\nvelocity_fraction = 1.5",
            "safety.velocity_fraction",
            "(0, 1]",
        ),
        (
            "[safety]\nposition_margin_deg = 0.0",
            "safety.position_margin_deg",
            "[0.5, 30]",
        ),
        (
            "[safety]\nworkspace_min_m = [0, 0, 2]",
            "safety.workspace_max_m",
            "exceed",
        ),
        ("[timeouts]\nreply_s = -1", "timeouts.reply_s", "positive"),
        ("[reward]\nsource = \"file\"", "reward.dir", "folder"),
        (
            "[reward]\nlisten = \"somewhere\"",
            "reward.listen",
            "IP:port",
        ),
        (
            "[reward]\nsource = \"manual\"\nannounce = \"127.0.0.1:1\"",
            "reward.announce",
            "udp",
        ),
        (
            "[reward]\nalpha_per_mm2 = 0",
            "reward.alpha_per_mm2",
            "positive",
        ),
    ] {
        let e = build_err(&format!("{base}{extra}\n"), true);
        assert!(
            e.starts_with(&format!("{key}:")) && e.contains(what),
            "{extra}: {e}"
        );
    }
    let e = build_err("type = \"iiwa\"\naddress = \"robot\"\n", true);
    assert!(e.starts_with("address:") && e.contains("IP:port"), "{e}");
    // The real robot: no --yes, no streaming faster than real time.
    let e = build_err("type = \"iiwa\"\naddress = \"172.31.1.147:30001\"\n", true);
    assert!(e.contains("--yes") && e.contains("loopback only"), "{e}");
    let e = build_err(
        "type = \"iiwa\"\naddress = \"172.31.1.147:30001\"\nrealtime = false\n",
        false,
    );
    assert!(e.starts_with("realtime:"), "{e}");
    // Unknown keys are refused.
    let e = build_err(&format!("{base}adress = \"x\"\n"), true);
    assert!(e.contains("adress"), "{e}");
    // The policy must move x and z.
    let cfg: Box<dyn TaskConfig> = toml::from_str::<toml::Value>(base)
        .unwrap()
        .try_into()
        .unwrap();
    let e = cfg
        .build(
            &BuildContext::new(
                &BuildOptions {
                    assume_yes: true,
                    ..Default::default()
                },
                &LoopSettings::DEFAULT,
            )
            .with_policy(&Stub(3)),
        )
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("expected 2, got 3"), "{e}");
}

#[test]
fn the_virtual_experiment_runs_through_the_episodic_loop() {
    link();
    let cam = TargetCamera::default();
    let task = task_table(&experiments().join("ball-in-cup-virtual.toml"));
    let opts = SimOptions {
        ptp_time_scale: 0.01,
        ..SimOptions::for_task(&task)
    }
    .with_camera(Box::new(cam), "127.0.0.1:0".parse().unwrap());
    let sim = sim::spawn("127.0.0.1:0".parse().unwrap(), opts).unwrap();
    let overrides = [
        "rollouts=4".to_string(),
        format!("task.address=\"{}\"", sim.addr()),
        "task.realtime=false".into(),
        "task.reward.listen=\"127.0.0.1:0\"".into(),
        format!("task.reward.announce=\"{}\"", sim.camera_addr().unwrap()),
    ];
    let loaded = Experiment::load(
        &experiments().join("ball-in-cup-virtual.toml"),
        &overrides,
        &crate::registry(),
    )
    .unwrap();
    let ctx = BuildOptions {
        assume_yes: true,
        ..loaded.context.clone()
    };
    let mut learner = loaded.experiment.build(&ctx).unwrap();
    let mut seen = Vec::new();
    learner
        .run(&mut psearch_core::on_rollout(|r| {
            seen.push((r.index, r.measurement.clone(), r.log_return()))
        }))
        .unwrap();
    assert_eq!(seen.len(), 4);
    for (i, m, log_return) in &seen {
        let status = m["status"].as_str().unwrap();
        assert!(status == "ok" || status == "refused", "rollout {i}: {m}");
        if status == "ok" {
            assert_eq!(m["raw"]["episode"], *i as u64);
            let d = m["d_mm"].as_f64().unwrap();
            assert!(
                (log_return - (-0.01 * d * d)).abs() < 1e-9,
                "{log_return} vs d = {d}"
            );
        }
    }
    // The sim wears the task's tool and starts at its nominal posture.
    let fresh = SimOptions::for_task(&task);
    assert_eq!(fresh.tool_offset_m, task.tool_offset_m);
    assert!(
        (fresh.initial_joints
            - psearch_adapters::iiwa::kinematics::joints_from_deg(&task.nominal_posture_deg))
        .amax()
            == 0.0
    );
    // Rollout 0 is the initial mean: it passes the gate and is measured.
    assert_eq!(seen[0].1["status"], "ok", "{}", seen[0].1);
    assert_eq!(
        sim.observations().len(),
        seen.iter().filter(|s| s.1["status"] == "ok").count()
    );
}

/// The settings keep the last plan for the loop's second ask (limit usage,
/// then execute the same trajectory): a trajectory planned again right
/// away gets that very plan (its measured IK time too), and one planned in
/// between gets its own, each as a fresh task plans it (refusals included).
#[test]
fn the_last_plan_is_reused_only_for_the_same_trajectory() {
    link();
    // A plan without its measured IK time, which differs between plannings.
    fn untimed(
        planned: Result<(JointPlan, PlanReport), Refusal>,
    ) -> Result<(JointPlan, PlanReport), Refusal> {
        planned.map(|(mut plan, mut report)| {
            plan.ik_time = Duration::ZERO;
            report.ik_ms = 0.0;
            (plan, report)
        })
    }
    let f = experiments().join("ball-in-cup-virtual.toml");
    let policy = shipped_policy(&f);
    let task = dry_run_task(&task_table(&f));
    let a = policy.rollout(&policy.initial_theta()).unwrap();
    let b = policy.rollout(&(policy.initial_theta() * 0.9)).unwrap();
    let refused = policy.rollout(&(policy.initial_theta() * 1.25)).unwrap();
    assert_ne!(untimed(task.plan(&a)), untimed(task.plan(&b)));
    assert!(task.plan(&refused).is_err());
    let first = task.plan(&a).unwrap();
    assert_eq!(task.plan(&a).unwrap(), first, "planned again, not reused");
    for traj in [&a, &b, &a, &a, &refused, &b, &refused, &a] {
        let fresh = dry_run_task(&task_table(&f));
        assert_eq!(untimed(task.plan(traj)), untimed(fresh.plan(traj)));
    }
}
