//! Every shipped ball-in-cup config loads, builds and starts where it says:
//! the initial policies miss by +80 mm (far) and -80 mm (short).

use std::path::{Path, PathBuf};

use psearch_core::Experiment;

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments")
}

fn configs() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in ["fig7", "ball-in-cup"] {
        for e in std::fs::read_dir(experiments().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// d of the initial mean (rollout 0), with optional overrides.
fn initial_d(path: &Path, sets: &[String]) -> (f64, bool) {
    let loaded = Experiment::load(path, sets, &crate::registry()).unwrap();
    let mut learner = loaded.experiment.build(&loaded.context).unwrap();
    let r = learner.step().unwrap();
    assert!(
        !r.explored,
        "{}: rollout 0 must be the initial mean",
        path.display()
    );
    (
        r.measurement["d_mm"].as_f64().unwrap(),
        r.success == Some(true),
    )
}

#[test]
fn shipped_initial_policies_miss_by_80_mm() {
    let all = configs();
    assert_eq!(all.len(), 6, "{all:?}");
    for path in &all {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let target = if name.ends_with("far") { 80.0 } else { -80.0 };
        // The fig7 runs explore from rollout 0; evaluate their initial mean.
        let (d, caught) = initial_d(path, &["evaluate_initial=true".into()]);
        assert!((d - target).abs() < 0.5, "{name}: d = {d} mm");
        assert!(!caught, "{name}");
    }
}

#[test]
fn the_initial_miss_does_not_depend_on_the_time_step() {
    let far = experiments().join("ball-in-cup/far.toml");
    let (a, _) = initial_d(&far, &[]);
    let (b, _) = initial_d(&far, &["task.time_step=0.0005".into()]);
    assert!((a - b).abs() < 1e-3, "d {a} vs {b} mm");
}

#[test]
fn fig7_configs_follow_the_protocol() {
    for path in configs()
        .iter()
        .filter(|p| p.parent().is_some_and(|d| d.ends_with("fig7")))
    {
        let loaded = Experiment::load(path, &[], &crate::registry()).unwrap();
        let e = &loaded.experiment;
        assert_eq!(
            (e.rollouts, e.reuse_policy, e.reuse_exploration),
            (200, 10, 20),
            "{}",
            path.display()
        );
        assert_eq!(e.stop_after_successes, Some(5));
        assert!(
            !e.evaluate_initial,
            "eigen-Lambda must not adapt from an unexplored rollout 0"
        );
        let t = &loaded.table;
        assert_eq!(t["updater"]["type"].as_str(), Some("power"));
        assert_eq!(t["policy"]["kernels"].as_integer(), Some(17));
        assert_eq!(t["policy"]["weights"].as_array().map(Vec::len), Some(34));
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let explorer = t["explorer"]["type"].as_str().unwrap();
        if name.starts_with("eigen-lambda") {
            assert_eq!(explorer, "eigen-lambda");
        } else {
            assert_eq!(explorer, "correlated");
            let s = &t["explorer"]["schedule"];
            assert_eq!(
                (
                    s["type"].as_str(),
                    s["center"].as_float(),
                    s["width"].as_float()
                ),
                (Some("tanh"), Some(60.0), Some(30.0))
            );
        }
        // The same initial policy as experiments/ball-in-cup/{far,short}.toml.
        let which = if name.ends_with("far") {
            "far"
        } else {
            "short"
        };
        let own = Experiment::load(
            &experiments().join(format!("ball-in-cup/{which}.toml")),
            &[],
            &crate::registry(),
        )
        .unwrap();
        assert_eq!(
            t["policy"]["weights"], own.table["policy"]["weights"],
            "{name}"
        );
    }
}
