//! A demonstration: a CSV of time and positions (`t,x,z`, header first).

use std::path::Path;

use nalgebra::DMatrix;
use psearch_core::{Error, Result};

/// A recorded movement: sample times and positions, parsed from CSV.
///
/// A checked one: at least 3 samples, strictly increasing times rebased to
/// start at 0, every value finite. The fields are private so that only
/// [`Demonstration::parse`] (or [`Demonstration::load`]) makes one.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    times: Vec<f64>,
    positions: DMatrix<f64>,
}

impl Demonstration {
    /// Reads and parses the CSV file at `path`; errors name the file and line.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text)
            .map_err(|e| Error::Config(format!("demonstration {}: {e}", path.display())))
    }

    /// Parses CSV text: a header line, then `time,p1,...,pn` rows.
    pub fn parse(text: &str) -> Result<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| Error::Config("the file is empty".into()))?;
        let columns = header.split(',').count();
        if columns < 2 {
            return Err(Error::Config(format!(
                "the header `{header}` must name a time column and at least one position column"
            )));
        }
        let mut times = Vec::new();
        let mut values = Vec::new();
        for (no, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != columns {
                return Err(Error::Config(format!(
                    "line {}: {} fields, the header has {columns}",
                    no + 1,
                    fields.len()
                )));
            }
            for (i, f) in fields.iter().enumerate() {
                let v: f64 = f.parse().map_err(|_| {
                    Error::Config(format!("line {}: `{f}` is not a number", no + 1))
                })?;
                if !v.is_finite() {
                    return Err(Error::Config(format!(
                        "line {}: `{f}` is not finite",
                        no + 1
                    )));
                }
                if i == 0 {
                    if let Some(&prev) = times.last()
                        && v <= prev
                    {
                        return Err(Error::Config(format!(
                            "line {}: time {v} does not increase (previous {prev})",
                            no + 1
                        )));
                    }
                    times.push(v);
                } else {
                    values.push(v);
                }
            }
        }
        if times.len() < 3 {
            return Err(Error::Config(format!(
                "needs at least 3 samples, found {}",
                times.len()
            )));
        }
        let t0 = times[0];
        for t in &mut times {
            *t -= t0;
        }
        let dims = columns - 1;
        let positions = DMatrix::from_row_slice(times.len(), dims, &values);
        Ok(Demonstration { times, positions })
    }

    /// Sample times, seconds, starting at 0 (the file's first time is
    /// subtracted), strictly increasing.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The positions: one row per sample, one column per dimension.
    pub fn positions(&self) -> &DMatrix<f64> {
        &self.positions
    }

    /// Number of position columns.
    pub fn dims(&self) -> usize {
        self.positions.ncols()
    }

    /// Time of the last sample, seconds (the first is at 0).
    pub fn duration(&self) -> f64 {
        *self.times.last().expect("at least 3 samples")
    }

    /// Mean time between samples.
    pub fn mean_dt(&self) -> f64 {
        self.duration() / (self.times.len() - 1) as f64
    }

    /// First derivative of the samples `y` at `times` by second-order
    /// finite differences on the (possibly uneven) grid.
    pub fn derivative(times: &[f64], y: &[f64]) -> Vec<f64> {
        let n = y.len();
        let mut out = vec![0.0; n];
        for i in 0..n {
            out[i] = if i == 0 {
                (y[1] - y[0]) / (times[1] - times[0])
            } else if i == n - 1 {
                (y[n - 1] - y[n - 2]) / (times[n - 1] - times[n - 2])
            } else {
                let (h0, h1) = (times[i] - times[i - 1], times[i + 1] - times[i]);
                // exact for quadratics on uneven grids
                (y[i + 1] * h0 * h0 - y[i - 1] * h1 * h1 + y[i] * (h1 * h1 - h0 * h0))
                    / (h0 * h1 * (h0 + h1))
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rebases_time() {
        let d = Demonstration::parse("t,x,z\n1.0,0,1\n1.5,1,2\n2.0,2,3\n").unwrap();
        assert_eq!(d.times, vec![0.0, 0.5, 1.0]);
        assert_eq!(d.dims(), 2);
        assert_eq!(d.positions[(2, 1)], 3.0);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let e = Demonstration::parse("t,x\n0,1\n0.1,oops\n0.2,3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("oops"), "{e}");
        let e = Demonstration::parse("t,x\n0,1\n0.1,2,3\n0.2,3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3"), "{e}");
        let e = Demonstration::parse("t,x\n0,1\n0,2\n0.2,3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not increase"), "{e}");
        assert!(Demonstration::parse("").is_err());
        assert!(Demonstration::parse("t,x\n0,1\n").is_err());
    }

    #[test]
    fn derivative_is_exact_for_quadratics_on_uneven_grids() {
        let t = [0.0, 0.1, 0.25, 0.3, 0.5];
        let y: Vec<f64> = t.iter().map(|t| 3.0 * t * t + 2.0 * t).collect();
        let d = Demonstration::derivative(&t, &y);
        for i in 1..4 {
            assert!((d[i] - (6.0 * t[i] + 2.0)).abs() < 1e-12, "{i}: {}", d[i]);
        }
    }
}
