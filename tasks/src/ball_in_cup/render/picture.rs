//! The static figure (SVG or PNG, one drawing function for both) and the
//! animated GIF of a recorded rollout, with plotters.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use psearch_core::config::LoadedExperiment;
use psearch_core::nalgebra::DVector;
use psearch_core::{Error, Result};

use super::animation::{scored_by_text, verdict};
use super::{record_experiment, write_ball_in_cup_csv};
use crate::ball_in_cup::{Measurement, Params, Recording};

/// Most instants (besides the start and t_c) at which the static figure
/// draws the ball and string.
const MAX_INSTANTS: usize = 4;

const CUP: RGBColor = RGBColor(23, 140, 170);
const BALL: RGBColor = RGBColor(200, 30, 30);
const GREY: RGBColor = RGBColor(140, 140, 140);
const TC: RGBColor = RGBColor(255, 127, 14);

static FONT: OnceLock<bool> = OnceLock::new();

/// Registers the shipped DejaVu Sans (the one copy, in cli/assets) once:
/// a fresh machine has no system fonts. `false` if it does not parse.
fn register_font() -> bool {
    *FONT.get_or_init(|| {
        let bytes: &'static [u8] = include_bytes!("../../../../cli/assets/DejaVuSans.ttf");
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
/// let registry = psearch_core::Registry::new()
///     .with(psearch_policies::register)
///     .with(psearch_explorers::register)
///     .with(psearch_updaters::register)
///     .with(psearch_tasks::register);
/// let loaded = psearch_core::Experiment::load("experiments/ball-in-cup/far.toml".as_ref(), &[], &registry)?;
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

/// The extent of everything drawn (cup paths with the cup's outline, the
/// ball), in m: (x0, x1, z0, z1).
fn extent(rec: &Recording, p: &Params) -> (f64, f64, f64, f64) {
    let w = p.config().rim_diameter / 2.0;
    let d = p.config().cup_depth;
    let r = p.ball_radius();
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut add = |x: f64, z: f64| {
        b.0 = b.0.min(x);
        b.1 = b.1.max(x);
        b.2 = b.2.min(z);
        b.3 = b.3.max(z);
    };
    for s in &rec.samples {
        add(s.commanded.x - w, s.commanded.y - d);
        add(s.commanded.x + w, s.commanded.y);
        add(s.cup.x - w, s.cup.y - d);
        add(s.cup.x + w, s.cup.y);
        add(s.ball.x - r, s.ball.y - r);
        add(s.ball.x + r, s.ball.y + r);
    }
    b
}

/// `extent` padded by `margin` (m) and widened to equal scales on a plot
/// area of `w` x `h` pixels.
fn equal_scale(
    (x0, x1, z0, z1): (f64, f64, f64, f64),
    margin: f64,
    (w, h): (u32, u32),
) -> (f64, f64, f64, f64) {
    let (x0, x1, z0, z1) = (x0 - margin, x1 + margin, z0 - margin, z1 + margin);
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let scale = (w / (x1 - x0)).min(h / (z1 - z0));
    let (cx, cz) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
    (
        cx - 0.5 * w / scale,
        cx + 0.5 * w / scale,
        cz - 0.5 * h / scale,
        cz + 0.5 * h / scale,
    )
}

/// The sample nearest time `t` (samples are in time order).
fn sample_at(rec: &Recording, t: f64) -> usize {
    let s = &rec.samples;
    let i = s.partition_point(|x| x.t < t).min(s.len() - 1);
    if i > 0 && (t - s[i - 1].t).abs() <= (s[i].t - t).abs() {
        i - 1
    } else {
        i
    }
}

/// The instants of the static figure: the start and t_c, then up to
/// [`MAX_INSTANTS`] more, each the candidate whose ball is farthest from
/// every ball already drawn, while that distance is at least `min_sep` (m).
fn instants(rec: &Recording, tc: usize, min_sep: f64) -> Vec<usize> {
    let s = &rec.samples;
    let step = (s.len() / 60).max(1);
    let mut picked = vec![0, tc];
    let dist = |i: usize, j: usize| (s[i].ball - s[j].ball).norm();
    for _ in 0..MAX_INSTANTS {
        let best = (0..s.len())
            .step_by(step)
            .map(|i| {
                (
                    i,
                    picked
                        .iter()
                        .map(|&j| dist(i, j))
                        .fold(f64::INFINITY, f64::min),
                )
            })
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, d)) if d >= min_sep => picked.push(i),
            _ => break,
        }
    }
    picked.sort_unstable();
    picked.dedup();
    picked
}

/// A pixel box, (left, top, right, bottom).
type Box2 = (i32, i32, i32, i32);

fn overlap(a: Box2, b: Box2) -> i32 {
    let w = (a.2.min(b.2) - a.0.max(b.0)).max(0);
    let h = (a.3.min(b.3) - a.1.max(b.1)).max(0);
    w * h
}

/// Where a label of `chars` characters at `size` px goes beside a point
/// (`radius` px around it): of eight positions, tried in order of how well
/// they point along `away` (pixels; away from the string, say), the first
/// that overlaps nothing in `taken` and stays inside `area`, else the least
/// overlapping. The chosen box is added to `taken`; returns its top-left
/// corner.
fn place_label(
    (x, y): (i32, i32),
    radius: i32,
    chars: usize,
    size: i32,
    away: (f64, f64),
    taken: &mut Vec<Box2>,
    area: Box2,
) -> (i32, i32) {
    let w = (chars as f64 * 0.58 * f64::from(size)).ceil() as i32;
    let h = size + 2;
    let g = radius + 4;
    let mut candidates = [
        (x + g, y - h / 2),
        (x - g - w, y - h / 2),
        (x - w / 2, y - g - h),
        (x - w / 2, y + g),
        (x + g, y - g - h),
        (x - g - w, y - g - h),
        (x + g, y + g),
        (x - g - w, y + g),
    ];
    // Best aligned with `away` first (the label's centre seen from the point).
    let along = |(lx, ly): &(i32, i32)| {
        let (dx, dy) = (f64::from(lx + w / 2 - x), f64::from(ly + h / 2 - y));
        -(dx * away.0 + dy * away.1) / (dx.hypot(dy) + 1e-9)
    };
    candidates.sort_by(|a, b| along(a).total_cmp(&along(b)));
    let cost = |(lx, ly): (i32, i32)| {
        let b = (lx, ly, lx + w, ly + h);
        let outside = if b.0 < area.0 || b.1 < area.1 || b.2 > area.2 || b.3 > area.3 {
            1_000_000
        } else {
            0
        };
        outside + taken.iter().map(|t| overlap(b, *t)).sum::<i32>()
    };
    let best = candidates
        .iter()
        .copied()
        .find(|c| cost(*c) == 0)
        .unwrap_or_else(|| {
            candidates
                .iter()
                .copied()
                .min_by_key(|c| cost(*c))
                .unwrap_or(candidates[0])
        });
    taken.push((best.0, best.1, best.0 + w, best.1 + h));
    best
}

/// Draws one rollout, the same figure as SVG or PNG (by `path`'s
/// extension): commanded and executed cup paths, the ball's path, the
/// ball and string at a few well-separated instants with their times, the
/// cup at the start and at t_c, the rim plane at t_c and d; the key and
/// the numbers in a panel beside the plot.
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
    let size = (1120u32, 720u32);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        draw_figure(root, rec, m, params, title, path)
    } else {
        let root = SVGBackend::new(path, size).into_drawing_area();
        draw_figure(root, rec, m, params, title, path)
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart on `area` with equal scales on both axes around `rec`.
fn equal_chart<'a, DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    rec: &Recording,
    params: &Params,
    margin: f64,
    label_px: (u32, u32),
    path: &Path,
) -> Result<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let plot = (
        w.saturating_sub(label_px.0 + 28),
        h.saturating_sub(label_px.1 + 28),
    );
    let (x0, x1, z0, z1) = equal_scale(extent(rec, params), margin, plot);
    ChartBuilder::on(area)
        .margin(14)
        .x_label_area_size(label_px.1)
        .y_label_area_size(label_px.0)
        .build_cartesian_2d(x0..x1, z0..z1)
        .map_err(|e| plot_error(path, e))
}

/// The rim plane at t_c, the commanded, cup and ball paths, and the cup at
/// the start (faint) and at t_c (bold).
fn draw_paths<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    rec: &Recording,
    m: &Measurement,
    params: &Params,
    path: &Path,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let x_range = chart.x_range();
    let samples = &rec.samples;
    let (rx, rz) = (m.cup_at_tc[0], m.cup_at_tc[1]);
    // The rim plane at t_c, across the plot.
    chart
        .draw_series(DashedLineSeries::new(
            [(x_range.start, rz), (x_range.end, rz)],
            6,
            5,
            CUP.mix(0.6).stroke_width(1),
        ))
        .map_err(|e| plot_error(path, e))?;
    // The paths.
    chart
        .draw_series(LineSeries::new(
            samples.iter().map(|s| (s.commanded.x, s.commanded.y)),
            GREY.stroke_width(1),
        ))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(LineSeries::new(
            samples.iter().map(|s| (s.cup.x, s.cup.y)),
            CUP.mix(0.8).stroke_width(2),
        ))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(LineSeries::new(
            samples.iter().map(|s| (s.ball.x, s.ball.y)),
            BALL.mix(0.55).stroke_width(1),
        ))
        .map_err(|e| plot_error(path, e))?;
    let s0 = &samples[0];
    chart
        .draw_series(std::iter::once(PathElement::new(
            cup_outline(params, s0.cup.x, s0.cup.y),
            CUP.mix(0.35).stroke_width(2),
        )))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            cup_outline(params, rx, rz),
            CUP.stroke_width(3),
        )))
        .map_err(|e| plot_error(path, e))?;
    Ok(())
}

/// The string from the knot `k` and the ball at one instant (bolder at t_c).
fn draw_instant<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    s: &crate::ball_in_cup::Sample,
    k: (f64, f64),
    r: f64,
    at_tc: bool,
    path: &Path,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let string = if s.taut {
        BLACK.mix(0.75).stroke_width(1)
    } else {
        GREY.stroke_width(1)
    };
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![k, (s.ball.x, s.ball.y)],
            string,
        )))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(std::iter::once(Polygon::new(
            circle(s.ball.x, s.ball.y, r),
            BALL.mix(if at_tc { 0.7 } else { 0.3 }).filled(),
        )))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            circle(s.ball.x, s.ball.y, r),
            BALL.stroke_width(1),
        )))
        .map_err(|e| plot_error(path, e))?;
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    rec: &Recording,
    m: &Measurement,
    params: &Params,
    title: &str,
    path: &Path,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    // Labels are placed in absolute pixels, on the whole area.
    let full = root.clone();
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| plot_error(path, e))?;
    let (w, _) = root.dim_in_pixel();
    let (main, side) = root.split_horizontally(w - 330);
    let mut chart = equal_chart(&main, rec, params, 0.03, (56, 44), path)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("z (m)")
        .label_style(("sans-serif", 13))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08))
        .draw()
        .map_err(|e| plot_error(path, e))?;
    let (x_range, _) = (chart.x_range(), chart.y_range());
    let r = params.ball_radius();
    let knot = params.knot();
    let samples = &rec.samples;
    let tc = sample_at(rec, m.t_c);
    let (rx, rz) = (m.cup_at_tc[0], m.cup_at_tc[1]);
    let (bx, bz) = (m.ball_at_tc[0], m.ball_at_tc[1]);

    draw_paths(&mut chart, rec, m, params, path)?;

    // The instants: string and ball, labelled with their time.
    let (ex0, ex1, ez0, ez1) = extent(rec, params);
    let picks = instants(rec, tc, 0.16 * (ex1 - ex0).max(ez1 - ez0));
    let area = {
        let (a, b) = chart.plotting_area().get_pixel_range();
        (a.start, b.start, a.end, b.end)
    };
    let rpx = {
        let (p0, p1) = (
            chart.backend_coord(&(0.0, 0.0)),
            chart.backend_coord(&(r, 0.0)),
        );
        (p1.0 - p0.0).max(3)
    };
    let mut taken: Vec<Box2> = picks
        .iter()
        .map(|&i| {
            let (x, y) = chart.backend_coord(&(samples[i].ball.x, samples[i].ball.y));
            (x - rpx, y - rpx, x + rpx, y + rpx)
        })
        .collect();
    let (tcx, tcy) = chart.backend_coord(&(bx, bz));
    taken.push((tcx - 8, tcy - 8, tcx + 8, tcy + 8));
    let (_, plane_y) = chart.backend_coord(&(x_range.start, rz));
    taken.push((area.0, plane_y - 2, area.2, plane_y + 2));
    let mut labels = Vec::new();
    for &i in &picks {
        let s = &samples[i];
        let at_tc = i == tc;
        let k = (s.cup.x + knot[0], s.cup.y + knot[1]);
        draw_instant(&mut chart, s, k, r, at_tc, path)?;
        if !at_tc {
            let text = format!("{:.2} s", s.t);
            let at = chart.backend_coord(&(s.ball.x, s.ball.y));
            let kp = chart.backend_coord(&k);
            let away = (f64::from(at.0 - kp.0), f64::from(at.1 - kp.1));
            let pos = place_label(at, rpx, text.len(), 13, away, &mut taken, area);
            labels.push((text, pos, BLACK.mix(0.8)));
        }
    }
    // t_c: the rim centre to the ball's centre, and the cross.
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(rx, rz), (bx, bz)],
            TC.stroke_width(2),
        )))
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(std::iter::once(Cross::new((bx, bz), 7, TC.stroke_width(2))))
        .map_err(|e| plot_error(path, e))?;
    let text = format!("t_c = {:.3} s", m.t_c);
    let (rcx, rcy) = chart.backend_coord(&(rx, rz));
    let away = (f64::from(tcx - rcx), f64::from(tcy - rcy) - 20.0);
    let pos = place_label(
        (tcx, tcy),
        rpx.max(8),
        text.len(),
        13,
        away,
        &mut taken,
        area,
    );
    labels.push((text, pos, TC.mix(1.0)));
    let (lx, ly) = chart.backend_coord(&(x_range.start, rz));
    let text = "rim plane at t_c".to_string();
    let pos = place_label(
        (lx + 60, ly),
        0,
        text.len(),
        12,
        (0.0, -1.0),
        &mut taken,
        (area.0 + 4, area.1, area.2, area.3),
    );
    labels.push((text, pos, CUP.mix(1.0)));
    for (text, (x, y), color) in labels {
        full.draw(&Text::new(
            text,
            (x, y),
            ("sans-serif", 13).into_font().color(&color),
        ))
        .map_err(|e| plot_error(path, e))?;
    }
    draw_key(&side, rec, m, params, &picks, path)
}

/// The key and the numbers, in the panel beside the plot.
fn draw_key<DB: DrawingBackend>(
    side: &DrawingArea<DB, Shift>,
    rec: &Recording,
    m: &Measurement,
    params: &Params,
    picks: &[usize],
    path: &Path,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let font = ("sans-serif", 14).into_font();
    let mut y = 40;
    let line = |y: i32, style: ShapeStyle| PathElement::new(vec![(10, y), (40, y)], style);
    let entries: [(ShapeStyle, &str); 5] = [
        (GREY.stroke_width(1), "commanded cup path (rim centre)"),
        (CUP.stroke_width(2), "executed cup path"),
        (BALL.mix(0.7).stroke_width(1), "ball centre path"),
        (
            BLACK.mix(0.75).stroke_width(1),
            "string: taut (grey: slack)",
        ),
        (TC.stroke_width(2), "rim centre to ball at t_c (d)"),
    ];
    for (style, text) in entries {
        side.draw(&line(y, style))
            .map_err(|e| plot_error(path, e))?;
        side.draw(&Text::new(text, (48, y - 8), font.clone()))
            .map_err(|e| plot_error(path, e))?;
        y += 24;
    }
    side.draw(&PathElement::new(
        vec![(14, y - 8), (14, y + 8), (36, y + 8), (36, y - 8)],
        CUP.stroke_width(3),
    ))
    .map_err(|e| plot_error(path, e))?;
    side.draw(&Text::new(
        "cup at t_c (faint: at the start)",
        (48, y - 8),
        font.clone(),
    ))
    .map_err(|e| plot_error(path, e))?;
    y += 26;
    side.draw(&PathElement::new(
        vec![(10, y), (16, y), (22, y), (28, y)],
        CUP.mix(0.6).stroke_width(1),
    ))
    .map_err(|e| plot_error(path, e))?;
    side.draw(&PathElement::new(vec![(34, y), (40, y)], CUP.mix(0.6)))
        .map_err(|e| plot_error(path, e))?;
    side.draw(&Text::new("rim plane at t_c", (48, y - 8), font.clone()))
        .map_err(|e| plot_error(path, e))?;
    y += 40;
    let times: Vec<String> = picks
        .iter()
        .map(|&i| format!("{:.2}", rec.samples[i].t))
        .collect();
    let facts = [
        format!("t_c = {:.3} s", m.t_c),
        format!("  ({})", scored_by_text(m.scored_by)),
        format!("d = {:+.1} mm", m.d_mm),
        format!(
            "caught: {}",
            match m.catch_time {
                Some(t) if m.caught => format!("yes, in the cup from {t:.3} s"),
                _ => "no".into(),
            }
        ),
        format!(
            "tracking: executed within {:.1} mm",
            m.max_tracking_deviation_mm
        ),
        "  of the commanded cup".to_string(),
        format!("peak commanded speed {:.2} m/s", m.peak_commanded_speed),
        format!(
            "peak commanded accel. {:.1} m/s²",
            m.peak_commanded_acceleration
        ),
        format!(
            "robot limits hit: {}",
            if m.limits_hit { "yes" } else { "no" }
        ),
        format!("ball drawn at {} s", times.join(", ")),
        format!(
            "rim {:.0} mm wide, {:.0} mm deep",
            params.config().rim_diameter * 1e3,
            params.config().cup_depth * 1e3
        ),
    ];
    for f in facts {
        side.draw(&Text::new(f, (10, y), font.clone()))
            .map_err(|e| plot_error(path, e))?;
        y += 21;
    }
    Ok(())
}

/// Size and pace of the GIF.
#[derive(Debug, Clone, Copy)]
pub struct GifOptions {
    /// Width and height, pixels.
    pub size: (u32, u32),
    /// Time between frames, ms (also the rollout time each frame
    /// advances: the GIF plays in real time). GIF delays are in 10 ms steps.
    pub frame_ms: u32,
}

impl Default for GifOptions {
    fn default() -> Self {
        GifOptions {
            size: (640, 480),
            frame_ms: 50,
        }
    }
}

impl GifOptions {
    /// The rollout times of the frames for a rollout ending at `t_end`:
    /// every `frame_ms` from 0, and the end as the last frame.
    pub fn frame_times(&self, t_end: f64) -> Vec<f64> {
        let dt = f64::from(self.frame_ms.max(10)) / 1000.0;
        let n = (t_end / dt - 1e-9).ceil().max(0.0) as usize + 1;
        (0..n).map(|k| (k as f64 * dt).min(t_end)).collect()
    }
}

/// Writes the rollout as an animated GIF at `path` (real time, one frame
/// per `opts.frame_ms`): the cup (executed, and commanded dashed), the
/// string, the ball and its trace, the rim plane, and t_c and d once the
/// rollout has reached t_c. Returns the number of frames.
pub fn render_gif(
    rec: &Recording,
    m: &Measurement,
    params: &Params,
    title: &str,
    path: &Path,
    opts: GifOptions,
) -> Result<usize> {
    if !register_font() {
        return Err(plot_error(
            path,
            "the shipped font cli/assets/DejaVuSans.ttf does not parse",
        ));
    }
    let Some(last) = rec.samples.last() else {
        return Err(plot_error(path, "the recording has no samples"));
    };
    let times = opts.frame_times(last.t);
    let root = BitMapBackend::gif(path, opts.size, opts.frame_ms.max(10))
        .map_err(|e| plot_error(path, e))?
        .into_drawing_area();
    let samples = &rec.samples;
    let r = params.ball_radius();
    let knot = params.knot();
    let w = params.config().rim_diameter / 2.0;
    for &t in &times {
        let k = sample_at(rec, t);
        let s = &samples[k];
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        let area = root
            .titled(&format!("{title}   t = {:.2} s", s.t), ("sans-serif", 14))
            .map_err(|e| plot_error(path, e))?;
        let mut chart = equal_chart(&area, rec, params, 0.02, (40, 30), path)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 11))
            .light_line_style(WHITE.mix(0.0))
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series(LineSeries::new(
                samples.iter().map(|s| (s.ball.x, s.ball.y)),
                BALL.mix(0.12).stroke_width(1),
            ))
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series(LineSeries::new(
                samples[..=k].iter().map(|s| (s.ball.x, s.ball.y)),
                BALL.mix(0.75).stroke_width(2),
            ))
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series(DashedLineSeries::new(
                [(s.cup.x - 4.0 * w, s.cup.y), (s.cup.x + 4.0 * w, s.cup.y)],
                4,
                4,
                CUP.mix(0.5).stroke_width(1),
            ))
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series(DashedLineSeries::new(
                cup_outline(params, s.commanded.x, s.commanded.y),
                5,
                4,
                GREY.stroke_width(2),
            ))
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                cup_outline(params, s.cup.x, s.cup.y),
                CUP.stroke_width(3),
            )))
            .map_err(|e| plot_error(path, e))?;
        let kp = (s.cup.x + knot[0], s.cup.y + knot[1]);
        if s.taut {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![kp, (s.ball.x, s.ball.y)],
                    BLACK.stroke_width(2),
                )))
                .map_err(|e| plot_error(path, e))?;
        } else {
            chart
                .draw_series(DashedLineSeries::new(
                    [kp, (s.ball.x, s.ball.y)],
                    3,
                    3,
                    GREY.stroke_width(1),
                ))
                .map_err(|e| plot_error(path, e))?;
        }
        chart
            .draw_series(std::iter::once(Polygon::new(
                circle(s.ball.x, s.ball.y, r),
                BALL.mix(0.85).filled(),
            )))
            .map_err(|e| plot_error(path, e))?;
        if s.t >= m.t_c - 1e-9 {
            let (bx, bz) = (m.ball_at_tc[0], m.ball_at_tc[1]);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(m.cup_at_tc[0], m.cup_at_tc[1]), (bx, bz)],
                    TC.stroke_width(2),
                )))
                .map_err(|e| plot_error(path, e))?;
            chart
                .draw_series(std::iter::once(Cross::new((bx, bz), 6, TC.stroke_width(2))))
                .map_err(|e| plot_error(path, e))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("t_c = {:.3} s, d = {:+.1} mm", m.t_c, m.d_mm),
                    (bx, bz),
                    ("sans-serif", 12).into_font().color(&TC),
                )))
                .map_err(|e| plot_error(path, e))?;
        }
        root.present().map_err(|e| plot_error(path, e))?;
    }
    Ok(times.len())
}
