//! Criterion benchmark: the core's hand-written dense kernels against nalgebra's no-alloc equivalents, at
//! the sizes the NMPC's Riccati step and the WBC's QP use.
//!
//! * Riccati input Cholesky: `R̂` (active inputs `nv` = 24 with all eight feet in stance, 12 in a trot;
//!   capacity `NF` = 24) factored and solved against `Ŝ` (36 columns), as `kkt.rs` does; nalgebra's
//!   fixed-size `Cholesky` at the exact size and at the capacity with the unused part padded by identity.
//! * WBC null-space Cholesky: 12 × 12 (30 variables less 18 equality rows, capacity 30), one right-hand side.
//! * Riccati products `c (+)= aᵀ b` (`gemm::mul_tn`, portable and AVX2 + FMA paths) against `gemm_tr` on
//!   `SMatrix` (fixed) and on run-time-sized views into the capacity (`view`, `view_mut`).
//! * The machine's FMA peak: ten independent chains of 4-wide fused multiply-adds (AVX2 + FMA), and after
//!   criterion a table of each product's GFLOP/s and fraction of that peak.
//! * WBC equality elimination: `DenseQp`'s Householder QR of `Aᵀ` (30 × 18) with the full `Q` and the
//!   particular solution, against `SMatrix::qr()` with `q_tr_mul` on the identity and `tr_solve_upper_triangular`.
//!
//! Each pair is checked to agree before it is timed. nalgebra's data is built column-major once, outside
//! the timing (a switch would store it that way), so the comparison is of the kernels alone.
//!
//! Run: `cargo bench -p tandem-core --bench linalg`.

use criterion::Criterion;
use nalgebra::{Cholesky, SMatrix, SVector};
use std::hint::black_box;
use std::time::Duration;
use tandem_core::math::gemm::{self, Part, Simd};
use tandem_core::math::linalg::{cholesky, cholesky_solve, cholesky_solve_cols};
use tandem_core::wbc::dense_qp::DenseQp;

const NX: usize = 36;
const NF: usize = 24;
const NW: usize = 30;
const NE: usize = 18;
const NI: usize = 44;

/// Deterministic pseudo-random numbers in (−1, 1).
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

fn block<const R: usize, const C: usize>(rng: &mut Lcg, r: usize, c: usize) -> [[f64; C]; R] {
    let mut a = [[0.0; C]; R];
    for row in a.iter_mut().take(r) {
        for e in row.iter_mut().take(c) {
            *e = rng.next();
        }
    }
    a
}

/// A well-conditioned symmetric positive definite leading `n × n` block (`M Mᵀ + n I`).
fn spd<const C: usize>(rng: &mut Lcg, n: usize) -> [[f64; C]; C] {
    let m: [[f64; C]; C] = block(rng, n, n);
    let mut a = [[0.0; C]; C];
    for i in 0..n {
        for j in 0..n {
            a[i][j] = (0..n).map(|k| m[i][k] * m[j][k]).sum::<f64>() + if i == j { n as f64 } else { 0.0 };
        }
    }
    a
}

fn to_na<const R: usize, const C: usize, const CA: usize>(a: &[[f64; CA]]) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|i, j| a[i][j])
}

fn close<const CA: usize, const R: usize, const C: usize>(
    a: &[[f64; CA]],
    b: &SMatrix<f64, R, C>,
    what: &str,
) {
    let mut err: f64 = 0.0;
    for i in 0..R {
        for j in 0..C {
            err = err.max((a[i][j] - b[(i, j)]).abs() / (1.0 + a[i][j].abs()));
        }
    }
    assert!(err < 1e-10, "{what}: nalgebra and linalg differ by {err:e}");
}

/// Riccati: `cholesky(nv, R̂)` and `cholesky_solve_cols(nv, NX, L, K)` on capacity-`NF` blocks.
fn riccati_cholesky<const N: usize>(c: &mut Criterion, rng: &mut Lcg) {
    let nv = N;
    let r: [[f64; NF]; NF] = spd(rng, nv);
    let s: [[f64; NX]; NF] = block(rng, nv, NX);
    let lin = |r: &[[f64; NF]; NF], s: &[[f64; NX]; NF]| {
        let mut l = *r;
        assert!(cholesky(nv, &mut l));
        let mut k = *s;
        cholesky_solve_cols(nv, NX, &l, &mut k);
        k
    };
    // Exact size.
    let r_exact: SMatrix<f64, N, N> = to_na(&r);
    let s_exact: SMatrix<f64, N, NX> = to_na(&s);
    let na_exact = |r: SMatrix<f64, N, N>, s: SMatrix<f64, N, NX>| {
        let mut k = s;
        Cholesky::new(r).unwrap().solve_mut(&mut k);
        k
    };
    // Capacity NF, the inactive part identity (rows of the right-hand side zero).
    let mut r_pad: SMatrix<f64, NF, NF> = to_na(&r);
    for i in nv..NF {
        r_pad[(i, i)] = 1.0;
    }
    let s_pad: SMatrix<f64, NF, NX> = to_na(&s);
    let na_pad = |r: SMatrix<f64, NF, NF>, s: SMatrix<f64, NF, NX>| {
        let mut k = s;
        Cholesky::new(r).unwrap().solve_mut(&mut k);
        k
    };
    let k = lin(&r, &s);
    close(&k[..nv], &na_exact(r_exact, s_exact), "riccati cholesky, exact");
    close(&k, &na_pad(r_pad, s_pad), "riccati cholesky, padded");

    let mut g = c.benchmark_group(format!("riccati_chol_nv{nv}"));
    g.bench_function("linalg", |b| {
        b.iter(|| black_box(lin(black_box(&r), black_box(&s))))
    });
    if nv < NF {
        g.bench_function("nalgebra_padded", |b| {
            b.iter(|| black_box(na_pad(black_box(r_pad), black_box(s_pad))))
        });
    }
    g.bench_function("nalgebra_exact", |b| {
        b.iter(|| black_box(na_exact(black_box(r_exact), black_box(s_exact))))
    });
    g.finish();
}

/// WBC: `cholesky(nz, Φ)` and one `cholesky_solve` on capacity-`NW` blocks, `nz = NW − NE`.
fn wbc_cholesky(c: &mut Criterion, rng: &mut Lcg) {
    const NZ: usize = NW - NE;
    let phi: [[f64; NW]; NW] = spd(rng, NZ);
    let mut rhs = [0.0; NW];
    for e in rhs.iter_mut().take(NZ) {
        *e = rng.next();
    }
    let lin = |phi: &[[f64; NW]; NW], rhs: &[f64; NW]| {
        let mut l = *phi;
        assert!(cholesky(NZ, &mut l));
        let mut x = *rhs;
        cholesky_solve(NZ, &l, &mut x);
        x
    };
    let p_exact: SMatrix<f64, NZ, NZ> = to_na(&phi);
    let r_exact = SVector::<f64, NZ>::from_fn(|i, _| rhs[i]);
    let mut p_pad: SMatrix<f64, NW, NW> = to_na(&phi);
    for i in NZ..NW {
        p_pad[(i, i)] = 1.0;
    }
    let r_pad = SVector::<f64, NW>::from_fn(|i, _| rhs[i]);
    let na_exact = |p: SMatrix<f64, NZ, NZ>, r: SVector<f64, NZ>| {
        let mut x = r;
        Cholesky::new(p).unwrap().solve_mut(&mut x);
        x
    };
    let na_pad = |p: SMatrix<f64, NW, NW>, r: SVector<f64, NW>| {
        let mut x = r;
        Cholesky::new(p).unwrap().solve_mut(&mut x);
        x
    };
    let x = lin(&phi, &rhs);
    let col = |v: &[f64]| -> Vec<[f64; 1]> { v.iter().map(|e| [*e]).collect() };
    close(&col(&x[..NZ]), &na_exact(p_exact, r_exact), "wbc cholesky, exact");
    close(&col(&x), &na_pad(p_pad, r_pad), "wbc cholesky, padded");

    let mut g = c.benchmark_group("wbc_chol_nz12");
    g.bench_function("linalg", |b| {
        b.iter(|| black_box(lin(black_box(&phi), black_box(&rhs))))
    });
    g.bench_function("nalgebra_padded", |b| {
        b.iter(|| black_box(na_pad(black_box(p_pad), black_box(r_pad))))
    });
    g.bench_function("nalgebra_exact", |b| {
        b.iter(|| black_box(na_exact(black_box(p_exact), black_box(r_exact))))
    });
    g.finish();
}

/// `out = a[..NX][..m]ᵀ · p`, its operands hidden from the optimizer: the timed product.
fn product<const CA: usize>(
    simd: Simd,
    part: Part,
    m: usize,
    a: &[[f64; CA]],
    p: &[[f64; NX]; NX],
    out: &mut [[f64; NX]],
) {
    gemm::mul_tn(
        simd,
        part,
        m,
        NX,
        NX,
        black_box(a),
        black_box(p),
        black_box(out),
        false,
    )
}

/// `c[..M][..NX] = a[..NX][..M]ᵀ · b[..NX][..NX]` with `a` of capacity `NF` columns (`B'ᵀ P` at `M = nv`,
/// `A'ᵀ P` at `M = NX`). `sparse` gives `a` the structure under forward Euler that `mul_tn` skips: the
/// position and attitude rows (six of every twelve) zero in `B'`, two nonzeros each in `A'`.
fn riccati_tn<const M: usize, const CA: usize>(c: &mut Criterion, rng: &mut Lcg, sparse: bool) {
    let mut a: [[f64; CA]; NX] = block(rng, NX, M);
    if sparse {
        for (i, row) in a.iter_mut().enumerate() {
            if i % 12 < 6 {
                *row = [0.0; CA];
                if M == NX {
                    // A' = I + dt ∂f/∂x: a position or attitude row is its identity entry and a velocity's.
                    row[i] = 1.0;
                    row[i + 6] = 0.002;
                }
            }
        }
    }
    let p: [[f64; NX]; NX] = block(rng, NX, NX);
    let mut out = [[0.0; NX]; CA];
    gemm::mul_tn(Simd::Portable, Part::Full, M, NX, NX, &a, &p, &mut out, false);
    let mut fast = [[0.0; NX]; CA];
    gemm::mul_tn(Simd::detect(), Part::Full, M, NX, NX, &a, &p, &mut fast, false);
    close(&fast[..M], &to_na::<M, NX, NX>(&out), "tn paths");
    // Fixed at the exact size.
    let a_fix: SMatrix<f64, NX, M> = to_na(&a);
    let p_na: SMatrix<f64, NX, NX> = to_na(&p);
    let mut c_fix = SMatrix::<f64, M, NX>::zeros();
    c_fix.gemm_tr(1.0, &a_fix, &p_na, 0.0);
    close(&out[..M], &c_fix, "tn fixed");
    // Views of the active part of capacity storage.
    let a_cap: SMatrix<f64, NX, CA> = to_na(&a);
    let mut c_cap = SMatrix::<f64, CA, NX>::zeros();
    c_cap
        .view_mut((0, 0), (M, NX))
        .gemm_tr(1.0, &a_cap.view((0, 0), (NX, M)), &p_na, 0.0);
    close(&out, &c_cap, "tn view");

    let name = format!("riccati_tn_{M}x{NX}x{NX}{}", if sparse { "_sparse" } else { "" });
    let mut g = c.benchmark_group(name);
    for simd in [Simd::Portable, Simd::detect()] {
        g.bench_function(format!("gemm_{simd:?}"), |b| {
            b.iter(|| product(simd, Part::Full, M, &a, &p, &mut out))
        });
    }
    g.bench_function("nalgebra_fixed", |b| {
        b.iter(|| black_box(&mut c_fix).gemm_tr(1.0, black_box(&a_fix), black_box(&p_na), 0.0))
    });
    g.bench_function("nalgebra_view", |b| {
        b.iter(|| {
            let m = black_box(M);
            black_box(&mut c_cap).view_mut((0, 0), (m, NX)).gemm_tr(
                1.0,
                &black_box(&a_cap).view((0, 0), (NX, m)),
                black_box(&p_na),
                0.0,
            )
        })
    });
    g.finish();
}

/// The WBC's equality elimination: QR of `Aᵀ` (30 × 18), the full `Qᵀ`, and `x_p = Y R⁻ᵀ b`.
fn wbc_qr(c: &mut Criterion, rng: &mut Lcg) {
    let mut qp = Box::new(DenseQp::<NW, NE, NI>::new());
    qp.reset(NE, 0);
    qp.a = block(rng, NE, NW);
    for e in qp.b.iter_mut() {
        *e = rng.next();
    }
    let at = SMatrix::<f64, NW, NE>::from_fn(|i, j| qp.a[j][i]);
    let bv = SVector::<f64, NE>::from_fn(|i, _| qp.b[i]);
    let na = |at: SMatrix<f64, NW, NE>, b: SVector<f64, NE>| {
        let qr = at.qr();
        let mut qt = SMatrix::<f64, NW, NW>::identity();
        qr.q_tr_mul(&mut qt);
        let mut u = b;
        assert!(qr.r().tr_solve_upper_triangular_mut(&mut u));
        let xp = qt.fixed_rows::<NE>(0).tr_mul(&u);
        (qt, xp)
    };
    let (qt_na, xp_na) = na(at, bv);
    let (qt, xp) = qp.eliminate_equalities_alone().unwrap();
    // x_p is the minimum-norm solution (unique); the null-space bases may differ by an orthogonal map, so
    // compare their projectors Z Zᵀ.
    let xp_rows: Vec<[f64; 1]> = xp.iter().map(|e| [*e]).collect();
    close(&xp_rows, &xp_na, "qr x_p");
    let z_na = qt_na.fixed_rows::<{ NW - NE }>(NE).transpose();
    let proj_na = z_na * z_na.transpose();
    let proj: Vec<[f64; NW]> = (0..NW)
        .map(|i| core::array::from_fn(|j| (NE..NW).map(|k| qt[k][i] * qt[k][j]).sum::<f64>()))
        .collect();
    close(&proj, &proj_na, "qr null-space projector");

    let mut g = c.benchmark_group("wbc_qr_30x18");
    g.bench_function("dense_qp", |b| {
        b.iter(|| black_box(black_box(&mut qp).eliminate_equalities_alone().is_some()))
    });
    g.bench_function("nalgebra", |b| {
        b.iter(|| black_box(na(black_box(at), black_box(bv))))
    });
    g.finish();
}

fn main() {
    let mut c = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let mut rng = Lcg(0x5eed);
    riccati_cholesky::<24>(&mut c, &mut rng);
    riccati_cholesky::<12>(&mut c, &mut rng);
    wbc_cholesky(&mut c, &mut rng);
    riccati_tn::<24, NF>(&mut c, &mut rng, false);
    riccati_tn::<24, NF>(&mut c, &mut rng, true);
    riccati_tn::<12, NF>(&mut c, &mut rng, false);
    riccati_tn::<NX, NX>(&mut c, &mut rng, false);
    riccati_tn::<NX, NX>(&mut c, &mut rng, true);
    wbc_qr(&mut c, &mut rng);
    c.final_summary();
    rates(&mut rng);
}

/// Multiply-adds per second of ten independent 4-wide FMA chains: what one core can issue.
#[cfg(target_arch = "x86_64")]
fn fma_peak_gflops() -> Option<f64> {
    use std::arch::x86_64::{_mm256_fmadd_pd, _mm256_set1_pd, _mm256_storeu_pd};
    #[target_feature(enable = "avx2,fma")]
    unsafe fn chains(n: usize) -> f64 {
        let (a, b) = (_mm256_set1_pd(0.999_999), _mm256_set1_pd(1e-9));
        let mut acc = [_mm256_set1_pd(1.0); 10];
        for _ in 0..n {
            for x in acc.iter_mut() {
                *x = _mm256_fmadd_pd(*x, a, b);
            }
        }
        let mut out = [0.0; 4];
        let mut sum = 0.0;
        for x in acc {
            // SAFETY: `out` holds four values.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), x) };
            sum += out.iter().sum::<f64>();
        }
        sum
    }
    if Simd::detect() != Simd::Avx2Fma {
        return None;
    }
    let n = 20_000_000;
    let best = (0..5)
        .map(|_| {
            let t = std::time::Instant::now();
            // SAFETY: the CPU has AVX2 and FMA (detected above).
            black_box(unsafe { chains(black_box(n)) });
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    Some(2.0 * 4.0 * 10.0 * n as f64 / best / 1e9)
}

#[cfg(not(target_arch = "x86_64"))]
fn fma_peak_gflops() -> Option<f64> {
    None
}

/// The products' GFLOP/s (2 flops per multiply-add, best of five runs of 2,000) and their fraction of the
/// FMA peak, printed after criterion.
fn rates(rng: &mut Lcg) {
    let peak = fma_peak_gflops();
    match peak {
        Some(p) => println!("FMA peak (10 chains of 4-wide FMA, one core): {p:.1} GFLOP/s"),
        None => println!("FMA peak: no AVX2 + FMA on this CPU"),
    }
    let a: [[f64; NX]; NX] = block(rng, NX, NX);
    let p: [[f64; NX]; NX] = block(rng, NX, NX);
    let mut out = [[0.0; NX]; NX];
    println!(
        "{:<28} {:>9} {:>9} {:>8}",
        "dense product", "us", "GFLOP/s", "of peak"
    );
    for (m, part) in [(NF, Part::Full), (NX, Part::Full), (NX, Part::Upper)] {
        for simd in [Simd::Portable, Simd::detect()] {
            let best = (0..5)
                .map(|_| {
                    let t = std::time::Instant::now();
                    for _ in 0..2000 {
                        product(simd, part, m, &a, &p, &mut out);
                    }
                    t.elapsed().as_secs_f64() / 2000.0
                })
                .fold(f64::INFINITY, f64::min);
            let fma = if part == Part::Upper {
                NX * (NX + 1) / 2 * NX
            } else {
                m * NX * NX
            };
            let gflops = 2.0 * fma as f64 / best / 1e9;
            let of_peak = peak.map_or(String::from("-"), |p| format!("{:.0} %", 100.0 * gflops / p));
            println!(
                "{:<28} {:>9.2} {:>9.1} {:>8}",
                format!("{m}x{NX}x{NX} {part:?} {simd:?}"),
                best * 1e6,
                gflops,
                of_peak
            );
        }
    }
}
