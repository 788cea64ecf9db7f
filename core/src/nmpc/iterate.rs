//! The primal-dual iterate of the interior-point method.

use super::layout::{NR, NRB};
use crate::model::coupling::NPHI;
use crate::model::problem::HORIZON;
use crate::model::team::{NU, NX};

const N: usize = HORIZON;

/// The primal variables of an iterate: all that the line search moves (the multipliers move only once a
/// step is accepted), so the trial point is one of these rather than a whole [`Iterate`].
#[derive(Clone, Copy)]
pub(super) struct Primal {
    pub(super) x: [[f64; NX]; N + 1],
    pub(super) u: [[f64; NU]; N],
    /// Slacks of the rows `g ≥ 0` (`g + r − s = 0` for barrier rows).
    pub(super) s: [[f64; NR]; N],
    /// Barrier relaxations `r ≥ 0`.
    pub(super) r: [[f64; NRB]; N],
}

impl Primal {
    pub(super) const ZERO: Primal = Primal {
        x: [[0.0; NX]; N + 1],
        u: [[0.0; NU]; N],
        s: [[0.0; NR]; N],
        r: [[0.0; NRB]; N],
    };
}

/// The primal-dual iterate.
#[derive(Clone, Copy)]
pub(super) struct Iterate {
    pub(super) primal: Primal,
    /// Duals of the slacks and of the relaxations.
    pub(super) z: [[f64; NR]; N],
    pub(super) zr: [[f64; NRB]; N],
    pub(super) nu: [[f64; NX]; N + 1],
    pub(super) mu: [[f64; NPHI]; N],
}

impl Iterate {
    pub(super) const ZERO: Iterate = Iterate {
        primal: Primal::ZERO,
        z: [[0.0; NR]; N],
        zr: [[0.0; NRB]; N],
        nu: [[0.0; NX]; N + 1],
        mu: [[0.0; NPHI]; N],
    };
}
