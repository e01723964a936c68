//! Kinematics of the LBR iiwa 7 R800: the modified (Craig) Denavit-Hartenberg
//! chain of `shared/robots/iiwa7.md`, forward kinematics, the geometric
//! Jacobian and a damped-least-squares inverse kinematics with a fixed
//! redundancy resolution (the solution closest to a nominal posture).
//!
//! Frame i is reached from frame i-1 by `RotX(alpha_i) * RotZ(q_i) * TransZ(d_i)`
//! (all a = 0). At q = 0 the arm points straight up and the flange is at
//! z = 0.340 + 0.400 + 0.400 + 0.126 = 1.266 m. With q1 = q3 = q5 = q7 = 0 the
//! arm is planar in x-z: joints 2 and 6 turn about +y, joint 4 about -y.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector3, Vector6,
};

/// Number of joints.
pub const DOF: usize = 7;

/// A joint configuration (radians).
pub type Joints = SVector<f64, DOF>;

/// Modified-DH twist angles alpha_i (rad) of joints 1..7.
pub const DH_ALPHA: [f64; DOF] = [
    0.0,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
];

/// Modified-DH offsets d_i (m) of joints 1..7 (the last one ends at the flange).
pub const DH_D: [f64; DOF] = [0.340, 0.0, 0.400, 0.0, 0.400, 0.0, 0.126];

/// Position limits (deg), A1..A7.
pub const POSITION_LIMITS_DEG: [f64; DOF] = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0];

/// Maximum joint velocities (deg/s), A1..A7 (KUKA data sheet).
pub const VELOCITY_LIMITS_DEG_S: [f64; DOF] = [98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0];

/// Position limits in radians.
pub fn position_limits() -> Joints {
    Joints::from_fn(|i, _| POSITION_LIMITS_DEG[i].to_radians())
}

/// Velocity limits in rad/s.
pub fn velocity_limits() -> Joints {
    Joints::from_fn(|i, _| VELOCITY_LIMITS_DEG_S[i].to_radians())
}

/// Degrees to a joint vector in radians.
pub fn joints_from_deg(deg: &[f64; DOF]) -> Joints {
    Joints::from_fn(|i, _| deg[i].to_radians())
}

/// The points of the arm the safety gate watches, in the base frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPoints {
    /// Joint 4 (the elbow): origin of frames 3 and 4.
    pub elbow: Vector3<f64>,
    /// Joints 5/6 (the wrist centre).
    pub wrist: Vector3<f64>,
    /// The flange frame.
    pub flange: Isometry3<f64>,
    /// The tool point (flange * tool offset), e.g. the cup.
    pub tool: Isometry3<f64>,
}

/// The chain with a tool mounted on the flange.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// The tool point in the flange frame (m); the tool keeps the flange's
    /// orientation.
    pub tool_offset: Vector3<f64>,
}

impl Chain {
    /// The iiwa 7 chain with the tool point at `tool_offset` in the flange frame (m).
    pub fn new(tool_offset: Vector3<f64>) -> Self {
        Chain { tool_offset }
    }

    /// The 7 joint frames (frame i after joint i; frame 7 is the flange).
    pub fn frames(&self, q: &Joints) -> [Isometry3<f64>; DOF] {
        let mut frames = [Isometry3::identity(); DOF];
        let mut t = Isometry3::identity();
        for i in 0..DOF {
            let rot_x = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), DH_ALPHA[i]);
            let rot_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]);
            let step = Isometry3::from_parts(Translation3::identity(), rot_x)
                * Isometry3::from_parts(Translation3::identity(), rot_z)
                * Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, DH_D[i]),
                    UnitQuaternion::identity(),
                );
            t *= step;
            frames[i] = t;
        }
        frames
    }

    /// The flange pose.
    pub fn flange(&self, q: &Joints) -> Isometry3<f64> {
        self.frames(q)[DOF - 1]
    }

    /// The tool pose: the flange moved by the tool offset (same orientation).
    pub fn tool(&self, q: &Joints) -> Isometry3<f64> {
        let f = self.flange(q);
        Isometry3::from_parts(
            Translation3::from(f * nalgebra::Point3::from(self.tool_offset)),
            f.rotation,
        )
    }

    /// Elbow, wrist, flange and tool at `q`.
    pub fn points(&self, q: &Joints) -> ArmPoints {
        let frames = self.frames(q);
        let flange = frames[DOF - 1];
        let tool_p = flange * nalgebra::Point3::from(self.tool_offset);
        ArmPoints {
            elbow: frames[3].translation.vector,
            wrist: frames[5].translation.vector,
            flange,
            tool: Isometry3::from_parts(Translation3::from(tool_p.coords), flange.rotation),
        }
    }

    /// The geometric Jacobian of the tool point (rows: linear velocity, then
    /// angular velocity, in the base frame) together with the tool pose.
    pub fn jacobian(&self, q: &Joints) -> (SMatrix<f64, 6, DOF>, Isometry3<f64>) {
        let frames = self.frames(q);
        let flange = frames[DOF - 1];
        let p = (flange * nalgebra::Point3::from(self.tool_offset)).coords;
        let mut j = SMatrix::<f64, 6, DOF>::zeros();
        for i in 0..DOF {
            let z = frames[i].rotation * Vector3::z();
            let o = frames[i].translation.vector;
            let lin = z.cross(&(p - o));
            for r in 0..3 {
                j[(r, i)] = lin[r];
                j[(r + 3, i)] = z[r];
            }
        }
        (
            j,
            Isometry3::from_parts(Translation3::from(p), flange.rotation),
        )
    }
}

/// Settings of the damped-least-squares solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSettings {
    /// Damping lambda of the damped pseudo-inverse.
    pub damping: f64,
    /// Gain of the null-space pull towards the nominal posture (per iteration).
    pub nullspace_gain: f64,
    /// Stop when the position error is below this (m) ...
    pub position_tolerance: f64,
    /// ... the orientation error below this (rad) ...
    pub orientation_tolerance: f64,
    /// ... and the null-space step below this (rad).
    pub nullspace_tolerance: f64,
    /// Give up after this many iterations (the solution is then not converged).
    pub max_iterations: usize,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            damping: 1e-3,
            nullspace_gain: 0.5,
            position_tolerance: 1e-8,
            orientation_tolerance: 1e-8,
            nullspace_tolerance: 1e-8,
            max_iterations: 500,
        }
    }
}

/// The result of one IK solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The joint angles found (rad).
    pub q: Joints,
    /// Remaining position error (m).
    pub position_error: f64,
    /// Remaining orientation error (rad).
    pub orientation_error: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether all three tolerances were met.
    pub converged: bool,
}

/// The pose error `target - current` as (linear, angular) in the base frame.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl Chain {
    /// Solves for the tool pose `target` starting from `seed`, pulling the
    /// redundancy towards `nominal` (a fixed redundancy resolution: the
    /// converged solution is a local minimum of |q - nominal| on the set of
    /// configurations that reach the target).
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        seed: &Joints,
        nominal: &Joints,
        s: &IkSettings,
    ) -> IkSolution {
        let mut q = *seed;
        let lambda2 = s.damping * s.damping;
        let mut pos_err = f64::INFINITY;
        let mut ori_err = f64::INFINITY;
        for it in 0..s.max_iterations {
            let (j, pose) = self.jacobian(&q);
            let e = pose_error(target, &pose);
            pos_err = Vector3::new(e[0], e[1], e[2]).norm();
            ori_err = Vector3::new(e[3], e[4], e[5]).norm();
            let jjt: Matrix6<f64> = j * j.transpose() + Matrix6::identity() * lambda2;
            let Some(chol) = jjt.cholesky() else {
                break;
            };
            let jpinv: SMatrix<f64, DOF, 6> = j.transpose() * chol.inverse();
            let task_step = jpinv * e;
            // The null-space projector from the undamped pseudo-inverse, so
            // the pull towards the nominal posture leaves the task alone (a
            // damped projector leaks lambda^2-sized errors into the pose).
            let exact = (j * j.transpose())
                .cholesky()
                .map(|c| j.transpose() * c.inverse());
            let proj_inv = exact.unwrap_or(jpinv);
            let pull = (nominal - q) * s.nullspace_gain;
            let null_step = pull - proj_inv * (j * pull);
            let done = pos_err < s.position_tolerance
                && ori_err < s.orientation_tolerance
                && null_step.amax() < s.nullspace_tolerance;
            if done {
                return IkSolution {
                    q,
                    position_error: pos_err,
                    orientation_error: ori_err,
                    iterations: it,
                    converged: true,
                };
            }
            // Keep each step small enough for the linearization to hold.
            let mut step = task_step + null_step;
            let m = step.amax();
            if m > 0.2 {
                step *= 0.2 / m;
            }
            q += step;
        }
        IkSolution {
            q,
            position_error: pos_err,
            orientation_error: ori_err,
            iterations: s.max_iterations,
            converged: false,
        }
    }
}

/// A rotation from roll, pitch, yaw (rad), as nalgebra defines them
/// (`Rz(yaw) * Ry(pitch) * Rx(roll)`).
pub fn rotation_rpy(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

/// Rotation about +y by `angle` (rad).
pub fn rot_y(angle: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::y_axis(), angle).matrix()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(l: f64) -> Chain {
        Chain::new(Vector3::new(0.0, 0.0, l))
    }

    #[test]
    fn zero_pose_has_the_flange_at_1266_mm_pointing_up() {
        let c = chain(0.0);
        let f = c.flange(&Joints::zeros());
        assert!((f.translation.vector - Vector3::new(0.0, 0.0, 1.266)).norm() < 1e-12);
        assert!(
            f.rotation.angle() < 1e-12,
            "flange frame is the base frame rotated by {}",
            f.rotation.angle()
        );
        let p = chain(0.061).points(&Joints::zeros());
        assert!((p.tool.translation.vector.z - 1.327).abs() < 1e-12);
        assert!((p.elbow - Vector3::new(0.0, 0.0, 0.74)).norm() < 1e-12);
        assert!((p.wrist - Vector3::new(0.0, 0.0, 1.14)).norm() < 1e-12);
    }

    /// The planar closed form: with q1 = q3 = q5 = q7 = 0 the upper arm is at
    /// angle q2 from vertical, the forearm at q2 - q4, the flange at
    /// q2 - q4 + q6, all turning about +y (towards +x).
    fn planar_fk(q2: f64, q4: f64, q6: f64, tool: f64) -> (f64, f64, f64) {
        let a1 = q2;
        let a2 = q2 - q4;
        let a3 = q2 - q4 + q6;
        let x = 0.4 * a1.sin() + 0.4 * a2.sin() + (0.126 + tool) * a3.sin();
        let z = 0.34 + 0.4 * a1.cos() + 0.4 * a2.cos() + (0.126 + tool) * a3.cos();
        (x, z, a3)
    }

    #[test]
    fn planar_postures_match_the_closed_form() {
        let c = chain(0.1);
        for (q2, q4, q6) in [(0.3, -1.2, -1.4), (-0.5, 0.7, 0.2), (1.0, -1.9, 0.5)] {
            let q = Joints::from_column_slice(&[0.0, q2, 0.0, q4, 0.0, q6, 0.0]);
            let t = c.tool(&q);
            let (x, z, pitch) = planar_fk(q2, q4, q6, 0.1);
            assert!((t.translation.vector - Vector3::new(x, 0.0, z)).norm() < 1e-12);
            let expect = UnitQuaternion::from_matrix(&rot_y(pitch));
            assert!(t.rotation.angle_to(&expect) < 1e-12);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let c = chain(0.161);
        let q = Joints::from_column_slice(&[0.2, 0.4, -0.3, -1.1, 0.5, -0.9, 0.3]);
        let (j, pose) = c.jacobian(&q);
        let h = 1e-6;
        for i in 0..DOF {
            let mut qp = q;
            qp[i] += h;
            let d = pose_error(&c.tool(&qp), &pose) / h;
            for r in 0..6 {
                assert!(
                    (d[r] - j[(r, i)]).abs() < 1e-5,
                    "J[{r},{i}] = {} vs {}",
                    j[(r, i)],
                    d[r]
                );
            }
        }
    }

    #[test]
    fn ik_round_trips_and_agrees_with_the_planar_closed_form() {
        let l = 0.161;
        let c = chain(l);
        let nominal = joints_from_deg(&[0.0, 15.0, 0.0, -60.0, 0.0, -75.0, 0.0]);
        let orientation = c.tool(&nominal).rotation;
        let start = c.tool(&nominal).translation.vector;
        let s = IkSettings::default();
        for (dx, dz) in [
            (0.0, 0.0),
            (0.1, -0.1),
            (-0.15, 0.05),
            (0.1, -0.2),
            (-0.2, -0.25),
        ] {
            let target = Isometry3::from_parts(
                Translation3::new(start.x + dx, 0.0, start.z + dz),
                orientation,
            );
            let sol = c.solve(&target, &nominal, &nominal, &s);
            assert!(sol.converged, "{sol:?}");
            let back = c.tool(&sol.q);
            assert!((back.translation.vector - target.translation.vector).norm() < 1e-8);
            // Odd joints stay at the nominal 0: the solution is planar.
            for i in [0, 2, 4, 6] {
                assert!(sol.q[i].abs() < 1e-6, "joint {} = {}", i + 1, sol.q[i]);
            }
            // Closed form: wrist at target minus the last link, two-link IK.
            let (x, z) = (target.translation.x, target.translation.z);
            let (wx, wz) = (x, z - (0.126 + l)); // orientation is upright
            let (sx, sz) = (wx, wz - 0.34);
            let dist2 = sx * sx + sz * sz;
            let cos_bend = (dist2 - 0.32) / 0.32;
            let bend = cos_bend.acos(); // |a2 - a1| = |q4|
            let a_sw = sx.atan2(sz); // angle of the shoulder-wrist line from vertical
            // Elbow on the side of the nominal posture: a2 = a1 + bend (q4 < 0).
            let a1 = a_sw - bend / 2.0;
            let q2 = a1;
            let q4 = -bend;
            let q6 = -(q2 - q4);
            assert!((sol.q[1] - q2).abs() < 1e-6, "q2 {} vs {}", sol.q[1], q2);
            assert!((sol.q[3] - q4).abs() < 1e-6, "q4 {} vs {}", sol.q[3], q4);
            assert!((sol.q[5] - q6).abs() < 1e-6, "q6 {} vs {}", sol.q[5], q6);
        }
    }

    #[test]
    fn ik_of_fk_recovers_a_general_pose_near_its_seed() {
        let c = chain(0.05);
        let q = Joints::from_column_slice(&[0.3, 0.5, -0.2, -1.0, 0.4, -0.8, 0.6]);
        let target = c.tool(&q);
        let mut seed = q;
        seed[1] += 0.05;
        seed[3] -= 0.05;
        // With the pull towards q itself, q is the fixed point.
        let sol = c.solve(&target, &seed, &q, &IkSettings::default());
        assert!(sol.converged);
        assert!((sol.q - q).amax() < 1e-6, "{:?}", sol.q - q);
    }

    #[test]
    fn unreachable_targets_do_not_converge() {
        let c = chain(0.0);
        let q0 = joints_from_deg(&[0.0, 15.0, 0.0, -60.0, 0.0, -75.0, 0.0]);
        let target = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), c.tool(&q0).rotation);
        let sol = c.solve(
            &target,
            &q0,
            &q0,
            &IkSettings {
                max_iterations: 200,
                ..Default::default()
            },
        );
        assert!(!sol.converged);
        assert!(sol.position_error > 0.5);
    }
}
