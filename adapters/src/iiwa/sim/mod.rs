//! A virtual iiwa that answers the KST subset psearch uses, on loopback only.
//!
//! - joint state (`getJointsPositions`), `jRelVel`, `jp` targets;
//! - PTP moves (`doPTPinJS`) that take the time the real robot would take at
//!   the relative speed (scaled by [`SimOptions::ptp_time_scale`]);
//! - DirectServo (`startDirectServoJoints`, `jp`/`jpJP`/`jf`,
//!   `stopDirectServoJoints`) with a first-order lag of
//!   [`SimOptions::servo_time_constant_s`] and the velocity limits;
//! - `nak` for targets outside the joint limits, for servo targets that jump,
//!   and for commands that do not fit the state;
//! - faults tests switch on ([`Faults`]): slow replies, silence, a dropped
//!   connection, a nak at a given servo sample, a PTP that never ends;
//! - a [`Camera`] that sees the executed motion and sends the measurement
//!   datagram a tracker would send.
//!
//! Like the real server it serves one client at a time; unlike it, it
//! accepts a new client after one disconnects (until `end`).

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Vector3;

use super::error::{IiwaError, Result};
use super::kinematics::{Chain, DOF, Joints, joints_from_deg, position_limits, velocity_limits};
use super::protocol::{Command, encode_values_reply};
use super::reward::{Announcement, Measurement};

/// Where the virtual camera listens for episode announcements by default.
pub const DEFAULT_CAMERA_ADDR: &str = "127.0.0.1:30002";

/// Faults a test can switch on (all off by default). Sample numbers count
/// servo targets from 0 within one servo session.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Replies are sent this late ...
    pub reply_delay: Duration,
    /// ... from this servo sample on (`None`: every reply, from the start).
    pub delay_from_sample: Option<usize>,
    /// From this servo sample on, the sim executes commands but never replies.
    pub silent_from_sample: Option<usize>,
    /// At this servo sample the sim closes the connection (the robot stops).
    pub disconnect_at_sample: Option<usize>,
    /// This servo sample is refused with `nak`.
    pub nak_at_sample: Option<usize>,
    /// `doPTPinJS` acknowledges but the motion never reports its end.
    pub ptp_never_finishes: bool,
}

/// The motion the virtual robot executed during one servo session.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedMotion {
    /// The episode announced for it, if any.
    pub episode: Option<u64>,
    /// Seconds since `startDirectServoJoints`; the first entry is 0.
    pub times_s: Vec<f64>,
    /// Measured joints at those times.
    pub joints: Vec<Joints>,
    /// The cup (tool point) in the base frame (m), by forward kinematics.
    pub cup_m: Vec<Vector3<f64>>,
}

impl ExecutedMotion {
    /// The cup position at `t` (s), linearly interpolated, clamped to the ends.
    pub fn cup_at(&self, t: f64) -> Option<Vector3<f64>> {
        let n = self.times_s.len();
        if n == 0 {
            return None;
        }
        if t <= self.times_s[0] {
            return Some(self.cup_m[0]);
        }
        for k in 1..n {
            if t <= self.times_s[k] {
                let (t0, t1) = (self.times_s[k - 1], self.times_s[k]);
                let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 };
                return Some(self.cup_m[k - 1] * (1.0 - w) + self.cup_m[k] * w);
            }
        }
        Some(self.cup_m[n - 1])
    }
}

impl ExecutedMotion {
    /// The cup's executed path as a policy-space trajectory for a task
    /// simulation: x and z of `cup - origin` (the task config's `origin_m`),
    /// sampled at (t + 1) dt from servo start until the motion's end, with
    /// central-difference velocities and accelerations. `None` without motion.
    pub fn to_trajectory(&self, origin: Vector3<f64>, dt: f64) -> Option<psearch_core::Trajectory> {
        let end = *self.times_s.last()?;
        if !(dt > 0.0 && dt.is_finite()) || end <= 0.0 {
            return None;
        }
        let steps = (end / dt + 1e-9).floor() as usize;
        if steps < 2 {
            return None;
        }
        let mut traj = psearch_core::Trajectory::zeros(steps, 2, dt);
        let at = |t: f64| self.cup_at(t).map(|p| p - origin);
        for k in 0..steps {
            let p = at((k + 1) as f64 * dt)?;
            traj.positions[(k, 0)] = p.x;
            traj.positions[(k, 1)] = p.z;
        }
        for k in 0..steps {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(steps - 1));
            let span = (b - a) as f64 * dt;
            for d in 0..2 {
                traj.velocities[(k, d)] = (traj.positions[(b, d)] - traj.positions[(a, d)]) / span;
            }
        }
        for k in 0..steps {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(steps - 1));
            let span = (b - a) as f64 * dt;
            for d in 0..2 {
                traj.accelerations[(k, d)] =
                    (traj.velocities[(b, d)] - traj.velocities[(a, d)]) / span;
            }
        }
        Some(traj)
    }
}

/// What a tracker reports for one episode (mm, s from servo start).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub t_c_s: f64,
    pub ball_mm: [f64; 3],
    pub cup_mm: [f64; 3],
    pub caught: Option<bool>,
}

/// The virtual camera: sees the executed motion, reports the measurement.
///
/// The ball-in-cup physics simulation plugs in here: it receives the cup's
/// path (`motion.cup_m` at `motion.times_s`) and returns where ball and cup
/// were at t_c.
pub trait Camera: Send {
    /// `None`: the camera saw nothing (no datagram is sent).
    fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation>;
}

/// A stand-in camera: the "ball" sits still at `target_mm`, t_c is fixed,
/// and d is the distance from the cup at t_c to the target.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetCamera {
    pub target_mm: [f64; 3],
    pub t_c_s: f64,
    /// |d| below this counts as caught.
    pub catch_radius_mm: f64,
}

impl Default for TargetCamera {
    fn default() -> Self {
        TargetCamera {
            // 80 mm beyond (+x) where the demonstration of
            // experiments/iiwa/ball-in-cup-virtual.toml puts the cup at 2 s,
            // like the paper's initial policies that miss by ~80 mm.
            target_mm: [400.0, 0.0, 1112.0],
            t_c_s: 2.0,
            catch_radius_mm: 15.0,
        }
    }
}

impl Camera for TargetCamera {
    fn observe(&mut self, motion: &ExecutedMotion) -> Option<Observation> {
        let cup = motion.cup_at(self.t_c_s)? * 1000.0;
        let d = (cup - Vector3::from(self.target_mm)).norm();
        Some(Observation {
            t_c_s: self.t_c_s,
            ball_mm: self.target_mm,
            cup_mm: [cup.x, cup.y, cup.z],
            caught: Some(d < self.catch_radius_mm),
        })
    }
}

/// How the virtual robot behaves.
pub struct SimOptions {
    /// Where the arm stands when the sim starts.
    pub initial_joints: Joints,
    /// DirectServo smoothing: first-order lag (s).
    pub servo_time_constant_s: f64,
    /// PTP durations are multiplied by this (1 = real time).
    pub ptp_time_scale: f64,
    /// Tool point in the flange frame (m), for the camera's cup position.
    pub tool_offset_m: [f64; 3],
    /// The camera, if any.
    pub camera: Option<Box<dyn Camera>>,
    /// Where the camera listens for episode announcements (loopback).
    pub camera_listen: Option<SocketAddr>,
    pub faults: Faults,
    /// Commands kept in the log for tests (older ones are dropped).
    pub max_log: usize,
}

impl Default for SimOptions {
    /// Real-time PTP, 40 ms servo lag, the stand-in [`TargetCamera`] on
    /// [`DEFAULT_CAMERA_ADDR`], the arm at the default nominal posture.
    fn default() -> Self {
        SimOptions {
            initial_joints: joints_from_deg(&super::config::DEFAULT_NOMINAL_POSTURE_DEG),
            servo_time_constant_s: 0.04,
            ptp_time_scale: 1.0,
            tool_offset_m: super::config::DEFAULT_TOOL_OFFSET_M,
            camera: Some(Box::new(TargetCamera::default())),
            camera_listen: DEFAULT_CAMERA_ADDR.parse().ok(),
            faults: Faults::default(),
            max_log: 200_000,
        }
    }
}

impl SimOptions {
    /// The virtual robot for an experiment's `[task]`: its tool offset (so
    /// the camera sees the cup where the task puts it), the arm at its
    /// nominal posture; otherwise the defaults.
    pub fn for_task(task: &super::config::IiwaTaskConfig) -> Self {
        SimOptions {
            initial_joints: joints_from_deg(&task.nominal_posture_deg),
            tool_offset_m: task.tool_offset_m,
            ..Default::default()
        }
    }

    /// No camera, instant-ish PTP moves: what most tests want.
    pub fn for_tests() -> Self {
        SimOptions {
            ptp_time_scale: 0.01,
            camera: None,
            camera_listen: None,
            ..Default::default()
        }
    }

    #[must_use]
    pub fn with_camera(mut self, camera: Box<dyn Camera>, listen: SocketAddr) -> Self {
        self.camera = Some(camera);
        self.camera_listen = Some(listen);
        self
    }
}

struct Servo {
    target: Joints,
    last_update: Instant,
    start: Instant,
    samples: usize,
    times: Vec<f64>,
    joints: Vec<Joints>,
}

struct Robot {
    q: Joints,
    rel_vel: f64,
    ptp_target: Option<Joints>,
    servo: Option<Servo>,
}

struct Shared {
    chain: Chain,
    tau: f64,
    ptp_scale: f64,
    max_log: usize,
    faults: Mutex<Faults>,
    robot: Mutex<Robot>,
    log: Mutex<Vec<String>>,
    camera: Mutex<Option<Box<dyn Camera>>>,
    pending: Mutex<Option<(u64, Option<SocketAddr>)>>,
    observations: Mutex<Vec<Measurement>>,
    shutdown: AtomicBool,
    connections: AtomicUsize,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Robot {
    /// Advances the servo lag to `now`.
    fn advance(&mut self, now: Instant, tau: f64) {
        let Some(s) = self.servo.as_mut() else {
            return;
        };
        let dt = now.saturating_duration_since(s.last_update).as_secs_f64();
        s.last_update = now;
        if dt <= 0.0 {
            return;
        }
        let a = 1.0 - (-dt / tau).exp();
        let vmax = velocity_limits();
        for i in 0..DOF {
            let step = (a * (s.target[i] - self.q[i])).clamp(-vmax[i] * dt, vmax[i] * dt);
            self.q[i] += step;
        }
    }
}

fn within_limits(q: &Joints) -> bool {
    let lim = position_limits();
    (0..DOF).all(|i| q[i].is_finite() && q[i].abs() <= lim[i])
}

/// A running virtual robot (for tests; [`serve`] runs one in the foreground).
pub struct SimHandle {
    addr: SocketAddr,
    camera_addr: Option<SocketAddr>,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl SimHandle {
    /// The address the KST server listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Where the camera takes announcements.
    pub fn camera_addr(&self) -> Option<SocketAddr> {
        self.camera_addr
    }

    pub fn set_faults(&self, faults: Faults) {
        *lock(&self.shared.faults) = faults;
    }

    /// Every command line received, oldest first.
    pub fn commands(&self) -> Vec<String> {
        lock(&self.shared.log).clone()
    }

    pub fn clear_commands(&self) {
        lock(&self.shared.log).clear();
    }

    /// The current joint angles.
    pub fn joints(&self) -> Joints {
        let mut r = lock(&self.shared.robot);
        r.advance(Instant::now(), self.shared.tau);
        r.q
    }

    /// Puts the arm somewhere (as if moved by hand).
    pub fn set_joints(&self, q: Joints) {
        lock(&self.shared.robot).q = q;
    }

    pub fn is_servoing(&self) -> bool {
        lock(&self.shared.robot).servo.is_some()
    }

    /// Clients accepted so far.
    pub fn connections(&self) -> usize {
        self.shared.connections.load(Ordering::SeqCst)
    }

    /// The measurements the camera has sent.
    pub fn observations(&self) -> Vec<Measurement> {
        lock(&self.shared.observations).clone()
    }

    /// Whether `end` was received (or shutdown called).
    pub fn is_shut_down(&self) -> bool {
        self.shared.shutdown.load(Ordering::SeqCst)
    }

    /// Stops the sim and waits for its threads.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }

    /// Blocks until a client sends `end` (or the sim is shut down).
    pub fn wait(mut self) {
        while !self.shared.shutdown.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        self.stop();
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.stop();
    }
}

fn check_loopback(what: &str, addr: &SocketAddr) -> Result<()> {
    if addr.ip().is_loopback() {
        Ok(())
    } else {
        Err(IiwaError::config(
            what,
            format!("the virtual iiwa listens on loopback only (127.0.0.1 or ::1), got {addr}"),
        ))
    }
}

/// Starts a virtual iiwa on `listen` (loopback only; port 0 picks one).
pub fn spawn(listen: SocketAddr, options: SimOptions) -> Result<SimHandle> {
    check_loopback("listen", &listen)?;
    if !(options.servo_time_constant_s.is_finite() && options.servo_time_constant_s > 0.0) {
        return Err(IiwaError::config("servo_time_constant_s", "must be > 0"));
    }
    if !(options.ptp_time_scale.is_finite() && options.ptp_time_scale >= 0.0) {
        return Err(IiwaError::config("ptp_time_scale", "must be >= 0"));
    }
    if !within_limits(&options.initial_joints) {
        return Err(IiwaError::config(
            "initial_joints",
            "outside the joint limits",
        ));
    }
    let listener =
        TcpListener::bind(listen).map_err(|e| IiwaError::io(format!("binding {listen}"), e))?;
    let addr = listener
        .local_addr()
        .map_err(|e| IiwaError::io(format!("{listen}"), e))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| IiwaError::io(format!("{addr}: socket options"), e))?;
    let camera_socket = match options.camera_listen {
        Some(c) => {
            check_loopback("camera_listen", &c)?;
            let s = UdpSocket::bind(c)
                .map_err(|e| IiwaError::io(format!("camera: binding UDP {c}"), e))?;
            s.set_read_timeout(Some(Duration::from_millis(50)))
                .map_err(|e| IiwaError::io("camera socket", e))?;
            Some(s)
        }
        None => None,
    };
    let camera_addr = camera_socket.as_ref().and_then(|s| s.local_addr().ok());
    let t = options.tool_offset_m;
    let shared = Arc::new(Shared {
        chain: Chain::new(Vector3::new(t[0], t[1], t[2])),
        tau: options.servo_time_constant_s,
        ptp_scale: options.ptp_time_scale,
        max_log: options.max_log,
        faults: Mutex::new(options.faults),
        robot: Mutex::new(Robot {
            q: options.initial_joints,
            rel_vel: 0.1,
            ptp_target: None,
            servo: None,
        }),
        log: Mutex::new(Vec::new()),
        camera: Mutex::new(options.camera),
        pending: Mutex::new(None),
        observations: Mutex::new(Vec::new()),
        shutdown: AtomicBool::new(false),
        connections: AtomicUsize::new(0),
    });
    let mut threads = Vec::new();
    let s = shared.clone();
    threads.push(std::thread::spawn(move || accept_loop(listener, s)));
    if let Some(sock) = camera_socket {
        let s = shared.clone();
        threads.push(std::thread::spawn(move || camera_loop(sock, s)));
    }
    Ok(SimHandle {
        addr,
        camera_addr,
        shared,
        threads,
    })
}

/// Runs a virtual iiwa on `listen` in the foreground until a client sends
/// `end`. This is what `psearch iiwa-sim --listen 127.0.0.1:PORT` calls.
pub fn serve(listen: SocketAddr, options: SimOptions) -> Result<()> {
    let handle = spawn(listen, options)?;
    eprintln!(
        "virtual iiwa: KST server on {}{}",
        handle.addr(),
        handle
            .camera_addr()
            .map(|c| format!(", camera announcements on udp {c}"))
            .unwrap_or_default()
    );
    handle.wait();
    Ok(())
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    while !shared.shutdown.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                shared.connections.fetch_add(1, Ordering::SeqCst);
                let _ = serve_client(stream, &shared);
                // The connection is gone: the robot stops servoing.
                end_servo(&shared, false);
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

fn camera_loop(socket: UdpSocket, shared: Arc<Shared>) {
    let mut buf = [0u8; 2048];
    while !shared.shutdown.load(Ordering::SeqCst) {
        if let Ok((n, from)) = socket.recv_from(&mut buf)
            && let Ok(a) = serde_json::from_slice::<Announcement>(&buf[..n])
            && a.event == "start"
        {
            let reply_to = a
                .reply_to
                .as_deref()
                .and_then(|r| r.parse().ok())
                .or(Some(from));
            *lock(&shared.pending) = Some((a.episode, reply_to));
        }
    }
}

/// Ends a servo session: the arm settles on the last target, the camera
/// reports (when `observe`).
fn end_servo(shared: &Shared, observe: bool) {
    let servo = {
        let mut r = lock(&shared.robot);
        r.advance(Instant::now(), shared.tau);
        let s = r.servo.take();
        if observe && let Some(s) = &s {
            // A stopped servo settles on its last target.
            r.q = s.target;
        }
        s
    };
    let Some(s) = servo else {
        return;
    };
    if !observe {
        return;
    }
    let pending = lock(&shared.pending).take();
    let motion = ExecutedMotion {
        episode: pending.map(|p| p.0),
        cup_m: s
            .joints
            .iter()
            .map(|q| shared.chain.tool(q).translation.vector)
            .collect(),
        times_s: s.times,
        joints: s.joints,
    };
    let obs = lock(&shared.camera)
        .as_mut()
        .and_then(|c| c.observe(&motion));
    if let (Some(o), Some((episode, Some(to)))) = (obs, pending) {
        let b = nalgebra::Vector3::from(o.ball_mm);
        let c = nalgebra::Vector3::from(o.cup_mm);
        let d = (b - c).norm();
        let m = Measurement {
            episode,
            t_c_s: Some(o.t_c_s),
            d_mm: Some(if o.ball_mm[0] < o.cup_mm[0] { -d } else { d }),
            ball_mm: Some(o.ball_mm),
            cup_mm: Some(o.cup_mm),
            caught: o.caught,
        };
        if let (Ok(bytes), Ok(sock)) = (serde_json::to_vec(&m), UdpSocket::bind("127.0.0.1:0")) {
            let _ = sock.send_to(&bytes, to);
        }
        lock(&shared.observations).push(m);
    }
}

enum Action {
    Reply(String),
    Silent,
    Close,
    /// PTP: `done` now, the motion, then `done` again (unless it never ends).
    Ptp {
        duration: Duration,
        target: Joints,
    },
}

const DONE: &str = "done\n";
const NAK: &str = "nak\n";

fn serve_client(mut stream: TcpStream, shared: &Shared) -> std::io::Result<()> {
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(Duration::from_millis(20)))?;
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 4096];
    let mut silent = false;
    loop {
        if shared.shutdown.load(Ordering::SeqCst) {
            return Ok(());
        }
        let Some(pos) = buf.iter().position(|&b| b == b'\n') else {
            if buf.len() > 65536 {
                return Ok(()); // a client that never ends its line
            }
            match stream.read(&mut chunk) {
                Ok(0) => return Ok(()),
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(e),
            }
            continue;
        };
        let raw: Vec<u8> = buf.drain(..=pos).collect();
        let line = String::from_utf8_lossy(&raw)
            .trim_end_matches(['\n', '\r'])
            .to_string();
        {
            let mut log = lock(&shared.log);
            if log.len() >= shared.max_log {
                log.remove(0);
            }
            log.push(line.clone());
        }
        let faults = lock(&shared.faults).clone();
        let action = handle(&line, shared, &faults, &mut silent);
        let delayed = match faults.delay_from_sample {
            None => true,
            Some(n) => lock(&shared.robot)
                .servo
                .as_ref()
                .is_some_and(|s| s.samples > n),
        };
        let reply = |stream: &mut TcpStream, text: &str| -> std::io::Result<()> {
            if delayed && !faults.reply_delay.is_zero() {
                std::thread::sleep(faults.reply_delay);
            }
            stream.write_all(text.as_bytes())
        };
        match action {
            Action::Reply(text) => {
                if !silent {
                    reply(&mut stream, &text)?;
                }
            }
            Action::Silent => {}
            Action::Close => return Ok(()),
            Action::Ptp { duration, target } => {
                if !silent {
                    reply(&mut stream, DONE)?;
                }
                let start = Instant::now();
                let q0 = lock(&shared.robot).q;
                while start.elapsed() < duration {
                    if shared.shutdown.load(Ordering::SeqCst) {
                        return Ok(());
                    }
                    let w = (start.elapsed().as_secs_f64() / duration.as_secs_f64()).min(1.0);
                    lock(&shared.robot).q = q0 + (target - q0) * w;
                    std::thread::sleep(Duration::from_millis(2).min(duration));
                }
                if faults.ptp_never_finishes {
                    continue;
                }
                lock(&shared.robot).q = target;
                if !silent {
                    reply(&mut stream, DONE)?;
                }
            }
        }
    }
}

fn handle(line: &str, shared: &Shared, faults: &Faults, silent: &mut bool) -> Action {
    let Ok(cmd) = Command::decode(line) else {
        return Action::Reply(NAK.into());
    };
    let now = Instant::now();
    match cmd {
        Command::GetJointsPositions => {
            let mut r = lock(&shared.robot);
            r.advance(now, shared.tau);
            Action::Reply(encode_values_reply(r.q.as_slice()))
        }
        Command::RelVel(v) => {
            if v > 0.0 && v <= 1.0 {
                lock(&shared.robot).rel_vel = v;
                Action::Reply(DONE.into())
            } else {
                Action::Reply(NAK.into())
            }
        }
        Command::JointTarget(q) => {
            let servoing = lock(&shared.robot).servo.is_some();
            if servoing {
                servo_sample(Joints::from_column_slice(&q), shared, faults, silent, false)
            } else {
                let q = Joints::from_column_slice(&q);
                if within_limits(&q) {
                    lock(&shared.robot).ptp_target = Some(q);
                    Action::Reply(DONE.into())
                } else {
                    Action::Reply(NAK.into())
                }
            }
        }
        Command::DoPtpInJs => {
            let mut r = lock(&shared.robot);
            match (r.servo.is_some(), r.ptp_target.take()) {
                (false, Some(target)) => {
                    let vmax = velocity_limits();
                    let secs = (0..DOF)
                        .map(|i| (target[i] - r.q[i]).abs() / (r.rel_vel * vmax[i]))
                        .fold(0.0, f64::max);
                    // Acceleration and deceleration phases make it ~ 1.5x the cruise time.
                    let duration = Duration::from_secs_f64((1.5 * secs + 0.05) * shared.ptp_scale);
                    Action::Ptp { duration, target }
                }
                _ => Action::Reply(NAK.into()),
            }
        }
        Command::StartServo => {
            let mut r = lock(&shared.robot);
            if r.servo.is_some() {
                return Action::Reply(NAK.into());
            }
            let q = r.q;
            r.servo = Some(Servo {
                target: q,
                last_update: now,
                start: now,
                samples: 0,
                times: vec![0.0],
                joints: vec![q],
            });
            Action::Reply(DONE.into())
        }
        Command::ServoTargetMeasured(q) => {
            servo_sample(Joints::from_column_slice(&q), shared, faults, silent, true)
        }
        Command::ServoTargetNoReply(q) => {
            let _ = servo_sample(Joints::from_column_slice(&q), shared, faults, silent, false);
            Action::Silent
        }
        Command::StopServo => {
            if lock(&shared.robot).servo.is_none() {
                return Action::Reply(NAK.into());
            }
            end_servo(shared, true);
            Action::Reply(DONE.into())
        }
        Command::End => {
            shared.shutdown.store(true, Ordering::SeqCst);
            Action::Close
        }
    }
}

/// The largest servo step the virtual controller accepts: 50 ms at full speed.
const MAX_SERVO_JUMP_S: f64 = 0.05;

fn servo_sample(
    target: Joints,
    shared: &Shared,
    faults: &Faults,
    silent: &mut bool,
    measured: bool,
) -> Action {
    let now = Instant::now();
    let mut r = lock(&shared.robot);
    r.advance(now, shared.tau);
    let q_now = r.q;
    let Some(s) = r.servo.as_mut() else {
        return Action::Reply(NAK.into());
    };
    let n = s.samples;
    s.samples += 1;
    if faults.disconnect_at_sample == Some(n) {
        return Action::Close;
    }
    if faults.silent_from_sample == Some(n) {
        *silent = true;
    }
    if faults.nak_at_sample == Some(n) {
        return Action::Reply(NAK.into());
    }
    let vmax = velocity_limits();
    let jump = (0..DOF).any(|i| (target[i] - s.target[i]).abs() > vmax[i] * MAX_SERVO_JUMP_S);
    if !within_limits(&target) || jump {
        return Action::Reply(NAK.into());
    }
    s.target = target;
    s.times.push(now.duration_since(s.start).as_secs_f64());
    s.joints.push(q_now);
    if measured {
        Action::Reply(encode_values_reply(q_now.as_slice()))
    } else {
        Action::Reply(DONE.into())
    }
}
