//! Curve statistics over seeds.

/// Mean, sample standard deviation (n - 1; 0 for one value), min, max.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// The spread of `values` (NaN fields for none).
pub fn spread(values: &[f64]) -> Spread {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    Spread {
        mean,
        std: var.sqrt(),
        min: values.iter().copied().fold(f64::INFINITY, f64::min),
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Per-rollout spread over runs of different lengths: a run that stopped
/// early (success, convergence) keeps its last return for the rollouts it
/// did not need.
pub fn curve_spread(runs: &[Vec<f64>]) -> Vec<Spread> {
    let len = runs.iter().map(Vec::len).max().unwrap_or(0);
    (0..len)
        .map(|k| {
            let at: Vec<f64> = runs
                .iter()
                .filter(|r| !r.is_empty())
                .map(|r| r[k.min(r.len() - 1)])
                .collect();
            spread(&at)
        })
        .collect()
}

/// First rollout index whose value reaches `level`.
pub fn first_reaching(curve: &[f64], level: f64) -> Option<usize> {
    curve.iter().position(|&v| v >= level)
}

/// Quantile `q` in [0, 1] by linear interpolation between order statistics
/// (numpy's default).
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_and_quantiles_match_hand_values() {
        let s = spread(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!((s.mean, s.min, s.max), (2.5, 1.0, 4.0));
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(spread(&[7.0]).std, 0.0);
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.5), Some(2.5));
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.25), Some(2.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn early_stopped_runs_hold_their_last_value() {
        let c = curve_spread(&[vec![0.0, 1.0], vec![0.0, 0.5, 0.7]]);
        assert_eq!(c.len(), 3);
        assert_eq!(c[2].mean, 0.85);
        assert_eq!(first_reaching(&[0.1, 0.95, 0.9], 0.9), Some(1));
        assert_eq!(first_reaching(&[0.1], 0.9), None);
    }
}
