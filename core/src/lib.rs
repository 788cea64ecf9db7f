//! tandem-core: the allocation-free, `no_std` heart of tandem.
//!
//! Two quadrupeds and a payload as three single rigid bodies coupled by rigid mounts, with control barrier
//! functions against obstacles and the NMPC cost of FORMULATION.md. Everything is generic over a
//! [`Scalar`](math::scalar::Scalar) so that the same code yields values and exact Jacobians (through
//! [`Dual`](math::dual::Dual) numbers). No heap, no I/O, no clocks: hosts own time and the world.
//!
//! The folders are the layers, each using only those above it in this list:
//!
//! - [`math`]: the scalar the models are written over, dual numbers, 3-vectors and rotations, dense kernels;
//! - [`model`]: the team of three single rigid bodies, its coupling, barriers, cost, friction, the statically
//!   sized [`Problem`](model::problem::Problem) and its evaluation (FORMULATION.md);
//! - [`robot`]: robot descriptions (Go2, Go1, A1), from which everything robot-specific is derived, its SRB
//!   included;
//! - [`dynamics`]: full-order rigid-body dynamics of one robot;
//! - [`nmpc`]: the interior-point solver of the problem;
//! - [`wbc`]: the whole-body controller and its dense QP;
//! - [`control`]: what runs the controllers in time: gait, planner, plan following, estimation, safety;
//! - [`wire`]: messages that cross a process boundary (Go2 low-level, Unitree RPC, the host–MCU link).
#![cfg_attr(not(test), no_std)]
// Unsafe code is refused everywhere but in the SIMD path of `math::gemm` (CPU feature detection and
// intrinsics), where each block says why it holds.
#![deny(unsafe_code)]

pub mod control;
pub mod dynamics;
pub mod math;
pub mod model;
pub mod nmpc;
pub mod robot;
pub mod wbc;
pub mod wire;
