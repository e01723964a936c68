//! Gaussian kernels on the phase variable, shared by both primitives.

use nalgebra::{DMatrix, DVector};
use psearch_core::{Error, Result, Trajectory};

use crate::Demonstration;

/// Entries (samples x kernels) of one basis or feature matrix a primitive
/// precomputes: 50 million, 400 MB of f64 and about as many `exp` calls.
/// The DMP keeps three such matrices' worth (the basis and its RK4
/// features at half steps), the Ijspeert primitive two.
pub const MAX_BASIS_ENTRIES: usize = 50_000_000;

/// `steps x kernels` within [`MAX_BASIS_ENTRIES`], before any basis is
/// built; `matrices` is how many of that size the primitive keeps (for the
/// memory the error reports).
pub(crate) fn check_basis_size(steps: usize, kernels: usize, matrices: usize) -> Result<()> {
    match steps.checked_mul(kernels) {
        Some(n) if n <= MAX_BASIS_ENTRIES => Ok(()),
        _ => Err(Error::param(
            "kernels",
            format!(
                "{kernels} kernels x {steps} samples (duration / dt) would need {:.1} GB of basis, over psearch's limit of {MAX_BASIS_ENTRIES} entries per matrix: fewer kernels or a larger dt",
                steps as f64 * kernels as f64 * matrices as f64 * 8.0 / 1e9
            ),
        )),
    }
}

/// Samples x dimensions of one trajectory: 20 million, so its positions,
/// velocities and accelerations take at most 480 MB (every rollout fills
/// one).
pub const MAX_TRAJECTORY_ENTRIES: usize = 20_000_000;

/// `steps x dims` within [`MAX_TRAJECTORY_ENTRIES`], before any rollout
/// buffer exists.
pub(crate) fn check_trajectory_size(steps: usize, dims: usize) -> Result<()> {
    match steps.checked_mul(dims) {
        Some(n) if n <= MAX_TRAJECTORY_ENTRIES => Ok(()),
        _ => Err(Error::param(
            "dt",
            format!(
                "{steps} samples (duration / dt) x {dims} dimensions would make trajectories of {:.1} GB (positions, velocities, accelerations), over psearch's limit of {MAX_TRAJECTORY_ENTRIES} samples x dimensions: a larger dt or fewer dimensions",
                steps as f64 * dims as f64 * 24.0 / 1e9
            ),
        )),
    }
}

/// The least-squares design of a demonstration (samples x kernels) within
/// [`MAX_BASIS_ENTRIES`], before it is built.
pub(crate) fn check_design_size(demo: &Demonstration, kernels: usize) -> Result<()> {
    let samples = demo.times().len();
    match samples.checked_mul(kernels) {
        Some(n) if n <= MAX_BASIS_ENTRIES => Ok(()),
        _ => Err(Error::param(
            "kernels",
            format!(
                "{kernels} kernels x the demonstration's {samples} samples would need a {:.1} GB design matrix, over psearch's limit of {MAX_BASIS_ENTRIES} entries: fewer kernels or a shorter demonstration",
                samples as f64 * kernels as f64 * 8.0 / 1e9
            ),
        )),
    }
}

/// Centres c_k = exp(-alpha * t_k), t_k evenly spaced on [0, span], and
/// widths h_k = 1 / (0.55 (c_{k+1} - c_k))^2, the last repeating the
/// previous one (the Ijspeert/Schaal heuristic; adjacent kernels overlap
/// at about half height).
pub(crate) fn centres_and_widths(n: usize, alpha: f64, span: f64) -> (Vec<f64>, Vec<f64>) {
    let c: Vec<f64> = (0..n)
        .map(|k| {
            let t = if n > 1 {
                span * k as f64 / (n - 1) as f64
            } else {
                0.0
            };
            (-alpha * t).exp()
        })
        .collect();
    let mut h = vec![1.0; n];
    for k in 0..n.saturating_sub(1) {
        h[k] = 1.0 / (0.55 * (c[k + 1] - c[k])).powi(2);
    }
    if n > 1 {
        h[n - 1] = h[n - 2];
    }
    (c, h)
}

/// psi_k(s) = exp(-scale * h_k (s - c_k)^2) for one phase value.
pub(crate) fn activations(s: f64, c: &[f64], h: &[f64], scale: f64, out: &mut [f64]) {
    for k in 0..c.len() {
        out[k] = (-scale * h[k] * (s - c[k]).powi(2)).exp();
    }
}

/// Rows of normalized activations psi_k / sum_j psi_j (each row sums to 1)
/// for a sequence of phase values: PoWER's phi(t).
pub(crate) fn normalized_basis(phases: &[f64], c: &[f64], h: &[f64], scale: f64) -> DMatrix<f64> {
    let n = c.len();
    let mut m = DMatrix::zeros(phases.len(), n);
    let mut psi = vec![0.0; n];
    for (t, &s) in phases.iter().enumerate() {
        activations(s, c, h, scale, &mut psi);
        let sum: f64 = psi.iter().sum::<f64>() + 1e-10;
        for k in 0..n {
            m[(t, k)] = psi[k] / sum;
        }
    }
    m
}

/// A basis with a non-finite entry as an error naming `key`, with `why`.
pub(crate) fn check_finite_basis(
    basis: &DMatrix<f64>,
    key: &str,
    why: impl FnOnce() -> String,
) -> Result<()> {
    if basis.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::param(key, why()))
    }
}

/// The size checks every primitive's `rollout_into` makes before integrating.
pub(crate) fn check_rollout(
    name: &str,
    theta: &DVector<f64>,
    out: &Trajectory,
    dims: usize,
    kernels: usize,
    steps: usize,
) -> Result<()> {
    if theta.len() != dims * kernels {
        return Err(Error::Dimension {
            what: format!("{name} theta"),
            expected: dims * kernels,
            got: theta.len(),
        });
    }
    if out.steps() != steps || out.dims() != dims {
        return Err(Error::Dimension {
            what: format!("{name} trajectory buffer"),
            expected: steps,
            got: out.steps(),
        });
    }
    Ok(())
}
