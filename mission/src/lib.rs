//! tandem-mission: what every host of tandem shares, between the `no_std` core and the hosts (the simulator,
//! the Linux runtime). The scenario file and the [`setup::Setup`] derived once from it, so that the simulator
//! and the robots run the same controller from the same file; the FORMULATION.md instance and result files;
//! the MCAP writer both hosts log with.

pub mod instance;
pub mod mcap;
pub mod scenario;
pub mod setup;
pub mod solution;
