//! The `tandem-sim` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tandem_core::model::eval::evaluate;
use tandem_core::nmpc::{IterationLog, Mode, Nmpc, Options};
use tandem_mission::instance::load_problem;
use tandem_mission::scenario::{DenseProducts, ForceBound, Scenario};
use tandem_mission::solution::ResultFile;
use tandem_sim::evaluate::EvalReport;
use tandem_sim::firmware::{Board, FirmwareLink};
use tandem_sim::record::read_log;
use tandem_sim::run::{write_outputs, ControllerKind};
use tandem_sim::solve::{closed_loop, result_file, solve_repeated, StartFrom};
use tandem_sim::sweep::{self, default_noise, SweepConfig, SweepPlant};

/// `solve --simd`, `run --simd`: the scenario key `[controller] dense_products` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum SimdArg {
    Auto,
    Portable,
}

/// `run --controller`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ControllerArg {
    InProcess,
    Firmware,
}

impl From<SimdArg> for DenseProducts {
    fn from(arg: SimdArg) -> DenseProducts {
        match arg {
            SimdArg::Auto => DenseProducts::Auto,
            SimdArg::Portable => DenseProducts::Portable,
        }
    }
}

/// `solve --mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    Converged,
    Rti,
}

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
        /// The factorization's dense products: `auto` (the fastest this CPU runs: AVX2 + FMA where it
        /// has them) or `portable` (the firmware's arithmetic).
        #[arg(long, value_enum, default_value_t = SimdArg::Auto)]
        simd: SimdArg,
        /// How the `--closed-loop` cycles solve: `converged` or `rti` (one interior-point step per
        /// cycle from the shifted plan), as the scenario key `[controller] mode`.
        #[arg(long, value_enum, default_value_t = ModeArg::Converged)]
        mode: ModeArg,
        /// With `--mode rti`: interior-point steps per cycle.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
        rti_steps: u16,
    },
    /// Simulate a scenario in closed loop (SRB plant, NMPC at 60 Hz) and write its summary, log and plots.
    Run {
        /// Scenario file (TOML; see host-sim/scenarios/ and the README).
        scenario: PathBuf,
        /// Output folder (default: out/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the scenario's duration (s).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Skip the plots (summary and log only).
        #[arg(long)]
        no_plots: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// The plant: `srb` (three rigid bodies) or `mujoco` (two full Go2s and the payload in MuJoCo,
        /// a whole-body controller per robot; needs the `mujoco` feature).
        #[arg(long, default_value = "srb")]
        plant: String,
        /// With `--plant mujoco`: each tick's plan takes effect this long after the measurement it starts
        /// from, the previous plan followed until then — the robot's case, where a plan arrives a solve
        /// and a DDS hop late (about `tandem-go2`'s solve time, summary.json's `solve_ms_median`), in the
        /// lockstep loop.
        #[arg(long, value_name = "MS", default_value_t = 0.0)]
        plan_delay_ms: f64,
        /// With `--plant mujoco`: the controllers work on each robot's estimate, as `tandem-go2` does (the
        /// bridge's sensor sample: IMU and encoders; leg odometry, no pose source), not on MuJoCo's truth.
        #[arg(long)]
        estimate: bool,
        /// Override the scenario's `[controller] dense_products`: `portable` gives every machine the same
        /// arithmetic, so that runs on two architectures can be compared bit for bit.
        #[arg(long, value_enum)]
        simd: Option<SimdArg>,
        /// Where the NMPC and its planner run: `in-process`, or `firmware` — on the Cortex-M7 firmware
        /// under QEMU (`qemu-system-arm`, mps2-an500), in lockstep over its UART, or on a board on a CAN-FD
        /// bus (`--firmware-link`; README, Hardware in the loop).
        #[arg(long, value_enum, default_value_t = ControllerArg::InProcess)]
        controller: ControllerArg,
        /// With `--controller firmware`: the firmware ELF (default: the README's build of `tandem-hil`).
        #[arg(long, value_name = "ELF")]
        firmware: Option<PathBuf>,
        /// With `--controller firmware`: `uart` (the firmware under QEMU, over its UART) or `can:IFACE` (a
        /// board on the CAN-FD bus at the SocketCAN interface IFACE, instead of QEMU).
        #[arg(long, value_name = "LINK", default_value = "uart")]
        firmware_link: FirmwareLink,
        /// With `--controller firmware`: lose (`drop:P`), corrupt (`corrupt:P`, one bit flipped), and on a
        /// CAN bus also repeat (`duplicate:P`) or swap with the next (`reorder:P`) each frame of the link,
        /// either way, with probability P (seeded from the scenario's seed).
        #[arg(long, value_name = "FAULT")]
        link_fault: Option<tandem_sim::firmware::LinkFault>,
        /// With `--controller firmware`: write every frame of the link as the CAN-FD frames it would be on
        /// a bus, in candump's log format, and beside it (`.messages.jsonl`) the messages they carry.
        #[arg(long, value_name = "FILE")]
        can_log: Option<PathBuf>,
    },
    /// Monte Carlo robustness of a scenario: true payload mass (model fixed), push magnitude and random
    /// obstacle layouts. Writes sweep.csv, sweep.json and success-rate plots.
    Sweep {
        /// Base scenario (its layout, model and task).
        #[arg(default_value = "host-sim/scenarios/exp1.toml")]
        scenario: PathBuf,
        /// True payload masses (kg): `FROM:TO:STEP` or a comma list; empty to skip.
        #[arg(long, default_value = "1:20:1")]
        masses: String,
        /// Push magnitudes on robot 2, sideways over 0.2 s (N): `FROM:TO:STEP` or a comma list.
        #[arg(long, default_value = "0:300:50")]
        pushes: String,
        /// Random obstacle layouts.
        #[arg(long, default_value_t = 10)]
        layouts: usize,
        /// Runs per swept value, each with its own sensor-noise seed.
        #[arg(long, default_value_t = 1)]
        seeds: u64,
        /// Run without sensor noise.
        #[arg(long)]
        no_noise: bool,
        /// The plant: `srb` or `mujoco` (feature `mujoco`: each robot a full-order Go2 with its WBC).
        #[arg(long, default_value = "srb")]
        plant: String,
        /// `[controller] estimate_payload` for every run: `off` (the model fixed), `on`, or `both` (every
        /// case twice, to compare).
        #[arg(long, default_value = "off")]
        estimate_payload: String,
        /// The NMPC's normal-force bound per foot for every run, in N or `motors` (what the robot's motors
        /// push at its home pose), instead of the base scenario's `controller.fz_max` (the paper's 150 N): a
        /// model that knows a heavy payload needs more.
        #[arg(long)]
        fz_max: Option<ForceBound>,
        /// Worker threads (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Output folder.
        #[arg(long, default_value = "out/sweep")]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Serve a scenario's MuJoCo simulation as two Go2s over DDS in real time (rt/lowstate at 500 Hz,
    /// rt/lowcmd applied at 1 kHz), one loopback domain per robot, for the controller runtime to run
    /// against. Writes bridge.jsonl and summary.json. Needs the `mujoco` feature.
    Bridge {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// The simulator: `mujoco` (the only one).
        #[arg(long, default_value = "mujoco")]
        plant: String,
        /// DDS domains of robot 1 and robot 2.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        domains: Vec<u16>,
        /// Start both robots released from sport mode: their low-level commands apply from the start.
        #[arg(long)]
        released: bool,
        /// Simulated seconds (default: the scenario's duration).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Output folder (default: out/bridge/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Where the robots start: `lying` (legs folded, as a Go2 after StandDown and ReleaseMode) or
        /// `standing` (the sport mode's stand).
        #[arg(long, default_value = "lying")]
        start: String,
        /// Fault injection into the fault robot's states from simulated time T (s), repeatable:
        /// corrupt_crc and nan strike one state; frozen_tick, tilt, hot_motor, motor_error, motor_lost,
        /// battery_low and remote_stop last.
        #[arg(long, value_name = "KIND@T")]
        fault: Vec<String>,
        /// The robot the faults go to.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
        fault_robot: u8,
        /// Odometry (rt/utlidar/robot_odom) messages per second (default 15).
        #[arg(long, value_name = "HZ")]
        pose_rate: Option<f64>,
        /// Odometry latency from the pose's stamp to its publication (default 70).
        #[arg(long, value_name = "MS")]
        pose_latency_ms: Option<f64>,
        /// Odometry fault of the fault robot: `drop_at:T` publishes none from simulated time T (s) on.
        #[arg(long, value_name = "drop_at:T")]
        pose_fault: Option<String>,
        /// The scenario's pushes this many seconds later than its times: a runtime walks only after its
        /// start sequence (tandem-go2: stand-up and settle, about 2.2 s from its first command).
        #[arg(long, value_name = "S", default_value_t = 0.0)]
        push_offset: f64,
        /// No progress lines on stderr.
        #[arg(long)]
        quiet: bool,
    },
    /// Redraw a run's plots from its log (steps.jsonl).
    Plot {
        /// Run folder holding steps.jsonl; the plots are written beside it.
        dir: PathBuf,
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

/// A progress bar on stderr (drawn only on a terminal), or none.
fn progress(total: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ticks, {elapsed} (eta {eta})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}

/// `FROM:TO:STEP` (inclusive of TO within rounding) or a comma list of numbers; empty for none.
fn values(flag: &str, text: &str) -> Result<Vec<f64>> {
    let num = |s: &str| -> Result<f64> {
        let v: f64 = s
            .trim()
            .parse()
            .with_context(|| format!("{flag}: `{s}` is not a number"))?;
        anyhow::ensure!(v.is_finite(), "{flag}: `{s}` is not finite");
        Ok(v)
    };
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    let parts: Vec<&str> = text.split(':').collect();
    match parts.as_slice() {
        [from, to, step] => {
            let (from, to, step) = (num(from)?, num(to)?, num(step)?);
            anyhow::ensure!(
                step > 0.0 && to >= from,
                "{flag}: need FROM <= TO and STEP > 0 in `{text}`"
            );
            let n = ((to - from) / step + 1e-9).floor() as usize;
            anyhow::ensure!(n < 10_000, "{flag}: `{text}` asks for {n} values");
            Ok((0..=n).map(|i| from + i as f64 * step).collect())
        }
        [_] => text.split(',').map(num).collect(),
        _ => anyhow::bail!("{flag}: expected FROM:TO:STEP or a comma list, got `{text}`"),
    }
}

fn run(cli: Cli, out: &mut impl Write) -> Result<()> {
    match cli.command {
        Command::Run {
            scenario,
            out: dir,
            duration,
            no_plots,
            quiet,
            plant,
            plan_delay_ms,
            estimate,
            simd,
            controller,
            firmware,
            firmware_link,
            link_fault,
            can_log,
        } => {
            let controller = match controller {
                ControllerArg::InProcess => {
                    anyhow::ensure!(
                        firmware.is_none()
                            && firmware_link == FirmwareLink::Uart
                            && link_fault.is_none()
                            && can_log.is_none(),
                        "--firmware, --firmware-link, --link-fault and --can-log need --controller firmware"
                    );
                    ControllerKind::InProcess
                }
                ControllerArg::Firmware => {
                    anyhow::ensure!(
                        plant == "srb",
                        "--controller firmware runs the NMPC on the firmware against the SRB plant; the \
                         MuJoCo plant's whole-body controllers run in this process (drop --plant {plant})"
                    );
                    let board = match firmware_link {
                        FirmwareLink::Uart => Board::Qemu {
                            elf: tandem_sim::firmware::firmware_elf(firmware.as_deref())?,
                        },
                        FirmwareLink::Can(iface) => {
                            anyhow::ensure!(
                                firmware.is_none(),
                                "--firmware names the ELF QEMU runs; a board on the bus runs its own"
                            );
                            Board::Can(tandem_sim::socketcan::CanBus::open(&iface)?)
                        }
                    };
                    ControllerKind::Firmware {
                        board,
                        fault: link_fault,
                        can_log,
                    }
                }
            };
            let mut sc = Scenario::read(&scenario)?;
            if let Some(simd) = simd {
                sc.controller.dense_products = simd.into();
            }
            if let Some(d) = duration {
                if !(d.is_finite() && d > 0.0) {
                    anyhow::bail!("--duration must be a positive number of seconds, got {d}");
                }
                sc.duration_s = d;
            }
            let dir = dir.unwrap_or_else(|| Path::new("out").join(&sc.name));
            let bar = progress(0, quiet);
            bar.set_message(sc.name.clone());
            let mut tick = |done, total| {
                bar.set_length(total);
                bar.set_position(done);
            };
            let result = match plant.as_str() {
                "srb" => {
                    anyhow::ensure!(
                        plan_delay_ms == 0.0 && !estimate,
                        "--plan-delay-ms and --estimate need --plant mujoco (the SRB plant has no \
                         whole-body controllers, nor sensors to estimate from)"
                    );
                    tandem_sim::run::run(&sc, &controller, &mut tick)?
                }
                #[cfg(feature = "mujoco")]
                "mujoco" => {
                    let options = tandem_sim::mujoco::plant::LoopOptions {
                        plan_delay: plan_delay_ms * 1e-3,
                        estimate,
                    };
                    tandem_sim::mujoco::plant::run_mujoco(&sc, options, &mut tick)?
                }
                #[cfg(not(feature = "mujoco"))]
                "mujoco" => anyhow::bail!(
                    "--plant mujoco needs a build with the `mujoco` feature (see tools/setup-mujoco.sh)"
                ),
                other => anyhow::bail!("--plant: unknown plant `{other}` (srb or mujoco)"),
            };
            bar.finish_and_clear();
            let files = write_outputs(&dir, &result, !no_plots)?;
            writeln!(out, "{}", tandem_sim::run::report(&result))?;
            writeln!(
                out,
                "wrote {} files to {} (the full summary in summary.json)",
                files.len(),
                dir.display()
            )?;
            Ok(())
        }
        Command::Sweep {
            scenario,
            masses,
            pushes,
            layouts,
            seeds,
            no_noise,
            plant,
            estimate_payload,
            fz_max,
            jobs,
            out: dir,
            quiet,
        } => {
            let mut base = Scenario::read(&scenario)?;
            if let Some(f) = fz_max {
                base.controller.fz_max = f;
                base.validate().context("--fz-max")?;
            }
            let plant = match plant.as_str() {
                "srb" => SweepPlant::Srb,
                #[cfg(feature = "mujoco")]
                "mujoco" => SweepPlant::Mujoco,
                #[cfg(not(feature = "mujoco"))]
                "mujoco" => anyhow::bail!(
                    "--plant mujoco needs a build with the `mujoco` feature (see tools/setup-mujoco.sh)"
                ),
                other => anyhow::bail!("--plant: unknown plant `{other}` (srb or mujoco)"),
            };
            let estimate = match estimate_payload.as_str() {
                "off" => vec![false],
                "on" => vec![true],
                "both" => vec![false, true],
                other => anyhow::bail!("--estimate-payload: `off`, `on` or `both`, got `{other}`"),
            };
            let cfg = SweepConfig {
                plant,
                estimate,
                masses: values("--masses", &masses)?,
                pushes: values("--pushes", &pushes)?,
                layouts,
                seeds: seeds.max(1),
                noise: if no_noise {
                    Default::default()
                } else {
                    default_noise()
                },
                jobs: jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
                base,
            };
            let bar = progress(cfg.cases().len() as u64, quiet);
            bar.set_message(format!("sweep {}", cfg.base.name));
            let rows = cfg.run(&|done, _| bar.set_position(done as u64));
            bar.finish_and_clear();
            let robot = cfg.base.robot.description().total_mass();
            let summary = sweep::summarize(&cfg.base, cfg.plant, robot, &rows);
            let files = sweep::write_outputs(&dir, &summary, &rows)?;
            writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)?;
            for setting in &summary.settings {
                if let Some(m) = setting.heaviest_payload_kg {
                    writeln!(
                        out,
                        "heaviest payload carried through {}'s layout{}: {m} kg ({:.1} % of a {robot:.1} kg \
                         robot; the paper: 11.2 kg, 74.67 %)",
                        cfg.base.name,
                        if setting.estimate { " with the payload estimated" } else { " with the model fixed" },
                        100.0 * m / robot
                    )?;
                }
            }
            writeln!(out, "wrote {} files to {}", files.len(), dir.display())?;
            Ok(())
        }
        #[cfg(feature = "mujoco")]
        Command::Bridge {
            scenario,
            plant,
            domains,
            released,
            duration,
            out: dir,
            start,
            fault,
            fault_robot,
            pose_rate,
            pose_latency_ms,
            pose_fault,
            push_offset,
            quiet,
        } => {
            use std::sync::atomic::{AtomicBool, Ordering};
            use std::sync::Arc;
            use tandem_sim::mujoco::bridge::{Bridge, BridgeOptions, PoseFault, StateFault};
            use tandem_sim::mujoco::lio::LioParams;
            anyhow::ensure!(plant == "mujoco", "--plant: the bridge runs `mujoco` only, got `{plant}`");
            let domains: [u16; tandem_core::model::team::ROBOTS] = domains
                .try_into()
                .map_err(|d: Vec<u16>| anyhow::anyhow!("--domains: expected two domains A,B, got {d:?}"))?;
            let sc = Scenario::read(&scenario)?;
            let defaults = LioParams::default();
            let lio = LioParams {
                rate_hz: pose_rate.unwrap_or(defaults.rate_hz),
                latency_s: pose_latency_ms.map_or(defaults.latency_s, |ms| ms * 1e-3),
                ..defaults
            };
            let pose_fault = pose_fault
                .map(|f| f.parse::<PoseFault>())
                .transpose()
                .map_err(anyhow::Error::msg)?;
            let faults = fault
                .iter()
                .map(|f| StateFault::parse(f))
                .collect::<Result<Vec<_>, _>>()
                .map_err(anyhow::Error::msg)?;
            let opts = BridgeOptions {
                domains,
                duration_s: duration,
                out: dir.unwrap_or_else(|| Path::new("out").join("bridge").join(&sc.name)),
                released,
                start: start.parse().map_err(anyhow::Error::msg)?,
                faults,
                fault_robot: usize::from(fault_robot - 1),
                lio,
                pose_fault,
                push_offset_s: push_offset,
                quiet,
            };
            let stop = Arc::new(AtomicBool::new(false));
            let flag = Arc::clone(&stop);
            ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
                .context("installing the SIGINT/SIGTERM handler")?;
            let mut bridge = Bridge::new(&sc, &opts)?;
            let summary = bridge.run(&stop)?;
            writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)?;
            writeln!(out, "wrote bridge.jsonl and summary.json to {}", opts.out.display())?;
            Ok(())
        }
        #[cfg(not(feature = "mujoco"))]
        Command::Bridge { .. } => anyhow::bail!(
            "bridge needs a build with the `mujoco` feature: cargo build --release -p tandem-sim --features mujoco \
             (after `eval \"$(bash tools/setup-mujoco.sh)\"`)"
        ),
        Command::Plot { dir } => {
            let (header, steps) = read_log(&dir.join("steps.jsonl"))?;
            for f in tandem_sim::plot::write_run_plots(&dir, &header, &steps)? {
                writeln!(out, "{}", f.display())?;
            }
            Ok(())
        }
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
            simd,
            mode,
            rti_steps,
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
                simd: DenseProducts::from(simd).simd(),
                mode: match mode {
                    ModeArg::Converged => Mode::Converged,
                    ModeArg::Rti => Mode::RealTimeIteration {
                        steps: usize::from(rti_steps),
                    },
                },
                ..Options::default()
            }));
            writeln!(out, "dense products: {:?}", solver.options.simd)?;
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
                write_json(&out, &result_file(&info, &traj, timing.clone()))?;
            }
            if tandem_core::math::flops::take().is_some() {
                // One more solve from the same start, counted alone.
                let (counted, _, _) = solve_repeated(&problem, &mut solver, &from, 1, budget);
                let n = tandem_core::math::flops::take().unwrap_or(0) as f64;
                let per = n / (counted.iterations.max(1)) as f64;
                writeln!(
                    out,
                    "linear algebra, counted: {:.3} MFLOP per solve, {:.3} MFLOP per iteration ({} iterations); \
                     over this build's median time (counting included) {:.2} GFLOP/s",
                    n * 1e-6,
                    per * 1e-6,
                    counted.iterations,
                    n / (timing.median * 1e-3) * 1e-9
                )?;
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
