//! The virtual iiwa's camera is the ball-in-cup simulation of the executed
//! cup path: fed the path the policy commands, it sees what the task sees.

use std::path::{Path, PathBuf};

use psearch_adapters::iiwa::kinematics::joints_from_deg;
use psearch_adapters::iiwa::sim::virtual_camera::{
    BallInCupCamera, OfflineVirtualIiwa, sim_options_for,
};
use psearch_adapters::iiwa::{Camera, ExecutedMotion, IiwaTaskConfig, sim};
use psearch_core::nalgebra::Vector3;
use psearch_core::{BuildOptions, Experiment, PolicyRepresentation, Task};
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

/// Keeps the component crates' typetag registrations linked into this test.
fn link() {
    std::hint::black_box(psearch_policies::Demonstration::parse as fn(&str) -> _);
    std::hint::black_box(psearch_explorers::smoothness_metric as fn(usize) -> _);
    std::hint::black_box(psearch_tasks::ball_in_cup::BallInCup::new as fn(&_) -> _);
    std::hint::black_box(psearch_updaters::Power::new as fn(_) -> _);
}

fn experiment(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../experiments")
        .join(name)
}

#[test]
fn the_camera_scores_the_executed_path_like_the_task() {
    link();
    let path = experiment("ball-in-cup/far.toml");
    let l = Experiment::load(&path, &[], &crate::registry()).unwrap();
    let policy: Box<dyn PolicyRepresentation> = l.experiment.build_policy(&l.context).unwrap();
    let traj = policy.rollout(&policy.initial_theta()).unwrap();
    let direct = BallInCup::new(&BallInCupConfig::default())
        .unwrap()
        .evaluate(&traj)
        .unwrap();
    assert!(
        (direct.d_mm - 80.0).abs() < 2.0,
        "far policy misses by {}",
        direct.d_mm
    );

    // The same path as the arm would execute it, in the base frame, 1 ms samples.
    let origin = [-0.1755, 0.0, 0.4904];
    let start = Vector3::new(traj.positions[(0, 0)], 0.0, traj.positions[(0, 1)]);
    let mut motion = ExecutedMotion {
        episode: Some(0),
        times_s: vec![0.0],
        joints: vec![Default::default()],
        cup_m: vec![start + Vector3::from(origin)],
    };
    for t in 0..traj.steps() {
        motion.times_s.push(traj.time(t));
        motion.joints.push(Default::default());
        motion.cup_m.push(Vector3::new(
            traj.positions[(t, 0)] + origin[0],
            origin[1],
            traj.positions[(t, 1)] + origin[2],
        ));
    }
    let mut camera =
        BallInCupCamera::new(&BallInCupConfig::default(), origin, policy.dt()).unwrap();
    let seen = camera.observe(&motion).expect("the camera sees the ball");
    let d = seen.ball_mm[0] - seen.cup_mm[0];
    assert!(
        (d - direct.d_mm).abs() < 1.0,
        "camera d = {d} mm, task d = {} mm",
        direct.d_mm
    );
    assert!((seen.t_c_s - direct.t_c).abs() < 0.02);
    assert_eq!(seen.caught, Some(direct.caught));
    // Positions are in the base frame, in millimetres.
    assert!(
        (seen.cup_mm[2] - (direct.cup_at_tc[1] + origin[2]) * 1000.0).abs() < 1.0,
        "{:?}",
        seen.cup_mm
    );
}

#[test]
fn an_iiwa_experiment_sets_up_the_virtual_robot_from_its_typed_task() {
    link();
    let overrides = ["task.origin_m=[0.1, 0.0, 0.5]".to_string()];
    let l = Experiment::load(
        &experiment("iiwa/ball-in-cup-virtual.toml"),
        &overrides,
        &crate::registry(),
    )
    .unwrap();
    let task = IiwaTaskConfig::from_experiment(&l).unwrap();
    assert_eq!(task.origin_m, [0.1, 0.0, 0.5]);
    let options = sim_options_for(&l).unwrap();
    assert_eq!(options.tool_offset_m, task.tool_offset_m);
    assert_eq!(
        options.initial_joints,
        joints_from_deg(&task.nominal_posture_deg)
    );
    assert!(options.camera.is_some());
    // Another task type is refused by name.
    let l = Experiment::load(&experiment("ball-in-cup/far.toml"), &[], &crate::registry()).unwrap();
    let e = sim_options_for(&l)
        .err()
        .expect("not an iiwa task")
        .to_string();
    assert_eq!(e, "the experiment's [task] is not `type = \"iiwa\"`");
}

/// Runs a loaded iiwa experiment to its end through [`OfflineVirtualIiwa`].
fn learn_offline(loaded: &psearch_core::LoadedExperiment) -> psearch_core::Learner {
    let task = OfflineVirtualIiwa::for_experiment(loaded).unwrap();
    let mut learner = loaded
        .experiment
        .build_with_task(&loaded.context, Box::new(task))
        .unwrap();
    learner.run(&mut ()).unwrap();
    learner
}

/// The offline virtual arm against the real-time one: the default-gate
/// experiment's initial mean, one rollout through `psearch iiwa-sim`'s
/// server over the socket and one through [`OfflineVirtualIiwa`], miss by
/// the same distance, the -84 mm the config documents (measured on the
/// server; the arm sits exactly at the start after the PTP either way).
#[test]
fn the_offline_virtual_arm_misses_as_the_one_over_the_socket() {
    link();
    let path = experiment("iiwa/ball-in-cup-virtual-default-gate.toml");
    let base = ["rollouts=1".to_string(), "evaluate_initial=true".into()];
    let loaded = Experiment::load(&path, &base, &crate::registry()).unwrap();
    let mut options = sim_options_for(&loaded).unwrap();
    options.ptp_time_scale = 0.05;
    let camera = options.camera.take().unwrap();
    let options = options.with_camera(camera, "127.0.0.1:0".parse().unwrap());
    let sim = sim::spawn("127.0.0.1:0".parse().unwrap(), options).unwrap();
    let mut overrides = base.to_vec();
    overrides.extend([
        format!("task.address=\"{}\"", sim.addr()),
        "task.reward.listen=\"127.0.0.1:0\"".into(),
        format!("task.reward.announce=\"{}\"", sim.camera_addr().unwrap()),
    ]);
    let socket = Experiment::load(&path, &overrides, &crate::registry()).unwrap();
    let ctx = BuildOptions {
        assume_yes: true,
        ..socket.context.clone()
    };
    let d_of = |learner: &psearch_core::Learner| {
        let m = &learner.rollouts()[0].measurement;
        assert_eq!(m["status"], "ok", "{m}");
        m["d_mm"].as_f64().unwrap()
    };
    let mut over_socket = socket.experiment.build(&ctx).unwrap();
    over_socket.run(&mut ()).unwrap();
    let d_socket = d_of(&over_socket);

    let d_offline = d_of(&learn_offline(&loaded));
    assert!((d_offline + 84.0).abs() < 2.0, "offline d = {d_offline} mm");
    assert!(
        (d_socket - d_offline).abs() < 3.0,
        "over the socket {d_socket} mm, offline {d_offline} mm"
    );
}

/// A motion the gate refuses is a failed rollout offline as on the robot:
/// zero reward, no success, "refused"; and its limit usage says so first.
#[test]
fn the_offline_virtual_arm_refuses_what_the_gate_refuses() {
    link();
    let path = experiment("iiwa/ball-in-cup-virtual-default-gate.toml");
    let loaded = Experiment::load(&path, &[], &crate::registry()).unwrap();
    let policy = loaded.experiment.build_policy(&loaded.context).unwrap();
    let mut task = OfflineVirtualIiwa::for_experiment(&loaded).unwrap();
    let initial = policy.rollout(&policy.initial_theta()).unwrap();
    let usage = task.limit_usage(&initial).unwrap().unwrap();
    assert!(usage > 0.85 && usage <= 0.9, "initial mean uses {usage}");
    // Twice the swing needs far more than the default gate's 5 rad/s^2.
    let strong = policy.rollout(&(policy.initial_theta() * 2.0)).unwrap();
    assert!(task.limit_usage(&strong).unwrap().unwrap() > 1.0);
    let out = task.execute(&strong, 0).unwrap();
    assert_eq!(out.measurement["status"], "refused", "{}", out.measurement);
    assert_eq!(out.success, Some(false));
    match &out.rewards {
        psearch_core::Rewards::Log(r) => assert!(r.iter().all(|&x| x == f64::NEG_INFINITY)),
        other => panic!("log rewards expected, got {other:?}"),
    }
}

/// The shipped default-gate experiment learns to catch through the offline
/// virtual arm (the gate at its defaults, its planner, servo model and
/// camera): its initial mean misses by -84 mm, and three seeds that caught
/// early in the screen of experiments/iiwa/README.md (first catch at rollout
/// 16, 2 and 7 of 100) catch within 40 rollouts, at least two of them (one
/// run turns on a millimetre at the rim). At a scale too small to leave the
/// near rim (beta_0 = 2e-6) none of them catches.
#[test]
fn the_default_gate_experiment_learns_to_catch_offline() {
    link();
    let path = experiment("iiwa/ball-in-cup-virtual-default-gate.toml");
    let caught = |seed: u64, extra: &[&str]| {
        let mut overrides = vec![format!("seed={seed}"), "rollouts=40".into()];
        overrides.extend(extra.iter().map(|s| s.to_string()));
        let loaded = Experiment::load(&path, &overrides, &crate::registry()).unwrap();
        learn_offline(&loaded)
            .rollouts()
            .iter()
            .any(|r| r.success == Some(true))
    };
    let seeds = [3, 5, 13];
    let shipped = seeds.iter().filter(|&&s| caught(s, &[])).count();
    assert!(shipped >= 2, "{shipped} of 3 seeds caught");
    let tiny = seeds
        .iter()
        .filter(|&&s| caught(s, &["explorer.beta_0=2e-6"]))
        .count();
    assert_eq!(tiny, 0, "{tiny} of 3 seeds caught at beta_0 = 2e-6");
}
