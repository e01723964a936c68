//! The exploration covariance, always held in eigen form.
//!
//! Sigma = blockdiag_d( Psi_d diag(lambda_d) Psi_d^T ), one block per policy
//! dimension (paper Eq. (7)). A diagonal Sigma is the special case Psi = I,
//! which is why Eq. (6) and Eq. (8) are the same update in different bases.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
/// The exploration covariance Sigma in eigen form: per dimension, orthonormal eigenvectors and eigenvalues Lambda (diagonal covariances have identity eigenvectors).
pub struct Covariance {
    dims: usize,
    kernels: usize,
    /// Orthonormal eigenvectors, one `kernels x kernels` matrix per dimension;
    /// `None` means the identity (a diagonal Sigma).
    psi: Option<Arc<Vec<DMatrix<f64>>>>,
    /// Eigenvalues, `dims * kernels`, dimension-major like theta.
    lambda: DVector<f64>,
}

impl Covariance {
    /// A diagonal Sigma with the given variances (`dims * kernels` of them).
    pub fn diagonal(dims: usize, kernels: usize, variances: DVector<f64>) -> Result<Self> {
        Self::new(dims, kernels, None, variances)
    }

    /// Sigma = blockdiag(Psi_d diag(lambda_d) Psi_d^T).
    pub fn eigen(
        dims: usize,
        kernels: usize,
        psi: Arc<Vec<DMatrix<f64>>>,
        lambda: DVector<f64>,
    ) -> Result<Self> {
        if psi.len() != dims {
            return Err(Error::Dimension {
                what: "covariance eigenvector blocks".into(),
                expected: dims,
                got: psi.len(),
            });
        }
        for p in psi.iter() {
            if p.nrows() != kernels || p.ncols() != kernels {
                return Err(Error::Dimension {
                    what: "covariance eigenvector block size".into(),
                    expected: kernels,
                    got: p.nrows().max(p.ncols()),
                });
            }
        }
        Self::new(dims, kernels, Some(psi), lambda)
    }

    fn new(
        dims: usize,
        kernels: usize,
        psi: Option<Arc<Vec<DMatrix<f64>>>>,
        lambda: DVector<f64>,
    ) -> Result<Self> {
        if lambda.len() != dims * kernels {
            return Err(Error::Dimension {
                what: "covariance eigenvalues".into(),
                expected: dims * kernels,
                got: lambda.len(),
            });
        }
        if let Some(bad) = lambda.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::Numerical(format!(
                "covariance eigenvalue {bad} is not a finite non-negative number"
            )));
        }
        Ok(Covariance {
            dims,
            kernels,
            psi,
            lambda,
        })
    }

    /// The same eigenvectors with new eigenvalues.
    pub fn with_lambda(&self, lambda: DVector<f64>) -> Result<Self> {
        Self::new(self.dims, self.kernels, self.psi.clone(), lambda)
    }

    /// Degrees of freedom (blocks of Sigma).
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Kernels per dimension (size of each block).
    pub fn kernels(&self) -> usize {
        self.kernels
    }

    /// Size of Sigma: `dims * kernels`.
    pub fn n_params(&self) -> usize {
        self.dims * self.kernels
    }

    /// Whether Sigma is diagonal (identity eigenvectors, no correlations).
    pub fn is_diagonal(&self) -> bool {
        self.psi.is_none()
    }

    /// The eigenvalues Lambda, dimension-major (`lambda[d * kernels + i]`).
    pub fn lambda(&self) -> &DVector<f64> {
        &self.lambda
    }

    /// All eigenvector blocks, shared (`None`: identity). Lets a caller tell
    /// that two covariances have the same eigenvectors without comparing them.
    pub fn shared_psi(&self) -> Option<&Arc<Vec<DMatrix<f64>>>> {
        self.psi.as_ref()
    }

    /// Eigenvectors of block `d` (`None`: identity).
    pub fn psi(&self, d: usize) -> Option<&DMatrix<f64>> {
        self.psi.as_ref().map(|p| &p[d])
    }

    /// Eigenvalues of block `d`.
    pub fn lambda_block(&self, d: usize) -> nalgebra::DVectorView<'_, f64> {
        self.lambda.rows(d * self.kernels, self.kernels)
    }

    /// Sigma_d = Psi_d diag(lambda_d) Psi_d^T.
    pub fn block(&self, d: usize) -> DMatrix<f64> {
        let lam = self.lambda_block(d);
        match self.psi(d) {
            None => DMatrix::from_diagonal(&lam.into_owned()),
            Some(p) => {
                let scaled =
                    DMatrix::from_fn(self.kernels, self.kernels, |i, j| p[(i, j)] * lam[j]);
                &scaled * p.transpose()
            }
        }
    }

    /// The full block-diagonal Sigma (for tests and small problems).
    pub fn dense(&self) -> DMatrix<f64> {
        let n = self.n_params();
        let mut m = DMatrix::zeros(n, n);
        for d in 0..self.dims {
            let k = self.kernels;
            m.view_mut((d * k, d * k), (k, k)).copy_from(&self.block(d));
        }
        m
    }

    /// Coordinates of a parameter-space vector in the eigenbasis, Psi^T v
    /// (block by block).
    pub fn to_eigenbasis(&self, v: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(v.len());
        self.to_eigenbasis_into(v, &mut out);
        out
    }

    /// [`Covariance::to_eigenbasis`] into a buffer of the same length.
    pub fn to_eigenbasis_into(&self, v: &DVector<f64>, out: &mut DVector<f64>) {
        match &self.psi {
            None => out.copy_from(v),
            Some(psi) => {
                let k = self.kernels;
                for (d, p) in psi.iter().enumerate() {
                    p.tr_mul_to(&v.rows(d * k, k), &mut out.rows_mut(d * k, k));
                }
            }
        }
    }

    /// Draws eps ~ N(0, Sigma) as Psi (sqrt(lambda) .* z), z ~ N(0, I)
    /// (Algorithm 1: eps = Psi lambda, lambda ~ N(0, Lambda)).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, eps: &mut DVector<f64>) {
        let z = DVector::from_fn(self.n_params(), |i, _| {
            let n: f64 = StandardNormal.sample(rng);
            n * self.lambda[i].sqrt()
        });
        match &self.psi {
            None => eps.copy_from(&z),
            Some(psi) => {
                let k = self.kernels;
                for (d, p) in psi.iter().enumerate() {
                    let part = p * z.rows(d * k, k);
                    eps.rows_mut(d * k, k).copy_from(&part);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_dense_is_diag_of_variances() {
        let c = Covariance::diagonal(2, 2, DVector::from_vec(vec![1.0, 2.0, 3.0, 4.0])).unwrap();
        let d = c.dense();
        assert_eq!(
            d,
            DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 2.0, 3.0, 4.0]))
        );
    }

    #[test]
    fn negative_or_nan_eigenvalues_are_refused() {
        assert!(Covariance::diagonal(1, 2, DVector::from_vec(vec![1.0, -1.0])).is_err());
        assert!(Covariance::diagonal(1, 2, DVector::from_vec(vec![f64::NAN, 1.0])).is_err());
        assert!(Covariance::diagonal(1, 2, DVector::from_vec(vec![1.0])).is_err());
    }

    #[test]
    fn eigen_block_reconstructs_psi_lambda_psi_t() {
        let (s, c) = (0.6f64, 0.8f64);
        let psi = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        let cov = Covariance::eigen(
            1,
            2,
            Arc::new(vec![psi.clone()]),
            DVector::from_vec(vec![2.0, 5.0]),
        )
        .unwrap();
        let expect =
            &psi * DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 5.0])) * psi.transpose();
        assert!((cov.block(0) - expect).norm() < 1e-14);
        let v = DVector::from_vec(vec![1.0, 2.0]);
        assert!((cov.to_eigenbasis(&v) - psi.transpose() * &v).norm() < 1e-14);
    }
}
