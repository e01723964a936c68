//! The person at the robot: sees summaries and faults, confirms motions,
//! decides whether a run goes on after a fault, and types in a measurement
//! when none arrives.

use std::collections::VecDeque;
use std::io::{BufRead, Write};

use super::reward::Measurement;

/// The person at the robot, as the task talks to them: a terminal
/// ([`TerminalOperator`]), `--yes` ([`AutoOperator`]) or a script in tests
/// ([`ScriptedOperator`]).
pub trait Operator: Send {
    /// Shows a message (a summary, a fault, a refusal).
    fn inform(&mut self, message: &str);
    /// Asks a yes/no question; anything but yes is no.
    fn confirm(&mut self, question: &str) -> bool;
    /// Asks for the measurement of `episode`; `None` when none is given.
    fn enter_measurement(&mut self, episode: u64) -> Option<Measurement>;
}

/// A shared operator (a test keeps a handle to see what it was shown).
impl<O: Operator> Operator for std::sync::Arc<std::sync::Mutex<O>> {
    fn inform(&mut self, message: &str) {
        self.lock()
            .unwrap_or_else(|p| p.into_inner())
            .inform(message)
    }

    fn confirm(&mut self, question: &str) -> bool {
        self.lock()
            .unwrap_or_else(|p| p.into_inner())
            .confirm(question)
    }

    fn enter_measurement(&mut self, episode: u64) -> Option<Measurement> {
        self.lock()
            .unwrap_or_else(|p| p.into_inner())
            .enter_measurement(episode)
    }
}

/// Parses what an operator types for a measurement: `d [t_c] [caught|missed]`
/// with d in mm (signed along x) and t_c in s.
pub fn parse_manual(episode: u64, text: &str) -> Result<Measurement, String> {
    let mut fields = text.split_whitespace();
    let d: f64 = fields
        .next()
        .ok_or("empty")?
        .parse()
        .map_err(|_| "d must be a number (mm)".to_string())?;
    let mut m = Measurement {
        episode,
        t_c_s: None,
        d_mm: Some(d),
        ball_mm: None,
        cup_mm: None,
        caught: None,
    };
    for f in fields {
        match f {
            "caught" | "c" => m.caught = Some(true),
            "missed" | "m" => m.caught = Some(false),
            t => {
                m.t_c_s = Some(
                    t.parse()
                        .map_err(|_| format!("{t:?} is neither t_c (s) nor caught/missed"))?,
                )
            }
        }
    }
    m.distance_mm()?;
    Ok(m)
}

/// Prompts on a writer (stderr) and reads answers from a reader (stdin).
pub struct TerminalOperator<R, W> {
    input: R,
    output: W,
}

impl TerminalOperator<std::io::BufReader<std::io::Stdin>, std::io::Stderr> {
    /// The operator at this terminal: prompts on stderr, answers on stdin.
    pub fn stdio() -> Self {
        TerminalOperator {
            input: std::io::BufReader::new(std::io::stdin()),
            output: std::io::stderr(),
        }
    }
}

impl<R: BufRead, W: Write> TerminalOperator<R, W> {
    /// An operator answering on `input` to prompts written to `output`.
    pub fn new(input: R, output: W) -> Self {
        TerminalOperator { input, output }
    }

    fn read_line(&mut self) -> Option<String> {
        let mut line = String::new();
        match self.input.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(line.trim().to_string()),
        }
    }

    /// The reader and writer back (tests read what was prompted).
    pub fn into_parts(self) -> (R, W) {
        (self.input, self.output)
    }
}

impl<R: BufRead + Send, W: Write + Send> Operator for TerminalOperator<R, W> {
    fn inform(&mut self, message: &str) {
        let _ = writeln!(self.output, "{message}");
    }

    fn confirm(&mut self, question: &str) -> bool {
        let _ = write!(self.output, "{question} [y/N] ");
        let _ = self.output.flush();
        matches!(
            self.read_line()
                .as_deref()
                .map(str::to_ascii_lowercase)
                .as_deref(),
            Some("y" | "yes")
        )
    }

    fn enter_measurement(&mut self, episode: u64) -> Option<Measurement> {
        for _ in 0..3 {
            let _ = write!(
                self.output,
                "episode {episode}: ball-cup distance d in mm (signed along x), optionally t_c in s and \
                 caught/missed; empty for none: "
            );
            let _ = self.output.flush();
            let line = self.read_line()?;
            if line.is_empty() {
                return None;
            }
            match parse_manual(episode, &line) {
                Ok(m) => return Some(m),
                Err(why) => {
                    let _ = writeln!(self.output, "  not understood: {why}");
                }
            }
        }
        None
    }
}

/// The operator who said yes in advance (`--yes`): confirms everything,
/// enters no measurement, prints to stderr.
#[derive(Debug, Default)]
pub struct AutoOperator {
    /// Print nothing (tests).
    pub quiet: bool,
}

impl Operator for AutoOperator {
    fn inform(&mut self, message: &str) {
        if !self.quiet {
            eprintln!("{message}");
        }
    }

    fn confirm(&mut self, question: &str) -> bool {
        if !self.quiet {
            eprintln!("{question} yes (--yes)");
        }
        true
    }

    fn enter_measurement(&mut self, _episode: u64) -> Option<Measurement> {
        None
    }
}

/// Scripted answers, for tests: records what it was shown and asked.
#[derive(Debug, Default)]
pub struct ScriptedOperator {
    /// Answers to the yes/no questions, in order; no once they run out.
    pub confirms: VecDeque<bool>,
    /// Typed measurements (`d [t_c] [caught|missed]`), in order; `None` or
    /// running out enters nothing.
    pub measurements: VecDeque<Option<String>>,
    /// Every message shown, in order.
    pub shown: Vec<String>,
    /// Every question asked (measurement requests included), in order.
    pub asked: Vec<String>,
}

impl Operator for ScriptedOperator {
    fn inform(&mut self, message: &str) {
        self.shown.push(message.to_string());
    }

    fn confirm(&mut self, question: &str) -> bool {
        self.asked.push(question.to_string());
        self.confirms.pop_front().unwrap_or(false)
    }

    fn enter_measurement(&mut self, episode: u64) -> Option<Measurement> {
        self.asked
            .push(format!("measurement for episode {episode}"));
        self.measurements
            .pop_front()
            .flatten()
            .and_then(|t| parse_manual(episode, &t).ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terminal_operator_reads_yes_no_and_measurements() {
        let input = b"y\nno\n\nabc\n-35.5 2.1 missed\n".to_vec();
        let mut op = TerminalOperator::new(std::io::Cursor::new(input), Vec::new());
        assert!(op.confirm("start?"));
        assert!(!op.confirm("again?"));
        assert!(!op.confirm("empty means no?"));
        let m = op.enter_measurement(4).unwrap();
        assert_eq!(
            (m.episode, m.d_mm, m.t_c_s, m.caught),
            (4, Some(-35.5), Some(2.1), Some(false))
        );
        // End of input: no and none.
        assert!(!op.confirm("eof?"));
        assert!(op.enter_measurement(5).is_none());
        let (_, out) = op.into_parts();
        let out = String::from_utf8(out).unwrap();
        assert!(out.contains("start? [y/N]"));
        assert!(out.contains("not understood: d must be a number"), "{out}");
    }

    #[test]
    fn manual_entries_are_checked() {
        assert_eq!(parse_manual(1, "12").unwrap().d_mm, Some(12.0));
        assert_eq!(parse_manual(1, "12 caught").unwrap().caught, Some(true));
        assert!(parse_manual(1, "12 soon").unwrap_err().contains("\"soon\""));
        assert!(parse_manual(1, "").is_err());
        assert!(parse_manual(1, "5 -1").unwrap_err().contains("t_c_s"));
        assert!(parse_manual(1, "inf").is_err());
    }
}
