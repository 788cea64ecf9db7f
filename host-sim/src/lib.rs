//! tandem-sim: the host side of tandem that runs on a desktop — instance and result files, the evaluation
//! of candidate solutions, and (in later issues) the simulator and its scenarios.

pub mod evaluate;
pub mod instance;
pub mod solution;
pub mod solve;
