//! The registry: what `psearch list` prints and what an unknown `type` says.

use std::process::Command;

use psearch::registry::Kind;

/// Every component type the README's table names, by table.
const SHIPPED: [(Kind, &[&str]); 4] = [
    (Kind::Policy, &["ijspeert", "dmp"]),
    (
        Kind::Explorer,
        &[
            "diagonal-constant",
            "diagonal-adaptive",
            "correlated",
            "eigen-lambda",
            "pi-bb-covariance",
            "cma-es",
        ],
    ),
    (Kind::Updater, &["power", "pi2", "pi-bb", "cma-es"]),
    (
        Kind::Task,
        &["trajectory-fit", "ball-in-cup", "external", "iiwa"],
    ),
];

#[test]
fn the_registry_holds_every_shipped_type_and_each_example_parses() {
    let registry = psearch::registry();
    for (kind, names) in SHIPPED {
        let mut registered: Vec<&str> = registry.of_kind(kind).map(|e| e.name).collect();
        let mut names = names.to_vec();
        registered.sort_unstable();
        names.sort_unstable();
        assert_eq!(registered, names, "{kind}");
    }
    for e in registry.entries() {
        let keys = e.defaults().unwrap();
        // The example is what `psearch list` writes back; it must also load
        // through typetag, which is what a config's table goes through.
        let mut table: toml::Table = toml::from_str(e.example).unwrap();
        table.insert("type".into(), e.name.into());
        let value = toml::Value::Table(table);
        let loaded = match e.kind {
            Kind::Policy => value.try_into::<Box<dyn psearch::PolicyConfig>>().map(drop),
            Kind::Explorer => value
                .try_into::<Box<dyn psearch::ExplorerConfig>>()
                .map(drop),
            Kind::Updater => value
                .try_into::<Box<dyn psearch::UpdaterConfig>>()
                .map(drop),
            Kind::Task => value.try_into::<Box<dyn psearch::TaskConfig>>().map(drop),
        };
        assert!(
            loaded.is_ok(),
            "{} {}: {loaded:?} ({keys:?})",
            e.kind,
            e.name
        );
    }
}

#[test]
fn psearch_list_prints_every_type_with_its_keys_and_defaults() {
    let out = Command::new(env!("CARGO_BIN_EXE_psearch"))
        .arg("list")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for (kind, names) in SHIPPED {
        let section = text
            .split(&format!("[{kind}]\n"))
            .nth(1)
            .unwrap_or_else(|| panic!("no [{kind}] section in\n{text}"));
        let section = section.split("\n[").next().unwrap();
        for name in names {
            assert!(
                section
                    .lines()
                    .any(|l| l.trim_start().starts_with(&format!("{name} "))),
                "{kind} {name} missing from\n{section}"
            );
        }
    }
    // Defaults come from the config types themselves (PoWER's kappa = 1,
    // eigen-Lambda's clamp, ball-in-cup's paper alpha).
    assert!(text.contains("prior_weight = 1.0"), "{text}");
    assert!(text.contains("reward_alpha = 0.01"), "{text}");
}

#[test]
fn an_unknown_type_lists_the_registered_ones_and_the_closest() {
    let path = psearch_test_support::experiment("fig3/correlated-updating.toml");
    let e = psearch::Experiment::load(
        &path,
        &["explorer.type=\"eigen-lambd\"".into()],
        &crate::registry(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("[explorer]: unknown type `eigen-lambd`"), "{e}");
    assert!(e.contains("did you mean `eigen-lambda`?"), "{e}");
    assert!(
        e.contains("`diagonal-constant`, `diagonal-adaptive`"),
        "{e}"
    );
    // A type nothing resembles gets the list but no guess.
    let e = psearch::Experiment::load(
        &path,
        &["updater.type=\"zzzzzzzz\"".into()],
        &crate::registry(),
    )
    .unwrap_err()
    .to_string();
    assert!(!e.contains("did you mean"), "{e}");
    for name in ["power", "pi2", "pi-bb", "cma-es"] {
        assert!(e.contains(&format!("`{name}`")), "{e}");
    }
}

#[test]
fn a_type_left_out_of_the_registry_is_refused_even_though_typetag_knows_it() {
    let path = psearch_test_support::experiment("fig3/correlated-updating.toml");
    let only_policies = psearch::Registry::new().with(psearch::policies::register);
    let e = psearch::Experiment::load(&path, &[], &only_policies)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no explorer type is registered"), "{e}");
}
