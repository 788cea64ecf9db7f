//! The interior-point iterations: Mehrotra predictor–corrector steps from the structured Newton system
//! ([`super::kkt`]), fraction to the boundary, and a backtracking line search on an L1 merit function.
//!
//! The Hessian is the cost's (exact, constant, diagonal) plus the barrier terms of the inequality rows; the
//! constraints' curvature is left out (Gauss–Newton). This keeps every stage's reduced Hessian positive
//! definite — the Riccati recursion never needs regularization — at the price of linear rather than
//! quadratic local convergence, which the weights of this problem make fast.

use super::kkt::{Kkt, KktError, Rhs, Step};
use super::layout::{barrier_row, StageLayout, FEET, FRICTION_ROWS, NR, NRB, NRF};
use super::qp::QpLinearization;
use super::stage::{self, friction_rows, planar_indices, StageJacobians, StageRows, StageValues};
use crate::model::barrier::BODIES;
use crate::model::coupling::NPHI;
use crate::model::problem::{InvalidInput, Problem, Reason, Trajectory, HORIZON, MAX_OBSTACLES};
use crate::model::team::{grf_offset, LEGS, NU, NX, ROBOTS};

const N: usize = HORIZON;

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Converged to the tolerance; no barrier row needed relaxing.
    Converged,
    /// Safety could not be met: the plan meets the dynamics, coupling and friction rows but relaxes some
    /// barrier rows (see [`Nmpc::relaxations`]). Reported whether or not the relaxed problem converged
    /// within the iteration cap ([`SolveInfo::kkt_residual`] says how far it is from optimal).
    Relaxed,
    /// The iteration cap was reached; the iterate is the best so far and usable.
    MaxIterations,
    /// The time budget ran out; the iterate is usable.
    TimeBudget,
    /// The Newton system could not be solved (e.g. a singular coupling block); the last good iterate is kept.
    NumericalFailure,
    /// The problem was refused before solving.
    InvalidInput(InvalidInput),
}

impl Status {
    /// The result-file spelling.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::Relaxed => "relaxed",
            Status::MaxIterations => "max_iterations",
            Status::TimeBudget => "time_budget",
            Status::NumericalFailure => "numerical_failure",
            Status::InvalidInput(_) => "invalid_input",
        }
    }
}

/// Where a solve starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// From scratch: every state at the measurement, weight shared by the stance feet.
    Cold,
    /// From the previous solution as it is (the same problem solved again, or a nearby one).
    Previous,
    /// From the previous solution shifted by one stage (closed loop: the problem is one sample later).
    Shifted,
}

/// Solver options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Iteration cap (the paper caps IPOPT at 10).
    pub max_iter: usize,
    /// Convergence tolerance on the scaled KKT conditions.
    pub tol: f64,
    /// L1 penalty on barrier relaxation, in cost units per metre of `ψ₂`. Above every barrier row's
    /// multiplier, the penalty is exact: a feasible problem's solution has no relaxation. Active barrier
    /// rows of this problem carry multipliers up to about 1e9; far larger penalties only make the relaxed
    /// rows' multipliers dominate the KKT system's rounding.
    pub relax_penalty: f64,
    /// Relaxation (m of `ψ₂`) below which a row counts as met.
    pub relax_report: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_iter: 10,
            tol: 1e-8,
            relax_penalty: 1e10,
            relax_report: 1e-7,
        }
    }
}

/// What a solve reports beside the plan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveInfo {
    pub status: Status,
    pub iterations: usize,
    /// Cost `J` of the returned plan (FORMULATION.md units).
    pub cost: f64,
    /// Largest violation of the dynamics, coupling, friction and (unrelaxed) barrier rows, own units.
    pub max_violation: f64,
    /// Largest entry of the scaled gradient of the Lagrangian at the returned point.
    pub kkt_residual: f64,
    /// Barrier rows relaxed by more than [`Options::relax_report`], and the largest relaxation (m).
    pub relaxed_rows: usize,
    pub max_relaxation: f64,
}

/// One iteration, for a host that wants to watch the solver (see [`Nmpc::trace`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationLog {
    pub iteration: usize,
    pub primal: f64,
    pub dual: f64,
    pub complementarity: f64,
    /// Step lengths taken by the previous iteration (primal, dual).
    pub alpha_primal: f64,
    pub alpha_dual: f64,
}

/// One relaxed barrier row: stage, body (0, 1 robots; 2 payload), obstacle index, and by how much the plan
/// violates the row (m of `ψ₂`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relaxation {
    pub stage: usize,
    pub body: usize,
    pub obstacle: usize,
    pub amount: f64,
}

/// The primal variables of an iterate: all that the line search moves (the multipliers move only once a
/// step is accepted), so the trial point is one of these rather than a whole [`Iterate`].
#[derive(Clone, Copy)]
struct Primal {
    x: [[f64; NX]; N + 1],
    u: [[f64; NU]; N],
    /// Slacks of the rows `g ≥ 0` (`g + r − s = 0` for barrier rows).
    s: [[f64; NR]; N],
    /// Barrier relaxations `r ≥ 0`.
    r: [[f64; NRB]; N],
}

impl Primal {
    const ZERO: Primal = Primal {
        x: [[0.0; NX]; N + 1],
        u: [[0.0; NU]; N],
        s: [[0.0; NR]; N],
        r: [[0.0; NRB]; N],
    };
}

/// The primal-dual iterate.
#[derive(Clone, Copy)]
struct Iterate {
    primal: Primal,
    /// Duals of the slacks and of the relaxations.
    z: [[f64; NR]; N],
    zr: [[f64; NRB]; N],
    nu: [[f64; NX]; N + 1],
    mu: [[f64; NPHI]; N],
}

impl Iterate {
    const ZERO: Iterate = Iterate {
        primal: Primal::ZERO,
        z: [[0.0; NR]; N],
        zr: [[0.0; NRB]; N],
        nu: [[0.0; NX]; N + 1],
        mu: [[0.0; NPHI]; N],
    };
}

/// Row-wise step pieces: `dz = −σ Δ − γ`, plus what the relaxation needs.
#[derive(Clone, Copy)]
struct RowStep {
    ds: [[f64; NR]; N],
    dz: [[f64; NR]; N],
    dr: [[f64; NRB]; N],
    dzr: [[f64; NRB]; N],
}

impl RowStep {
    const ZERO: RowStep = RowStep {
        ds: [[0.0; NR]; N],
        dz: [[0.0; NR]; N],
        dr: [[0.0; NRB]; N],
        dzr: [[0.0; NRB]; N],
    };
}

/// Mehrotra's second-order terms from the predictor step, `ds·dz` per row and `dr·dz_r` per relaxation: all
/// that the corrector needs of it.
#[derive(Clone, Copy)]
struct SecondOrder {
    sz: [[f64; NR]; N],
    rzr: [[f64; NRB]; N],
}

impl SecondOrder {
    const ZERO: SecondOrder = SecondOrder {
        sz: [[0.0; NR]; N],
        rzr: [[0.0; NRB]; N],
    };

    fn of(step: &RowStep) -> Self {
        SecondOrder {
            sz: core::array::from_fn(|k| core::array::from_fn(|i| step.ds[k][i] * step.dz[k][i])),
            rzr: core::array::from_fn(|k| core::array::from_fn(|j| step.dr[k][j] * step.dzr[k][j])),
        }
    }
}

/// The solver and its whole workspace. Create it once (it is large: keep it in a `static` or on the heap
/// of the host) and call [`Nmpc::solve`] every cycle.
pub struct Nmpc {
    pub options: Options,
    /// Called once per iteration with the KKT measures (no allocation, no I/O in the core itself).
    pub trace: Option<fn(&IterationLog)>,
    last_alpha: (f64, f64),
    it: Iterate,
    trial: Primal,
    layouts: [StageLayout; N],
    vals: [StageValues; N],
    rows: [StageRows; N],
    trial_vals: [StageValues; N],
    /// Row values at the trial point (the line search needs no gradients).
    trial_g: [[f64; NR]; N],
    jac: StageJacobians,
    kkt: Kkt,
    step: Step,
    rstep: RowStep,
    aff: SecondOrder,
    gx: [[f64; NX]; N + 1],
    gu: [[f64; NU]; N],
    sigma: [[f64; NR]; N],
    w: [[f64; NR]; N],
    defect: [[f64; NX]; N],
    coupling: [[f64; NPHI]; N],
    /// Contacts of the stored solution, for the warm start's gait-switch handling.
    prev_contact: [[[bool; LEGS]; ROBOTS]; N],
    has_solution: bool,
    obj_scale: f64,
    /// L1 relaxation penalty in scaled units.
    penalty: f64,
    /// Weight of the residuals in the merit function (kept above the multipliers).
    merit_nu: f64,
    /// Primal infeasibility at the last KKT check.
    last_primal: f64,
}

/// Bytes of the whole solver workspace.
pub const WORKSPACE_BYTES: usize = core::mem::size_of::<Nmpc>();

/// Largest step in `(0, 1]` keeping `v + α dv ≥ (1 − τ) v` for every pair.
fn max_step<'a>(pairs: impl Iterator<Item = (&'a f64, &'a f64)>, tau: f64) -> f64 {
    pairs.fold(
        1.0_f64,
        |a, (v, dv)| if *dv < 0.0 { a.min(-tau * v / dv) } else { a },
    )
}

impl Default for Nmpc {
    fn default() -> Self {
        Self::new(Options::default())
    }
}

impl Nmpc {
    pub const fn new(options: Options) -> Self {
        Nmpc {
            options,
            trace: None,
            last_alpha: (0.0, 0.0),
            it: Iterate::ZERO,
            trial: Primal::ZERO,
            layouts: [StageLayout {
                vidx: [0; super::layout::NF],
                nv: 0,
                active: [false; NR],
            }; N],
            vals: [StageValues {
                f: [0.0; NX],
                c: [0.0; NPHI],
            }; N],
            rows: [StageRows::ZERO; N],
            trial_vals: [StageValues {
                f: [0.0; NX],
                c: [0.0; NPHI],
            }; N],
            trial_g: [[0.0; NR]; N],
            jac: StageJacobians::ZERO,
            kkt: Kkt::new(),
            step: Step::ZERO,
            rstep: RowStep::ZERO,
            aff: SecondOrder::ZERO,
            gx: [[0.0; NX]; N + 1],
            gu: [[0.0; NU]; N],
            sigma: [[0.0; NR]; N],
            w: [[0.0; NR]; N],
            defect: [[0.0; NX]; N],
            coupling: [[0.0; NPHI]; N],
            prev_contact: [[[false; LEGS]; ROBOTS]; N],
            has_solution: false,
            obj_scale: 1.0,
            penalty: 1.0,
            merit_nu: 0.0,
            last_primal: f64::INFINITY,
        }
    }

    /// The current plan (after a solve: its result).
    pub fn trajectory(&self) -> Trajectory {
        Trajectory {
            x: self.it.primal.x,
            u: self.it.primal.u,
        }
    }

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

    /// Barrier rows relaxed by more than the report threshold, in stage/body/obstacle order.
    pub fn relaxations<'a>(&'a self, problem: &'a Problem) -> impl Iterator<Item = Relaxation> + 'a {
        let scale = stage::barrier_scale(problem.model.team.ts);
        let thr = self.options.relax_report;
        (0..N).flat_map(move |k| {
            (0..BODIES).flat_map(move |b| {
                (0..problem.obstacles.len()).filter_map(move |l| {
                    // What the plan lacks on the unrelaxed row (its value at the last evaluation).
                    let amount = -self.rows[k].g[barrier_row(b, l)] / scale;
                    (amount > thr).then_some(Relaxation {
                        stage: k,
                        body: b,
                        obstacle: l,
                        amount,
                    })
                })
            })
        })
    }

    /// Solves `problem` from `start`. The plan is in [`Nmpc::trajectory`] afterwards, whatever the status.
    pub fn solve(&mut self, problem: &Problem, start: Start) -> SolveInfo {
        self.solve_until(problem, start, &mut || false)
    }

    /// As [`Nmpc::solve`], asking `out_of_time` after every iteration (the host owns the clock).
    pub fn solve_until(
        &mut self,
        problem: &Problem,
        start: Start,
        out_of_time: &mut dyn FnMut() -> bool,
    ) -> SolveInfo {
        self.run(problem, start, out_of_time, None)
    }

    /// QP mode: solves `problem` with its constraints frozen at `lin` (see [`super::qp`]).
    pub fn solve_qp(&mut self, problem: &Problem, lin: &QpLinearization, start: Start) -> SolveInfo {
        self.run(problem, start, &mut || false, Some(lin))
    }

    fn run(
        &mut self,
        problem: &Problem,
        start: Start,
        out_of_time: &mut dyn FnMut() -> bool,
        lin: Option<&QpLinearization>,
    ) -> SolveInfo {
        let mut info = SolveInfo {
            status: Status::NumericalFailure,
            iterations: 0,
            cost: 0.0,
            max_violation: 0.0,
            kkt_residual: 0.0,
            relaxed_rows: 0,
            max_relaxation: 0.0,
        };
        if let Err(e) = problem.validate() {
            info.status = Status::InvalidInput(e);
            return info;
        }
        if problem.obstacles.len() > MAX_OBSTACLES {
            info.status = Status::InvalidInput(InvalidInput {
                field: "obstacles",
                reason: Reason::TooMany,
            });
            return info;
        }
        self.layouts = StageLayout::all(problem);
        let cold = match (start, self.has_solution) {
            (Start::Shifted, true) => {
                self.shift(problem);
                false
            }
            (Start::Previous, true) => {
                self.reuse(problem);
                false
            }
            _ => {
                self.cold(problem);
                true
            }
        };
        self.prev_contact = core::array::from_fn(|k| problem.stages[k].contact);
        self.has_solution = true;
        let previous_scale = self.obj_scale;
        self.last_primal = f64::INFINITY;
        self.scale_objective(problem);
        if !cold {
            self.rescale_duals(self.obj_scale / previous_scale);
        }
        self.init_rows(problem, cold, lin);
        self.merit_nu = 0.0;

        let opts = self.options;
        let mut status = Status::MaxIterations;
        let mut kkt_res = f64::INFINITY;
        for iter in 0..=opts.max_iter {
            self.evaluate(problem, lin);
            let (primal, dual, compl) = match self.linearize_and_factor(problem, lin) {
                Ok(m) => m,
                Err(_) => {
                    status = Status::NumericalFailure;
                    break;
                }
            };
            kkt_res = dual;
            self.last_primal = primal;
            info.iterations = iter;
            if let Some(trace) = self.trace {
                let (alpha_primal, alpha_dual) = self.last_alpha;
                trace(&IterationLog {
                    iteration: iter,
                    primal,
                    dual,
                    complementarity: compl,
                    alpha_primal,
                    alpha_dual,
                });
            }
            if primal <= opts.tol && dual <= opts.tol * 100.0 && compl <= opts.tol {
                status = Status::Converged;
                break;
            }
            if iter == opts.max_iter {
                break;
            }
            if out_of_time() {
                status = Status::TimeBudget;
                break;
            }
            // Keep the barrier target from outrunning the optimality error: a complementarity far below
            // the dual residual only makes the barrier weights huge while the multipliers catch up.
            self.newton_step(problem, 1e-5 * primal.max(dual), lin);
        }
        self.evaluate(problem, lin);
        info.kkt_residual = kkt_res;
        let score = crate::model::eval::evaluate(problem, &self.trajectory());
        info.cost = score.cost.total();
        info.max_violation = score.violations.max();
        for r in self.relaxations(problem) {
            info.relaxed_rows += 1;
            info.max_relaxation = info.max_relaxation.max(r.amount);
        }
        // A plan that meets every constraint but some barrier rows says so, converged or not: that safety
        // was given up matters more to the caller than how close to optimal the relaxed plan is (the KKT
        // residual tells that).
        let relaxed_plan = info.relaxed_rows > 0 && self.last_primal <= 1e-6;
        info.status = match status {
            Status::Converged | Status::MaxIterations | Status::TimeBudget if relaxed_plan => Status::Relaxed,
            other => other,
        };
        info
    }

    /// Cold start: states at the measurement, the team's weight shared by the stance feet.
    fn cold(&mut self, problem: &Problem) {
        let m = &problem.model;
        let weight = m.team.gravity * (2.0 * m.team.robot.mass + m.team.payload.mass);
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
    fn reuse(&mut self, problem: &Problem) {
        self.it.primal.x[0] = problem.x0;
        self.fix_contacts(problem);
    }

    /// Warm start from the stored solution shifted one stage; the new last stage repeats the old last.
    fn shift(&mut self, problem: &Problem) {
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
    fn init_rows(&mut self, problem: &Problem, cold: bool, lin: Option<&QpLinearization>) {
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
    fn rescale_duals(&mut self, ratio: f64) {
        let it = &mut self.it;
        for v in it.z.iter_mut().flatten().chain(it.zr.iter_mut().flatten()) {
            *v *= ratio;
        }
        for v in it.nu.iter_mut().flatten().chain(it.mu.iter_mut().flatten()) {
            *v *= ratio;
        }
    }

    /// The objective scale: IPOPT's gradient-based rule, so that the scaled gradient is at most 100.
    fn scale_objective(&mut self, problem: &Problem) {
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
                    scale * 2.0 * factor * w.q[i % 12] * (self.it.primal.x[k][i] - problem.xref[k][i]);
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
    fn evaluate_into(&mut self, problem: &Problem, trial: bool, lin: Option<&QpLinearization>) {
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

    fn evaluate(&mut self, problem: &Problem, lin: Option<&QpLinearization>) {
        self.evaluate_into(problem, false, lin);
        self.gradients(problem, self.obj_scale);
        for k in 0..N {
            for i in 0..NX {
                self.defect[k][i] = self.vals[k].f[i] - self.it.primal.x[k + 1][i];
            }
            self.coupling[k] = self.vals[k].c;
        }
    }

    /// Row barrier weights `σ` for the factorization (from the current slacks and duals).
    fn row_weights(&mut self) {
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

    /// Linearizes every stage, accumulates the KKT residuals, and factors the Newton system. Returns the
    /// primal infeasibility, the scaled dual infeasibility and the average complementarity.
    fn linearize_and_factor(
        &mut self,
        problem: &Problem,
        lin: Option<&QpLinearization>,
    ) -> Result<(f64, f64, f64), KktError> {
        let m = &problem.model;
        let (grad, _) = friction_rows(&m.friction);
        self.row_weights();
        let w = &m.weights;
        let r = w.r_diag();
        let sc = self.obj_scale;
        let hx: [f64; NX] = core::array::from_fn(|i| sc * 2.0 * w.q[i % 12]);
        let hxn: [f64; NX] = core::array::from_fn(|i| hx[i] * w.terminal_factor);
        let hu: [f64; NU] = core::array::from_fn(|i| sc * 2.0 * r[i]);
        self.kkt.begin(m.friction, &hxn);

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
            self.kkt
                .factor_stage(k, lay, &mut self.jac, &hx, &hu, &self.sigma[k], &self.rows[k])?;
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

    /// Sum of the complementarity products of the iterate, and the number of complementary pairs.
    fn complementarity_sum(&self) -> (f64, usize) {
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
    fn complementarity(&self) -> f64 {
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
    fn row_rhs(&mut self, target: f64, corr: bool) {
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
    fn row_steps(&self, target: f64, corr: bool, problem: &Problem, out: &mut RowStep) {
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

    fn solve_rhs(&mut self) {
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

    /// Step lengths to the boundary for primal `(s, r)` and dual `(z, z_r)` variables.
    fn step_lengths(&self, rs: &RowStep, tau: f64) -> (f64, f64) {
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

    /// One Mehrotra predictor–corrector step with a merit line search.
    fn newton_step(&mut self, problem: &Problem, target_floor: f64, lin: Option<&QpLinearization>) {
        let (_, n) = self.complementarity_sum();
        let mu = self.complementarity();
        // Predictor.
        self.row_rhs(0.0, false);
        self.solve_rhs();
        let mut aff = RowStep::ZERO;
        self.row_steps(0.0, false, problem, &mut aff);
        let (ap, ad) = self.step_lengths(&aff, 1.0);
        let mut caff = 0.0;
        for k in 0..N {
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    caff += (self.it.primal.s[k][slot] + ap * aff.ds[k][slot])
                        * (self.it.z[k][slot] + ad * aff.dz[k][slot]);
                    if slot >= NRF {
                        let j = slot - NRF;
                        caff += (self.it.primal.r[k][j] + ap * aff.dr[k][j])
                            * (self.it.zr[k][j] + ad * aff.dzr[k][j]);
                    }
                }
            }
        }
        let mu_aff = if n > 0 { caff / n as f64 } else { 0.0 };
        let sigma = if mu > 0.0 {
            cube((mu_aff / mu).clamp(0.0, 1.0))
        } else {
            0.0
        };
        let target = (sigma * mu).max(target_floor.min(mu));
        self.aff = SecondOrder::of(&aff);
        // Corrector.
        self.row_rhs(target, true);
        self.solve_rhs();
        let mut rs = RowStep::ZERO;
        self.row_steps(target, true, problem, &mut rs);
        let tau = (1.0 - mu).max(0.99);
        let (amax, adual) = self.step_lengths(&rs, tau);
        self.rstep = rs;

        // Merit: sc f + ρ Σ r − target Σ ln(s, r) + ν ‖residuals‖₁.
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
        // Accept: primal at alpha; all multipliers at the dual step length (rows and equalities together,
        // so that a shortened primal step does not leave the dual residual inconsistent).
        let beta = adual;
        self.last_alpha = (alpha, adual);
        let it = &mut self.it;
        it.primal = self.trial;
        for k in 0..N {
            for slot in 0..NR {
                if self.layouts[k].active[slot] {
                    it.z[k][slot] += adual * self.rstep.dz[k][slot];
                    if slot >= NRF {
                        it.zr[k][slot - NRF] += adual * self.rstep.dzr[k][slot - NRF];
                    }
                }
            }
            for i in 0..NPHI {
                it.mu[k][i] += beta * (self.step.mu[k][i] - it.mu[k][i]);
            }
        }
        for k in 1..=N {
            for i in 0..NX {
                it.nu[k][i] += beta * (self.step.nu[k][i] - it.nu[k][i]);
            }
        }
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

fn cube(v: f64) -> f64 {
    v * v * v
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The workspace is meant to fit a microcontroller's RAM beside a stack: keep it within 512 KiB
    /// (checked when the tests are built).
    #[test]
    fn workspace_fits_512_kib() {
        const { assert!(WORKSPACE_BYTES <= 512 * 1024) }
    }
}
