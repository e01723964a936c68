use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A desired trajectory sampled every `dt` seconds: one row per sample, one
/// column per dimension. Sample `t` is the state after `t + 1` integration
/// steps, so row `t` pairs with the policy's basis row `t` and the task's
/// reward `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Seconds between samples.
    pub dt: f64,
    /// Desired positions, one row per sample, one column per dimension.
    pub positions: DMatrix<f64>,
    /// Desired velocities (same shape).
    pub velocities: DMatrix<f64>,
    /// Desired accelerations (same shape).
    pub accelerations: DMatrix<f64>,
}

impl Trajectory {
    /// A trajectory of `steps` samples of `dims` dimensions, all zero.
    pub fn zeros(steps: usize, dims: usize, dt: f64) -> Self {
        Trajectory {
            dt,
            positions: DMatrix::zeros(steps, dims),
            velocities: DMatrix::zeros(steps, dims),
            accelerations: DMatrix::zeros(steps, dims),
        }
    }

    /// Number of samples.
    pub fn steps(&self) -> usize {
        self.positions.nrows()
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.positions.ncols()
    }

    /// Time of sample `t`, in seconds from the start of the movement.
    pub fn time(&self, t: usize) -> f64 {
        (t + 1) as f64 * self.dt
    }
}

/// The sample of a `steps`-sample trajectory nearest time `t` (the inverse
/// of [`Trajectory::time`]: sample j is at (j + 1) dt), clamped to the
/// trajectory; a NaN or negative time gives sample 0.
pub fn nearest_sample(t: f64, steps: usize, dt: f64) -> usize {
    let j = (t / dt).round() - 1.0;
    if j.is_nan() || j < 0.0 {
        0
    } else {
        (j as usize).min(steps.saturating_sub(1))
    }
}

/// Peaks of a commanded motion, as a task measures it (m/s and m/s^2 for
/// a Cartesian path).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    /// Peak commanded speed, m/s.
    pub peak_speed: f64,
    /// Peak commanded acceleration, m/s^2.
    pub peak_acceleration: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_sample_inverts_time_and_clamps() {
        let traj = Trajectory::zeros(10, 1, 0.01);
        for j in 0..10 {
            assert_eq!(nearest_sample(traj.time(j), 10, 0.01), j);
            assert_eq!(nearest_sample(traj.time(j) + 0.0049, 10, 0.01), j);
        }
        assert_eq!(nearest_sample(0.0, 10, 0.01), 0);
        assert_eq!(nearest_sample(-1.0, 10, 0.01), 0);
        assert_eq!(nearest_sample(f64::NAN, 10, 0.01), 0);
        assert_eq!(nearest_sample(5.0, 10, 0.01), 9);
        assert_eq!(nearest_sample(5.0, 0, 0.01), 0);
    }
}
