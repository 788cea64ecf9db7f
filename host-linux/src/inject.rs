//! Test-only faults in the runtime's own threads (`tandem-go2 run --inject THREAD:WHAT[=S]@T`), off unless
//! asked for: how the supervisor, the plan-age bounds, the NMPC's failure count and the last check before
//! the wire are shown to work end to end. Nothing here runs without the option.
//!
//! `THREAD` is `wbc-1`, `wbc-2` or `nmpc`; at the thread's own time `T` (s) it
//! - `panic`s, returns an `error`, or `return`s as if done;
//! - `stall=S`: sleeps `S` seconds once (a solve or a write that hangs);
//! - `fail-solves` (nmpc): every solve from then on is handed a state with a NaN, which the solver refuses
//!   (a real failed solve, counted as one);
//! - `nan-torque` (a robot loop): every command from then on carries a NaN feed-forward torque on joint 0
//!   before the torque limiter (which passes NaN through: the last check before the wire must catch it).

use std::str::FromStr;

use anyhow::{bail, Context};

use crate::supervisor::{NMPC, THREADS};

/// What an injection does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Injected {
    Panic,
    Error,
    Return,
    Stall { s: f64 },
    FailSolves,
    NanTorque,
}

impl Injected {
    /// Whether it acts at every tick from its time on (or once).
    fn lasts(self) -> bool {
        matches!(self, Injected::FailSolves | Injected::NanTorque)
    }
}

/// One fault in one thread at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Injection {
    /// The thread, as an index of [`THREADS`].
    pub thread: usize,
    pub what: Injected,
    pub at: f64,
}

impl FromStr for Injection {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> anyhow::Result<Injection> {
        let usage = "THREAD:WHAT[=S]@T, e.g. wbc-1:panic@3 or nmpc:stall=0.4@3";
        let (thread, rest) = s
            .split_once(':')
            .with_context(|| format!("`{s}`: expected {usage}"))?;
        let (what, at) = rest
            .split_once('@')
            .with_context(|| format!("`{s}`: expected {usage}"))?;
        let Some(thread) = THREADS.iter().position(|t| *t == thread) else {
            bail!("`{s}`: no thread `{thread}` (there are {THREADS:?})");
        };
        let at: f64 = at
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .with_context(|| format!("`{s}`: the time after `@` must be a non-negative number of seconds"))?;
        let what = match what.split_once('=') {
            Some(("stall", secs)) => match secs.parse::<f64>() {
                Ok(s) if s.is_finite() && s > 0.0 && s <= 60.0 => Injected::Stall { s },
                _ => bail!("`{s}`: a stall's length must be a number of seconds in (0, 60]"),
            },
            None => match what {
                "panic" => Injected::Panic,
                "error" => Injected::Error,
                "return" => Injected::Return,
                "fail-solves" if thread == NMPC => Injected::FailSolves,
                "nan-torque" if thread != NMPC => Injected::NanTorque,
                _ => bail!(
                    "`{s}`: `{what}` is not a fault of `{}` (panic, error, return, stall=S; fail-solves for \
                     nmpc, nan-torque for a robot loop)",
                    THREADS[thread]
                ),
            },
            Some(_) => bail!("`{s}`: only `stall` takes a value"),
        };
        Ok(Injection { thread, what, at })
    }
}

/// One thread's share of the injection: fires when its time comes.
#[derive(Clone, Copy, Debug, Default)]
pub struct Fuse {
    armed: Option<Injection>,
}

impl Fuse {
    /// Thread `thread`'s fuse for `injection` (unarmed when it is another thread's).
    pub fn new(injection: Option<Injection>, thread: usize) -> Fuse {
        Fuse {
            armed: injection.filter(|i| i.thread == thread),
        }
    }

    /// What to do at the thread's time `t`: nothing before the injection's time; a one-time fault once.
    pub fn fire(&mut self, t: f64) -> Option<Injected> {
        let i = self.armed.filter(|i| t >= i.at)?;
        if !i.what.lasts() {
            self.armed = None;
        }
        Some(i.what)
    }

    /// Acts out at time `t` the faults every thread shares that need nothing of it (a panic, a stall);
    /// returns what is left for the thread to do.
    pub fn act(&mut self, t: f64) -> Acted {
        match self.fire(t) {
            None => Acted::Nothing,
            Some(Injected::Panic) => panic!("injected panic at {t} s"),
            Some(Injected::Error) => Acted::Error,
            Some(Injected::Return) => Acted::Return,
            Some(Injected::Stall { s }) => {
                std::thread::sleep(std::time::Duration::from_secs_f64(s));
                Acted::Nothing
            }
            Some(own) => Acted::Own(own),
        }
    }
}

/// What [`Fuse::act`] leaves to the thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Acted {
    Nothing,
    /// Return an error now.
    Error,
    /// Return as if done now.
    Return,
    /// The thread's own kind of fault.
    Own(Injected),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_each_kind_and_names_what_is_wrong() {
        assert_eq!(
            "wbc-2:panic@3".parse::<Injection>().unwrap(),
            Injection {
                thread: 1,
                what: Injected::Panic,
                at: 3.0
            }
        );
        assert_eq!(
            "nmpc:stall=0.4@2.5".parse::<Injection>().unwrap().what,
            Injected::Stall { s: 0.4 }
        );
        assert_eq!(
            "nmpc:fail-solves@1".parse::<Injection>().unwrap().what,
            Injected::FailSolves
        );
        for (bad, says) in [
            ("wbc-3:panic@1", "no thread"),
            ("nmpc:panic", "expected"),
            ("nmpc:panic@-1", "non-negative"),
            ("nmpc:stall=0@1", "stall's length"),
            ("wbc-1:fail-solves@1", "not a fault of `wbc-1`"),
            ("nmpc:nan-torque@1", "not a fault of `nmpc`"),
            ("nmpc:panic=1@1", "only `stall`"),
        ] {
            let e = bad.parse::<Injection>().unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_fuse_fires_in_its_thread_from_its_time() {
        let i: Injection = "wbc-1:nan-torque@2".parse().unwrap();
        assert_eq!(Fuse::new(Some(i), 1).fire(5.0), None);
        let mut f = Fuse::new(Some(i), 0);
        assert_eq!(f.fire(1.9), None);
        assert_eq!(f.fire(2.0), Some(Injected::NanTorque));
        assert_eq!(f.fire(2.1), Some(Injected::NanTorque));
        let mut once = Fuse::new(Some("wbc-1:error@2".parse().unwrap()), 0);
        assert_eq!(once.act(2.0), Acted::Error);
        assert_eq!(once.act(2.1), Acted::Nothing);
    }
}
