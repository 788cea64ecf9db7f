//! Criterion benchmark: what a second core would buy an interior-point iteration (issue 13's lever "two
//! cores on the host").
//!
//! The only per-iteration work that can leave the Riccati recursion's order is per stage and independent
//! of the cost-to-go: the stage Jacobians (the model's dynamics and coupling rows, `stage::jacobians`) and
//! the stage values at a line-search trial point (`stage::values`). The factorization itself is a chain
//! (`P_k` needs `P_{k+1}`). So the two-core form measured here is a pipeline over the backward sweep,
//! exactly the core's own sequence of calls (`Kkt::begin`, then per stage `k = N − 1 … 0` its Jacobians
//! and `Kkt::factor_stage`): a worker thread computes stage `k − 1`'s Jacobians while this thread factors
//! stage `k`, into the other of two buffers; handoffs spin on atomics (a worker that is parked or
//! descheduled costs tens of microseconds to wake, more than a stage's Jacobians). And a fork–join of the
//! trial point's eight stage values, four a thread.
//!
//! Groups, on `benches/data/random_001.json` at its converged solution (the iterate a warm solve starts
//! from; stage layouts from the problem, barrier weights set to 1e3 — they change values, not costs):
//! - `sweep/jacobians`: the eight stages' Jacobians alone;
//! - `sweep/factor`: the eight `factor_stage` calls alone (on stored Jacobians);
//! - `sweep/sequential`: both, interleaved as the solver does;
//! - `sweep/pipelined`: the same with the Jacobians on the worker;
//! - `values/sequential`, `values/two_threads`: the eight stage values of one trial point.
//!
//! Before timing, the pipelined sweep is checked to give the sequential one's factorization bit for bit
//! (one right-hand side solved after each). After criterion, a table of the medians and what the pipeline
//! saves per sweep, against one iteration of a cold solve of the same instance to 1e-8, timed in the same
//! rounds (the solve's time over its iterations).
//!
//! Run: `cargo bench -p tandem-tests --bench two_cores`.

use criterion::Criterion;
use std::hint::black_box;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};
use tandem_core::math::gemm::Simd;
use tandem_core::model::problem::{Problem, Trajectory, HORIZON};
use tandem_core::model::team::{NU, NX};
use tandem_core::nmpc::kkt::{Kkt, Rhs, Step};
use tandem_core::nmpc::layout::{StageLayout, NR};
use tandem_core::nmpc::stage::{self, StageJacobians, StageRows, StageValues};
use tandem_core::nmpc::{Nmpc, Options, Start};
use tandem_mission::instance::load_problem;

const N: usize = HORIZON;
/// Sentinel of the worker's request word: nothing to do.
const IDLE: usize = usize::MAX;

/// Full convergence, as `tandem-sim solve --max-iter 100 --tol 1e-8`.
fn converged() -> Options {
    Options {
        max_iter: 100,
        tol: 1e-8,
        ..Options::default()
    }
}

/// Everything one backward sweep reads.
struct Sweep {
    problem: Problem,
    traj: Trajectory,
    layouts: [StageLayout; N],
    rows: [StageRows; N],
    sigma: [[f64; NR]; N],
    hx: [f64; NX],
    hxn: [f64; NX],
    hu: [f64; NU],
    simd: Simd,
}

impl Sweep {
    fn new() -> Sweep {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/data/random_001.json");
        let problem = load_problem(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut solver = Box::new(Nmpc::new(converged()));
        solver.solve(&problem, Start::Cold);
        let traj = solver.trajectory();
        let layouts = StageLayout::all(&problem);
        let mut rows = [StageRows::ZERO; N];
        for k in 0..N {
            stage::rows(
                &problem,
                &layouts[k],
                &traj.x[k],
                &traj.u[k],
                &traj.x[k + 1],
                &mut rows[k],
            );
        }
        let w = &problem.model.weights;
        let r = w.r_diag();
        let hx: [f64; NX] = core::array::from_fn(|i| 2.0 * w.q[i % 12]);
        Sweep {
            hxn: core::array::from_fn(|i| hx[i] * w.terminal_factor),
            hu: core::array::from_fn(|i| 2.0 * r[i]),
            hx,
            sigma: [[1e3; NR]; N],
            layouts,
            rows,
            traj,
            simd: Simd::detect(),
            problem,
        }
    }

    fn jacobians(&self, k: usize, out: &mut StageJacobians) {
        let p = &self.problem;
        stage::jacobians(
            &p.model,
            &p.stages[k],
            &self.traj.x[k],
            &self.traj.u[k],
            k > 0,
            out,
        );
    }

    fn factor(&self, kkt: &mut Kkt, k: usize, jac: &mut StageJacobians) {
        kkt.factor_stage(
            k,
            &self.layouts[k],
            jac,
            &self.hx,
            &self.hu,
            &self.sigma[k],
            &self.rows[k],
        )
        .unwrap_or_else(|e| panic!("stage {k}: {e:?}"));
    }

    fn begin(&self, kkt: &mut Kkt) {
        kkt.begin(self.problem.model.friction, &self.hxn, self.simd);
    }

    /// The solver's own order: per stage its Jacobians, then its factorization.
    fn sequential(&self, kkt: &mut Kkt, jac: &mut StageJacobians) {
        self.begin(kkt);
        for k in (0..N).rev() {
            self.jacobians(k, jac);
            self.factor(kkt, k, jac);
        }
    }

    fn values(&self, k: usize) -> StageValues {
        let p = &self.problem;
        stage::values(&p.model, &p.stages[k], &self.traj.x[k], &self.traj.u[k])
    }

    /// One right-hand side through a factorization, to compare two of them.
    fn step(&self, kkt: &mut Kkt) -> Step {
        let gx = [[1.0; NX]; N + 1];
        let gu = [[0.5; NU]; N];
        let w = [[0.1; NR]; N];
        let defect = [[1e-3; NX]; N];
        let coupling = [[1e-3; 10]; N];
        let rhs = Rhs {
            layouts: &self.layouts,
            sigma: &self.sigma,
            gx: &gx,
            gu: &gu,
            w: &w,
            defect: &defect,
            coupling: &coupling,
            rows: &self.rows,
        };
        let mut step = Step::ZERO;
        kkt.solve(&rhs, &mut step);
        step
    }
}

/// A worker thread that computes one stage's Jacobians (or a half of the trial point's values) on
/// request, spinning between requests.
struct Worker {
    sweep: Arc<Sweep>,
    /// The stage asked for ([`IDLE`]: none), and the number of requests finished.
    request: Arc<AtomicUsize>,
    done: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    buffers: Arc<[Mutex<StageJacobians>; 2]>,
    values: Arc<Mutex<[StageValues; N / 2]>>,
    handle: Option<thread::JoinHandle<()>>,
}

/// The request for the trial values of the stages `N/2..N`.
const VALUES: usize = 1000;

impl Worker {
    fn start(sweep: Arc<Sweep>) -> Worker {
        let request = Arc::new(AtomicUsize::new(IDLE));
        let done = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let buffers = Arc::new([Mutex::new(StageJacobians::ZERO), Mutex::new(StageJacobians::ZERO)]);
        let values = Arc::new(Mutex::new(
            [StageValues {
                f: [0.0; NX],
                c: [0.0; 10],
            }; N / 2],
        ));
        let (s, rq, dn, st, bf, vl) = (
            sweep.clone(),
            request.clone(),
            done.clone(),
            stop.clone(),
            buffers.clone(),
            values.clone(),
        );
        let handle = thread::spawn(move || {
            while !st.load(Ordering::Acquire) {
                let k = rq.swap(IDLE, Ordering::AcqRel);
                if k == IDLE {
                    std::hint::spin_loop();
                    continue;
                }
                if k == VALUES {
                    let mut v = vl.lock().expect("values");
                    for (i, out) in v.iter_mut().enumerate() {
                        *out = s.values(N / 2 + i);
                    }
                } else {
                    s.jacobians(k, &mut bf[k % 2].lock().expect("buffer"));
                }
                dn.fetch_add(1, Ordering::AcqRel);
            }
        });
        Worker {
            sweep,
            request,
            done,
            stop,
            buffers,
            values,
            handle: Some(handle),
        }
    }

    fn ask(&self, k: usize) -> usize {
        let ticket = self.done.load(Ordering::Acquire) + 1;
        self.request.store(k, Ordering::Release);
        ticket
    }

    fn wait(&self, ticket: usize) {
        while self.done.load(Ordering::Acquire) < ticket {
            std::hint::spin_loop();
        }
    }

    /// The backward sweep with stage `k − 1`'s Jacobians on the worker while stage `k` is factored here.
    fn pipelined(&self, kkt: &mut Kkt) {
        let s = &self.sweep;
        s.begin(kkt);
        let mut ticket = self.ask(N - 1);
        for k in (0..N).rev() {
            self.wait(ticket);
            if k > 0 {
                ticket = self.ask(k - 1);
            }
            s.factor(kkt, k, &mut self.buffers[k % 2].lock().expect("buffer"));
        }
    }

    /// The trial point's stage values, the first half here and the second on the worker.
    fn values(&self, out: &mut [StageValues; N]) {
        let ticket = self.ask(VALUES);
        for (k, v) in out.iter_mut().take(N / 2).enumerate() {
            *v = self.sweep.values(k);
        }
        self.wait(ticket);
        out[N / 2..].copy_from_slice(&self.values.lock().expect("values")[..]);
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn check_same(sweep: &Sweep, worker: &Worker) {
    let (mut a, mut b) = (Box::new(Kkt::new()), Box::new(Kkt::new()));
    let mut jac = Box::new(StageJacobians::ZERO);
    sweep.sequential(&mut a, &mut jac);
    worker.pipelined(&mut b);
    let (sa, sb) = (sweep.step(&mut a), sweep.step(&mut b));
    assert!(
        sa.dx == sb.dx && sa.du == sb.du && sa.nu == sb.nu && sa.mu == sb.mu,
        "the pipelined sweep's step differs from the sequential one's"
    );
    let mut two = [StageValues {
        f: [0.0; NX],
        c: [0.0; 10],
    }; N];
    worker.values(&mut two);
    for (k, v) in two.iter().enumerate() {
        let one = sweep.values(k);
        assert!(
            v.f == one.f && v.c == one.c,
            "stage {k}: two-thread values differ"
        );
    }
}

/// Median of `f`'s time over `runs` runs of `batch` calls, in µs per call.
fn median_us(runs: usize, batch: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..batch {
                f();
            }
            t0.elapsed().as_secs_f64() * 1e6 / batch as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let sweep = Arc::new(Sweep::new());
    let worker = Worker::start(sweep.clone());
    check_same(&sweep, &worker);
    let mut kkt = Box::new(Kkt::new());
    let mut jac = Box::new(StageJacobians::ZERO);
    let mut stored = Box::new([StageJacobians::ZERO; N]);
    for (k, j) in stored.iter_mut().enumerate() {
        sweep.jacobians(k, j);
    }
    let mut vals = [StageValues {
        f: [0.0; NX],
        c: [0.0; 10],
    }; N];

    let mut c = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();
    {
        let mut g = c.benchmark_group("sweep");
        g.bench_function("jacobians", |b| {
            b.iter(|| {
                for k in (0..N).rev() {
                    sweep.jacobians(k, &mut jac);
                }
                black_box(&jac);
            })
        });
        g.bench_function("factor", |b| {
            b.iter(|| {
                sweep.begin(&mut kkt);
                for k in (0..N).rev() {
                    let mut j = stored[k];
                    sweep.factor(&mut kkt, k, &mut j);
                }
                black_box(&kkt);
            })
        });
        g.bench_function("sequential", |b| b.iter(|| sweep.sequential(&mut kkt, &mut jac)));
        g.bench_function("pipelined", |b| b.iter(|| worker.pipelined(&mut kkt)));
        g.finish();
    }
    {
        let mut g = c.benchmark_group("values");
        g.bench_function("sequential", |b| {
            b.iter(|| {
                for (k, v) in vals.iter_mut().enumerate() {
                    *v = sweep.values(k);
                }
                black_box(&vals);
            })
        });
        g.bench_function("two_threads", |b| b.iter(|| worker.values(&mut vals)));
        g.finish();
    }
    c.final_summary();

    // The table: the medians again, alternating the two forms in rounds so the host's speed changes hit
    // both alike.
    let mut solver = Box::new(Nmpc::new(converged()));
    let iterations = solver.solve(&sweep.problem, Start::Cold).iterations;
    let mut rounds = [[0.0; 5]; 15];
    for r in rounds.iter_mut() {
        r[0] = median_us(15, 20, || sweep.sequential(&mut kkt, &mut jac));
        r[1] = median_us(15, 20, || worker.pipelined(&mut kkt));
        r[2] = median_us(15, 20, || {
            for (k, v) in vals.iter_mut().enumerate() {
                *v = sweep.values(k);
            }
        });
        r[3] = median_us(15, 20, || worker.values(&mut vals));
        r[4] = median_us(5, 2, || {
            solver.solve(&sweep.problem, Start::Cold);
        }) / iterations as f64;
    }
    let med = |i: usize| {
        let mut v: Vec<f64> = rounds.iter().map(|r| r[i]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let jac_us = median_us(15, 20, || {
        for k in (0..N).rev() {
            sweep.jacobians(k, &mut jac);
        }
    });
    println!();
    println!("two cores, random_001 at its solution (median of 15 alternating rounds, µs):");
    println!(
        "  one interior-point iteration (a cold solve to 1e-8 over its {iterations} iterations): {:.1}",
        med(4)
    );
    println!(
        "  backward sweep (Jacobians + factorization): sequential {:.1}, pipelined {:.1} (saves {:.1}, {:.0} % of an iteration; the Jacobians alone {:.1})",
        med(0),
        med(1),
        med(0) - med(1),
        100.0 * (med(0) - med(1)) / med(4),
        jac_us
    );
    println!(
        "  one trial point's stage values: sequential {:.1}, two threads {:.1} (saves {:.1})",
        med(2),
        med(3),
        med(2) - med(3)
    );
    drop(worker);
}
