//! The rigid mounts as holonomic constraints: five rows per robot (FORMULATION.md, "Holonomic coupling").
//!
//! `φⁱ = [(pⁱ + sⁱ) − (pᴸ + sᴸⁱ); xy of (zⁱ − zᴸ)]`: the mount points coincide and the body z-axes are
//! aligned, which locks relative roll and pitch and leaves relative yaw free. The NMPC enforces the
//! acceleration-level form `φ̈ + k_d φ̇ + k_p φ = 0` with the exact second derivative.

use crate::math::rotation::rotation;
use crate::math::scalar::Scalar;
use crate::math::vec3::{self, M3, V3};
use crate::model::srb::{SrbState, NX_SRB};
use crate::model::team::{self, Stance, TeamParams, BODIES, NU, NX, PAYLOAD, ROBOTS};

/// Coupling rows per robot.
pub const NPHI_ROBOT: usize = 5;
/// Coupling rows of the team.
pub const NPHI: usize = ROBOTS * NPHI_ROBOT;

/// Baumgarte stabilization gains (default zero, as in the paper).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Baumgarte {
    pub kp: f64,
    pub kd: f64,
}

/// Position, velocity and acceleration of a body-fixed vector `c` (body frame) of an SRB, world frame:
/// `(R c, ω × R c, α × R c + ω × (ω × R c))`.
fn body_vector<S: Scalar>(r: &M3<S>, omega: V3<S>, alpha: V3<S>, c: V3<S>) -> [V3<S>; 3] {
    let w = vec3::mul(r, c);
    let wd = vec3::cross(omega, w);
    let wdd = vec3::add(vec3::cross(alpha, w), vec3::cross(omega, wd));
    [w, wd, wdd]
}

/// One side of a mount in the world frame, orders 0, 1, 2 (position, velocity, acceleration): the mount
/// point `p + R c` and the body's z axis `R e₃`. A robot's coupling rows are the difference of its side
/// and the payload's ([`robot_rows`]); the structured Jacobians seed one side and hold the other constant.
#[derive(Clone, Copy, Debug)]
pub struct MountSide<S> {
    pub point: [V3<S>; 3],
    pub axis: [V3<S>; 3],
}

impl<S: Scalar> MountSide<S> {
    /// The side of the body with state `x` (12 entries) and accelerations `acc = (p̈, ω̇)` whose mount is
    /// at `mount` (body frame).
    pub fn of(x: &[S], acc: (V3<S>, V3<S>), mount: V3<f64>) -> Self {
        let x = SrbState::from_slice(x);
        let r = rotation(x.theta);
        let s = body_vector(&r, x.omega, acc.1, vec3::lift(mount));
        let z = body_vector(&r, x.omega, acc.1, vec3::lift(V3::new(0.0, 0.0, 1.0)));
        let com = [x.p, x.v, acc.0];
        MountSide {
            point: core::array::from_fn(|o| vec3::add(com[o], s[o])),
            axis: z,
        }
    }
}

impl MountSide<f64> {
    /// The side as constants of another scalar type.
    pub fn lift<S: Scalar>(&self) -> MountSide<S> {
        MountSide {
            point: self.point.map(vec3::lift),
            axis: self.axis.map(vec3::lift),
        }
    }
}

/// `φⁱ`, `φ̇ⁱ` and `φ̈ⁱ` of a robot from its side of the mount and the payload's.
pub fn robot_rows<S: Scalar>(robot: &MountSide<S>, payload: &MountSide<S>) -> [[S; NPHI_ROBOT]; 3] {
    core::array::from_fn(|order| {
        let mount = vec3::sub(robot.point[order], payload.point[order]);
        let axis = vec3::sub(robot.axis[order], payload.axis[order]);
        [mount[0], mount[1], mount[2], axis[0], axis[1]]
    })
}

/// `φⁱ`, `φ̇ⁱ` and `φ̈ⁱ` of robot `i` from its state `xi`, the payload's state `xl` (12 entries each) and the
/// two bodies' accelerations `(p̈, ω̇)`.
pub fn robot_derivatives<S: Scalar>(
    params: &TeamParams,
    i: usize,
    xi: &[S],
    xl: &[S],
    acc_i: (V3<S>, V3<S>),
    acc_l: (V3<S>, V3<S>),
) -> [[S; NPHI_ROBOT]; 3] {
    robot_rows(
        &MountSide::of(xi, acc_i, params.robot_mount),
        &MountSide::of(xl, acc_l, params.payload_mounts[i]),
    )
}

/// `φ`, `φ̇` and `φ̈` of every robot, given the bodies' angular and linear accelerations.
fn derivatives<S: Scalar>(
    params: &TeamParams,
    x: &[S; NX],
    acc: &[(V3<S>, V3<S>); BODIES],
) -> [[S; NPHI]; 3] {
    let body = |b: usize| &x[team::state_offset(b)..team::state_offset(b) + NX_SRB];
    let mut out = [[S::zero(); NPHI]; 3];
    for i in 0..ROBOTS {
        let d = robot_derivatives(params, i, body(i), body(PAYLOAD), acc[i], acc[PAYLOAD]);
        for (order, rows) in out.iter_mut().enumerate() {
            rows[NPHI_ROBOT * i..NPHI_ROBOT * (i + 1)].copy_from_slice(&d[order]);
        }
    }
    out
}

/// The NMPC's coupling rows `φ̈ + k_d φ̇ + k_p φ` of one robot from [`robot_derivatives`].
pub fn combine<S: Scalar>(gains: &Baumgarte, d: &[[S; NPHI_ROBOT]; 3]) -> [S; NPHI_ROBOT] {
    core::array::from_fn(|k| d[2][k] + d[1][k].scale(gains.kd) + d[0][k].scale(gains.kp))
}

/// The position-level constraint `φ(x)`, which the plant must keep at zero.
pub fn phi<S: Scalar>(params: &TeamParams, x: &[S; NX]) -> [S; NPHI] {
    let zero = V3::repeat(S::zero());
    derivatives(params, x, &[(zero, zero); BODIES])[0]
}

/// The velocity-level constraint `φ̇(x)`.
pub fn phi_dot<S: Scalar>(params: &TeamParams, x: &[S; NX]) -> [S; NPHI] {
    let zero = V3::repeat(S::zero());
    derivatives(params, x, &[(zero, zero); BODIES])[1]
}

/// The acceleration-level constraint `φ̈(x, u)` along the team dynamics.
pub fn phi_ddot<S: Scalar>(params: &TeamParams, stance: &Stance, x: &[S; NX], u: &[S; NU]) -> [S; NPHI] {
    let acc = team::accelerations(params, stance, x, u);
    derivatives(params, x, &acc)[2]
}

/// The NMPC's coupling rows `φ̈ + k_d φ̇ + k_p φ` (zero when satisfied).
pub fn residual<S: Scalar>(
    params: &TeamParams,
    gains: &Baumgarte,
    stance: &Stance,
    x: &[S; NX],
    u: &[S; NU],
) -> [S; NPHI] {
    residual_from(params, gains, x, &team::accelerations(params, stance, x, u))
}

/// The coupling rows from the bodies' accelerations (when they are at hand already).
pub fn residual_from<S: Scalar>(
    params: &TeamParams,
    gains: &Baumgarte,
    x: &[S; NX],
    acc: &[(V3<S>, V3<S>); BODIES],
) -> [S; NPHI] {
    let body = |b: usize| &x[team::state_offset(b)..team::state_offset(b) + NX_SRB];
    let mut out = [S::zero(); NPHI];
    for i in 0..ROBOTS {
        let d = robot_derivatives(params, i, body(i), body(PAYLOAD), acc[i], acc[PAYLOAD]);
        out[NPHI_ROBOT * i..NPHI_ROBOT * (i + 1)].copy_from_slice(&combine(gains, &d));
    }
    out
}
