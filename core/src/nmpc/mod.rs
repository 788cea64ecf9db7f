//! The NMPC of FORMULATION.md and its primal-dual interior-point solver.
//!
//! `w = [x₀, u₀, …, u_{N−1}, x_N]` with `x₀` fixed to the measurement; forward-Euler team dynamics and the
//! acceleration-level coupling rows as equalities; friction pyramids and the HOCBF rows `ψ₂ ≥ 0` of every
//! body × obstacle × stage as inequalities, the latter softened by slacks under an exact L1 penalty so a
//! plan comes back even when safety cannot be met. Everything is statically sized: the workspace is one
//! [`Nmpc`] value of [`WORKSPACE_BYTES`] bytes.

mod iterate;
pub mod kkt;
pub mod layout;
mod linearize;
mod merit;
pub mod qp;
mod rows;
pub mod solver;
pub mod stage;
mod start;

pub use solver::{
    IterationLog, Mode, Nmpc, Options, Outcome, Relaxation, SolveInfo, Start, Status, WORKSPACE_BYTES,
};
