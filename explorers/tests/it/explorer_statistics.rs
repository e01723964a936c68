//! Statistical tests of the shipped explorers: the smoothness of beta R^-1
//! noise, the covariance of what they sample, and the reproducibility of
//! their random streams.
//!
//! Expectations are closed forms computed here (R from an A2 built here,
//! its inverse by nalgebra's LU), and tolerances are multiples of the
//! standard error that the sample count gives.

use nalgebra::{DMatrix, DVector};
use psearch_core::{
    AdaptContext, BuildContext, BuildOptions, Covariance, Explorer, ExplorerConfig, LoopSettings,
    PolicyConfig, PolicyRepresentation, Rewards, Rollout, rollout_rng,
};
use psearch_explorers::{
    CorrelatedConfig, DiagonalAdaptiveConfig, DiagonalConstantConfig, EigenExplorer,
    EigenLambdaConfig, Rule, Schedule, second_difference, smoothness_metric,
};
use psearch_policies::Ijspeert;
use psearch_test_support::{a2, bits, config_table, experiment, ijspeert, r, rollout};

fn draws(explorer: &dyn Explorer, seed: u64, n: usize) -> Vec<DVector<f64>> {
    let p = explorer.covariance().n_params();
    (0..n)
        .map(|i| {
            let mut eps = DVector::zeros(p);
            explorer.sample(&mut rollout_rng(seed, i), &mut eps);
            eps
        })
        .collect()
}

// ---------------------------------------------------------------------------
// 8. Smoothness of beta R^-1
// ---------------------------------------------------------------------------

#[test]
fn r_is_symmetric_positive_definite() {
    for n in [1, 2, 3, 5, 10, 20, 40] {
        assert_eq!(second_difference(n), a2(n), "A2({n})");
        let lib = smoothness_metric(n);
        assert_eq!(lib, r(n), "R({n}) = A2^T A2");
        assert_eq!(lib, lib.transpose(), "R({n}) symmetric");
        assert!(
            lib.clone().cholesky().is_some(),
            "R({n}) has a Cholesky factor"
        );
        let min = lib.clone().symmetric_eigen().eigenvalues.min();
        assert!(min > 0.0, "R({n}) has smallest eigenvalue {min}");
        // x^T R x = |A2 x|^2 > 0 for some x, computed both ways.
        let x = DVector::from_fn(n, |i, _| (i as f64 * 0.37).cos());
        let quad = (x.transpose() * &lib * &x)[(0, 0)];
        assert!((quad - (a2(n) * &x).norm_squared()).abs() <= 1e-12 * quad);
    }
}

/// E|A2 eps|^2 = tr(R Sigma): beta n for Sigma = beta R^-1, 6 n s^2 for
/// s^2 I; at equal total variance (n s^2 = beta tr R^-1) the ratio is
/// 6 tr(R^-1) / n. Both expectations are checked against samples drawn by
/// the explorers.
#[test]
fn correlated_noise_has_far_less_squared_acceleration() {
    let (k, beta) = (10, 3000.0);
    let policy = ijspeert(1, k);
    let r_inv = r(k).try_inverse().unwrap();
    let corr = CorrelatedConfig {
        beta_0: beta,
        schedule: Schedule::Constant,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();
    let variance = beta * r_inv.trace() / k as f64;
    let diag = DiagonalConstantConfig {
        variance: Some(variance),
        variances: None,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();
    let tr_c = corr.covariance().dense().trace();
    let tr_d = diag.covariance().dense().trace();
    assert!(
        (tr_c - tr_d).abs() <= 1e-9 * tr_d,
        "equal total variance: {tr_c} vs {tr_d}"
    );

    let rr = r(k);
    let closed = |s: &DMatrix<f64>| (&rr * s).trace();
    let (ec, ed) = (
        closed(&corr.covariance().dense()),
        closed(&diag.covariance().dense()),
    );
    assert!(
        (ec - beta * k as f64).abs() <= 1e-9 * ec,
        "tr(R beta R^-1) = beta n: {ec}"
    );
    assert!((ed - 6.0 * k as f64 * variance).abs() <= 1e-9 * ed);
    let ratio = ed / ec;
    assert!((ratio - 6.0 * r_inv.trace() / k as f64).abs() <= 1e-9 * ratio);

    let n = 20_000;
    let a = a2(k);
    for (name, ex, expect) in [("correlated", &corr, ec), ("diagonal", &diag, ed)] {
        let s = ex.covariance().dense();
        // Var |A2 eps|^2 = 2 tr((R Sigma)^2) for Gaussian eps.
        let rs = &rr * &s;
        let se = (2.0 * (&rs * &rs).trace() / n as f64).sqrt();
        let mean = draws(ex.as_ref(), 11, n)
            .iter()
            .map(|e| (&a * e).norm_squared())
            .sum::<f64>()
            / n as f64;
        assert!(
            (mean - expect).abs() <= 5.0 * se,
            "{name}: sampled E|A2 eps|^2 = {mean}, closed form {expect} (se {se})"
        );
    }
    eprintln!("E|A2 eps|^2: diagonal / beta R^-1 = {ratio:.1} (closed form 6 tr(R^-1)/n, n = {k})");
    assert!(ratio > 20.0, "ratio {ratio}");
}

/// The primitive is affine in theta: accelerations(theta) = a0 + L theta.
/// Returns (a0, L), L found by rolling out the unit vectors.
fn acceleration_response(policy: &Ijspeert) -> (DVector<f64>, DMatrix<f64>) {
    let k = policy.kernels();
    let acc = |theta: &DVector<f64>| {
        policy
            .rollout(theta)
            .unwrap()
            .accelerations
            .column(0)
            .into_owned()
    };
    let a0 = acc(&DVector::zeros(k));
    let mut l = DMatrix::zeros(a0.len(), k);
    for i in 0..k {
        let e = DVector::from_fn(k, |j, _| if i == j { 1.0 } else { 0.0 });
        l.set_column(i, &(acc(&e) - &a0));
    }
    (a0, l)
}

/// First differences along time, per sample: (D v)_t = v_t - v_{t-1}.
fn difference(rows: usize) -> DMatrix<f64> {
    DMatrix::from_fn(rows - 1, rows, |i, j| {
        if j == i + 1 {
            1.0
        } else if j == i {
            -1.0
        } else {
            0.0
        }
    })
}

/// The trajectories of the benchmark's Ijspeert primitive driven by
/// theta = eps: summed squared accelerations (of the whole trajectory and
/// of the part the exploration adds) and summed squared acceleration
/// differences, for beta R^-1 noise and diagonal noise of the same total
/// variance. Expectations in closed form, E|a0 + L eps|^2 = |a0|^2 +
/// tr(L^T L Sigma), checked against sampled trajectories.
#[test]
fn correlated_noise_makes_smoother_primitive_trajectories() {
    let (k, beta) = (10, 3000.0);
    let policy = ijspeert(1, k);
    let r_inv = r(k).try_inverse().unwrap();
    let corr = CorrelatedConfig {
        beta_0: beta,
        schedule: Schedule::Constant,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();
    let variance = beta * r_inv.trace() / k as f64;
    let diag = DiagonalConstantConfig {
        variance: Some(variance),
        variances: None,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();

    let (a0, l) = acceleration_response(&policy);
    // The response really is affine: check it on a random theta.
    let probe = DVector::from_fn(k, |i, _| 100.0 * (1.3 * i as f64).sin());
    let direct = policy
        .rollout(&probe)
        .unwrap()
        .accelerations
        .column(0)
        .into_owned();
    assert!((&direct - (&a0 + &l * &probe)).amax() <= 1e-9 * direct.amax());

    let m_acc = l.transpose() * &l;
    let dl = difference(l.nrows()) * &l;
    let m_jerk = dl.transpose() * &dl;
    let base = a0.norm_squared();
    let n = 4000;
    let mut report = Vec::new();
    let mut expect = |ex: &dyn Explorer| {
        let s = ex.covariance().dense();
        let (e_acc, e_jerk) = ((&m_acc * &s).trace(), (&m_jerk * &s).trace());
        // Sampled: the explorer's eps through the primitive itself.
        let (mut raw, mut pert) = (0.0, 0.0);
        for e in draws(ex, 5, n) {
            let acc = policy
                .rollout(&e)
                .unwrap()
                .accelerations
                .column(0)
                .into_owned();
            raw += acc.norm_squared();
            pert += (acc - &a0).norm_squared();
        }
        let (raw, pert) = (raw / n as f64, pert / n as f64);
        let ms = &m_acc * &s;
        let se = (2.0 * (&ms * &ms).trace() / n as f64).sqrt();
        assert!(
            (pert - e_acc).abs() <= 5.0 * se,
            "sampled perturbation energy {pert} vs tr(L^T L Sigma) = {e_acc} (se {se})"
        );
        // Var of the cross term 2 a0^T L eps adds 4 a0^T L Sigma L^T a0.
        let cross = 4.0 * (a0.transpose() * &l * &s * l.transpose() * &a0)[(0, 0)];
        let se_raw = ((2.0 * (&ms * &ms).trace() + cross) / n as f64).sqrt();
        assert!(
            (raw - base - e_acc).abs() <= 5.0 * se_raw,
            "sampled |acc|^2 {raw} vs {} (se {se_raw})",
            base + e_acc
        );
        report.push((base + e_acc, e_acc, e_jerk));
    };
    expect(corr.as_ref());
    expect(diag.as_ref());
    let [(raw_c, acc_c, jerk_c), (raw_d, acc_d, jerk_d)] = [report[0], report[1]];
    let (raw, acc, jerk) = (raw_d / raw_c, acc_d / acc_c, jerk_d / jerk_c);
    eprintln!(
        "Ijspeert primitive, equal total variance {:.0}: sum_t acc^2 (whole trajectory, |a0|^2 = {base:.0}) diagonal / beta R^-1 = {raw:.2}; \
         exploration's part of sum_t acc^2: {acc:.2}; sum_t (acc_t - acc_t-1)^2: {jerk:.2}",
        variance * k as f64
    );
    assert!(acc > 3.5, "exploration's squared acceleration ratio {acc}");
    assert!(jerk > 10.0, "squared acceleration-difference ratio {jerk}");
    assert!(
        raw > 1.3,
        "whole-trajectory squared acceleration ratio {raw}"
    );
}

// ---------------------------------------------------------------------------
// 9. The sampled covariance is the configured one
// ---------------------------------------------------------------------------

/// A shipped experiment's name, policy and explorer.
type Shipped = (String, Box<dyn PolicyRepresentation>, Box<dyn Explorer>);

/// The explorer of each shipped Fig. 3 experiment, with its policy (their
/// `[policy]` and `[explorer]` tables, built as the loader builds them).
fn shipped() -> Vec<Shipped> {
    let dir = experiment("fig3");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let out: Vec<_> = files
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|path| {
            let options = BuildOptions {
                base_dir: dir.clone(),
                ..Default::default()
            };
            let ctx = BuildContext::new(&options, &LoopSettings::DEFAULT);
            let policy = config_table::<Box<dyn PolicyConfig>>(path, "policy")
                .build(&ctx)
                .unwrap();
            let explorer = config_table::<Box<dyn ExplorerConfig>>(path, "explorer")
                .build(&ctx.with_policy(policy.as_ref()))
                .unwrap();
            (
                path.file_stem().unwrap().to_string_lossy().into_owned(),
                policy,
                explorer,
            )
        })
        .collect();
    assert_eq!(out.len(), 4, "the four Fig. 3 variants");
    out
}

/// A few adaptations with deterministic rollouts around theta, so Lambda
/// is no longer a multiple of the initial one.
fn adapted(mut explorer: Box<dyn Explorer>, rounds: usize) -> Box<dyn Explorer> {
    let n = explorer.covariance().n_params();
    let theta = DVector::from_fn(n, |i, _| (i as f64).sin());
    for round in 0..rounds {
        let cov = explorer.covariance().clone();
        let rollouts: Vec<Rollout> = (0..12)
            .map(|j| {
                let mut eps = DVector::zeros(n);
                explorer.sample(&mut rollout_rng(99 + round as u64, j), &mut eps);
                // Reward the rollouts whose first and last weights moved least.
                let r =
                    (-(eps[0].powi(2) + eps[n - 1].powi(2)) / (1.0 + cov.lambda().amax())).exp();
                rollout(j, &theta + eps, Rewards::Linear(vec![r, 0.5 * r]), &cov)
            })
            .collect();
        let refs: Vec<&Rollout> = rollouts.iter().collect();
        explorer
            .adapt(&AdaptContext {
                theta: &theta,
                reused: &refs,
                rollouts_done: 12 * (round + 1),
                next_theta: &theta,
                generation: &[],
            })
            .unwrap();
    }
    explorer
}

/// Sigma^-1/2 from the dense matrix (nalgebra's symmetric eigensolver).
fn inverse_sqrt(s: &DMatrix<f64>) -> DMatrix<f64> {
    let e = s.clone().symmetric_eigen();
    let d = DMatrix::from_diagonal(&e.eigenvalues.map(|v| 1.0 / v.sqrt()));
    &e.eigenvectors * d * e.eigenvectors.transpose()
}

/// Draws `n` samples and compares them with `Covariance::dense()`:
/// - every entry of the empirical covariance S (mean known to be 0) within
///   z standard errors, se_ij = sqrt((S_ii S_jj + S_ij^2) / n) for Gaussian eps;
/// - the whitened covariance Sigma^-1/2 S Sigma^-1/2 within z sqrt(2/n) of 1
///   on the diagonal and z sqrt(1/n) of 0 off it (this catches errors in the
///   directions of tiny variance, which the entrywise test cannot see);
/// - the mean within z sqrt(Sigma_ii / n) of 0.
///
/// With z = 5 and at most 40 parameters (820 entries) the chance that a
/// correct sampler fails is below 1e-3 (and the seeds are fixed).
fn check_covariance(name: &str, explorer: &dyn Explorer, n: usize) -> (f64, f64) {
    let z = 5.0;
    let sigma = explorer.covariance().dense();
    let p = sigma.nrows();
    let samples = draws(explorer, 2024, n);
    let mut s = DMatrix::zeros(p, p);
    let mut mean = DVector::zeros(p);
    for e in &samples {
        s.ger(1.0, e, e, 1.0);
        mean += e;
    }
    s /= n as f64;
    mean /= n as f64;
    let nf = n as f64;
    let mut worst_entry: f64 = 0.0;
    for i in 0..p {
        let zm = mean[i].abs() / (sigma[(i, i)] / nf).sqrt();
        assert!(
            zm <= z,
            "{name}: mean[{i}] = {} is {zm:.1} standard errors from 0",
            mean[i]
        );
        for j in 0..p {
            let se = ((sigma[(i, i)] * sigma[(j, j)] + sigma[(i, j)].powi(2)) / nf).sqrt();
            let zij = (s[(i, j)] - sigma[(i, j)]).abs() / se;
            worst_entry = worst_entry.max(zij);
            assert!(
                zij <= z,
                "{name}: S[{i},{j}] = {} vs Sigma {} ({zij:.1} se)",
                s[(i, j)],
                sigma[(i, j)]
            );
        }
    }
    let w = inverse_sqrt(&sigma);
    let white = &w * &s * &w;
    let mut worst_white: f64 = 0.0;
    for i in 0..p {
        for j in 0..p {
            let (target, se) = if i == j {
                (1.0, (2.0 / nf).sqrt())
            } else {
                (0.0, (1.0 / nf).sqrt())
            };
            let zij = (white[(i, j)] - target).abs() / se;
            worst_white = worst_white.max(zij);
            assert!(
                zij <= z,
                "{name}: whitened covariance [{i},{j}] = {} ({zij:.1} se)",
                white[(i, j)]
            );
        }
    }
    (worst_entry, worst_white)
}

#[test]
fn sampled_eps_have_the_configured_covariance() {
    let n = 20_000;
    let mut cases: Vec<(String, Box<dyn Explorer>)> = Vec::new();
    for (name, _policy, explorer) in shipped() {
        cases.push((name, explorer));
    }
    // Two-dimensional policies, per-parameter variances, a schedule part-way,
    // and the adaptive explorers after their Lambda has moved.
    let ctx = BuildOptions::default();
    let p2 = ijspeert(2, 6);
    let per_param: Vec<f64> = (0..12).map(|i| 10.0 + 300.0 * i as f64).collect();
    cases.push((
        "diagonal-constant, 2 x 6, per-parameter".into(),
        DiagonalConstantConfig {
            variance: None,
            variances: Some(per_param.clone()),
        }
        .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&p2))
        .unwrap(),
    ));
    let mut tanh = CorrelatedConfig {
        beta_0: 3000.0,
        schedule: Schedule::Tanh {
            center: 60.0,
            width: 30.0,
        },
    }
    .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&p2))
    .unwrap();
    tanh.adapt(&AdaptContext {
        theta: &DVector::zeros(12),
        reused: &[],
        rollouts_done: 75,
        next_theta: &DVector::zeros(12),
        generation: &[],
    })
    .unwrap();
    cases.push(("correlated tanh at k = 75, 2 x 6".into(), tanh));
    let eig = EigenLambdaConfig {
        beta_0: 2000.0,
        clamp: [0.1, 300.0],
        noise: Default::default(),
        step_size: None,
    }
    .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&p2))
    .unwrap();
    cases.push(("eigen-lambda adapted, 2 x 6".into(), adapted(eig, 3)));
    let da = DiagonalAdaptiveConfig {
        variance: None,
        variances: Some(per_param),
        clamp: [0.1, 10.0],
    }
    .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&p2))
    .unwrap();
    cases.push(("diagonal-adaptive adapted, 2 x 6".into(), adapted(da, 3)));
    let eig = EigenLambdaConfig {
        beta_0: 2000.0,
        clamp: [0.1, 300.0],
        noise: Default::default(),
        step_size: None,
    }
    .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&ijspeert(1, 10)))
    .unwrap();
    cases.push(("eigen-lambda adapted, 1 x 10".into(), adapted(eig, 4)));

    for (name, explorer) in &cases {
        let (entry, white) = check_covariance(name, explorer.as_ref(), n);
        eprintln!(
            "{name}: worst entry {entry:.2} se, worst whitened entry {white:.2} se (n = {n})"
        );
    }
    // The adapted explorers really did move away from a multiple of Sigma_0.
    let moved = &cases[cases.len() - 1].1;
    let l = moved.covariance().lambda();
    let l0 = EigenLambdaConfig {
        beta_0: 2000.0,
        clamp: [0.1, 300.0],
        noise: Default::default(),
        step_size: None,
    }
    .build(&BuildContext::new(&ctx, &LoopSettings::DEFAULT).with_policy(&ijspeert(1, 10)))
    .unwrap()
    .covariance()
    .lambda()
    .clone();
    let ratios = l.component_div(&l0);
    assert!(
        ratios.max() / ratios.min() > 1.5,
        "adaptation left Lambda proportional to Lambda_0: {ratios}"
    );
}

/// Covariance::sample directly, on a hand-made eigen form with a random
/// orthonormal Psi: the dense Sigma it reports is Psi Lambda Psi^T and the
/// samples have it.
#[test]
fn covariance_sample_matches_psi_lambda_psi_t() {
    let k = 5;
    let psi = DMatrix::from_fn(k, k, |i, j| ((i * 7 + j * 3) as f64).sin())
        .qr()
        .q();
    let lambda = DVector::from_vec(vec![0.01, 1.0, 4.0, 25.0, 400.0]);
    let cov =
        Covariance::eigen(1, k, std::sync::Arc::new(vec![psi.clone()]), lambda.clone()).unwrap();
    let want = &psi * DMatrix::from_diagonal(&lambda) * psi.transpose();
    assert!((cov.dense() - &want).amax() <= 1e-12 * want.amax());
    let explorer = EigenExplorer::new(cov, Rule::Constant).unwrap();
    check_covariance("hand-made eigen form", &explorer, 20_000);
}

// ---------------------------------------------------------------------------
// 10. Reproducibility
// ---------------------------------------------------------------------------

#[test]
fn same_seed_same_eps_other_rollouts_other_streams() {
    for (name, _policy, explorer) in shipped() {
        let p = explorer.covariance().n_params();
        let draw = |seed: u64, index: usize, count: usize| -> Vec<DVector<f64>> {
            let mut rng = rollout_rng(seed, index);
            (0..count)
                .map(|_| {
                    let mut eps = DVector::zeros(p);
                    explorer.sample(&mut rng, &mut eps);
                    eps
                })
                .collect()
        };
        for (seed, index) in [(0, 0), (0, 1), (7, 1199), (u64::MAX, 3)] {
            let a = draw(seed, index, 3);
            let b = draw(seed, index, 3);
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(
                    bits(x),
                    bits(y),
                    "{name}: seed {seed}, rollout {index} not bit-identical"
                );
            }
            // Through the trait's default and through the covariance: the same stream.
            let mut direct = DVector::zeros(p);
            explorer
                .covariance()
                .sample(&mut rollout_rng(seed, index), &mut direct);
            assert_eq!(bits(&direct), bits(&a[0]), "{name}");
        }
        // Eight rollout streams and two seeds, three draws each: no value
        // occurs twice anywhere (one stream is not another one shifted).
        let mut seen = std::collections::HashSet::new();
        for seed in [0, 1] {
            for index in 0..8 {
                for eps in draw(seed, index, 3) {
                    for b in bits(&eps) {
                        assert!(
                            seen.insert(b),
                            "{name}: a value repeats across streams (seed {seed}, rollout {index})"
                        );
                    }
                }
            }
        }
    }
}
