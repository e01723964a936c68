//! Every shipped config loads and builds; malformed configs fail with a
//! message that names the file, the table or key, and the reason.

use psearch::{BuildContext, LoopSettings};
use std::path::{Path, PathBuf};

use psearch::{BuildOptions, Experiment};
use psearch_test_support::workspace;

fn shipped_configs(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            shipped_configs(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_shipped_config_loads_and_builds() {
    let mut configs = Vec::new();
    shipped_configs(&workspace().join("experiments"), &mut configs);
    assert!(configs.len() >= 4, "found only {configs:?}");
    for c in &configs {
        let loaded = Experiment::load(c, &[], &crate::registry())
            .unwrap_or_else(|e| panic!("{}: {e}", c.display()));
        // Robot configs need a robot to connect to; build everything that can
        // be built offline (policy, explorer, updater) for those.
        let exp = &loaded.experiment;
        let policy = exp
            .build_policy(&loaded.context)
            .unwrap_or_else(|e| panic!("{}: {e}", c.display()));
        exp.explorer
            .build(
                &BuildContext::new(&loaded.context, &LoopSettings::DEFAULT)
                    .with_policy(policy.as_ref()),
            )
            .unwrap_or_else(|e| panic!("{}: {e}", c.display()));
        exp.updater
            .build(&BuildContext::new(&loaded.context, &LoopSettings::DEFAULT))
            .unwrap();
        exp.settings().unwrap();
    }
    assert!(
        configs
            .iter()
            .any(|c| c.ends_with("fig3/correlated-updating.toml"))
    );
}

const GOOD: &str = r#"
rollouts = 20
[policy]
type = "ijspeert"
[explorer]
type = "diagonal-adaptive"
variance = 4000.0
[updater]
type = "power"
[task]
type = "trajectory-fit"
"#;

fn parse_err(text: &str, overrides: &[&str]) -> String {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    match Experiment::parse(text, &o, BuildOptions::default(), &crate::registry()) {
        Err(e) => e.to_string(),
        Ok(l) => match l.experiment.build(&l.context) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("expected an error"),
        },
    }
}

#[test]
fn the_good_config_builds() {
    let l = Experiment::parse(GOOD, &[], BuildOptions::default(), &crate::registry()).unwrap();
    l.experiment.build(&l.context).unwrap();
}

#[test]
fn unknown_keys_name_the_table_and_the_key() {
    let e = parse_err(
        &GOOD.replace("variance = 4000.0", "variance = 4000.0\nvarience = 1.0"),
        &[],
    );
    assert!(e.starts_with("explorer.varience: unknown field"), "{e}");
    let e = parse_err(&format!("rollout_budget = 3\n{GOOD}"), &[]);
    assert!(e.contains("rollout_budget"), "{e}");
}

#[test]
fn wrong_types_and_unknown_components_are_named() {
    let e = parse_err(
        &GOOD.replace("variance = 4000.0", "variance = \"big\""),
        &[],
    );
    assert!(
        e.starts_with("explorer.variance:") && e.contains("string"),
        "{e}"
    );
    let e = parse_err(&GOOD.replace("\"power\"", "\"powr\""), &[]);
    assert!(e.contains("[updater]") && e.contains("powr"), "{e}");
    let e = parse_err(&GOOD.replace("[task]\ntype = \"trajectory-fit\"", ""), &[]);
    assert!(e.contains("[task]"), "{e}");
    let e = parse_err("rollouts = [", &[]);
    assert!(e.contains("line 1") || e.contains("TOML"), "{e}");
}

#[test]
fn invalid_values_name_the_dotted_key() {
    let e = parse_err(&GOOD.replace("4000.0", "-1.0"), &[]);
    assert!(e.starts_with("explorer.variance"), "{e}");
    let e = parse_err(GOOD, &["policy.kernels=0"]);
    assert!(e.starts_with("policy.kernels"), "{e}");
    let e = parse_err(GOOD, &["explorer.clamp=[10.0, 0.1]"]);
    assert!(e.starts_with("explorer.clamp"), "{e}");
    let e = parse_err(GOOD, &["rollouts=0"]);
    assert!(e.starts_with("rollouts"), "{e}");
    let e = parse_err(GOOD, &["policy.demonstration=\"no/such/demo.csv\""]);
    assert!(e.contains("no/such/demo.csv"), "{e}");
}

#[test]
fn overrides_are_validated_like_the_file() {
    let e = parse_err(GOOD, &["explorer.beta_0=500"]);
    assert!(e.starts_with("explorer.beta_0: unknown field"), "{e}");
    let e = parse_err(GOOD, &["nosuchtable.x=1"]);
    assert!(e.contains("nosuchtable"), "{e}");
    let l = Experiment::parse(
        GOOD,
        &["explorer.variance=10".into(), "seed=9".into()],
        BuildOptions::default(),
        &crate::registry(),
    )
    .unwrap();
    assert_eq!(l.experiment.seed, 9);
    assert!(
        l.resolved_toml().unwrap().contains("variance = 10"),
        "{}",
        l.resolved_toml().unwrap()
    );
}

#[test]
fn a_missing_file_is_named() {
    let e = Experiment::load(Path::new("/no/such/config.toml"), &[], &crate::registry())
        .unwrap_err()
        .to_string();
    assert!(e.contains("/no/such/config.toml"), "{e}");
}
