//! tandem's QP mode (`Nmpc::solve_qp`) against Clarabel on the same QP, which this file builds on its own
//! from the linearization (`QpLinearization`) and the problem data, without tandem's KKT code.
//!
//! The QP in `w = [x₀, u₀, …, u₇, x₈]` (596 variables):
//!
//! * objective `½ wᵀPw + qᵀw` with `P = 2W`, `W = diag(Q, R, …, Q, R, P_N)`, `q = −2 W w_ref`:
//!   FORMULATION.md's cost without its constant `w_refᵀ W w_ref`, which is added back to Clarabel's
//!   objective;
//! * equalities: `x₀ = x_measured`; `x_{k+1} = f̄_k + A_k (x_k − x̄_k) + B_k (u_k − ū_k)`;
//!   `c̄_k + Cx_k (x_k − x̄_k) + Cu_k (u_k − ū_k) = 0`; every swing-foot force component `= 0`;
//! * inequalities: the four pyramid faces and `fz ≤ fz_max` of every stance foot (written out from `μ` and
//!   `fz_max`), and every barrier row `g + ga·(x_k − x̄_k)[planar] + gb·(x_{k+1} − x̄_{k+1})[planar] ≥ 0`
//!   as hard constraints. tandem softens the barrier rows with an exact L1 penalty, which does not change the
//!   solution of a feasible QP.
//!
//! `qp_mode_matches_clarabel`: on `standstill.json` and `COUNT` random instances (`make_instances.py --seed
//! SEED`), at two linearization points: (a) the cold-start guess (states at `x0`, the team's weight shared
//! equally by each stage's stance feet, all else 0); (b) tandem's converged NLP solution moved by a
//! fixed-seed pseudo-random offset. Each QP is solved by tandem's QP mode (default options, 100 iterations
//! at most, cold start) and by Clarabel (tight tolerances). Asserted, per QP:
//!
//! 1. Clarabel says `Solved`. It must not find the hard QP infeasible: that is the only case in which
//!    tandem's `Relaxed` would be acceptable, so here tandem must say `Converged`.
//! 2. The QP objective built here equals `evaluate_cost` at Clarabel's solution (to 1e-9), which checks `P`,
//!    `q` and the constant.
//! 3. Both solutions satisfy this file's QP to `FEAS_TOL` (own units; barrier rows in tandem's scaled
//!    units, `ψ₂ / Ts`).
//! 4. Objectives: `|J_tandem − J_clarabel| ≤ OBJ_REL_TOL · J_clarabel`.
//! 5. Solutions in the cost's own metric: `Δᵀ W Δ ≤ OBJ_REL_TOL · J` with `Δ = w_tandem − w_clarabel`, and
//!    `Δᵀ W Δ ≤ (J_tandem − J_clarabel) + 1e-10 J`. The second is strong convexity: for a feasible `w` and
//!    the optimum `w°`, `J(w) − J(w°) ≥ ∇J(w°)ᵀΔ + ΔᵀWΔ` with `∇J(w°)ᵀΔ ≥ 0`.
//!    The slack is there because both solutions leave equality residuals of about 1e-13. Multiplied by
//!    the equality multipliers (up to about 1e8), that can make tandem's J come out about 1e-12 J *below*
//!    Clarabel's.
//! 6. Solutions entry by entry: `max_i |a_i − b_i| / max(1, |a_i|, |b_i|) ≤ ENTRY_TOL`. That is absolute
//!    below magnitude 1 (metres, radians, m/s, small forces) and relative above it (most forces, N).
//!
//! `ENTRY_TOL` is 1e-2, not 1e-6. At its default `tol = 1e-8`, tandem stops once the dual residual is
//! below `100 · tol` *after objective scaling* (`obj_scale = 100 / max|∇J|`, about 1e-7 on these
//! instances). In force directions, where the only curvature is `2 r ≈ 40–100`, that allows errors of
//! 1e-3 N and more. Over standstill plus 86 random instances (seed 23 ×6; seeds 1, 2, 5, 99 ×20 each),
//! the objectives agreed to ≤ 1.1e-8 and `ΔᵀWΔ / J ≤ 3e-9`. The worst entry was 2.4e-3 (seed 99,
//! `random_000`, a 2.3 N GRF off by 5.6e-3 N); the worst state was off by 9e-5 and the worst input by
//! 6.7e-3 N. With seed 23 alone, the worst entry was 6.2e-6.
//!
//! `qp_at_nlp_solution_is_fixed_point`: linearized at tandem's converged NLP solution `w*`. A KKT point of
//! the NLP is a KKT point of this convex QP with the same multipliers, so both tandem's QP mode and Clarabel
//! must return `w*`. That is checked with checks 1–6 against each other and with checks 4–6 against `w*`.
//!
//! Needs `.venv` (`bash tools/setup-venv.sh`) for the random instances. Without it the test fails and says
//! so.

mod common;

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use common::{make_instances, standstill_path};
use tandem_core::math::max_or_nan;
use tandem_core::model::eval::evaluate_cost;
use tandem_core::model::problem::{Problem, Trajectory, HORIZON};
use tandem_core::model::team::{grf_offset, LEGS, NU, NX, ROBOTS};
use tandem_core::nmpc::layout::{barrier_row, NRF};
use tandem_core::nmpc::qp::QpLinearization;
use tandem_core::nmpc::stage::planar_indices;
use tandem_core::nmpc::{Nmpc, Options, SolveInfo, Start, Status};
use tandem_mission::instance::load_problem;

const N: usize = HORIZON;
/// Variables per stage block `(x_k, u_k)`.
const NS: usize = NX + NU;
/// Decision variables: 596.
const NW: usize = N * NS + NX;
const SEED: u64 = 23;
const COUNT: usize = 6;
const MAX_ITER: usize = 100;
/// Objective agreement (relative), and the bound on the cost-metric distance `ΔᵀWΔ / J`.
const OBJ_REL_TOL: f64 = 1e-6;
/// Entry-wise agreement, `|a − b| / max(1, |a|, |b|)`; see the module docs for why 1e-2.
const ENTRY_TOL: f64 = 1e-2;
/// Constraint residuals of either solution in this file's QP.
const FEAS_TOL: f64 = 1e-7;

fn xi(k: usize, i: usize) -> usize {
    k * NS + i
}

fn ui(k: usize, j: usize) -> usize {
    k * NS + NX + j
}

fn to_w(t: &Trajectory) -> Vec<f64> {
    let mut w = vec![0.0; NW];
    for k in 0..=N {
        w[xi(k, 0)..xi(k, 0) + NX].copy_from_slice(&t.x[k]);
    }
    for k in 0..N {
        w[ui(k, 0)..ui(k, 0) + NU].copy_from_slice(&t.u[k]);
    }
    w
}

fn from_w(w: &[f64]) -> Trajectory {
    Trajectory {
        x: core::array::from_fn(|k| core::array::from_fn(|i| w[xi(k, i)])),
        u: core::array::from_fn(|k| core::array::from_fn(|j| w[ui(k, j)])),
    }
}

/// Name of entry `v` of `w`, for messages.
fn entry_name(v: usize) -> String {
    let (k, r) = (v / NS, v % NS);
    if r < NX {
        format!("x[{k}][{r}]")
    } else {
        format!("u[{k}][{}]", r - NX)
    }
}

/// `(max_v |a_v − b_v| / max(1, |a_v|, |b_v|), argmax)`.
fn scaled_diff(a: &[f64], b: &[f64]) -> (f64, usize) {
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(v, (x, y))| ((x - y).abs() / 1f64.max(x.abs()).max(y.abs()), v))
        .fold((0.0, 0), |m, d| if d.0 > m.0 { d } else { m })
}

/// The cold-start guess: every state at `x0`, the team's weight shared equally by the stance feet of each
/// stage, every other input 0.
fn cold_guess(problem: &Problem) -> Trajectory {
    let team = &problem.model.team;
    let weight = team.gravity * (2.0 * team.robot.mass + team.payload.mass);
    let mut u = [[0.0; NU]; N];
    for (k, uk) in u.iter_mut().enumerate() {
        let contact = &problem.stages[k].contact;
        let n = contact.iter().flatten().filter(|c| **c).count();
        for i in 0..ROBOTS {
            for leg in 0..LEGS {
                if contact[i][leg] {
                    uk[grf_offset(i, leg) + 2] = weight / n as f64;
                }
            }
        }
    }
    Trajectory {
        x: [problem.x0; N + 1],
        u,
    }
}

/// SplitMix64: a fixed-seed pseudo-random sequence in `[−1, 1)`.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// `t` moved by up to 1e-3 in every state (m, rad, m/s, rad/s) and up to 0.5 in every stance force and
/// interaction-wrench component (N, N m); swing forces stay 0.
fn perturbed(problem: &Problem, t: &Trajectory, seed: u64) -> Trajectory {
    let mut rng = Rng(seed);
    let mut p = t.clone();
    for x in p.x.iter_mut().flatten() {
        *x += 1e-3 * rng.next();
    }
    for (k, u) in p.u.iter_mut().enumerate() {
        for (j, v) in u.iter_mut().enumerate() {
            let d = 0.5 * rng.next();
            if !is_swing_force(problem, k, j) {
                *v += d;
            }
        }
    }
    p
}

/// Whether input `j` of stage `k` is a force component of a swing foot.
fn is_swing_force(problem: &Problem, k: usize, j: usize) -> bool {
    (0..ROBOTS).any(|i| {
        (0..LEGS).any(|leg| {
            let o = grf_offset(i, leg);
            (o..o + 3).contains(&j) && !problem.stages[k].contact[i][leg]
        })
    })
}

/// Rows `A w (+ s) = b` in triplets, equalities first.
#[derive(Default)]
struct RowBuilder {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl RowBuilder {
    fn row(&mut self, entries: impl IntoIterator<Item = (usize, f64)>, rhs: f64) {
        let r = self.b.len();
        for (j, v) in entries {
            if v != 0.0 {
                self.i.push(r);
                self.j.push(j);
                self.v.push(v);
            }
        }
        self.b.push(rhs);
    }
}

struct Qp {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    n_eq: usize,
    n_ineq: usize,
    /// `w_refᵀ W w_ref`: the cost is `½ wᵀPw + qᵀw + constant`.
    constant: f64,
}

/// The QP of `problem` frozen at `lin`, for Clarabel (`A w + s = b`, `s` in the zero cone for the first
/// `n_eq` rows, in the nonnegative orthant for the rest).
fn build_qp(problem: &Problem, lin: &QpLinearization) -> Qp {
    let m = &problem.model;
    let wts = &m.weights;
    let r = wts.r_diag();
    let (mut diag, mut q, mut constant) = (vec![0.0; NW], vec![0.0; NW], 0.0);
    for k in 0..=N {
        let factor = if k == N { wts.terminal_factor } else { 1.0 };
        for i in 0..NX {
            let w = factor * wts.q[i % 12];
            let xr = problem.xref[k][i];
            diag[xi(k, i)] = 2.0 * w;
            q[xi(k, i)] = -2.0 * w * xr;
            constant += w * xr * xr;
        }
    }
    for k in 0..N {
        for j in 0..NU {
            diag[ui(k, j)] = 2.0 * r[j];
        }
    }
    let p = CscMatrix::new_from_triplets(NW, NW, (0..NW).collect(), (0..NW).collect(), diag);

    let mut rows = RowBuilder::default();
    // x₀ = x_measured.
    for i in 0..NX {
        rows.row([(xi(0, i), 1.0)], problem.x0[i]);
    }
    for k in 0..N {
        let (xb, ub) = (&lin.point.x[k], &lin.point.u[k]);
        let jac = &lin.stages[k];
        // x_{k+1} − A x_k − B u_k = f̄ − A x̄ − B ū.
        for i in 0..NX {
            let mut rhs = jac.values.f[i];
            let mut e = vec![(xi(k + 1, i), 1.0)];
            for c in 0..NX {
                rhs -= jac.a[i][c] * xb[c];
                e.push((xi(k, c), -jac.a[i][c]));
            }
            for c in 0..NU {
                rhs -= jac.b[i][c] * ub[c];
                e.push((ui(k, c), -jac.b[i][c]));
            }
            rows.row(e, rhs);
        }
        // Cx x_k + Cu u_k = −c̄ + Cx x̄ + Cu ū.
        for i in 0..jac.values.c.len() {
            let mut rhs = -jac.values.c[i];
            let mut e = Vec::new();
            for c in 0..NX {
                rhs += jac.cx[i][c] * xb[c];
                e.push((xi(k, c), jac.cx[i][c]));
            }
            for c in 0..NU {
                rhs += jac.cu[i][c] * ub[c];
                e.push((ui(k, c), jac.cu[i][c]));
            }
            rows.row(e, rhs);
        }
        // Swing feet carry no force.
        for i in 0..ROBOTS {
            for leg in 0..LEGS {
                if !problem.stages[k].contact[i][leg] {
                    for c in 0..3 {
                        rows.row([(ui(k, grf_offset(i, leg) + c), 1.0)], 0.0);
                    }
                }
            }
        }
    }
    let n_eq = rows.b.len();
    // Inequalities g(w) = a·w + g₀ ≥ 0 as (−a)·w + s = g₀, s ≥ 0.
    let (mu, fz_max) = (m.friction.mu, m.friction.fz_max);
    for k in 0..N {
        for i in 0..ROBOTS {
            for leg in 0..LEGS {
                if !problem.stages[k].contact[i][leg] {
                    continue;
                }
                let o = grf_offset(i, leg);
                let (fx, fy, fz) = (ui(k, o), ui(k, o + 1), ui(k, o + 2));
                // μ fz ∓ fx ≥ 0, μ fz ∓ fy ≥ 0, fz_max − fz ≥ 0.
                for (f, sign) in [(fx, 1.0), (fx, -1.0), (fy, 1.0), (fy, -1.0)] {
                    rows.row([(fz, -mu), (f, sign)], 0.0);
                }
                rows.row([(fz, 1.0)], fz_max);
            }
        }
        let frozen = &lin.rows[k];
        let (x0, x1) = (&lin.point.x[k], &lin.point.x[k + 1]);
        for body in 0..3 {
            let idx = planar_indices(body);
            for l in 0..problem.obstacles.len() {
                let slot = barrier_row(body, l);
                let (ga, gb) = (&frozen.ga[slot - NRF], &frozen.gb[slot - NRF]);
                // g + ga·(x_k − x̄_k) + gb·(x_{k+1} − x̄_{k+1}) ≥ 0.
                let mut g0 = frozen.g[slot];
                let mut e = Vec::new();
                for c in 0..4 {
                    g0 -= ga[c] * x0[idx[c]] + gb[c] * x1[idx[c]];
                    e.push((xi(k, idx[c]), -ga[c]));
                    e.push((xi(k + 1, idx[c]), -gb[c]));
                }
                rows.row(e, g0);
            }
        }
    }
    let n_ineq = rows.b.len() - n_eq;
    let a = CscMatrix::new_from_triplets(rows.b.len(), NW, rows.i, rows.j, rows.v);
    Qp {
        p,
        q,
        a,
        b: rows.b,
        n_eq,
        n_ineq,
        constant,
    }
}

impl Qp {
    /// `½ wᵀPw + qᵀw + constant`.
    fn objective(&self, w: &[f64]) -> f64 {
        let mut j = self.constant;
        for c in 0..NW {
            for idx in self.p.colptr[c]..self.p.colptr[c + 1] {
                let r = self.p.rowval[idx];
                let v = self.p.nzval[idx] * w[r] * w[c];
                j += if r == c { 0.5 * v } else { v };
            }
            j += self.q[c] * w[c];
        }
        j
    }

    /// `(max |equality residual|, max inequality violation)` of `w`.
    fn residuals(&self, w: &[f64]) -> (f64, f64) {
        let mut s = self.b.clone();
        for c in 0..NW {
            for idx in self.a.colptr[c]..self.a.colptr[c + 1] {
                s[self.a.rowval[idx]] -= self.a.nzval[idx] * w[c];
            }
        }
        let eq = s[..self.n_eq].iter().fold(0.0, |m, v| max_or_nan(m, v.abs()));
        let ineq = s[self.n_eq..].iter().fold(0.0, |m, v| max_or_nan(m, -v));
        (eq, ineq)
    }
}

struct ClarabelResult {
    status: SolverStatus,
    w: Vec<f64>,
    /// Clarabel's objective plus the constant: FORMULATION.md's `J`.
    cost: f64,
    iterations: u32,
    seconds: f64,
}

/// Clarabel with tolerances well below the agreement asked of tandem: its defaults (1e-8 relative gap) leave
/// GRFs off by up to 1.5e-2 N on these QPs, whose objective is ~1e7.
fn clarabel(qp: &Qp) -> ClarabelResult {
    let settings = DefaultSettings {
        verbose: false,
        max_iter: 200,
        tol_gap_abs: 1e-14,
        tol_gap_rel: 1e-14,
        tol_feas: 1e-12,
        tol_ktratio: 1e-10,
        ..DefaultSettings::default()
    };
    let cones = [
        SupportedConeT::ZeroConeT(qp.n_eq),
        SupportedConeT::NonnegativeConeT(qp.n_ineq),
    ];
    let mut solver =
        DefaultSolver::new(&qp.p, &qp.q, &qp.a, &qp.b, &cones, settings).expect("Clarabel setup");
    solver.solve();
    let s = &solver.solution;
    ClarabelResult {
        status: s.status,
        w: s.x.clone(),
        cost: s.obj_val + qp.constant,
        iterations: s.iterations,
        seconds: s.solve_time,
    }
}

fn solver() -> Box<Nmpc> {
    Box::new(Nmpc::new(Options {
        max_iter: MAX_ITER,
        ..Options::default()
    }))
}

/// tandem's NLP solution of `problem` (cold start), which must have converged.
fn nlp_solution(problem: &Problem, label: &str) -> Trajectory {
    let mut nmpc = solver();
    let info = nmpc.solve(problem, Start::Cold);
    assert_eq!(info.status, Status::Converged, "{label}: NLP solve {info:?}");
    nmpc.trajectory()
}

/// One QP, solved by both.
struct Outcome {
    qp: Qp,
    tandem: SolveInfo,
    tandem_w: Vec<f64>,
    tandem_cost: f64,
    tandem_seconds: f64,
    clarabel: ClarabelResult,
}

fn solve_both(problem: &Problem, point: &Trajectory) -> Outcome {
    let mut lin = Box::new(QpLinearization::ZERO);
    lin.linearize(problem, point);
    let qp = build_qp(problem, &lin);
    let mut nmpc = solver();
    let t0 = Instant::now();
    let tandem = nmpc.solve_qp(problem, &lin, Start::Cold);
    let tandem_seconds = t0.elapsed().as_secs_f64();
    let traj = nmpc.trajectory();
    Outcome {
        tandem,
        tandem_w: to_w(&traj),
        tandem_cost: evaluate_cost(problem, &traj).total(),
        tandem_seconds,
        clarabel: clarabel(&qp),
        qp,
    }
}

/// How far apart two solutions are.
struct Agreement {
    /// `|J_a − J_b| / J_b`.
    objective: f64,
    /// `ΔᵀWΔ / J_b`.
    cost_metric: f64,
    /// `max |Δ| / max(1, |a|, |b|)` and where.
    entry: f64,
    at: usize,
    /// `max |Δ|` over states and over inputs (N, N m).
    states: f64,
    inputs: f64,
}

impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ΔJ/J {:.1e}, ΔᵀWΔ/J {:.1e}, entry {:.1e} at {}, max|Δx| {:.1e}, max|Δu| {:.1e}",
            self.objective,
            self.cost_metric,
            self.entry,
            entry_name(self.at),
            self.states,
            self.inputs
        )
    }
}

/// Asserts checks 4–6 of the module docs for `a` (cost `ja`) against the reference `b` (cost `jb`); with
/// `b_optimal`, also the strong-convexity bound.
fn check_close(
    label: &str,
    qp: &Qp,
    (a, ja): (&[f64], f64),
    (b, jb): (&[f64], f64),
    b_optimal: bool,
) -> Agreement {
    let objective = (ja - jb).abs() / jb.abs().max(1.0);
    assert!(
        objective <= OBJ_REL_TOL,
        "{label}: J = {ja} vs {jb} (relative {objective:e})"
    );
    let (mut wdist, mut states, mut inputs) = (0.0, 0.0_f64, 0.0_f64);
    for v in 0..NW {
        let d = a[v] - b[v];
        // `P` is diagonal (one entry per column, in order): W = P / 2.
        wdist += 0.5 * qp.p.nzval[v] * d * d;
        if v % NS < NX {
            states = states.max(d.abs());
        } else {
            inputs = inputs.max(d.abs());
        }
    }
    let cost_metric = wdist / jb.abs().max(1.0);
    assert!(cost_metric <= OBJ_REL_TOL, "{label}: ΔᵀWΔ / J = {cost_metric:e}");
    if b_optimal {
        assert!(
            wdist <= (ja - jb) + 1e-10 * jb.abs().max(1.0),
            "{label}: ΔᵀWΔ = {wdist:e} exceeds the cost gap {:e}: the reference is not the optimum",
            ja - jb
        );
    }
    let (entry, at) = scaled_diff(a, b);
    assert!(
        entry <= ENTRY_TOL,
        "{label}: solutions differ by {entry:e} at {}: {} vs {}",
        entry_name(at),
        a[at],
        b[at]
    );
    Agreement {
        objective,
        cost_metric,
        entry,
        at,
        states,
        inputs,
    }
}

/// Checks 1–6 of the module docs on one QP.
fn check_agreement(label: &str, problem: &Problem, o: &Outcome) -> Agreement {
    let c = &o.clarabel;
    assert!(
        !matches!(
            c.status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        ),
        "{label}: Clarabel finds the hard QP infeasible (tandem: {:?})",
        o.tandem.status
    );
    assert_eq!(c.status, SolverStatus::Solved, "{label}: Clarabel status");
    assert_eq!(
        o.tandem.status,
        Status::Converged,
        "{label}: tandem QP mode {:?}",
        o.tandem
    );
    let own = o.qp.objective(&c.w);
    let eval = evaluate_cost(problem, &from_w(&c.w)).total();
    let scale = eval.abs().max(1.0);
    assert!(
        (own - eval).abs() <= 1e-9 * scale && (c.cost - eval).abs() <= 1e-9 * scale,
        "{label}: QP objective {own} / Clarabel's {} vs evaluate_cost {eval}",
        c.cost
    );
    for (who, w) in [("tandem", &o.tandem_w), ("Clarabel", &c.w)] {
        let (eq, ineq) = o.qp.residuals(w);
        assert!(
            eq <= FEAS_TOL && ineq <= FEAS_TOL,
            "{label}: {who}'s solution violates the QP: equalities {eq:e}, inequalities {ineq:e}"
        );
    }
    check_close(label, &o.qp, (&o.tandem_w, o.tandem_cost), (&c.w, c.cost), true)
}

fn log(label: &str, o: &Outcome, a: &Agreement) {
    println!(
        "{label:<26} tandem {:>2} it {:>6.2} ms | Clarabel {:>2} it {:>6.2} ms | J {:.6e} | {a}",
        o.tandem.iterations,
        1e3 * o.tandem_seconds,
        o.clarabel.iterations,
        1e3 * o.clarabel.seconds,
        o.clarabel.cost,
    );
}

/// `standstill.json` and the random instances, labelled. The temp dir must outlive their use.
fn instances() -> (tempfile::TempDir, Vec<(String, Problem)>) {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut paths = vec![standstill_path()];
    paths.extend(make_instances(dir.path(), SEED, COUNT));
    let problems = paths
        .iter()
        .map(|p| {
            let label = p.file_stem().unwrap().to_string_lossy().into_owned();
            let problem = load_problem(p).unwrap_or_else(|e| panic!("cannot load {}: {e:#}", p.display()));
            (label, problem)
        })
        .collect();
    (dir, problems)
}

#[test]
fn qp_mode_matches_clarabel() {
    let (_dir, problems) = instances();
    for (i, (name, problem)) in problems.iter().enumerate() {
        let star = nlp_solution(problem, name);
        let points = [
            ("cold guess", cold_guess(problem)),
            ("perturbed w*", perturbed(problem, &star, 1000 + i as u64)),
        ];
        for (what, point) in points {
            let label = format!("{name} / {what}");
            let o = solve_both(problem, &point);
            let a = check_agreement(&label, problem, &o);
            log(&label, &o, &a);
        }
    }
}

#[test]
fn qp_at_nlp_solution_is_fixed_point() {
    let (_dir, problems) = instances();
    for (name, problem) in &problems {
        let star = nlp_solution(problem, name);
        let ws = to_w(&star);
        let j_star = evaluate_cost(problem, &star).total();
        let label = format!("{name} / at w*");
        let o = solve_both(problem, &star);
        let a = check_agreement(&label, problem, &o);
        log(&label, &o, &a);
        let sols = [
            ("tandem QP", &o.tandem_w, o.tandem_cost),
            ("Clarabel", &o.clarabel.w, o.clarabel.cost),
        ];
        for (who, w, j) in sols {
            let a = check_close(
                &format!("{label}, {who} vs w*"),
                &o.qp,
                (w, j),
                (&ws, j_star),
                false,
            );
            println!("{:<26} {who:<9} vs w*: {a}", "");
        }
    }
}
