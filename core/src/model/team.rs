//! The team model: robot 1 (front), robot 2 (rear) and the payload as three SRBs coupled through the
//! interaction wrenches `λⁱᴸ` (FORMULATION.md, "Continuous dynamics" and "Discretization").
//!
//! Global state (36): `[x¹, x², xᴸ]`. Input per stage (34):
//! `[f¹_FR, f¹_FL, f¹_RR, f¹_RL, λ¹ᴸ, f²_FR, f²_FL, f²_RR, f²_RL, λ²ᴸ]`.
//!
//! Every size follows from [`ROBOTS`]: the bodies are the robots and then the payload ([`BODIES`],
//! [`PAYLOAD`]), the state is theirs in that order, the input the robots' in theirs.

use crate::math::rotation::rotation;
use crate::math::scalar::Scalar;
use crate::math::vec3::{self, V3};
use crate::model::srb::{self, SrbParams, SrbState, NX_SRB};

/// Number of robots in the team: the one constant that the team's sizes derive from.
pub const ROBOTS: usize = 2;
/// Bodies of the team: the robots, then the payload.
pub const BODIES: usize = ROBOTS + 1;
/// Legs per robot, in the order FR, FL, RR, RL.
pub const LEGS: usize = 4;
/// Global state dimension.
pub const NX: usize = BODIES * NX_SRB;
/// Entries of one interaction wrenches `λ = (fx, fy, fz, τx, τy)`.
pub const NLAMBDA: usize = 5;
/// Inputs per robot: four GRFs and its interaction wrench.
pub const NU_ROBOT: usize = 3 * LEGS + NLAMBDA;
/// Input dimension per stage.
pub const NU: usize = ROBOTS * NU_ROBOT;
/// Index of the payload among the bodies (after the robots).
pub const PAYLOAD: usize = ROBOTS;

/// Offset of body `b` (robots from 0, then the payload: [`PAYLOAD`]) in the global state.
pub const fn state_offset(body: usize) -> usize {
    NX_SRB * body
}

/// Offset of robot `i`'s GRF on `leg` in the stage input.
pub const fn grf_offset(robot: usize, leg: usize) -> usize {
    NU_ROBOT * robot + 3 * leg
}

/// Offset of robot `i`'s interaction wrench in the stage input.
pub const fn lambda_offset(robot: usize) -> usize {
    NU_ROBOT * robot + 3 * LEGS
}

/// Which feet are on the ground and where, for one stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stance {
    /// `contact[robot][leg]`: true for a stance foot.
    pub contact: [[bool; LEGS]; ROBOTS],
    /// `feet[robot][leg]`: foot position, world frame (m).
    pub feet: [[V3<f64>; LEGS]; ROBOTS],
}

/// Integration scheme of the discrete dynamics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Integrator {
    /// Forward Euler, the reference formulation.
    #[default]
    Euler,
    /// Classical RK4 with the input held over the step (an option; use it with Baumgarte terms).
    Rk4,
}

/// Everything the team model needs to know about the bodies.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TeamParams {
    pub robot: SrbParams,
    /// Mount point in the robot's body frame, relative to its CoM (m).
    pub robot_mount: V3<f64>,
    pub payload: SrbParams,
    /// Payload mount points for robots 1 and 2 in the payload's body frame, relative to its CoM (m).
    pub payload_mounts: [V3<f64>; ROBOTS],
    /// Gravitational acceleration (m/s², positive).
    pub gravity: f64,
    /// Sampling time of the discretization (s).
    pub ts: f64,
    pub integrator: Integrator,
}

/// The interaction wrench of robot `i` as a force and a torque `(τx, τy, 0)`.
fn lambda_parts<S: Scalar>(u: &[S; NU], robot: usize) -> (V3<S>, V3<S>) {
    let o = lambda_offset(robot);
    (
        V3::new(u[o], u[o + 1], u[o + 2]),
        V3::new(u[o + 3], u[o + 4], S::zero()),
    )
}

/// Accelerations `(p̈, ω̇)` of robot `i` from its own state `xi` (12 entries) and the input: its stance
/// GRFs and its interaction wrench.
pub fn robot_accelerations<S: Scalar>(
    params: &TeamParams,
    stance: &Stance,
    i: usize,
    xi: &[S],
    u: &[S; NU],
) -> (V3<S>, V3<S>) {
    let xi = SrbState::from_slice(xi);
    let r = rotation(xi.theta);
    let (lf, lt) = lambda_parts(u, i);
    let s = vec3::mul(&r, vec3::lift(params.robot_mount));
    let mut f = lf;
    let mut tau = vec3::add(vec3::cross(s, lf), lt);
    for leg in 0..LEGS {
        if stance.contact[i][leg] {
            let o = grf_offset(i, leg);
            let g = V3::new(u[o], u[o + 1], u[o + 2]);
            let arm = vec3::sub(vec3::lift(stance.feet[i][leg]), xi.p);
            f = vec3::add(f, g);
            tau = vec3::add(tau, vec3::cross(arm, g));
        }
    }
    srb::accelerations(&params.robot, params.gravity, &r, xi.omega, f, tau)
}

/// Accelerations `(p̈, ω̇)` of the payload from its own state `xl` (12 entries) and the reactions of both
/// interaction wrenches (Newton's third law).
pub fn payload_accelerations<S: Scalar>(params: &TeamParams, xl: &[S], u: &[S; NU]) -> (V3<S>, V3<S>) {
    let xl = SrbState::from_slice(xl);
    let rl = rotation(xl.theta);
    let mut fl = lift0::<S>();
    let mut taul = lift0::<S>();
    for i in 0..ROBOTS {
        let (lf, lt) = lambda_parts(u, i);
        let sl = vec3::mul(&rl, vec3::lift(params.payload_mounts[i]));
        fl = vec3::sub(fl, lf);
        taul = vec3::sub(taul, vec3::add(vec3::cross(sl, lf), lt));
    }
    srb::accelerations(&params.payload, params.gravity, &rl, xl.omega, fl, taul)
}

/// Accelerations `(p̈, ω̇)` of every body at state `x` under input `u`.
pub fn accelerations<S: Scalar>(
    params: &TeamParams,
    stance: &Stance,
    x: &[S; NX],
    u: &[S; NU],
) -> [(V3<S>, V3<S>); BODIES] {
    let body = |b: usize| &x[state_offset(b)..state_offset(b) + NX_SRB];
    core::array::from_fn(|b| {
        if b == PAYLOAD {
            payload_accelerations(params, body(PAYLOAD), u)
        } else {
            robot_accelerations(params, stance, b, body(b), u)
        }
    })
}

/// `ẋ` of the team from the bodies' accelerations.
pub fn derivative_from<S: Scalar>(x: &[S; NX], acc: &[(V3<S>, V3<S>); BODIES]) -> [S; NX] {
    let mut xdot = [S::zero(); NX];
    for (b, (a, alpha)) in acc.iter().enumerate() {
        let o = state_offset(b);
        let xb = SrbState::from_slice(&x[o..]);
        srb::state_derivative(&xb, *a, *alpha, &mut xdot[o..o + NX_SRB]);
    }
    xdot
}

fn lift0<S: Scalar>() -> V3<S> {
    V3::repeat(S::zero())
}

/// Continuous dynamics `ẋ = f(x, u)` of the team.
pub fn continuous<S: Scalar>(params: &TeamParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NX] {
    derivative_from(x, &accelerations(params, stance, x, u))
}

/// `x + h·k`, elementwise.
fn axpy<S: Scalar>(x: &[S; NX], h: f64, k: &[S; NX]) -> [S; NX] {
    core::array::from_fn(|i| x[i] + k[i].scale(h))
}

/// Discrete dynamics `x_{k+1} = F(x_k, u_k)` over one sampling time.
pub fn discrete<S: Scalar>(params: &TeamParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NX] {
    match params.integrator {
        Integrator::Euler => axpy(x, params.ts, &continuous(params, stance, x, u)),
        Integrator::Rk4 => rk4(params, stance, x, u),
    }
}

/// One RK4 step, kept out of line: inlined, its temporaries would sit in [`discrete`]'s stack frame even
/// for Euler steps (tens of kilobytes for dual numbers, which matters on a microcontroller).
#[inline(never)]
fn rk4<S: Scalar>(params: &TeamParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NX] {
    let ts = params.ts;
    let k1 = continuous(params, stance, x, u);
    let k2 = continuous(params, stance, &axpy(x, 0.5 * ts, &k1), u);
    let k3 = continuous(params, stance, &axpy(x, 0.5 * ts, &k2), u);
    let k4 = continuous(params, stance, &axpy(x, ts, &k3), u);
    core::array::from_fn(|i| x[i] + (k1[i] + (k2[i] + k3[i]).scale(2.0) + k4[i]).scale(ts / 6.0))
}
