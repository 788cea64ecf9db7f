//! The NMPC cost `J = Σₖ (‖x_k − x_ref,k‖²_Q + ‖u_k‖²_R) + ‖x_N − x_ref,N‖²_P` (FORMULATION.md, "Cost").
//!
//! Quadratic forms without a ½; the k = 0 state term is included so costs compare as numbers across
//! solvers; GRFs are penalized absolutely (no gravity offset).

use crate::math::scalar::Scalar;
use crate::model::srb::NX_SRB;
use crate::model::team::{lambda_offset, NLAMBDA, NU, NU_ROBOT, NX, ROBOTS};

/// Diagonal weights.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Weights {
    /// State weight of one SRB (applied to all three): `Q_b`.
    pub q: [f64; NX_SRB],
    /// `P = terminal_factor · Q`.
    pub terminal_factor: f64,
    /// Weight of every GRF component.
    pub r_grf: f64,
    /// Weights of `(fx, fy, fz, τx, τy)` of each interaction wrench.
    pub r_lambda: [f64; NLAMBDA],
}

impl Weights {
    /// The paper's weights (FORMULATION.md, "Paper values").
    pub const PAPER: Weights = Weights {
        q: [1e7, 1e7, 16e7, 1e7, 1e7, 1e7, 1e6, 1e6, 1e6, 1e5, 1e5, 1e5],
        terminal_factor: 10.0,
        r_grf: 20.0,
        r_lambda: [50.0, 50.0, 50.0, 500.0, 500.0],
    };
}

/// The cost split into the parts people tune separately.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CostBreakdown {
    /// `Σ_{k<N} ‖x_k − x_ref,k‖²_Q`.
    pub stage_state: f64,
    /// `‖x_N − x_ref,N‖²_P`.
    pub terminal: f64,
    /// `Σ_k r_grf ‖f‖²` over every foot.
    pub grf: f64,
    /// `Σ_k Σ r_λ λ²` over both interaction wrenches.
    pub lambda: f64,
}

impl CostBreakdown {
    pub fn total(&self) -> f64 {
        self.stage_state + self.terminal + self.grf + self.lambda
    }
}

impl Weights {
    /// Diagonal of the stage input weight `R`.
    pub fn r_diag(&self) -> [f64; NU] {
        let mut r = [self.r_grf; NU];
        for i in 0..ROBOTS {
            let o = lambda_offset(i);
            r[o..o + NLAMBDA].copy_from_slice(&self.r_lambda);
        }
        r
    }

    /// `‖x − x_ref‖²_Q`, scaled by `factor` (1 for stages, `terminal_factor` for the end).
    pub fn state_cost<S: Scalar>(&self, x: &[S; NX], xref: &[f64; NX], factor: f64) -> S {
        let mut j = S::zero();
        for (i, (xi, ri)) in x.iter().zip(xref.iter()).enumerate() {
            let e = *xi - S::c(*ri);
            j += (e * e).scale(self.q[i % NX_SRB] * factor);
        }
        j
    }

    /// `(GRF part, λ part)` of `‖u‖²_R`.
    pub fn input_cost<S: Scalar>(&self, u: &[S; NU]) -> (S, S) {
        let (mut grf, mut lam) = (S::zero(), S::zero());
        for (k, uk) in u.iter().enumerate() {
            let within = k % NU_ROBOT;
            if within < NU_ROBOT - NLAMBDA {
                grf += (*uk * *uk).scale(self.r_grf);
            } else {
                lam += (*uk * *uk).scale(self.r_lambda[within - (NU_ROBOT - NLAMBDA)]);
            }
        }
        (grf, lam)
    }
}
