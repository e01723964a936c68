//! Every updater runs with every explorer through config alone, and bad
//! values of the PI-squared components fail with errors naming the key.

use psearch::{BuildOptions, Experiment};

const UPDATERS: [&str; 4] = [
    r#"type = "power""#,
    r#"type = "pi2""#,
    "type = \"pi2\"\ncost = \"negated\"\nprojection = \"none\"",
    r#"type = "pi-bb""#,
];

const EXPLORERS: [&str; 5] = [
    "type = \"diagonal-constant\"\nvariance = 4000.0",
    "type = \"diagonal-adaptive\"\nvariance = 4000.0",
    "type = \"correlated\"\nbeta_0 = 3000.0\nschedule = { type = \"tanh\" }",
    "type = \"eigen-lambda\"\nbeta_0 = 2000.0",
    "type = \"pi-bb-covariance\"\nbeta_0 = 2000.0\nlearning_rate = 0.5",
];

fn config(updater: &str, explorer: &str, rollouts: usize) -> String {
    format!(
        r#"
rollouts = {rollouts}
reuse_policy = 10
reuse_exploration = 20
evaluate_final = true
[policy]
type = "ijspeert"
[updater]
{updater}
[task]
type = "trajectory-fit"
[explorer]
{explorer}
"#
    )
}

#[test]
fn every_updater_learns_with_every_explorer_from_config_alone() {
    for u in UPDATERS {
        for e in EXPLORERS {
            let l = Experiment::parse(
                &config(u, e, 150),
                &[],
                BuildOptions::default(),
                &crate::registry(),
            )
            .unwrap_or_else(|err| panic!("{u} / {e}: {err}"));
            let mut learner = l.experiment.build(&l.context).unwrap();
            let record = learner
                .run(&mut ())
                .unwrap_or_else(|err| panic!("{u} / {e}: {err}"));
            assert_eq!(record.returns.len(), 150);
            assert!(record.returns.iter().all(|r| r.is_finite()));
            // Rollout 0 is the initial mean (0.59180); the final mean,
            // after 148 updates, must be better than it (PoWER is the
            // slowest here: 0.62 to 0.73 at this budget, PI-squared 0.77 to 0.97).
            let last = *record.returns.last().unwrap();
            assert!(
                last > record.returns[0] + 0.02,
                "{u} / {e}: final return {last} vs initial {}",
                record.returns[0]
            );
        }
    }
}

fn build_err(updater: &str, explorer: &str) -> String {
    match Experiment::parse(
        &config(updater, explorer, 10),
        &[],
        BuildOptions::default(),
        &crate::registry(),
    ) {
        Err(e) => e.to_string(),
        Ok(l) => match l.experiment.build(&l.context) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("{updater} / {explorer}: expected an error"),
        },
    }
}

#[test]
fn bad_values_name_the_key() {
    let ok_explorer = EXPLORERS[0];
    for h in ["0.0", "-2.0", "nan", "inf"] {
        for u in ["pi2", "pi-bb"] {
            let e = build_err(&format!("type = \"{u}\"\nh = {h}"), ok_explorer);
            assert!(e.starts_with("updater.h:"), "{e}");
        }
        let e = build_err(UPDATERS[0], &format!("{}\nh = {h}", EXPLORERS[4]));
        assert!(e.starts_with("explorer.h:"), "{e}");
    }
    let e = build_err("type = \"pi2\"\ncost = \"log\"", ok_explorer);
    assert!(e.starts_with("updater.cost:") && e.contains("log"), "{e}");
    assert!(!e.contains("linker"), "not an unknown component type: {e}");
    let e = build_err("type = \"pi2\"\nprojection = \"sampled\"", ok_explorer);
    assert!(
        e.starts_with("updater.projection:") && e.contains("sampled"),
        "{e}"
    );
    let e = build_err("type = \"pi-bb\"\nprojection = \"none\"", ok_explorer);
    assert!(e.starts_with("updater.projection: unknown field"), "{e}");
    for rate in ["0.0", "1.5", "-0.1", "nan"] {
        let e = build_err(
            UPDATERS[0],
            &format!("type = \"pi-bb-covariance\"\nvariance = 1.0\nlearning_rate = {rate}"),
        );
        assert!(e.starts_with("explorer.learning_rate:"), "{e}");
    }
    let e = build_err(
        UPDATERS[0],
        "type = \"pi-bb-covariance\"\nvariance = 1.0\nclamp = [2.0, 1.0]",
    );
    assert!(e.starts_with("explorer.clamp:"), "{e}");
    let e = build_err(UPDATERS[0], "type = \"pi-bb-covariance\"");
    assert!(
        e.starts_with("explorer.variance:") && e.contains("beta_0"),
        "{e}"
    );
    let e = build_err(
        UPDATERS[0],
        "type = \"pi-bb-covariance\"\nvariance = 1.0\nbeta_0 = 1.0",
    );
    assert!(
        e.starts_with("explorer.variance:") && e.contains("not both"),
        "{e}"
    );
    let e = build_err(UPDATERS[0], "type = \"pi-bb-covariance\"\nvariance = -1.0");
    assert!(e.starts_with("explorer.variance:"), "{e}");
    let e = build_err(UPDATERS[0], "type = \"pi-bb-covariance\"\nbeta_0 = 0.0");
    assert!(e.starts_with("explorer.beta_0:"), "{e}");
}
