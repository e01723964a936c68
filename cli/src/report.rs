//! `psearch report DIR` and `psearch render --animate`: what a run or a
//! sweep wrote, as one self-contained HTML page (inline SVG plots, inline
//! script and data; nothing loaded from anywhere else).
//!
//! A run's page: the learning curve with each rollout's success marked,
//! the summary (returns, successes, stop, limit hits, peak commanded speed
//! and acceleration of the initial and final mean), the config and, for a
//! simulated ball-in-cup run, the first rollout and the final mean side by
//! side as animations, re-simulated from the journal's theta; for a
//! trajectory-fit run, the target and the mean's trajectory at a few
//! rollouts. A robot's rollouts are never re-executed: other tasks get a
//! note instead of animations. A sweep's page: every config's mean curve
//! with its band, summary.csv as a table, and for a grid sweep the success
//! rate (or final return) against the grid value.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use psearch_core::files::{RunSummary, write_atomic};
use psearch_core::journal::{self, Record};
use psearch_core::nalgebra::DVector;
use psearch_core::report::{RecordedTheta, ReportSection, RunView, SectionBody};
use psearch_core::{BuildOptions, Error, Experiment, LoadedExperiment, Registry, Result};
use psearch_tasks::ball_in_cup::Measurement;
use psearch_tasks::ball_in_cup::render::animation::{Animation, escape_html};
use psearch_tasks::ball_in_cup::render::{
    GifOptions, record_experiment, render_ball_in_cup, render_gif, verdict, write_ball_in_cup_csv,
};

use crate::plot::{Series, grid_lines_svg, learning_curves_svg};
use crate::stats::{Spread, spread};

/// `psearch render`: DIR/rollout.svg, .png and .csv of `theta` (the
/// initial mean by default), and with `animate` DIR/rollout.gif and
/// DIR/rollout.html. `label` names the rollout in the page.
pub fn render_files(
    loaded: &LoadedExperiment,
    theta: Option<&DVector<f64>>,
    out: &Path,
    label: &str,
    animate: bool,
) -> Result<Measurement> {
    let r = record_experiment(loaded, theta)?;
    let title = format!("{}: {}", loaded.name(), verdict(&r.measurement));
    for ext in ["svg", "png"] {
        render_ball_in_cup(
            &r.recording,
            &r.measurement,
            r.task.params(),
            &title,
            &out.join(format!("rollout.{ext}")),
        )?;
    }
    write_ball_in_cup_csv(&r.recording, &out.join("rollout.csv"))?;
    if animate {
        render_gif(
            &r.recording,
            &r.measurement,
            r.task.params(),
            &loaded.name(),
            &out.join("rollout.gif"),
            GifOptions::default(),
        )?;
        let a = Animation::new(label, &r.recording, &r.measurement, r.task.params());
        let page = psearch_tasks::ball_in_cup::render::animation_page(
            &format!("{}: {label}", loaded.name()),
            &[a],
        );
        write_atomic(&out.join("rollout.html"), page)?;
    }
    Ok(r.measurement)
}

/// A page being written: sections of HTML.
#[derive(Default)]
struct Page {
    title: String,
    body: String,
    /// CSS and scripts the sections asked for, each once.
    styles: Vec<String>,
    scripts: Vec<String>,
}

impl Page {
    fn section(&mut self, heading: &str, html: &str) {
        let _ = write!(self.body, "<h2>{}</h2>\n{html}\n", escape_html(heading));
    }

    /// A task's own section (its HTML, or its lines plotted here).
    fn task_section(&mut self, section: ReportSection) -> Result<()> {
        let html = match section.body {
            SectionBody::Html(html) => html,
            SectionBody::Lines {
                intro_html,
                x_label,
                y_label,
                lines,
            } => format!(
                "{intro_html}{}",
                inline_svg(&grid_lines_svg(&x_label, &y_label, &lines)?)
            ),
        };
        self.section(&section.heading, &html);
        for (wanted, have) in [
            (section.style, &mut self.styles),
            (section.script, &mut self.scripts),
        ] {
            if let Some(text) = wanted
                && !have.contains(&text)
            {
                have.push(text);
            }
        }
        Ok(())
    }

    fn finish(self) -> String {
        let scripts: String = self
            .scripts
            .iter()
            .map(|s| format!("<script>\n{s}</script>\n"))
            .collect();
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{t}</title>\n<style>\n{}{REPORT_CSS}</style>\n</head>\n<body>\n<h1>{t}</h1>\n{}{scripts}</body>\n</html>\n",
            self.styles.concat(),
            self.body,
            t = escape_html(&self.title),
        )
    }
}

const REPORT_CSS: &str = "table { border-collapse: collapse; font-size: 0.9em; }\ntd, th { border: 1px solid #ddd; padding: 0.2em 0.6em; text-align: left; }\nth { background: #f4f4f4; }\npre { background: #f8f8f8; padding: 0.8em; overflow: auto; font-size: 0.85em; }\n.note { color: #555; font-style: italic; }\n.plot svg { max-width: 100%; height: auto; }\n";

/// An inline SVG from plotters, without its XML declaration (if any).
fn inline_svg(svg: &str) -> String {
    let s = svg.trim_start();
    let s = match s.strip_prefix("<?xml") {
        Some(rest) => rest.split_once("?>").map_or(rest, |(_, r)| r),
        None => s,
    };
    format!("<div class=\"plot\">{}</div>", s.trim())
}

fn table(rows: &[(String, String)]) -> String {
    let mut t = String::from("<table>\n");
    for (k, v) in rows {
        let _ = writeln!(
            t,
            "<tr><th>{}</th><td>{}</td></tr>",
            escape_html(k),
            escape_html(v)
        );
    }
    t + "</table>"
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".into(), |x| format!("{x:.digits$}"))
}

/// Writes the report of the run or sweep folder `dir` to `path`; returns
/// notes on what it left out and why.
pub fn write_report(dir: &Path, path: &Path, registry: &Registry) -> Result<Vec<String>> {
    let (page, notes) = if dir.join(journal::FILE).is_file() {
        run_report(dir, registry)?
    } else if dir.join("summary.csv").is_file() {
        sweep_report(dir)?
    } else {
        return Err(Error::Config(format!(
            "{}: neither a run folder (no {}) nor a sweep folder (no summary.csv)",
            dir.display(),
            journal::FILE
        )));
    };
    write_atomic(path, page.finish())?;
    Ok(notes)
}

/// The `[task]` table's `type`, if any.
fn task_type(loaded: &LoadedExperiment) -> Option<String> {
    loaded
        .table
        .get("task")?
        .get("type")?
        .as_str()
        .map(str::to_string)
}

fn run_report(dir: &Path, registry: &Registry) -> Result<(Page, Vec<String>)> {
    let contents = journal::read(dir)?;
    let Record::Header {
        name,
        config,
        base_dir,
        ..
    } = &contents.header
    else {
        return Err(Error::Journal("journal without a header".into()));
    };
    let summary: Option<RunSummary> = std::fs::read_to_string(dir.join(RunSummary::FILE))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let mut notes = Vec::new();
    let mut page = Page {
        title: format!("psearch report: {name}"),
        ..Page::default()
    };
    // The motion goes first, then the numbers: sections written into
    // `numbers` and appended after it.
    let mut numbers = Page::default();
    // The journal's rollouts, as a task's report section sees them.
    let mut recorded: Vec<RecordedTheta> = Vec::new();
    let mut successes: Vec<Option<bool>> = Vec::new();
    let mut updates: Vec<(usize, Vec<f64>)> = Vec::new();
    for r in &contents.records {
        match r {
            Record::Rollout {
                index,
                theta,
                explored,
                success,
                ..
            } => {
                recorded.push(RecordedTheta {
                    index: *index,
                    theta: theta.clone(),
                    explored: *explored,
                });
                successes.push(*success);
            }
            Record::Update { after, theta } => updates.push((*after, theta.clone())),
            _ => {}
        }
    }
    let curve = read_curve(&dir.join("curve.csv"));
    if !curve.is_empty() {
        let seed = summary.as_ref().map_or(0, |s| s.seed);
        let html = curve_html(name, seed, &curve, &successes)?;
        numbers.section("Learning curve", &html);
    }
    if let Some(s) = &summary {
        let rows = summary_rows(s, successes.iter().any(Option::is_some));
        numbers.section("Summary", &table(&rows));
    } else {
        notes.push("no summary.json (the run has not ended): summary left out".into());
    }

    // The motion: re-simulated from the journal's theta, simulated tasks only.
    let options = BuildOptions {
        base_dir: base_dir.clone(),
        ..BuildOptions::default()
    };
    let loaded = Experiment::parse(config, &[], options, registry)?;
    let final_theta = summary
        .as_ref()
        .map(|s| s.final_theta.clone())
        .or_else(|| updates.last().map(|u| u.1.clone()));
    let view = RunView {
        loaded: &loaded,
        rollouts: &recorded,
        updates: &updates,
        final_theta: final_theta.as_deref(),
    };
    // The task's own section: a capability of its config, whatever its type.
    match loaded.experiment.task.report_section(&view)? {
        Some(section) => page.task_section(section)?,
        None => notes.push(format!(
            "task {}: no section of its own (none offered, or nothing recorded yet; a task adds one with TaskConfig::report_section; a robot's rollouts are never re-executed)",
            task_type(&loaded).map_or("untyped".into(), |t| format!("`{t}`"))
        )),
    }
    page.body += &numbers.body;
    page.section("Config", &format!("<pre>{}</pre>", escape_html(config)));
    for n in &notes {
        page.section("Note", &format!("<p class=\"note\">{}</p>", escape_html(n)));
    }
    Ok((page, notes))
}

/// A run's learning curve, and each rollout's success where the task has one.
fn curve_html(name: &str, seed: u64, curve: &[f64], successes: &[Option<bool>]) -> Result<String> {
    let spreads: Vec<Spread> = curve.iter().map(|v| spread(&[*v])).collect();
    let svg = learning_curves_svg(
        &format!("{name} (seed {seed})"),
        "return",
        &[Series {
            name,
            curve: &spreads,
        }],
    )?;
    let mut html = inline_svg(&svg);
    if successes.iter().any(Option::is_some) {
        let marks: String = successes
            .iter()
            .map(|s| match s {
                Some(true) => '●',
                Some(false) => '·',
                None => ' ',
            })
            .collect();
        let _ = write!(
            html,
            "<p>Success per rollout (● success, · miss), rollout 0 first:</p><pre>{}</pre>",
            escape_html(&marks)
        );
    }
    Ok(html)
}

/// The summary table of a run's page.
fn summary_rows(s: &RunSummary, has_success: bool) -> Vec<(String, String)> {
    let mut rows = vec![
        ("status".to_string(), s.status.clone()),
        ("seed".into(), s.seed.to_string()),
        ("rollouts".into(), s.rollouts.to_string()),
        ("initial return".into(), opt(s.initial_return, 6)),
        ("final return".into(), opt(s.final_return, 6)),
        ("best return".into(), opt(s.best_return, 6)),
        (
            "successes".into(),
            if has_success {
                format!(
                    "{} of {} rollouts ({:.0}%)",
                    s.successes,
                    s.rollouts,
                    100.0 * s.successes as f64 / s.rollouts.max(1) as f64
                )
            } else {
                "– (the task has no success flag)".into()
            },
        ),
        (
            "success reached at rollout".into(),
            s.success_at.map_or("–".into(), |k| k.to_string()),
        ),
        (
            "stop".into(),
            s.stop.map_or("–".into(), |r| format!("{r:?}")),
        ),
        (
            "limits_hit_rate".into(),
            s.limits_hit_rate
                .map_or("– (not reported by this task)".into(), |r| {
                    format!("{r:.3}")
                }),
        ),
    ];
    for (which, k) in [
        ("initial", s.initial_kinematics),
        ("final", s.final_kinematics),
    ] {
        if let Some(k) = k {
            rows.push((
                format!("peak commanded speed, {which} mean"),
                format!("{:.3} m/s", k.peak_speed),
            ));
            rows.push((
                format!("peak commanded acceleration, {which} mean"),
                format!("{:.2} m/s²", k.peak_acceleration),
            ));
        }
    }
    rows.push(("wall time".into(), format!("{:.2} s", s.wall_seconds)));
    if let Some(e) = &s.error {
        rows.push(("error".into(), e.clone()));
    }
    rows
}

/// The returns of a run's curve.csv (`rollout,return`), in order.
fn read_curve(path: &Path) -> Vec<f64> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect()
}

fn sweep_report(dir: &Path) -> Result<(Page, Vec<String>)> {
    let summary_path = dir.join("summary.csv");
    let text = std::fs::read_to_string(&summary_path).map_err(|e| Error::io(&summary_path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let manifest: Option<serde_json::Value> = std::fs::read_to_string(dir.join("sweep.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let grid_keys: Vec<String> = manifest
        .as_ref()
        .and_then(|m| m.get("grid_keys"))
        .and_then(|k| serde_json::from_value(k.clone()).ok())
        .unwrap_or_default();
    let mut page = Page {
        title: format!(
            "psearch report: sweep {}",
            dir.file_name().map_or_else(
                || dir.display().to_string(),
                |n| n.to_string_lossy().into_owned()
            )
        ),
        ..Page::default()
    };
    let mut notes: Vec<String> = Vec::new();
    // Learning curves with bands.
    let mut curves: Vec<(String, Vec<Spread>)> = Vec::new();
    for row in &rows {
        let Some(name) = row.first() else { continue };
        let Ok(text) = std::fs::read_to_string(dir.join(name).join("curve.csv")) else {
            continue;
        };
        let c: Vec<Spread> = text
            .lines()
            .skip(1)
            .filter_map(|l| {
                let v: Vec<f64> = l
                    .split(',')
                    .skip(1)
                    .filter_map(|x| x.parse().ok())
                    .collect();
                (v.len() == 4).then(|| Spread {
                    mean: v[0],
                    std: v[1],
                    min: v[2],
                    max: v[3],
                })
            })
            .collect();
        curves.push((name.to_string(), c));
    }
    if !curves.is_empty() {
        let series: Vec<Series<'_>> = curves
            .iter()
            .map(|(n, c)| Series { name: n, curve: c })
            .collect();
        let svg = learning_curves_svg(
            "mean return over seeds (band: +/- 1 std)",
            "return",
            &series,
        )?;
        page.section("Learning curves", &inline_svg(&svg));
    }
    let t = csv_table(&header, &rows);
    page.section(
        "Summary (summary.csv: success rate, rollouts to success, limits_hit_rate, peak commanded speed and acceleration where the task reports them)",
        &t,
    );
    // The grid plot: success rate (or final mean) against the first key.
    if let Some((heading, svg)) = grid_plot(&header, &rows, &grid_keys)? {
        page.section(&heading, &inline_svg(&svg));
    }
    notes.push("a sweep folder keeps no configs: for animations, run `psearch report` on a run folder (or `psearch render CONFIG --from RUN --animate`)".into());
    for n in &notes {
        page.section("Note", &format!("<p class=\"note\">{}</p>", escape_html(n)));
    }
    Ok((page, notes))
}

/// summary.csv as an HTML table, numbers shortened for reading.
fn csv_table(header: &[&str], rows: &[Vec<&str>]) -> String {
    let mut t = String::from("<table>\n<tr>");
    for h in header {
        let _ = write!(t, "<th>{}</th>", escape_html(h));
    }
    t += "</tr>\n";
    for row in rows {
        t += "<tr>";
        for c in row {
            let shown = c.parse::<f64>().map_or_else(
                |_| c.to_string(),
                |v| {
                    if v.fract() == 0.0 && v.abs() < 1e9 {
                        format!("{v}")
                    } else {
                        format!("{v:.4}")
                    }
                },
            );
            let _ = write!(t, "<td>{}</td>", escape_html(&shown));
        }
        t += "</tr>\n";
    }
    t += "</table>";
    t
}

/// A grid sweep's success rate (or final mean) against its first key, one
/// line per config (and point of the other keys): (heading, SVG).
fn grid_plot(
    header: &[&str],
    rows: &[Vec<&str>],
    grid_keys: &[String],
) -> Result<Option<(String, String)>> {
    if let Some(key) = grid_keys.first() {
        let col = |name: &str| header.iter().position(|h| *h == name);
        let y_col = col("success_rate")
            .map(|c| (c, "success rate"))
            .or_else(|| col("final_mean").map(|c| (c, "final mean return")));
        if let (Some(xc), Some(cc), Some((yc, y_label))) = (col(key), col("config"), y_col) {
            let mut lines: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
            for row in rows {
                let (Some(x), Some(y)) = (
                    row.get(xc).and_then(|v| v.parse::<f64>().ok()),
                    row.get(yc).and_then(|v| v.parse::<f64>().ok()),
                ) else {
                    continue;
                };
                let mut label = row.get(cc).copied().unwrap_or_default().to_string();
                for k in grid_keys.iter().skip(1) {
                    if let Some(v) = col(k).and_then(|c| row.get(c)) {
                        label += &format!(" {k}={v}");
                    }
                }
                match lines.iter_mut().find(|(l, _)| *l == label) {
                    Some((_, pts)) => pts.push((x, y)),
                    None => lines.push((label, vec![(x, y)])),
                }
            }
            let svg = grid_lines_svg(key, y_label, &lines)?;
            if !svg.is_empty() {
                return Ok(Some((format!("{y_label} against {key}"), svg)));
            }
        }
    }
    Ok(None)
}

/// DIR/report.html, the default place of a folder's report.
pub fn default_path(dir: &Path) -> PathBuf {
    dir.join("report.html")
}
