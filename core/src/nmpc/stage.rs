//! One stage of the NMPC: values and exact Jacobians of its dynamics, coupling and inequality rows.

use super::layout::{barrier_row, StageLayout, FEET, FRICTION_ROWS, NR, NRF};
use crate::math::dual::{jacobian_into, Dual};
use crate::math::rotation::rotation;
use crate::math::scalar::Scalar;
use crate::math::vec3::{self, M3, V3};
use crate::model::barrier::{CbfParams, BODIES};
use crate::model::coupling::{self, NPHI};
use crate::model::coupling::{MountSide, NPHI_ROBOT};
use crate::model::friction::FrictionParams;
use crate::model::problem::{ModelParams, Problem};
use crate::model::srb::{self, SrbParams, SrbState, NX_SRB};
use crate::model::team::{
    self, grf_offset, state_offset, Integrator, Stance, LEGS, NLAMBDA, NU, NU_ROBOT, NX, PAYLOAD, ROBOTS,
};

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

/// Discrete dynamics and coupling rows as one function, for the values and the Jacobian. Under forward
/// Euler the accelerations are computed once for both.
fn stage_functions<S: Scalar>(m: &ModelParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NOUT] {
    let (f, c) = if m.team.integrator == Integrator::Euler {
        let acc = team::accelerations(&m.team, stance, x, u);
        let xdot = team::derivative_from(x, &acc);
        let f: [S; NX] = core::array::from_fn(|i| x[i] + xdot[i].scale(m.team.ts));
        (f, coupling::residual_from(&m.team, &m.baumgarte, x, &acc))
    } else {
        (
            team::discrete(&m.team, stance, x, u),
            coupling::residual(&m.team, &m.baumgarte, stance, x, u),
        )
    };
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

/// Values and Jacobians of a stage, written into `out`. Forward Euler takes the structured path
/// ([`jacobians_euler`]); other integrators the general dual-number one ([`jacobians_dual`]). Without
/// `with_state` (stage 0, whose state is fixed) the Euler path leaves `a` and `cx` as they were.
pub fn jacobians(
    m: &ModelParams,
    stance: &Stance,
    x: &[f64; NX],
    u: &[f64; NU],
    with_state: bool,
    out: &mut StageJacobians,
) {
    if m.team.integrator == Integrator::Euler {
        jacobians_euler(m, stance, x, u, with_state, out);
    } else {
        jacobians_dual(m, stance, x, u, out);
    }
}

/// Values and Jacobians through dual numbers over all of `(x, u)`, written into `out`. The passes' columns
/// go straight into the four blocks: no `(x, u)`-wide Jacobian block is kept besides them.
pub fn jacobians_dual(
    m: &ModelParams,
    stance: &Stance,
    x: &[f64; NX],
    u: &[f64; NU],
    out: &mut StageJacobians,
) {
    let z: [f64; NZ] = core::array::from_fn(|i| if i < NX { x[i] } else { u[i - NX] });
    let vals: [f64; NOUT] = jacobian_into(
        |zd: &[Dual<DIRS>; NZ]| {
            let xd: [Dual<DIRS>; NX] = core::array::from_fn(|i| zd[i]);
            let ud: [Dual<DIRS>; NU] = core::array::from_fn(|i| zd[NX + i]);
            stage_functions(m, stance, &xd, &ud)
        },
        &z,
        |o, i, d| match (o < NX, i < NX) {
            (true, true) => out.a[o][i] = d,
            (true, false) => out.b[o][i - NX] = d,
            (false, true) => out.cx[o - NX][i] = d,
            (false, false) => out.cu[o - NX][i - NX] = d,
        },
    );
    out.values.f = core::array::from_fn(|i| vals[i]);
    out.values.c = core::array::from_fn(|i| vals[NX + i]);
}

/// One body's 12 states as dual numbers, each seeded in its own direction.
fn body_duals(x: &[f64; NX], b: usize) -> [Dual<NX_SRB>; NX_SRB] {
    let o = state_offset(b);
    core::array::from_fn(|k| Dual::var(x[o + k], k))
}

/// Forward-Euler values and Jacobians by the problem's structure: each body's dynamics depends on its own
/// state only, so `∂F/∂x` is block diagonal and comes from three 12-direction dual passes (one per body,
/// the other bodies' accelerations held as constants); the dynamics and coupling rows are affine in the
/// input, so `∂/∂u` is written out from the accelerations' linear maps ([`input_jacobians`]).
pub fn jacobians_euler(
    m: &ModelParams,
    stance: &Stance,
    x: &[f64; NX],
    u: &[f64; NU],
    with_state: bool,
    out: &mut StageJacobians,
) {
    let p = &m.team;
    let ts = p.ts;
    let acc = team::accelerations(p, stance, x, u);
    let xdot = team::derivative_from(x, &acc);
    out.values.f = core::array::from_fn(|i| x[i] + ts * xdot[i]);
    out.values.c = coupling::residual_from(p, &m.baumgarte, x, &acc);
    input_jacobians(m, stance, x, out);
    if !with_state {
        return;
    }
    out.a = [[0.0; NX]; NX];
    out.cx = [[0.0; NX]; NPHI];
    let ud: [Dual<NX_SRB>; NU] = core::array::from_fn(|k| Dual::c(u[k]));
    // Each robot's mount, its side and the payload's, at the point.
    let body = |b: usize| &x[state_offset(b)..state_offset(b) + NX_SRB];
    let sides: [(MountSide<f64>, MountSide<f64>); ROBOTS] = core::array::from_fn(|i| {
        (
            MountSide::of(body(i), acc[i], p.robot_mount),
            MountSide::of(body(PAYLOAD), acc[PAYLOAD], p.payload_mounts[i]),
        )
    });
    for b in 0..BODIES {
        let xb = body_duals(x, b);
        let acc_b = if b == PAYLOAD {
            team::payload_accelerations(p, &xb, &ud)
        } else {
            team::robot_accelerations(p, stance, b, &xb, &ud)
        };
        let mut d = [Dual::c(0.0); NX_SRB];
        srb::state_derivative(&SrbState::from_slice(&xb), acc_b.0, acc_b.1, &mut d);
        let o = state_offset(b);
        for r in 0..NX_SRB {
            for k in 0..NX_SRB {
                out.a[o + r][o + k] = if r == k { 1.0 } else { 0.0 } + ts * d[r].d[k];
            }
        }
        // Coupling rows touched by this body's state: its own (robot) or both robots' (payload). The other
        // side of each mount is a constant: formed once in f64 (`sides`), not in dual numbers.
        for i in 0..ROBOTS {
            if b != i && b != PAYLOAD {
                continue;
            }
            let (robot, payload) = if b == PAYLOAD {
                (sides[i].0.lift(), MountSide::of(&xb, acc_b, p.payload_mounts[i]))
            } else {
                (MountSide::of(&xb, acc_b, p.robot_mount), sides[i].1.lift())
            };
            let rows = coupling::combine(&m.baumgarte, &coupling::robot_rows(&robot, &payload));
            for (r, row) in rows.iter().enumerate() {
                for k in 0..NX_SRB {
                    out.cx[NPHI_ROBOT * i + r][o + k] = row.d[k];
                }
            }
        }
    }
}

/// `R I_B⁻¹ Rᵀ`: the world-frame inverse inertia.
fn inverse_world_inertia(params: &SrbParams, r: &M3<f64>) -> M3<f64> {
    vec3::mat_mul(&vec3::mat_mul(r, &params.inertia_body_inv), &r.transpose())
}

/// `∂F/∂u` and `∂(coupling)/∂u` under forward Euler. Per body the input acts through `p̈ = f/m` and
/// `ω̇ = I_w⁻¹ τ` with `τ` linear in the input: `[r_leg − p]×` for a GRF, `[s]×` for a mount force,
/// the unit axes for the mount torques (negated for the payload's reactions). The coupling rows see the
/// input through `a + α × s` (mount points) and `α × z` (axes).
pub fn input_jacobians(m: &ModelParams, stance: &Stance, x: &[f64; NX], out: &mut StageJacobians) {
    let p = &m.team;
    let ts = p.ts;
    let e3 = V3::new(0.0, 0.0, 1.0);
    let states: [SrbState<f64>; BODIES] =
        core::array::from_fn(|b| SrbState::from_slice(&x[state_offset(b)..]));
    let rots: [M3<f64>; BODIES] = core::array::from_fn(|b| rotation(states[b].theta));
    let iw: [M3<f64>; BODIES] = core::array::from_fn(|b| {
        inverse_world_inertia(if b == PAYLOAD { &p.payload } else { &p.robot }, &rots[b])
    });
    let z: [V3<f64>; BODIES] = core::array::from_fn(|b| vec3::mul(&rots[b], e3));
    let s: [V3<f64>; ROBOTS] = core::array::from_fn(|i| vec3::mul(&rots[i], p.robot_mount));
    let sl: [V3<f64>; ROBOTS] = core::array::from_fn(|i| vec3::mul(&rots[PAYLOAD], p.payload_mounts[i]));
    let masses = [p.robot.mass, p.robot.mass, p.payload.mass];
    out.b = [[0.0; NU]; NX];
    out.cu = [[0.0; NU]; NPHI];
    // Column j of the input moves body b by (force on b, torque on b).
    for j in 0..NU {
        let i = j / NU_ROBOT;
        let within = j % NU_ROBOT;
        let c = within % 3;
        let unit = |k: usize| -> V3<f64> { V3::from_fn(|t, _| if t == k { 1.0 } else { 0.0 }) };
        let mut wrench = [(V3::zeros(), V3::zeros()); BODIES];
        if within < NU_ROBOT - NLAMBDA {
            let leg = within / 3;
            if !stance.contact[i][leg] {
                continue;
            }
            let arm = vec3::sub(stance.feet[i][leg], states[i].p);
            wrench[i] = (unit(c), vec3::cross(arm, unit(c)));
        } else if within < NU_ROBOT - 2 {
            let f = unit(within - (NU_ROBOT - NLAMBDA));
            wrench[i] = (f, vec3::cross(s[i], f));
            wrench[PAYLOAD] = (vec3::neg(f), vec3::neg(vec3::cross(sl[i], f)));
        } else {
            let t = unit(within - (NU_ROBOT - 2));
            wrench[i] = (V3::zeros(), t);
            wrench[PAYLOAD] = (V3::zeros(), vec3::neg(t));
        }
        let dacc: [(V3<f64>, V3<f64>); BODIES] = core::array::from_fn(|b| {
            (
                vec3::scale(wrench[b].0, 1.0 / masses[b]),
                vec3::mul(&iw[b], wrench[b].1),
            )
        });
        for b in 0..BODIES {
            let o = state_offset(b);
            for k in 0..3 {
                out.b[o + 6 + k][j] = ts * dacc[b].0[k];
                out.b[o + 9 + k][j] = ts * dacc[b].1[k];
            }
        }
        let (al, alphal) = dacc[PAYLOAD];
        for r in 0..ROBOTS {
            let (a, alpha) = dacc[r];
            let mount = vec3::sub(
                vec3::add(a, vec3::cross(alpha, s[r])),
                vec3::add(al, vec3::cross(alphal, sl[r])),
            );
            let axis = vec3::sub(vec3::cross(alpha, z[r]), vec3::cross(alphal, z[PAYLOAD]));
            let o = NPHI_ROBOT * r;
            for k in 0..3 {
                out.cu[o + k][j] = mount[k];
            }
            out.cu[o + 3][j] = axis[0];
            out.cu[o + 4][j] = axis[1];
        }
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
    use crate::math::dual::jacobian;
    use crate::model::barrier::psi2;
    use crate::model::cost::Weights;
    use crate::model::coupling::Baumgarte;
    use proptest::prelude::*;

    fn model(kp: f64, kd: f64) -> ModelParams {
        ModelParams {
            team: crate::model::team::TeamParams {
                robot: SrbParams::new(
                    15.0,
                    M3::new(0.11, 0.002, -0.004, 0.002, 0.25, 0.001, -0.004, 0.001, 0.28),
                )
                .unwrap(),
                robot_mount: V3::new(0.02, -0.01, 0.1),
                payload: SrbParams::diagonal(5.0, [0.0542, 0.2833, 0.3042]).unwrap(),
                payload_mounts: [V3::new(0.5, 0.0, 0.0), V3::new(-0.5, 0.0, 0.0)],
                gravity: 9.81,
                ts: 1.0 / 60.0,
                integrator: Integrator::Euler,
            },
            friction: FrictionParams {
                mu: 0.6,
                fz_max: 150.0,
            },
            weights: Weights {
                q: [1.0; 12],
                terminal_factor: 10.0,
                r_grf: 1.0,
                r_lambda: [1.0; 5],
            },
            cbf: CbfParams {
                d_thr: 0.5,
                alpha1: 0.4,
                alpha2: 0.04,
            },
            baumgarte: Baumgarte { kp, kd },
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The structured Euler Jacobians (block-diagonal state passes, hand-written input columns) equal
        /// the general dual-number ones.
        #[test]
        fn structured_jacobians_match_dual_numbers(
            xs in prop::collection::vec(-1.0f64..1.0, NX),
            us in prop::collection::vec(-1.0f64..1.0, NU),
            feet in prop::collection::vec(-1.0f64..1.0, 24),
            contact in any::<[[bool; LEGS]; ROBOTS]>(),
            kp in 0.0f64..20.0, kd in 0.0f64..5.0,
        ) {
            let m = model(kp, kd);
            let x: [f64; NX] = core::array::from_fn(|i| if i % 12 == 5 { 3.0 * xs[i] } else { xs[i] });
            let u: [f64; NU] = core::array::from_fn(|i| 50.0 * us[i]);
            let mut stance = Stance { contact, feet: [[V3::zeros(); LEGS]; ROBOTS] };
            for f in 0..8 {
                stance.feet[f / 4][f % 4] = V3::new(feet[3 * f], feet[3 * f + 1], 0.1 * feet[3 * f + 2]);
            }
            let mut fast = Box::new(StageJacobians::ZERO);
            let mut slow = Box::new(StageJacobians::ZERO);
            jacobians_euler(&m, &stance, &x, &u, true, &mut fast);
            jacobians_dual(&m, &stance, &x, &u, &mut slow);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()));
            for i in 0..NX {
                prop_assert!(close(fast.values.f[i], slow.values.f[i]));
                for j in 0..NX { prop_assert!(close(fast.a[i][j], slow.a[i][j]), "A[{}][{}] {} vs {}", i, j, fast.a[i][j], slow.a[i][j]); }
                for j in 0..NU { prop_assert!(close(fast.b[i][j], slow.b[i][j]), "B[{}][{}] {} vs {}", i, j, fast.b[i][j], slow.b[i][j]); }
            }
            for i in 0..NPHI {
                prop_assert!(close(fast.values.c[i], slow.values.c[i]));
                for j in 0..NX { prop_assert!(close(fast.cx[i][j], slow.cx[i][j]), "Cx[{}][{}] {} vs {}", i, j, fast.cx[i][j], slow.cx[i][j]); }
                for j in 0..NU { prop_assert!(close(fast.cu[i][j], slow.cu[i][j]), "Cu[{}][{}] {} vs {}", i, j, fast.cu[i][j], slow.cu[i][j]); }
            }
        }
    }

    /// The factorization keeps only the bodies' diagonal blocks of `∂F/∂x` (see `kkt::StageFactor::a`):
    /// under RK4 too, a body's next state does not depend on the other bodies' states at all.
    #[test]
    fn state_jacobian_is_block_diagonal_under_rk4() {
        let mut m = model(3.0, 1.5);
        m.team.integrator = Integrator::Rk4;
        let x: [f64; NX] = core::array::from_fn(|i| libm::sin(1.0 + i as f64));
        let u: [f64; NU] = core::array::from_fn(|i| 40.0 * libm::cos(2.0 * i as f64));
        let mut stance = Stance {
            contact: [[true, false, true, true], [false, true, true, true]],
            feet: [[V3::zeros(); LEGS]; ROBOTS],
        };
        for f in 0..8 {
            stance.feet[f / 4][f % 4] = V3::new(0.3 * libm::sin(f as f64), 0.2 * libm::cos(f as f64), 0.0);
        }
        let mut jac = Box::new(StageJacobians::ZERO);
        jacobians_dual(&m, &stance, &x, &u, &mut jac);
        for i in 0..NX {
            for j in 0..NX {
                if i / NX_SRB != j / NX_SRB {
                    assert_eq!(jac.a[i][j], 0.0, "A[{i}][{j}]");
                }
            }
        }
        assert!(jac.a[0][6] != 0.0 && jac.a[24][30] != 0.0);
    }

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
