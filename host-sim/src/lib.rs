//! tandem-sim: the host side of tandem that runs on a desktop — instance and result files, the evaluation
//! of candidate solutions, the SRB plant and the closed-loop simulator with its scenarios, logs and plots.

pub mod evaluate;
pub mod instance;
pub mod mcap;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod noise;
pub mod plant;
pub mod plot;
pub mod record;
pub mod run;
pub mod scenario;
pub mod solution;
pub mod solve;
pub mod sweep;
