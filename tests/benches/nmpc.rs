//! Criterion benchmarks of the NMPC solve on fixed instances.
//!
//! Instances: the shipped `host-sim/tests/data/standstill.json` and four random ones checked in under
//! `benches/data/` (`tools/make_instances.py --out tests/benches/data --count 4 --seed 3`).
//!
//! Groups, one benchmark per instance:
//! - `cold/<instance>`: `solve(&p, Start::Cold)` with the default options (10 iterations at most, as the
//!   paper caps IPOPT);
//! - `cold_converged/<instance>`: the same with `max_iter 100, tol 1e-8`, i.e. to full convergence;
//! - `warm/<instance>`: one closed-loop step. Untimed: `p` solved to convergence and
//!   `next = p.shifted(&plan.x[1])`. Timed: `solve(&next, Start::Shifted)` with the default options,
//!   every iteration from the same stored solution of `p` (the workspace is re-made by an untimed cold
//!   solve of `p` before each timed solve: `Nmpc` is not `Clone`);
//! - `warm_converged/<instance>`: the same with `max_iter 100, tol 1e-8`;
//! - `warm_rti/<instance>`: the same in real-time-iteration mode (one interior-point step).
//!
//! After the criterion runs, one table lists the status, iterations and cost that each case took (solved
//! once more, outside any timing).
//!
//! Run: `cargo bench -p tandem-tests --bench nmpc` (criterion's filters work: `... -- warm/`).

use criterion::{BatchSize, Criterion, SamplingMode};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;
use tandem_core::model::problem::Problem;
use tandem_core::nmpc::{Mode, Nmpc, Options, SolveInfo, Start};
use tandem_mission::instance::load_problem;

/// One benchmark instance: the problem and the closed-loop problem one sample later.
struct Case {
    name: String,
    problem: Problem,
    next: Problem,
}

/// Instance files, relative to this crate's manifest directory.
const INSTANCES: [&str; 5] = [
    "../host-sim/tests/data/standstill.json",
    "benches/data/random_000.json",
    "benches/data/random_001.json",
    "benches/data/random_002.json",
    "benches/data/random_003.json",
];

/// The paper's setting: 10 iterations at most.
fn capped() -> Options {
    Options::default()
}

/// Real-time iteration: a shifted solve takes one interior-point step.
fn rti() -> Options {
    Options {
        mode: Mode::RealTimeIteration { steps: 1 },
        ..Options::default()
    }
}

/// Full convergence.
fn converged() -> Options {
    Options {
        max_iter: 100,
        tol: 1e-8,
        ..Options::default()
    }
}

fn solver(options: Options) -> Box<Nmpc> {
    Box::new(Nmpc::new(options))
}

/// A workspace holding the converged solution of `p` (the closed loop's previous cycle), set to `options`
/// for the next solve.
fn solved(p: &Problem, options: Options) -> Box<Nmpc> {
    let mut s = solver(converged());
    s.solve(p, Start::Cold);
    s.options = options;
    s
}

fn load_cases() -> Vec<Case> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    INSTANCES
        .iter()
        .map(|rel| {
            let path = dir.join(rel);
            let problem = load_problem(&path).unwrap_or_else(|e| panic!("{e:#}"));
            let plan = solved(&problem, converged()).trajectory();
            let next = problem.shifted(&plan.x[1]);
            let name = path.file_stem().unwrap().to_string_lossy().into_owned();
            Case { name, problem, next }
        })
        .collect()
}

fn bench_cold(c: &mut Criterion, cases: &[Case], group: &str, options: Options) {
    let mut g = c.benchmark_group(group);
    // Millisecond solves: flat sampling (the same iteration count in every sample).
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for case in cases {
        let mut s = solver(options);
        g.bench_function(case.name.as_str(), |b| {
            b.iter(|| s.solve(black_box(&case.problem), Start::Cold))
        });
    }
    g.finish();
}

fn bench_warm(c: &mut Criterion, cases: &[Case], group: &str, options: Options) {
    let mut g = c.benchmark_group(group);
    // Every timed solve needs an untimed cold solve first: the wall time is about twice the timed total.
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    for case in cases {
        g.bench_function(case.name.as_str(), |b| {
            b.iter_batched_ref(
                || solved(&case.problem, options),
                |s| s.solve(black_box(&case.next), Start::Shifted),
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

fn row(group: &str, name: &str, info: &SolveInfo) {
    println!(
        "{:<16} {:<12} {:<16} {:>5} {:>18.10e} {:>10.2e} {:>10.2e}",
        group,
        name,
        info.status.as_str(),
        info.iterations,
        info.cost,
        info.max_violation,
        info.kkt_residual
    );
}

/// Status and iterations of every case, solved once outside the timing.
fn summary(cases: &[Case]) {
    println!();
    println!(
        "{:<16} {:<12} {:<16} {:>5} {:>18} {:>10} {:>10}",
        "group", "instance", "status", "iter", "cost", "max viol", "KKT res"
    );
    for (group, options) in [("cold", capped()), ("cold_converged", converged())] {
        for case in cases {
            let info = solver(options).solve(&case.problem, Start::Cold);
            row(group, &case.name, &info);
        }
    }
    for (group, options) in [
        ("warm", capped()),
        ("warm_converged", converged()),
        ("warm_rti", rti()),
    ] {
        for case in cases {
            let info = solved(&case.problem, options).solve(&case.next, Start::Shifted);
            row(group, &case.name, &info);
        }
    }
}

fn main() {
    let cases = load_cases();
    let mut c = Criterion::default().configure_from_args();
    bench_cold(&mut c, &cases, "cold", capped());
    bench_cold(&mut c, &cases, "cold_converged", converged());
    bench_warm(&mut c, &cases, "warm", capped());
    bench_warm(&mut c, &cases, "warm_converged", converged());
    bench_warm(&mut c, &cases, "warm_rti", rti());
    c.final_summary();
    summary(&cases);
}
