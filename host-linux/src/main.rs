//! `tandem-go2`: the Go2 low-level link on a Linux host.
//!
//! `tandem-go2 run CONFIG [--out DIR] [--duration S]` drives the team (see `runtime`).
//!
//! `tandem-go2 echo --domain N [--count K] [--timeout-s S]` reads K `LowState_` samples from `rt/lowstate`,
//! prints each as one JSON line (with whether its CRC holds), answers each with a damping `LowCmd_` on
//! `rt/lowcmd`, and exits 0; it exits 1 when the K states do not arrive within S seconds, 2 on bad usage.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use serde_json::json;
use tandem_core::control::safety::SafetyLimits;
use tandem_core::wire::go2::{LowCmd, LowState};

#[derive(Parser)]
#[command(
    name = "tandem-go2",
    about = "Go2 low-level DDS link (rt/lowstate, rt/lowcmd)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Read LowState_ samples, print them as JSON lines, answer each with a damping LowCmd_.
    Echo {
        /// DDS domain id.
        #[arg(long)]
        domain: u16,
        /// How many states to read.
        #[arg(long, default_value_t = 10)]
        count: usize,
        /// Give up (exit 1) when the states have not all arrived after this long.
        #[arg(long, default_value_t = 20.0)]
        timeout_s: f64,
    },
    /// Run the team: release the sport modes, stand up, carry the payload to the scenario's goal under
    /// the NMPC and the WBCs; Enter, `e` or Ctrl-C stops it (damping).
    Run {
        /// The configuration file (robots, mission scenario, safety, runtime).
        config: PathBuf,
        /// Telemetry directory (run.mcap, summary.json); default the configuration's `runtime.out`.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stop (damping) after this many seconds; default: run until stopped.
        #[arg(long)]
        duration: Option<f64>,
        /// Tests only: inject a fault into one of the runtime's threads, THREAD:WHAT[=S]@T (see
        /// tandem_linux::inject). Never on robots.
        #[arg(long, hide = true, value_name = "THREAD:WHAT[=S]@T")]
        inject: Option<tandem_linux::inject::Injection>,
    },
}

/// One state as a JSON object (selected fields).
pub fn state_json(s: &LowState) -> serde_json::Value {
    json!({
        "tick": s.tick,
        "crc": s.crc,
        "crc_ok": s.crc_ok(),
        "head": s.head,
        "level_flag": s.level_flag,
        "q": s.motor_state.iter().map(|m| m.q).collect::<Vec<_>>(),
        "dq": s.motor_state.iter().map(|m| m.dq).collect::<Vec<_>>(),
        "tau_est": s.motor_state.iter().map(|m| m.tau_est).collect::<Vec<_>>(),
        "quaternion": s.imu_state.quaternion,
        "gyroscope": s.imu_state.gyroscope,
        "accelerometer": s.imu_state.accelerometer,
        "foot_force": s.foot_force,
        "power_v": s.power_v,
        "soc": s.bms_state.soc,
    })
}

fn echo(domain: u16, count: usize, timeout: Duration) -> Result<(), String> {
    let deadline = Instant::now() + timeout;
    let participant =
        tandem_dds::participant(domain, std::net::Ipv4Addr::LOCALHOST).map_err(|e| e.to_string())?;
    let mut link = tandem_dds::ControllerLink::on(&participant).map_err(|e| e.to_string())?;
    eprintln!(
        "tandem-go2: domain {}, waiting for {count} LowState_ on {}",
        link.domain_id(),
        tandem_dds::LOWSTATE_TOPIC
    );
    let cmd = LowCmd::damping(SafetyLimits::default().damping_kd as f32);
    let (mut received, mut bad_crc) = (0usize, 0usize);
    while received < count {
        if Instant::now() >= deadline {
            return Err(format!(
                "timeout after {:.1} s: {received} of {count} LowState_ received",
                timeout.as_secs_f64()
            ));
        }
        let Some(state) = link.try_take().map_err(|e| e.to_string())? else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        received += 1;
        if !state.crc_ok() {
            bad_crc += 1;
            eprintln!(
                "tandem-go2: CRC mismatch on tick {}: crc 0x{:08x}, computed 0x{:08x}",
                state.tick,
                state.crc,
                state.compute_crc()
            );
        }
        println!("{}", state_json(&state));
        // A best-effort writer drops what it writes before it has matched a reader: wait for the peer's.
        while link.matched_readers() == 0 {
            if Instant::now() >= deadline {
                return Err("timeout: no reader of rt/lowcmd matched".into());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        link.write(cmd).map_err(|e| e.to_string())?;
    }
    eprintln!("tandem-go2: {received} LowState_ received, {bad_crc} CRC mismatches, {received} LowCmd_ sent");
    // Let the last commands leave before the participant goes.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            config,
            out,
            duration,
            inject,
        } => {
            if duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
                eprintln!("tandem-go2: --duration must be a positive number of seconds");
                return ExitCode::from(2);
            }
            let result = tandem_linux::config::Config::load(&config).and_then(|loaded| {
                let out = out.unwrap_or_else(|| loaded.config.runtime.out.clone());
                let summary = tandem_linux::runtime::run(&loaded, &out, duration, inject)?;
                println!("{}", serde_json::to_string_pretty(&summary)?);
                Ok(())
            });
            match result {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("tandem-go2: error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Echo {
            domain,
            count,
            timeout_s,
        } => {
            if !(timeout_s.is_finite() && timeout_s > 0.0) {
                eprintln!("tandem-go2: --timeout-s must be a positive number of seconds");
                return ExitCode::from(2);
            }
            match echo(domain, count, Duration::from_secs_f64(timeout_s)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("tandem-go2: error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
