//! The runtime's supervisor: every thread that the team's safety depends on either runs or stops the team.
//!
//! - A panic in any thread stops the team from the panic hook ([`install_panic_hook`]), first thing; a
//!   thread's body runs under [`guard`], which catches the panic, and reports an error or a return before
//!   the team's exit the same way (an event naming the thread and what happened). A robot loop that died
//!   this way is followed, on its own thread and through its own link, by damping commands until the exit
//!   ([`crate::robot_loop::RobotLoop::damp_until_exit`]): its robot is not left on its last command.
//! - Every watched thread beats once a tick ([`Heartbeats`]); the supervisor (the main thread) looks every
//!   few milliseconds and stops the team when one has been silent for longer than the stall limit, or
//!   when it was itself (the whole process frozen or starved).
//!
//! The stop then damps every robot whose loop still runs; a stalled loop damps as soon as it runs again,
//! and until then its robot gets nothing from us (its own watchdog's case).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::stop::{Reason, Stop};
use crate::telemetry::{EventKind, Sink};

/// The watched threads, by index: the robot loops, then the NMPC.
pub const THREADS: [&str; 3] = ["wbc-1", "wbc-2", "nmpc"];
/// [`THREADS`]' index of the NMPC's loop.
pub const NMPC: usize = 2;

/// When each watched thread last beat (`CLOCK_MONOTONIC` ns; 0 until its first beat).
#[derive(Default)]
pub struct Heartbeats([AtomicU64; THREADS.len()]);

impl Heartbeats {
    /// Thread `k` is alive now.
    pub fn beat(&self, k: usize) {
        if let Some(b) = self.0.get(k) {
            b.store(tandem_dds::monotonic_ns().max(1), Ordering::Relaxed);
        }
    }

    /// The first thread that has beaten and then been silent for longer than `limit_s` at `now_ns`, with
    /// its silence (s).
    pub fn silent(&self, now_ns: u64, limit_s: f64) -> Option<(usize, f64)> {
        self.0.iter().enumerate().find_map(|(k, b)| {
            let last = b.load(Ordering::Relaxed);
            let silence = now_ns.saturating_sub(last) as f64 * 1e-9;
            (last != 0 && silence > limit_s).then_some((k, silence))
        })
    }
}

/// Stops the team at a panic in any of the runtime's threads, before anything else happens: the report
/// (event, stop) comes first, then the message. In a control thread the message is printed without a
/// backtrace: symbolizing one takes hundreds of milliseconds of a debug build, during which the dead
/// loop's robot would get no command; the message and its location are printed. Other threads keep the
/// previous hook's output.
pub fn install_panic_hook(stop: &Stop, sink: &Sink) {
    let (stop, sink) = (stop.clone(), sink.clone());
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let name = std::thread::current().name().map(str::to_owned);
        let watched = name.as_deref().and_then(|n| THREADS.iter().find(|t| **t == n));
        report(
            &stop,
            &sink,
            watched.copied().unwrap_or("runtime"),
            "panic",
            f64::NAN,
        );
        match watched {
            Some(thread) => eprintln!("tandem-go2: thread '{thread}' {info}"),
            None => previous(info),
        }
    }));
}

/// Removes [`install_panic_hook`]'s hook (the default one takes its place): it holds a telemetry sink,
/// and the telemetry writer finishes only when every sink is gone.
pub fn remove_panic_hook() {
    drop(std::panic::take_hook());
}

/// Runs `body` (thread `thread`'s work until the team's exit); an error or a return while `exited()` is
/// false stops the team with an event (a panic has been reported by [`install_panic_hook`]'s hook by
/// the time it is caught here). Whether the thread died.
pub fn guard(
    thread: &'static str,
    stop: &Stop,
    sink: &Sink,
    exited: impl Fn() -> bool,
    body: impl FnOnce() -> anyhow::Result<()>,
) -> bool {
    let what = match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) if exited() => return false,
        Ok(Ok(())) => "returned",
        Ok(Err(e)) => {
            eprintln!("tandem-go2: {thread}: error: {e:#}");
            "error"
        }
        // Reported by the panic hook.
        Err(_) => return true,
    };
    report(stop, sink, thread, what, f64::NAN);
    true
}

/// Reports thread `thread`'s `what` (with `value`) and stops the team.
pub fn report(stop: &Stop, sink: &Sink, thread: &'static str, what: &'static str, value: f64) {
    eprintln!("tandem-go2: {thread}: {what}: stopping the team");
    sink.event(None, f64::NAN, EventKind::Thread { thread, what, value });
    stop.request(Reason::Supervisor);
}

/// The supervisor's own clock: how long it was away between two looks.
pub struct Watch {
    last: Instant,
}

impl Watch {
    pub fn new() -> Watch {
        Watch { last: Instant::now() }
    }

    /// Looks at the threads: the first stall past `limit_s` (the supervisor's own first), reported and
    /// the team stopped. Whether one was found.
    pub fn look(&mut self, beats: &Heartbeats, limit_s: f64, stop: &Stop, sink: &Sink) -> bool {
        let away = self.last.elapsed().as_secs_f64();
        self.last = Instant::now();
        if away > limit_s {
            report(stop, sink, "supervisor", "stall", away);
            return true;
        }
        match beats.silent(tandem_dds::monotonic_ns(), limit_s) {
            Some((k, silence)) => {
                report(stop, sink, THREADS[k], "stall", silence);
                true
            }
            None => false,
        }
    }
}

impl Default for Watch {
    fn default() -> Self {
        Watch::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::channel;

    #[test]
    fn a_thread_that_beat_and_went_silent_is_named() {
        let beats = Heartbeats::default();
        let now = tandem_dds::monotonic_ns();
        // Not started: never silent.
        assert_eq!(beats.silent(now + 10_000_000_000, 0.25), None);
        beats.beat(NMPC);
        let at = beats.0[NMPC].load(Ordering::Relaxed);
        assert_eq!(beats.silent(at + 200_000_000, 0.25), None);
        let (k, silence) = beats.silent(at + 300_000_000, 0.25).unwrap();
        assert_eq!((k, THREADS[k]), (NMPC, "nmpc"));
        assert!((silence - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_death_stops_the_team_and_an_exit_does_not() {
        let (sink, _writer) = channel(16);
        let stop = Stop::default();
        assert!(!guard("wbc-1", &stop, &sink, || true, || Ok(())));
        assert_eq!(stop.reason(), None);
        for body in [
            Box::new(|| Ok(())) as Box<dyn FnOnce() -> anyhow::Result<()>>,
            Box::new(|| anyhow::bail!("injected")),
        ] {
            let stop = Stop::default();
            assert!(guard("wbc-1", &stop, &sink, || false, body));
            assert_eq!(stop.reason(), Some(Reason::Supervisor));
        }
        // A panic is caught and the thread reported dead; the stop is the hook's (tested end to end, the
        // hook being the process's).
        assert!(guard(
            "wbc-1",
            &Stop::default(),
            &sink,
            || false,
            || panic!("injected")
        ));
    }
}
