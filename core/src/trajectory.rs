use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A desired trajectory sampled every `dt` seconds: one row per sample, one
/// column per dimension. Sample `t` is the state after `t + 1` integration
/// steps, so row `t` pairs with the policy's basis row `t` and the task's
/// reward `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub dt: f64,
    pub positions: DMatrix<f64>,
    pub velocities: DMatrix<f64>,
    pub accelerations: DMatrix<f64>,
}

impl Trajectory {
    pub fn zeros(steps: usize, dims: usize, dt: f64) -> Self {
        Trajectory {
            dt,
            positions: DMatrix::zeros(steps, dims),
            velocities: DMatrix::zeros(steps, dims),
            accelerations: DMatrix::zeros(steps, dims),
        }
    }

    pub fn steps(&self) -> usize {
        self.positions.nrows()
    }

    pub fn dims(&self) -> usize {
        self.positions.ncols()
    }

    /// Time of sample `t`, in seconds from the start of the movement.
    pub fn time(&self, t: usize) -> f64 {
        (t + 1) as f64 * self.dt
    }
}

/// Peaks of a commanded motion, as a task measures it (m/s and m/s^2 for
/// a Cartesian path).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    pub peak_speed: f64,
    pub peak_acceleration: f64,
}
