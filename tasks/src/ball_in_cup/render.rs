//! Ball-in-cup rollouts as tables and pictures: the full time series of a
//! recorded rollout as CSV (always available: it is task output), and, with
//! this crate's `render` feature (plotters), the cup's and the ball's paths
//! in the x-z plane with the cup and string drawn at a few instants and the
//! moment t_c marked, as SVG or PNG.
//!
//! `psearch render` is `render_experiment` (the feature); a program without the
//! feature gets the same rollout and table from [`record_experiment`] and
//! [`write_ball_in_cup_csv`].

use std::fmt::Write as _;
use std::path::Path;

use psearch_core::config::LoadedExperiment;
use psearch_core::files::write_atomic;
use psearch_core::nalgebra::DVector;
use psearch_core::report::{ReportSection, RunView, SectionBody};
use psearch_core::{Error, Result};
use serde::Deserialize;

use super::{BallInCup, BallInCupConfig, EventKind, Measurement, Recording};

pub mod animation;
#[cfg(feature = "render")]
pub use picture::{GifOptions, render_ball_in_cup, render_experiment, render_gif};

pub use animation::{Animation, animation_page, verdict};

/// A `[task]` table's component type, read before its fields.
#[derive(Deserialize)]
struct TaskType {
    #[serde(rename = "type")]
    kind: Option<String>,
}

/// The `[task]` tables this module can draw.
#[derive(Deserialize)]
#[serde(tag = "type")]
enum RenderableTask {
    #[serde(rename = "ball-in-cup")]
    BallInCup(BallInCupConfig),
}

/// The `[task]` table of a loaded experiment (after its `--set`
/// overrides) as a ball-in-cup config; an error naming the task's type if
/// it is another task.
pub fn ball_in_cup_config(loaded: &LoadedExperiment) -> Result<BallInCupConfig> {
    let Some(task) = loaded.table.get("task") else {
        return Err(Error::Config("the experiment has no [task] table".into()));
    };
    let invalid = |e: toml::de::Error| Error::Config(format!("[task]: {}", e.to_string().trim()));
    let TaskType { kind } = task.clone().try_into().map_err(invalid)?;
    if kind.as_deref() != Some("ball-in-cup") {
        return Err(Error::Config(format!(
            "[task]: render draws ball-in-cup rollouts, this task is {}",
            kind.map_or("untyped".to_string(), |t| format!("`{t}`"))
        )));
    }
    let RenderableTask::BallInCup(config) = task.clone().try_into().map_err(invalid)?;
    Ok(config)
}

/// One simulated rollout with what it takes to tabulate or draw it.
#[derive(Debug, Clone)]
pub struct RecordedRollout {
    /// The task that simulated it (its parameters size the drawing).
    pub task: BallInCup,
    /// Its score.
    pub measurement: Measurement,
    /// Its full time series.
    pub recording: Recording,
}

/// Rolls out `theta` (the policy's initial theta if `None`) of a
/// ball-in-cup experiment and simulates it, recording the time series.
pub fn record_experiment(
    loaded: &LoadedExperiment,
    theta: Option<&DVector<f64>>,
) -> Result<RecordedRollout> {
    let cfg = ball_in_cup_config(loaded)?;
    let policy = loaded.experiment.build_policy(&loaded.context)?;
    if policy.dims() != 2 {
        return Err(Error::Dimension {
            what: "ball-in-cup policy dimensions (x, z)".into(),
            expected: 2,
            got: policy.dims(),
        });
    }
    let theta = theta.cloned().unwrap_or_else(|| policy.initial_theta());
    if theta.len() != policy.n_params() {
        return Err(Error::Dimension {
            what: "theta to render".into(),
            expected: policy.n_params(),
            got: theta.len(),
        });
    }
    let trajectory = policy.rollout(&theta)?;
    let task = BallInCup::new(&cfg).map_err(|e| e.within("task"))?;
    let (measurement, recording) = task.record(&trajectory)?;
    Ok(RecordedRollout {
        task,
        measurement,
        recording,
    })
}

/// Ball-in-cup's section of a run's report page: the first rollout and the
/// final mean side by side as animations, re-simulated from the thetas in
/// the run's journal. `None` before any rollout was recorded.
pub fn report_section(run: &RunView<'_>) -> Result<Option<ReportSection>> {
    let animate = |theta: &[f64], label: &str| -> Result<Animation> {
        let r = record_experiment(run.loaded, Some(&DVector::from_column_slice(theta)))?;
        Ok(Animation::new(
            label,
            &r.recording,
            &r.measurement,
            r.task.params(),
        ))
    };
    let mut anims = Vec::new();
    if let Some(first) = run.rollouts.first() {
        let what = if first.explored {
            "explored"
        } else {
            "the initial mean"
        };
        anims.push(animate(
            &first.theta,
            &format!("rollout {} ({what})", first.index),
        )?);
    }
    if let Some(theta) = run.final_theta {
        anims.push(animate(theta, "the final mean")?);
    }
    if anims.is_empty() {
        return Ok(None);
    }
    Ok(Some(ReportSection {
        heading: "First rollout and final mean".into(),
        body: SectionBody::Html(format!(
            "<p>Both re-simulated from the theta in the run's journal. <button type=\"button\" class=\"bic-play-all\">Play both</button></p>\n{}",
            animation::players_html("run", &anims)
        )),
        style: Some(animation::PLAYER_CSS.into()),
        script: Some(animation::PLAYER_JS.into()),
    }))
}

/// The time series as CSV: one row per control period, with the events that
/// happened since the previous row (`kind@time`, exact times, `;`-separated).
pub fn write_ball_in_cup_csv(rec: &Recording, path: &Path) -> Result<()> {
    let mut out =
        String::from("t,commanded_x,commanded_z,cup_x,cup_z,ball_x,ball_z,string,events\n");
    let mut next_event = 0;
    for (i, s) in rec.samples.iter().enumerate() {
        let last = i + 1 == rec.samples.len();
        let mut events = Vec::new();
        while next_event < rec.events.len() && (rec.events[next_event].t <= s.t || last) {
            let e = &rec.events[next_event];
            events.push(format!("{}@{:.6}", event_name(e.kind), e.t));
            next_event += 1;
        }
        let _ = writeln!(
            out,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{}",
            s.t,
            s.commanded.x,
            s.commanded.y,
            s.cup.x,
            s.cup.y,
            s.ball.x,
            s.ball.y,
            if s.taut { "taut" } else { "slack" },
            events.join(";")
        );
    }
    write_atomic(path, out)
}

fn event_name(k: EventKind) -> &'static str {
    match k {
        EventKind::Taut => "taut",
        EventKind::Slack => "slack",
        EventKind::Contact => "contact",
        EventKind::RimDown => "rim-down",
        EventKind::RimUp => "rim-up",
        EventKind::Enter => "enter",
        EventKind::Exit => "exit",
    }
}

/// The pictures and the GIF (the `render` feature).
#[cfg(feature = "render")]
mod picture;
