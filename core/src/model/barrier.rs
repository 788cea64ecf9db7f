//! Discrete-time higher-order control barrier functions (FORMULATION.md, relative degree 2).
//!
//! For body b and obstacle ℓ: `h(p) = ‖p_xy − oℓ‖ − d_thr`,
//! `ψ₁(x) = h(p + Ts ṗ) − (1 − α₁) h(p)` and `ψ₂,k = ψ₁(x_{k+1}) − (1 − α₂) ψ₁(x_k) ≥ 0`.

use crate::math::scalar::Scalar;
/// Bodies a barrier guards: every body of the team.
pub use crate::model::team::BODIES;
use crate::model::team::{state_offset, NX};

/// Safety margin and class-K gains of the barriers.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CbfParams {
    pub d_thr: f64,
    pub alpha1: f64,
    pub alpha2: f64,
}

/// `h`: planar distance of a point to the obstacle minus the margin (m).
pub fn h<S: Scalar>(cbf: &CbfParams, px: S, py: S, obstacle: [f64; 2]) -> S {
    let dx = px - S::c(obstacle[0]);
    let dy = py - S::c(obstacle[1]);
    (dx * dx + dy * dy).sqrt() - S::c(cbf.d_thr)
}

/// `h` of body `body` in global state `x`.
pub fn h_body<S: Scalar>(cbf: &CbfParams, x: &[S; NX], body: usize, obstacle: [f64; 2]) -> S {
    let o = state_offset(body);
    h(cbf, x[o], x[o + 1], obstacle)
}

/// The smallest `h` of body `body` in global state `x` against any of `obstacles` (∞ without any): how
/// close a body comes, as monitors and summaries measure it.
pub fn min_h_body(cbf: &CbfParams, x: &[f64; NX], body: usize, obstacles: &[[f64; 2]]) -> f64 {
    obstacles
        .iter()
        .map(|o| h_body(cbf, x, body, *o))
        .fold(f64::INFINITY, f64::min)
}

/// `ψ₁` of body `body`: the exact forward-Euler `Δh + α₁ h`.
pub fn psi1<S: Scalar>(cbf: &CbfParams, ts: f64, x: &[S; NX], body: usize, obstacle: [f64; 2]) -> S {
    let o = state_offset(body);
    let (px, py, vx, vy) = (x[o], x[o + 1], x[o + 6], x[o + 7]);
    let now = h(cbf, px, py, obstacle);
    h(cbf, px + vx.scale(ts), py + vy.scale(ts), obstacle) - now.scale(1.0 - cbf.alpha1)
}

/// `ψ₂,k` from two consecutive states (must be ≥ 0).
pub fn psi2<S: Scalar>(
    cbf: &CbfParams,
    ts: f64,
    x: &[S; NX],
    x_next: &[S; NX],
    body: usize,
    obstacle: [f64; 2],
) -> S {
    psi1(cbf, ts, x_next, body, obstacle) - psi1(cbf, ts, x, body, obstacle).scale(1.0 - cbf.alpha2)
}
