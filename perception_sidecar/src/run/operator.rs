//! The operator at a real rig (`run --confirm`): before each motion phase — a move to a search
//! pose, an alignment, an execution — the run says what will move and how far, and nothing
//! moves until the operator answers yes. A Ctrl-C while the question waits is a no.

use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Isometry3;

/// How often a waiting question looks at the stop flag.
const STOP_LOOK: Duration = Duration::from_millis(50);

/// A rigid motion's size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    /// Translation (m).
    pub m: f64,
    /// Rotation (degrees).
    pub deg: f64,
}

impl Extent {
    /// The size of `motion`.
    pub fn of(motion: &Isometry3<f64>) -> Self {
        Self {
            m: motion.translation.vector.norm(),
            deg: motion.rotation.angle().to_degrees(),
        }
    }
}

impl std::fmt::Display for Extent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.0} mm and {:.1}°", self.m * 1e3, self.deg)
    }
}

/// A motion phase about to start, and how far it takes the arm.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// A move to a pose to look for the target from there.
    Search {
        /// The subtask.
        subtask: usize,
        /// Its name.
        name: String,
        /// From the commanded pose to the search pose.
        extent: Extent,
    },
    /// Following corrections toward the target.
    Align {
        /// The subtask.
        subtask: usize,
        /// Its name.
        name: String,
        /// The first estimate's step.
        first: Extent,
        /// The most any one step moves.
        max_step: Extent,
        /// The most steps.
        max_steps: usize,
    },
    /// The demonstration's motion replayed from the aligned pose.
    Execute {
        /// The subtask.
        subtask: usize,
        /// Its name.
        name: String,
        /// How long the demonstration took (s).
        duration_s: f64,
        /// Path length of the hand (m).
        path_m: f64,
        /// Farthest the hand gets from where it starts (m).
        reach_m: f64,
        /// Gripper opening at its start and end (m).
        gripper_m: [f64; 2],
    },
}

impl std::fmt::Display for Motion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Motion::Search { subtask, name, extent } => write!(
                f,
                "subtask {subtask} ({name}) SEARCH: the hand moves {extent} to look for the target"
            ),
            Motion::Align { subtask, name, first, max_step, max_steps } => write!(
                f,
                "subtask {subtask} ({name}) ALIGN: the hand moves {first} toward the first estimate, then up to {max_steps} steps of at most {max_step} each"
            ),
            Motion::Execute { subtask, name, duration_s, path_m, reach_m, gripper_m } => write!(
                f,
                "subtask {subtask} ({name}) EXECUTE: the demonstration's motion for {duration_s:.1} s, a path of {:.0} mm reaching {:.0} mm from here, the gripper {:.0} → {:.0} mm",
                path_m * 1e3,
                reach_m * 1e3,
                gripper_m[0] * 1e3,
                gripper_m[1] * 1e3
            ),
        }
    }
}

/// A rig's answer to "may this motion start?".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approval {
    /// No one was asked: go ahead at once.
    Unattended,
    /// The operator said yes (time passed while they answered).
    Approved,
    /// The operator said no, or could not be asked.
    Declined,
}

impl Approval {
    /// Whether the motion may start.
    pub fn goes(self) -> bool {
        self != Approval::Declined
    }
}

/// Someone who says whether a motion may go ahead.
pub trait Operator {
    /// Whether `motion` may start.
    fn approve(&mut self, motion: &Motion) -> bool;
}

/// The operator at a terminal: the question on `out`, the answer a line on `answers`
/// (`y` or `yes`; anything else, the end of input or a stop request is a no).
pub struct TerminalOperator {
    lines: Receiver<String>,
    out: Box<dyn Write + Send>,
    stop: Arc<AtomicBool>,
}

impl TerminalOperator {
    /// Asks on `out`, reads the answers from `answers` (a thread of its own reads them, so
    /// that a stop request is seen while the question waits).
    pub fn new(
        answers: impl BufRead + Send + 'static,
        out: impl Write + Send + 'static,
        stop: Arc<AtomicBool>,
    ) -> Self {
        let (send, lines) = mpsc::channel();
        std::thread::Builder::new()
            .name("operator-answers".into())
            .spawn(move || {
                for line in answers.lines() {
                    let Ok(line) = line else { break };
                    if send.send(line).is_err() {
                        break;
                    }
                }
            })
            .expect("spawning the operator's answer reader");
        Self {
            lines,
            out: Box::new(out),
            stop,
        }
    }
}

impl Operator for TerminalOperator {
    fn approve(&mut self, motion: &Motion) -> bool {
        // A terminal that cannot be written to cannot be asked: that is a no.
        if write!(self.out, "{motion}. Move? [y/N] ")
            .and_then(|()| self.out.flush())
            .is_err()
        {
            return false;
        }
        loop {
            if self.stop.load(Ordering::Acquire) {
                return false;
            }
            match self.lines.recv_timeout(STOP_LOOK) {
                Ok(line) => {
                    let yes = matches!(line.trim().to_lowercase().as_str(), "y" | "yes");
                    let _ = writeln!(self.out, "{}", if yes { "moving" } else { "not moving" });
                    return yes;
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return false,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn align() -> Motion {
        Motion::Align {
            subtask: 0,
            name: "pick".into(),
            first: Extent::of(&Isometry3::translation(0.043, 0.0, 0.0)),
            max_step: Extent { m: 0.14, deg: 40.0 },
            max_steps: 12,
        }
    }

    #[test]
    fn only_a_yes_lets_a_motion_go_and_the_question_says_how_far() {
        let stop = Arc::new(AtomicBool::new(false));
        let answers = std::io::Cursor::new("yes\nno\n\n");
        let mut operator = TerminalOperator::new(answers, std::io::sink(), stop);
        assert!(operator.approve(&align()));
        assert!(!operator.approve(&align()));
        assert!(!operator.approve(&align()), "an empty answer is a no");
        assert!(!operator.approve(&align()), "the end of input is a no");
        let said = align().to_string();
        assert!(said.contains("43 mm") && said.contains("ALIGN"), "{said}");
    }

    #[test]
    fn a_stop_request_answers_a_waiting_question_with_no() {
        let stop = Arc::new(AtomicBool::new(false));
        let (_keep_open, read) = std::os::unix::net::UnixStream::pair().unwrap();
        let mut operator =
            TerminalOperator::new(std::io::BufReader::new(read), std::io::sink(), stop.clone());
        let flag = stop.clone();
        let pressed = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            flag.store(true, Ordering::Release);
        });
        assert!(!operator.approve(&align()));
        pressed.join().unwrap();
    }
}
