//! One stage of the NMPC: values and exact Jacobians of its dynamics, coupling and inequality rows.

use super::layout::{barrier_row, StageLayout, FEET, FRICTION_ROWS, NR, NRF};
use crate::barrier::{CbfParams, BODIES};
use crate::coupling::{self, NPHI};
use crate::dual::{jacobian, Dual};
use crate::friction::FrictionParams;
use crate::problem::{ModelParams, Problem};
use crate::scalar::Scalar;
use crate::team::{self, grf_offset, state_offset, Stance, LEGS, NU, NX};

/// Inputs to the dual-number pass: `(x, u)`.
const NZ: usize = NX + NU;
/// Outputs of the dual-number pass: `F(x, u)` then the coupling rows.
const NOUT: usize = NX + NPHI;
/// Directions seeded per dual-number pass.
const DIRS: usize = 10;

/// Barrier rows are ψ₂ (a second difference in metres, ~1e-2) times this: it brings their values and
/// multipliers to the size of the other rows'. Row scaling leaves the solution unchanged.
pub(crate) fn barrier_scale(ts: f64) -> f64 {
    1.0 / ts
}

/// Discrete dynamics and coupling rows as one function, for the values and the Jacobian.
fn stage_functions<S: Scalar>(m: &ModelParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NOUT] {
    let f = team::discrete(&m.team, stance, x, u);
    let c = coupling::residual(&m.team, &m.baumgarte, stance, x, u);
    core::array::from_fn(|i| if i < NX { f[i] } else { c[i - NX] })
}

/// Values of one stage's equality functions.
#[derive(Clone, Copy, Debug)]
pub struct StageValues {
    /// `F(x_k, u_k)`.
    pub f: [f64; NX],
    /// Coupling rows `φ̈ + k_d φ̇ + k_p φ`.
    pub c: [f64; NPHI],
}

/// Values and Jacobians of one stage's equality functions at a point.
#[derive(Clone, Copy, Debug)]
pub struct StageJacobians {
    pub values: StageValues,
    pub a: [[f64; NX]; NX],
    pub b: [[f64; NU]; NX],
    pub cx: [[f64; NX]; NPHI],
    pub cu: [[f64; NU]; NPHI],
}

impl StageJacobians {
    pub const ZERO: StageJacobians = StageJacobians {
        values: StageValues {
            f: [0.0; NX],
            c: [0.0; NPHI],
        },
        a: [[0.0; NX]; NX],
        b: [[0.0; NU]; NX],
        cx: [[0.0; NX]; NPHI],
        cu: [[0.0; NU]; NPHI],
    };
}

pub fn values(m: &ModelParams, stance: &Stance, x: &[f64; NX], u: &[f64; NU]) -> StageValues {
    let out = stage_functions(m, stance, x, u);
    StageValues {
        f: core::array::from_fn(|i| out[i]),
        c: core::array::from_fn(|i| out[NX + i]),
    }
}

/// Values and Jacobians through dual numbers, written into `out` (a large block: kept by the caller).
pub fn jacobians(
    m: &ModelParams,
    stance: &Stance,
    x: &[f64; NX],
    u: &[f64; NU],
    scratch: &mut [[f64; NZ]; NOUT],
    out: &mut StageJacobians,
) {
    let z: [f64; NZ] = core::array::from_fn(|i| if i < NX { x[i] } else { u[i - NX] });
    let vals = jacobian(
        |zd: &[Dual<DIRS>; NZ]| {
            let xd: [Dual<DIRS>; NX] = core::array::from_fn(|i| zd[i]);
            let ud: [Dual<DIRS>; NU] = core::array::from_fn(|i| zd[NX + i]);
            stage_functions(m, stance, &xd, &ud)
        },
        &z,
        scratch,
    );
    for i in 0..NX {
        out.values.f[i] = vals[i];
        out.a[i].copy_from_slice(&scratch[i][..NX]);
        out.b[i].copy_from_slice(&scratch[i][NX..]);
    }
    for i in 0..NPHI {
        out.values.c[i] = vals[NX + i];
        out.cx[i].copy_from_slice(&scratch[NX + i][..NX]);
        out.cu[i].copy_from_slice(&scratch[NX + i][NX..]);
    }
}

/// The four pyramid faces and the normal-force bound of one foot, each `≥ 0`: the rows' gradients with
/// respect to `(fx, fy, fz)` and constants.
pub fn friction_rows(p: &FrictionParams) -> ([[f64; 3]; FRICTION_ROWS], [f64; FRICTION_ROWS]) {
    let mu = p.mu;
    (
        [
            [-1.0, 0.0, mu],
            [1.0, 0.0, mu],
            [0.0, -1.0, mu],
            [0.0, 1.0, mu],
            [0.0, 0.0, -1.0],
        ],
        [0.0, 0.0, 0.0, 0.0, p.fz_max],
    )
}

/// `ψ₁` of a body from its planar position and velocity, with its gradient with respect to
/// `(px, py, vx, vy)`.
fn psi1_with_gradient(cbf: &CbfParams, ts: f64, pv: [f64; 4], o: [f64; 2]) -> (f64, [f64; 4]) {
    let unit = |x: f64, y: f64| {
        let (dx, dy) = (x - o[0], y - o[1]);
        let n = libm::sqrt(dx * dx + dy * dy);
        // At the obstacle centre the distance has no gradient; any unit vector is a subgradient.
        if n > 0.0 {
            (n, [dx / n, dy / n])
        } else {
            (0.0, [1.0, 0.0])
        }
    };
    let (n0, g0) = unit(pv[0], pv[1]);
    let (n1, g1) = unit(pv[0] + ts * pv[2], pv[1] + ts * pv[3]);
    let k = 1.0 - cbf.alpha1;
    let value = (n1 - cbf.d_thr) - k * (n0 - cbf.d_thr);
    (
        value,
        [g1[0] - k * g0[0], g1[1] - k * g0[1], ts * g1[0], ts * g1[1]],
    )
}

/// Planar position and velocity of body `b`.
fn planar(x: &[f64; NX], b: usize) -> [f64; 4] {
    let o = state_offset(b);
    [x[o], x[o + 1], x[o + 6], x[o + 7]]
}

/// State indices of body `b`'s `(px, py, vx, vy)`.
pub fn planar_indices(b: usize) -> [usize; 4] {
    let o = state_offset(b);
    [o, o + 1, o + 6, o + 7]
}

/// Inequality rows of stage `k` (all `≥ 0`): values for every active slot and, for barrier rows, their
/// gradients with respect to the body's `(px, py, vx, vy)` at stages `k` and `k + 1` (scaled rows).
#[derive(Clone, Copy, Debug)]
pub struct StageRows {
    pub g: [f64; NR],
    pub ga: [[f64; 4]; NR - NRF],
    pub gb: [[f64; 4]; NR - NRF],
}

impl StageRows {
    pub const ZERO: StageRows = StageRows {
        g: [0.0; NR],
        ga: [[0.0; 4]; NR - NRF],
        gb: [[0.0; 4]; NR - NRF],
    };
}

pub fn rows(
    problem: &Problem,
    layout: &StageLayout,
    x: &[f64; NX],
    u: &[f64; NU],
    x_next: &[f64; NX],
    out: &mut StageRows,
) {
    let m = &problem.model;
    let (grad, cst) = friction_rows(&m.friction);
    for foot in 0..FEET {
        let o = grf_offset(foot / LEGS, foot % LEGS);
        for r in 0..FRICTION_ROWS {
            let slot = foot * FRICTION_ROWS + r;
            out.g[slot] = if layout.active[slot] {
                grad[r][0] * u[o] + grad[r][1] * u[o + 1] + grad[r][2] * u[o + 2] + cst[r]
            } else {
                0.0
            };
        }
    }
    let scale = barrier_scale(m.team.ts);
    let keep = 1.0 - m.cbf.alpha2;
    for b in 0..BODIES {
        for (l, obstacle) in problem.obstacles.iter().enumerate() {
            let slot = barrier_row(b, l);
            let (v0, g0) = psi1_with_gradient(&m.cbf, m.team.ts, planar(x, b), *obstacle);
            let (v1, g1) = psi1_with_gradient(&m.cbf, m.team.ts, planar(x_next, b), *obstacle);
            out.g[slot] = scale * (v1 - keep * v0);
            out.ga[slot - NRF] = g0.map(|g| -scale * keep * g);
            out.gb[slot - NRF] = g1.map(|g| scale * g);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::psi2;

    #[test]
    fn barrier_gradient_matches_dual_numbers() {
        let cbf = CbfParams {
            d_thr: 0.5,
            alpha1: 0.4,
            alpha2: 0.04,
        };
        let ts = 1.0 / 60.0;
        let mut x = [0.0; NX];
        let mut xn = [0.0; NX];
        for i in 0..NX {
            x[i] = 0.1 * i as f64 - 1.3;
            xn[i] = 0.07 * i as f64 - 1.1;
        }
        let o = [0.3, -0.2];
        for b in 0..BODIES {
            let (v0, g0) = psi1_with_gradient(&cbf, ts, planar(&x, b), o);
            let (v1, g1) = psi1_with_gradient(&cbf, ts, planar(&xn, b), o);
            let val = v1 - (1.0 - cbf.alpha2) * v0;
            assert!((val - psi2(&cbf, ts, &x, &xn, b, o)).abs() < 1e-14);
            let z: [f64; 2 * NX] = core::array::from_fn(|i| if i < NX { x[i] } else { xn[i - NX] });
            let mut jac = [[0.0; 2 * NX]; 1];
            jacobian(
                |zd: &[Dual<8>; 2 * NX]| {
                    let a: [Dual<8>; NX] = core::array::from_fn(|i| zd[i]);
                    let c: [Dual<8>; NX] = core::array::from_fn(|i| zd[NX + i]);
                    [psi2(&cbf, ts, &a, &c, b, o)]
                },
                &z,
                &mut jac,
            );
            for (j, idx) in planar_indices(b).iter().enumerate() {
                assert!((jac[0][*idx] + (1.0 - cbf.alpha2) * g0[j]).abs() < 1e-13);
                assert!((jac[0][NX + idx] - g1[j]).abs() < 1e-13);
            }
        }
    }
}
