//! Full-order rigid-body dynamics of one quadruped, derived from its
//! [`RobotDescription`](crate::robot::RobotDescription): forward kinematics, the feet's Jacobians and drift,
//! inverse dynamics (RNEA) and the mass matrix (CRBA) — what the whole-body controller needs, checked
//! against Pinocchio loading the Go2 MJCF (`core/tests/dynamics_vs_pinocchio.rs`, data from
//! `tools/pinocchio_reference.py`).
//!
//! Statically sized, allocation-free, and generic over [`Scalar`] so that dual numbers differentiate any of
//! it. Bad input (NaN, a non-unit quaternion, a non-physical description) is an error value, never a panic.
//!
//! # State
//!
//! The floating base is Pinocchio's free flyer, so that this module and Pinocchio agree number for number:
//!
//! - **Configuration** `q`, [`NQ`] = 19: `q[0..3]` the base-frame origin in the world (m); `q[3..7]` the
//!   base → world rotation as a unit quaternion **(x, y, z, w)** (Pinocchio's order; MuJoCo's `qpos` has
//!   (w, x, y, z)); `q[7..19]` the joint angles by motor index: FR hip, thigh, calf, then FL, RR, RL — the
//!   Unitree SDK order of [`LEGS`](crate::robot::LEGS), not the MJCF's (FL, FR, RL, RR).
//! - **Velocity** `v`, [`NV`] = 18: `v[0..3]` the velocity of the base origin and `v[3..6]` the base's
//!   angular velocity, **both in the base frame**; `v[6..18]` the joint rates by motor index. (MuJoCo's free
//!   joint `qvel` has the linear part in the world frame: `v[0..3] = Rᵀ qvel[0..3]`.) The base part is not
//!   the time derivative of `q`: `ṗ = R v[0..3]`, `q̇_quat = ½ q_quat ⊗ (v[3..6], 0)`.
//! - **Acceleration** `a = v̇`, the time derivative of `v`'s components; **generalized forces** `τ`: the base
//!   rows are a wrench in the base frame (force, then moment about the base origin), the joint rows torques.
//!
//! The world has z up and gravity `(0, 0, −g)`, `g` given to [`Model::new`] (9.81 in the MJCF).
//!
//! # Frames and the foot
//!
//! Link frames are the description's (see [`robot`](crate::robot)): hip joints about x, thigh and calf about
//! y, every link unrotated in its parent at zero angle. Each foot is the **centre of its contact sphere**, a
//! point fixed in the calf (what
//! [`RobotDescription::foot_position`](crate::robot::RobotDescription::foot_position) gives in the base
//! frame), not the contact point below it: that point slides over the sphere as the foot rolls and has no
//! Jacobian of its own. A foot Jacobian maps `v` to the world-frame velocity of the sphere centre
//! (Pinocchio's `LOCAL_WORLD_ALIGNED` linear rows).
//!
//! # Armature
//!
//! Each joint's rotor armature (MJCF `armature`, [`JointSpec::armature`](crate::robot::JointSpec::armature))
//! is on its diagonal of `M`, as in MuJoCo's `mj_fullM` and Pinocchio's `crba` (which reads it from the
//! MJCF into `model.armature`). RNEA adds `armature · q̈` to the joint torques, so `rnea(q, v, a) = M a + h`
//! holds to rounding; `h` does not depend on it. The MJCF's joint damping and friction loss are not part of
//! `h` (MuJoCo puts them in its passive forces, Pinocchio leaves them out).
//!
//! # Algorithms
//!
//! Featherstone's, in each link's own frame, with 6-vectors ordered (linear, angular) as in Pinocchio:
//! [`Model::kinematics`] (world placements), [`Model::rnea`], [`Model::mass_matrix`] (CRBA),
//! [`Model::foot_drifts`] (the RNEA forward pass without gravity or acceleration).

use crate::math::scalar::Scalar;
use crate::robot::NUM_JOINTS;

mod crba;
mod kinematics;
mod model;
mod rnea;
mod spatial;
#[cfg(test)]
mod tests;

pub use kinematics::{Kinematics, Placement};
pub use model::Model;

/// Configuration size: base position (3), base quaternion (4), joint angles (12).
pub const NQ: usize = 7 + NUM_JOINTS;
/// Velocity size (degrees of freedom): base linear and angular velocity (6), joint rates (12).
pub const NV: usize = 6 + NUM_JOINTS;

/// Why the dynamics refused an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DynamicsError {
    /// A configuration, velocity, acceleration or gravity entry is NaN or infinite.
    NonFinite,
    /// The base quaternion's norm is not 1.
    NotUnitQuaternion,
    /// The robot description is not physical (a non-finite number, a negative mass or armature, a massless
    /// trunk).
    Description,
}

/// Whether every entry's value is finite (the derivatives of a dual number are the caller's business).
fn all_finite<S: Scalar>(x: &[S]) -> bool {
    x.iter().all(|v| v.value().is_finite())
}
