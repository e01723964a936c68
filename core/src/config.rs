//! Experiments as TOML: every component is a typetag-tagged config struct
//! whose `build()` validates it and returns the live component.
//!
//! ```toml
//! seed = 0
//! rollouts = 1201
//! [policy]
//! type = "ijspeert"
//! [explorer]
//! type = "eigen-lambda"
//! [updater]
//! type = "power"
//! [task]
//! type = "trajectory-fit"
//! ```

use std::fmt::Debug;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::registry::{Kind, Registry};
use crate::traits::{Explorer, PolicyRepresentation, Task, Updater};
use crate::{Error, LoopSettings, Result};

/// What the caller of a build decides, outside any config: where relative
/// paths resolve and how a robot may move.
#[derive(Debug, Clone, Default)]
pub struct BuildOptions {
    /// Where the config's relative paths (a demonstration file) resolve.
    pub base_dir: PathBuf,
    /// The operator has said yes in advance (`--yes`: virtual robot and tests only).
    pub assume_yes: bool,
    /// Go through everything but the motion (`--dry-run`).
    pub dry_run: bool,
    /// Every path a component resolved while it was built (its input files),
    /// so a run can record what it was built from.
    pub resolved: ResolvedPaths,
}

impl BuildOptions {
    /// `path` resolved against [`BuildOptions::base_dir`] (absolute paths
    /// unchanged), and recorded in [`BuildOptions::resolved`].
    pub fn resolve(&self, path: &Path) -> PathBuf {
        let full = if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        };
        self.resolved.push(&full);
        full
    }
}

/// The paths components resolved during a build, in order, without repeats.
#[derive(Debug, Default)]
pub struct ResolvedPaths(std::sync::Mutex<Vec<PathBuf>>);

impl ResolvedPaths {
    const fn new() -> Self {
        ResolvedPaths(std::sync::Mutex::new(Vec::new()))
    }

    fn push(&self, path: &Path) {
        if let Ok(mut v) = self.0.lock()
            && !v.iter().any(|p| p == path)
        {
            v.push(path.to_path_buf());
        }
    }

    /// The paths so far.
    pub fn paths(&self) -> Vec<PathBuf> {
        self.0.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl Clone for ResolvedPaths {
    fn clone(&self) -> Self {
        ResolvedPaths(std::sync::Mutex::new(self.paths()))
    }
}

/// What every component's `build()` sees: the caller's options, the loop's
/// settings and, for explorers, updaters and tasks, the policy (built first).
#[derive(Clone, Copy)]
pub struct BuildContext<'a> {
    /// The caller's options (base folder, `--yes`, `--dry-run`).
    pub options: &'a BuildOptions,
    /// The loop's settings (budget, reuse counts, rollouts per update).
    pub settings: &'a LoopSettings,
    policy: Option<&'a dyn PolicyRepresentation>,
}

static STANDALONE_OPTIONS: BuildOptions = BuildOptions {
    base_dir: PathBuf::new(),
    assume_yes: false,
    dry_run: false,
    resolved: ResolvedPaths::new(),
};
static STANDALONE_SETTINGS: LoopSettings = LoopSettings::DEFAULT;

impl<'a> BuildContext<'a> {
    /// The context of a policy's build (no policy yet).
    pub fn new(options: &'a BuildOptions, settings: &'a LoopSettings) -> Self {
        BuildContext {
            options,
            settings,
            policy: None,
        }
    }

    /// Default options and [`LoopSettings::DEFAULT`]: for building one
    /// component on its own (tests, benchmarks, scripts).
    pub fn standalone() -> BuildContext<'static> {
        BuildContext::new(&STANDALONE_OPTIONS, &STANDALONE_SETTINGS)
    }

    /// The same context, with the policy the other components are built for.
    pub fn with_policy(self, policy: &'a dyn PolicyRepresentation) -> Self {
        BuildContext {
            policy: Some(policy),
            ..self
        }
    }

    /// The policy; an error inside a policy's own build.
    pub fn policy(&self) -> Result<&'a dyn PolicyRepresentation> {
        self.policy.ok_or_else(|| {
            Error::Config("the policy is built first: a policy's build() has no policy".into())
        })
    }

    /// `path` resolved against the config's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        self.options.resolve(path)
    }
}

/// `[policy]`: a typetag-tagged config that builds a [`PolicyRepresentation`].
///
/// `ctx.policy()` is not available here (the policy is what is being built).
#[typetag::serde(tag = "type")]
pub trait PolicyConfig: Debug + Send + Sync {
    /// Validates every value and builds the policy; errors name the key
    /// inside the table (the loader prefixes `policy.`).
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn PolicyRepresentation>>;

    /// Checks every value without side effects (`psearch check`). The
    /// default builds and drops the component; override it when building
    /// has an effect (opening a connection, moving a robot).
    fn validate(&self, ctx: &BuildContext<'_>) -> Result<()> {
        self.build(ctx).map(drop)
    }
}

/// `[explorer]`: builds an [`Explorer`] for `ctx.policy()`.
#[typetag::serde(tag = "type")]
pub trait ExplorerConfig: Debug + Send + Sync {
    /// Validates every value and builds the explorer; its covariance must
    /// have `ctx.policy()?.n_params()` dimensions.
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Explorer>>;

    /// The rollouts per update this component needs when the config does
    /// not set `rollouts_per_update`, for a policy of `n_params` parameters:
    /// an evolution strategy's default population (CMA-ES: 4 + floor(3 ln
    /// n)). `None` (the default): no preference, and the loop samples one
    /// rollout per update. The updater's preference comes first.
    fn rollouts_per_update(&self, _n_params: usize) -> Option<usize> {
        None
    }

    /// Checks every value without side effects (`psearch check`). The
    /// default builds and drops the component; override it when building
    /// has an effect (opening a connection, moving a robot).
    fn validate(&self, ctx: &BuildContext<'_>) -> Result<()> {
        self.build(ctx).map(drop)
    }
}

/// `[updater]`: builds an [`Updater`].
#[typetag::serde(tag = "type")]
pub trait UpdaterConfig: Debug + Send + Sync {
    /// Validates every value (against `ctx.settings` too, e.g. a count that
    /// may not exceed `reuse_policy`) and builds the updater.
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Updater>>;

    /// The rollouts per update this component needs when the config does
    /// not set `rollouts_per_update`, for a policy of `n_params` parameters:
    /// an evolution strategy's default population (CMA-ES: 4 + floor(3 ln
    /// n)). `None` (the default): no preference, and the loop samples one
    /// rollout per update. The updater's preference comes first.
    fn rollouts_per_update(&self, _n_params: usize) -> Option<usize> {
        None
    }

    /// Checks every value without side effects (`psearch check`). The
    /// default builds and drops the component; override it when building
    /// has an effect (opening a connection, moving a robot).
    fn validate(&self, ctx: &BuildContext<'_>) -> Result<()> {
        self.build(ctx).map(drop)
    }
}

/// `[task]`: builds a [`Task`] for `ctx.policy()`.
#[typetag::serde(tag = "type")]
pub trait TaskConfig: Debug + Send + Sync {
    /// Validates every value and builds the task (a robot task connects
    /// here, or on its first rollout).
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Task>>;

    /// This task's section of a run's report page (`psearch report`), drawn
    /// from the run's recorded parameters: a capability the runner asks
    /// for, never a task's type it compares. `None` (the default): the page
    /// has no section of this task. A robot task must not execute anything
    /// here.
    fn report_section(
        &self,
        _run: &crate::report::RunView<'_>,
    ) -> Result<Option<crate::report::ReportSection>> {
        Ok(None)
    }

    /// Checks every value without side effects (`psearch check`). The
    /// default builds and drops the component; override it when building
    /// has an effect (opening a connection, moving a robot).
    fn validate(&self, ctx: &BuildContext<'_>) -> Result<()> {
        self.build(ctx).map(drop)
    }
}

fn default_reuse_policy() -> usize {
    LoopSettings::DEFAULT.reuse_policy
}
fn default_reuse_exploration() -> usize {
    LoopSettings::DEFAULT.reuse_exploration
}
fn yes() -> bool {
    true
}

/// Stop early once theta has stopped moving: `patience` consecutive updates
/// with |theta_{k+1} - theta_k| <= tol (1 + |theta_k|).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Convergence {
    /// Relative tolerance on the step |theta_{k+1} - theta_k|.
    pub tol: f64,
    /// Consecutive still updates before the run stops.
    pub patience: usize,
}

/// One experiment: the loop's settings and its four components.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Name used in sweep outputs; defaults to the file's stem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default)]
    /// Seed of every random draw (rollout k draws from stream k).
    pub seed: u64,
    /// Rollout budget, evaluations of the mean included.
    pub rollouts: usize,
    /// n: best rollouts so far reused for the policy update.
    #[serde(default = "default_reuse_policy")]
    pub reuse_policy: usize,
    /// m: best rollouts so far reused for the exploration update.
    #[serde(default = "default_reuse_exploration")]
    pub reuse_exploration: usize,
    /// Rollouts per update, sampled from the same mean (executed in
    /// parallel for a simulated task). Unset: the updater's or explorer's
    /// own default ([`UpdaterConfig::rollouts_per_update`], an evolution
    /// strategy's population), else 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollouts_per_update: Option<usize>,
    /// Rollout 0 executes the initial mean without exploration.
    #[serde(default = "yes")]
    pub evaluate_initial: bool,
    /// The last rollout of the budget executes the final mean without exploration.
    #[serde(default)]
    pub evaluate_final: bool,
    /// Stop once this many consecutive rollouts succeed (tasks with a success flag).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_after_successes: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Stop once theta stops moving.
    pub convergence: Option<Convergence>,
    /// Keep the mean's commanded motion within this share of the robot's
    /// limits (tasks that model them): see [`crate::LoopSettings`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_within_limits: Option<f64>,
    /// Explore only within this share of the robot's limits (explorations
    /// that would use more are drawn again): see [`crate::LoopSettings`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explore_within_limits: Option<f64>,
    /// `[policy]`.
    pub policy: Box<dyn PolicyConfig>,
    /// `[explorer]`.
    pub explorer: Box<dyn ExplorerConfig>,
    /// `[updater]`.
    pub updater: Box<dyn UpdaterConfig>,
    /// `[task]`.
    pub task: Box<dyn TaskConfig>,
}

/// A parsed experiment together with the table it came from (after
/// overrides), which is what a run writes out as its resolved config.
#[derive(Debug)]
pub struct LoadedExperiment {
    /// The parsed experiment.
    pub experiment: Experiment,
    /// The TOML table it was parsed from, overrides applied.
    pub table: toml::Table,
    /// Where its relative paths resolve, and --yes / --dry-run.
    pub context: BuildOptions,
    /// The file it was loaded from (empty when parsed from text).
    pub source: PathBuf,
}

impl LoadedExperiment {
    /// The experiment's name: its `name` key, or the file's stem.
    pub fn name(&self) -> String {
        self.experiment.name.clone().unwrap_or_else(|| {
            self.source
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "experiment".into())
        })
    }

    /// The resolved config as TOML text, keys sorted (as a run's config.toml
    /// has always been written, whatever the order in the file).
    pub fn resolved_toml(&self) -> Result<String> {
        fn sorted(t: &toml::Table) -> toml::Table {
            let mut keys: Vec<&String> = t.keys().collect();
            keys.sort();
            keys.into_iter()
                .map(|k| {
                    let v = match &t[k] {
                        toml::Value::Table(inner) => toml::Value::Table(sorted(inner)),
                        toml::Value::Array(a) => toml::Value::Array(
                            a.iter()
                                .map(|v| match v {
                                    toml::Value::Table(inner) => toml::Value::Table(sorted(inner)),
                                    other => other.clone(),
                                })
                                .collect(),
                        ),
                        other => other.clone(),
                    };
                    (k.clone(), v)
                })
                .collect()
        }
        Ok(toml::to_string_pretty(&sorted(&self.table))?)
    }
}

impl Experiment {
    /// Reads `path`, applies `--set KEY=VALUE` overrides, and parses the
    /// result. Errors name the file, the table or key, and the reason.
    /// Every component `type` must be one `registry` holds.
    pub fn load(
        path: &Path,
        overrides: &[String],
        registry: &Registry,
    ) -> Result<LoadedExperiment> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        // Absolute, so a run started as `psearch run config.toml` resolves its
        // relative files from anywhere when it is resumed.
        let parent = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let base_dir = std::path::absolute(parent).map_err(|e| Error::io(parent, e))?;
        let mut loaded = Self::parse_from(
            &text,
            overrides,
            BuildOptions {
                base_dir,
                ..Default::default()
            },
            Some(path),
            registry,
        )?;
        loaded.source = path.to_path_buf();
        Ok(loaded)
    }

    /// Parses TOML text (see [`Experiment::load`]); relative paths resolve
    /// against `context`.
    pub fn parse(
        text: &str,
        overrides: &[String],
        context: BuildOptions,
        registry: &Registry,
    ) -> Result<LoadedExperiment> {
        Self::parse_from(text, overrides, context, None, registry)
    }

    /// Errors in the text name `file`; errors in an override name the override.
    fn parse_from(
        text: &str,
        overrides: &[String],
        context: BuildOptions,
        file: Option<&Path>,
        registry: &Registry,
    ) -> Result<LoadedExperiment> {
        let in_file = |e: Error| match file {
            Some(f) => Error::Config(format!("{}: {e}", f.display())),
            None => e,
        };
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| in_file(Error::Config(e.to_string())))?;
        for o in overrides {
            apply_override(&mut table, o)?;
        }
        let experiment = Self::from_table(&table, registry).map_err(in_file)?;
        Ok(LoadedExperiment {
            experiment,
            table,
            context,
            source: PathBuf::new(),
        })
    }

    fn from_table(table: &toml::Table, registry: &Registry) -> Result<Experiment> {
        // Each component table is deserialized on its own, so that an error
        // inside it names the table (serde reports internally tagged errors
        // without a location).
        for kind in Kind::ALL {
            let c = kind.table();
            match table.get(c) {
                None => return Err(Error::Config(format!("missing table [{c}]"))),
                Some(toml::Value::Table(t)) => {
                    if !t.contains_key("type") {
                        return Err(Error::Config(format!("[{c}]: missing key `type`")));
                    }
                    if let toml::Value::String(name) = &t["type"] {
                        registry.check(kind, name)?;
                    }
                    // `type` first: typetag then reads the rest in place, so an
                    // error inside the component can name its key.
                    let mut ordered = toml::Table::new();
                    ordered.insert("type".into(), t["type"].clone());
                    ordered.extend(
                        t.iter()
                            .filter(|(k, _)| *k != "type")
                            .map(|(k, v)| (k.clone(), v.clone())),
                    );
                    check_component(kind, toml::Value::Table(ordered))?;
                }
                Some(_) => return Err(Error::Config(format!("`{c}` must be a table"))),
            }
        }
        toml::Value::Table(table.clone())
            .try_into::<Experiment>()
            .map_err(|e| Error::Config(e.to_string().trim().to_string()))
    }

    /// Builds the live components (validating every value) and the loop.
    pub fn build(&self, options: &BuildOptions) -> Result<crate::Learner> {
        self.build_inner(options, None)
    }

    /// As [`Experiment::build`], with `task` instead of the one `[task]`
    /// describes (e.g. an offline stand-in for a robot task).
    pub fn build_with_task(
        &self,
        options: &BuildOptions,
        task: Box<dyn Task>,
    ) -> Result<crate::Learner> {
        self.build_inner(options, Some(task))
    }

    fn build_inner(
        &self,
        options: &BuildOptions,
        task: Option<Box<dyn Task>>,
    ) -> Result<crate::Learner> {
        let settings = self.settings()?;
        let policy = self
            .policy
            .build(&BuildContext::new(options, &settings))
            .map_err(|e| e.within("policy"))?;
        initial_movement_is_finite(policy.as_ref())?;
        let settings = self.resolve_batch(settings, policy.as_ref())?;
        let ctx = BuildContext::new(options, &settings).with_policy(policy.as_ref());
        let explorer = self
            .explorer
            .build(&ctx)
            .map_err(|e| e.within("explorer"))?;
        let updater = self.updater.build(&ctx).map_err(|e| e.within("updater"))?;
        let task = match task {
            Some(t) => t,
            None => self.task.build(&ctx).map_err(|e| e.within("task"))?,
        };
        crate::Learner::new(settings, policy, explorer, updater, task)
    }

    /// Checks every value of every component ([`PolicyConfig::validate`]
    /// and the others) and the loop settings, building nothing with an
    /// effect: what `psearch check` runs.
    pub fn validate(&self, options: &BuildOptions) -> Result<()> {
        let settings = self.settings()?;
        let ctx = BuildContext::new(options, &settings);
        self.policy.validate(&ctx).map_err(|e| e.within("policy"))?;
        // The others need the policy's sizes; building a policy has no effect.
        let policy = self.policy.build(&ctx).map_err(|e| e.within("policy"))?;
        let settings = self.resolve_batch(settings, policy.as_ref())?;
        crate::episodic::check_sizes(&settings, policy.as_ref())?;
        initial_movement_is_finite(policy.as_ref())?;
        let ctx = BuildContext::new(options, &settings).with_policy(policy.as_ref());
        self.explorer
            .validate(&ctx)
            .map_err(|e| e.within("explorer"))?;
        self.updater
            .validate(&ctx)
            .map_err(|e| e.within("updater"))?;
        self.task.validate(&ctx).map_err(|e| e.within("task"))
    }

    /// Builds only the policy (for tools that draw or inspect a movement).
    pub fn build_policy(&self, options: &BuildOptions) -> Result<Box<dyn PolicyRepresentation>> {
        let settings = self.settings()?;
        self.policy
            .build(&BuildContext::new(options, &settings))
            .map_err(|e| e.within("policy"))
    }

    /// The loop settings as written, validated; an unset
    /// `rollouts_per_update` is taken as 1 here. [`Experiment::build`] and
    /// [`Experiment::validate`] resolve an unset one for the built policy
    /// with [`Experiment::settings_for`].
    pub fn settings(&self) -> Result<crate::LoopSettings> {
        crate::LoopSettings {
            seed: self.seed,
            rollouts: self.rollouts,
            reuse_policy: self.reuse_policy,
            reuse_exploration: self.reuse_exploration,
            rollouts_per_update: self.rollouts_per_update.unwrap_or(1),
            evaluate_initial: self.evaluate_initial,
            evaluate_final: self.evaluate_final,
            stop_after_successes: self.stop_after_successes,
            convergence: self.convergence,
            mean_within_limits: self.mean_within_limits,
            explore_within_limits: self.explore_within_limits,
        }
        .validated()
    }

    /// The loop settings for `policy`: an unset `rollouts_per_update` is the
    /// updater's preference for this policy's size, else the explorer's
    /// ([`UpdaterConfig::rollouts_per_update`]), else 1.
    pub fn settings_for(&self, policy: &dyn PolicyRepresentation) -> Result<crate::LoopSettings> {
        self.resolve_batch(self.settings()?, policy)
    }

    fn resolve_batch(
        &self,
        settings: crate::LoopSettings,
        policy: &dyn PolicyRepresentation,
    ) -> Result<crate::LoopSettings> {
        if self.rollouts_per_update.is_some() {
            return Ok(settings);
        }
        let n = policy.n_params();
        match self
            .updater
            .rollouts_per_update(n)
            .or_else(|| self.explorer.rollouts_per_update(n))
        {
            Some(b) => crate::LoopSettings {
                rollouts_per_update: b,
                ..settings
            }
            .validated(),
            None => Ok(settings),
        }
    }
}

/// The initial movement must be finite: values that each pass their own
/// check (a stiffness or a goal of 1e308) can still make the integration
/// overflow, and that is a config error, not a failed rollout later.
fn initial_movement_is_finite(policy: &dyn crate::PolicyRepresentation) -> Result<()> {
    let tr = policy
        .rollout(&policy.initial_theta())
        .map_err(|e| e.within("policy"))?;
    let parts = [
        ("position", &tr.positions),
        ("velocity", &tr.velocities),
        ("acceleration", &tr.accelerations),
    ];
    for (what, m) in parts {
        if let Some(i) = m.iter().position(|v| !v.is_finite()) {
            let (t, d) = (i % m.nrows(), i / m.nrows());
            return Err(Error::Config(format!(
                "[policy]: the initial movement's {what} at sample {t}, dimension {d} is {}: \
                 a value of [policy] (stiffness, goal, start, weights, dt) is too large for the integration",
                m[(t, d)]
            )));
        }
    }
    Ok(())
}

/// Appended when the registry holds a `type` that serde does not know: the
/// crate's registering call did not link its typetag impls (a `register`
/// that names the config types from another crate than the one defining them).
pub const UNKNOWN_TYPE_HINT: &str = " (the type is in the registry but its typetag impl is not \
linked: register it from the crate that defines it; see psearch::registry)";

fn check_component(kind: Kind, value: toml::Value) -> Result<()> {
    let name = kind.table();
    let wrap = |e: serde_path_to_error::Error<toml::de::Error>| {
        let path = e.path().to_string();
        let msg = e.into_inner().to_string();
        let msg = msg.split_whitespace().collect::<Vec<_>>().join(" ");
        // The dotted key where serde can tell it (inside a component's table).
        let at_type = path.is_empty() || path == "?" || path == "." || path == "type";
        let mut msg = if at_type {
            format!("[{name}]: {msg}")
        } else {
            format!("{name}.{path}: {msg}")
        };
        // An unknown component `type` (not an unknown value of one of its keys).
        if at_type && msg.contains("unknown variant") {
            msg.push_str(UNKNOWN_TYPE_HINT);
        }
        Error::Config(msg)
    };
    match kind {
        Kind::Policy => serde_path_to_error::deserialize::<_, Box<dyn PolicyConfig>>(value)
            .map(drop)
            .map_err(wrap),
        Kind::Explorer => serde_path_to_error::deserialize::<_, Box<dyn ExplorerConfig>>(value)
            .map(drop)
            .map_err(wrap),
        Kind::Updater => serde_path_to_error::deserialize::<_, Box<dyn UpdaterConfig>>(value)
            .map(drop)
            .map_err(wrap),
        Kind::Task => serde_path_to_error::deserialize::<_, Box<dyn TaskConfig>>(value)
            .map(drop)
            .map_err(wrap),
    }
}

/// Marks an entry of an override list as `--unset KEY` (see [`unset`]); no
/// `--set` assignment starts with it.
const UNSET: char = '\u{0}';

/// `--unset KEY` as an entry of the override list that [`Experiment::load`]
/// and [`apply_override`] take: it removes the dotted key (e.g.
/// `task.reward.announce`), which must exist. The command line puts its
/// `--unset`s before its `--set`s, so a `--set` may then give the key anew.
pub fn unset(key: &str) -> String {
    format!("{UNSET}{key}")
}

/// Applies one `KEY=VALUE` override (dotted keys, e.g. `explorer.beta_0=500`).
/// VALUE is read as a TOML value (`500`, `true`, `[1, 2]`, `"text"`); anything
/// that is not valid TOML is taken as a string. Intermediate tables must
/// exist; the last key may be new (then the schema decides whether it is
/// allowed). An entry made by [`unset`] removes its key instead.
pub fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<()> {
    if let Some(key) = assignment.strip_prefix(UNSET) {
        return remove_key(table, key);
    }
    let bad = |why: &str| Error::Config(format!("--set {assignment}: {why}"));
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| bad("expected KEY=VALUE"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(bad("empty key"));
    }
    let value = parse_value(raw.trim()).map_err(|why| bad(&why))?;
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("split yields at least one part");
    let mut cur = table;
    let mut path = String::new();
    for p in parts {
        path = if path.is_empty() {
            p.to_string()
        } else {
            format!("{path}.{p}")
        };
        cur = match cur.get_mut(p) {
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(bad(&format!("`{path}` is not a table"))),
            None => return Err(bad(&format!("there is no table `{path}`"))),
        };
    }
    cur.insert(last.to_string(), value);
    Ok(())
}

/// `--unset KEY`: removes the dotted key, an error naming it when it (or a
/// table on its way) does not exist.
fn remove_key(table: &mut toml::Table, key: &str) -> Result<()> {
    let bad = |why: String| Error::Config(format!("--unset {key}: {why}"));
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(bad("empty key".into()));
    }
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("split yields at least one part");
    let mut cur = table;
    for (i, p) in parts.iter().enumerate() {
        let path = parts[..=i].join(".");
        cur = match cur.get_mut(*p) {
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(bad(format!("`{path}` is not a table"))),
            None => return Err(bad(format!("there is no table `{path}`"))),
        };
    }
    match cur.remove(last) {
        Some(_) => Ok(()),
        None => Err(bad("the config has no such key".into())),
    }
}

/// A `--set` value: TOML when it parses as TOML; plain text (a name, a
/// path) as a string; an error when it was meant as TOML (it starts like an
/// array, table, quoted string, number or boolean) but does not parse.
fn parse_value(raw: &str) -> std::result::Result<toml::Value, String> {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => Ok(t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_string()))),
        Err(e) => {
            let meant_as_toml = raw.starts_with(['[', '{', '"', '\'', '+', '-', '.'])
                || raw.starts_with(|c: char| c.is_ascii_digit())
                || ["true", "false", "inf", "nan"].contains(&raw);
            if meant_as_toml {
                let why = e.message().trim().to_string();
                Err(format!("the value `{raw}` is not valid TOML ({why})"))
            } else {
                Ok(toml::Value::String(raw.to_string()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_set_nested_values_and_parse_toml_types() {
        let mut t: toml::Table =
            toml::from_str("seed = 1\n[explorer]\ntype = \"x\"\nbeta_0 = 3.0\n").unwrap();
        apply_override(&mut t, "explorer.beta_0=500").unwrap();
        apply_override(&mut t, "seed = 7").unwrap();
        apply_override(&mut t, "explorer.clamp=[0.1, 10]").unwrap();
        apply_override(&mut t, "explorer.name=plain words").unwrap();
        assert_eq!(t["explorer"]["beta_0"].as_integer(), Some(500));
        assert_eq!(t["seed"].as_integer(), Some(7));
        assert_eq!(t["explorer"]["clamp"].as_array().map(|a| a.len()), Some(2));
        assert_eq!(t["explorer"]["name"].as_str(), Some("plain words"));
    }

    #[test]
    fn overrides_refuse_missing_tables_and_malformed_assignments() {
        let mut t: toml::Table = toml::from_str("seed = 1\n").unwrap();
        let e = apply_override(&mut t, "explorer.beta_0=1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no table `explorer`"), "{e}");
        assert!(apply_override(&mut t, "seed").is_err());
        assert!(apply_override(&mut t, "seed.x=1").is_err());
        assert!(apply_override(&mut t, ".a=1").is_err());
        // Meant as TOML but malformed: named, not taken as a string.
        for v in ["[1,", "{a = 1", "\"open", "1e", "-", "1.2.3"] {
            let e = apply_override(&mut t, &format!("seed={v}"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("--set seed={v}")) && e.contains("not valid TOML"),
                "{e}"
            );
        }
        apply_override(&mut t, "seed=some name").unwrap();
        assert_eq!(t["seed"].as_str(), Some("some name"));
    }

    #[test]
    fn unset_removes_a_dotted_key_and_names_a_missing_one() {
        let mut t: toml::Table = toml::from_str(
            "seed = 1\n[task]\ntype = \"x\"\n[task.reward]\nsource = \"udp\"\nannounce = \"a\"\n",
        )
        .unwrap();
        apply_override(&mut t, &unset("task.reward.announce")).unwrap();
        assert!(
            !t["task"]["reward"]
                .as_table()
                .unwrap()
                .contains_key("announce")
        );
        assert_eq!(t["task"]["reward"]["source"].as_str(), Some("udp"));
        apply_override(&mut t, &unset("seed")).unwrap();
        assert!(!t.contains_key("seed"));
        for (key, why) in [
            (
                "task.reward.announce",
                "--unset task.reward.announce: the config has no such key",
            ),
            (
                "task.nothing.x",
                "--unset task.nothing.x: there is no table `task.nothing`",
            ),
            (
                "task.type.x",
                "--unset task.type.x: `task.type` is not a table",
            ),
            ("task..x", "--unset task..x: empty key"),
        ] {
            let e = apply_override(&mut t, &unset(key)).unwrap_err().to_string();
            assert_eq!(e, why);
        }
        // A `--set` never reads as an unset.
        assert!(apply_override(&mut t, "task.reward.announce=b").is_ok());
    }
}
