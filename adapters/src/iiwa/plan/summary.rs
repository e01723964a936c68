//! The operator's text: what an accepted plan will do, shown before the
//! first motion (and before each rollout with `confirm_each_rollout`).

use super::{PlanReport, PtpPlan};
use crate::iiwa::kinematics::DOF;

impl PlanReport {
    /// The summary the operator confirms.
    pub fn summary(&self, ptp: Option<&PtpPlan>) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  motion {:.2} s + braking {:.2} s, {} servo samples at {:.1} ms; IK error <= {:.4} mm (IK took {:.1} ms)",
            self.motion_s,
            self.braking_s,
            self.servo_samples,
            self.period_s * 1e3,
            self.max_ik_error_mm,
            self.ik_ms
        );
        match ptp {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "  first a PTP move to the start: largest joint move {:.1} deg at relative speed {:.2}, ~{:.1} s",
                    p.largest_move_deg, p.relative_velocity, p.expected_s
                );
            }
            None => {
                let _ = writeln!(s, "  the arm is already at the start");
            }
        }
        let _ = writeln!(
            s,
            "  tool x {:.3} .. {:.3} m, z {:.3} .. {:.3} m",
            self.tool_min_m[0], self.tool_max_m[0], self.tool_min_m[2], self.tool_max_m[2]
        );
        let _ = writeln!(
            s,
            "  axis   range (deg)          peak velocity          peak acc."
        );
        for j in 0..DOF {
            let _ = writeln!(
                s,
                "  A{}   {:>8.2} .. {:>8.2}   {:>6.1} deg/s ({:>3.0}%)   {:>5.2} rad/s^2",
                j + 1,
                self.joint_min_deg[j],
                self.joint_max_deg[j],
                self.peak_velocity_deg_s[j],
                100.0 * self.peak_velocity_share[j],
                self.peak_acceleration_rad_s2[j]
            );
        }
        s
    }
}
