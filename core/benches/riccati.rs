//! Criterion benchmark: one Riccati stage update in the classical form the NMPC uses today against the
//! square-root form of HPIPM (Frison's "Riccati recursion, square-root version", the cost-to-go kept as
//! its Cholesky factor), on the solver's stage sizes and its own kernels. It measures issue 13's lever
//! "square-root Riccati as in HPIPM" before any change to the solver: the solver is not touched.
//!
//! Sizes: `NX` = 36 states (three bodies × (position, attitude, velocity, angular velocity)), `nv` = 24
//! active inputs (all eight feet in stance) and 12 (a trot), capacity `NF` = 24. Per stage, with
//! `P = P_{k+1}`:
//!
//! * classical (`kkt.rs`, `Scratch::factor_inputs` then `Scratch::cost_to_go`, the same calls in the same
//!   order, copied here because they are private): `R̂ = R + B'ᵀ P B'`, `Ŝ = S + B'ᵀ P A'`, `chol(R̂)`,
//!   `K = −R̂⁻¹ Ŝ`, `P_k = Q + A'ᵀ P A' + Ŝᵀ K` (upper triangle, packed);
//! * square root: `P = L Lᵀ`, `M = Lᵀ [B' A']` (`mul_tn` with `a = L`, whose zero triangle the tiles and
//!   the row updates skip), `H = [R S; Sᵀ Q] + Mᵀ M` (upper triangle, mirrored), `chol(H)` of the
//!   `(nv + 36)`-square (`linalg::cholesky`, capacity 60). `H = [L_uu 0; L_xu L_k] [L_uu 0; L_xu L_k]ᵀ`:
//!   `L_k L_kᵀ = P_k`, and `K = −L_uu⁻ᵀ L_xuᵀ` (the solves would use `L_uu`, `L_xu` directly). Timed with
//!   `L` given (in a recursion it is the previous stage's `L_k`, for free) and with the Cholesky of the
//!   packed `P` included (fed as the classical form is);
//! * square root, blocked (not in the brief's list, added for what it shows): the same factor from the
//!   blocks, `chol(R̂)` (`nv`), `L_xuᵀ = L_uu⁻¹ Ŝ`, `chol(Q̂ − L_xu L_xuᵀ)` (36), so the big scalar
//!   Cholesky becomes a product the tiles run and two small factorizations; `L` given.
//!
//! Operands as the solver has them: `A'` the identity plus the kinematic rows (position: `ts` on its
//! velocity; attitude: `ts ×` a dense 3 × 3 on its angular velocity) and dense velocity and angular
//! velocity rows (the wrench elimination couples the bodies there); `B'` zero on position and attitude
//! rows (forward Euler), dense on the others; `Q` diagonal plus a PSD 4 × 4 barrier block per body; `R`
//! diagonal plus a PSD 3 × 3 friction block per stance foot; `S` small and dense; `P` a random SPD.
//! Every form is first checked against the classical one (`P_k` and `K` to 1e-10 relative) on both
//! paths; the run panics otherwise.
//!
//! After criterion the bench prints a table per case: each form's median and best time from its own loop
//! (21 runs of about 2 ms each, the forms' runs alternating, so that another job's load falls on all of
//! them alike; criterion times one form after another, and on a shared machine its medians, printed
//! beside, can drift between forms), the ratio to the classical form, eight stages' worth, and the dense
//! flop count of the kernels (zeros the kernels skip not subtracted: the times say what the skipping is
//! worth). Then both forms' steps one by one, with the alternatives measured for the square-root form's
//! product (`L` dense, `[B' A']ᵀ L` transposed) and its syrk (full). Built with `--features flops` the
//! table also gives the flops the kernels counted (skipped zeros excluded); the counter changes how the
//! tiles compile, so time without it.
//!
//! Run: `cargo bench -p tandem-core --bench riccati` (short: append
//! `-- --warm-up-time 1 --measurement-time 3`).

use criterion::Criterion;
use std::hint::black_box;
use std::time::{Duration, Instant};
use tandem_core::math::flops;
use tandem_core::math::gemm::{self, Part, Simd};
use tandem_core::math::linalg::{
    cholesky, cholesky_solve_cols, pack_lower, pack_upper, packed_len, transpose_into, unpack_symmetric,
};

const NX: usize = 36;
const NF: usize = 24;
/// Capacity of the square-root form's stage Hessian `[u; x]`.
const NH: usize = NF + NX;
/// Entries of the packed `P`.
const NP: usize = packed_len(NX);
/// Sample period of the NMPC (forward Euler).
const TS: f64 = 1.0 / 60.0;
/// Stages of the horizon (`model::problem::HORIZON`).
const HORIZON: usize = 8;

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

/// One stage's data as the Riccati step receives it.
struct Stage {
    ap: [[f64; NX]; NX],
    bp: [[f64; NF]; NX],
    q: [[f64; NX]; NX],
    r: [[f64; NF]; NF],
    s: [[f64; NX]; NF],
    /// `P_{k+1}`, upper triangle packed by rows (what the solver keeps).
    p_next: [f64; NP],
    /// Its Cholesky factor, zero above the diagonal (what the square-root form would keep).
    l_next: [[f64; NX]; NX],
}

/// Adds `w g gᵀ` for the `g` of `cols` random columns on the indices `idx` (a PSD block).
fn add_psd<const C: usize>(rng: &mut Lcg, a: &mut [[f64; C]], idx: &[usize], cols: usize, w: f64) {
    let g: Vec<Vec<f64>> = idx
        .iter()
        .map(|_| (0..cols).map(|_| rng.next()).collect())
        .collect();
    for (r, &i) in idx.iter().enumerate() {
        for (c, &j) in idx.iter().enumerate() {
            a[i][j] += w * (0..cols).map(|l| g[r][l] * g[c][l]).sum::<f64>();
        }
    }
}

fn stage(rng: &mut Lcg, nv: usize) -> Stage {
    let mut ap = [[0.0; NX]; NX];
    let mut bp = [[0.0; NF]; NX];
    for b in 0..3 {
        let o = 12 * b;
        for r in 0..3 {
            // Position: p⁺ = p + ts v.
            ap[o + r][o + r] = 1.0;
            ap[o + r][o + 6 + r] = TS;
            // Attitude: θ⁺ = θ + ts E(θ) ω, E dense 3 × 3 near the identity.
            ap[o + 3 + r][o + 3 + r] = 1.0;
            for c in 0..3 {
                ap[o + 3 + r][o + 9 + c] = TS * (if r == c { 1.0 } else { 0.0 } + 0.3 * rng.next());
            }
        }
        // Velocity and angular velocity: identity plus the wrench elimination's dense coupling; the inputs
        // (forces) move only these rows.
        for i in o + 6..o + 12 {
            for j in 0..NX {
                ap[i][j] = if i == j { 1.0 } else { 0.0 } + TS * rng.next();
            }
            for v in 0..nv {
                bp[i][v] = TS * rng.next();
            }
        }
    }
    let mut q = [[0.0; NX]; NX];
    for i in 0..NX {
        q[i][i] = 1.5 + rng.next();
    }
    for b in 0..3 {
        // A barrier block in a body's planar coordinates (x, y, yaw, ẋ).
        let o = 12 * b;
        add_psd(rng, &mut q, &[o, o + 1, o + 5, o + 6], 2, 5.0);
    }
    let mut r = [[0.0; NF]; NF];
    for i in 0..nv {
        r[i][i] = 1e-2 * (1.5 + rng.next());
    }
    for f in 0..nv / 3 {
        add_psd(rng, &mut r, &[3 * f, 3 * f + 1, 3 * f + 2], 2, 1e-2);
    }
    let mut s = [[0.0; NX]; NF];
    for row in s.iter_mut().take(nv) {
        for e in row.iter_mut() {
            *e = 1e-2 * rng.next();
        }
    }
    // P = G Gᵀ / NX + I: symmetric positive definite, condition number of a few tens.
    let g: [[f64; NX]; NX] = core::array::from_fn(|_| core::array::from_fn(|_| rng.next()));
    let mut p = [[0.0; NX]; NX];
    for i in 0..NX {
        for j in 0..NX {
            p[i][j] =
                (0..NX).map(|l| g[i][l] * g[j][l]).sum::<f64>() / NX as f64 + if i == j { 1.0 } else { 0.0 };
        }
    }
    let mut p_next = [0.0; NP];
    pack_upper(NX, &p, &mut p_next);
    let mut l_next = [[0.0; NX]; NX];
    unpack_lower(&p_next, &mut l_next);
    assert!(cholesky(NX, &mut l_next), "P is not positive definite");
    Stage {
        ap,
        bp,
        q,
        r,
        s,
        p_next,
        l_next,
    }
}

/// The lower triangle of the symmetric `P` packed by [`pack_upper`] (entries above the diagonal left as
/// they are: zero in the square-root form's buffers).
fn unpack_lower(p: &[f64; NP], l: &mut [[f64; NX]; NX]) {
    let mut o = 0;
    for j in 0..NX {
        for (i, e) in p[o..o + NX - j].iter().enumerate() {
            l[j + i][j] = *e;
        }
        o += NX - j;
    }
}

/// The solver's scratch and stored blocks that its Riccati step touches (`kkt.rs`, `Scratch` and
/// `StageFactor`).
struct Classical {
    q: [[f64; NX]; NX],
    s: [[f64; NX]; NF],
    r: [[f64; NF]; NF],
    p: [[f64; NX]; NX],
    pb: [[f64; NF]; NX],
    t: [[f64; NX]; NX],
    chol: [[f64; NF]; NF],
    k: [[f64; NX]; NF],
    rchol: [f64; packed_len(NF)],
    p_prev: [f64; NP],
}

impl Classical {
    fn new() -> Box<Self> {
        Box::new(Classical {
            q: [[0.0; NX]; NX],
            s: [[0.0; NX]; NF],
            r: [[0.0; NF]; NF],
            p: [[0.0; NX]; NX],
            pb: [[0.0; NF]; NX],
            t: [[0.0; NX]; NX],
            chol: [[0.0; NF]; NF],
            k: [[0.0; NX]; NF],
            rchol: [0.0; packed_len(NF)],
            p_prev: [0.0; NP],
        })
    }
}

/// The classical stage update, `Scratch::factor_inputs` and `Scratch::cost_to_go` (`has_state`) call for
/// call, after the stage's `Q`, `R`, `S` are put where the solver has built them. False if `R̂` is not
/// positive definite even shifted.
fn classical(simd: Simd, w: &mut Classical, x: &Stage, nv: usize) -> bool {
    w.q = x.q;
    w.r = x.r;
    w.s = x.s;
    let ap = &x.ap;
    // factor_inputs
    unpack_symmetric(NX, &x.p_next, &mut w.p);
    gemm::mul_tn(simd, Part::Full, nv, NX, NX, &x.bp, &w.p, &mut w.t, false);
    transpose_into(nv, NX, &w.t, &mut w.pb);
    gemm::mul_tn(simd, Part::Full, nv, nv, NX, &x.bp, &w.pb, &mut w.r, true);
    gemm::mul_tn(simd, Part::Full, NX, NX, NX, ap, &w.p, &mut w.t, false);
    transpose_into(NX, NX, &w.t, &mut w.p);
    gemm::mul_tn(simd, Part::Full, nv, NX, NX, &x.bp, &w.p, &mut w.s, true);
    let dmax = (0..nv).fold(0.0_f64, |m, i| m.max(w.r[i][i].abs()));
    let mut shift = 0.0;
    loop {
        w.chol = w.r;
        for i in 0..nv {
            w.chol[i][i] += shift;
        }
        if cholesky(nv, &mut w.chol) {
            break;
        }
        shift = if shift == 0.0 {
            1e-14 * (1.0 + dmax)
        } else {
            shift * 100.0
        };
        if shift.is_nan() || shift >= 1e-4 * (1.0 + dmax) {
            return false;
        }
    }
    pack_lower(nv, &w.chol, &mut w.rchol);
    // cost_to_go
    for v in 0..nv {
        w.k[v] = w.s[v];
    }
    cholesky_solve_cols(nv, NX, &w.chol, &mut w.k);
    for row in w.k.iter_mut().take(nv) {
        for e in row.iter_mut() {
            *e = -*e;
        }
    }
    let q = &mut w.q;
    for i in 0..NX {
        for j in i..NX {
            q[i][j] = 0.5 * (q[i][j] + q[j][i]);
        }
    }
    gemm::mul_tn(simd, Part::Upper, NX, NX, NX, ap, &w.p, q, true);
    gemm::mul_tn(simd, Part::Upper, NX, NX, nv, &w.s, &w.k, q, true);
    pack_upper(NX, q, &mut w.p_prev);
    true
}

/// The square-root form's blocks.
struct Sqrt {
    /// `[B' A']`.
    ba: [[f64; NH]; NX],
    /// `M = Lᵀ [B' A']`.
    m: [[f64; NH]; NX],
    /// `H`, then its Cholesky factor (lower triangle).
    h: [[f64; NH]; NH],
    /// Stored as the solver would: `L_uu` packed (as `rchol`), `L_xu`, and `L_k` for the next stage (zero
    /// above the diagonal, so its products skip the triangle).
    rchol: [f64; packed_len(NF)],
    lxu: [[f64; NF]; NX],
    l_prev: [[f64; NX]; NX],
    // The blocked variant's blocks: M's two parts, R̂, Ŝ (then L_uu⁻¹ Ŝ and its negative), Q̂.
    mb: [[f64; NF]; NX],
    ma: [[f64; NX]; NX],
    r: [[f64; NF]; NF],
    s: [[f64; NX]; NF],
    ns: [[f64; NX]; NF],
    q: [[f64; NX]; NX],
}

impl Sqrt {
    fn new() -> Box<Self> {
        Box::new(Sqrt {
            ba: [[0.0; NH]; NX],
            m: [[0.0; NH]; NX],
            h: [[0.0; NH]; NH],
            rchol: [0.0; packed_len(NF)],
            lxu: [[0.0; NF]; NX],
            l_prev: [[0.0; NX]; NX],
            mb: [[0.0; NF]; NX],
            ma: [[0.0; NX]; NX],
            r: [[0.0; NF]; NF],
            s: [[0.0; NX]; NF],
            ns: [[0.0; NX]; NF],
            q: [[0.0; NX]; NX],
        })
    }
}

/// `[B' A']` into `ba` and the upper triangle of `[R S; · Q]` into `h` (the copies a solver built around
/// this form would avoid by forming the blocks in place; timed here, as the classical form's input copies
/// are).
fn sqrt_operands(w: &mut Sqrt, x: &Stage, nv: usize) {
    let n = nv + NX;
    for i in 0..NX {
        w.ba[i][..nv].copy_from_slice(&x.bp[i][..nv]);
        w.ba[i][nv..n].copy_from_slice(&x.ap[i]);
    }
    for i in 0..nv {
        w.h[i][i..nv].copy_from_slice(&x.r[i][i..nv]);
        w.h[i][nv..n].copy_from_slice(&x.s[i]);
    }
    // Q is symmetric: its upper triangle is sym(Q).
    for i in 0..NX {
        w.h[nv + i][nv + i..n].copy_from_slice(&x.q[i][i..]);
    }
}

/// `H`'s lower triangle from its upper one (the leading `n × n` block).
fn mirror<const C: usize>(n: usize, h: &mut [[f64; C]]) {
    for i in 0..n {
        for j in 0..i {
            h[i][j] = h[j][i];
        }
    }
}

/// `H`'s factor stored as the solver would keep it.
fn sqrt_store(w: &mut Sqrt, nv: usize) {
    pack_lower(nv, &w.h, &mut w.rchol);
    for i in 0..NX {
        let row = &w.h[nv + i];
        w.lxu[i][..nv].copy_from_slice(&row[..nv]);
        w.l_prev[i][..=i].copy_from_slice(&row[nv..=nv + i]);
    }
}

/// The square-root stage update from the factor `l` of `P_{k+1}` (zero above its diagonal). False if `H`
/// is not positive definite.
fn sqrt_stage(simd: Simd, w: &mut Sqrt, x: &Stage, l: &[[f64; NX]; NX], nv: usize) -> bool {
    let n = nv + NX;
    sqrt_operands(w, x, nv);
    gemm::mul_tn(simd, Part::Full, NX, n, NX, l, &w.ba, &mut w.m, false);
    gemm::mul_tn(simd, Part::Upper, n, n, NX, &w.m, &w.m, &mut w.h, true);
    mirror(n, &mut w.h);
    if !cholesky(n, &mut w.h) {
        return false;
    }
    sqrt_store(w, nv);
    true
}

/// [`sqrt_stage`] fed with the packed `P_{k+1}`, its Cholesky factor formed first in `lp` (zero above the
/// diagonal).
fn sqrt_stage_chol(simd: Simd, w: &mut Sqrt, lp: &mut [[f64; NX]; NX], x: &Stage, nv: usize) -> bool {
    unpack_lower(&x.p_next, lp);
    if !cholesky(NX, lp) {
        return false;
    }
    sqrt_stage(simd, w, x, lp, nv)
}

/// `L y = b` in place for the `m` columns of `b[..n]` (the forward half of `cholesky_solve_cols`).
fn forward_cols<const C: usize, const CB: usize>(n: usize, m: usize, l: &[[f64; C]], b: &mut [[f64; CB]]) {
    for i in 0..n {
        for k in 0..i {
            let lik = l[i][k];
            if lik != 0.0 {
                let (head, tail) = b.split_at_mut(i);
                for (x, y) in tail[0][..m].iter_mut().zip(&head[k][..m]) {
                    *x -= lik * y;
                }
            }
        }
        let inv = 1.0 / l[i][i];
        for x in b[i][..m].iter_mut() {
            *x *= inv;
        }
    }
}

/// `Lᵀ y = b` in place for the `m` columns of `b[..n]` (the backward half of `cholesky_solve_cols`).
fn backward_cols<const C: usize, const CB: usize>(n: usize, m: usize, l: &[[f64; C]], b: &mut [[f64; CB]]) {
    for i in (0..n).rev() {
        for k in i + 1..n {
            let lki = l[k][i];
            if lki != 0.0 {
                let (head, tail) = b.split_at_mut(k);
                for (x, y) in head[i][..m].iter_mut().zip(&tail[0][..m]) {
                    *x -= lki * y;
                }
            }
        }
        let inv = 1.0 / l[i][i];
        for x in b[i][..m].iter_mut() {
            *x *= inv;
        }
    }
}

/// The square-root factor by blocks: `M_B = Lᵀ B'`, `M_A = Lᵀ A'`, `R̂`, `Ŝ`, `Q̂` by the tiles,
/// `L_uu = chol(R̂)`, `Y = L_xuᵀ = L_uu⁻¹ Ŝ`, `L_k = chol(Q̂ − Yᵀ Y)`. Stores `L_uu` packed, `L_xu` and
/// `L_k` as [`sqrt_stage`] does.
fn sqrt_blocked(simd: Simd, w: &mut Sqrt, x: &Stage, l: &[[f64; NX]; NX], nv: usize) -> bool {
    w.q = x.q;
    w.r = x.r;
    w.s = x.s;
    gemm::mul_tn(simd, Part::Full, NX, nv, NX, l, &x.bp, &mut w.mb, false);
    gemm::mul_tn(simd, Part::Full, NX, NX, NX, l, &x.ap, &mut w.ma, false);
    gemm::mul_tn(simd, Part::Full, nv, nv, NX, &w.mb, &w.mb, &mut w.r, true);
    gemm::mul_tn(simd, Part::Full, nv, NX, NX, &w.mb, &w.ma, &mut w.s, true);
    gemm::mul_tn(simd, Part::Upper, NX, NX, NX, &w.ma, &w.ma, &mut w.q, true);
    if !cholesky(nv, &mut w.r) {
        return false;
    }
    forward_cols(nv, NX, &w.r, &mut w.s);
    for v in 0..nv {
        for j in 0..NX {
            w.ns[v][j] = -w.s[v][j];
        }
    }
    gemm::mul_tn(simd, Part::Upper, NX, NX, nv, &w.ns, &w.s, &mut w.q, true);
    mirror(NX, &mut w.q);
    if !cholesky(NX, &mut w.q) {
        return false;
    }
    pack_lower(nv, &w.r, &mut w.rchol);
    for i in 0..NX {
        for v in 0..nv {
            w.lxu[i][v] = w.s[v][i];
        }
        w.l_prev[i][..=i].copy_from_slice(&w.q[i][..=i]);
    }
    true
}

/// `max |a − b| / max |b|` over the leading `r × c` blocks.
fn rel_err<const C: usize>(r: usize, c: usize, a: &[[f64; C]], b: &[[f64; C]]) -> f64 {
    let (mut d, mut s) = (0.0_f64, 0.0_f64);
    for i in 0..r {
        for j in 0..c {
            d = d.max((a[i][j] - b[i][j]).abs());
            s = s.max(b[i][j].abs());
        }
    }
    d / s
}

/// `P_k = L_k L_kᵀ` and `K = −L_uu⁻ᵀ L_xuᵀ` from the stored factor.
fn sqrt_result(w: &Sqrt, nv: usize) -> ([[f64; NX]; NX], [[f64; NX]; NF]) {
    let mut p = [[0.0; NX]; NX];
    for i in 0..NX {
        for j in 0..NX {
            p[i][j] = (0..=i.min(j)).map(|l| w.l_prev[i][l] * w.l_prev[j][l]).sum();
        }
    }
    // H_ux = Ŝ = L_uu L_xuᵀ, so K = −R̂⁻¹ Ŝ = −L_uu⁻ᵀ L_uu⁻¹ Ŝ = −L_uu⁻ᵀ L_xuᵀ.
    let mut luu = [[0.0; NF]; NF];
    let mut o = 0;
    for i in 0..nv {
        luu[i][..=i].copy_from_slice(&w.rchol[o..=o + i]);
        o += i + 1;
    }
    let mut k = [[0.0; NX]; NF];
    transpose_into(NX, nv, &w.lxu, &mut k);
    backward_cols(nv, NX, &luu, &mut k);
    for row in k.iter_mut().take(nv) {
        for e in row.iter_mut() {
            *e = -*e;
        }
    }
    (p, k)
}

/// A square-root variant's stage update (false: not positive definite).
type SqrtForm = fn(Simd, &mut Sqrt, &Stage, usize) -> bool;

/// Runs every form once on `simd` and panics unless each gives the classical `P_k` and `K` to 1e-10
/// relative. Returns the worst errors (`P_k`, `K`) per square-root variant.
fn check(simd: Simd, x: &Stage, nv: usize) -> [(f64, f64); 3] {
    let mut c = Classical::new();
    assert!(
        classical(simd, &mut c, x, nv),
        "classical: R̂ not positive definite"
    );
    let mut pc = [[0.0; NX]; NX];
    unpack_symmetric(NX, &c.p_prev, &mut pc);
    let variants: [(&str, SqrtForm); 3] = [
        ("sqrt (L given)", |s, w, x, nv| sqrt_stage(s, w, x, &x.l_next, nv)),
        ("sqrt (with chol of P)", |s, w, x, nv| {
            sqrt_stage_chol(s, w, &mut [[0.0; NX]; NX], x, nv)
        }),
        ("sqrt blocked (L given)", |s, w, x, nv| {
            sqrt_blocked(s, w, x, &x.l_next, nv)
        }),
    ];
    variants.map(|(name, f)| {
        let mut w = Sqrt::new();
        assert!(f(simd, &mut w, x, nv), "{name}: H not positive definite");
        let (p, k) = sqrt_result(&w, nv);
        let (ep, ek) = (rel_err(NX, NX, &p, &pc), rel_err(nv, NX, &k, &c.k));
        assert!(
            ep <= 1e-10 && ek <= 1e-10,
            "{name}, nv {nv}, {simd:?}: L_k L_kᵀ vs classical P_k {ep:e}, K vs classical K {ek:e} (relative)"
        );
        (ep, ek)
    })
}

fn group(c: &mut Criterion, x: &Stage, nv: usize, simd: Simd) {
    let (mut cl, mut sq, mut lp) = (Classical::new(), Sqrt::new(), Box::new([[0.0; NX]; NX]));
    let mut g = c.benchmark_group(format!("riccati_nv{nv}_{simd:?}"));
    g.bench_function("classical", |b| {
        b.iter(|| black_box(classical(simd, &mut cl, black_box(x), nv)))
    });
    g.bench_function("sqrt (L given)", |b| {
        b.iter(|| black_box(sqrt_stage(simd, &mut sq, black_box(x), &x.l_next, nv)))
    });
    g.bench_function("sqrt (with chol of P)", |b| {
        b.iter(|| black_box(sqrt_stage_chol(simd, &mut sq, &mut lp, black_box(x), nv)))
    });
    g.bench_function("sqrt blocked (L given)", |b| {
        b.iter(|| black_box(sqrt_blocked(simd, &mut sq, black_box(x), &x.l_next, nv)))
    });
    g.finish();
}

/// Calls of `f` that take about 2 ms.
fn calibrate(f: &mut dyn FnMut()) -> usize {
    let t = Instant::now();
    f();
    ((2e-3 / t.elapsed().as_secs_f64().max(1e-9)) as usize).clamp(1, 100_000)
}

/// The median and the best over 21 runs (each about 2 ms of calls) of one call of each of `fs`, in µs.
/// The runs of the different `fs` alternate, so that a load that comes and goes on the machine falls on
/// all of them alike; the best run is the least disturbed by it (another job's load only adds time).
fn medians_us(fs: &mut [&mut dyn FnMut()]) -> Vec<(f64, f64)> {
    let iters: Vec<usize> = fs.iter_mut().map(|f| calibrate(*f)).collect();
    let mut runs = vec![Vec::new(); fs.len()];
    for _ in 0..21 {
        for ((f, n), r) in fs.iter_mut().zip(&iters).zip(runs.iter_mut()) {
            let t = Instant::now();
            for _ in 0..*n {
                f();
            }
            r.push(t.elapsed().as_secs_f64() / *n as f64);
        }
    }
    runs.into_iter()
        .map(|mut r| {
            r.sort_by(f64::total_cmp);
            (r[r.len() / 2] * 1e6, r[0] * 1e6)
        })
        .collect()
}

fn median_us(mut f: impl FnMut()) -> (f64, f64) {
    medians_us(&mut [&mut f])[0]
}

/// Criterion's median (µs) of `group/id` from its last run's `estimates.json`, if there is one (found
/// where criterion writes: `CRITERION_HOME`, else `CARGO_TARGET_DIR/criterion`, else next to the bench's
/// `target` directory).
fn criterion_median_us(group: &str, id: &str) -> Option<f64> {
    let home = std::env::var_os("CRITERION_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("CARGO_TARGET_DIR").map(|d| std::path::Path::new(&d).join("criterion")))
        .or_else(|| {
            let exe = std::env::current_exe().ok()?;
            Some(exe.parent()?.parent()?.parent()?.join("criterion"))
        })?;
    let text = std::fs::read_to_string(home.join(group).join(id).join("new/estimates.json")).ok()?;
    let median = &text[text.find("\"median\"")?..];
    let value = &median[median.find("\"point_estimate\":")? + "\"point_estimate\":".len()..];
    let end = value.find([',', '}'])?;
    value[..end].trim().parse::<f64>().ok().map(|ns| ns / 1e3)
}

/// Dense flop counts (a multiply-add is two; Cholesky `n³/3`, a two-sided solve `2 n² m`) of the forms'
/// kernels: `[classical, sqrt (L given), sqrt (with chol of P), sqrt blocked]`.
fn dense_flops(nv: usize) -> [usize; 4] {
    let (x, v) = (NX, nv);
    let tri = x * (x + 1) / 2;
    let classical = 2 * v * x * x
        + 2 * v * v * x
        + 2 * x * x * x
        + 2 * v * x * x
        + v * v * v / 3
        + 2 * v * v * x
        + 2 * tri * x
        + 2 * tri * v;
    let n = v + x;
    // M = Lᵀ[B' A'] counted dense (2·36·36·n; L's triangle is half of it), syrk upper, chol(n).
    let sqrt = 2 * x * x * n + n * (n + 1) * x + n * n * n / 3;
    let chol_p = x * x * x / 3;
    let blocked = 2 * x * x * n
        + 2 * v * v * x
        + 2 * v * x * x
        + 2 * tri * x
        + v * v * v / 3
        + v * v * x
        + 2 * tri * v
        + x * x * x / 3;
    [classical, sqrt, sqrt + chol_p, blocked]
}

/// The table printed after criterion: each case's median and flops, then the square-root form's steps.
fn table(x: &Stage, nv: usize, simd: Simd, errs: &[(f64, f64); 3]) {
    let (mut cl, mut sq, mut lp) = (Classical::new(), Sqrt::new(), Box::new([[0.0; NX]; NX]));
    let names = [
        "classical",
        "sqrt (L given)",
        "sqrt (with chol of P)",
        "sqrt blocked (L given)",
    ];
    let mut counted = [None; 4];
    let _ = flops::take();
    classical(simd, &mut cl, x, nv);
    counted[0] = flops::take();
    sqrt_stage(simd, &mut sq, x, &x.l_next, nv);
    counted[1] = flops::take();
    sqrt_stage_chol(simd, &mut sq, &mut lp, x, nv);
    counted[2] = flops::take();
    sqrt_blocked(simd, &mut sq, x, &x.l_next, nv);
    counted[3] = flops::take();
    let (mut s1, mut s2, mut s3) = (Sqrt::new(), Sqrt::new(), Sqrt::new());
    let t = medians_us(&mut [
        &mut || {
            black_box(classical(simd, &mut cl, black_box(x), nv));
        },
        &mut || {
            black_box(sqrt_stage(simd, &mut s1, black_box(x), &x.l_next, nv));
        },
        &mut || {
            black_box(sqrt_stage_chol(simd, &mut s2, &mut lp, black_box(x), nv));
        },
        &mut || {
            black_box(sqrt_blocked(simd, &mut s3, black_box(x), &x.l_next, nv));
        },
    ]);
    let group = format!("riccati_nv{nv}_{simd:?}");
    let dense = dense_flops(nv);
    println!("\nnv = {nv}, {simd:?}");
    println!(
        "  {:<24} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10} {:>9} {:>10} {:>8}",
        "form",
        "med us",
        "best us",
        "med/cl",
        "best/cl",
        "crit us",
        "x8 med",
        "dense flop",
        "GF/s best",
        "counted",
        "P_k err"
    );
    for i in 0..4 {
        let err = if i == 0 {
            String::from("-")
        } else {
            format!("{:.1e}", errs[i - 1].0)
        };
        let ((med, best), (med0, best0)) = (t[i], t[0]);
        println!(
            "  {:<24} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8} {:>8.1} {:>10} {:>9.2} {:>10} {:>8}",
            names[i],
            med,
            best,
            med / med0,
            best / best0,
            criterion_median_us(&group, names[i]).map_or(String::from("-"), |us| format!("{us:.2}")),
            HORIZON as f64 * med,
            dense[i],
            dense[i] as f64 / best / 1e3,
            counted[i].map_or(String::from("-"), |n| n.to_string()),
            err
        );
    }
    println!(
        "  K errors vs classical: {}",
        errs.iter()
            .map(|e| format!("{:.1e}", e.1))
            .collect::<Vec<_>>()
            .join(", ")
    );

    // The square-root form's steps, and the alternatives for the product and the syrk.
    let n = nv + NX;
    sqrt_stage(simd, &mut sq, x, &x.l_next, nv);
    let mut dense_l = x.l_next;
    for i in 0..NX {
        for j in i + 1..NX {
            dense_l[i][j] = 1e-3;
        }
    }
    let mut mt = [[0.0; NX]; NH];
    let mut lp = [[0.0; NX]; NX];
    let steps: Vec<(&str, (f64, f64))> = vec![
        (
            "chol P (unpack + chol 36)",
            median_us(|| {
                unpack_lower(black_box(&x.p_next), &mut lp);
                black_box(cholesky(NX, &mut lp));
            }),
        ),
        (
            "[B' A'], [R S; Q] copies",
            median_us(|| sqrt_operands(black_box(&mut sq), x, nv)),
        ),
        (
            "M = Lt[B'A'] (L triangular)",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    NX,
                    n,
                    NX,
                    black_box(&x.l_next),
                    &sq.ba,
                    &mut sq.m,
                    false,
                )
            }),
        ),
        (
            "  same, L dense (no skip)",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    NX,
                    n,
                    NX,
                    black_box(&dense_l),
                    &sq.ba,
                    &mut sq.m,
                    false,
                )
            }),
        ),
        (
            "  Mt = [B'A']t L, transpose",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    n,
                    NX,
                    NX,
                    black_box(&sq.ba),
                    &x.l_next,
                    &mut mt,
                    false,
                );
                transpose_into(n, NX, &mt, &mut sq.m);
            }),
        ),
        (
            "H += MtM upper + mirror",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Upper,
                    n,
                    n,
                    NX,
                    black_box(&sq.m),
                    &sq.m,
                    &mut sq.h,
                    false,
                );
                mirror(n, &mut sq.h);
            }),
        ),
        (
            "  H += MtM full",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    n,
                    n,
                    NX,
                    black_box(&sq.m),
                    &sq.m,
                    &mut sq.h,
                    false,
                )
            }),
        ),
        (
            "chol H (n = nv + 36)",
            median_us(|| {
                // Refill H (upper from M, mirrored) so each factorization starts from H, not its factor.
                sqrt_operands(&mut sq, x, nv);
                gemm::mul_tn(simd, Part::Upper, n, n, NX, &sq.m, &sq.m, &mut sq.h, true);
                mirror(n, &mut sq.h);
                black_box(cholesky(n, black_box(&mut sq.h)));
            }),
        ),
        (
            "store L_uu, L_xu, L_k",
            median_us(|| sqrt_store(black_box(&mut sq), nv)),
        ),
    ];
    // The factorization's own time: the refill measured alone, subtracted.
    let refill = median_us(|| {
        sqrt_operands(&mut sq, x, nv);
        gemm::mul_tn(
            simd,
            Part::Upper,
            n,
            n,
            NX,
            black_box(&sq.m),
            &sq.m,
            &mut sq.h,
            true,
        );
        mirror(n, &mut sq.h);
    });
    println!("  sqrt (L given), its steps alone (indented: alternatives measured, not used):");
    for (name, (med, best)) in steps {
        let (med, best) = if name.starts_with("chol H") {
            (med - refill.0, best - refill.1)
        } else {
            (med, best)
        };
        println!("    {name:<32} {med:>8.2} us median {best:>8.2} us best");
    }

    // The classical form's steps (each repeated on the blocks a full update left).
    classical(simd, &mut cl, x, nv);
    let w = &mut cl;
    // P A' into its own block here (the update writes it over P, which the repetitions still need).
    let mut pa = [[0.0; NX]; NX];
    let steps = [
        (
            "Q, R, S input copies",
            median_us(|| {
                w.q = black_box(x).q;
                w.r = x.r;
                w.s = x.s;
            }),
        ),
        (
            "unpack P",
            median_us(|| unpack_symmetric(NX, black_box(&x.p_next), &mut w.p)),
        ),
        (
            "B'tP, PB, R + B'tPB",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    nv,
                    NX,
                    NX,
                    black_box(&x.bp),
                    &w.p,
                    &mut w.t,
                    false,
                );
                transpose_into(nv, NX, &w.t, &mut w.pb);
                gemm::mul_tn(simd, Part::Full, nv, nv, NX, &x.bp, &w.pb, &mut w.r, true);
            }),
        ),
        (
            "A'tP, PA, S + B'tPA",
            median_us(|| {
                gemm::mul_tn(
                    simd,
                    Part::Full,
                    NX,
                    NX,
                    NX,
                    black_box(&x.ap),
                    &w.p,
                    &mut w.t,
                    false,
                );
                transpose_into(NX, NX, &w.t, &mut pa);
                gemm::mul_tn(simd, Part::Full, nv, NX, NX, &x.bp, &pa, &mut w.s, true);
            }),
        ),
        (
            "chol R (nv) + pack",
            median_us(|| {
                w.chol = black_box(w.r);
                black_box(cholesky(nv, &mut w.chol));
                pack_lower(nv, &w.chol, &mut w.rchol);
            }),
        ),
        (
            "K = -R^-1 S",
            median_us(|| {
                for v in 0..nv {
                    w.k[v] = black_box(w.s[v]);
                }
                cholesky_solve_cols(nv, NX, &w.chol, &mut w.k);
            }),
        ),
        (
            "P_k = Q + A'tPA + StK, pack",
            median_us(|| {
                w.q = black_box(x).q;
                for i in 0..NX {
                    for j in i..NX {
                        w.q[i][j] = 0.5 * (w.q[i][j] + w.q[j][i]);
                    }
                }
                gemm::mul_tn(
                    simd,
                    Part::Upper,
                    NX,
                    NX,
                    NX,
                    black_box(&x.ap),
                    &w.p,
                    &mut w.q,
                    true,
                );
                gemm::mul_tn(simd, Part::Upper, NX, NX, nv, &w.s, &w.k, &mut w.q, true);
                pack_upper(NX, &w.q, &mut w.p_prev);
            }),
        ),
    ];
    println!("  classical, its steps alone:");
    for (name, (med, best)) in steps {
        println!("    {name:<32} {med:>8.2} us median {best:>8.2} us best");
    }
    println!("    (the P_k step includes a copy of Q, about the input copies' time)");
}

fn main() {
    let mut c = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let mut rng = Lcg(0x5eed);
    let stages = [(24, stage(&mut rng, 24)), (12, stage(&mut rng, 12))];
    let paths = [Simd::detect(), Simd::Portable];
    let mut errs = Vec::new();
    for (nv, x) in &stages {
        for simd in paths {
            errs.push(check(simd, x, *nv));
        }
    }
    for (nv, x) in &stages {
        for simd in paths {
            group(&mut c, x, *nv, simd);
        }
    }
    c.final_summary();
    let mut e = errs.iter();
    for (nv, x) in &stages {
        for simd in paths {
            table(x, *nv, simd, e.next().unwrap());
        }
    }
}
