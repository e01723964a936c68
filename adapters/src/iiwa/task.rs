//! The iiwa as a psearch [`Task`]: plan, gate, confirm, move, measure.

use std::path::Path;
use std::time::Duration;

use psearch_core::{BuildContext, BuildOptions, Outcome, Rewards, Task, TaskConfig, Trajectory};
use serde_json::json;

use super::client::KstClient;
use super::config::{IiwaTaskConfig, SourceKind};
use super::error::{IiwaError, Result};
use super::kinematics::Joints;
use super::operator::{AutoOperator, Operator, TerminalOperator};
use super::plan::{self, JointPlan, PlanReport, PtpPlan, Refusal};
use super::reward::{FileSource, Measurement, Received, Source, UdpSource};
use super::settings::IiwaSettings;

pub use super::stream::MotionLog;

/// The rewards of a measurement: log r = -alpha d^2 at the trajectory sample
/// nearest t_c, -inf (zero reward) elsewhere. Servo time 0 is the start of
/// the movement (trajectory time 0) and sample t is at (t + 1) dt, so t_c
/// maps to [`psearch_core::trajectory::nearest_sample`] (round(t_c / dt) - 1, clamped to the trajectory).
pub fn rewards_for(d_mm: f64, t_c_s: f64, alpha: f64, steps: usize, dt: f64) -> (Vec<f64>, usize) {
    let idx = psearch_core::trajectory::nearest_sample(t_c_s, steps, dt);
    let mut r = vec![f64::NEG_INFINITY; steps];
    if steps > 0 {
        r[idx] = -alpha * d_mm * d_mm;
    }
    (r, idx)
}

/// The label a fault is counted by in a run's summary: the [`IiwaError`]
/// variant's name in kebab case (`Io` is "io", `Timeout` "timeout"), so a new
/// kind of robot error gets its own label without a list to keep up.
fn fault_reason(err: &IiwaError) -> String {
    let debug = format!("{err:?}");
    let mut label = String::new();
    for c in debug.chars().take_while(char::is_ascii_alphanumeric) {
        if c.is_ascii_uppercase() && !label.is_empty() {
            label.push('-');
        }
        label.push(c.to_ascii_lowercase());
    }
    label
}

/// A rollout that ran (or was refused) without a usable measurement: zero
/// reward, a failed rollout of the policy.
pub(crate) fn failed(steps: usize, measurement: serde_json::Value) -> Outcome {
    Outcome {
        rewards: Rewards::Log(vec![f64::NEG_INFINITY; steps]),
        success: Some(false),
        measurement,
    }
}

/// The iiwa 7 R800 over KST: one rollout plans, gates, confirms, moves and
/// measures (see [`Task::execute`]). The connection and the reward source
/// open on first use and are kept between rollouts.
pub struct IiwaTask {
    settings: IiwaSettings,
    operator: Box<dyn Operator>,
    dry_run: bool,
    client: Option<KstClient>,
    source: Option<Source>,
    confirmed: bool,
}

impl IiwaTask {
    /// A task from validated settings. Nothing connects until the first rollout.
    pub fn new(settings: IiwaSettings, operator: Box<dyn Operator>, dry_run: bool) -> Self {
        IiwaTask {
            settings,
            operator,
            dry_run,
            client: None,
            source: None,
            confirmed: false,
        }
    }

    /// Validates `config` (relative paths against `base_dir`) and builds the
    /// task; `assume_yes` is `--yes` (loopback only), `dry_run` goes through
    /// everything but the motion. Nothing connects until the first rollout.
    pub fn from_config(
        config: &IiwaTaskConfig,
        base_dir: &Path,
        assume_yes: bool,
        dry_run: bool,
        operator: Box<dyn Operator>,
    ) -> Result<Self> {
        let options = BuildOptions {
            base_dir: base_dir.to_path_buf(),
            assume_yes,
            dry_run,
            ..Default::default()
        };
        Ok(Self::new(
            IiwaSettings::new(config, &options)?,
            operator,
            dry_run,
        ))
    }

    /// The validated settings the task runs with.
    pub fn settings(&self) -> &IiwaSettings {
        &self.settings
    }

    /// Plans and gates a trajectory (no robot needed).
    pub fn plan(&self, traj: &Trajectory) -> std::result::Result<(JointPlan, PlanReport), Refusal> {
        self.settings.plan(traj)
    }

    fn client(&mut self) -> Result<&mut KstClient> {
        if self.client.is_none() {
            let s = &self.settings;
            self.client = Some(KstClient::connect(
                s.address(),
                s.timeouts(),
                s.envelope().clone(),
            )?);
        }
        self.client
            .as_mut()
            .ok_or_else(|| IiwaError::State("no connection".into()))
    }

    fn source(&mut self) -> Result<&mut Source> {
        if self.source.is_none() {
            let r = self.settings.reward();
            let src = match r.source() {
                SourceKind::Udp => {
                    let listen = r
                        .listen()
                        .ok_or_else(|| IiwaError::config("reward.listen", "missing"))?;
                    Source::Udp(UdpSource::bind(listen, r.announce())?)
                }
                SourceKind::File => Source::File(FileSource {
                    dir: r
                        .dir()
                        .map(Path::to_path_buf)
                        .ok_or_else(|| IiwaError::config("reward.dir", "missing"))?,
                }),
                SourceKind::Manual => Source::Manual,
            };
            self.source = Some(src);
        }
        self.source
            .as_mut()
            .ok_or_else(|| IiwaError::State("no reward source".into()))
    }

    /// Every robot error of a rollout ends here: stops servoing at once,
    /// drops a connection that can no longer be trusted, tells the operator,
    /// and returns the rollout's fault ([`psearch_core::Error::Fault`]): the
    /// run stops without recording a rollout, and `psearch resume` redoes it
    /// with the same parameters. The robot's error stays typed: it is the
    /// fault's source, to downcast to [`IiwaError`].
    fn fault(
        &mut self,
        rollout: usize,
        stage: &str,
        err: IiwaError,
        log: Option<&MotionLog>,
    ) -> psearch_core::Error {
        let wait = self.settings.timeouts().reply.min(Duration::from_secs(1));
        let stopped = match self.client.as_mut() {
            Some(c) if c.is_servoing() => c.abort_servo(wait),
            _ => true,
        };
        let desynced = matches!(
            err,
            IiwaError::Timeout { .. }
                | IiwaError::Disconnected { .. }
                | IiwaError::Malformed { .. }
                | IiwaError::Io { .. }
        );
        if desynced || !stopped {
            // Replies may still be in flight: a new connection is the only
            // way to be sure which reply answers which command.
            self.client = None;
        }
        self.operator.inform(&format!(
            "iiwa rollout {rollout}: {stage} failed: {err}\n  servo {}; {}\n  \
             nothing is recorded for rollout {rollout}: a run stops here, and once the cause is \
             fixed `psearch resume` redoes it with the same parameters",
            if stopped {
                "stopped (or not running)"
            } else {
                "stop NOT acknowledged: check the robot"
            },
            if self.client.is_some() {
                "the connection is kept"
            } else {
                "the connection is closed (restart the KST application on the SmartPad if it has ended)"
            }
        ));
        let mut details = json!({
            "episode": rollout,
            "status": "fault",
            "stage": stage,
            "reason": err.to_string(),
            "servo_stopped": stopped,
        });
        if let Some(log) = log {
            details["servo"] = log.summary();
        }
        psearch_core::Error::fault(
            rollout,
            fault_reason(&err),
            format!("iiwa: {stage} failed"),
            details,
            err,
        )
    }

    fn stream(&mut self, plan: &JointPlan, start: &Joints, log: &mut MotionLog) -> Result<()> {
        let s = &self.settings;
        let schedule = super::stream::Schedule {
            period: plan.period,
            realtime: s.realtime(),
            max_lateness: s.max_lateness(),
            servo: *s.servo(),
        };
        let client = self.client()?;
        super::stream::stream(client, &plan.joints, start, &schedule, log)
    }

    fn outcome_from(
        &self,
        rollout: usize,
        traj: &Trajectory,
        received: Received,
        rejected: Vec<String>,
        base: serde_json::Value,
    ) -> Outcome {
        let r = self.settings.reward();
        let steps = traj.steps();
        let m = &received.measurement;
        let mut meas = base;
        meas["source"] = json!(received.via);
        meas["raw"] = received.raw.clone();
        meas["rejected"] = json!(rejected);
        let d = match m.distance_mm() {
            Ok(d) => d,
            Err(why) => {
                meas["status"] = json!("bad-measurement");
                meas["reason"] = json!(why);
                return failed(steps, meas);
            }
        };
        let last = steps as f64 * traj.dt;
        let t_c = m.t_c_s.or(r.default_t_c_s()).unwrap_or(last);
        let (rewards, idx) = rewards_for(d, t_c, r.alpha(), steps, traj.dt);
        let success = m.caught.unwrap_or(d.abs() <= r.success_distance_mm());
        meas["status"] = json!("ok");
        meas["episode"] = json!(rollout);
        meas["d_mm"] = json!(d);
        meas["t_c_s"] = json!(t_c);
        meas["reward_sample"] = json!(idx);
        meas["log_reward"] = json!(rewards[idx]);
        Outcome {
            rewards: Rewards::Log(rewards),
            success: Some(success),
            measurement: meas,
        }
    }
}

impl Drop for IiwaTask {
    fn drop(&mut self) {
        if let Some(c) = self.client.as_mut()
            && c.is_servoing()
        {
            c.abort_servo(Duration::from_millis(500));
        }
    }
}

/// One rollout in progress: which it is and how long its trajectory is.
#[derive(Debug, Clone, Copy)]
struct Episode {
    /// The rollout index the loop gave.
    rollout: usize,
    /// The episode number on the wire and in the measurement (= rollout).
    episode: u64,
    /// Trajectory samples (the length of the rewards).
    steps: usize,
}

/// A rollout that ended before its measurement: a refusal, a fault, a dry
/// run, or an error that stops the run. [`Task::execute`] returns what it holds.
struct Ended(psearch_core::Result<Outcome>);

/// A step of a rollout: its value, or the rollout's end.
type Step<T> = std::result::Result<T, Ended>;

impl IiwaTask {
    /// A refusal: nothing moved, the rollout fails with zero reward.
    fn refused(&mut self, at: &Episode, what: &str, refusal: Refusal) -> Ended {
        self.operator.inform(&format!(
            "iiwa rollout {}: {what} {refusal}; nothing moved",
            at.rollout
        ));
        Ended(Ok(failed(
            at.steps,
            json!({"episode": at.rollout, "status": "refused", "refusal": refusal}),
        )))
    }

    /// A fault at `stage` (see [`IiwaTask::fault`]) as the rollout's end.
    fn faulted(
        &mut self,
        at: &Episode,
        stage: &str,
        err: IiwaError,
        log: Option<&MotionLog>,
    ) -> Ended {
        Ended(Err(self.fault(at.rollout, stage, err, log)))
    }

    /// Step 1: plan and gate, before anything connects or moves.
    fn plan_or_refuse(&mut self, at: &Episode, traj: &Trajectory) -> Step<(JointPlan, PlanReport)> {
        self.plan(traj)
            .map_err(|refusal| self.refused(at, "trajectory", refusal))
    }

    /// Reads the arm's joints; a failure is a fault at `stage`.
    fn read_joints(&mut self, at: &Episode, log: Option<&MotionLog>) -> Step<Joints> {
        match self.client().and_then(|c| c.joints()) {
            Ok(q) => Ok(q),
            Err(e) => Err(self.faulted(at, "reading the joint positions", e, log)),
        }
    }

    /// Step 3: no move when the arm is within one servo step of the start,
    /// else a checked PTP move (or a refusal).
    fn plan_move_to_start(
        &mut self,
        at: &Episode,
        measured: &Joints,
        start: &Joints,
    ) -> Step<Option<PtpPlan>> {
        let s = &self.settings;
        if s.envelope().check_step(measured, start).is_ok() {
            return Ok(None);
        }
        plan::check_ptp(
            &s.geometry().chain,
            measured,
            start,
            s.limits(),
            s.ptp_relative_velocity(),
        )
        .map(Some)
        .map_err(|refusal| self.refused(at, "move to the start", refusal))
    }

    /// Step 4: the operator sees the summary and confirms (before the first
    /// motion, or before every rollout with `confirm_each_rollout`).
    fn confirm(&mut self, at: &Episode, report: &PlanReport, ptp: Option<&PtpPlan>) -> Step<()> {
        if self.confirmed && !self.settings.confirm_each_rollout() {
            return Ok(());
        }
        let head = format!(
            "iiwa rollout {} (episode {}) on {}{}:",
            at.rollout,
            at.episode,
            self.settings.address(),
            if self.dry_run {
                ", DRY RUN: nothing will move"
            } else {
                ""
            }
        );
        self.operator
            .inform(&format!("{head}\n{}", report.summary(ptp)));
        let q = if self.dry_run {
            "Go on with the dry run?"
        } else {
            "Move the robot?"
        };
        if !self.operator.confirm(q) {
            return Err(Ended(Err(psearch_core::Error::Task(format!(
                "iiwa: the operator declined rollout {}",
                at.rollout
            )))));
        }
        self.confirmed = true;
        Ok(())
    }

    /// Step 5: a dry run ends after the confirmation, with no reward.
    fn dry_run_outcome(at: &Episode, mut base: serde_json::Value) -> Outcome {
        base["status"] = json!("dry-run");
        Outcome {
            rewards: Rewards::Log(vec![f64::NEG_INFINITY; at.steps]),
            success: None,
            measurement: base,
        }
    }

    /// Step 6a: the PTP move to the start at the configured relative speed, if planned.
    fn move_to_start(
        &mut self,
        at: &Episode,
        ptp: Option<&PtpPlan>,
        start: &Joints,
        log: &mut MotionLog,
    ) -> Step<()> {
        let Some(p) = ptp else {
            return Ok(());
        };
        log.ptp = true;
        let rel = self.settings.ptp_relative_velocity();
        let res = self.client().and_then(|c| {
            c.set_relative_velocity(rel)?;
            c.ptp(start, Duration::from_secs_f64(p.expected_s))
        });
        res.map_err(|e| self.faulted(at, "the PTP move to the start", e, Some(log)))
    }

    /// Step 6b: reads the arm again right before servoing (after the PTP, or
    /// after the operator's confirmation): it must be within one servo step
    /// of the start. Returns the pose servoing starts from.
    fn check_at_start(
        &mut self,
        at: &Episode,
        start: &Joints,
        after_ptp: bool,
        log: &MotionLog,
    ) -> Step<Joints> {
        let pose = self.read_joints(at, Some(log))?;
        if let Err(why) = self.settings.envelope().check_step(&pose, start) {
            let e = IiwaError::Unsafe(format!("the arm is not at the start: {why}"));
            let stage = if after_ptp {
                "the PTP move to the start"
            } else {
                "checking the start"
            };
            return Err(self.faulted(at, stage, e, Some(log)));
        }
        Ok(pose)
    }

    /// Step 6c: tells the reward source that the episode begins.
    fn begin_measurement(&mut self, at: &Episode, log: &MotionLog) -> Step<()> {
        let episode = at.episode;
        self.source()
            .and_then(|src| src.begin(episode))
            .map_err(|e| self.faulted(at, "preparing the reward measurement", e, Some(log)))
    }

    /// Step 6d: streams the plan over DirectServo, then tells the reward
    /// source that the motion ended.
    fn servo(
        &mut self,
        at: &Episode,
        plan: &JointPlan,
        start_pose: &Joints,
        log: &mut MotionLog,
    ) -> Step<()> {
        if let Err(e) = self.stream(plan, start_pose, log) {
            return Err(self.faulted(at, "servoing", e, Some(log)));
        }
        if let Some(src) = self.source.as_mut() {
            src.motion_ended(at.episode);
        }
        Ok(())
    }

    /// Step 6e: the servo summary into the measurement, and the joint log
    /// as CSV when `joint_log_dir` is set (a failure to write is reported,
    /// not fatal).
    fn record_motion(&mut self, at: &Episode, base: &mut serde_json::Value, log: &MotionLog) {
        base["servo"] = log.summary();
        let Some(dir) = self.settings.joint_log_dir() else {
            return;
        };
        let path = dir.join(format!("episode-{}.csv", at.episode));
        let res = std::fs::create_dir_all(dir).and_then(|_| log.write_csv(&path));
        match res {
            Ok(()) => base["joint_log"] = json!(path.display().to_string()),
            Err(e) => {
                self.operator.inform(&format!(
                    "iiwa: could not write the joint log {}: {e}",
                    path.display()
                ));
                base["joint_log_error"] = json!(e.to_string());
            }
        }
    }

    /// Step 7: the reward, from outside: the source's measurement, else the
    /// operator's, else a failed rollout without one.
    fn measure(
        &mut self,
        at: &Episode,
        traj: &Trajectory,
        base: serde_json::Value,
        log: &MotionLog,
    ) -> Step<Outcome> {
        let timeout = self.settings.reward().timeout();
        let waited = match self.source() {
            Ok(src) => src.wait(at.episode, timeout),
            Err(e) => return Err(self.faulted(at, "waiting for the measurement", e, Some(log))),
        };
        for r in &waited.rejected {
            self.operator
                .inform(&format!("iiwa: measurement rejected: {r}"));
        }
        let received = match waited.received {
            Some(r) => Some(r),
            None => {
                self.operator.inform(&format!(
                    "iiwa rollout {}: no measurement for episode {} within {:.1} s",
                    at.rollout,
                    at.episode,
                    timeout.as_secs_f64()
                ));
                self.operator
                    .enter_measurement(at.episode)
                    .map(|m: Measurement| Received {
                        raw: serde_json::to_value(&m).unwrap_or_default(),
                        measurement: m,
                        via: "operator",
                    })
            }
        };
        Ok(match received {
            Some(r) => self.outcome_from(at.rollout, traj, r, waited.rejected, base),
            None => {
                let mut m = base;
                m["status"] = json!("no-measurement");
                m["rejected"] = json!(waited.rejected);
                failed(at.steps, m)
            }
        })
    }

    /// A whole rollout, step by step; every step may end it early.
    fn run_rollout(&mut self, traj: &Trajectory, at: &Episode) -> Step<Outcome> {
        let (plan, report) = self.plan_or_refuse(at, traj)?;
        let measured = self.read_joints(at, None)?;
        let start = plan.joints[0];
        let ptp = self.plan_move_to_start(at, &measured, &start)?;
        let mut base = json!({
            "episode": at.rollout,
            "plan": report,
            "ptp": ptp,
            "dry_run": self.dry_run,
        });
        self.confirm(at, &report, ptp.as_ref())?;
        if self.dry_run {
            return Ok(Self::dry_run_outcome(at, base));
        }
        let mut log = MotionLog::default();
        self.move_to_start(at, ptp.as_ref(), &start, &mut log)?;
        let start_pose = self.check_at_start(at, &start, ptp.is_some(), &log)?;
        self.begin_measurement(at, &log)?;
        self.servo(at, &plan, &start_pose, &mut log)?;
        self.record_motion(at, &mut base, &log);
        self.measure(at, traj, base, &log)
    }
}

impl Task for IiwaTask {
    /// Plans and gates `traj`, reads the arm, moves it to the start if
    /// needed, asks the operator, streams the plan and waits for the
    /// measurement.
    ///
    /// - A trajectory the safety gate refuses (or a PTP to its start) is a
    ///   failed rollout of the policy: zero reward, `"status": "refused"`
    ///   and the refusal in the measurement; nothing moves. So is a rollout
    ///   whose measurement never came (`"no-measurement"`: the tracker sent
    ///   none and the operator entered none) or was unusable.
    /// - Every robot error (connecting, a nak, a time-out, a dropped
    ///   connection, lateness, a servo that stopped following its targets,
    ///   an arm not at the start, the reward source)
    ///   is a fault, not a reward: [`psearch_core::Error::Fault`] with the
    ///   robot's [`IiwaError`] as its source and what was known in its
    ///   details. The loop journals it and stops; resume redoes the rollout.
    /// - An operator who declines the summary ends the run with an error.
    /// - A dry run returns a zero-reward `"dry-run"` outcome after the
    ///   confirmation (the CLI never records it as a rollout).
    fn execute(&mut self, traj: &Trajectory, rollout: usize) -> psearch_core::Result<Outcome> {
        let at = Episode {
            rollout,
            episode: rollout as u64,
            steps: traj.steps(),
        };
        self.run_rollout(traj, &at).or_else(|Ended(result)| result)
    }

    /// What the safety gate allows, used: the largest of each joint's peak
    /// speed over its allowed speed and its peak acceleration over the
    /// allowed acceleration, from the plan alone (nothing connects). A plan
    /// the gate refuses uses +inf (whatever the reason: over a speed, out
    /// of reach, outside the workspace), so `explore_within_limits` draws
    /// again instead of spending a rollout on a refusal.
    fn limit_usage(&self, traj: &Trajectory) -> psearch_core::Result<Option<f64>> {
        Ok(Some(match self.plan(traj) {
            Ok((_, report)) => report.limit_usage(self.settings.limits()),
            Err(_) => f64::INFINITY,
        }))
    }
}

/// The policy must move in two dimensions: x and z of the tool (m).
fn check_policy_dims(ctx: &BuildContext<'_>) -> psearch_core::Result<()> {
    let policy = ctx.policy()?;
    if policy.dims() != 2 {
        return Err(psearch_core::Error::Dimension {
            what: "the iiwa task's policy (end-effector x and z)".into(),
            expected: 2,
            got: policy.dims(),
        });
    }
    Ok(())
}

#[typetag::serde(name = "iiwa")]
impl TaskConfig for IiwaTaskConfig {
    /// Checks the config and makes the task, with the terminal as operator
    /// (or one who says yes to everything with `--yes`). Nothing connects
    /// until the first rollout.
    fn build(&self, ctx: &BuildContext<'_>) -> psearch_core::Result<Box<dyn Task>> {
        check_policy_dims(ctx)?;
        let options = ctx.options;
        let operator: Box<dyn Operator> = if options.assume_yes {
            Box::new(AutoOperator::default())
        } else {
            Box::new(TerminalOperator::stdio())
        };
        let settings = IiwaSettings::new(self, options)?;
        Ok(Box::new(IiwaTask::new(settings, operator, options.dry_run)))
    }

    /// The same checks as [`TaskConfig::build`] (policy dimensions, every
    /// value of the table) without making a task: no operator, no socket,
    /// no robot.
    fn validate(&self, ctx: &BuildContext<'_>) -> psearch_core::Result<()> {
        check_policy_dims(ctx)?;
        IiwaSettings::new(self, ctx.options)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::rewards_for;

    #[test]
    fn rewards_sit_at_the_sample_nearest_t_c_in_log_space() {
        // d = 80 mm: exp(-64), kept as -64 (the paper's initial policies).
        let (r, idx) = rewards_for(80.0, 2.0, 0.01, 350, 0.01);
        assert_eq!(idx, 199); // sample t is at (t + 1) dt
        assert!((r[199] + 64.0).abs() < 1e-12);
        assert_eq!(r.iter().filter(|v| v.is_finite()).count(), 1);
        // d = 400 mm underflows exp() but not its log.
        let (r, _) = rewards_for(-400.0, 2.0, 0.01, 350, 0.01);
        assert!((r[199] + 1600.0).abs() < 1e-9);
        assert_eq!(rewards_for(1.0, 0.0, 0.01, 10, 0.01).1, 0);
        assert_eq!(rewards_for(1.0, 99.0, 0.01, 10, 0.01).1, 9);
        assert_eq!(rewards_for(1.0, 0.0149, 0.01, 10, 0.01).1, 0);
        assert_eq!(rewards_for(1.0, 0.0151, 0.01, 10, 0.01).1, 1);
    }
}
