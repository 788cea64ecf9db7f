//! The `solve` command: run tandem's NMPC on an instance file and write a result file, optionally timing
//! repeated solves from the same start.

use std::time::{Duration, Instant};
use tandem_core::model::problem::{Problem, Trajectory};
use tandem_core::nmpc::{Nmpc, SolveInfo, Start};
use tandem_mission::solution::{ResultFile, SolveMs};

/// Where the timed solves start.
pub enum StartFrom {
    /// From scratch.
    Cold,
    /// From a given trajectory (e.g. another solver's result).
    Trajectory(Box<Trajectory>),
}

/// Timing statistics of repeated solves, in milliseconds.
pub fn stats(times_ms: &mut [f64]) -> SolveMs {
    times_ms.sort_by(f64::total_cmp);
    let n = times_ms.len();
    if n == 0 {
        return SolveMs::default();
    }
    let pick = |q: f64| times_ms[((q * (n - 1) as f64).round() as usize).min(n - 1)];
    SolveMs {
        median: if n % 2 == 1 {
            times_ms[n / 2]
        } else {
            0.5 * (times_ms[n / 2 - 1] + times_ms[n / 2])
        },
        mean: times_ms.iter().sum::<f64>() / n as f64,
        p99: pick(0.99),
        max: times_ms[n - 1],
        repeats: n,
    }
}

/// Solves `problem` `repeats` times from the same start; returns the last solve's info and plan with the
/// timing statistics. The workspace is boxed: it is a few hundred kilobytes. With a `budget`, each solve
/// stops after the first iteration that ends past it (status `time_budget`).
pub fn solve_repeated(
    problem: &Problem,
    solver: &mut Nmpc,
    from: &StartFrom,
    repeats: usize,
    budget: Option<Duration>,
) -> (SolveInfo, Trajectory, SolveMs) {
    let mut times = Vec::with_capacity(repeats.max(1));
    let mut last = None;
    for _ in 0..repeats.max(1) {
        let start = match from {
            StartFrom::Cold => Start::Cold,
            StartFrom::Trajectory(t) => {
                solver.set_trajectory(problem, t);
                Start::Previous
            }
        };
        let t0 = Instant::now();
        let info = match budget {
            Some(b) => solver.solve_until(problem, start, &mut || t0.elapsed() >= b),
            None => solver.solve(problem, start),
        };
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        last = Some(info);
    }
    let info = last.unwrap_or_else(|| solver.solve(problem, Start::Cold));
    (info, solver.trajectory(), stats(&mut times))
}

/// The FORMULATION.md result file of a solve.
pub fn result_file(info: &SolveInfo, traj: &Trajectory, timing: SolveMs) -> ResultFile {
    let mut r = ResultFile::from_trajectory(traj);
    r.status = Some(info.status.as_str().to_string());
    r.iterations = Some(info.iterations as u64);
    r.cost = Some(info.cost);
    r.max_violation = Some(info.max_violation);
    r.kkt_residual = Some(info.kkt_residual);
    r.solve_ms = Some(timing);
    r
}

/// One cycle of [`closed_loop`].
pub struct Cycle {
    pub info: SolveInfo,
    pub ms: f64,
}

/// Closed loop on the model itself: solve `problem` cold, then `cycles` times move one sample on
/// (`Problem::shifted` with the plan's `x₁` as the new measurement) and solve warm-started from the shifted
/// plan, as the controller does at 60 Hz. Returns every warm cycle.
pub fn closed_loop(problem: &Problem, solver: &mut Nmpc, cycles: usize) -> Vec<Cycle> {
    let mut current = problem.clone();
    solver.solve(&current, Start::Cold);
    let mut out = Vec::with_capacity(cycles);
    for _ in 0..cycles {
        current = current.shifted(&solver.trajectory().x[1]);
        let t0 = Instant::now();
        let info = solver.solve(&current, Start::Shifted);
        out.push(Cycle {
            info,
            ms: t0.elapsed().as_secs_f64() * 1e3,
        });
    }
    out
}
