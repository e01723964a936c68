//! The reward comes from outside: a tracker (the paper's Kinect, or the
//! virtual robot's camera) sends one measurement per episode, as a UDP
//! datagram or a file, or the operator types it in.
//!
//! Wire format: one JSON object per episode (positions in mm, in any frame
//! the tracker likes as long as ball and cup share it; times in seconds from
//! the start of the servo motion):
//!
//! ```json
//! {"episode": 12, "t_c_s": 2.05, "ball_mm": [512.0, 0.0, 1120.0], "cup_mm": [498.0, 0.0, 1118.0], "caught": false}
//! {"episode": 13, "t_c_s": 2.10, "d_mm": -35.5}
//! ```
//!
//! `d_mm` (signed along x as in the paper's Fig. 5) may replace the two
//! positions; `t_c_s` and `caught` are optional. When the adapter is told an
//! announce address it sends `{"event": "start", "episode": N, "reply_to":
//! "host:port"}` just before the servo motion starts and `{"event": "stop",
//! "episode": N}` after it, so a tracker knows which episode it is measuring.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::error::{IiwaError, Result};

/// One episode's raw measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// The episode measured (the rollout index).
    pub episode: u64,
    /// t_c: the moment the cup catches or misses the ball (s from servo start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_c_s: Option<f64>,
    /// The ball-cup distance at t_c (mm), signed along x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_mm: Option<f64>,
    /// The ball centre at t_c (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball_mm: Option<[f64; 3]>,
    /// The cup (rim centre) at t_c (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cup_mm: Option<[f64; 3]>,
    /// Whether the ball ended in the cup, if the tracker can tell.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caught: Option<bool>,
}

impl Measurement {
    /// Parses a datagram or file; the error says what is wrong with it.
    pub fn parse(bytes: &[u8]) -> std::result::Result<(Measurement, serde_json::Value), String> {
        let raw: serde_json::Value =
            serde_json::from_slice(bytes).map_err(|e| format!("not a JSON object: {e}"))?;
        if !raw.is_object() {
            return Err("not a JSON object".into());
        }
        let m: Measurement = serde_json::from_value(raw.clone()).map_err(|e| e.to_string())?;
        m.distance_mm()?;
        Ok((m, raw))
    }

    /// d in mm: from the two positions (signed by ball.x - cup.x), else `d_mm`.
    pub fn distance_mm(&self) -> std::result::Result<f64, String> {
        if let Some(t) = self.t_c_s
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(format!("t_c_s must be a finite time >= 0, got {t}"));
        }
        let from_positions = match (self.ball_mm, self.cup_mm) {
            (Some(b), Some(c)) => {
                if b.iter().chain(c.iter()).any(|v| !v.is_finite()) {
                    return Err("ball_mm and cup_mm must be finite".into());
                }
                let d =
                    ((b[0] - c[0]).powi(2) + (b[1] - c[1]).powi(2) + (b[2] - c[2]).powi(2)).sqrt();
                Some(if b[0] < c[0] { -d } else { d })
            }
            (None, None) => None,
            _ => return Err("ball_mm and cup_mm come together".into()),
        };
        match (from_positions, self.d_mm) {
            (Some(p), Some(d)) if (p.abs() - d.abs()).abs() > 1.0 => Err(format!(
                "d_mm = {d} disagrees with |ball_mm - cup_mm| = {:.3}",
                p.abs()
            )),
            (Some(p), _) => Ok(p),
            (None, Some(d)) if d.is_finite() => Ok(d),
            (None, Some(d)) => Err(format!("d_mm must be finite, got {d}")),
            (None, None) => Err("needs d_mm or ball_mm and cup_mm".into()),
        }
    }
}

/// What the adapter tells a tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Announcement {
    /// "start" (the servo motion begins) or "stop" (it has ended).
    pub event: String,
    /// The episode (the rollout index).
    pub episode: u64,
    /// Where to send the measurement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reply_to: Option<String>,
}

/// A measurement as received, with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// The measurement, parsed.
    pub measurement: Measurement,
    /// The JSON as it arrived (kept in the rollout's record).
    pub raw: serde_json::Value,
    /// "udp", "file" or "operator".
    pub via: &'static str,
}

/// The result of waiting for one episode's measurement.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Waited {
    /// The episode's measurement, if one came in time.
    pub received: Option<Received>,
    /// Datagrams or files that were refused (wrong episode, malformed), with why.
    pub rejected: Vec<String>,
}

/// Where measurements come from (the live counterpart of the `[task.reward]` table).
#[derive(Debug)]
pub enum Source {
    /// Datagrams from a tracker.
    Udp(UdpSource),
    /// Files in a folder.
    File(FileSource),
    /// Only the operator.
    Manual,
}

impl Source {
    /// Before the motion of `episode`: forget stale input, tell the tracker.
    pub fn begin(&mut self, episode: u64) -> Result<()> {
        match self {
            Source::Udp(u) => u.begin(episode),
            Source::File(_) | Source::Manual => Ok(()),
        }
    }

    /// After the motion of `episode` has ended (best effort).
    pub fn motion_ended(&mut self, episode: u64) {
        if let Source::Udp(u) = self {
            u.announce("stop", episode);
        }
    }

    /// Waits at most `timeout` for the measurement of `episode`.
    pub fn wait(&mut self, episode: u64, timeout: Duration) -> Waited {
        match self {
            Source::Udp(u) => u.wait(episode, timeout),
            Source::File(f) => f.wait(episode, timeout),
            Source::Manual => Waited::default(),
        }
    }
}

/// Measurements by UDP datagram.
#[derive(Debug)]
pub struct UdpSource {
    socket: UdpSocket,
    local: SocketAddr,
    announce: Option<SocketAddr>,
}

impl UdpSource {
    /// Binds `listen`; with `announce`, start/stop datagrams go there.
    pub fn bind(listen: SocketAddr, announce: Option<SocketAddr>) -> Result<Self> {
        let socket = UdpSocket::bind(listen)
            .map_err(|e| IiwaError::io(format!("reward.listen: binding UDP {listen}"), e))?;
        let local = socket
            .local_addr()
            .map_err(|e| IiwaError::io(format!("reward.listen: UDP {listen}"), e))?;
        Ok(UdpSource {
            socket,
            local,
            announce,
        })
    }

    /// The address measurements must be sent to.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    fn announce(&self, event: &str, episode: u64) {
        if let Some(to) = self.announce {
            let a = Announcement {
                event: event.into(),
                episode,
                reply_to: Some(self.local.to_string()),
            };
            if let Ok(bytes) = serde_json::to_vec(&a) {
                let _ = self.socket.send_to(&bytes, to);
            }
        }
    }

    fn begin(&mut self, episode: u64) -> Result<()> {
        // Drop whatever is queued: it belongs to earlier episodes.
        self.socket
            .set_nonblocking(true)
            .map_err(|e| IiwaError::io("reward socket", e))?;
        let mut buf = [0u8; 2048];
        for _ in 0..10_000 {
            if self.socket.recv_from(&mut buf).is_err() {
                break;
            }
        }
        self.socket
            .set_nonblocking(false)
            .map_err(|e| IiwaError::io("reward socket", e))?;
        self.announce("start", episode);
        Ok(())
    }

    fn wait(&mut self, episode: u64, timeout: Duration) -> Waited {
        let deadline = Instant::now() + timeout;
        let mut out = Waited::default();
        let mut buf = [0u8; 65536];
        loop {
            let now = Instant::now();
            if now >= deadline {
                return out;
            }
            if self.socket.set_read_timeout(Some(deadline - now)).is_err() {
                return out;
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => match Measurement::parse(&buf[..n]) {
                    Ok((m, raw)) if m.episode == episode => {
                        out.received = Some(Received {
                            measurement: m,
                            raw,
                            via: "udp",
                        });
                        return out;
                    }
                    Ok((m, _)) => out.rejected.push(format!(
                        "datagram from {from} for episode {} (expected {episode})",
                        m.episode
                    )),
                    Err(why) => out.rejected.push(format!("datagram from {from}: {why}")),
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                // ICMP port-unreachable from an earlier announce shows up here
                // on some systems; it is not a measurement.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                Err(e) => {
                    out.rejected.push(format!("reward socket: {e}"));
                    return out;
                }
            }
            if out.rejected.len() > 1000 {
                out.rejected.truncate(1000);
                return out;
            }
        }
    }
}

/// Measurements as files `<dir>/episode-<N>.json`.
#[derive(Debug)]
pub struct FileSource {
    /// The folder the episode files appear in.
    pub dir: PathBuf,
}

impl FileSource {
    /// Where the file of `episode` is expected: `<dir>/episode-<N>.json`.
    pub fn path(dir: &Path, episode: u64) -> PathBuf {
        dir.join(format!("episode-{episode}.json"))
    }

    fn wait(&mut self, episode: u64, timeout: Duration) -> Waited {
        let deadline = Instant::now() + timeout;
        let path = Self::path(&self.dir, episode);
        let mut out = Waited::default();
        loop {
            if let Ok(bytes) = std::fs::read(&path) {
                match Measurement::parse(&bytes) {
                    Ok((m, raw)) if m.episode == episode => {
                        out.received = Some(Received {
                            measurement: m,
                            raw,
                            via: "file",
                        });
                        return out;
                    }
                    Ok((m, _)) => {
                        out.rejected.push(format!(
                            "{}: for episode {} (expected {episode})",
                            path.display(),
                            m.episode
                        ));
                        return out;
                    }
                    // A file still being written parses later; give up at the deadline.
                    Err(why) if Instant::now() >= deadline => {
                        out.rejected.push(format!("{}: {why}", path.display()));
                        return out;
                    }
                    Err(_) => {}
                }
            }
            if Instant::now() >= deadline {
                return out;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_come_from_positions_or_d() {
        let (m, raw) = Measurement::parse(
            br#"{"episode": 3, "t_c_s": 2.0, "ball_mm": [3, 0, 4], "cup_mm": [0, 0, 0]}"#,
        )
        .unwrap();
        assert_eq!(m.distance_mm().unwrap(), 5.0);
        assert_eq!(raw["episode"], 3);
        let (m, _) =
            Measurement::parse(br#"{"episode": 3, "ball_mm": [-3, 0, 4], "cup_mm": [0, 0, 0]}"#)
                .unwrap();
        assert_eq!(m.distance_mm().unwrap(), -5.0);
        let (m, _) =
            Measurement::parse(br#"{"episode": 4, "d_mm": -80.5, "extra": "kept"}"#).unwrap();
        assert_eq!(m.distance_mm().unwrap(), -80.5);
    }

    #[test]
    fn bad_measurements_say_what_is_wrong() {
        let e = |s: &str| Measurement::parse(s.as_bytes()).unwrap_err();
        assert!(e("hello").contains("not a JSON object"));
        assert!(e("[1,2]").contains("not a JSON object"));
        assert!(e(r#"{"d_mm": 1}"#).contains("episode"));
        assert!(e(r#"{"episode": 1}"#).contains("needs d_mm"));
        assert!(e(r#"{"episode": 1, "ball_mm": [0,0,0]}"#).contains("come together"));
        assert!(e(r#"{"episode": 1, "d_mm": 1, "t_c_s": -1}"#).contains("t_c_s"));
        assert!(
            e(r#"{"episode": 1, "d_mm": 50, "ball_mm": [0,0,0], "cup_mm": [0,0,10]}"#)
                .contains("disagrees")
        );
        assert!(
            e(r#"{"episode": -1, "d_mm": 1}"#).contains("episode")
                || e(r#"{"episode": -1, "d_mm": 1}"#).contains("invalid")
        );
    }

    #[test]
    fn udp_source_takes_the_right_episode_and_rejects_others() {
        let mut src = UdpSource::bind("127.0.0.1:0".parse().unwrap(), None).unwrap();
        let to = src.local_addr();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(br#"{"episode": 1, "d_mm": 5}"#, to).unwrap();
        src.begin(2).unwrap(); // the stale datagram for episode 1 is dropped
        tx.send_to(br#"{"episode": 1, "d_mm": 5}"#, to).unwrap();
        tx.send_to(b"garbage", to).unwrap();
        tx.send_to(br#"{"episode": 2, "d_mm": 7}"#, to).unwrap();
        let w = src.wait(2, Duration::from_secs(2));
        assert_eq!(w.received.unwrap().measurement.d_mm, Some(7.0));
        assert_eq!(w.rejected.len(), 2, "{:?}", w.rejected);
        assert!(w.rejected[0].contains("episode 1 (expected 2)"));
        let t = Instant::now();
        let w = src.wait(3, Duration::from_millis(100));
        assert!(w.received.is_none());
        assert!(t.elapsed() >= Duration::from_millis(100));
    }

    #[test]
    fn udp_source_announces_episodes() {
        let tracker = UdpSocket::bind("127.0.0.1:0").unwrap();
        tracker
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let mut src = UdpSource::bind(
            "127.0.0.1:0".parse().unwrap(),
            Some(tracker.local_addr().unwrap()),
        )
        .unwrap();
        src.begin(9).unwrap();
        let mut buf = [0u8; 512];
        let (n, _) = tracker.recv_from(&mut buf).unwrap();
        let a: Announcement = serde_json::from_slice(&buf[..n]).unwrap();
        assert_eq!(a.event, "start");
        assert_eq!(a.episode, 9);
        assert_eq!(a.reply_to.unwrap(), src.local_addr().to_string());
    }

    #[test]
    fn file_source_reads_the_episode_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut src = FileSource {
            dir: dir.path().into(),
        };
        std::fs::write(
            FileSource::path(dir.path(), 5),
            br#"{"episode": 5, "d_mm": 12}"#,
        )
        .unwrap();
        let w = src.wait(5, Duration::from_secs(1));
        assert_eq!(w.received.unwrap().via, "file");
        std::fs::write(
            FileSource::path(dir.path(), 6),
            br#"{"episode": 7, "d_mm": 12}"#,
        )
        .unwrap();
        let w = src.wait(6, Duration::from_secs(1));
        assert!(w.received.is_none());
        assert!(w.rejected[0].contains("for episode 7 (expected 6)"));
        let w = src.wait(8, Duration::from_millis(60));
        assert!(w.received.is_none() && w.rejected.is_empty());
    }
}
