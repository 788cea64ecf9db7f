//! The NMPC and the whole-body controller allocate nothing: a counting global allocator around the solves
//! of a closed loop (NMPC) and around 500 Hz control steps (WBC).
//!
//! The loop is the one a controller runs: solve `standstill.json` cold, then 100 times take the plan's
//! `x₁` as the next measurement (`Problem::shifted`) and solve warm (`Start::Shifted`) with the paper's
//! iteration cap. Only the `solve` calls are inside the counted window; the allocator counts on the
//! solving thread only (the core is `no_std` and single-threaded; other threads of the test harness are
//! none of its business). The window is checked to count at all before it is trusted.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;

use common::standstill;
use tandem_core::dynamics::NV;
use tandem_core::math::max_or_nan;
use tandem_core::model::friction::FrictionParams;
use tandem_core::nmpc::{Nmpc, Options, SolveInfo, Start, Status, WORKSPACE_BYTES};
use tandem_core::robot::RobotDescription;
use tandem_core::wbc::{home_configuration, Wbc, WbcGains};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    /// Allocations of this thread while counting: per thread, so that tests running beside each other
    /// do not count each other's.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches no memory it
// hands out.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with this thread's allocations counted; returns its result and the count.
fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.with(Cell::get) - before)
}

const STEPS: usize = 100;

#[test]
fn closed_loop_solves_allocate_nothing() {
    // The workspace's size is a target (512 KiB), reported here and in the README, not asserted.
    println!(
        "WORKSPACE_BYTES = {WORKSPACE_BYTES} ({:.1} KiB)",
        WORKSPACE_BYTES as f64 / 1024.0
    );
    // The window must see an allocation when there is one, or a zero below proves nothing.
    let (b, n) = counted(|| std::hint::black_box(Box::new([0u8; 64])));
    drop(b);
    assert!(n >= 1, "the counting allocator missed a Box allocation");

    // Everything that may allocate happens before the loop: loading, the boxed workspace, the log.
    let mut problem = standstill();
    let mut nmpc = Box::new(Nmpc::new(Options::default()));
    let mut infos: Vec<SolveInfo> = Vec::with_capacity(STEPS);
    let (cold, cold_allocs) = counted(|| nmpc.solve(&problem, Start::Cold));
    println!(
        "cold solve: {:?}, {} iterations, {cold_allocs} allocations",
        cold.status, cold.iterations
    );

    let (mut solve_allocs, mut other_allocs) = (0, 0);
    let mut not_finite = Vec::new();
    for step in 0..STEPS {
        // Outside the asserted window, but counted too: the plan copy and the shift.
        let (next, n) = counted(|| problem.shifted(&nmpc.trajectory().x[1]));
        other_allocs += n;
        let (info, n) = counted(|| nmpc.solve(&next, Start::Shifted));
        solve_allocs += n;
        if nmpc.trajectory().validate().is_err() {
            not_finite.push(step);
        }
        infos.push(info);
        problem = next;
    }

    let mut iterations = BTreeMap::new();
    let mut statuses = BTreeMap::new();
    for info in &infos {
        *iterations.entry(info.iterations).or_insert(0) += 1;
        *statuses.entry(info.status.as_str()).or_insert(0) += 1;
    }
    let plan = nmpc.trajectory();
    println!(
        "{STEPS} warm (shifted) solves, max_iter {}:",
        Options::default().max_iter
    );
    println!("  iterations -> count: {iterations:?}");
    println!("  status -> count: {statuses:?}");
    println!(
        "  largest relaxation {:.3e} m, largest reported violation {:.3e}",
        infos.iter().fold(0.0, |m, i| max_or_nan(m, i.max_relaxation)),
        infos.iter().fold(0.0, |m, i| max_or_nan(m, i.max_violation))
    );
    println!(
        "  payload at ({:.3}, {:.3}) after {:.2} s",
        plan.x[0][24],
        plan.x[0][25],
        STEPS as f64 * problem.model.team.ts
    );
    println!("  allocations: {solve_allocs} in the solves, {other_allocs} in trajectory()/shifted()");

    assert_eq!(cold_allocs, 0, "the cold solve allocated");
    assert_eq!(
        solve_allocs, 0,
        "the {STEPS} warm solves allocated {solve_allocs} times"
    );
    assert!(
        not_finite.is_empty(),
        "plans with NaN or infinite entries at steps {not_finite:?}"
    );
    for (step, info) in infos.iter().enumerate() {
        assert!(
            !matches!(info.status, Status::InvalidInput(_) | Status::NumericalFailure),
            "step {step}: unusable status {:?}",
            info.status
        );
    }
}

/// 500 WBC steps (one second at 500 Hz) through stance and trot phases, with the state moving a little.
#[test]
fn wbc_steps_allocate_nothing() {
    let desc = RobotDescription::go2();
    let friction = FrictionParams {
        mu: 0.6,
        fz_max: 150.0,
    };
    let mut wbc = Box::new(Wbc::new(&desc, 9.81, friction, WbcGains::default(), 0.002).unwrap());
    println!("Wbc workspace: {} bytes", Wbc::BYTES);
    let q0 = home_configuration(&desc);
    let phases = [[true; 4], [true, false, false, true], [false, true, true, false]];
    let targets: Vec<_> = phases
        .iter()
        .map(|c| wbc.hold_targets(&q0, *c, desc.total_mass()).unwrap())
        .collect();
    let (mut allocs, mut solved) = (0, 0);
    for step in 0..500 {
        let mut q = q0;
        q[2] += 0.005 * (step as f64 * 0.05).sin();
        let v: [f64; NV] = core::array::from_fn(|i| 0.05 * ((i + step) as f64 * 0.3).sin());
        let t = &targets[(step / 50) % phases.len()];
        let (out, n) = counted(|| wbc.step(&q, &v, t));
        allocs += n;
        let (cmd, info) = out.unwrap();
        solved += usize::from(matches!(
            info.qp.status,
            tandem_core::wbc::dense_qp::QpStatus::Solved
        ));
        assert!(cmd.iter().all(|c| c.tau_ff.is_finite()));
    }
    println!("500 WBC steps: {solved} QPs solved to tolerance, {allocs} allocations");
    assert_eq!(allocs, 0, "the WBC allocated {allocs} times");
    assert_eq!(solved, 500);
}
