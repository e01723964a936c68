//! The smoothness metric R = A2^T A2 of the paper (Section III-C).

use nalgebra::DMatrix;

/// A2, the (n+2) x n second-order difference matrix: column j holds
/// 1, -2, 1 in rows j, j+1, j+2 (so the first row is [1 0 ...] and the last
/// [... 0 1]). |A2 w|^2 is the sum of squared accelerations of w with
/// zeros padded at both ends, which keeps perturbations small at the start
/// and end of the trajectory.
pub fn second_difference(n: usize) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(n + 2, n);
    for j in 0..n {
        a[(j, j)] = 1.0;
        a[(j + 1, j)] = -2.0;
        a[(j + 2, j)] = 1.0;
    }
    a
}

/// R = A2^T A2 (symmetric positive definite: A2 has full column rank).
pub fn smoothness_metric(n: usize) -> DMatrix<f64> {
    let a = second_difference(n);
    a.tr_mul(&a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a2_has_the_papers_bands() {
        let a = second_difference(4);
        assert_eq!(
            a.row(0).iter().copied().collect::<Vec<_>>(),
            vec![1.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(
            a.row(1).iter().copied().collect::<Vec<_>>(),
            vec![-2.0, 1.0, 0.0, 0.0]
        );
        assert_eq!(
            a.row(2).iter().copied().collect::<Vec<_>>(),
            vec![1.0, -2.0, 1.0, 0.0]
        );
        assert_eq!(
            a.row(5).iter().copied().collect::<Vec<_>>(),
            vec![0.0, 0.0, 0.0, 1.0]
        );
    }

    #[test]
    fn r_is_symmetric_positive_definite_pentadiagonal() {
        for n in [1, 2, 5, 10, 17] {
            let r = smoothness_metric(n);
            assert_eq!(r, r.transpose());
            assert!(
                r.clone().cholesky().is_some(),
                "R({n}) not positive definite"
            );
            for i in 0..n {
                assert_eq!(r[(i, i)], 6.0, "diagonal of R({n})");
                for j in 0..n {
                    if i.abs_diff(j) > 2 {
                        assert_eq!(r[(i, j)], 0.0);
                    }
                }
            }
            if n >= 3 {
                assert_eq!((r[(0, 1)], r[(0, 2)]), (-4.0, 1.0));
            }
        }
    }
}
