//! Fixtures shared by psearch's tests, so each test file keeps only what it
//! tests: config paths, temp dirs, a small primitive, rollout builders, the
//! paper's matrices built independently of the library, random problems,
//! and the one proptest setting for where regressions are kept.
//!
//! Depends on psearch-core and psearch-policies only, so the explorers and
//! updaters crates can use it in their own tests.

#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use psearch_core::weighting::CostMapping;
use psearch_core::{BuildOptions, Covariance, Outcome, Rewards, Rollout};
use psearch_policies::{Ijspeert, IjspeertConfig};

// ---------------------------------------------------------------------------
// Paths, files, processes
// ---------------------------------------------------------------------------

/// The workspace root: the folder holding `experiments/`.
pub fn workspace() -> &'static Path {
    // This crate is <workspace>/tests/support.
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent()
        .and_then(Path::parent)
        .expect("tests/support is two levels below the workspace root")
}

/// A shipped config, by its path under `experiments/`
/// (`"fig3/correlated-updating.toml"`).
pub fn experiment(relative: &str) -> PathBuf {
    workspace().join("experiments").join(relative)
}

/// `experiments/fig3/<name>`, as a command-line argument.
pub fn fig3(name: &str) -> String {
    experiment(&format!("fig3/{name}"))
        .to_string_lossy()
        .into_owned()
}

/// A small experiment for a test's own task: `top` (the loop's keys), a
/// default Ijspeert primitive, eigen-Lambda at beta_0 = 2000 and PoWER,
/// then `[task]` with the lines of `task`.
pub fn toy_experiment(top: &str, task: &str) -> String {
    format!(
        "{top}
[policy]
type = \"ijspeert\"
[explorer]
type = \"eigen-lambda\"
beta_0 = 2000.0
[updater]
type = \"power\"
[task]
{task}
"
    )
}

/// `<system temp>/psearch-<suite>-<pid>-<name>`, removed if it exists (and
/// not created): one fresh output folder per test and test process.
pub fn temp_dir(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("psearch-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The file's text; panics naming the file.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `[table]` of a TOML config file, deserialized on its own (a
/// `Box<dyn ExplorerConfig>`, say), so a test needs only the crates of the
/// components it reads, not the whole experiment's.
pub fn config_table<T: serde::de::DeserializeOwned>(path: &Path, table: &str) -> T {
    let text: toml::Table =
        toml::from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let value = text
        .get(table)
        .unwrap_or_else(|| panic!("{}: no [{table}]", path.display()))
        .clone();
    value
        .try_into()
        .unwrap_or_else(|e| panic!("{}: [{table}]: {e}", path.display()))
}

/// A finished process's stderr, as text.
pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

// ---------------------------------------------------------------------------
// Components
// ---------------------------------------------------------------------------

/// The benchmark's Ijspeert primitive (dt 0.005, T 1) with `kernels`
/// kernels per dimension, from 0 to 1 in each of `dims` dimensions.
pub fn ijspeert(dims: usize, kernels: usize) -> Ijspeert {
    let cfg = IjspeertConfig {
        kernels,
        start: Some(vec![0.0; dims]),
        goal: Some(vec![1.0; dims]),
        ..Default::default()
    };
    Ijspeert::new(&cfg, &BuildOptions::default()).unwrap()
}

/// An explored rollout as the loop makes it (before any updater's
/// `prepare`), with as many steps as `rewards` has entries.
pub fn rollout(index: usize, theta: DVector<f64>, rewards: Rewards, cov: &Covariance) -> Rollout {
    let steps = rewards.len();
    Rollout::new(
        index,
        theta,
        true,
        Outcome::new(rewards),
        steps,
        cov.clone(),
    )
    .unwrap()
}

/// Rollouts 0, 1, ... from (theta_j, rewards r_jt) pairs, all sampled with
/// `cov`, the rewards reported as `rewards(r_j)`.
pub fn rollouts(
    cov: &Covariance,
    runs: &[(DVector<f64>, Vec<f64>)],
    rewards: impl Fn(&[f64]) -> Rewards,
) -> Vec<Rollout> {
    runs.iter()
        .enumerate()
        .map(|(j, (theta, r))| rollout(j, theta.clone(), rewards(r), cov))
        .collect()
}

// ---------------------------------------------------------------------------
// Independent expectations
// ---------------------------------------------------------------------------

/// Q_t = sum_{s >= t} r_s.
pub fn q_values(rewards: &[f64]) -> Vec<f64> {
    (0..rewards.len())
        .map(|t| rewards[t..].iter().sum())
        .collect()
}

/// The paper's A2, built here: (n+2) x n, column j holds 1, -2, 1 in rows
/// j, j+1, j+2.
pub fn a2(n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(n + 2, n, |i, j| match i as i64 - j as i64 {
        0 | 2 => 1.0,
        1 => -2.0,
        _ => 0.0,
    })
}

/// R = A2^T A2 from [`a2`].
pub fn r(n: usize) -> DMatrix<f64> {
    let a = a2(n);
    a.transpose() * a
}

/// R^-1 by nalgebra's LU inverse of [`r`].
pub fn r_inverse(n: usize) -> DMatrix<f64> {
    r(n).try_inverse().expect("R is invertible")
}

/// The cost of a reward-to-go Q by the formula: -ln Q (+inf at Q = 0) for
/// "neg-log", -Q for "negated".
pub fn cost_of(q: f64, cost: CostMapping) -> f64 {
    match cost {
        CostMapping::NegLog => {
            if q == 0.0 {
                f64::INFINITY
            } else {
                -q.ln()
            }
        }
        CostMapping::Negated => -q,
    }
}

/// P_k = exp(-h (S_k - min S) / (max S - min S)) / sum from costs, by the
/// formula, with the +inf and all-equal rules spelled out: +inf costs get
/// 0, equal (or all +inf) costs share equally.
pub fn expected_probabilities(s: &[f64], h: f64) -> Vec<f64> {
    let finite: Vec<f64> = s.iter().copied().filter(|c| c.is_finite()).collect();
    if finite.is_empty() {
        return vec![1.0 / s.len() as f64; s.len()];
    }
    let min = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let max = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let raw: Vec<f64> = s
        .iter()
        .map(|&c| {
            if !c.is_finite() {
                0.0
            } else if max == min {
                1.0
            } else {
                (-h * (c - min) / (max - min)).exp()
            }
        })
        .collect();
    let z: f64 = raw.iter().sum();
    raw.iter().map(|w| w / z).collect()
}

/// The bit patterns of a vector's entries, for bit-identical comparisons.
pub fn bits(v: &DVector<f64>) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The largest absolute difference between two vectors.
pub fn max_diff(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax()
}

// ---------------------------------------------------------------------------
// Random problems
// ---------------------------------------------------------------------------

/// Where proptest keeps the failures it finds, for every property test in
/// the workspace: `<test file>.proptest-regressions` beside the test file,
/// committed, replayed before any new case. (Proptest's default looks for a
/// `lib.rs` above the file and falls back to this with a warning.)
pub fn proptest_config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    }
}

/// An exploration covariance as a test knows it: Sigma_d = Psi_d
/// diag(lambda_d) Psi_d^T per dimension d.
#[derive(Debug, Clone)]
pub struct Sigma {
    /// Psi_d per dimension; `None`: Psi = I (a diagonal Sigma).
    pub psi: Option<Vec<DMatrix<f64>>>,
    /// The eigenvalues, dimension-major like theta.
    pub lambda: DVector<f64>,
}

impl Sigma {
    /// The dense block Sigma_d of a policy with `k` kernels per dimension.
    pub fn block(&self, d: usize, k: usize) -> DMatrix<f64> {
        let lam = DMatrix::from_diagonal(&self.lambda.rows(d * k, k).into_owned());
        match &self.psi {
            None => lam,
            Some(p) => &p[d] * lam * p[d].transpose(),
        }
    }

    /// The library's [`Covariance`] for the same Sigma.
    pub fn covariance(&self, dims: usize, k: usize) -> Covariance {
        match &self.psi {
            None => Covariance::diagonal(dims, k, self.lambda.clone()),
            Some(p) => Covariance::eigen(dims, k, Arc::new(p.clone()), self.lambda.clone()),
        }
        .expect("a valid covariance")
    }
}

/// A random orthonormal k x k matrix (the Q of a random matrix, filled
/// column by column).
pub fn orthonormal(k: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(-1.0..1.0f64, k * k)
        .prop_map(move |v| DMatrix::from_vec(k, k, v).qr().q())
}

/// A random [`Sigma`] with eigenvalues in [0.1, 10): diagonal, or with a
/// random orthonormal Psi per dimension when `correlated`.
pub fn sigma(dims: usize, k: usize, correlated: bool) -> BoxedStrategy<Sigma> {
    let lambda = prop::collection::vec(0.1..10.0f64, dims * k).prop_map(DVector::from_vec);
    if correlated {
        (prop::collection::vec(orthonormal(k), dims), lambda)
            .prop_map(|(p, l)| Sigma {
                psi: Some(p),
                lambda: l,
            })
            .boxed()
    } else {
        lambda
            .prop_map(|l| Sigma {
                psi: None,
                lambda: l,
            })
            .boxed()
    }
}

/// Either reward-to-cost mapping.
pub fn cost_mapping() -> impl Strategy<Value = CostMapping> {
    prop_oneof![Just(CostMapping::NegLog), Just(CostMapping::Negated)]
}

/// `steps` x `k` positive activations in [0.01, 1), each row normalized to
/// sum 1 (like the primitives' phi_k / sum_j phi_j).
pub fn basis(steps: usize, k: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(0.01..1.0f64, steps * k).prop_map(move |v| {
        let mut b = DMatrix::from_row_slice(steps, k, &v);
        for mut row in b.row_iter_mut() {
            let s = row.sum();
            row /= s;
        }
        b
    })
}
