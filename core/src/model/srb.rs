//! One single rigid body (SRB): its parameters, its 12-dimensional state, and its accelerations under a
//! net wrench.

use crate::math::rotation::euler_rate_matrix;
use crate::math::scalar::Scalar;
use crate::math::vec3::{self, M3, V3};

/// Entries per SRB state `x = (p, θ, ṗ, ω)`.
pub const NX_SRB: usize = 12;

/// Mass and body-frame inertia about the CoM, with the inverse kept beside it so the hot path never
/// inverts.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SrbParams {
    pub mass: f64,
    pub inertia_body: M3<f64>,
    pub inertia_body_inv: M3<f64>,
}

/// Why a set of SRB parameters was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SrbError {
    /// Mass not finite or not positive.
    Mass,
    /// Inertia not finite, not symmetric or not positive definite.
    Inertia,
}

impl SrbParams {
    /// Parameters from a mass and a full body-frame inertia about the CoM.
    pub fn new(mass: f64, inertia_body: M3<f64>) -> Result<Self, SrbError> {
        if !(mass.is_finite() && mass > 0.0) {
            return Err(SrbError::Mass);
        }
        let i = &inertia_body;
        let symmetric =
            (0..3).all(|r| (0..3).all(|c| (i[(r, c)] - i[(c, r)]).abs() <= 1e-12 * (1.0 + i[(r, c)].abs())));
        // Sylvester's criterion on the leading minors.
        let m1 = i[(0, 0)];
        let m2 = i[(0, 0)] * i[(1, 1)] - i[(0, 1)] * i[(1, 0)];
        let inv = vec3::inverse(i).ok_or(SrbError::Inertia)?;
        let det = i[(0, 0)] * (i[(1, 1)] * i[(2, 2)] - i[(1, 2)] * i[(2, 1)])
            - i[(0, 1)] * (i[(1, 0)] * i[(2, 2)] - i[(1, 2)] * i[(2, 0)])
            + i[(0, 2)] * (i[(1, 0)] * i[(2, 1)] - i[(1, 1)] * i[(2, 0)]);
        if !(symmetric && m1 > 0.0 && m2 > 0.0 && det > 0.0) || i.iter().any(|v| !v.is_finite()) {
            return Err(SrbError::Inertia);
        }
        Ok(SrbParams {
            mass,
            inertia_body,
            inertia_body_inv: inv,
        })
    }

    /// Parameters from a mass and the diagonal of the body-frame inertia (the instance-file form).
    pub fn diagonal(mass: f64, inertia_diag: [f64; 3]) -> Result<Self, SrbError> {
        let d = inertia_diag;
        Self::new(mass, M3::new(d[0], 0.0, 0.0, 0.0, d[1], 0.0, 0.0, 0.0, d[2]))
    }
}

/// A view of one SRB state, split into its parts.
#[derive(Clone, Copy, Debug)]
pub struct SrbState<S> {
    pub p: V3<S>,
    pub theta: V3<S>,
    pub v: V3<S>,
    pub omega: V3<S>,
}

impl<S: Scalar> SrbState<S> {
    pub fn from_slice(x: &[S]) -> Self {
        let v3 = |o: usize| V3::new(x[o], x[o + 1], x[o + 2]);
        SrbState {
            p: v3(0),
            theta: v3(3),
            v: v3(6),
            omega: v3(9),
        }
    }
}

/// Linear and angular acceleration `(p̈, ω̇)` (world frame) of an SRB with rotation `r` under the net wrench
/// `(f, tau)` about its CoM: `p̈ = f/m − g e₃`, `ω̇ = I_w⁻¹(τ − ω × I_w ω)` with `I_w = R I_B Rᵀ`.
pub fn accelerations<S: Scalar>(
    params: &SrbParams,
    gravity: f64,
    r: &M3<S>,
    omega: V3<S>,
    f: V3<S>,
    tau: V3<S>,
) -> (V3<S>, V3<S>) {
    let mut a = vec3::scale(f, 1.0 / params.mass);
    a[2] -= S::c(gravity);
    let omega_b = vec3::mul_t(r, omega);
    let l = vec3::mul(r, vec3::mul_const(&params.inertia_body, omega_b));
    let rhs_b = vec3::mul_t(r, vec3::sub(tau, vec3::cross(omega, l)));
    let alpha = vec3::mul(r, vec3::mul_const(&params.inertia_body_inv, rhs_b));
    (a, alpha)
}

/// Time derivative of the SRB state given its accelerations: `(ṗ, A(θ)ω, p̈, ω̇)`.
pub fn state_derivative<S: Scalar>(x: &SrbState<S>, a: V3<S>, alpha: V3<S>, out: &mut [S]) {
    let thdot = vec3::mul(&euler_rate_matrix(x.theta), x.omega);
    out[0..3].copy_from_slice(x.v.as_slice());
    out[3..6].copy_from_slice(thdot.as_slice());
    out[6..9].copy_from_slice(a.as_slice());
    out[9..12].copy_from_slice(alpha.as_slice());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(SrbParams::diagonal(-1.0, [1.0; 3]), Err(SrbError::Mass));
        assert_eq!(SrbParams::diagonal(f64::NAN, [1.0; 3]), Err(SrbError::Mass));
        assert_eq!(SrbParams::diagonal(1.0, [1.0, -1.0, 1.0]), Err(SrbError::Inertia));
        assert_eq!(
            SrbParams::diagonal(1.0, [1.0, f64::INFINITY, 1.0]),
            Err(SrbError::Inertia)
        );
        assert!(SrbParams::diagonal(1.0, [0.1, 0.2, 0.3]).is_ok());
    }
}
