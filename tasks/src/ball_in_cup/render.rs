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
use psearch_core::{Error, Result};
use serde::Deserialize;

use super::{BallInCup, BallInCupConfig, EventKind, Measurement, Recording};

#[cfg(feature = "render")]
pub use picture::{render_ball_in_cup, render_experiment};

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

/// The pictures (the `render` feature).
#[cfg(feature = "render")]
mod picture {
    use std::path::Path;
    use std::sync::OnceLock;

    use plotters::prelude::*;
    use psearch_core::config::LoadedExperiment;
    use psearch_core::nalgebra::DVector;
    use psearch_core::{Error, Result};

    use super::{record_experiment, write_ball_in_cup_csv};
    use crate::ball_in_cup::{Measurement, Params, Recording, ScoredBy};

    /// Instants (besides t_c) at which the cup, string and ball are drawn.
    const SNAPSHOTS: usize = 7;

    static FONT: OnceLock<bool> = OnceLock::new();

    /// Registers the shipped DejaVu Sans (the one copy, in cli/assets) once:
    /// a fresh machine has no system fonts. `false` if it does not parse.
    fn register_font() -> bool {
        *FONT.get_or_init(|| {
            let bytes: &'static [u8] = include_bytes!("../../../cli/assets/DejaVuSans.ttf");
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        })
    }

    fn plot_error(path: &Path, e: impl std::fmt::Display) -> Error {
        Error::io(path, std::io::Error::other(format!("plotting failed: {e}")))
    }

    /// Renders the rollout of `theta` (the initial policy by default) of a
    /// ball-in-cup experiment to every picture in `pictures` (`.png` by
    /// extension, SVG otherwise) and its time series to `csv`.
    ///
    /// ```no_run
    /// # fn main() -> psearch_core::Result<()> {
    /// use psearch_tasks::ball_in_cup::render::render_experiment;
    /// let loaded = psearch_core::Experiment::load("experiments/ball-in-cup/far.toml".as_ref(), &[])?;
    /// let m = render_experiment(&loaded, None, &["far.svg".as_ref(), "far.png".as_ref()], "far.csv".as_ref())?;
    /// println!("d = {:.1} mm", m.d_mm);
    /// # Ok(()) }
    /// ```
    pub fn render_experiment(
        loaded: &LoadedExperiment,
        theta: Option<&DVector<f64>>,
        pictures: &[&Path],
        csv: &Path,
    ) -> Result<Measurement> {
        let r = record_experiment(loaded, theta)?;
        let title = format!("{}: {}", loaded.name(), verdict(&r.measurement));
        for picture in pictures {
            render_ball_in_cup(
                &r.recording,
                &r.measurement,
                r.task.params(),
                &title,
                picture,
            )?;
        }
        write_ball_in_cup_csv(&r.recording, csv)?;
        Ok(r.measurement)
    }

    fn verdict(m: &Measurement) -> String {
        format!(
            "{}, d = {:+.1} mm at t_c = {:.3} s{}",
            if m.caught { "caught" } else { "missed" },
            m.d_mm,
            m.t_c,
            if m.limits_hit {
                " (robot limits hit)"
            } else {
                ""
            }
        )
    }

    /// The cup's outline (walls and bottom, inner surfaces) for a rim centre.
    fn cup_outline(p: &Params, x: f64, z: f64) -> Vec<(f64, f64)> {
        let w = p.config().rim_diameter / 2.0;
        let d = p.config().cup_depth;
        vec![(x - w, z), (x - w, z - d), (x + w, z - d), (x + w, z)]
    }

    fn circle(x: f64, z: f64, r: f64) -> Vec<(f64, f64)> {
        (0..=24)
            .map(|i| {
                let a = i as f64 / 24.0 * std::f64::consts::TAU;
                (x + r * a.cos(), z + r * a.sin())
            })
            .collect()
    }

    /// Draws one rollout: commanded and executed cup paths, the ball's path,
    /// the cup, string and ball at a few instants and at t_c.
    pub fn render_ball_in_cup(
        rec: &Recording,
        m: &Measurement,
        params: &Params,
        title: &str,
        path: &Path,
    ) -> Result<()> {
        if !register_font() {
            return Err(plot_error(
                path,
                "the shipped font cli/assets/DejaVuSans.ttf does not parse",
            ));
        }
        if rec.samples.is_empty() {
            return Err(plot_error(path, "the recording has no samples"));
        }
        // Bounds of everything drawn, then equal scales on both axes.
        let (mut x0, mut x1, mut z0, mut z1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &rec.samples {
            for (x, z) in [
                (s.commanded.x, s.commanded.y),
                (s.cup.x, s.cup.y),
                (s.ball.x, s.ball.y),
            ] {
                x0 = x0.min(x);
                x1 = x1.max(x);
                z0 = z0.min(z);
                z1 = z1.max(z);
            }
        }
        let r = params.ball_radius();
        let margin = 0.06;
        let (mut x0, mut x1, mut z0, mut z1) = (x0 - margin, x1 + margin, z0 - margin, z1 + margin);
        let (width, height) = (960u32, 720u32);
        let (plot_w, plot_h) = (width as f64 - 110.0, height as f64 - 120.0);
        let scale = (plot_w / (x1 - x0)).min(plot_h / (z1 - z0));
        let (cx, cz) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
        (x0, x1) = (cx - 0.5 * plot_w / scale, cx + 0.5 * plot_w / scale);
        (z0, z1) = (cz - 0.5 * plot_h / scale, cz + 0.5 * plot_h / scale);

        let bounds = (x0, x1, z0, z1);
        // The file's extension picks the backend: PNG for a picture, SVG otherwise.
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"))
        {
            let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
            draw(root, rec, m, params, title, path, bounds, r)
        } else {
            let root = SVGBackend::new(path, (width, height)).into_drawing_area();
            draw(root, rec, m, params, title, path, bounds, r)
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn draw<DB: DrawingBackend>(
        root: DrawingArea<DB, plotters::coord::Shift>,
        rec: &Recording,
        m: &Measurement,
        params: &Params,
        title: &str,
        path: &Path,
        (x0, x1, z0, z1): (f64, f64, f64, f64),
        r: f64,
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, z0..z1)
            .map_err(|e| plot_error(path, e))?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("z (m)")
            .label_style(("sans-serif", 13))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| plot_error(path, e))?;

        let cup_color = RGBColor(23, 140, 170);
        let ball_color = RGBColor(200, 30, 30);
        let grey = RGBColor(150, 150, 150);
        let err = |e| plot_error(path, e);

        chart
            .draw_series(LineSeries::new(
                rec.samples.iter().map(|s| (s.commanded.x, s.commanded.y)),
                grey.stroke_width(1),
            ))
            .map_err(err)?
            .label("commanded cup (rim centre)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], grey.stroke_width(2))
            });
        chart
            .draw_series(LineSeries::new(
                rec.samples.iter().map(|s| (s.cup.x, s.cup.y)),
                cup_color.stroke_width(2),
            ))
            .map_err(err)?
            .label("executed cup")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], cup_color.stroke_width(3))
            });
        chart
            .draw_series(LineSeries::new(
                rec.samples.iter().map(|s| (s.ball.x, s.ball.y)),
                ball_color.mix(0.7).stroke_width(1),
            ))
            .map_err(err)?
            .label("ball centre")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], ball_color.stroke_width(2))
            });

        // Snapshots: evenly spaced instants, then the one nearest t_c.
        let n = rec.samples.len();
        let mut picks: Vec<usize> = (0..SNAPSHOTS)
            .map(|i| i * (n - 1) / SNAPSHOTS.max(1))
            .collect();
        let tc_index = rec
            .samples
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1.t - m.t_c).abs().total_cmp(&(b.1.t - m.t_c).abs()))
            .map_or(0, |(i, _)| i);
        picks.push(tc_index);
        let knot_dz = params.knot()[1];
        for (k, &i) in picks.iter().enumerate() {
            let s = &rec.samples[i];
            let at_tc = k == picks.len() - 1;
            let alpha = if at_tc {
                1.0
            } else {
                0.25 + 0.5 * k as f64 / SNAPSHOTS as f64
            };
            let knot = (s.cup.x, s.cup.y + knot_dz);
            let string_style = if s.taut {
                BLACK.mix(alpha).stroke_width(1)
            } else {
                grey.mix(alpha).stroke_width(1)
            };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![knot, (s.ball.x, s.ball.y)],
                    string_style,
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    cup_outline(params, s.cup.x, s.cup.y),
                    cup_color.mix(alpha).stroke_width(if at_tc { 3 } else { 2 }),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Polygon::new(
                    circle(s.ball.x, s.ball.y, r),
                    ball_color.mix(0.35 * alpha).filled(),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    circle(s.ball.x, s.ball.y, r),
                    ball_color.mix(alpha).stroke_width(1),
                )))
                .map_err(err)?;
            if !at_tc {
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("{:.2} s", s.t),
                        (s.ball.x + 1.3 * r, s.ball.y - 1.3 * r),
                        ("sans-serif", 11).into_font().color(&BLACK.mix(0.7)),
                    )))
                    .map_err(err)?;
            }
        }
        // The moment t_c: the ball's centre at the rim's height (or at its
        // closest approach), and the rim centre it is measured from.
        let (bx, bz) = (m.ball_at_tc[0], m.ball_at_tc[1]);
        let (rx, rz) = (m.cup_at_tc[0], m.cup_at_tc[1]);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(rx, rz), (bx, bz)],
                RGBColor(255, 127, 14).stroke_width(2),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Cross::new(
                (bx, bz),
                7,
                RGBColor(255, 127, 14).stroke_width(2),
            )))
            .map_err(err)?
            .label(format!(
                "t_c = {:.3} s, d = {:+.1} mm ({})",
                m.t_c,
                m.d_mm,
                match m.scored_by {
                    ScoredBy::RimCrossing => "ball down through the rim height",
                    ScoredBy::RimContact => "ball hits the rim",
                    ScoredBy::ClosestApproach => "closest approach: never came down",
                }
            ))
            .legend(|(x, y)| Cross::new((x + 11, y), 6, RGBColor(255, 127, 14).stroke_width(2)));
        if let Some(t) = m.catch_time {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("in the cup from {t:.3} s"),
                    (rx + 1.5 * params.wall_x(), rz + 0.5 * r),
                    ("sans-serif", 13).into_font().color(&cup_color),
                )))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        root.present().map_err(|e| plot_error(path, e))
    }
}
