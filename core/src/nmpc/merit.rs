//! The L1 merit function of the line search and the backtracking search on it.

use super::layout::{NR, NRB, NRF};
use super::qp::QpLinearization;
use super::solver::Nmpc;
use crate::model::problem::{Problem, Trajectory, HORIZON};
use crate::model::team::{NU, NX};

const N: usize = HORIZON;

impl Nmpc {
    /// Backtracks from the largest step `amax` along the current step until the merit function
    /// (`sc f + ρ Σ r − target Σ ln(s, r) + ν ‖residuals‖₁`) decreases enough; leaves the trial point at the
    /// accepted step and returns its length.
    pub(super) fn line_search(
        &mut self,
        problem: &Problem,
        target: f64,
        amax: f64,
        lin: Option<&QpLinearization>,
    ) -> f64 {
        let mult = self
            .step
            .nu
            .iter()
            .flatten()
            .chain(self.step.mu.iter().flatten())
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let zmax = self.it.z.iter().flatten().fold(0.0_f64, |a, v| a.max(v.abs()));
        self.penalty_merit_update(mult.max(zmax));
        let viol0 = self.violation_l1(false);
        let mut dphi = 0.0;
        for k in 0..=N {
            for i in 0..NX {
                dphi += self.gx[k][i] * self.step.dx[k][i];
            }
        }
        for k in 0..N {
            for i in 0..NU {
                dphi += self.gu[k][i] * self.step.du[k][i];
            }
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    dphi -= target * self.rstep.ds[k][slot] / self.it.primal.s[k][slot];
                    if slot >= NRF {
                        let j = slot - NRF;
                        dphi += self.penalty * self.rstep.dr[k][j]
                            - target * self.rstep.dr[k][j] / self.it.primal.r[k][j];
                    }
                }
            }
        }
        // The residual weight must exceed the multipliers and make the step a descent direction:
        // D_obj − ν‖c‖₁ ≤ −½ D_obj when the objective part alone would rise.
        // (Only while the residuals are well above rounding: forcing descent against residuals of 1e-12
        // would make the weight so large that rounding noise decides the line search.)
        if viol0 > 1e-6 && dphi > 0.0 {
            self.merit_nu = self.merit_nu.max(1.5 * dphi / viol0);
        }
        dphi -= self.merit_nu * viol0;
        let phi0 = self.merit(problem, target, false);
        let mut alpha = amax;
        for _ in 0..30 {
            self.set_trial(alpha);
            self.evaluate_into(problem, true, lin);
            let phi = self.merit(problem, target, true);
            if phi <= phi0 + 1e-4 * alpha * dphi.min(0.0) || alpha < 1e-8 {
                break;
            }
            alpha *= 0.5;
        }
        alpha
    }

    fn penalty_merit_update(&mut self, mult: f64) {
        if self.merit_nu < 1.1 * mult {
            self.merit_nu = 2.0 * mult;
        }
    }

    fn set_trial(&mut self, alpha: f64) {
        let (it, t) = (&self.it, &mut self.trial);
        for k in 0..=N {
            for i in 0..NX {
                t.x[k][i] = it.primal.x[k][i] + alpha * self.step.dx[k][i];
            }
        }
        for k in 0..N {
            for i in 0..NU {
                t.u[k][i] = it.primal.u[k][i] + alpha * self.step.du[k][i];
            }
            for slot in 0..NR {
                t.s[k][slot] = it.primal.s[k][slot] + alpha * self.rstep.ds[k][slot];
            }
            for j in 0..NRB {
                t.r[k][j] = it.primal.r[k][j] + alpha * self.rstep.dr[k][j];
            }
        }
    }

    /// `‖F − x⁺‖₁ + ‖c‖₁ + ‖g (+ r) − s‖₁` at the iterate or the trial point.
    fn violation_l1(&self, trial: bool) -> f64 {
        let (it, vals) = if trial {
            (&self.trial, &self.trial_vals)
        } else {
            (&self.it.primal, &self.vals)
        };
        let g = |k: usize| if trial { &self.trial_g[k] } else { &self.rows[k].g };
        let mut v = 0.0;
        for k in 0..N {
            for i in 0..NX {
                v += (vals[k].f[i] - it.x[k + 1][i]).abs();
            }
            v += vals[k].c.iter().map(|c| c.abs()).sum::<f64>();
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    let mut e = g(k)[slot] - it.s[k][slot];
                    if slot >= NRF {
                        e += it.r[k][slot - NRF];
                    }
                    v += e.abs();
                }
            }
        }
        v
    }

    fn merit(&self, problem: &Problem, target: f64, trial: bool) -> f64 {
        let it = if trial { &self.trial } else { &self.it.primal };
        let traj = Trajectory { x: it.x, u: it.u };
        let mut phi = self.obj_scale * crate::model::eval::evaluate_cost(problem, &traj).total();
        for k in 0..N {
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    phi -= target * libm::log(it.s[k][slot]);
                    if slot >= NRF {
                        let r = it.r[k][slot - NRF];
                        phi += self.penalty * r - target * libm::log(r);
                    }
                }
            }
        }
        phi + self.merit_nu * self.violation_l1(trial)
    }
}
