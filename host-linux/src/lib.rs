//! tandem-linux: the runtime of a Linux computer driving two Go2s over DDS (`tandem-go2`).
//!
//! - [`config`]: the configuration file (robots, interfaces, domains, gains, safety, the mission).
//! - [`runtime`]: the start sequence and the threads; [`robot_loop`] (one per robot, 500 Hz) and
//!   [`nmpc_loop`] (60 Hz), their [`clock`], the operator's [`stop`]s, the [`supervisor`] of the threads,
//!   and the test-only faults it is tested with ([`inject`]).
//! - [`command`]: between the core's numbers and the Go2's messages.
//! - [`telemetry`]: the MCAP log and the run's summary.

pub mod clock;
pub mod command;
pub mod config;
pub mod inject;
pub mod nmpc_loop;
pub mod pose;
pub mod robot_loop;
pub mod runtime;
pub mod stop;
pub mod supervisor;
pub mod telemetry;
