//! The interior-point loop: Mehrotra predictor–corrector steps from the structured Newton system
//! ([`super::kkt`]), fraction to the boundary, and a backtracking line search on an L1 merit function.
//!
//! The Hessian is the cost's (exact, constant, diagonal) plus the barrier terms of the inequality rows; the
//! constraints' curvature is left out (Gauss–Newton). This keeps every stage's reduced Hessian positive
//! definite — the Riccati recursion never needs regularization — at the price of linear rather than
//! quadratic local convergence, which the weights of this problem make fast.
//!
//! This module holds the solver's types, its workspace [`Nmpc`] and the loop; the loop's pieces live beside
//! it as further `impl Nmpc` blocks: where a solve starts ([`super::start`]), the iterate's values,
//! residuals and Newton system ([`super::linearize`]), the inequality rows' Newton data and step lengths
//! ([`super::rows`]), and the merit function and line search ([`super::merit`]).

use super::iterate::{Iterate, Primal};
use super::kkt::{Kkt, Step};
use super::layout::{barrier_row, StageLayout, NR, NRF};
use super::qp::QpLinearization;
use super::rows::{RowStep, SecondOrder};
use super::stage::{self, StageJacobians, StageRows, StageValues};
use crate::math::gemm::Simd;
use crate::model::barrier::BODIES;
use crate::model::coupling::NPHI;
use crate::model::problem::{InvalidInput, Problem, Reason, Trajectory, HORIZON, MAX_OBSTACLES};
use crate::model::team::{LEGS, NU, NX, ROBOTS};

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
        self.outcome().as_str()
    }

    /// The status without its details.
    pub fn outcome(&self) -> Outcome {
        match self {
            Status::Converged => Outcome::Converged,
            Status::Relaxed => Outcome::Relaxed,
            Status::MaxIterations => Outcome::MaxIterations,
            Status::TimeBudget => Outcome::TimeBudget,
            Status::NumericalFailure => Outcome::NumericalFailure,
            Status::InvalidInput(_) => Outcome::InvalidInput,
        }
    }
}

/// A [`Status`] without the refused field's name: what the link carries (the name is a `&'static str`
/// of the sender's) and what a host decides on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Outcome {
    Converged,
    Relaxed,
    MaxIterations,
    TimeBudget,
    NumericalFailure,
    InvalidInput,
}

impl Outcome {
    /// The result-file spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Converged => "converged",
            Outcome::Relaxed => "relaxed",
            Outcome::MaxIterations => "max_iterations",
            Outcome::TimeBudget => "time_budget",
            Outcome::NumericalFailure => "numerical_failure",
            Outcome::InvalidInput => "invalid_input",
        }
    }

    /// Whether the solve left no plan to trust (a numerical failure, a refused problem): its forces are
    /// not to be applied and the next solve starts cold.
    pub fn failed(self) -> bool {
        matches!(self, Outcome::NumericalFailure | Outcome::InvalidInput)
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

/// How a closed-loop solve (from [`Start::Shifted`]) is run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    /// Iterate to the tolerance or the cap, every solve (the paper's setting).
    #[default]
    Converged,
    /// Real-time iteration: a shifted solve takes `steps` predictor–corrector steps (1: acados' SQP-RTI
    /// takes one SQP step) from the shifted primal and dual iterate, so the barrier target and the
    /// linearization carry on from tick to tick instead of restarting; fewer than `steps` if it converges
    /// first (and none with `steps` 0: the shifted plan as it is, measured). Cold and [`Start::Previous`]
    /// solves still iterate to the cap: the first tick starts from a converged plan.
    RealTimeIteration { steps: usize },
}

/// Solver options.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Options {
    /// Iteration cap (the paper caps IPOPT at 10).
    pub max_iter: usize,
    /// How closed-loop solves iterate.
    pub mode: Mode,
    /// Convergence tolerance on the scaled KKT conditions.
    pub tol: f64,
    /// L1 penalty on barrier relaxation, in cost units per metre of `ψ₂`. Above every barrier row's
    /// multiplier, the penalty is exact: a feasible problem's solution has no relaxation. Active barrier
    /// rows of this problem carry multipliers up to about 1e9; far larger penalties only make the relaxed
    /// rows' multipliers dominate the KKT system's rounding.
    pub relax_penalty: f64,
    /// Relaxation (m of `ψ₂`) below which a row counts as met.
    pub relax_report: f64,
    /// Which path the factorization's dense products take: by default the fastest this CPU runs;
    /// [`Simd::Portable`] gives the firmware's arithmetic bit for bit (see [`crate::math::gemm`]).
    pub simd: Simd,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_iter: 10,
            mode: Mode::Converged,
            tol: 1e-8,
            relax_penalty: 1e10,
            relax_report: 1e-7,
            simd: Simd::detect(),
        }
    }
}

impl Options {
    /// Every field zero (no iterations): [`Nmpc::BLANK`]'s.
    pub const BLANK: Options = Options {
        max_iter: 0,
        mode: Mode::Converged,
        tol: 0.0,
        relax_penalty: 0.0,
        relax_report: 0.0,
        simd: Simd::Portable,
    };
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

/// The solver and its whole workspace. Create it once (it is large: keep it in a `static` or on the heap
/// of the host) and call [`Nmpc::solve`] every cycle.
pub struct Nmpc {
    pub options: Options,
    /// Called once per iteration with the KKT measures (no allocation, no I/O in the core itself).
    pub trace: Option<fn(&IterationLog)>,
    pub(super) last_alpha: (f64, f64),
    pub(super) it: Iterate,
    pub(super) trial: Primal,
    pub(super) layouts: [StageLayout; N],
    pub(super) vals: [StageValues; N],
    pub(super) rows: [StageRows; N],
    pub(super) trial_vals: [StageValues; N],
    /// Row values at the trial point (the line search needs no gradients).
    pub(super) trial_g: [[f64; NR]; N],
    pub(super) jac: StageJacobians,
    pub(super) kkt: Kkt,
    pub(super) step: Step,
    pub(super) rstep: RowStep,
    pub(super) aff: SecondOrder,
    pub(super) gx: [[f64; NX]; N + 1],
    pub(super) gu: [[f64; NU]; N],
    pub(super) sigma: [[f64; NR]; N],
    pub(super) w: [[f64; NR]; N],
    pub(super) defect: [[f64; NX]; N],
    pub(super) coupling: [[f64; NPHI]; N],
    /// Contacts of the stored solution, for the warm start's gait-switch handling.
    pub(super) prev_contact: [[[bool; LEGS]; ROBOTS]; N],
    pub(super) has_solution: bool,
    pub(super) obj_scale: f64,
    /// L1 relaxation penalty in scaled units.
    pub(super) penalty: f64,
    /// Weight of the residuals in the merit function (kept above the multipliers).
    pub(super) merit_nu: f64,
    /// Primal infeasibility at the last KKT check.
    pub(super) last_primal: f64,
}

/// Bytes of the whole solver workspace.
pub const WORKSPACE_BYTES: usize = core::mem::size_of::<Nmpc>();

impl Default for Nmpc {
    fn default() -> Self {
        Self::new(Options::default())
    }
}

impl Nmpc {
    /// The solver with every byte zero, options included (no iterations allowed: set
    /// [`Nmpc::options`] before the first solve, which starts cold). A `static` of it lands in `.bss`, so
    /// a firmware keeps the 512 KB workspace without a copy in flash or a temporary on its stack, as a
    /// value returned by [`Nmpc::new`] and written into place would need.
    pub const BLANK: Nmpc = Nmpc {
        options: Options::BLANK,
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
        obj_scale: 0.0,
        penalty: 0.0,
        merit_nu: 0.0,
        last_primal: 0.0,
    };

    pub const fn new(options: Options) -> Self {
        Nmpc {
            options,
            obj_scale: 1.0,
            penalty: 1.0,
            last_primal: f64::INFINITY,
            ..Nmpc::BLANK
        }
    }

    /// The current plan (after a solve: its result).
    pub fn trajectory(&self) -> Trajectory {
        Trajectory {
            x: self.it.primal.x,
            u: self.it.primal.u,
        }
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

        let mut opts = self.options;
        if let (Mode::RealTimeIteration { steps }, false, Start::Shifted) = (opts.mode, cold, start) {
            opts.max_iter = opts.max_iter.min(steps);
        }
        let mut status = Status::MaxIterations;
        let mut kkt_res = f64::INFINITY;
        for iter in 0..=opts.max_iter {
            self.evaluate(problem, lin);
            let (primal, dual, compl) = match self.linearize_and_factor(problem, lin, iter < opts.max_iter) {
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
        // Every exit above follows the evaluation of the iterate it returns: its values and rows are current.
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

        let alpha = self.line_search(problem, target, amax, lin);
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
}

fn cube(v: f64) -> f64 {
    v * v * v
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
