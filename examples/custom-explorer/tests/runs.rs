//! CI builds and runs the example: the binary loads its TOML, where the
//! crate's own `one-fifth` explorer sits beside psearch's components, and
//! learns.

use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_custom-explorer"))
        .args(args)
        .output()
        .expect("the example binary runs")
}

#[test]
fn the_example_runs_its_own_explorer_from_toml_and_learns() {
    let out = run(&["--set", "rollouts=300"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // "one-fifth: initial return 0.59180, final return 0.9xxxx after 300 rollouts"
    let number = |key: &str| -> f64 {
        let rest = &stdout[stdout.find(key).unwrap_or_else(|| panic!("{stdout}")) + key.len()..];
        rest.trim_start()
            .split([',', ' '])
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(stdout.contains("after 300 rollouts"), "{stdout}");
    let (initial, last) = (number("initial return"), number("final return"));
    assert!((initial - 0.59180).abs() < 5e-6, "{stdout}");
    assert!(last > 0.9, "{stdout}");
}

#[test]
fn the_example_reports_bad_values_by_key() {
    let out = run(&["--set", "explorer.gain=0.5"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("explorer.gain"), "{stderr}");
}
