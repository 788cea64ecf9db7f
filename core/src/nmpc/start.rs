//! Where a solve starts: cold (states at the measurement), from a given trajectory, or warm from the stored
//! solution as it is or shifted one stage; then the slacks, relaxations and duals that the primal start
//! implies.

use super::layout::{StageLayout, NR, NRB, NRF};
use super::qp::QpLinearization;
use super::solver::Nmpc;
use crate::model::coupling::NPHI;
use crate::model::problem::{Problem, Trajectory, HORIZON};
use crate::model::team::{grf_offset, LEGS, NU, NX, ROBOTS};

const N: usize = HORIZON;

impl Nmpc {
    /// Sets the primal iterate from a given trajectory (e.g. a result file) and marks it as the solution to
    /// start from with [`Start::Previous`]; duals start afresh.
    pub fn set_trajectory(&mut self, problem: &Problem, traj: &Trajectory) {
        self.layouts = StageLayout::all(problem);
        self.it.primal.x = traj.x;
        self.it.primal.u = traj.u;
        self.prev_contact = core::array::from_fn(|k| problem.stages[k].contact);
        // Duals start afresh (zero marks them unset for `init_rows`).
        self.it.z = [[0.0; NR]; N];
        self.it.zr = [[0.0; NRB]; N];
        self.it.nu = [[0.0; NX]; N + 1];
        self.it.mu = [[0.0; NPHI]; N];
        self.has_solution = true;
    }

    /// Cold start: states at the measurement, the team's weight shared by the stance feet.
    pub(super) fn cold(&mut self, problem: &Problem) {
        let m = &problem.model;
        let weight = m.team.gravity * (ROBOTS as f64 * m.team.robot.mass + m.team.payload.mass);
        for k in 0..=N {
            self.it.primal.x[k] = problem.x0;
        }
        for k in 0..N {
            let stance = &problem.stages[k].contact;
            let n = stance.iter().flatten().filter(|c| **c).count().max(1);
            self.it.primal.u[k] = [0.0; NU];
            for i in 0..ROBOTS {
                for leg in 0..LEGS {
                    if stance[i][leg] {
                        self.it.primal.u[k][grf_offset(i, leg) + 2] =
                            (weight / n as f64).min(0.9 * m.friction.fz_max);
                    }
                }
            }
        }
        self.it.nu = [[0.0; NX]; N + 1];
        self.it.mu = [[0.0; NPHI]; N];
    }

    /// Warm start from the stored solution without shifting; swing forces of the new schedule zeroed.
    pub(super) fn reuse(&mut self, problem: &Problem) {
        self.it.primal.x[0] = problem.x0;
        self.fix_contacts(problem);
    }

    /// Warm start from the stored solution shifted one stage; the new last stage repeats the old last.
    pub(super) fn shift(&mut self, problem: &Problem) {
        let it = &mut self.it;
        it.primal.x.copy_within(1.., 0);
        it.primal.u.copy_within(1.., 0);
        it.primal.s.copy_within(1.., 0);
        it.z.copy_within(1.., 0);
        it.primal.r.copy_within(1.., 0);
        it.zr.copy_within(1.., 0);
        it.nu.copy_within(1.., 0);
        it.mu.copy_within(1.., 0);
        self.prev_contact.copy_within(1.., 0);
        it.primal.x[0] = problem.x0;
        self.fix_contacts(problem);
    }

    /// Makes the stored inputs fit the new contact schedule: swing forces zero; a foot that lands where the
    /// stored plan had it in the air takes the force of its lateral mirror (FR↔FL, RR↔RL) — at a trot gait
    /// switch the diagonal pairs trade places, and the mirror leg carried the load a stage before.
    fn fix_contacts(&mut self, problem: &Problem) {
        for k in 0..N {
            let new = &problem.stages[k].contact;
            let old = self.prev_contact[k];
            let u = &mut self.it.primal.u[k];
            let before = *u;
            for i in 0..ROBOTS {
                for leg in 0..LEGS {
                    let o = grf_offset(i, leg);
                    if !new[i][leg] {
                        u[o..o + 3].fill(0.0);
                    } else if !old[i][leg] {
                        let mirror = leg ^ 1;
                        let om = grf_offset(i, mirror);
                        u[o] = before[om];
                        u[o + 1] = -before[om + 1];
                        u[o + 2] = before[om + 2];
                    }
                }
            }
        }
    }

    /// Slacks, relaxations and duals from the primal iterate: a cold start puts every slack at a fixed
    /// distance from the boundary; a warm start keeps stored duals where they are meaningful and moves
    /// slacks that the new problem pushed to the boundary back inside.
    pub(super) fn init_rows(&mut self, problem: &Problem, cold: bool, lin: Option<&QpLinearization>) {
        /// Cold start: complementarity and the smallest slack (scaled units).
        const MU0: f64 = 1e-1;
        const S_MIN: f64 = 1e-2;
        /// Warm start: every pair keeps at least this complementarity, so the stored point, nearly optimal
        /// for the previous problem, stays interior for the new one without being thrown back to the
        /// centre.
        const MU_WARM: f64 = 1e-6;
        self.evaluate_into(problem, false, lin);
        let rho = self.penalty;
        for k in 0..N {
            for slot in 0..NR {
                let (g, active) = (self.rows[k].g[slot], self.layouts[k].active[slot]);
                let it = &mut self.it;
                if !active {
                    it.primal.s[k][slot] = 1.0;
                    it.z[k][slot] = 0.0;
                    if slot >= NRF {
                        it.primal.r[k][slot - NRF] = 1.0;
                        it.zr[k][slot - NRF] = 0.0;
                    }
                    continue;
                }
                let fresh = cold || it.z[k][slot] <= 0.0 || (slot >= NRF && it.zr[k][slot - NRF] <= 0.0);
                if slot < NRF {
                    if fresh {
                        it.primal.s[k][slot] = g.max(S_MIN);
                        it.z[k][slot] = MU0 / it.primal.s[k][slot];
                    } else {
                        it.primal.s[k][slot] = g.max(0.0);
                        lift_pair(&mut it.primal.s[k][slot], &mut it.z[k][slot], MU_WARM);
                    }
                    continue;
                }
                // Relaxed row, fresh: the point of the central path for this row alone at MU0 — satisfied
                // rows get a tiny relaxation whose dual carries the penalty, violated rows a relaxation of
                // what they lack and a slack whose dual carries it — so that no pair starts far off
                // centre whatever the start's safety.
                let j = slot - NRF;
                if fresh {
                    let (s, r) = central_relaxed_pair(g, MU0, rho);
                    it.primal.s[k][slot] = s;
                    it.z[k][slot] = MU0 / s;
                    it.primal.r[k][j] = r;
                    it.zr[k][j] = MU0 / r;
                } else {
                    lift_pair(&mut it.primal.r[k][j], &mut it.zr[k][j], MU_WARM);
                    it.primal.s[k][slot] = (g + it.primal.r[k][j]).max(0.0);
                    lift_pair(&mut it.primal.s[k][slot], &mut it.z[k][slot], MU_WARM);
                }
            }
        }
    }

    /// Stored multipliers are in the previous solve's scaled units; the new objective scale multiplies them.
    pub(super) fn rescale_duals(&mut self, ratio: f64) {
        let it = &mut self.it;
        for v in it.z.iter_mut().flatten().chain(it.zr.iter_mut().flatten()) {
            *v *= ratio;
        }
        for v in it.nu.iter_mut().flatten().chain(it.mu.iter_mut().flatten()) {
            *v *= ratio;
        }
    }
}

/// `(s, r)` with `s − r = g`, `s z = r z_r = μ` and `z + z_r = ρ`: the central point of one relaxed row
/// (`μ/s + μ/(s − g) = ρ`, a quadratic in `s`; its root above `max(g, 0)`).
fn central_relaxed_pair(g: f64, mu: f64, rho: f64) -> (f64, f64) {
    let b = rho * g + 2.0 * mu;
    let root = libm::sqrt((b * b - 4.0 * rho * mu * g).max(0.0));
    // The larger root, written without cancellation for either sign of b.
    let s = if b >= 0.0 {
        (b + root) / (2.0 * rho)
    } else {
        2.0 * mu * g / (b - root)
    };
    // Guard the subtraction for rows far inside (s ≈ g): r from the product form instead.
    let r = if g > 0.0 {
        mu * s / (rho * s - mu).max(mu)
    } else {
        s - g
    };
    (s, r.max(f64::MIN_POSITIVE))
}

/// Raises the smaller of a slack and its dual until their product is at least `mu` (warm starts: a pair
/// stored at the boundary would stall the first step).
fn lift_pair(s: &mut f64, z: &mut f64, mu: f64) {
    if *s * *z < mu {
        if *s >= *z {
            *z = mu / *s;
        } else {
            *s = mu / *z;
        }
    }
}
