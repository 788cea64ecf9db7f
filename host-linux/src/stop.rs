//! The operator's stops: SIGINT (and SIGTERM) and a keyboard e-stop (a line `e`, `s` or an empty line on
//! standard input), each latching the team's stop flag that every control loop reads once per tick.

use std::io::BufRead;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

/// Why the team was stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Reason {
    Signal = 1,
    Keyboard = 2,
    /// A robot faulted; its own fault names the cause.
    RobotFault = 3,
    /// The run's duration is over.
    EndOfRun = 4,
    /// A thread of the runtime died or stalled ([`crate::supervisor`]).
    Supervisor = 5,
    /// The NMPC failed too many solves in a row.
    NmpcFault = 6,
}

impl Reason {
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Signal => "signal",
            Reason::Keyboard => "keyboard e-stop",
            Reason::RobotFault => "robot fault",
            Reason::EndOfRun => "end of run",
            Reason::Supervisor => "supervisor",
            Reason::NmpcFault => "nmpc fault",
        }
    }

    fn from_u8(v: u8) -> Option<Reason> {
        [
            Reason::Signal,
            Reason::Keyboard,
            Reason::RobotFault,
            Reason::EndOfRun,
            Reason::Supervisor,
            Reason::NmpcFault,
        ]
        .into_iter()
        .find(|r| *r as u8 == v)
    }
}

/// The latched stop of the team: the first reason wins.
#[derive(Clone, Default)]
pub struct Stop(Arc<AtomicU8>);

impl Stop {
    pub fn request(&self, why: Reason) {
        let _ = self
            .0
            .compare_exchange(0, why as u8, Ordering::SeqCst, Ordering::SeqCst);
    }

    pub fn reason(&self) -> Option<Reason> {
        Reason::from_u8(self.0.load(Ordering::SeqCst))
    }

    /// Stops on SIGINT/SIGTERM and on the keyboard e-stop (a thread reading standard input; end of input
    /// is not a stop, so a runtime without a terminal runs on).
    pub fn install(&self) -> anyhow::Result<()> {
        let on_signal = self.clone();
        ctrlc::set_handler(move || on_signal.request(Reason::Signal))?;
        let on_key = self.clone();
        std::thread::Builder::new().name("e-stop".into()).spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { return };
                if is_estop(&line) {
                    on_key.request(Reason::Keyboard);
                }
            }
        })?;
        Ok(())
    }
}

/// Whether a line typed on the terminal is the e-stop.
fn is_estop(line: &str) -> bool {
    matches!(line.trim(), "" | "e" | "E" | "s" | "S" | "stop")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_reason_latches() {
        let s = Stop::default();
        assert_eq!(s.reason(), None);
        s.request(Reason::RobotFault);
        s.request(Reason::Signal);
        assert_eq!(s.reason(), Some(Reason::RobotFault));
        assert!(is_estop("") && is_estop(" e ") && !is_estop("x"));
    }
}
