//! Properties of the NMPC that hold whatever the instance:
//!
//! - the order of the obstacles does not matter (same cost to 1e-9 relative, same plan to 1e-7);
//! - identical input gives bit-identical output (fresh solvers, and one solver used twice);
//! - a start that violates safety comes back `Relaxed`, naming exactly the barrier rows it relaxed, with
//!   every other constraint met; a feasible start near obstacles comes back `Converged`, unrelaxed;
//! - corrupted input is refused as `InvalidInput` naming the field, before any iteration, in the core
//!   (`Problem` fields set directly), in the host's instance parser and through `tandem-sim solve`.
//!
//! The random instances come from `tools/make_instances.py` (needs `.venv`: `bash tools/setup-venv.sh`);
//! everything else is built here from the shipped `standstill.json`.

mod common;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use common::{make_instances, max_abs_diff, solver, standstill, standstill_path, tandem_sim_exe};
use proptest::prelude::*;
use proptest::test_runner::Config;
use serde_json::{json, Value};
use tandem_core::math::max_or_nan;
use tandem_core::model::barrier::{psi2, BODIES};
use tandem_core::model::eval::evaluate;
use tandem_core::model::problem::{InvalidInput, Problem, Reason, Trajectory, HORIZON, MAX_OBSTACLES};
use tandem_core::model::team::{grf_offset, state_offset, LEGS, NU, NX, ROBOTS};
use tandem_core::nmpc::{Nmpc, Options, Relaxation, SolveInfo, Start, Status};
use tandem_mission::instance::{load_problem, parse_json, InstanceFile};

/// Iteration cap of every solve here (enough to converge; what does not converge fails).
const MAX_ITER: usize = 100;
/// Obstacle order invariance: cost (relative) and plan (absolute) agreement.
const ORDER_COST_REL: f64 = 1e-9;
const ORDER_PLAN_ABS: f64 = 1e-7;
/// Constraints that must hold exactly even when barrier rows are relaxed (own units).
const HARD_TOL: f64 = 1e-6;

fn proptest_config(cases: u32) -> Config {
    Config {
        cases,
        // The inputs are printed on failure; no regression files in the source tree.
        failure_persistence: None,
        ..Config::default()
    }
}

fn with_obstacles(problem: &Problem, obstacles: &[[f64; 2]]) -> Problem {
    let mut p = problem.clone();
    p.obstacles.clear();
    for o in obstacles {
        p.obstacles.push(*o).expect("at most MAX_OBSTACLES obstacles");
    }
    p
}

fn body_xy(problem: &Problem, body: usize) -> [f64; 2] {
    let o = state_offset(body);
    [problem.x0[o], problem.x0[o + 1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// An obstacle `d_thr + clearance` from `body`'s start, in direction `angle` (rad, world frame).
fn near(problem: &Problem, body: usize, angle: f64, clearance: f64) -> [f64; 2] {
    let p = body_xy(problem, body);
    let r = problem.model.cbf.d_thr + clearance;
    [p[0] + r * angle.cos(), p[1] + r * angle.sin()]
}

/// Smallest clearance `‖p − o‖ − d_thr` of any body's start from any obstacle.
fn min_clearance(problem: &Problem) -> f64 {
    let d = problem.model.cbf.d_thr;
    (0..BODIES)
        .flat_map(|b| problem.obstacles.iter().map(move |o| (b, *o)))
        .map(|(b, o)| dist(body_xy(problem, b), o) - d)
        .fold(f64::INFINITY, f64::min)
}

/// `standstill.json` with two more obstacles ahead of robot 1, a few centimetres outside its margin,
/// so that barrier rows are active at the solution (the team is at rest, the reference moves along +x).
fn standstill_near() -> Problem {
    let base = standstill();
    let mut obstacles: Vec<[f64; 2]> = base.obstacles.to_vec();
    obstacles.push(near(&base, 0, 0.35, 0.04));
    obstacles.push(near(&base, 0, -0.5, 0.06));
    let p = with_obstacles(&base, &obstacles);
    assert!(
        min_clearance(&p) > 0.03,
        "standstill_near starts outside every margin"
    );
    p
}

struct Solved {
    info: SolveInfo,
    traj: Trajectory,
    relaxations: Vec<Relaxation>,
}

fn solve_cold(problem: &Problem) -> Solved {
    let mut nmpc = solver(MAX_ITER);
    let info = nmpc.solve(problem, Start::Cold);
    Solved {
        traj: nmpc.trajectory(),
        relaxations: nmpc.relaxations(problem).collect(),
        info,
    }
}

// ---------------------------------------------------------------------------------------------------
// Obstacle order invariance
// ---------------------------------------------------------------------------------------------------

/// Solves `problem` with its obstacles in the order `perm` and compares with `base` (the solve in file
/// order): relaxations map back to the same rows, cost and plan agree.
fn check_permutation(name: &str, problem: &Problem, base: &Solved, perm: &[usize]) -> Result<(), String> {
    let obstacles: Vec<[f64; 2]> = perm.iter().map(|&j| problem.obstacles[j]).collect();
    let permuted = with_obstacles(problem, &obstacles);
    let s = solve_cold(&permuted);
    let mut problems = Vec::new();
    if s.info.status != base.info.status {
        problems.push(format!(
            "status {:?}, in file order {:?}",
            s.info.status, base.info.status
        ));
    }
    let rel = (s.info.cost - base.info.cost).abs() / base.info.cost.abs();
    if rel > ORDER_COST_REL {
        problems.push(format!(
            "cost {} vs {} in file order (relative {rel:.2e})",
            s.info.cost, base.info.cost
        ));
    }
    let dx = max_abs_diff(&s.traj.x, &base.traj.x);
    let du = max_abs_diff(&s.traj.u, &base.traj.u);
    if dx > ORDER_PLAN_ABS || du > ORDER_PLAN_ABS {
        problems.push(format!("plan differs: max|dx| {dx:.2e}, max|du| {du:.2e}"));
    }
    // Relaxed rows, obstacle indices mapped back to file order.
    let rows = |r: &[Relaxation], map: &dyn Fn(usize) -> usize| -> BTreeSet<(usize, usize, usize)> {
        r.iter().map(|r| (r.stage, r.body, map(r.obstacle))).collect()
    };
    if rows(&s.relaxations, &|l| perm[l]) != rows(&base.relaxations, &|l| l) {
        problems.push("different relaxed rows".into());
    }
    println!(
        "{name} perm {perm:?}: {:?} it {} (file order {}), rel dJ {rel:.1e}, max|dx| {dx:.1e}, max|du| {du:.1e}",
        s.info.status, s.info.iterations, base.info.iterations
    );
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{name}, obstacle order {perm:?}: {}",
            problems.join("; ")
        ))
    }
}

proptest! {
    #![proptest_config(proptest_config(8))]

    /// Any order of the eight obstacles of `standstill_near` (two of them active at the solution).
    #[test]
    fn obstacle_order_does_not_matter(perm in Just((0..8).collect::<Vec<usize>>()).prop_shuffle()) {
        let problem = standstill_near();
        let base = solve_cold(&problem);
        prop_assert_eq!(base.info.status, Status::Converged);
        check_permutation("standstill_near", &problem, &base, &perm).map_err(TestCaseError::fail)?;
    }
}

/// Reversed and rotated obstacle lists of random instances (one to three active obstacles each).
#[test]
fn obstacle_order_does_not_matter_on_random_instances() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut failures = Vec::new();
    for path in make_instances(dir.path(), 7, 4) {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let problem = load_problem(&path).unwrap();
        let base = solve_cold(&problem);
        assert_eq!(base.info.status, Status::Converged, "{name} in file order");
        let n = problem.obstacles.len();
        let reversed: Vec<usize> = (0..n).rev().collect();
        let rotated: Vec<usize> = (0..n).map(|i| (i + 2) % n).collect();
        for perm in [reversed, rotated] {
            if let Err(e) = check_permutation(&name, &problem, &base, &perm) {
                failures.push(e);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

// ---------------------------------------------------------------------------------------------------
// Determinism
// ---------------------------------------------------------------------------------------------------

/// Instances for the determinism checks: active rows, a relaxed one, and a gait switch.
fn determinism_instances() -> Vec<(&'static str, Problem)> {
    let mut switch = standstill_near();
    for k in 4..HORIZON {
        // Both robots change to the other diagonal pair (FR+RL) at stage 4, on the same footholds.
        switch.stages[k].contact = [[true, false, false, true]; ROBOTS];
    }
    vec![
        ("standstill_near", standstill_near()),
        ("payload_inside_margin", payload_inside_margin().0),
        ("gait_switch", switch),
    ]
}

fn assert_same(what: &str, a: &(SolveInfo, Trajectory), b: &(SolveInfo, Trajectory)) {
    assert!(
        a.1 == b.1,
        "{what}: plans differ (max|dx| {:.1e}, max|du| {:.1e})",
        max_abs_diff(&a.1.x, &b.1.x),
        max_abs_diff(&a.1.u, &b.1.u)
    );
    assert_eq!(a.0, b.0, "{what}: solve infos differ");
}

fn run(nmpc: &mut Nmpc, problem: &Problem, start: Start) -> (SolveInfo, Trajectory) {
    let info = nmpc.solve(problem, start);
    (info, nmpc.trajectory())
}

#[test]
fn identical_input_gives_bit_identical_output() {
    for (name, problem) in determinism_instances() {
        let next = problem.shifted(&problem.x0);
        // Two fresh solvers, cold.
        let (mut a, mut b) = (solver(MAX_ITER), solver(MAX_ITER));
        let cold_a = run(&mut a, &problem, Start::Cold);
        let cold_b = run(&mut b, &problem, Start::Cold);
        assert_same(&format!("{name}: two fresh solvers, cold"), &cold_a, &cold_b);
        // The same solver again (it now holds a solution), cold.
        let again = run(&mut a, &problem, Start::Cold);
        assert_same(&format!("{name}: one solver twice, cold"), &cold_a, &again);
        // Warm: cold then shifted, twice on one solver and once on a fresh one.
        let shifted_a = run(&mut a, &next, Start::Shifted);
        run(&mut a, &problem, Start::Cold);
        let shifted_a2 = run(&mut a, &next, Start::Shifted);
        run(&mut b, &problem, Start::Cold);
        let shifted_b = run(&mut b, &next, Start::Shifted);
        assert_same(
            &format!("{name}: one solver twice, shifted"),
            &shifted_a,
            &shifted_a2,
        );
        assert_same(&format!("{name}: two solvers, shifted"), &shifted_a, &shifted_b);
        // From a given trajectory: whatever the solver did before, set_trajectory + Previous is the same.
        let guess = cold_a.1.clone();
        let mut c = solver(MAX_ITER);
        c.set_trajectory(&next, &guess);
        let prev_c = run(&mut c, &next, Start::Previous);
        c.set_trajectory(&next, &guess);
        let prev_c2 = run(&mut c, &next, Start::Previous);
        a.set_trajectory(&next, &guess);
        let prev_a = run(&mut a, &next, Start::Previous);
        assert_same(
            &format!("{name}: one solver twice, set_trajectory + previous"),
            &prev_c,
            &prev_c2,
        );
        assert_same(
            &format!("{name}: after other solves, set_trajectory + previous"),
            &prev_c,
            &prev_a,
        );
        println!(
            "{name}: cold {:?} {} it, shifted {:?} {} it, previous {:?} {} it",
            cold_a.0.status,
            cold_a.0.iterations,
            shifted_a.0.status,
            shifted_a.0.iterations,
            prev_c.0.status,
            prev_c.0.iterations
        );
    }
}

// ---------------------------------------------------------------------------------------------------
// Infeasible starts are relaxed, feasible ones are not
// ---------------------------------------------------------------------------------------------------

/// Obstacles far from everything, around the one under test.
const FAR: [[f64; 2]; 3] = [[-6.0, -5.0], [7.0, -4.0], [5.0, 6.0]];

/// The payload 0.2 m inside the margin of obstacle 1 (0.3 m to its left) and the whole team moving into
/// it at 1.5 m/s (a rigid translation, so the coupling is consistent). Its stage-0 row cannot be met:
/// with `a = 0` it reads −0.0142 m, and making it up would need ~50 m/s² of lateral acceleration.
/// Returns the problem and the obstacle index.
fn payload_inside_margin() -> (Problem, usize) {
    let base = standstill();
    let mut p = with_obstacles(&base, &[FAR[0], [0.0, 0.3], FAR[1], FAR[2]]);
    for b in 0..BODIES {
        p.x0[state_offset(b) + 7] = 1.5;
    }
    (p, 1)
}

/// Robot 1 at rest 0.2 m from obstacle 2 straight ahead (0.3 m inside its margin), the payload 0.7 m and
/// robot 2 1.2 m from it. At rest `ψ₂,0 = 0.016 h + O(Ts² a)`: robot 1's row lacks 4.8 mm, which would
/// take ~17 m/s² away from the obstacle; the payload's and robot 2's rows hold at rest.
fn robot_inside_margin() -> (Problem, usize) {
    let base = standstill();
    (with_obstacles(&base, &[FAR[0], FAR[1], [0.7, 0.0], FAR[2]]), 2)
}

/// As [`robot_inside_margin`] with robot 1 0.2 m inside and friction μ = 0.2: the friction pyramids
/// allow at most 4 · 0.2 · 150 N / 35 kg ≈ 3.4 m/s² of horizontal team acceleration, far below the
/// ~11 m/s² the stage-0 row of robot 1 would need.
fn robot_inside_margin_low_friction() -> (Problem, usize) {
    let mut p = with_obstacles(&standstill(), &[[0.8, 0.0], FAR[0]]);
    p.model.friction.mu = 0.2;
    (p, 0)
}

/// Checks a relaxed solve: status, rows named correctly (each reported amount is `−ψ₂` of that stage,
/// body and obstacle in the plan; unreported rows hold), only `bodies` × `obstacle` relaxed and stage 0
/// of `must` among them, and every non-barrier constraint met.
fn check_relaxed(name: &str, problem: &Problem, obstacle: usize, must: usize, bodies: &[usize]) {
    let opts = Options::default();
    let s = solve_cold(problem);
    let eval = evaluate(problem, &s.traj);
    let v = eval.violations;
    let mut problems = Vec::new();
    println!(
        "{name}: {:?} after {} iterations, {} relaxed rows (largest {:.3e} m), violations {v:?}",
        s.info.status, s.info.iterations, s.info.relaxed_rows, s.info.max_relaxation
    );
    for r in &s.relaxations {
        println!(
            "  stage {} body {} obstacle {}: {:.4e} m",
            r.stage, r.body, r.obstacle, r.amount
        );
    }
    if s.info.status != Status::Relaxed {
        problems.push(format!("status {:?}, not Relaxed", s.info.status));
    }
    if s.traj.validate().is_err() {
        problems.push("the plan has NaN or infinite entries".into());
    }
    for (family, value) in [
        ("dynamics", v.dynamics),
        ("coupling", v.coupling),
        ("friction", v.friction),
        ("initial state", v.initial_state),
    ] {
        if value.is_nan() || value > HARD_TOL {
            problems.push(format!("{family} violated by {value:.3e}"));
        }
    }
    if s.relaxations.is_empty() {
        problems.push("no relaxed rows reported".into());
    }
    if s.info.relaxed_rows != s.relaxations.len() {
        problems.push(format!(
            "SolveInfo says {} relaxed rows, relaxations() lists {}",
            s.info.relaxed_rows,
            s.relaxations.len()
        ));
    }
    let largest = s.relaxations.iter().fold(0.0, |m, r| max_or_nan(m, r.amount));
    if s.info.max_relaxation != largest {
        problems.push(format!(
            "max_relaxation {} but largest listed {largest}",
            s.info.max_relaxation
        ));
    }
    if (v.barrier - largest).abs() > HARD_TOL {
        problems.push(format!(
            "barrier violation {:.3e} but largest relaxation {largest:.3e}",
            v.barrier
        ));
    }
    if !s
        .relaxations
        .iter()
        .any(|r| r.stage == 0 && r.body == must && r.obstacle == obstacle)
    {
        problems.push(format!(
            "stage 0, body {must}, obstacle {obstacle} is not among the relaxed rows"
        ));
    }
    for r in &s.relaxations {
        if r.obstacle != obstacle || !bodies.contains(&r.body) {
            problems.push(format!("unexpected relaxed row {r:?}"));
        }
    }
    // Each row by its name: relaxed rows miss by their amount, the others hold.
    let (m, ts) = (&problem.model, problem.model.team.ts);
    for k in 0..HORIZON {
        for b in 0..BODIES {
            for (l, o) in problem.obstacles.iter().enumerate() {
                let lack = -psi2(&m.cbf, ts, &s.traj.x[k], &s.traj.x[k + 1], b, *o);
                match s.relaxations.iter().find(|r| (r.stage, r.body, r.obstacle) == (k, b, l)) {
                    Some(r) if (r.amount - lack).abs() > HARD_TOL => problems.push(format!(
                        "row (stage {k}, body {b}, obstacle {l}) reported relaxed by {:.4e}, ψ₂ lacks {lack:.4e}",
                        r.amount
                    )),
                    None if lack > opts.relax_report + opts.tol => problems.push(format!(
                        "row (stage {k}, body {b}, obstacle {l}) misses by {lack:.3e} but is not reported"
                    )),
                    _ => {}
                }
            }
        }
    }
    assert!(problems.is_empty(), "{name}:\n  {}", problems.join("\n  "));
}

#[test]
fn payload_inside_margin_moving_in_is_relaxed() {
    let (p, l) = payload_inside_margin();
    // The robots (0.08 m outside the margin, closing at 0.77 m/s) may need relaxing too; the far
    // obstacles never.
    check_relaxed("payload inside margin, 1.5 m/s", &p, l, 2, &[0, 1, 2]);
}

#[test]
fn robot_inside_margin_at_rest_is_relaxed() {
    let (p, l) = robot_inside_margin();
    check_relaxed("robot 1 inside margin, at rest", &p, l, 0, &[0]);
}

#[test]
fn robot_inside_margin_with_low_friction_is_relaxed() {
    let (p, l) = robot_inside_margin_low_friction();
    check_relaxed("robot 1 inside margin, mu 0.2", &p, l, 0, &[0]);
}

proptest! {
    #![proptest_config(proptest_config(12))]

    /// The team at rest with one to three obstacles 1..10 cm outside the margin of a body: staying put
    /// meets every barrier row (`ψ₂ = 0.016 h > 0`), so the exact penalty must leave every row unrelaxed.
    #[test]
    fn feasible_start_near_obstacles_converges_unrelaxed(
        placed in prop::collection::vec((0..BODIES, -std::f64::consts::PI..std::f64::consts::PI, 0.01..0.1_f64), 1..4)
    ) {
        let base = standstill();
        let mut obstacles: Vec<[f64; 2]> = base.obstacles.to_vec();
        obstacles.extend(placed.iter().map(|&(b, angle, c)| near(&base, b, angle, c)));
        let problem = with_obstacles(&base, &obstacles);
        prop_assume!(min_clearance(&problem) >= 0.01 - 1e-12);
        let s = solve_cold(&problem);
        let v = evaluate(&problem, &s.traj).violations.max();
        prop_assert_eq!(s.info.status, Status::Converged, "{} iterations, relaxations {:?}", s.info.iterations, s.relaxations);
        prop_assert!(s.relaxations.is_empty(), "relaxed {:?}", s.relaxations);
        prop_assert!(v <= HARD_TOL, "violation {}", v);
    }
}

/// A candidate with a NaN scores NaN, never a pass: in the family the entry enters and in the largest
/// violation (`tandem-sim eval`'s `max_violation`). With `f64::max` folds a NaN residual scored as zero.
#[test]
fn a_nan_in_a_candidate_scores_nan_not_zero() {
    let problem = standstill();
    let still = Trajectory {
        x: [problem.x0; HORIZON + 1],
        u: [[0.0; NU]; HORIZON],
    };
    let base = evaluate(&problem, &still).violations;
    assert!(base.max().is_finite(), "{base:?}");
    // Which entry is NaN (stage, index into x or u), and the families it must make NaN.
    let fz = grf_offset(1, 2) + 2;
    for (name, in_x, stage, index, hit) in [
        ("x_0", true, 0, 0, &["initial state"][..]),
        ("x_3", true, 3, 1, &["dynamics", "barrier"][..]),
        ("u_2 fz", false, 2, fz, &["dynamics", "friction"][..]),
    ] {
        let mut t = still.clone();
        if in_x {
            t.x[stage][index] = f64::NAN;
        } else {
            t.u[stage][index] = f64::NAN;
        }
        let v = evaluate(&problem, &t).violations;
        for (family, value) in [
            ("dynamics", v.dynamics),
            ("coupling", v.coupling),
            ("friction", v.friction),
            ("barrier", v.barrier),
            ("initial state", v.initial_state),
        ] {
            if hit.contains(&family) {
                assert!(value.is_nan(), "NaN in {name}: {family} scored {value}");
            }
        }
        assert!(
            v.max().is_nan(),
            "NaN in {name}: largest violation {} ({v:?})",
            v.max()
        );
    }
}

// ---------------------------------------------------------------------------------------------------
// Corrupted input
// ---------------------------------------------------------------------------------------------------

/// One entry of a problem to corrupt.
#[derive(Clone, Copy, Debug)]
enum Entry {
    X0(usize),
    Xref(usize, usize),
    Foot(usize, usize, usize, usize),
    Obstacle(usize, usize),
    RobotMass,
    PayloadMass,
    Ts,
    Mu,
    FzMax,
}

impl Entry {
    fn field(self) -> &'static str {
        match self {
            Entry::X0(_) => "x0",
            Entry::Xref(..) => "xref",
            Entry::Foot(..) => "feet",
            Entry::Obstacle(..) => "obstacles",
            Entry::RobotMass => "model.robot.mass",
            Entry::PayloadMass => "model.payload.mass",
            Entry::Ts => "model.ts",
            Entry::Mu => "model.mu",
            Entry::FzMax => "model.fz_max",
        }
    }

    fn set(self, p: &mut Problem, v: f64) {
        match self {
            Entry::X0(i) => p.x0[i] = v,
            Entry::Xref(k, i) => p.xref[k][i] = v,
            Entry::Foot(k, r, l, c) => p.stages[k].feet[r][l][c] = v,
            Entry::Obstacle(j, c) => p.obstacles[j][c] = v,
            Entry::RobotMass => p.model.team.robot.mass = v,
            Entry::PayloadMass => p.model.team.payload.mass = v,
            Entry::Ts => p.model.team.ts = v,
            Entry::Mu => p.model.friction.mu = v,
            Entry::FzMax => p.model.friction.fz_max = v,
        }
    }

    /// Whether the entry must be positive (then zero and negative values are refused too).
    fn positive(self) -> bool {
        matches!(
            self,
            Entry::RobotMass | Entry::PayloadMass | Entry::Ts | Entry::Mu | Entry::FzMax
        )
    }
}

fn entry_strategy(obstacles: usize) -> impl Strategy<Value = Entry> {
    prop_oneof![
        (0..NX).prop_map(Entry::X0),
        (0..=HORIZON, 0..NX).prop_map(|(k, i)| Entry::Xref(k, i)),
        (0..HORIZON, 0..ROBOTS, 0..LEGS, 0..3_usize).prop_map(|(k, r, l, c)| Entry::Foot(k, r, l, c)),
        (0..obstacles, 0..2_usize).prop_map(|(j, c)| Entry::Obstacle(j, c)),
        prop_oneof![
            Just(Entry::RobotMass),
            Just(Entry::PayloadMass),
            Just(Entry::Ts),
            Just(Entry::Mu),
            Just(Entry::FzMax),
        ],
    ]
}

fn not_finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(-f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY)
    ]
}

fn not_positive() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(-0.0), Just(-f64::MIN_POSITIVE), -1e6..-1e-12_f64,]
}

/// Corrupts `entry` of a solved problem and checks the refusal: `InvalidInput` naming the field with the
/// reason, no iteration, the stored plan untouched, and a later warm solve of the valid problem exactly as
/// if the corrupted call had never happened.
fn check_refused(entry: Entry, value: f64) -> Result<(), TestCaseError> {
    let problem = standstill_near();
    let mut bad = problem.clone();
    entry.set(&mut bad, value);
    let reason = if value.is_finite() {
        Reason::NotPositive
    } else {
        Reason::NotFinite
    };
    let expected = Status::InvalidInput(InvalidInput {
        field: entry.field(),
        reason,
    });

    let mut nmpc = solver(MAX_ITER);
    nmpc.solve(&problem, Start::Cold);
    let before = nmpc.trajectory();
    let t0 = Instant::now();
    let info = nmpc.solve(&bad, Start::Shifted);
    let elapsed = t0.elapsed();
    prop_assert_eq!(info.status, expected, "{:?} = {}", entry, value);
    prop_assert_eq!(info.iterations, 0);
    prop_assert!(nmpc.trajectory() == before, "the refused solve changed the plan");
    let after = nmpc.solve(&problem, Start::Previous);

    let mut clean = solver(MAX_ITER);
    clean.solve(&problem, Start::Cold);
    let reference = clean.solve(&problem, Start::Previous);
    prop_assert_eq!(after, reference);
    prop_assert!(nmpc.trajectory() == clean.trajectory());
    prop_assert!(elapsed.as_secs_f64() < 0.1, "refusal took {:?}", elapsed);
    Ok(())
}

proptest! {
    #![proptest_config(proptest_config(64))]

    #[test]
    fn non_finite_entries_are_refused(entry in entry_strategy(8), value in not_finite()) {
        check_refused(entry, value)?;
    }

    #[test]
    fn non_positive_parameters_are_refused(
        entry in prop_oneof![
            Just(Entry::RobotMass), Just(Entry::PayloadMass), Just(Entry::Ts), Just(Entry::Mu), Just(Entry::FzMax)
        ],
        value in not_positive(),
    ) {
        prop_assert!(entry.positive());
        check_refused(entry, value)?;
    }
}

/// The listed cases of the brief, whatever proptest draws.
#[test]
fn listed_corruptions_are_refused() {
    let cases = [
        (Entry::X0(0), f64::NAN),
        (Entry::X0(35), f64::INFINITY),
        (Entry::Xref(HORIZON, 7), f64::NEG_INFINITY),
        (Entry::Foot(HORIZON - 1, 1, 3, 2), f64::NAN),
        (Entry::Obstacle(7, 1), f64::INFINITY),
        (Entry::RobotMass, -15.0),
        (Entry::PayloadMass, -5.0),
        (Entry::Ts, 0.0),
        (Entry::Ts, -1.0 / 60.0),
        (Entry::Mu, 0.0),
        (Entry::FzMax, 0.0),
        (Entry::FzMax, -150.0),
    ];
    for (entry, value) in cases {
        check_refused(entry, value).unwrap_or_else(|e| panic!("{entry:?} = {value}: {e}"));
    }
}

// ---------------------------------------------------------------------------------------------------
// The host parser and the CLI
// ---------------------------------------------------------------------------------------------------

fn standstill_json() -> Value {
    serde_json::from_str(&std::fs::read_to_string(standstill_path()).unwrap()).unwrap()
}

/// `standstill.json` with `obstacles` obstacles on a far-away grid.
fn with_n_obstacles(n: usize) -> Value {
    let mut v = standstill_json();
    v["obstacles"] = (0..n)
        .map(|i| json!([10.0 + i as f64, -10.0]))
        .collect::<Vec<_>>()
        .into();
    v
}

/// Instance files the parser must refuse, with a piece of the message that names the field.
fn broken_instances() -> Vec<(&'static str, Value, &'static str)> {
    let mut cases = vec![(
        "too many obstacles",
        with_n_obstacles(MAX_OBSTACLES + 1),
        "field `obstacles`",
    )];
    let mut v = standstill_json();
    v["contacts"].as_array_mut().unwrap().pop();
    cases.push(("contacts: 7 stages", v, "field `contacts`"));
    let mut v = standstill_json();
    v["contacts"][3].as_array_mut().unwrap().pop();
    cases.push(("contacts[3]: 1 robot", v, "field `contacts[3]`"));
    let mut v = standstill_json();
    v["contacts"][2][1].as_array_mut().unwrap().push(json!(true));
    cases.push(("contacts[2][1]: 5 legs", v, "field `contacts[2][1]`"));
    let mut v = standstill_json();
    v["contacts"][5][0] = json!([true, false, false]);
    cases.push(("contacts[5][0]: 3 legs", v, "field `contacts[5][0]`"));
    let mut v = standstill_json();
    v["model"]["robot"]["mass"] = json!(-15.0);
    cases.push(("negative robot mass", v, "field `model.robot.mass`"));
    cases
}

fn write(dir: &Path, name: &str, v: &Value) -> std::path::PathBuf {
    let path = dir.join(format!("{}.json", name.replace([' ', ':', '[', ']'], "_")));
    std::fs::write(&path, serde_json::to_string_pretty(v).unwrap()).unwrap();
    path
}

#[test]
fn host_parser_names_the_broken_field() {
    let dir = tempfile::tempdir().unwrap();
    for (name, v, field) in broken_instances() {
        let text = serde_json::to_string(&v).unwrap();
        let direct = parse_json::<InstanceFile>(&text).and_then(|f| f.to_problem());
        let err = format!("{:#}", direct.expect_err(name));
        assert!(
            err.contains(field),
            "{name}: InstanceFile error does not name {field}: {err}"
        );
        let path = write(dir.path(), name, &v);
        let err = format!("{:#}", load_problem(&path).expect_err(name));
        assert!(
            err.contains(field),
            "{name}: load_problem error does not name {field}: {err}"
        );
        println!("{name}: {err}");
    }
    // The capacity itself is fine, and solves.
    let path = write(dir.path(), "max obstacles", &with_n_obstacles(MAX_OBSTACLES));
    let p = load_problem(&path).expect("MAX_OBSTACLES obstacles load");
    assert_eq!(p.obstacles.len(), MAX_OBSTACLES);
    let s = solve_cold(&p);
    assert_eq!(s.info.status, Status::Converged);
}

#[test]
fn cli_solve_refuses_broken_instances() {
    let exe = tandem_sim_exe();
    let dir = tempfile::tempdir().unwrap();
    let cli = |instance: &Path, out: &Path| {
        Command::new(&exe)
            .arg("solve")
            .arg(instance)
            .arg("--json")
            .arg(out)
            .output()
            .expect("run tandem-sim")
    };
    for (name, v, field) in broken_instances() {
        let path = write(dir.path(), name, &v);
        let out = dir.path().join("out.json");
        let run = cli(&path, &out);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{name}: tandem-sim solve succeeded");
        assert!(
            stderr.contains(field),
            "{name}: stderr does not name {field}: {stderr}"
        );
        assert!(
            !stderr.contains("panicked"),
            "{name}: tandem-sim panicked: {stderr}"
        );
        assert!(!out.exists(), "{name}: a result file was written");
        println!("{name}: {}, {}", run.status, stderr.trim());
    }
    // The same binary solves a good file (so the refusals above are the parser's, not a broken binary).
    let out = dir.path().join("ok.json");
    let run = cli(&standstill_path(), &out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(result["status"], "converged");
}
