//! tandem's NMPC against the independent CasADi+IPOPT reference (`tools/ipopt_reference.py`, tol 1e-8) on
//! 20 random instances of `tools/make_instances.py --seed 7` and the shipped `standstill.json`.
//!
//! For every instance, tandem (cold start, 100 iterations at most) must converge, reach IPOPT's cost to a
//! relative 1e-6 and violate no constraint (as `tandem_core::model::eval::evaluate` measures it) by more than
//! 1e-6. The reference itself must have converged, and its plan must score as it says (cost to 1e-9
//! relative, violations within 1e-6), so that a broken reference cannot make tandem look right or wrong.
//!
//! Needs `.venv` (`bash tools/setup-venv.sh`); fails, saying so, without it. IPOPT runs two processes at
//! a time beside the in-process tandem solves.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use common::{make_instances, max_abs_diff, solver, standstill_path, venv_python, workspace_root, VENV_HINT};
use tandem_core::model::eval::evaluate;
use tandem_core::model::problem::{Problem, Trajectory};
use tandem_core::nmpc::{SolveInfo, Start, Status};
use tandem_mission::instance::load_problem;
use tandem_mission::solution::ResultFile;

const SEED: u64 = 7;
const COUNT: usize = 20;
const MAX_ITER: usize = 100;
const IPOPT_JOBS: usize = 2;
/// Cost agreement with IPOPT, relative.
const COST_REL_TOL: f64 = 1e-6;
/// Largest violation of any constraint of tandem's plan, own units.
const VIOLATION_TOL: f64 = 1e-6;
/// IPOPT's reported cost against our evaluation of IPOPT's plan (both compute FORMULATION.md's J).
const REFERENCE_COST_REL_TOL: f64 = 1e-9;

struct Reference {
    result: ResultFile,
    traj: Trajectory,
    seconds: f64,
}

/// Runs the IPOPT reference on one instance with the given Hessian (`exact` or `gauss-newton`,
/// `ipopt_reference.py --hessian`); `Err` says why there is no usable reference.
fn ipopt(python: &Path, instance: &Path, out: &Path, hessian: &str) -> Result<Reference, String> {
    let root = workspace_root();
    let t0 = Instant::now();
    let run = Command::new(python)
        .arg(root.join("tools/ipopt_reference.py"))
        .arg(instance)
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--hessian", hessian])
        // One BLAS/OpenMP thread per process: the jobs already fill the cores.
        .envs(["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"].map(|v| (v, "1")))
        .current_dir(&root)
        .output()
        .map_err(|e| format!("cannot run {} ({e}); {VENV_HINT}", python.display()))?;
    let seconds = t0.elapsed().as_secs_f64();
    let result = ResultFile::read(out).map_err(|e| {
        format!(
            "no IPOPT result ({}; {e:#}):\n{}\n{}",
            run.status,
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        )
    })?;
    if !run.status.success() || result.status.as_deref() != Some("converged") {
        return Err(format!(
            "IPOPT did not converge (exit {}, status {:?}):\n{}",
            run.status,
            result.status,
            String::from_utf8_lossy(&run.stderr)
        ));
    }
    let traj = result
        .to_trajectory()
        .map_err(|e| format!("IPOPT result: {e:#}"))?;
    Ok(Reference {
        result,
        traj,
        seconds,
    })
}

struct Tandem {
    problem: Problem,
    info: SolveInfo,
    traj: Trajectory,
}

fn tandem(instance: &Path) -> Tandem {
    let problem =
        load_problem(instance).unwrap_or_else(|e| panic!("cannot load {}: {e:#}", instance.display()));
    let mut nmpc = solver(MAX_ITER);
    let info = nmpc.solve(&problem, Start::Cold);
    Tandem {
        traj: nmpc.trajectory(),
        problem,
        info,
    }
}

#[test]
fn nmpc_matches_ipopt_on_random_instances_and_standstill() {
    let t_start = Instant::now();
    let python = venv_python();
    let dir = tempfile::tempdir().expect("temp dir");
    let mut instances: Vec<(String, PathBuf)> = make_instances(dir.path(), SEED, COUNT)
        .into_iter()
        .map(|p| (p.file_stem().unwrap().to_string_lossy().into_owned(), p))
        .collect();
    instances.push(("standstill".into(), standstill_path()));
    let t_generated = t_start.elapsed().as_secs_f64();

    // IPOPT in two worker threads (one process each), tandem meanwhile on this thread.
    let next = AtomicUsize::new(0);
    let references: Mutex<Vec<Option<Result<Reference, String>>>> =
        Mutex::new((0..instances.len()).map(|_| None).collect());
    let t_ipopt = Instant::now();
    let (tandem_results, ipopt_wall) = std::thread::scope(|s| {
        let workers: Vec<_> = (0..IPOPT_JOBS)
            .map(|_| {
                s.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some((name, path)) = instances.get(i) else {
                        break;
                    };
                    let out = dir.path().join(format!("{name}.ipopt.json"));
                    let r = ipopt(&python, path, &out, "exact");
                    references.lock().unwrap()[i] = Some(r);
                })
            })
            .collect();
        let t: Vec<Tandem> = instances.iter().map(|(_, p)| tandem(p)).collect();
        for w in workers {
            w.join().expect("IPOPT worker panicked");
        }
        (t, t_ipopt.elapsed().as_secs_f64())
    });
    let references = references.into_inner().unwrap();

    let mut failures = Vec::new();
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    let mut ipopt_cpu = 0.0;
    println!(
        "{:<12} {:>6} {:>6} {:>18} {:>10} {:>10} {:>10} {:>10}",
        "instance", "it", "it ip", "J tandem", "rel dJ", "max|dx|", "max|du|", "viol"
    );
    for (((name, _), t), r) in instances.iter().zip(&tandem_results).zip(references) {
        let eval = evaluate(&t.problem, &t.traj);
        let viol = eval.violations.max();
        if t.info.status != Status::Converged {
            failures.push(format!(
                "{name}: tandem status {:?} after {} iterations",
                t.info.status, t.info.iterations
            ));
        }
        if viol > VIOLATION_TOL {
            failures.push(format!("{name}: tandem violates {:?}", eval.violations));
        }
        if t.info.cost != eval.cost.total() || t.info.max_violation != viol {
            failures.push(format!(
                "{name}: SolveInfo (cost {}, violation {}) disagrees with evaluate (cost {}, violation {})",
                t.info.cost,
                t.info.max_violation,
                eval.cost.total(),
                viol
            ));
        }
        let reference = match r.expect("every instance was run") {
            Ok(reference) => reference,
            Err(e) => {
                failures.push(format!("{name}: {e}"));
                println!(
                    "{name:<12} {:>6} {:>6} (no IPOPT reference)",
                    t.info.iterations, "-"
                );
                continue;
            }
        };
        ipopt_cpu += reference.seconds;
        let j_ipopt = reference.result.cost.expect("IPOPT result has a cost");
        let ip_eval = evaluate(&t.problem, &reference.traj);
        if (ip_eval.cost.total() - j_ipopt).abs() > REFERENCE_COST_REL_TOL * j_ipopt.abs() {
            failures.push(format!(
                "{name}: IPOPT reports cost {j_ipopt}, its plan evaluates to {}",
                ip_eval.cost.total()
            ));
        }
        if ip_eval.violations.max() > VIOLATION_TOL {
            failures.push(format!(
                "{name}: the IPOPT reference plan violates {:?}",
                ip_eval.violations
            ));
        }
        let rel = (t.info.cost - j_ipopt) / j_ipopt.abs();
        if rel.abs() > COST_REL_TOL {
            failures.push(format!(
                "{name}: cost {} vs IPOPT {j_ipopt} (relative {rel:.3e})",
                t.info.cost
            ));
        }
        let dx = max_abs_diff(&t.traj.x, &reference.traj.x);
        let du = max_abs_diff(&t.traj.u, &reference.traj.u);
        worst = (
            worst.0.max(rel.abs()),
            worst.1.max(dx),
            worst.2.max(du),
            worst.3.max(viol),
        );
        println!(
            "{name:<12} {:>6} {:>6} {:>18.10e} {:>10.2e} {:>10.2e} {:>10.2e} {:>10.2e}",
            t.info.iterations,
            reference.result.iterations.unwrap_or(0),
            t.info.cost,
            rel,
            dx,
            du,
            viol
        );
    }
    let iters: Vec<usize> = tandem_results.iter().map(|t| t.info.iterations).collect();
    println!(
        "worst: rel dJ {:.2e}, max|dx| {:.2e}, max|du| {:.2e}, violation {:.2e}; tandem iterations {}..{}",
        worst.0,
        worst.1,
        worst.2,
        worst.3,
        iters.iter().min().unwrap(),
        iters.iter().max().unwrap()
    );
    println!(
        "wall time {:.1} s (instances {:.1} s, IPOPT x{IPOPT_JOBS} {:.1} s wall / {:.1} s summed)",
        t_start.elapsed().as_secs_f64(),
        t_generated,
        ipopt_wall,
        ipopt_cpu
    );
    assert!(
        failures.is_empty(),
        "{} problem(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// `tools/hessian_iterations.py` measures what the exact Hessian buys by running IPOPT with and without the
/// constraints' curvature (`--hessian gauss-newton`): that comparison means something only if the
/// Gauss–Newton IPOPT solves the same problem. It must reach the exact Hessian's optimum, and tandem's.
#[test]
fn ipopt_with_the_gauss_newton_hessian_reaches_the_same_optimum() {
    let python = venv_python();
    let dir = tempfile::tempdir().expect("temp dir");
    let mut instances = make_instances(dir.path(), SEED, 2);
    instances.push(standstill_path());
    for path in &instances {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let [exact, gn] = ["exact", "gauss-newton"].map(|h| {
            ipopt(&python, path, &dir.path().join(format!("{name}.{h}.json")), h)
                .unwrap_or_else(|e| panic!("{name}, {h} Hessian: {e}"))
        });
        let t = tandem(path);
        let (j_exact, j_gn) = (exact.result.cost.unwrap(), gn.result.cost.unwrap());
        for (what, j) in [("IPOPT Gauss-Newton", j_gn), ("tandem", t.info.cost)] {
            let rel = (j - j_exact) / j_exact.abs();
            assert!(
                rel.abs() <= COST_REL_TOL,
                "{name}: {what} cost {j} against IPOPT exact {j_exact} (relative {rel:.3e})"
            );
        }
        let dx = max_abs_diff(&gn.traj.x, &exact.traj.x);
        assert!(
            dx < 1e-4,
            "{name}: the two IPOPT plans' states differ by {dx:.3e}"
        );
        println!(
            "{name}: iterations IPOPT exact {}, Gauss-Newton {}, tandem {}; max |dx| {dx:.2e}",
            exact.result.iterations.unwrap_or(0),
            gn.result.iterations.unwrap_or(0),
            t.info.iterations
        );
    }
}
