//! The `tandem-sim` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tandem_core::eval::evaluate;
use tandem_core::nmpc::{IterationLog, Nmpc, Options};
use tandem_sim::evaluate::EvalReport;
use tandem_sim::instance::load_problem;
use tandem_sim::solution::ResultFile;
use tandem_sim::solve::{closed_loop, result_file, solve_repeated, StartFrom};

#[derive(Parser)]
#[command(
    name = "tandem-sim",
    version,
    about = "tandem: two quadrupeds carrying one payload — simulator and tools"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Score a candidate solution of an instance: cost, its breakdown, the largest violation per family.
    Eval {
        /// Problem instance (FORMULATION.md JSON).
        instance: PathBuf,
        /// Candidate solution (a result file; only `x` and `u` are read).
        #[arg(long)]
        solution: PathBuf,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Solve an instance with tandem's interior-point NMPC and write the result file.
    Solve {
        /// Problem instance (FORMULATION.md JSON).
        instance: PathBuf,
        /// Solve this many times from the same start and report timing statistics.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// Start every solve from scratch (the default unless --warm is given).
        #[arg(long, conflicts_with = "warm")]
        cold: bool,
        /// Start every solve from this result file's trajectory.
        #[arg(long)]
        warm: Option<PathBuf>,
        /// Iteration cap.
        #[arg(long, default_value_t = 10)]
        max_iter: usize,
        /// Convergence tolerance.
        #[arg(long, default_value_t = 1e-8)]
        tol: f64,
        /// Time budget per solve (ms): the solve stops after the iteration that ends past it.
        #[arg(long, value_name = "MS")]
        budget_ms: Option<f64>,
        /// Write the result file here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Print the KKT measures of every iteration.
        #[arg(long)]
        trace: bool,
        /// After the solve, run this many closed-loop cycles on the model itself (shift, warm-start,
        /// solve) and report their iterations and times.
        #[arg(long, value_name = "CYCLES")]
        closed_loop: Option<usize>,
    },
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

fn print_iteration(l: &IterationLog) {
    // A closed pipe only ends the trace.
    let _ = writeln!(
        std::io::stdout(),
        "iter {:>3}  primal {:.3e}  dual {:.3e}  compl {:.3e}  alpha {:.2e} / {:.2e}",
        l.iteration,
        l.primal,
        l.dual,
        l.complementarity,
        l.alpha_primal,
        l.alpha_dual
    );
}

fn run(cli: Cli, out: &mut impl Write) -> Result<()> {
    match cli.command {
        Command::Eval {
            instance,
            solution,
            json,
        } => {
            let problem = load_problem(&instance)?;
            let traj = ResultFile::read(&solution)?
                .to_trajectory()
                .with_context(|| format!("invalid solution {}", solution.display()))?;
            let report = EvalReport::from(&evaluate(&problem, &traj));
            write!(out, "{}", report.to_text())?;
            if let Some(out) = json {
                write_json(&out, &report)?;
            }
            Ok(())
        }
        Command::Solve {
            instance,
            repeat,
            cold: _,
            warm,
            max_iter,
            tol,
            budget_ms,
            json,
            trace,
            closed_loop: cycles,
        } => {
            let problem = load_problem(&instance)?;
            let from = match warm {
                Some(path) => StartFrom::Trajectory(Box::new(
                    ResultFile::read(&path)?
                        .to_trajectory()
                        .with_context(|| format!("invalid warm start {}", path.display()))?,
                )),
                None => StartFrom::Cold,
            };
            let mut solver = Box::new(Nmpc::new(Options {
                max_iter,
                tol,
                ..Options::default()
            }));
            if trace {
                solver.trace = Some(print_iteration);
            }
            let budget = match budget_ms {
                Some(ms) if ms.is_finite() && ms > 0.0 => Some(std::time::Duration::from_secs_f64(ms * 1e-3)),
                Some(ms) => anyhow::bail!("--budget-ms must be a positive number of milliseconds, got {ms}"),
                None => None,
            };
            let (info, traj, timing) = solve_repeated(&problem, &mut solver, &from, repeat, budget);
            writeln!(
                out,
                "status {}  iterations {}  cost {:.10e}  max violation {:.3e}  KKT residual {:.3e}",
                info.status.as_str(),
                info.iterations,
                info.cost,
                info.max_violation,
                info.kkt_residual
            )?;
            if info.relaxed_rows > 0 {
                writeln!(
                    out,
                    "relaxed barrier rows: {} (largest {:.3e} m)",
                    info.relaxed_rows, info.max_relaxation
                )?;
                for r in solver.relaxations(&problem) {
                    writeln!(
                        out,
                        "  stage {} body {} obstacle {}: {:.3e} m",
                        r.stage, r.body, r.obstacle, r.amount
                    )?;
                }
            }
            writeln!(
                out,
                "solve ms over {} repeats: median {:.4}  mean {:.4}  p99 {:.4}  max {:.4}",
                timing.repeats, timing.median, timing.mean, timing.p99, timing.max
            )?;
            if let Some(out) = json {
                write_json(&out, &result_file(&info, &traj, timing))?;
            }
            if let Some(n) = cycles {
                let run = closed_loop(&problem, &mut solver, n);
                let mut ms: Vec<f64> = run.iter().map(|c| c.ms).collect();
                let iters: Vec<usize> = run.iter().map(|c| c.info.iterations).collect();
                let st = tandem_sim::solve::stats(&mut ms);
                writeln!(out,
                    "closed loop, {} warm cycles: iterations {:?}\n  solve ms: median {:.4}  mean {:.4}  p99 {:.4}  max {:.4}",
                    n, iters, st.median, st.mean, st.p99, st.max
                )?;
                for c in run
                    .iter()
                    .filter(|c| c.info.status != tandem_core::nmpc::Status::Converged)
                {
                    writeln!(out, "  cycle status {}", c.info.status.as_str())?;
                }
            }
            if let tandem_core::nmpc::Status::InvalidInput(e) = info.status {
                anyhow::bail!("invalid input: {e}");
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse(), &mut std::io::stdout().lock()) {
        Ok(()) => ExitCode::SUCCESS,
        // Output piped into `head` and closed early is not a failure of the command.
        Err(e)
            if e.downcast_ref::<std::io::Error>().map(|e| e.kind())
                == Some(std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("tandem-sim: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
