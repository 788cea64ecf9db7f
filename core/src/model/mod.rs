//! The optimal control problem of FORMULATION.md: three single rigid bodies ([`srb`]) coupled by rigid
//! mounts ([`team`], [`coupling`]), discrete-time control barrier functions ([`barrier`]), the cost
//! ([`cost`]) and friction pyramids ([`friction`]), the statically sized [`Problem`](problem::Problem), and
//! the evaluation of a candidate solution against it ([`eval`]).

pub mod barrier;
pub mod cost;
pub mod coupling;
pub mod eval;
pub mod friction;
pub mod problem;
pub mod srb;
pub mod team;
