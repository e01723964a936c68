//! The iiwa as a psearch [`Task`]: plan, gate, confirm, move, measure.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use psearch_core::{BuildContext, Outcome, Rewards, Task, TaskConfig, Trajectory};
use serde_json::json;

use super::client::KstClient;
use super::config::{IiwaSettings, IiwaTaskConfig, SourceKind};
use super::error::{IiwaError, Result};
use super::kinematics::{DOF, Joints};
use super::operator::{AutoOperator, Operator, TerminalOperator};
use super::plan::{self, JointPlan, PlanReport, PtpPlan, Refusal};
use super::reward::{FileSource, Measurement, Received, Source, UdpSource};

/// What the servo loop saw.
#[derive(Debug, Clone, Default)]
pub struct MotionLog {
    pub ptp: bool,
    /// Seconds since the start of servoing when each reply came back.
    pub times_s: Vec<f64>,
    pub commanded: Vec<Joints>,
    pub measured: Vec<Joints>,
    pub max_tracking_error_rad: f64,
    pub max_lateness_s: f64,
}

impl MotionLog {
    fn summary(&self) -> serde_json::Value {
        json!({
            "ptp_to_start": self.ptp,
            "samples_sent": self.commanded.len(),
            "samples_acknowledged": self.measured.len(),
            "max_tracking_error_deg": self.max_tracking_error_rad.to_degrees(),
            "max_lateness_ms": self.max_lateness_s * 1e3,
        })
    }

    fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
        write!(out, "t_s")?;
        for j in 1..=DOF {
            write!(out, ",cmd_a{j}")?;
        }
        for j in 1..=DOF {
            write!(out, ",meas_a{j}")?;
        }
        writeln!(out)?;
        for k in 0..self.measured.len() {
            write!(out, "{:.6}", self.times_s[k])?;
            for j in 0..DOF {
                write!(out, ",{:.7}", self.commanded[k][j])?;
            }
            for j in 0..DOF {
                write!(out, ",{:.7}", self.measured[k][j])?;
            }
            writeln!(out)?;
        }
        out.flush()
    }
}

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

fn failed(steps: usize, measurement: serde_json::Value) -> Outcome {
    Outcome {
        rewards: Rewards::Log(vec![f64::NEG_INFINITY; steps]),
        success: Some(false),
        measurement,
    }
}

/// The iiwa 7 R800 over KST.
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

    /// Validates `config` (relative paths against `base_dir`) and builds the task.
    pub fn from_config(
        config: &IiwaTaskConfig,
        base_dir: &Path,
        assume_yes: bool,
        dry_run: bool,
        operator: Box<dyn Operator>,
    ) -> Result<Self> {
        let mut s = config.validate(assume_yes)?;
        s.joint_log_dir = s
            .joint_log_dir
            .map(|d| if d.is_absolute() { d } else { base_dir.join(d) });
        s.reward.dir = s
            .reward
            .dir
            .map(|d| if d.is_absolute() { d } else { base_dir.join(d) });
        Ok(Self::new(s, operator, dry_run))
    }

    pub fn settings(&self) -> &IiwaSettings {
        &self.settings
    }

    /// Plans and gates a trajectory (no robot needed).
    pub fn plan(&self, traj: &Trajectory) -> std::result::Result<(JointPlan, PlanReport), Refusal> {
        let s = &self.settings;
        let p = plan::plan(traj, &s.geometry, &s.limits, s.period)?;
        let report = plan::check(&p, &s.geometry.chain, &s.limits)?;
        Ok((p, report))
    }

    fn client(&mut self) -> Result<&mut KstClient> {
        if self.client.is_none() {
            let s = &self.settings;
            self.client = Some(KstClient::connect(
                s.address,
                s.timeouts,
                s.envelope.clone(),
            )?);
        }
        self.client
            .as_mut()
            .ok_or_else(|| IiwaError::State("no connection".into()))
    }

    fn source(&mut self) -> Result<&mut Source> {
        if self.source.is_none() {
            let r = &self.settings.reward;
            let src = match r.source {
                SourceKind::Udp => {
                    let listen = r
                        .listen
                        .ok_or_else(|| IiwaError::config("reward.listen", "missing"))?;
                    Source::Udp(UdpSource::bind(listen, r.announce)?)
                }
                SourceKind::File => Source::File(FileSource {
                    dir: r
                        .dir
                        .clone()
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

    /// Stops servoing at once, drops a connection that can no longer be
    /// trusted, asks the operator whether the run goes on.
    fn fault(
        &mut self,
        rollout: usize,
        steps: usize,
        stage: &str,
        err: IiwaError,
        log: Option<&MotionLog>,
    ) -> psearch_core::Result<Outcome> {
        let wait = self.settings.timeouts.reply.min(Duration::from_secs(1));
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
        let message = format!(
            "iiwa rollout {rollout}: {stage} failed: {err}\n  servo {}; {}",
            if stopped {
                "stopped (or not running)"
            } else {
                "stop NOT acknowledged: check the robot"
            },
            if self.client.is_some() {
                "the connection is kept"
            } else {
                "the connection is closed; the next rollout reconnects (restart the KST application on the \
                 SmartPad first if it has ended)"
            }
        );
        self.operator.inform(&message);
        if !self.operator.confirm("Continue with the next rollout?") {
            return Err(psearch_core::Error::Task(format!(
                "iiwa: stopped by the operator after rollout {rollout}: {stage} failed: {err}"
            )));
        }
        let mut m = json!({
            "episode": rollout,
            "status": "fault",
            "stage": stage,
            "reason": err.to_string(),
            "servo_stopped": stopped,
        });
        if let Some(log) = log {
            m["servo"] = log.summary();
        }
        Ok(failed(steps, m))
    }

    fn stream(&mut self, plan: &JointPlan, start: &Joints, log: &mut MotionLog) -> Result<()> {
        let realtime = self.settings.realtime;
        let max_late = self.settings.max_lateness;
        let period = plan.period;
        let client = self.client()?;
        client.start_servo(start)?;
        let t0 = Instant::now();
        for (k, q) in plan.joints.iter().enumerate() {
            if realtime {
                let due = t0 + Duration::from_secs_f64(k as f64 * period);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                } else {
                    let late = now - due;
                    log.max_lateness_s = log.max_lateness_s.max(late.as_secs_f64());
                    if late > max_late {
                        return Err(IiwaError::Late {
                            peer: client.peer().to_string(),
                            sample: k,
                            late,
                            allowed: max_late,
                        });
                    }
                }
            }
            log.commanded.push(*q);
            let measured = client.servo(q)?;
            log.times_s.push(t0.elapsed().as_secs_f64());
            log.max_tracking_error_rad = log.max_tracking_error_rad.max((q - measured).amax());
            log.measured.push(measured);
        }
        client.stop_servo()
    }

    fn outcome_from(
        &self,
        rollout: usize,
        traj: &Trajectory,
        received: Received,
        rejected: Vec<String>,
        base: serde_json::Value,
    ) -> Outcome {
        let r = &self.settings.reward;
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
        let t_c = m.t_c_s.or(r.default_t_c_s).unwrap_or(last);
        let (rewards, idx) = rewards_for(d, t_c, r.alpha, steps, traj.dt);
        let success = m.caught.unwrap_or(d.abs() <= r.success_distance_mm);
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

impl Task for IiwaTask {
    fn execute(&mut self, traj: &Trajectory, rollout: usize) -> psearch_core::Result<Outcome> {
        let steps = traj.steps();
        let episode = rollout as u64;
        // 1. Plan and gate, before anything connects or moves.
        let (plan, report) = match self.plan(traj) {
            Ok(p) => p,
            Err(refusal) => {
                self.operator.inform(&format!(
                    "iiwa rollout {rollout}: trajectory {refusal}; nothing moved"
                ));
                return Ok(failed(
                    steps,
                    json!({"episode": rollout, "status": "refused", "refusal": refusal}),
                ));
            }
        };
        // 2. Where the arm is.
        let measured = match self.client().and_then(|c| c.joints()) {
            Ok(q) => q,
            Err(e) => return self.fault(rollout, steps, "reading the joint positions", e, None),
        };
        // 3. The start: close enough for the first servo step, else a PTP move.
        let s = &self.settings;
        let start = plan.joints[0];
        let ptp: Option<PtpPlan> = if s.envelope.check_step(&measured, &start).is_ok() {
            None
        } else {
            match plan::check_ptp(
                &s.geometry.chain,
                &measured,
                &start,
                &s.limits,
                s.ptp_relative_velocity,
            ) {
                Ok(p) => Some(p),
                Err(refusal) => {
                    self.operator.inform(&format!(
                        "iiwa rollout {rollout}: move to the start {refusal}; nothing moved"
                    ));
                    return Ok(failed(
                        steps,
                        json!({"episode": rollout, "status": "refused", "refusal": refusal}),
                    ));
                }
            }
        };
        let base = json!({
            "episode": rollout,
            "plan": report,
            "ptp": ptp,
            "dry_run": self.dry_run,
        });
        // 4. The operator sees the summary and confirms.
        if !self.confirmed || self.settings.confirm_each_rollout {
            let head = format!(
                "iiwa rollout {rollout} (episode {episode}) on {}{}:",
                self.settings.address,
                if self.dry_run {
                    ", DRY RUN: nothing will move"
                } else {
                    ""
                }
            );
            self.operator
                .inform(&format!("{head}\n{}", report.summary(ptp.as_ref())));
            let q = if self.dry_run {
                "Go on with the dry run?"
            } else {
                "Move the robot?"
            };
            if !self.operator.confirm(q) {
                return Err(psearch_core::Error::Task(format!(
                    "iiwa: the operator declined rollout {rollout}"
                )));
            }
            self.confirmed = true;
        }
        // 5. A dry run stops here.
        if self.dry_run {
            let mut m = base;
            m["status"] = json!("dry-run");
            return Ok(Outcome {
                rewards: Rewards::Log(vec![f64::NEG_INFINITY; steps]),
                success: None,
                measurement: m,
            });
        }
        // 6. The motion.
        let mut log = MotionLog::default();
        if let Some(p) = &ptp {
            log.ptp = true;
            let rel = self.settings.ptp_relative_velocity;
            let res = self.client().and_then(|c| {
                c.set_relative_velocity(rel)?;
                c.ptp(&start, Duration::from_secs_f64(p.expected_s))
            });
            if let Err(e) = res {
                return self.fault(rollout, steps, "the PTP move to the start", e, Some(&log));
            }
        }
        // Read the arm again right before servoing (after the PTP, or after
        // the operator's confirmation): it must be within one servo step.
        let start_pose = match self.client().and_then(|c| c.joints()) {
            Ok(q) => q,
            Err(e) => {
                return self.fault(rollout, steps, "reading the joint positions", e, Some(&log));
            }
        };
        if let Err(why) = self.settings.envelope.check_step(&start_pose, &start) {
            let e = IiwaError::Unsafe(format!("the arm is not at the start: {why}"));
            let stage = if ptp.is_some() {
                "the PTP move to the start"
            } else {
                "checking the start"
            };
            return self.fault(rollout, steps, stage, e, Some(&log));
        }
        if let Err(e) = self.source().and_then(|src| src.begin(episode)) {
            return self.fault(
                rollout,
                steps,
                "preparing the reward measurement",
                e,
                Some(&log),
            );
        }
        if let Err(e) = self.stream(&plan, &start_pose, &mut log) {
            return self.fault(rollout, steps, "servoing", e, Some(&log));
        }
        if let Some(src) = self.source.as_mut() {
            src.motion_ended(episode);
        }
        let mut base = base;
        base["servo"] = log.summary();
        if let Some(dir) = &self.settings.joint_log_dir {
            let path = dir.join(format!("episode-{episode}.csv"));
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
        // 7. The reward, from outside.
        let timeout = self.settings.reward.timeout;
        let waited = match self.source() {
            Ok(src) => src.wait(episode, timeout),
            Err(e) => {
                return self.fault(rollout, steps, "waiting for the measurement", e, Some(&log));
            }
        };
        for r in &waited.rejected {
            self.operator
                .inform(&format!("iiwa: measurement rejected: {r}"));
        }
        let received = match waited.received {
            Some(r) => Some(r),
            None => {
                self.operator.inform(&format!(
                    "iiwa rollout {rollout}: no measurement for episode {episode} within {:.1} s",
                    timeout.as_secs_f64()
                ));
                self.operator
                    .enter_measurement(episode)
                    .map(|m: Measurement| Received {
                        raw: serde_json::to_value(&m).unwrap_or_default(),
                        measurement: m,
                        via: "operator",
                    })
            }
        };
        match received {
            Some(r) => Ok(self.outcome_from(rollout, traj, r, waited.rejected, base)),
            None => {
                let mut m = base;
                m["status"] = json!("no-measurement");
                m["rejected"] = json!(waited.rejected);
                Ok(failed(steps, m))
            }
        }
    }
}

#[typetag::serde(name = "iiwa")]
impl TaskConfig for IiwaTaskConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> psearch_core::Result<Box<dyn Task>> {
        let policy = ctx.policy()?;
        let options = ctx.options;
        if policy.dims() != 2 {
            return Err(psearch_core::Error::Dimension {
                what: "the iiwa task's policy (end-effector x and z)".into(),
                expected: 2,
                got: policy.dims(),
            });
        }
        let operator: Box<dyn Operator> = if options.assume_yes {
            Box::new(AutoOperator::default())
        } else {
            Box::new(TerminalOperator::stdio())
        };
        let task = IiwaTask::from_config(
            self,
            &options.base_dir,
            options.assume_yes,
            options.dry_run,
            operator,
        )?;
        Ok(Box::new(task))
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
