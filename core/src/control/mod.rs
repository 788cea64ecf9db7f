//! What turns the solvers into a controller running in time: the trot ([`gait`]), the tick-by-tick problem
//! builder ([`planner`]), one robot's share of a plan at any instant ([`follow`]), the SRB state estimator
//! ([`estimator`]) and its fusion of an absolute pose source ([`localization`]), the payload's state from the robots' ([`reconstruct`]) and its mass and centre from their forces ([`payload`]), the safety supervisor
//! ([`safety`]), the robots' own sensors' monitors ([`health`]) and the last check of every command before it is sent ([`command_check`]).

pub mod command_check;
pub mod estimator;
pub mod follow;
pub mod gait;
pub mod health;
pub mod localization;
pub mod payload;
pub mod planner;
pub mod reconstruct;
pub mod safety;
