//! The core's dense QP (`tandem_core::wbc::dense_qp`, which serves the whole-body controller) against Clarabel
//! on random strictly feasible convex QPs of the WBC's sizes (30 variables, up to 18 equality and 48
//! inequality rows). Asserted per QP: both solve; tandem's point is feasible to 1e-8 relative to the right-hand sides; objectives agree to
//! 1e-8 relative; and the solutions agree in the cost's own metric, `Δᵀ H Δ ≤ 2e-8 · max(1, |J|)` with
//! `Δ = x_tandem − x_clarabel` — what the objective tolerance means for a strongly convex QP, where
//! `J(x) − J(x*) ≥ ½ (x − x*)ᵀ H (x − x*)` for every feasible `x`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use tandem_core::wbc::dense_qp::{DenseQp, QpOptions, QpStatus};

const N: usize = 30;
const ME: usize = 18;
const MI: usize = 48;

/// A small deterministic generator (the test must not depend on a crate's stream).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A random QP with `ne` equalities and `ni` inequalities, strictly feasible at a random point, with a
/// gradient large enough that many inequalities are active at the optimum. `H = L Lᵀ + 0.1 I`.
fn random_qp(seed: u64, ne: usize, ni: usize) -> Box<DenseQp<N, ME, MI>> {
    let mut r = Lcg(seed);
    let mut qp = Box::new(DenseQp::<N, ME, MI>::new());
    qp.reset(ne, ni);
    let mut l = [[0.0; N]; N];
    for row in l.iter_mut() {
        for v in row.iter_mut() {
            *v = r.next() / (N as f64).sqrt();
        }
    }
    for i in 0..N {
        for j in 0..=i {
            qp.h[i][j] = (0..N).map(|k| l[i][k] * l[j][k]).sum::<f64>() + if i == j { 0.1 } else { 0.0 };
        }
    }
    for i in 0..N {
        qp.g[i] = 20.0 * r.next();
    }
    let x0: Vec<f64> = (0..N).map(|_| r.next()).collect();
    for k in 0..ne {
        for i in 0..N {
            qp.a[k][i] = r.next();
        }
        qp.b[k] = (0..N).map(|i| qp.a[k][i] * x0[i]).sum();
    }
    for k in 0..ni {
        for i in 0..N {
            qp.c[k][i] = r.next();
        }
        qp.d[k] = (0..N).map(|i| qp.c[k][i] * x0[i]).sum::<f64>() + 0.1 + 0.9 * r.next().abs();
    }
    qp
}

fn objective(qp: &DenseQp<N, ME, MI>, x: &[f64]) -> f64 {
    let mut j = 0.0;
    for i in 0..N {
        for k in 0..N {
            let h = if k <= i { qp.h[i][k] } else { qp.h[k][i] };
            j += 0.5 * x[i] * h * x[k];
        }
        j += qp.g[i] * x[i];
    }
    j
}

fn clarabel(qp: &DenseQp<N, ME, MI>) -> (SolverStatus, Vec<f64>) {
    let (mut ri, mut ci, mut v) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..N {
        for j in 0..=i {
            // Upper triangle (row ≤ column) of the symmetric H.
            ri.push(j);
            ci.push(i);
            v.push(qp.h[i][j]);
        }
    }
    let p = CscMatrix::new_from_triplets(N, N, ri, ci, v);
    let (mut ri, mut ci, mut v, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let rows = qp.a[..qp.ne]
        .iter()
        .zip(&qp.b)
        .chain(qp.c[..qp.ni].iter().zip(&qp.d));
    for (k, (row, rhs)) in rows.enumerate() {
        for (i, a) in row.iter().enumerate() {
            ri.push(k);
            ci.push(i);
            v.push(*a);
        }
        b.push(*rhs);
    }
    let a = CscMatrix::new_from_triplets(qp.ne + qp.ni, N, ri, ci, v);
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        ..DefaultSettings::default()
    };
    let cones = [
        SupportedConeT::ZeroConeT(qp.ne),
        SupportedConeT::NonnegativeConeT(qp.ni),
    ];
    let mut solver = DefaultSolver::new(&p, &qp.g, &a, &b, &cones, settings).expect("Clarabel setup");
    solver.solve();
    (solver.solution.status, solver.solution.x.clone())
}

#[test]
fn dense_qp_matches_clarabel_on_random_qps() {
    // Worst relative objective difference and worst entry-wise |Δx| (reported, not asserted).
    let mut worst = (0.0f64, 0.0f64);
    let mut cases = 0;
    let mut active_rows = 0;
    for (ne, ni) in [(0, 0), (0, 48), (6, 24), (18, 0), (18, 48), (12, 36)] {
        for seed in 0..10 {
            let mut qp = random_qp(1000 * ne as u64 + 10 * ni as u64 + seed, ne, ni);
            let (status, xc) = clarabel(&qp);
            assert_eq!(status, SolverStatus::Solved, "Clarabel on ({ne}, {ni}, {seed})");
            let info = qp.solve(&QpOptions::default());
            assert_eq!(info.status, QpStatus::Solved, "({ne}, {ni}, {seed}): {info:?}");
            // Feasible to the solver's tolerance relative to the right-hand sides' scale.
            let scale = qp.b[..ne]
                .iter()
                .chain(&qp.d[..ni])
                .fold(1.0f64, |m, v| m.max(v.abs()));
            assert!(
                info.primal_residual <= 1e-8 * scale,
                "({ne}, {ni}, {seed}): {info:?}"
            );
            let (jt, jc) = (objective(&qp, &qp.x), objective(&qp, &xc));
            let rel = (jt - jc).abs() / jc.abs().max(1.0);
            let dx =
                qp.x.iter()
                    .zip(&xc)
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            let delta: Vec<f64> = qp.x.iter().zip(&xc).map(|(a, b)| a - b).collect();
            let metric =
                2.0 * (objective(&qp, &delta) - qp.g.iter().zip(&delta).map(|(g, d)| g * d).sum::<f64>());
            assert!(rel <= 1e-8, "({ne}, {ni}, {seed}): objectives {jt} vs {jc}");
            assert!(
                metric <= 2e-8 * jc.abs().max(1.0),
                "({ne}, {ni}, {seed}): ΔᵀHΔ = {metric:.3e}, |Δ|∞ = {dx:.2e}"
            );
            worst = (worst.0.max(rel), worst.1.max(dx));
            active_rows += (0..ni).filter(|&k| qp.s[k] < 1e-6).count();
            cases += 1;
        }
    }
    println!(
        "{cases} QPs: worst relative objective difference {:.2e}, worst |Δx| {:.2e}",
        worst.0, worst.1
    );
    // The generated problems do exercise the inequalities.
    assert!(
        active_rows > 50,
        "only {active_rows} active inequality rows over all cases"
    );
}
