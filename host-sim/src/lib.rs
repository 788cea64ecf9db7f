//! tandem-sim: the host side of tandem that runs on a desktop — the evaluation and solving of instance
//! files, the SRB plant and the closed-loop simulator of scenarios (the files themselves and their setup are
//! `tandem-mission`'s), logs and plots.

pub mod can_log;
pub mod evaluate;
pub mod firmware;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod noise;
pub mod plant;
pub mod plot;
pub mod qemu;
pub mod record;
pub mod run;
pub mod socketcan;
pub mod solve;
pub mod sweep;
pub mod transport;
