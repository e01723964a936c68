//! The two factorizations psearch needs, through faer (sequential: these
//! matrices are small and live inside per-rollout code).

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{DMatrix, DVector};

use crate::{Error, Result};

fn to_faer(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// Eigendecomposition of a symmetric matrix: (eigenvalues ascending,
/// orthonormal eigenvectors as columns). `what` names the matrix in errors.
pub fn symmetric_eigen(m: &DMatrix<f64>, what: &str) -> Result<(DVector<f64>, DMatrix<f64>)> {
    if m.nrows() != m.ncols() {
        return Err(Error::Dimension {
            what: format!("{what} (must be square)"),
            expected: m.nrows(),
            got: m.ncols(),
        });
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::Numerical(format!("{what} has a non-finite entry")));
    }
    let evd = to_faer(m)
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| Error::Numerical(format!("eigendecomposition of {what}: {e:?}")))?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let n = m.nrows();
    Ok((
        DVector::from_fn(n, |i, _| s[i]),
        DMatrix::from_fn(n, n, |i, j| u[(i, j)]),
    ))
}

/// Solves A x = b for symmetric positive semi-definite A.
///
/// Cholesky when A is positive definite; otherwise the eigen pseudo-inverse,
/// dropping directions whose eigenvalue is below `1e-12 * max`: along those A
/// carries no information and x gets no component.
pub fn solve_psd(a: &DMatrix<f64>, b: &DVector<f64>, what: &str) -> Result<DVector<f64>> {
    let n = a.nrows();
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(Error::Numerical(format!("{what} has a non-finite entry")));
    }
    let fa = to_faer(a);
    if let Ok(llt) = fa.llt(Side::Lower) {
        // A singular A can pass Cholesky on rounding alone (a last pivot of
        // ~1e-9 where it is exactly 0); its solve then adds an arbitrary
        // component along the null space that the residual test below
        // cannot see. Send such factors to the pseudo-inverse too. For
        // cond(A) < 1e12 every squared pivot is at least lambda_min >
        // 1e-12 lambda_max, so well-conditioned systems never take this turn.
        let l = llt.L();
        let pivots = (0..n).map(|i| l[(i, i)] * l[(i, i)]);
        let (min, max) = pivots.fold((f64::INFINITY, 0.0f64), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        });
        let singular = n > 0 && min <= 1e-12 * max;
        let mut rhs = Mat::from_fn(n, 1, |i, _| b[i]);
        llt.solve_in_place(&mut rhs);
        let x = DVector::from_fn(n, |i, _| rhs[(i, 0)]);
        // A barely positive definite matrix passes Cholesky but gives a
        // wild solve; fall through to the pseudo-inverse then.
        if !singular
            && x.iter().all(|v| v.is_finite())
            && (a * &x - b).norm() <= 1e-8 * (b.norm() + f64::MIN_POSITIVE)
        {
            return Ok(x);
        }
    }
    let (vals, vecs) = symmetric_eigen(a, what)?;
    let max = vals.iter().copied().fold(0.0, f64::max);
    let coords = vecs.tr_mul(b);
    let mut x = DVector::zeros(n);
    for k in 0..n {
        if vals[k] > 1e-12 * max {
            x += vecs.column(k) * (coords[k] / vals[k]);
        }
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_reconstructs_the_matrix() {
        let m = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let (vals, vecs) = symmetric_eigen(&m, "m").unwrap();
        let back = &vecs * DMatrix::from_diagonal(&vals) * vecs.transpose();
        assert!((back - &m).norm() < 1e-12);
        assert!((vecs.tr_mul(&vecs) - DMatrix::identity(3, 3)).norm() < 1e-12);
        assert!(vals[0] <= vals[1] && vals[1] <= vals[2]);
    }

    #[test]
    fn solve_matches_closed_form_2x2() {
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 3.0]);
        let b = DVector::from_vec(vec![1.0, 2.0]);
        // inverse of [[2,1],[1,3]] is [[3,-1],[-1,2]] / 5
        let x = solve_psd(&a, &b, "a").unwrap();
        assert!((x[0] - 0.2).abs() < 1e-14 && (x[1] - 0.6).abs() < 1e-14);
    }

    #[test]
    fn singular_solve_leaves_the_null_direction_alone() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let x = solve_psd(&a, &DVector::from_vec(vec![3.0, 0.0]), "a").unwrap();
        assert_eq!(x, DVector::from_vec(vec![3.0, 0.0]));
    }
}
