//! The inequality rows' side of a Newton step: each row's Newton system eliminated down to its barrier
//! weight and right-hand side (with the relaxation of barrier rows that cannot be met), the row steps that
//! follow from a primal step, complementarity, and step lengths to the boundary.

use super::layout::{FRICTION_ROWS, NR, NRB, NRF};
use super::solver::Nmpc;
use super::stage::{friction_rows, planar_indices};
use crate::model::problem::{Problem, HORIZON, MAX_OBSTACLES};
use crate::model::team::{grf_offset, LEGS};

const N: usize = HORIZON;

/// Row-wise step pieces: `dz = −σ Δ − γ`, plus what the relaxation needs.
#[derive(Clone, Copy)]
pub(super) struct RowStep {
    pub(super) ds: [[f64; NR]; N],
    pub(super) dz: [[f64; NR]; N],
    pub(super) dr: [[f64; NRB]; N],
    pub(super) dzr: [[f64; NRB]; N],
}

impl RowStep {
    pub(super) const ZERO: RowStep = RowStep {
        ds: [[0.0; NR]; N],
        dz: [[0.0; NR]; N],
        dr: [[0.0; NRB]; N],
        dzr: [[0.0; NRB]; N],
    };
}

/// Mehrotra's second-order terms from the predictor step, `ds·dz` per row and `dr·dz_r` per relaxation: all
/// that the corrector needs of it.
#[derive(Clone, Copy)]
pub(super) struct SecondOrder {
    pub(super) sz: [[f64; NR]; N],
    pub(super) rzr: [[f64; NRB]; N],
}

impl SecondOrder {
    pub(super) const ZERO: SecondOrder = SecondOrder {
        sz: [[0.0; NR]; N],
        rzr: [[0.0; NRB]; N],
    };

    pub(super) fn of(step: &RowStep) -> Self {
        SecondOrder {
            sz: core::array::from_fn(|k| core::array::from_fn(|i| step.ds[k][i] * step.dz[k][i])),
            rzr: core::array::from_fn(|k| core::array::from_fn(|j| step.dr[k][j] * step.dzr[k][j])),
        }
    }
}

/// Largest step in `(0, 1]` keeping `v + α dv ≥ (1 − τ) v` for every pair.
fn max_step<'a>(pairs: impl Iterator<Item = (&'a f64, &'a f64)>, tau: f64) -> f64 {
    pairs.fold(
        1.0_f64,
        |a, (v, dv)| if *dv < 0.0 { a.min(-tau * v / dv) } else { a },
    )
}

impl Nmpc {
    /// Row barrier weights `σ` for the factorization (from the current slacks and duals).
    pub(super) fn row_weights(&mut self) {
        for k in 0..N {
            for slot in 0..NR {
                self.sigma[k][slot] = if self.layouts[k].active[slot] {
                    self.row_newton(k, slot, 0.0, false).sigma
                } else {
                    0.0
                };
            }
        }
    }

    /// Sum of the complementarity products of the iterate, and the number of complementary pairs.
    pub(super) fn complementarity_sum(&self) -> (f64, usize) {
        let (mut c, mut n) = (0.0, 0usize);
        for k in 0..N {
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    c += self.it.primal.s[k][slot] * self.it.z[k][slot];
                    n += 1;
                    if slot >= NRF {
                        c += self.it.primal.r[k][slot - NRF] * self.it.zr[k][slot - NRF];
                        n += 1;
                    }
                }
            }
        }
        (c, n)
    }

    /// Average complementarity of the iterate.
    pub(super) fn complementarity(&self) -> f64 {
        let (c, n) = self.complementarity_sum();
        if n > 0 {
            c / n as f64
        } else {
            0.0
        }
    }

    /// Right-hand side for a barrier target `target`, with the predictor's second-order terms `aff` when
    /// `corr` (the corrector): fills `w = z − γ`; `γ` is recomputed in [`Nmpc::row_steps`] from the same
    /// formula.
    pub(super) fn row_rhs(&mut self, target: f64, corr: bool) {
        for k in 0..N {
            for slot in 0..NR {
                self.w[k][slot] = if self.layouts[k].active[slot] {
                    self.it.z[k][slot] - self.row_newton(k, slot, target, corr).gamma
                } else {
                    0.0
                };
            }
        }
    }

    /// The Newton system of one row for a barrier target `target`, with Mehrotra's second-order term when
    /// `corr`.
    fn row_newton(&self, k: usize, slot: usize, target: f64, corr: bool) -> RowNewton {
        let it = &self.it;
        let (s, z) = (it.primal.s[k][slot], it.z[k][slot]);
        let mut rc1 = s * z - target;
        if corr {
            rc1 += self.aff.sz[k][slot];
        }
        let e = self.rows[k].g[slot] - s;
        if slot < NRF {
            return RowNewton::new(s, z, e, rc1, None);
        }
        let j = slot - NRF;
        let (r, zr) = (it.primal.r[k][j], it.zr[k][j]);
        let mut rc2 = r * zr - target;
        if corr {
            rc2 += self.aff.rzr[k][j];
        }
        RowNewton::new(
            s,
            z,
            e + r,
            rc1,
            Some(Relax {
                r,
                zr,
                rc2,
                rd: self.penalty - z - zr,
            }),
        )
    }

    /// Row steps `ds, dz, dr, dz_r` from the primal step in `self.step`.
    pub(super) fn row_steps(&self, target: f64, corr: bool, problem: &Problem, out: &mut RowStep) {
        let (grad, _) = friction_rows(&problem.model.friction);
        for k in 0..N {
            for slot in 0..NR {
                if !self.layouts[k].active[slot] {
                    out.ds[k][slot] = 0.0;
                    out.dz[k][slot] = 0.0;
                    continue;
                }
                let delta = if slot < NRF {
                    let foot = slot / FRICTION_ROWS;
                    let o = grf_offset(foot / LEGS, foot % LEGS);
                    let g = &grad[slot % FRICTION_ROWS];
                    (0..3).map(|c| g[c] * self.step.du[k][o + c]).sum::<f64>()
                } else {
                    let j = slot - NRF;
                    let b = j / MAX_OBSTACLES;
                    let idx = planar_indices(b);
                    (0..4)
                        .map(|i| {
                            self.rows[k].ga[j][i] * self.step.dx[k][idx[i]]
                                + self.rows[k].gb[j][i] * self.step.dx[k + 1][idx[i]]
                        })
                        .sum::<f64>()
                };
                let (ds, dz, relax) = self.row_newton(k, slot, target, corr).step(delta);
                out.ds[k][slot] = ds;
                out.dz[k][slot] = dz;
                if let Some((dr, dzr)) = relax {
                    out.dr[k][slot - NRF] = dr;
                    out.dzr[k][slot - NRF] = dzr;
                }
            }
        }
    }

    /// Step lengths to the boundary for primal `(s, r)` and dual `(z, z_r)` variables.
    pub(super) fn step_lengths(&self, rs: &RowStep, tau: f64) -> (f64, f64) {
        let (mut ap, mut ad) = (1.0_f64, 1.0_f64);
        for k in 0..N {
            let act = |slot: &usize| self.layouts[k].active[*slot];
            let sl = (0..NR).filter(act);
            ap = ap.min(max_step(
                sl.clone().map(|i| (&self.it.primal.s[k][i], &rs.ds[k][i])),
                tau,
            ));
            ad = ad.min(max_step(sl.map(|i| (&self.it.z[k][i], &rs.dz[k][i])), tau));
            let bl = (0..NRB).filter(|j| self.layouts[k].active[NRF + j]);
            ap = ap.min(max_step(
                bl.clone().map(|j| (&self.it.primal.r[k][j], &rs.dr[k][j])),
                tau,
            ));
            ad = ad.min(max_step(bl.map(|j| (&self.it.zr[k][j], &rs.dzr[k][j])), tau));
        }
        (ap, ad)
    }
}

/// Barrier weights beyond this are not formed: a strongly active row's `z/s` grows without bound as the
/// complementarity vanishes, and the step's `z⁺ = w − σΔ` would then cancel catastrophically. Capping
/// `σ` is linearizing the row's complementarity around a slightly larger slack — an inexact Newton step
/// whose row updates stay consistent with the factorization.
const SIGMA_MAX: f64 = 1e10;

/// The relaxation part of a barrier row's Newton system.
#[derive(Clone, Copy)]
struct Relax {
    r: f64,
    zr: f64,
    /// `r z_r − target` (with the corrector term).
    rc2: f64,
    /// `ρ − z − z_r`.
    rd: f64,
}

/// One row's Newton system eliminated down to its effect on the primal step: `dz = −σ Δ − γ` for a row
/// step `Δ = ∇g·dw`. Rows `g − s = 0` (friction) or `g + r − s = 0` with `r ≥ 0` under the penalty
/// (barrier).
struct RowNewton {
    sigma: f64,
    gamma: f64,
    z: f64,
    /// Effective slack (see [`SIGMA_MAX`]), row residual, `s z − target`.
    se: f64,
    e: f64,
    rc1: f64,
    relax: Option<(Relax, f64, f64, f64)>,
}

impl RowNewton {
    fn new(s: f64, z: f64, e: f64, rc1: f64, relax: Option<Relax>) -> Self {
        let se = s.max(z / SIGMA_MAX);
        let s1 = z / se;
        match relax {
            None => RowNewton {
                sigma: s1,
                gamma: s1 * e + rc1 / se,
                z,
                se,
                e,
                rc1,
                relax: None,
            },
            Some(x) => {
                let re = x.r.max(x.zr / SIGMA_MAX);
                let s2 = x.zr / re;
                let sigma = s1 * s2 / (s1 + s2);
                let gamma = sigma * e + rc1 / se - s1 * (x.rd + rc1 / se + x.rc2 / re) / (s1 + s2);
                RowNewton {
                    sigma,
                    gamma,
                    z,
                    se,
                    e,
                    rc1,
                    relax: Some((x, re, s1, s2)),
                }
            }
        }
    }

    /// `(ds, dz, Some((dr, dz_r)))` for a row step `Δ`. The relaxation step is solved first: its formula
    /// stays accurate when `r` is tiny.
    fn step(&self, delta: f64) -> (f64, f64, Option<(f64, f64)>) {
        let (ds, rel) = match self.relax {
            None => (delta + self.e, None),
            Some((x, re, s1, s2)) => {
                let dr = -(x.rd + self.rc1 / self.se + x.rc2 / re + s1 * (delta + self.e)) / (s1 + s2);
                (delta + dr + self.e, Some((dr, -(x.rc2 + x.zr * dr) / re)))
            }
        };
        (ds, -(self.rc1 + self.z * ds) / self.se, rel)
    }
}
