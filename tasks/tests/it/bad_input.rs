//! Bad input in the components (issue 12) through `Experiment::validate`,
//! what `psearch check` runs: every size is refused before anything is
//! allocated, in well under a second, with an error that names the key;
//! a demonstration that overflows names its file, line and value; the
//! diagonal explorers take exactly one of `variance` and `variances`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use psearch_core::{BuildOptions, Experiment};

const IJSPEERT: &str = "type = \"ijspeert\"\nkernels = 10\nstart = [0.0]\ngoal = [1.0]";
const DMP: &str =
    "type = \"dmp\"\nkernels = 10\nduration = 1.0\ndt = 0.01\nstart = [0.0]\ngoal = [1.0]";
const EXPLORER: &str = "type = \"correlated\"\nbeta_0 = 3000.0";

fn config(policy: &str, explorer: &str) -> String {
    format!(
        "seed = 0\nrollouts = 20\n\n[policy]\n{policy}\n\n[explorer]\n{explorer}\n\n\
         [updater]\ntype = \"power\"\n\n[task]\ntype = \"trajectory-fit\"\n"
    )
}

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("psearch-bad-input-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `check`'s answer for this config (deserialization and validation), and
/// how long it took.
fn check_in(text: &str, base_dir: PathBuf) -> (Result<(), String>, Duration) {
    let options = BuildOptions {
        base_dir,
        ..Default::default()
    };
    let start = Instant::now();
    let result = Experiment::parse(text, &[], options.clone(), &crate::registry())
        .and_then(|l| l.experiment.validate(&options))
        .map_err(|e| e.to_string());
    (result, start.elapsed())
}

fn check(text: &str) -> Result<(), String> {
    check_in(text, std::env::temp_dir()).0
}

/// The error `check` gives, in well under a second.
fn refused_quickly(text: &str) -> String {
    let (result, took) = check_in(text, std::env::temp_dir());
    let e = result.expect_err("the config must be refused");
    assert!(took < Duration::from_millis(500), "took {took:?}: {e}");
    e
}

#[test]
fn step_counts_are_refused_before_they_wrap_or_allocate() {
    for (policy, key) in [
        (format!("{IJSPEERT}\ndt = 1e-300"), "policy.dt: "),
        (format!("{IJSPEERT}\ndt = 1e-9"), "policy.dt: "),
        (format!("{IJSPEERT}\nduration = 1e9"), "policy.dt: "),
        (DMP.replace("dt = 0.01", "dt = 1e-300"), "policy.dt: "),
        (DMP.replace("dt = 0.01", "dt = 1e-12"), "policy.dt: "),
        (
            DMP.replace("duration = 1.0", "duration = 1e9"),
            "policy.dt: ",
        ),
        // Without a dt, the DMP's default 0.01 s.
        (
            DMP.replace("duration = 1.0", "duration = 1e9")
                .replace("dt = 0.01\n", ""),
            "policy.dt: ",
        ),
    ] {
        let e = refused_quickly(&config(&policy, EXPLORER));
        assert!(
            e.starts_with(key) && e.contains("duration / dt") && e.contains("limit"),
            "{policy}: {e}"
        );
    }
}

#[test]
fn kernel_counts_are_refused_before_any_basis_is_built() {
    for policy in [IJSPEERT, DMP] {
        for k in [1_000_000, 3000] {
            let p = policy.replace("kernels = 10", &format!("kernels = {k}"));
            let e = refused_quickly(&config(&p, EXPLORER));
            assert!(
                e.starts_with(&format!("policy.kernels: {k} is over")),
                "{p}: {e}"
            );
        }
    }
    // Within MAX_KERNELS but a basis of 1000 kernels x 1e5 samples (0.8 GB).
    let p = format!(
        "{}\ndt = 1e-5",
        IJSPEERT.replace("kernels = 10", "kernels = 1000")
    );
    let e = refused_quickly(&config(&p, EXPLORER));
    assert!(e.starts_with("policy.kernels: ") && e.contains("GB"), "{e}");
}

#[test]
fn dimension_counts_are_refused() {
    let zeros = vec!["0.0"; 1001].join(",");
    let p = IJSPEERT.replace(
        "start = [0.0]\ngoal = [1.0]",
        &format!("start = [{zeros}]\ngoal = [{zeros}]"),
    );
    let e = refused_quickly(&config(&p, EXPLORER));
    assert!(e.starts_with("policy.start: 1001 is over"), "{e}");
    let p = DMP.replace(
        "start = [0.0]\ngoal = [1.0]",
        &format!("start = [{zeros}]\ngoal = [{zeros}]"),
    );
    let e = refused_quickly(&config(&p, EXPLORER));
    assert!(e.starts_with("policy.start: 1001 is over"), "{e}");
    let e = refused_quickly(&config(
        &IJSPEERT.replace("start = [0.0]", "start = []"),
        EXPLORER,
    ));
    assert!(e.starts_with("policy.start: must be at least 1"), "{e}");
}

/// A demonstration of 21 samples of a smooth reach, with line `bad` (from
/// 1, the header is line 1) replaced.
fn demonstration(name: &str, bad: Option<(usize, &str)>) -> PathBuf {
    let dir = folder(name);
    let mut csv = String::from("t,x\n");
    for i in 0..21 {
        let t = i as f64 * 0.05;
        match bad {
            Some((line, text)) if line == i + 2 => csv += &format!("{text}\n"),
            _ => csv += &format!("{t},{}\n", t * t),
        }
    }
    std::fs::write(dir.join("demo.csv"), csv).unwrap();
    dir
}

#[test]
fn a_demonstration_that_overflows_names_its_file_line_and_value() {
    for policy in [
        "type = \"ijspeert\"\nkernels = 10\ndemonstration = \"demo.csv\"",
        "type = \"dmp\"\nkernels = 10\ndemonstration = \"demo.csv\"",
    ] {
        let text = config(policy, EXPLORER);
        let ok = demonstration("ok", None);
        assert_eq!(check_in(&text, ok).0, Ok(()));
        // A huge position: its derivatives overflow.
        let dir = demonstration("huge", Some((7, "0.25,1e308")));
        let e = check_in(&text, dir.clone()).0.unwrap_err();
        let file = dir.join("demo.csv").display().to_string();
        assert!(
            e.contains(&file) && e.contains("line 7") && e.contains("1e308"),
            "{policy}: {e}"
        );
        assert!(
            !e.contains("normal equations has a non-finite entry"),
            "{e}"
        );
        // Non-finite values.
        for (line, bad) in [(5, "0.15,inf"), (5, "0.15,NaN"), (5, "0.15,-inf")] {
            let dir = demonstration("inf", Some((line, bad)));
            let e = check_in(&text, dir.clone()).0.unwrap_err();
            let file = dir.join("demo.csv").display().to_string();
            assert!(e.contains(&file) && e.contains("line 5"), "{bad}: {e}");
        }
    }
}

#[test]
fn times_that_overflow_when_rebased_are_named() {
    let dir = folder("times");
    std::fs::write(dir.join("demo.csv"), "t,x\n-1e308,0\n0,0.5\n1e308,1\n").unwrap();
    let text = config(
        "type = \"dmp\"\nkernels = 10\ndemonstration = \"demo.csv\"",
        EXPLORER,
    );
    let e = check_in(&text, dir.clone()).0.unwrap_err();
    assert!(
        e.contains(&dir.join("demo.csv").display().to_string()) && e.contains("line 4"),
        "{e}"
    );
}

#[test]
fn a_beta_0_whose_variance_overflows_names_beta_0() {
    for ty in ["correlated", "eigen-lambda"] {
        let e = check(&config(DMP, &format!("type = \"{ty}\"\nbeta_0 = 1e308"))).unwrap_err();
        assert!(
            e.starts_with("explorer.beta_0: 1e308 / ") && e.contains("not a finite variance"),
            "{e}"
        );
    }
}

const DIAGONALS: [&str; 2] = ["diagonal-constant", "diagonal-adaptive"];

#[test]
fn diagonal_explorers_take_variances_alone() {
    // 10 kernels x 1 dimension.
    let variances = (1..=10)
        .map(|i| format!("{i}.0"))
        .collect::<Vec<_>>()
        .join(", ");
    for ty in DIAGONALS {
        let explorer = format!("type = \"{ty}\"\nvariances = [{variances}]");
        assert_eq!(check(&config(IJSPEERT, &explorer)), Ok(()), "{ty}");
        let explorer = format!("type = \"{ty}\"\nvariance = 2.0");
        assert_eq!(check(&config(IJSPEERT, &explorer)), Ok(()), "{ty}");
    }
}

#[test]
fn diagonal_explorers_take_exactly_one_of_variance_and_variances() {
    let good = (1..=10)
        .map(|i| format!("{i}.0"))
        .collect::<Vec<_>>()
        .join(", ");
    for ty in DIAGONALS {
        let explorer = format!("type = \"{ty}\"\nvariance = -1.0\nvariances = [{good}]");
        let e = check(&config(IJSPEERT, &explorer)).unwrap_err();
        assert!(
            e.starts_with("explorer.variance: ") && e.contains("not both"),
            "{e}"
        );
        let explorer = format!("type = \"{ty}\"\nvariance = 1.0\nvariances = [{good}]");
        let e = check(&config(IJSPEERT, &explorer)).unwrap_err();
        assert!(
            e.starts_with("explorer.variance: ") && e.contains("not both"),
            "{e}"
        );
        let e = check(&config(IJSPEERT, &format!("type = \"{ty}\""))).unwrap_err();
        assert!(e.starts_with("explorer.variance: missing"), "{e}");
        let e = check(&config(
            IJSPEERT,
            &format!("type = \"{ty}\"\nvariance = -1.0"),
        ))
        .unwrap_err();
        assert!(
            e.starts_with("explorer.variance: must be a positive"),
            "{e}"
        );
        for bad in ["-4.0", "0.0", "nan", "inf"] {
            let v = good.replace("4.0", bad);
            let explorer = format!("type = \"{ty}\"\nvariances = [{v}]");
            let e = check(&config(IJSPEERT, &explorer)).unwrap_err();
            assert!(
                e.starts_with("explorer.variances[3]: must be a positive finite number"),
                "{bad}: {e}"
            );
        }
        let explorer = format!("type = \"{ty}\"\nvariances = [1.0, 2.0]");
        let e = check(&config(IJSPEERT, &explorer)).unwrap_err();
        assert!(
            e.starts_with("explorer.variances: must have 10 entries"),
            "{e}"
        );
    }
}

#[test]
fn a_correlated_sigma_too_large_to_hold_is_refused_before_it_is_built() {
    let starts = vec!["0.0"; 200].join(",");
    let p = IJSPEERT.replace("kernels = 10", "kernels = 1000").replace(
        "start = [0.0]\ngoal = [1.0]",
        &format!("start = [{starts}]\ngoal = [{starts}]"),
    );
    for explorer in [
        EXPLORER,
        "type = \"eigen-lambda\"",
        "type = \"pi-bb-covariance\"\nvariance = 1.0",
    ] {
        let text = config(&p, explorer).replace("rollouts = 20", "rollouts = 2");
        let e = refused_quickly(&text);
        assert!(
            e.contains("policy.kernels") && e.contains("limit"),
            "{explorer}: {e}"
        );
    }
    // A diagonal Sigma of the same size holds no blocks.
    let text = config(&p, "type = \"diagonal-constant\"\nvariance = 1.0")
        .replace("rollouts = 20", "rollouts = 2");
    assert_eq!(check(&text), Ok(()));
}

/// A policy table of random sizes: log-uniform dt and duration, kernel and
/// dimension counts across their limits, with or without a dt.
fn random_policy() -> impl proptest::strategy::Strategy<Value = String> {
    use proptest::prelude::*;
    (
        any::<bool>(),
        -300.0f64..1.0,
        -3.0f64..10.0,
        prop_oneof![0usize..40, 990usize..1010, Just(3000), Just(1_000_000)],
        prop_oneof![0usize..4, 999usize..1002],
        any::<bool>(),
    )
        .prop_map(|(dmp, log_dt, log_duration, kernels, dims, with_dt)| {
            let dt = 10f64.powf(log_dt);
            let duration = 10f64.powf(log_duration);
            let start = vec!["0.0"; dims].join(",");
            let goal = vec!["1.0"; dims].join(",");
            let ty = if dmp { "dmp" } else { "ijspeert" };
            let dt = if with_dt || !dmp {
                format!("dt = {dt:e}\n")
            } else {
                String::new()
            };
            format!(
                "type = \"{ty}\"\nkernels = {kernels}\nduration = {duration:e}\n{dt}start = [{start}]\ngoal = [{goal}]"
            )
        })
}

fn random_explorer() -> impl proptest::strategy::Strategy<Value = String> {
    use proptest::prelude::*;
    let value = prop_oneof![
        Just("1.0".to_string()),
        Just("-1.0".to_string()),
        Just("0.0".to_string()),
        Just("nan".to_string()),
        Just("1e308".to_string()),
    ];
    (
        prop_oneof![
            Just("diagonal-constant"),
            Just("diagonal-adaptive"),
            Just("correlated"),
            Just("eigen-lambda")
        ],
        proptest::option::of(value.clone()),
        proptest::option::of(proptest::collection::vec(value, 0..12)),
    )
        .prop_map(|(ty, variance, variances)| {
            let mut t = format!("type = \"{ty}\"\n");
            match ty {
                "correlated" | "eigen-lambda" => {
                    t += &format!("beta_0 = {}\n", variance.unwrap_or("1.0".into()))
                }
                _ => {
                    if let Some(v) = variance {
                        t += &format!("variance = {v}\n");
                    }
                    if let Some(v) = variances {
                        t += &format!("variances = [{}]\n", v.join(", "));
                    }
                }
            }
            t
        })
}

proptest::proptest! {
    #![proptest_config(psearch_test_support::proptest_config(48))]
    /// Random sizes and explorer keys: `check` never panics and every
    /// error names a key; the small
    /// configs it accepts run a few rollouts without a panic.
    #[test]
    fn random_sizes_are_checked_and_named(policy in random_policy(), explorer in random_explorer()) {
        let text = config(&policy, &explorer).replace("rollouts = 20", "rollouts = 3");
        let (result, took) = check_in(&text, std::env::temp_dir());
        match result {
            Err(e) => {
                // No time bound here: a valid 1000-kernel policy takes
                // seconds to build before a later key is refused (the
                // refusals of sizes are timed in the tests above).
                let _ = took;
                let key = e.split(':').next().unwrap_or("");
                // A dotted key (`policy.dt`, `explorer.variances[3]`,
                // `rollouts`), or the policy key a limit message names.
                let is_key = !key.is_empty()
                    && key
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_.[]".contains(c));
                proptest::prop_assert!(
                    is_key || e.contains("policy.kernels"),
                    "no key named: {}",
                    &e[..e.len().min(300)]
                );
            }
            Ok(()) => {
                let options = BuildOptions::default();
                let loaded = Experiment::parse(&text, &[], options.clone(), &crate::registry()).unwrap();
                // A short run of the small ones (a large valid config may
                // take gigabytes, within psearch's limits, to run).
                let p = loaded.experiment.build_policy(&options).unwrap();
                if p.n_params() > 10_000 || p.steps() * p.dims() > 100_000 {
                    return Ok(());
                }
                let mut learner = loaded.experiment.build(&options).unwrap();
                for _ in 0..3 {
                    if learner.step().is_err() {
                        break;
                    }
                }
            }
        }
    }
}
