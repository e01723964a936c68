//! The live `EigenExplorer` behind `diagonal-constant`, `diagonal-adaptive`,
//! `correlated` and `eigen-lambda`: its checking constructor, the constant
//! rule, and eigen-Lambda's options (`noise = "sampled"`, the 1/5 success
//! rule). Expectations are worked out here from Eq. (8) as written.

use nalgebra::DVector;
use psearch_core::{
    AdaptContext, BuildContext, Covariance, Explorer, ExplorerConfig, Outcome, PolicyConfig,
    Rewards, Rollout,
};
use psearch_explorers::{
    DiagonalConstantConfig, EigenExplorer, EigenLambdaConfig, Noise, Rule, Schedule, StepSize,
};
use psearch_test_support::{config_table, experiment, ijspeert, rollout};

/// The error of `EigenExplorer::new(cov, rule)`, as text.
fn refused(rule: Rule) -> String {
    let cov = Covariance::diagonal(1, 3, DVector::from_element(3, 1.0)).unwrap();
    EigenExplorer::new(cov, rule).unwrap_err().to_string()
}

/// The constructor checks what the configs check, under the same keys, so
/// a rule built in code cannot skip them.
#[test]
fn eigen_explorer_new_checks_the_rule_like_the_configs() {
    let lower = |clamp, step_size| Rule::LowerBound {
        clamp,
        noise: Noise::FromMean,
        step_size,
    };
    for clamp in [
        [0.0, 1.0],
        [2.0, 1.0],
        [f64::NAN, 1.0],
        [0.1, f64::INFINITY],
    ] {
        let e = refused(lower(clamp, None));
        assert!(e.starts_with("clamp:"), "{clamp:?}: {e}");
    }
    for gain in [1.0, 0.5, f64::NAN] {
        let e = refused(lower([0.1, 10.0], Some(StepSize::SuccessRule { gain })));
        assert!(e.starts_with("step_size.gain:"), "{gain}: {e}");
    }
    let tanh = |center, width| Rule::Scheduled(Schedule::Tanh { center, width });
    assert!(refused(tanh(60.0, 0.0)).starts_with("schedule.width:"));
    assert!(refused(tanh(f64::NAN, 30.0)).starts_with("schedule.center:"));
    let hyp = Rule::Scheduled(Schedule::Hyperbolic { c: -1.0 });
    assert!(refused(hyp).starts_with("schedule.c:"));

    let cov = Covariance::diagonal(1, 3, DVector::from_element(3, 2.0)).unwrap();
    for rule in [
        Rule::Constant,
        tanh(60.0, 30.0),
        lower([0.1, 10.0], Some(StepSize::SuccessRule { gain: 1.2 })),
    ] {
        let ex = EigenExplorer::new(cov.clone(), rule).unwrap();
        assert_eq!(ex.rule(), &rule);
        assert_eq!(ex.initial(), &cov);
        assert_eq!(ex.covariance(), &cov);
    }
}

/// `diagonal-constant`: Sigma = diag(variance) before and after any
/// adaptation, however the rollouts were rewarded.
#[test]
fn diagonal_constant_never_changes() {
    let policy = ijspeert(2, 4);
    let mut explorer = DiagonalConstantConfig {
        variance: Some(7.0),
        variances: None,
    }
    .build(&BuildContext::standalone().with_policy(&policy))
    .unwrap();
    let want = Covariance::diagonal(2, 4, DVector::from_element(8, 7.0)).unwrap();
    assert_eq!(explorer.covariance(), &want);
    let theta = DVector::zeros(8);
    let rs: Vec<Rollout> = (0..5)
        .map(|j| {
            let eps = DVector::from_fn(8, |i, _| (i + 3 * j) as f64 - 4.0);
            let r = Rewards::Linear(vec![0.1 * (j + 1) as f64, 0.0]);
            rollout(j, &theta + eps, r, &want)
        })
        .collect();
    let refs: Vec<&Rollout> = rs.iter().collect();
    for done in [1, 5, 100] {
        explorer
            .adapt(&AdaptContext {
                theta: &theta,
                reused: &refs,
                rollouts_done: done,
                next_theta: &theta,
                generation: &[],
            })
            .unwrap();
        assert_eq!(explorer.covariance(), &want, "after {done} rollouts");
    }
}

/// `noise = "sampled"` averages the exploration each rollout was sampled
/// with; the default (`"from-mean"`) averages theta_j - theta from the mean
/// after the update. Equally rewarded rollouts, sampled around a mean that
/// has since moved by `shift`: per eigen-direction i,
///
///   sampled:   Lambda'_i = mean_j (psi_i^T e_j)^2,
///   from-mean: Lambda'_i = mean_j (psi_i^T (e_j - shift))^2.
#[test]
fn sampled_noise_averages_what_was_sampled_not_the_distance_from_the_new_mean() {
    let k = 6;
    let policy = ijspeert(1, k);
    let build = |noise| {
        EigenLambdaConfig {
            beta_0: 1.0,
            clamp: [1e-9, 1e9],
            noise,
            step_size: None,
        }
        .build(&BuildContext::standalone().with_policy(&policy))
        .unwrap()
    };
    let (mut sampled, mut from_mean) = (build(Noise::Sampled), build(Noise::FromMean));
    let sigma0 = sampled.covariance().clone();
    let psi = sigma0.psi(0).unwrap().clone();
    let old_mean = DVector::from_fn(k, |i, _| (i as f64).cos());
    let shift = DVector::from_fn(k, |i, _| 0.3 * i as f64 - 0.5);
    let new_mean = &old_mean + &shift;
    let es: Vec<DVector<f64>> = (0..4)
        .map(|j| DVector::from_fn(k, |i, _| ((i * 5 + j * 3) as f64).sin()))
        .collect();
    let rs: Vec<Rollout> = es
        .iter()
        .enumerate()
        .map(|(j, e)| {
            let mut r = rollout(j, &old_mean + e, Rewards::Linear(vec![0.5; 3]), &sigma0);
            r.exploration = e.clone();
            r
        })
        .collect();
    let refs: Vec<&Rollout> = rs.iter().collect();
    let ctx = AdaptContext {
        theta: &new_mean,
        reused: &refs,
        rollouts_done: 4,
        next_theta: &new_mean,
        generation: &[],
    };
    sampled.adapt(&ctx).unwrap();
    from_mean.adapt(&ctx).unwrap();
    for i in 0..k {
        let v = psi.column(i);
        let want_s = es.iter().map(|e| v.dot(e).powi(2)).sum::<f64>() / 4.0;
        let want_m = es.iter().map(|e| v.dot(&(e - &shift)).powi(2)).sum::<f64>() / 4.0;
        let (got_s, got_m) = (
            sampled.covariance().lambda()[i],
            from_mean.covariance().lambda()[i],
        );
        assert!(
            (got_s - want_s).abs() <= 1e-12 * want_s,
            "sampled {i}: {got_s} vs {want_s}"
        );
        assert!(
            (got_m - want_m).abs() <= 1e-12 * want_m,
            "from-mean {i}: {got_m} vs {want_m}"
        );
    }
    assert_ne!(
        sampled.covariance().lambda(),
        from_mean.covariance().lambda()
    );
}

#[test]
fn success_rule_scales_sigma_by_gain_to_the_fourth_or_one_over_gain_against_the_weighted_average() {
    let path = experiment("fig3/correlated-constant.toml");
    let policy = config_table::<Box<dyn PolicyConfig>>(&path, "policy")
        .build(&BuildContext::standalone())
        .unwrap();
    let cfg = EigenLambdaConfig {
        beta_0: 1.0,
        clamp: [1e-6, 1e6],
        noise: Noise::Sampled,
        step_size: Some(StepSize::SuccessRule { gain: 1.5 }),
    };
    let mut explorer = cfg
        .build(&BuildContext::standalone().with_policy(policy.as_ref()))
        .unwrap();
    let sigma0 = explorer.covariance().clone();
    let n = sigma0.n_params();
    let steps = policy.steps();
    // Every rollout's sampled exploration has eigen-coordinates
    // c_i = sqrt(lambda_i), so Eq. (8) alone gives back Lambda exactly.
    let e = DVector::from_iterator(n, sigma0.lambda().iter().map(|l| l.sqrt()));
    let e = {
        let mut out = DVector::zeros(n);
        let psi = sigma0.psi(0).unwrap();
        out.rows_mut(0, n).copy_from(&(psi * &e));
        out
    };
    let theta = DVector::zeros(n);
    let make = |j: usize, ret: f64| {
        let mut r = Rollout::new(
            j,
            e.clone(),
            true,
            Outcome::new(Rewards::Linear(vec![ret; steps])),
            steps,
            sigma0.clone(),
        )
        .unwrap();
        r.exploration = e.clone();
        r
    };
    // Newest (index 1) best: success, x 1.5^4.
    let (a, b) = (make(0, 0.1), make(1, 0.2));
    explorer
        .adapt(&AdaptContext {
            theta: &theta,
            reused: &[&b, &a],
            rollouts_done: 2,
            next_theta: &theta,
            generation: &[],
        })
        .unwrap();
    let ratio = explorer.covariance().lambda()[3] / sigma0.lambda()[3];
    assert!((ratio - 1.5f64.powi(4)).abs() < 1e-9, "{ratio}");
    // Newest (index 2) not the best: / 1.5, and the shape is measured in
    // units of the factor each rollout was sampled with.
    let c = make(2, 0.05);
    explorer
        .adapt(&AdaptContext {
            theta: &theta,
            reused: &[&b, &a, &c],
            rollouts_done: 3,
            next_theta: &theta,
            generation: &[],
        })
        .unwrap();
    let ratio2 = explorer.covariance().lambda()[3] / sigma0.lambda()[3];
    // Shape: (w_b c^2/s_b + w_a c^2/s_a + w_c c^2/s_c)/sum w, with s_a = s_b = 1
    // (sampled before the first update) and s_c = 1.5^4; scale 1.5^4 / 1.5.
    let (wa, wb, wc) = (0.5, 1.0, 0.25);
    let shape = (wa + wb + wc / 1.5f64.powi(4)) / (wa + wb + wc);
    let want = shape * 1.5f64.powi(3);
    assert!((ratio2 - want).abs() < 1e-9 * want, "{ratio2} vs {want}");
    // Newest (index 3) second best, above the reward-weighted average of the
    // reused returns sum R^2 / sum R = 0.0886 / 0.54 = 0.164: a success
    // (x 1.5^4), though it is not the best one.
    let d = make(3, 0.19);
    explorer
        .adapt(&AdaptContext {
            theta: &theta,
            reused: &[&b, &d, &a, &c],
            rollouts_done: 4,
            next_theta: &theta,
            generation: &[],
        })
        .unwrap();
    let ratio3 = explorer.covariance().lambda()[3] / sigma0.lambda()[3];
    let wd = 0.95;
    let shape = (wa + wb + wc / 1.5f64.powi(4) + wd / 1.5f64.powi(3)) / (wa + wb + wc + wd);
    let want = shape * 1.5f64.powi(7);
    assert!((ratio3 - want).abs() < 1e-9 * want, "{ratio3} vs {want}");
    // Newest (index 4) below that average (0.12 < 0.156): / 1.5.
    let e5 = make(4, 0.12);
    explorer
        .adapt(&AdaptContext {
            theta: &theta,
            reused: &[&b, &d, &e5, &a, &c],
            rollouts_done: 5,
            next_theta: &theta,
            generation: &[],
        })
        .unwrap();
    let ratio4 = explorer.covariance().lambda()[3] / sigma0.lambda()[3];
    let we = 0.6;
    let shape = (wa + wb + wc / 1.5f64.powi(4) + wd / 1.5f64.powi(3) + we / 1.5f64.powi(7))
        / (wa + wb + wc + wd + we);
    let want = shape * 1.5f64.powi(6);
    assert!((ratio4 - want).abs() < 1e-9 * want, "{ratio4} vs {want}");
}
