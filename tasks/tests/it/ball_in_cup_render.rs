//! `ball_in_cup::render`: the shipped initial policies recorded as CSV time
//! series and, with the `render` feature, drawn as SVG and PNG.

use std::path::{Path, PathBuf};

use psearch_core::Experiment;
use psearch_tasks::ball_in_cup::render::{
    ball_in_cup_config, record_experiment, write_ball_in_cup_csv,
};

fn experiment(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../experiments")
        .join(path)
}

/// PSEARCH_RENDER_DIR=DIR keeps the files for a look.
fn out_dir(name: &str) -> PathBuf {
    let out = std::env::var_os("PSEARCH_RENDER_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            std::env::temp_dir().join(format!("psearch-render-{}-{name}", std::process::id()))
        });
    std::fs::create_dir_all(&out).unwrap();
    out
}

fn check_table(csv: &Path) {
    let table = std::fs::read_to_string(csv).unwrap();
    let mut lines = table.lines();
    assert_eq!(
        lines.next(),
        Some("t,commanded_x,commanded_z,cup_x,cup_z,ball_x,ball_z,string,events")
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 4001, "4 s at 1 kHz, both ends");
    assert!(
        rows.iter().any(|r| r.contains("rim-down@")),
        "the miss is marked"
    );
    assert!(rows.iter().all(|r| r.split(',').count() == 9));
}

#[test]
fn the_shipped_initial_policy_is_recorded_as_a_table() {
    let out = out_dir("table");
    let loaded =
        Experiment::load(&experiment("ball-in-cup/far.toml"), &[], &crate::registry()).unwrap();
    let r = record_experiment(&loaded, None).unwrap();
    assert!(
        (r.measurement.d_mm - 80.0).abs() < 0.5,
        "d = {}",
        r.measurement.d_mm
    );
    let csv = out.join("far.csv");
    write_ball_in_cup_csv(&r.recording, &csv).unwrap();
    check_table(&csv);
}

#[test]
fn the_task_table_is_read_with_its_overrides_and_other_tasks_are_refused() {
    let far = experiment("ball-in-cup/far.toml");
    let loaded =
        Experiment::load(&far, &["task.reward_alpha=0.02".into()], &crate::registry()).unwrap();
    let cfg = ball_in_cup_config(&loaded).unwrap();
    assert_eq!(cfg.reward_alpha, 0.02);
    let r = record_experiment(&loaded, None).unwrap();
    let m = &r.measurement;
    assert_eq!(m.log_reward, -0.02 * m.d_mm * m.d_mm);
    let fig3 = Experiment::load(
        &experiment("fig3/correlated-constant.toml"),
        &[],
        &crate::registry(),
    )
    .unwrap();
    let e = ball_in_cup_config(&fig3).unwrap_err().to_string();
    assert!(
        e.contains("render draws ball-in-cup rollouts") && e.contains("`trajectory-fit`"),
        "{e}"
    );
    let e = record_experiment(&fig3, None).unwrap_err().to_string();
    assert!(e.contains("trajectory-fit"), "{e}");
}

#[cfg(feature = "render")]
#[test]
fn renders_the_shipped_initial_policies() {
    use psearch_tasks::ball_in_cup::render::render_experiment;

    let out = out_dir("pictures");
    let loaded =
        Experiment::load(&experiment("ball-in-cup/far.toml"), &[], &crate::registry()).unwrap();
    let (svg, png, csv) = (
        out.join("far.svg"),
        out.join("far.png"),
        out.join("far.csv"),
    );
    let m = render_experiment(&loaded, None, &[&svg, &png], &csv).unwrap();
    assert!((m.d_mm - 80.0).abs() < 0.5, "d = {}", m.d_mm);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("t_c = ") && text.contains("<polygon"));
    let picture = std::fs::read(&png).unwrap();
    assert!(picture.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG file");
    assert!(
        picture.len() > 10_000,
        "an empty-looking PNG ({} bytes)",
        picture.len()
    );
    check_table(&csv);
    let loaded = Experiment::load(
        &experiment("ball-in-cup/short.toml"),
        &[],
        &crate::registry(),
    )
    .unwrap();
    let m = render_experiment(
        &loaded,
        None,
        &[&out.join("short.svg")],
        &out.join("short.csv"),
    )
    .unwrap();
    assert!((m.d_mm + 80.0).abs() < 0.5, "d = {}", m.d_mm);
    // A trajectory-fit experiment is refused by name.
    let fig3 = Experiment::load(
        &experiment("fig3/correlated-constant.toml"),
        &[],
        &crate::registry(),
    )
    .unwrap();
    let e = render_experiment(&fig3, None, &[&svg], &csv)
        .unwrap_err()
        .to_string();
    assert!(e.contains("trajectory-fit"), "{e}");
}
