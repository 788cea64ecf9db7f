//! The structured Newton system of the NMPC, solved stage by stage.
//!
//! Per stage the interior-point step is an equality-constrained QP in `(dx_k, du_k)`:
//! - the ten coupling rows are affine in the interaction wrenches `λ`, and `∂(coupling)/∂λ` is invertible, so
//!   `dλ = T_x dx + T_v dv + t` is eliminated stage by stage (`v`: the stance-force components; swing-foot
//!   forces are not variables at all);
//! - barrier rows tie `x_k` to `x_{k+1}`: they are expressed in stage `k`'s variables through the
//!   linearized dynamics `dx_{k+1} = A' dx_k + B' dv_k + d'` (exact on the QP's feasible set), so their
//!   barrier terms enter the stage Hessian as one positive semidefinite block per body (no large terms
//!   split across stages that would have to cancel);
//! - a Riccati recursion over the reduced stages gives the step; one factorization serves both the
//!   predictor and the corrector right-hand sides.
//!
//! Multipliers are recovered in the NLP's own sign convention (`L = f − νᵀ(F − x⁺) − μᵀc − zᵀ(g − s)`).

use super::layout::{barrier_row, lambda_index, StageLayout, FEET, FRICTION_ROWS, NF, NLAM, NR, NRF};
use super::stage::{friction_rows, planar_indices, StageJacobians, StageRows};
use crate::math::gemm::{self, Part, Simd};
use crate::math::linalg::{
    cholesky, cholesky_solve_cols, cholesky_solve_packed, lu, lu_solve, lu_solve_cols, lu_solve_t, mul_nv,
    mul_sym_packed_v, mul_tv, pack_lower, pack_upper, packed_len, transpose_into, unpack_symmetric,
};
use crate::model::barrier::BODIES;
use crate::model::coupling::NPHI;
use crate::model::friction::FrictionParams;
use crate::model::problem::{HORIZON, MAX_OBSTACLES};
use crate::model::srb::NX_SRB;
use crate::model::team::{state_offset, NU, NX};

const N: usize = HORIZON;

/// What the factorization keeps of one stage. The workspace holds eight of these, so the large blocks are
/// kept in their smallest exact form: the state Jacobian by its diagonal blocks, the symmetric and
/// triangular ones packed.
#[derive(Clone, Copy)]
struct StageFactor {
    /// The diagonal blocks of the state Jacobian `A`, one per body: each body's dynamics depends on its own
    /// state only (the bodies interact through the wrench inputs and the coupling rows), whatever the
    /// integrator, so `A` has no other entries. The reduced `A' = A + B_λ T_x` is dense and is not kept:
    /// the factorization forms it in the caller's Jacobian block ([`StageFactor::eliminate_wrenches`]), a
    /// right-hand side applies it through its factors ([`StageFactor::ap_mul`], [`StageFactor::ap_t_mul`]).
    /// Stage 0 has neither (its state is fixed: `dx₀ = 0`).
    a: [[[f64; NX_SRB]; NX_SRB]; BODIES],
    /// Reduced input matrix `B' = B_v + B_λ T_v`.
    bp: [[f64; NF]; NX],
    /// `B_λᵀ`: the wrench columns of `B`, stored as rows (the products with it then run along rows).
    blt: [[f64; NX]; NLAM],
    /// The wrench elimination `dλ = T_x dx + T_v dv + t` (`t` is per right-hand side).
    tx: [[f64; NX]; NLAM],
    tv: [[f64; NF]; NLAM],
    /// LU factors of `∂(coupling)/∂λ`.
    dl: [[f64; NLAM]; NLAM],
    piv: [usize; NLAM],
    /// Feedback `dv = K dx + k` and the Cholesky factor of the reduced input Hessian (lower triangle packed
    /// by rows, [`pack_lower`]).
    k: [[f64; NX]; NF],
    rchol: [f64; packed_len(NF)],
    /// Cost-to-go Hessian of the next stage, `P_{k+1}` (symmetric: upper triangle packed by rows,
    /// [`pack_upper`]).
    p_next: [f64; packed_len(NX)],
    /// Barrier weights per body: `W = Σ σ [ga; gb][ga; gb]ᵀ` over its rows, in the planar coordinates at
    /// stages `k` and `k + 1`.
    wb: [[[f64; 8]; 8]; BODIES],
}

impl StageFactor {
    const ZERO: StageFactor = StageFactor {
        a: [[[0.0; NX_SRB]; NX_SRB]; BODIES],
        bp: [[0.0; NF]; NX],
        blt: [[0.0; NX]; NLAM],
        tx: [[0.0; NX]; NLAM],
        tv: [[0.0; NF]; NLAM],
        dl: [[0.0; NLAM]; NLAM],
        piv: [0; NLAM],
        k: [[0.0; NX]; NF],
        rchol: [0.0; packed_len(NF)],
        p_next: [0.0; packed_len(NX)],
        wb: [[[0.0; 8]; 8]; BODIES],
    };

    /// Eliminates the interaction wrenches: LU-factors `∂(coupling)/∂λ` and forms `T_x`, `T_v` of
    /// `dλ = T_x dx + T_v dv + t`, the wrench columns `B_λ`, the reduced `B' = B_v + B_λ T_v`, the bodies'
    /// diagonal blocks of `A`, and `A' = A + B_λ T_x` into `jac.a` (the last three only `has_state`, i.e.
    /// past stage 0).
    fn eliminate_wrenches(
        &mut self,
        simd: Simd,
        layout: &StageLayout,
        jac: &mut StageJacobians,
        has_state: bool,
    ) -> Result<(), KktError> {
        let nv = layout.nv;
        for i in 0..NLAM {
            for j in 0..NLAM {
                self.dl[i][j] = jac.cu[i][lambda_index(j)];
            }
        }
        if !lu(NLAM, &mut self.dl, &mut self.piv) {
            return Err(KktError::Coupling);
        }
        for i in 0..NLAM {
            if has_state {
                for j in 0..NX {
                    self.tx[i][j] = -jac.cx[i][j];
                }
            }
            for v in 0..nv {
                self.tv[i][v] = -jac.cu[i][layout.vidx[v]];
            }
        }
        if has_state {
            lu_solve_cols(NLAM, NX, &self.dl, &self.piv, &mut self.tx);
        }
        lu_solve_cols(NLAM, nv, &self.dl, &self.piv, &mut self.tv);
        for i in 0..NX {
            for j in 0..NLAM {
                self.blt[j][i] = jac.b[i][lambda_index(j)];
            }
            for v in 0..nv {
                self.bp[i][v] = jac.b[i][layout.vidx[v]];
            }
        }
        if has_state {
            for b in 0..BODIES {
                let o = state_offset(b);
                for r in 0..NX_SRB {
                    self.a[b][r].copy_from_slice(&jac.a[o + r][o..o + NX_SRB]);
                }
            }
            // A' = A + B_λ T_x: the diagonal blocks as they are, the rest cleared, then the product.
            for i in 0..NX {
                let o = state_offset(i / NX_SRB);
                jac.a[i][..o].fill(0.0);
                jac.a[i][o + NX_SRB..].fill(0.0);
            }
            gemm::mul_tn(
                simd,
                Part::Full,
                NX,
                NX,
                NLAM,
                &self.blt,
                &self.tx,
                &mut jac.a,
                true,
            );
        }
        gemm::mul_tn(
            simd,
            Part::Full,
            NX,
            nv,
            NLAM,
            &self.blt,
            &self.tv,
            &mut self.bp,
            true,
        );
        Ok(())
    }

    /// The barrier weights per body, `W = Σ σ [ga; gb][ga; gb]ᵀ` over its active rows ([`StageFactor::wb`]).
    fn barrier_weights(&mut self, layout: &StageLayout, sigma: &[f64; NR], rows: &StageRows) {
        for b in 0..BODIES {
            let w = &mut self.wb[b];
            *w = [[0.0; 8]; 8];
            for slot in body_slots(layout, b) {
                let v = row_vector(rows, slot);
                for i in 0..8 {
                    for j in 0..8 {
                        w[i][j] += sigma[slot] * v[i] * v[j];
                    }
                }
            }
        }
    }

    /// `y += A' v = A v + B_λ (T_x v)`.
    fn ap_mul(&self, v: &[f64; NX], y: &mut [f64; NX]) {
        let mut tv = [0.0; NLAM];
        mul_nv(NLAM, NX, &self.tx, v, &mut tv, false);
        let mut av = [0.0; NX];
        mul_tv(NLAM, NX, &self.blt, &tv, &mut av, false);
        for b in 0..BODIES {
            let o = state_offset(b);
            mul_nv(NX_SRB, NX_SRB, &self.a[b], &v[o..], &mut av[o..], true);
        }
        for (y, a) in y.iter_mut().zip(&av) {
            *y += a;
        }
    }

    /// `y += A'ᵀ v = Aᵀ v + T_xᵀ (B_λᵀ v)`.
    fn ap_t_mul(&self, v: &[f64; NX], y: &mut [f64; NX]) {
        let mut bv = [0.0; NLAM];
        mul_nv(NLAM, NX, &self.blt, v, &mut bv, false);
        let mut av = [0.0; NX];
        mul_tv(NLAM, NX, &self.tx, &bv, &mut av, false);
        for b in 0..BODIES {
            let o = state_offset(b);
            mul_tv(NX_SRB, NX_SRB, &self.a[b], &v[o..], &mut av[o..], true);
        }
        for (y, a) in y.iter_mut().zip(&av) {
            *y += a;
        }
    }
}

/// Scratch blocks of one factorization step (kept in the workspace, not on the stack).
#[derive(Clone, Copy)]
struct Scratch {
    q: [[f64; NX]; NX],
    s: [[f64; NX]; NF],
    r: [[f64; NF]; NF],
    /// `P_{k+1}`, unpacked; then `P A'` over it, once `P` itself is no longer needed.
    p: [[f64; NX]; NX],
    /// `P B'` (before it: the barrier products' input rows).
    pb: [[f64; NF]; NX],
    /// `B'ᵀ P`, then `A'ᵀ P`, before they are transposed into `pb` and `p` (before them: the barrier
    /// products' state rows).
    t: [[f64; NX]; NX],
    /// The Cholesky factor of the reduced input Hessian, before it is packed.
    chol: [[f64; NF]; NF],
    w: [[f64; NX]; NLAM],
    wv: [[f64; NF]; NLAM],
}

/// The steps of [`Kkt::factor_stage`] that build the stage Hessian and the Riccati step in the scratch
/// blocks.
impl Scratch {
    /// Starts the stage Hessian: `Q` the objective's state diagonal, `R` its input diagonal plus the
    /// friction rows' barrier terms `σ g gᵀ` per stance foot (`S` is started by [`Scratch::add_wrenches`]).
    fn objective_and_friction(
        &mut self,
        layout: &StageLayout,
        hx: &[f64; NX],
        hu: &[f64; NU],
        sigma: &[f64; NR],
        grad: &[[f64; 3]; FRICTION_ROWS],
    ) {
        let nv = layout.nv;
        self.q = [[0.0; NX]; NX];
        for i in 0..NX {
            self.q[i][i] = hx[i];
        }
        for i in 0..nv {
            self.r[i][..nv].fill(0.0);
            self.r[i][i] = hu[layout.vidx[i]];
        }
        let mut v0 = 0;
        for foot in 0..FEET {
            if !layout.active[foot * FRICTION_ROWS] {
                continue;
            }
            for (r, g) in grad.iter().enumerate() {
                let sg = sigma[foot * FRICTION_ROWS + r];
                for i in 0..3 {
                    for j in 0..3 {
                        self.r[v0 + i][v0 + j] += sg * g[i] * g[j];
                    }
                }
            }
            v0 += 3;
        }
    }

    /// The eliminated wrenches' cost in stage variables (`H_λ` the wrenches' diagonal input Hessian):
    /// `T_xᵀ H_λ T_x` onto `Q`, `S = T_vᵀ H_λ T_x`, `T_vᵀ H_λ T_v` onto `R`.
    fn add_wrenches(&mut self, simd: Simd, st: &StageFactor, hl: &[f64; NLAM], nv: usize, has_state: bool) {
        for i in 0..NLAM {
            for j in 0..NX {
                self.w[i][j] = if has_state { hl[i] * st.tx[i][j] } else { 0.0 };
            }
            for v in 0..nv {
                self.wv[i][v] = hl[i] * st.tv[i][v];
            }
        }
        if has_state {
            gemm::mul_tn(simd, Part::Full, NX, NX, NLAM, &st.tx, &self.w, &mut self.q, true);
            gemm::mul_tn(
                simd,
                Part::Full,
                nv,
                NX,
                NLAM,
                &st.tv,
                &self.w,
                &mut self.s,
                false,
            );
        }
        gemm::mul_tn(
            simd,
            Part::Full,
            nv,
            nv,
            NLAM,
            &st.tv,
            &self.wv,
            &mut self.r,
            true,
        );
    }

    /// The barrier rows in stage variables: Δ = E dx + G (dx, dv) with E selecting the body's planar
    /// coordinates at k and G = [A'; B'] their rows at k + 1; the term is [E; G]ᵀ W [E; G]. Its G part
    /// is one product over the bodies with barrier rows, their G rows stacked (`Gᵀ Y`, `Y = W_bb G`, four
    /// rows a body, in `t` and `pb`, free until [`Scratch::factor_inputs`]); the E part touches the planar
    /// rows and columns only.
    fn add_barriers(
        &mut self,
        simd: Simd,
        st: &StageFactor,
        layout: &StageLayout,
        ap: &[[f64; NX]; NX],
        has_state: bool,
    ) {
        let nv = layout.nv;
        const ROWS: usize = 4 * BODIES;
        let (ga, ya) = self.t.split_at_mut(ROWS);
        let (gb, yb) = self.pb.split_at_mut(ROWS);
        let mut n = 0;
        for b in 0..BODIES {
            if body_slots(layout, b).next().is_none() {
                continue;
            }
            let idx = planar_indices(b);
            let w = &st.wb[b];
            for i in 0..4 {
                let r = n + i;
                ga[r] = if has_state { ap[idx[i]] } else { [0.0; NX] };
                gb[r] = st.bp[idx[i]];
                ya[r] = [0.0; NX];
                yb[r] = [0.0; NF];
            }
            for i in 0..4 {
                for j in 0..4 {
                    let wbb = w[4 + i][4 + j];
                    for (y, g) in ya[n + i].iter_mut().zip(&ga[n + j]) {
                        *y += wbb * g;
                    }
                    for (y, g) in yb[n + i][..nv].iter_mut().zip(&gb[n + j][..nv]) {
                        *y += wbb * g;
                    }
                }
            }
            if has_state {
                // E terms: W_aa on the planar block, W_ab G and its transpose.
                for i in 0..4 {
                    let ri = idx[i];
                    for j in 0..4 {
                        self.q[ri][idx[j]] += w[i][j];
                        let wab = w[i][4 + j];
                        for c in 0..NX {
                            let t = wab * ga[n + j][c];
                            self.q[ri][c] += t;
                            self.q[c][ri] += t;
                        }
                        for v in 0..nv {
                            self.s[v][ri] += wab * gb[n + j][v];
                        }
                    }
                }
            }
            n += 4;
        }
        if n == 0 {
            return;
        }
        gemm::mul_tn(simd, Part::Full, nv, nv, n, gb, yb, &mut self.r, true);
        if has_state {
            gemm::mul_tn(simd, Part::Full, NX, NX, n, ga, ya, &mut self.q, true);
            gemm::mul_tn(simd, Part::Full, nv, NX, n, gb, ya, &mut self.s, true);
        }
    }

    /// The Riccati step's input side: with `P = P_{k+1}`, the reduced input Hessian `R̂ = R + B'ᵀ P B'` and
    /// `Ŝ = S + B'ᵀ P A'`, and `R̂`'s Cholesky factor into [`StageFactor::rchol`]. Leaves `P A'` in `p` for
    /// [`Scratch::cost_to_go`].
    fn factor_inputs(
        &mut self,
        simd: Simd,
        st: &mut StageFactor,
        ap: &[[f64; NX]; NX],
        nv: usize,
        has_state: bool,
    ) -> Result<(), KktError> {
        // P A' and P B' are formed as (A'ᵀP)ᵀ and (B'ᵀP)ᵀ (P is symmetric): the products then skip the zero
        // entries of A' and B' — half of A' (position and attitude rows are sparse) and the position and
        // attitude rows of B' (forward Euler: the input moves only velocities).
        unpack_symmetric(NX, &st.p_next, &mut self.p);
        gemm::mul_tn(simd, Part::Full, nv, NX, NX, &st.bp, &self.p, &mut self.t, false);
        transpose_into(nv, NX, &self.t, &mut self.pb);
        gemm::mul_tn(simd, Part::Full, nv, nv, NX, &st.bp, &self.pb, &mut self.r, true);
        if has_state {
            gemm::mul_tn(simd, Part::Full, NX, NX, NX, ap, &self.p, &mut self.t, false);
            transpose_into(NX, NX, &self.t, &mut self.p);
            gemm::mul_tn(simd, Part::Full, nv, NX, NX, &st.bp, &self.p, &mut self.s, true);
        }
        // Near convergence the barrier weights of active rows reach 1e12 and more; rounding can then cost
        // the reduced Hessian its definiteness. A growing diagonal shift restores it (an inexact Newton
        // step, still consistent with the row updates computed from it).
        let dmax = (0..nv).fold(0.0_f64, |m, i| m.max(self.r[i][i].abs()));
        let mut shift = 0.0;
        loop {
            self.chol = self.r;
            for i in 0..nv {
                self.chol[i][i] += shift;
            }
            if cholesky(nv, &mut self.chol) {
                break;
            }
            shift = if shift == 0.0 {
                1e-14 * (1.0 + dmax)
            } else {
                shift * 100.0
            };
            if shift.is_nan() || shift >= 1e-4 * (1.0 + dmax) {
                return Err(KktError::Hessian);
            }
        }
        pack_lower(nv, &self.chol, &mut st.rchol);
        Ok(())
    }

    /// The Riccati step's state side (past stage 0): the feedback `K = −R̂⁻¹ Ŝ` into [`StageFactor::k`] and
    /// the cost-to-go `P_k = Q + A'ᵀ P A' + Ŝᵀ K` packed into `p_prev` (the previous stage's `p_next`).
    fn cost_to_go(
        &mut self,
        simd: Simd,
        st: &mut StageFactor,
        ap: &[[f64; NX]; NX],
        nv: usize,
        p_prev: &mut [f64; packed_len(NX)],
    ) {
        for v in 0..nv {
            st.k[v] = self.s[v];
        }
        cholesky_solve_cols(nv, NX, &self.chol, &mut st.k);
        for row in st.k.iter_mut().take(nv) {
            for e in row.iter_mut() {
                *e = -*e;
            }
        }
        // P_k is symmetric: only its upper triangle is formed, over Q's (Q is symmetric by construction, so
        // its upper triangle is the average of its two halves), and packed.
        let q = &mut self.q;
        for i in 0..NX {
            for j in i..NX {
                q[i][j] = 0.5 * (q[i][j] + q[j][i]);
            }
        }
        gemm::mul_tn(simd, Part::Upper, NX, NX, NX, ap, &self.p, q, true);
        gemm::mul_tn(simd, Part::Upper, NX, NX, nv, &self.s, &st.k, q, true);
        pack_upper(NX, q, p_prev);
    }
}

/// Why a factorization failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KktError {
    /// `∂(coupling)/∂λ` is singular at this point.
    Coupling,
    /// The reduced input Hessian is not positive definite.
    Hessian,
}

/// Inputs of one right-hand side: the objective gradient, the row weights `z − γ`, the dynamics defects
/// `F(x_k, u_k) − x_{k+1}` and the coupling rows; and the layouts, row barrier weights and rows that the
/// factorization was given (kept by the caller, not copied into the factorization).
pub struct Rhs<'a> {
    pub layouts: &'a [StageLayout; N],
    pub sigma: &'a [[f64; NR]; N],
    pub gx: &'a [[f64; NX]; N + 1],
    pub gu: &'a [[f64; NU]; N],
    pub w: &'a [[f64; NR]; N],
    pub defect: &'a [[f64; NX]; N],
    pub coupling: &'a [[f64; NPHI]; N],
    pub rows: &'a [StageRows; N],
}

/// The step and the multiplier estimates it implies.
#[derive(Clone, Copy)]
pub struct Step {
    pub dx: [[f64; NX]; N + 1],
    pub du: [[f64; NU]; N],
    /// Multipliers of the dynamics rows `x_{k+1} = F(x_k, u_k)`, indexed by `k + 1` (entry 0 unused).
    pub nu: [[f64; NX]; N + 1],
    /// Multipliers of the coupling rows.
    pub mu: [[f64; NPHI]; N],
}

impl Step {
    pub const ZERO: Step = Step {
        dx: [[0.0; NX]; N + 1],
        du: [[0.0; NU]; N],
        nu: [[0.0; NX]; N + 1],
        mu: [[0.0; NPHI]; N],
    };
}

/// The factorization workspace.
pub struct Kkt {
    stages: [StageFactor; N],
    scratch: Scratch,
    /// Linear terms of the cost-to-go, `p_k`, and the per-stage pieces of a right-hand side.
    p: [[f64; NX]; N + 1],
    kff: [[f64; NF]; N],
    dprime: [[f64; NX]; N],
    t: [[f64; NLAM]; N],
    friction: FrictionParams,
    /// The dense products' path, for this factorization.
    simd: Simd,
    /// Input Hessian of the wrenches (diagonal), per stage.
    hl: [[f64; NLAM]; N],
}

/// `[ga; gb]` of a barrier row.
fn row_vector(rows: &StageRows, slot: usize) -> [f64; 8] {
    let (a, b) = (&rows.ga[slot - NRF], &rows.gb[slot - NRF]);
    [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
}

/// Active barrier slots of body `b` at a stage.
fn body_slots(layout: &StageLayout, b: usize) -> impl Iterator<Item = usize> + '_ {
    (0..MAX_OBSTACLES)
        .map(move |l| barrier_row(b, l))
        .filter(move |slot| layout.active[*slot])
}

impl Default for Kkt {
    fn default() -> Self {
        Self::new()
    }
}

impl Kkt {
    pub const fn new() -> Self {
        Kkt {
            stages: [StageFactor::ZERO; N],
            scratch: Scratch {
                q: [[0.0; NX]; NX],
                s: [[0.0; NX]; NF],
                r: [[0.0; NF]; NF],
                p: [[0.0; NX]; NX],
                pb: [[0.0; NF]; NX],
                t: [[0.0; NX]; NX],
                chol: [[0.0; NF]; NF],
                w: [[0.0; NX]; NLAM],
                wv: [[0.0; NF]; NLAM],
            },
            p: [[0.0; NX]; N + 1],
            kff: [[0.0; NF]; N],
            dprime: [[0.0; NX]; N],
            t: [[0.0; NLAM]; N],
            friction: FrictionParams { mu: 0.0, fz_max: 0.0 },
            simd: Simd::Portable,
            hl: [[0.0; NLAM]; N],
        }
    }

    /// Starts a factorization: the terminal Hessian `P_N`, the objective's diagonal `hx_n`; `simd` the
    /// dense products' path.
    pub fn begin(&mut self, friction: FrictionParams, hx_n: &[f64; NX], simd: Simd) {
        self.friction = friction;
        self.simd = simd;
        let p = &mut self.scratch.q;
        *p = [[0.0; NX]; NX];
        for i in 0..NX {
            p[i][i] = hx_n[i];
        }
        pack_upper(NX, p, &mut self.stages[N - 1].p_next);
    }

    /// Factors stage `k` (call for `k = N − 1` down to 0, after [`Kkt::begin`]). `hx`, `hu` are the
    /// objective Hessian's diagonals; `sigma` the rows' barrier weights. Of `jac.a` only the bodies'
    /// diagonal blocks are read (see [`StageFactor::a`]); it is then overwritten with the dense `A'` that
    /// the factorization's products need (`jac` is the caller's working copy, and saving a block of
    /// scratch matters here).
    ///
    /// The steps, in order: eliminate the interaction wrenches ([`StageFactor::eliminate_wrenches`]); the
    /// stage Hessian from the objective and the friction rows ([`Scratch::objective_and_friction`]), the
    /// eliminated wrenches ([`Scratch::add_wrenches`]) and the barrier rows
    /// ([`StageFactor::barrier_weights`], [`Scratch::add_barriers`]); the Riccati step
    /// ([`Scratch::factor_inputs`], [`Scratch::cost_to_go`]).
    #[allow(clippy::too_many_arguments)]
    pub fn factor_stage(
        &mut self,
        k: usize,
        layout: &StageLayout,
        jac: &mut StageJacobians,
        hx: &[f64; NX],
        hu: &[f64; NU],
        sigma: &[f64; NR],
        rows: &StageRows,
    ) -> Result<(), KktError> {
        let (grad, _) = friction_rows(&self.friction);
        let (head, tail) = self.stages.split_at_mut(k);
        let (st, sc) = (&mut tail[0], &mut self.scratch);
        let hl = &mut self.hl[k];
        for i in 0..NLAM {
            hl[i] = hu[lambda_index(i)];
        }
        // Stage 0's state is fixed (dx₀ = 0): nothing that multiplies it is formed there, and stage 0's
        // T_x and A' stay zero.
        let has_state = k > 0;
        let simd = self.simd;
        st.eliminate_wrenches(simd, layout, jac, has_state)?;
        // A' from here on (stage 0: not formed, and not read).
        let ap = &jac.a;
        sc.objective_and_friction(layout, hx, hu, sigma, &grad);
        st.barrier_weights(layout, sigma, rows);
        sc.add_wrenches(simd, st, hl, layout.nv, has_state);
        sc.add_barriers(simd, st, layout, ap, has_state);
        sc.factor_inputs(simd, st, ap, layout.nv, has_state)?;
        if has_state {
            sc.cost_to_go(simd, st, ap, layout.nv, &mut head[k - 1].p_next);
        }
        Ok(())
    }

    /// The step for one right-hand side, with the multipliers.
    pub fn solve(&mut self, rhs: &Rhs, step: &mut Step) {
        let (grad, _) = friction_rows(&self.friction);
        self.p[N] = rhs.gx[N];
        for k in (0..N).rev() {
            let (st, layout) = (&self.stages[k], &rhs.layouts[k]);
            let nv = layout.nv;
            let mut qx = rhs.gx[k];
            let mut qv = [0.0; NF];
            let mut ql = [0.0; NLAM];
            for v in 0..nv {
                qv[v] = rhs.gu[k][layout.vidx[v]];
            }
            for j in 0..NLAM {
                ql[j] = rhs.gu[k][lambda_index(j)];
            }
            // Friction rows: −Σ w ∇g.
            let mut v0 = 0;
            for foot in 0..FEET {
                if !layout.active[foot * FRICTION_ROWS] {
                    continue;
                }
                for (r, g) in grad.iter().enumerate() {
                    let w = rhs.w[k][foot * FRICTION_ROWS + r];
                    for i in 0..3 {
                        qv[v0 + i] -= w * g[i];
                    }
                }
                v0 += 3;
            }
            // Wrench elimination offset and the reduced dynamics' constant.
            let t = &mut self.t[k];
            for j in 0..NLAM {
                t[j] = -rhs.coupling[k][j];
            }
            lu_solve(NLAM, &st.dl, &st.piv, t);
            let d = &mut self.dprime[k];
            *d = rhs.defect[k];
            mul_tv(NLAM, NX, &st.blt, t, d, true);
            let mut lt = [0.0; NLAM];
            for j in 0..NLAM {
                lt[j] = self.hl[k][j] * t[j] + ql[j];
            }
            mul_tv(NLAM, NX, &st.tx, &lt, &mut qx, true);
            mul_tv(NLAM, nv, &st.tv, &lt, &mut qv, true);
            // Barrier rows: [E; G]ᵀ (W m − Σ w [ga; gb]), m = (0, d' at the body's coordinates). Their part
            // at k + 1, y_n, reaches q_x through A'ᵀ together with e below.
            let mut yn = [0.0; NX];
            for b in 0..BODIES {
                let idx = planar_indices(b);
                let mut y = [0.0; 8];
                for slot in body_slots(layout, b) {
                    let v = row_vector(&rhs.rows[k], slot);
                    for i in 0..8 {
                        y[i] -= rhs.w[k][slot] * v[i];
                    }
                }
                for i in 0..8 {
                    for j in 0..4 {
                        y[i] += st.wb[b][i][4 + j] * d[idx[j]];
                    }
                }
                for i in 0..4 {
                    qx[idx[i]] += y[i];
                    let yb = y[4 + i];
                    yn[idx[i]] = yb;
                    for v in 0..nv {
                        qv[v] += yb * st.bp[idx[i]][v];
                    }
                }
            }
            // e = P d' + p; r̂ = q_v + B'ᵀ e; k = −R̂⁻¹ r̂; p_k = q_x + A'ᵀ (e + y_n) + Kᵀ r̂.
            let mut e = self.p[k + 1];
            mul_sym_packed_v(NX, &st.p_next, d, &mut e, true);
            mul_tv(NX, nv, &st.bp, &e, &mut qv, true);
            let rhat = qv;
            let kff = &mut self.kff[k];
            for v in 0..nv {
                kff[v] = -rhat[v];
            }
            cholesky_solve_packed(nv, &st.rchol, kff);
            if k > 0 {
                let mut pk = qx;
                for (y, e) in yn.iter_mut().zip(&e) {
                    *y += e;
                }
                st.ap_t_mul(&yn, &mut pk);
                mul_tv(nv, NX, &st.k, &rhat, &mut pk, true);
                self.p[k] = pk;
            }
        }
        // Forward rollout and multipliers.
        step.dx[0] = [0.0; NX];
        for k in 0..N {
            let (st, layout) = (&self.stages[k], &rhs.layouts[k]);
            let nv = layout.nv;
            let mut dv = self.kff[k];
            if k > 0 {
                mul_nv(nv, NX, &st.k, &step.dx[k], &mut dv, true);
            }
            let mut dl = self.t[k];
            mul_nv(NLAM, NX, &st.tx, &step.dx[k], &mut dl, true);
            mul_nv(NLAM, nv, &st.tv, &dv, &mut dl, true);
            let mut xn = self.dprime[k];
            if k > 0 {
                st.ap_mul(&step.dx[k], &mut xn);
            }
            mul_nv(NX, nv, &st.bp, &dv, &mut xn, true);
            step.dx[k + 1] = xn;
            let du = &mut step.du[k];
            *du = [0.0; NU];
            for v in 0..nv {
                du[layout.vidx[v]] = dv[v];
            }
            for j in 0..NLAM {
                du[lambda_index(j)] = dl[j];
            }
            // ν_{k+1} = −(P_{k+1} dx_{k+1} + p_{k+1}) + Σ z⁺ gb: the barrier rows' dependence on x_{k+1},
            // which the stage form moved into stage k, returns to the dynamics multiplier
            // (z⁺ = w − σ Δ is the row's new dual).
            let mut nu = self.p[k + 1];
            mul_sym_packed_v(NX, &st.p_next, &step.dx[k + 1], &mut nu, true);
            for e in nu.iter_mut() {
                *e = -*e;
            }
            for b in 0..BODIES {
                let idx = planar_indices(b);
                for slot in body_slots(layout, b) {
                    let v = row_vector(&rhs.rows[k], slot);
                    let delta: f64 = (0..4)
                        .map(|i| v[i] * step.dx[k][idx[i]] + v[4 + i] * step.dx[k + 1][idx[i]])
                        .sum();
                    let zplus = rhs.w[k][slot] - rhs.sigma[k][slot] * delta;
                    for i in 0..4 {
                        nu[idx[i]] += zplus * v[4 + i];
                    }
                }
            }
            step.nu[k + 1] = nu;
            // D_λᵀ μ = H_λ dλ + g_λ − B_λᵀ ν_{k+1}.
            let mut m = [0.0; NLAM];
            for j in 0..NLAM {
                m[j] = self.hl[k][j] * dl[j] + rhs.gu[k][lambda_index(j)];
            }
            let mut bn = [0.0; NLAM];
            mul_nv(NLAM, NX, &st.blt, &nu, &mut bn, false);
            for j in 0..NLAM {
                m[j] -= bn[j];
            }
            lu_solve_t(NLAM, &st.dl, &st.piv, &mut m);
            step.mu[k] = m;
        }
    }
}
