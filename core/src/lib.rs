//! tandem-core: the allocation-free, `no_std` heart of tandem.
//!
//! Two quadrupeds and a payload as three single rigid bodies coupled by rigid mounts, with control barrier
//! functions against obstacles and the NMPC cost of FORMULATION.md. Everything is generic over a
//! [`Scalar`](scalar::Scalar) so that the same code yields values and exact Jacobians (through
//! [`dual::Dual`] numbers). No heap, no I/O, no clocks: hosts own time and the world.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]

pub mod barrier;
pub mod cost;
pub mod coupling;
pub mod dense_qp;
pub mod dual;
pub mod dynamics;
pub mod estimator;
pub mod eval;
pub mod follow;
pub mod friction;
pub mod gait;
pub mod linalg;
pub mod nmpc;
pub mod planner;
pub mod problem;
pub mod reconstruct;
pub mod robot;
pub mod rotation;
pub mod safety;
pub mod scalar;
pub mod srb;
pub mod team;
pub mod vec3;
pub mod wbc;
pub mod wire;
