//! What a task can add to a run's report page (`psearch report DIR`): a
//! capability of its config ([`crate::TaskConfig::report_section`]), asked
//! for by the runner, which never looks at the task's type.
//!
//! A task describes its section as data (HTML of its own, or lines for the
//! runner to plot); the runner lays out the page.

use crate::config::LoadedExperiment;

/// One recorded rollout, as the report sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTheta {
    /// The rollout's index.
    pub index: usize,
    /// The parameters it executed.
    pub theta: Vec<f64>,
    /// Whether it explored (false: an evaluation of the mean).
    pub explored: bool,
}

/// A finished (or stopped) run, read back from its journal: what a task's
/// report section is drawn from. Nothing here executes a rollout; a task
/// that can re-simulate its motion does so itself, a robot task does not.
#[derive(Clone, Copy)]
pub struct RunView<'a> {
    /// The run's experiment, as it was loaded (its relative paths resolve
    /// from the run's original folder).
    pub loaded: &'a LoadedExperiment,
    /// Every recorded rollout, in order.
    pub rollouts: &'a [RecordedTheta],
    /// The mean after each update: (the rollout it followed, theta).
    pub updates: &'a [(usize, Vec<f64>)],
    /// The final mean (the summary's, else the last update's).
    pub final_theta: Option<&'a [f64]>,
}

/// A section of a run's report page.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSection {
    /// Its heading.
    pub heading: String,
    /// What it shows.
    pub body: SectionBody,
    /// CSS the page's style sheet includes (once per distinct text).
    pub style: Option<String>,
    /// A script the page includes once, at its end (an animation player).
    pub script: Option<String>,
}

/// The body of a [`ReportSection`].
#[derive(Debug, Clone, PartialEq)]
pub enum SectionBody {
    /// HTML of the task's own, placed as it is.
    Html(String),
    /// Lines the runner plots on one chart, after an introducing paragraph
    /// (HTML).
    Lines {
        /// The paragraph before the chart.
        intro_html: String,
        /// The x axis's label.
        x_label: String,
        /// The y axis's label.
        y_label: String,
        /// (legend, points) per line.
        lines: Vec<(String, Vec<(f64, f64)>)>,
    },
}
