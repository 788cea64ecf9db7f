//! The iterate's values, objective gradients and KKT residuals, and the structured Newton system formed and
//! solved from them ([`super::kkt`]).

use super::iterate::Primal;
use super::kkt::{KktError, Rhs};
use super::layout::{barrier_row, StageLayout, FEET, FRICTION_ROWS, NR, NRB, NRF};
use super::qp::QpLinearization;
use super::solver::Nmpc;
use super::stage::{self, friction_rows, planar_indices, StageRows, StageValues};
use crate::model::barrier::BODIES;
use crate::model::coupling::NPHI;
use crate::model::problem::{Problem, HORIZON, MAX_OBSTACLES};
use crate::model::srb::NX_SRB;
use crate::model::team::{grf_offset, LEGS, NU, NX};

const N: usize = HORIZON;

impl Nmpc {
    /// The objective scale: IPOPT's gradient-based rule, so that the scaled gradient is at most 100.
    pub(super) fn scale_objective(&mut self, problem: &Problem) {
        self.gradients(problem, 1.0);
        let gmax = self
            .gx
            .iter()
            .skip(1)
            .flatten()
            .chain(self.gu.iter().flatten())
            .fold(0.0_f64, |m, v| m.max(v.abs()));
        self.obj_scale = if gmax > 100.0 { 100.0 / gmax } else { 1.0 };
        self.penalty =
            self.obj_scale * self.options.relax_penalty / stage::barrier_scale(problem.model.team.ts);
        self.gradients(problem, self.obj_scale);
    }

    /// Scaled objective gradient at the current iterate.
    fn gradients(&mut self, problem: &Problem, scale: f64) {
        let w = &problem.model.weights;
        let r = w.r_diag();
        for k in 0..=N {
            let factor = if k == N { w.terminal_factor } else { 1.0 };
            for i in 0..NX {
                self.gx[k][i] =
                    scale * 2.0 * factor * w.q[i % NX_SRB] * (self.it.primal.x[k][i] - problem.xref[k][i]);
            }
        }
        for k in 0..N {
            for i in 0..NU {
                self.gu[k][i] = scale * 2.0 * r[i] * self.it.primal.u[k][i];
            }
        }
    }

    /// Values of dynamics, coupling and rows at the iterate, or at the trial point (where the line search
    /// needs only the rows' values: their gradients are formed and dropped, not stored).
    pub(super) fn evaluate_into(&mut self, problem: &Problem, trial: bool, lin: Option<&QpLinearization>) {
        for k in 0..N {
            let layout = &self.layouts[k];
            if trial {
                let mut rows = StageRows::ZERO;
                self.trial_vals[k] = evaluate_stage(problem, lin, layout, &self.trial, k, &mut rows);
                self.trial_g[k] = rows.g;
            } else {
                self.vals[k] = evaluate_stage(problem, lin, layout, &self.it.primal, k, &mut self.rows[k]);
            }
        }
    }

    pub(super) fn evaluate(&mut self, problem: &Problem, lin: Option<&QpLinearization>) {
        self.evaluate_into(problem, false, lin);
        self.gradients(problem, self.obj_scale);
        for k in 0..N {
            for i in 0..NX {
                self.defect[k][i] = self.vals[k].f[i] - self.it.primal.x[k + 1][i];
            }
            self.coupling[k] = self.vals[k].c;
        }
    }

    /// Linearizes every stage, accumulates the KKT residuals, and (with `factor`) factors the Newton
    /// system. Returns the primal infeasibility, the scaled dual infeasibility and the average
    /// complementarity. An iteration that cannot step (the last one the cap allows) measures only: the
    /// factorization is most of an iteration's cost, and a real-time-iteration tick would pay it twice.
    pub(super) fn linearize_and_factor(
        &mut self,
        problem: &Problem,
        lin: Option<&QpLinearization>,
        factor: bool,
    ) -> Result<(f64, f64, f64), KktError> {
        let m = &problem.model;
        let (grad, _) = friction_rows(&m.friction);
        self.row_weights();
        let w = &m.weights;
        let r = w.r_diag();
        let sc = self.obj_scale;
        let hx: [f64; NX] = core::array::from_fn(|i| sc * 2.0 * w.q[i % NX_SRB]);
        let hxn: [f64; NX] = core::array::from_fn(|i| hx[i] * w.terminal_factor);
        let hu: [f64; NU] = core::array::from_fn(|i| sc * 2.0 * r[i]);
        self.kkt.begin(m.friction, &hxn, self.options.simd);

        let mut dual = 0.0_f64;
        // Terminal stationarity: g_x,N + ν_N − Σ z gb.
        let mut rx = self.gx[N];
        for i in 0..NX {
            rx[i] += self.it.nu[N][i];
        }
        subtract_row_gradients(
            &mut rx,
            &self.layouts[N - 1],
            &self.it.z[N - 1],
            &self.rows[N - 1].gb,
        );
        dual = rx.iter().fold(dual, |a, v| a.max(v.abs()));

        for k in (0..N).rev() {
            match lin {
                None => stage::jacobians(
                    m,
                    &problem.stages[k],
                    &self.it.primal.x[k],
                    &self.it.primal.u[k],
                    k > 0,
                    &mut self.jac,
                ),
                Some(l) => self.jac = l.stages[k],
            }
            let lay = &self.layouts[k];
            let jac = &self.jac;
            // Input stationarity: g_u − Bᵀν_{k+1} − Dᵀμ − Σ z ∇g (active inputs only).
            let mut ru = self.gu[k];
            for i in 0..NX {
                let nu = self.it.nu[k + 1][i];
                for j in 0..NU {
                    ru[j] -= jac.b[i][j] * nu;
                }
            }
            for i in 0..NPHI {
                let mu = self.it.mu[k][i];
                for j in 0..NU {
                    ru[j] -= jac.cu[i][j] * mu;
                }
            }
            for foot in 0..FEET {
                if !lay.active[foot * FRICTION_ROWS] {
                    continue;
                }
                let o = grf_offset(foot / LEGS, foot % LEGS);
                for (row, g) in grad.iter().enumerate() {
                    let z = self.it.z[k][foot * FRICTION_ROWS + row];
                    for c in 0..3 {
                        ru[o + c] -= z * g[c];
                    }
                }
            }
            for v in 0..lay.nv {
                dual = dual.max(ru[lay.vidx[v]].abs());
            }
            for j in 0..super::layout::NLAM {
                dual = dual.max(ru[super::layout::lambda_index(j)].abs());
            }
            if k > 0 {
                let mut rx = self.gx[k];
                for i in 0..NX {
                    rx[i] += self.it.nu[k][i];
                }
                for i in 0..NX {
                    let nu = self.it.nu[k + 1][i];
                    for j in 0..NX {
                        rx[j] -= jac.a[i][j] * nu;
                    }
                }
                for i in 0..NPHI {
                    let mu = self.it.mu[k][i];
                    for j in 0..NX {
                        rx[j] -= jac.cx[i][j] * mu;
                    }
                }
                subtract_row_gradients(&mut rx, lay, &self.it.z[k], &self.rows[k].ga);
                subtract_row_gradients(
                    &mut rx,
                    &self.layouts[k - 1],
                    &self.it.z[k - 1],
                    &self.rows[k - 1].gb,
                );
                dual = rx.iter().fold(dual, |a, v| a.max(v.abs()));
            }
            if factor {
                self.kkt
                    .factor_stage(k, lay, &mut self.jac, &hx, &hu, &self.sigma[k], &self.rows[k])?;
            }
        }
        // Relaxation stationarity ρ − z − z_r, and the primal residuals.
        let mut primal = 0.0_f64;
        for k in 0..N {
            primal = self.defect[k]
                .iter()
                .chain(self.coupling[k].iter())
                .fold(primal, |a, v| a.max(v.abs()));
            for slot in 0..NR {
                if !self.layouts[k].active[slot] {
                    continue;
                }
                let mut e = self.rows[k].g[slot] - self.it.primal.s[k][slot];
                if slot >= NRF {
                    let j = slot - NRF;
                    e += self.it.primal.r[k][j];
                    dual = dual.max((self.penalty - self.it.z[k][slot] - self.it.zr[k][j]).abs());
                }
                primal = primal.max(e.abs());
            }
        }
        Ok((primal, dual, self.complementarity()))
    }

    pub(super) fn solve_rhs(&mut self) {
        let rhs = Rhs {
            layouts: &self.layouts,
            sigma: &self.sigma,
            gx: &self.gx,
            gu: &self.gu,
            w: &self.w,
            defect: &self.defect,
            coupling: &self.coupling,
            rows: &self.rows,
        };
        self.kkt.solve(&rhs, &mut self.step);
    }
}

/// Values of stage `k`'s dynamics and coupling rows at `pt`, and its inequality rows into `rows`: the NLP's
/// own functions, or their frozen versions in QP mode.
fn evaluate_stage(
    problem: &Problem,
    lin: Option<&QpLinearization>,
    layout: &StageLayout,
    pt: &Primal,
    k: usize,
    rows: &mut StageRows,
) -> StageValues {
    let (x, u, xn) = (&pt.x[k], &pt.u[k], &pt.x[k + 1]);
    match lin {
        None => {
            stage::rows(problem, layout, x, u, xn, rows);
            stage::values(&problem.model, &problem.stages[k], x, u)
        }
        Some(l) => {
            l.rows(problem, layout, k, x, u, xn, rows);
            l.values(k, x, u)
        }
    }
}

/// `r −= Σ z g` over a stage's active barrier rows (planar gradients at one of the two stages).
fn subtract_row_gradients(r: &mut [f64; NX], layout: &StageLayout, z: &[f64; NR], g: &[[f64; 4]; NRB]) {
    for b in 0..BODIES {
        let idx = planar_indices(b);
        for l in 0..MAX_OBSTACLES {
            let slot = barrier_row(b, l);
            if layout.active[slot] {
                for i in 0..4 {
                    r[idx[i]] -= z[slot] * g[slot - NRF][i];
                }
            }
        }
    }
}
