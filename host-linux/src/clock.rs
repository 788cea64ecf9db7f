//! The control loops' clock: a fixed-period ticker whose time is its tick count, the program's own clock.
//!
//! A loop that wakes later than one period after its deadline missed it (the telemetry counts these). A loop that wakes
//! more than [`STALL`] late was frozen — this process, or the whole machine (shared machines freeze
//! processes for up to ~150 ms) — and says so; either way it does not replay the lost ticks in a burst but
//! starts the next period from now. Time in the loops, and with it a state's age for the stale-state check,
//! is counted in ticks, so a freeze of the whole machine does not read as a stale state by itself; a robot
//! that stops publishing while the runtime runs does.

use std::time::{Duration, Instant};

/// A wake-up this late is a stall of the process, not a slow tick.
pub const STALL: Duration = Duration::from_millis(20);

/// How one tick went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wake {
    /// How late the tick started against its deadline (s).
    pub late_s: f64,
    /// Later than one period: a deadline miss.
    pub missed: bool,
    /// Later than [`STALL`].
    pub stalled: bool,
}

pub struct Ticker {
    period: Duration,
    next: Instant,
    tick: u64,
}

impl Ticker {
    /// A ticker whose first tick is now.
    pub fn new(period: Duration) -> Ticker {
        Ticker {
            period,
            next: Instant::now(),
            tick: 0,
        }
    }

    /// Sleeps until the next tick's deadline and starts it.
    pub fn wait(&mut self) -> Wake {
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        }
        let woke = Instant::now();
        let late = woke.saturating_duration_since(self.next);
        let wake = Wake {
            late_s: late.as_secs_f64(),
            missed: late > self.period,
            stalled: late > STALL,
        };
        // A missed deadline restarts the schedule from now instead of bursting through the lost ticks.
        self.next = if wake.missed { woke } else { self.next } + self.period;
        self.tick += 1;
        wake
    }

    /// Ticks started so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The loop's own time: ticks started times the period (s).
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.period.as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frozen_loop_counts_a_stall_and_does_not_burst() {
        let mut t = Ticker::new(Duration::from_millis(2));
        t.wait();
        std::thread::sleep(Duration::from_millis(60));
        let w = t.wait();
        assert!(w.missed && w.stalled && w.late_s >= 0.04, "{w:?}");
        assert_eq!(t.tick(), 2);
        // The next tick is one period after the late one, not at once.
        let before = Instant::now();
        t.wait();
        assert!(
            before.elapsed() >= Duration::from_millis(1),
            "{:?}",
            before.elapsed()
        );
        assert!((t.time() - 0.006).abs() < 1e-12);
    }
}
