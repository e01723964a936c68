//! The virtual iiwa's camera is the ball-in-cup simulation of the executed
//! cup path: fed the path the policy commands, it sees what the task sees.

use psearch::adapters::iiwa::{Camera, ExecutedMotion};
use psearch::nalgebra::Vector3;
use psearch::tasks::ball_in_cup::{BallInCup, BallInCupConfig};
use psearch::virtual_camera::BallInCupCamera;
use psearch::{Experiment, PolicyRepresentation};
use psearch_test_support::experiment;

#[test]
fn the_camera_scores_the_executed_path_like_the_task() {
    let path = experiment("ball-in-cup/far.toml");
    let l = Experiment::load(&path, &[]).unwrap();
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
