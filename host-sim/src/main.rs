//! The `tandem-sim` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tandem_core::eval::evaluate;
use tandem_sim::evaluate::EvalReport;
use tandem_sim::instance::load_problem;
use tandem_sim::solution::ResultFile;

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
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

fn run(cli: Cli) -> Result<()> {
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
            print!("{}", report.to_text());
            if let Some(out) = json {
                write_json(&out, &report)?;
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tandem-sim: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
