//! A KST client over TCP: one command at a time, every reply awaited with a
//! time-out, and a wire guard that refuses to send any joint target outside
//! the position envelope or further from the previous servo target than one
//! servo period allows.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use psearch_core::error::check;

use super::config::{checked, in_open_closed};
use super::error::{IiwaError, Result};
use super::kinematics::{DOF, Joints, position_limits, velocity_limits};
use super::protocol::{Command, Reply, parse_reply};

/// Longest reply line accepted (a joint line is ~200 bytes).
const MAX_LINE: usize = 4096;

/// Time-outs of the connection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// Establishing the TCP connection.
    pub connect: Duration,
    /// Any ordinary reply (done, nak, joints), servo samples included.
    pub reply: Duration,
    /// The second `done` of `doPTPinJS` (the end of the motion), measured
    /// beyond the planned duration of the move.
    pub ptp_margin: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            connect: Duration::from_secs(5),
            reply: Duration::from_millis(500),
            ptp_margin: Duration::from_secs(10),
        }
    }
}

/// What may go onto the wire: joint positions inside the limits less a
/// margin, and servo targets at most `max_step` (per joint) from the previous
/// one. The fields are private: [`Envelope::iiwa7`] checks its arguments,
/// so the wire guard is never looser than the robot's limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    lower: Joints,
    upper: Joints,
    max_step: Joints,
}

impl Envelope {
    /// The iiwa 7 envelope: limits less `margin` (rad, in [0, 30] deg),
    /// steps of at most `velocity_fraction` (in (0, 1]) of the velocity
    /// limit over one `period` (s, in [0.001, 0.05]).
    pub fn iiwa7(margin: f64, velocity_fraction: f64, period: f64) -> Result<Self> {
        checked(check::in_range("margin", margin, 0.0, 30f64.to_radians()))?;
        in_open_closed("velocity_fraction", velocity_fraction, 0.0, 1.0)?;
        checked(check::in_range("period", period, 0.001, 0.05))?;
        let lim = position_limits();
        Ok(Envelope {
            lower: lim.map(|l| -(l - margin)),
            upper: lim.map(|l| l - margin),
            max_step: velocity_limits() * (velocity_fraction * period),
        })
    }

    /// The smallest angle each joint may be sent (rad).
    pub fn lower(&self) -> &Joints {
        &self.lower
    }

    /// The largest angle each joint may be sent (rad).
    pub fn upper(&self) -> &Joints {
        &self.upper
    }

    /// The largest change of each joint between two servo targets (rad).
    pub fn max_step(&self) -> &Joints {
        &self.max_step
    }

    /// `Ok` when every joint of `q` is finite and inside [lower, upper];
    /// otherwise the first joint that is not, with its angle.
    pub fn check_position(&self, q: &Joints) -> std::result::Result<(), String> {
        for i in 0..DOF {
            if !q[i].is_finite() || q[i] < self.lower[i] || q[i] > self.upper[i] {
                return Err(format!(
                    "A{} target {:.6} rad ({:.3} deg) is outside [{:.3}, {:.3}] deg",
                    i + 1,
                    q[i],
                    q[i].to_degrees(),
                    self.lower[i].to_degrees(),
                    self.upper[i].to_degrees()
                ));
            }
        }
        Ok(())
    }

    /// `Ok` when no joint moves more than [`Envelope::max_step`] from
    /// `from` to `to`; otherwise the first joint that does.
    pub fn check_step(&self, from: &Joints, to: &Joints) -> std::result::Result<(), String> {
        for i in 0..DOF {
            let step = (to[i] - from[i]).abs();
            if step.is_nan() || step > self.max_step[i] + 1e-12 {
                return Err(format!(
                    "A{} would move {:.6} rad in one servo period (at most {:.6})",
                    i + 1,
                    step,
                    self.max_step[i]
                ));
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Idle,
    Servoing { last: Joints },
}

/// An open KST connection.
pub struct KstClient {
    stream: TcpStream,
    peer: String,
    buf: Vec<u8>,
    timeouts: Timeouts,
    envelope: Envelope,
    state: State,
}

fn to_array(q: &Joints) -> [f64; DOF] {
    let mut a = [0.0; DOF];
    a.copy_from_slice(q.as_slice());
    a
}

impl KstClient {
    /// Connects to the KST server at `addr`.
    pub fn connect(addr: SocketAddr, timeouts: Timeouts, envelope: Envelope) -> Result<Self> {
        let peer = addr.to_string();
        let stream = TcpStream::connect_timeout(&addr, timeouts.connect)
            .map_err(|e| IiwaError::io(format!("connecting to the KST server at {peer}"), e))?;
        stream
            .set_nodelay(true)
            .and_then(|_| stream.set_write_timeout(Some(timeouts.reply)))
            .map_err(|e| IiwaError::io(format!("{peer}: socket options"), e))?;
        Ok(KstClient {
            stream,
            peer,
            buf: Vec::with_capacity(256),
            timeouts,
            envelope,
            state: State::Idle,
        })
    }

    /// The server's address as text, as error messages name it.
    pub fn peer(&self) -> &str {
        &self.peer
    }

    /// The wire guard every joint target passes before it is sent.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// Whether a DirectServo session is open (between `start_servo` and
    /// `stop_servo` or `abort_servo`).
    pub fn is_servoing(&self) -> bool {
        matches!(self.state, State::Servoing { .. })
    }

    fn send(&mut self, cmd: &Command) -> Result<()> {
        let line = cmd.encode().map_err(IiwaError::Unsafe)?;
        self.stream
            .write_all(line.as_bytes())
            .map_err(|e| match e.kind() {
                ErrorKind::BrokenPipe
                | ErrorKind::ConnectionReset
                | ErrorKind::ConnectionAborted => IiwaError::Disconnected {
                    peer: self.peer.clone(),
                    command: cmd.name().into(),
                },
                ErrorKind::WouldBlock | ErrorKind::TimedOut => IiwaError::Timeout {
                    peer: self.peer.clone(),
                    command: cmd.name().into(),
                    after: self.timeouts.reply,
                },
                _ => IiwaError::io(format!("{}: sending `{}`", self.peer, cmd.name()), e),
            })
    }

    /// Reads one line, waiting at most `timeout`.
    fn read_line(&mut self, command: &str, timeout: Duration) -> Result<String> {
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 512];
        loop {
            if let Some(pos) = self.buf.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.buf.drain(..=pos).collect();
                return String::from_utf8(line).map_err(|_| IiwaError::Malformed {
                    peer: self.peer.clone(),
                    command: command.into(),
                    reply: String::from_utf8_lossy(&self.buf).into_owned(),
                    reason: "not UTF-8".into(),
                });
            }
            if self.buf.len() > MAX_LINE {
                return Err(IiwaError::Malformed {
                    peer: self.peer.clone(),
                    command: command.into(),
                    reply: String::from_utf8_lossy(&self.buf[..64]).into_owned() + "...",
                    reason: format!("no newline in {} bytes", self.buf.len()),
                });
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(IiwaError::Timeout {
                    peer: self.peer.clone(),
                    command: command.into(),
                    after: timeout,
                });
            }
            let wait = (deadline - now).max(Duration::from_millis(1));
            self.stream
                .set_read_timeout(Some(wait))
                .map_err(|e| IiwaError::io(format!("{}: socket options", self.peer), e))?;
            match self.stream.read(&mut chunk) {
                Ok(0) => {
                    return Err(IiwaError::Disconnected {
                        peer: self.peer.clone(),
                        command: command.into(),
                    });
                }
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::ConnectionReset
                            | ErrorKind::ConnectionAborted
                            | ErrorKind::BrokenPipe
                    ) =>
                {
                    return Err(IiwaError::Disconnected {
                        peer: self.peer.clone(),
                        command: command.into(),
                    });
                }
                Err(e) => {
                    return Err(IiwaError::io(
                        format!("{}: reading the reply to `{command}`", self.peer),
                        e,
                    ));
                }
            }
        }
    }

    fn read_reply(&mut self, command: &str, timeout: Duration) -> Result<Reply> {
        let line = self.read_line(command, timeout)?;
        match parse_reply(&line) {
            Ok(Reply::Nak) => Err(IiwaError::Nak {
                peer: self.peer.clone(),
                command: command.into(),
            }),
            Ok(r) => Ok(r),
            Err(reason) => Err(IiwaError::Malformed {
                peer: self.peer.clone(),
                command: command.into(),
                reply: line.trim_end().into(),
                reason,
            }),
        }
    }

    fn expect_done(&mut self, command: &str, timeout: Duration) -> Result<()> {
        match self.read_reply(command, timeout)? {
            Reply::Done => Ok(()),
            Reply::Values(v) => Err(IiwaError::Malformed {
                peer: self.peer.clone(),
                command: command.into(),
                reply: format!("{v:?}"),
                reason: "expected `done`".into(),
            }),
            Reply::Nak => Err(IiwaError::Nak {
                peer: self.peer.clone(),
                command: command.into(),
            }),
        }
    }

    fn expect_joints(&mut self, command: &str, timeout: Duration) -> Result<Joints> {
        match self.read_reply(command, timeout)? {
            Reply::Values(v) if v.len() == DOF => Ok(Joints::from_column_slice(&v)),
            Reply::Values(v) => Err(IiwaError::Malformed {
                peer: self.peer.clone(),
                command: command.into(),
                reply: format!("{v:?}"),
                reason: format!("expected {DOF} joint angles, got {}", v.len()),
            }),
            Reply::Done => Err(IiwaError::Malformed {
                peer: self.peer.clone(),
                command: command.into(),
                reply: "done".into(),
                reason: format!("expected {DOF} joint angles"),
            }),
            Reply::Nak => Err(IiwaError::Nak {
                peer: self.peer.clone(),
                command: command.into(),
            }),
        }
    }

    fn request_done(&mut self, cmd: &Command) -> Result<()> {
        self.send(cmd)?;
        self.expect_done(cmd.name(), self.timeouts.reply)
    }

    /// The measured joint angles (idle only: while servoing every sample
    /// already returns them).
    pub fn joints(&mut self) -> Result<Joints> {
        if self.is_servoing() {
            return Err(IiwaError::State("getJointsPositions while servoing".into()));
        }
        self.send(&Command::GetJointsPositions)?;
        self.expect_joints("getJointsPositions", self.timeouts.reply)
    }

    /// Sets the relative speed of PTP moves; psearch allows (0, 0.5].
    pub fn set_relative_velocity(&mut self, v: f64) -> Result<()> {
        if !(v > 0.0 && v <= 0.5) {
            return Err(IiwaError::Unsafe(format!(
                "PTP relative velocity {v} (allowed: (0, 0.5])"
            )));
        }
        self.request_done(&Command::RelVel(v))
    }

    /// A point-to-point move in joint space; returns when the motion has
    /// ended (second `done`), waiting at most `expected + ptp_margin`.
    pub fn ptp(&mut self, target: &Joints, expected: Duration) -> Result<()> {
        if self.is_servoing() {
            return Err(IiwaError::State("PTP move while servoing".into()));
        }
        self.envelope
            .check_position(target)
            .map_err(IiwaError::Unsafe)?;
        self.request_done(&Command::JointTarget(to_array(target)))?;
        self.request_done(&Command::DoPtpInJs)?;
        let wait = expected + self.timeouts.ptp_margin;
        self.expect_done("doPTPinJS (end of motion)", wait)
    }

    /// Starts DirectServo; `measured` is the pose the servo target starts at.
    pub fn start_servo(&mut self, measured: &Joints) -> Result<()> {
        if self.is_servoing() {
            return Err(IiwaError::State(
                "startDirectServoJoints while servoing".into(),
            ));
        }
        self.envelope.check_position(measured).map_err(|r| {
            IiwaError::Unsafe(format!(
                "the robot is outside the envelope, servo not started: {r}"
            ))
        })?;
        self.request_done(&Command::StartServo)?;
        self.state = State::Servoing { last: *measured };
        Ok(())
    }

    /// Sends one servo target and returns the measured joints.
    pub fn servo(&mut self, target: &Joints) -> Result<Joints> {
        let State::Servoing { last } = self.state else {
            return Err(IiwaError::State("servo target while not servoing".into()));
        };
        self.envelope
            .check_position(target)
            .map_err(IiwaError::Unsafe)?;
        self.envelope
            .check_step(&last, target)
            .map_err(IiwaError::Unsafe)?;
        self.send(&Command::ServoTargetMeasured(to_array(target)))?;
        // The target is on the wire: the guard measures the next step from it.
        self.state = State::Servoing { last: *target };
        self.expect_joints("jpJP", self.timeouts.reply)
    }

    /// Stops DirectServo.
    pub fn stop_servo(&mut self) -> Result<()> {
        if !self.is_servoing() {
            return Err(IiwaError::State(
                "stopDirectServoJoints while not servoing".into(),
            ));
        }
        // Whatever the reply, psearch sends no more servo targets.
        self.state = State::Idle;
        self.request_done(&Command::StopServo)
    }

    /// After a fault: stop servoing at once (if servoing), waiting at most
    /// `wait` for the acknowledgement. Returns whether the stop was
    /// acknowledged.
    pub fn abort_servo(&mut self, wait: Duration) -> bool {
        if !self.is_servoing() {
            return true;
        }
        self.state = State::Idle;
        if self.send(&Command::StopServo).is_err() {
            return false;
        }
        matches!(
            self.read_reply("stopDirectServoJoints", wait),
            Ok(Reply::Done)
        )
    }
}
