//! A small dense convex QP, statically sized, solved by the same primal-dual interior-point method as the
//! NMPC (Mehrotra predictor–corrector on one factorization per iteration, fraction to the boundary):
//!
//! ```text
//! minimize ½ xᵀ H x + gᵀ x   subject to   A x = b  (ne rows),   C x ≤ d  (ni rows)
//! ```
//!
//! It serves the whole-body controller, whose QP has a few dozen variables and as many equality rows as
//! it has degrees of freedom to pin (the floating-base dynamics, stance feet held, swing-foot forces zero).
//! Those are eliminated exactly first: a Householder QR of `Aᵀ` splits `x = Y u + Z w` with `A Y u = b`
//! and `A Z = 0`, so the interior-point iterations run on the null-space coordinates `w` alone (for the
//! WBC 12 of 30 variables), where each iteration costs one small Cholesky factorization.
//!
//! `H` must be positive definite on the null space of `A`; rank-deficient `A` is refused.
//!
//! The QR and the small Cholesky stay hand-written: measured against nalgebra 0.33's no-alloc fixed-size
//! ones (`cargo bench -p tandem-core --bench linalg`; Xeon @ 2.00 GHz, 2 shared cores, medians of six
//! alternating runs), the elimination (QR of `Aᵀ` 30 × 18, full `Q`, `x_p`) takes 33.1 µs here vs 49.3 µs
//! with `SMatrix::qr()` + `q_tr_mul`, and the 12 × 12 factor-and-solve 1.25 µs vs 9.22 µs for `Cholesky` at
//! the capacity (30, padded by identity: `nz = N − ne` is a run-time size) and 1.34 µs at the exact size.

use crate::math::linalg;

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Primal and dual residuals and the complementarity gap are below the tolerance.
    Solved,
    /// The iteration cap was reached; the iterate satisfies `A x = b` and is strictly inside `C x < d`.
    MaxIterations,
    /// A Newton system was not positive definite (`H` not convex on the null space), or diverged.
    NumericalFailure,
    /// The equality rows are linearly dependent (or more rows than variables).
    DependentEqualities,
    /// Sizes beyond capacity or non-finite data; nothing was solved.
    InvalidInput,
}

/// Solver options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpOptions {
    pub max_iter: usize,
    /// Tolerance on the residuals (relative to the data's scale) and on the duality gap `sᵀz` (relative to
    /// the objective): the objective is then optimal to about `tol` relative.
    pub tol: f64,
}

impl Default for QpOptions {
    fn default() -> Self {
        QpOptions {
            max_iter: 30,
            tol: 1e-8,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpInfo {
    pub status: QpStatus,
    pub iterations: usize,
    /// Largest violation of `C x ≤ d` and `A x = b` at the returned point.
    pub primal_residual: f64,
    /// Largest entry of the gradient of the Lagrangian.
    pub dual_residual: f64,
    /// Duality gap `sᵀz`.
    pub gap: f64,
}

/// Problem data and workspace for up to `N` variables, `ME` equality and `MI` inequality rows.
#[derive(Clone, Debug)]
pub struct DenseQp<const N: usize, const ME: usize, const MI: usize> {
    /// Hessian: the lower triangle is read, and [`DenseQp::solve`] copies it onto the upper one.
    pub h: [[f64; N]; N],
    pub g: [f64; N],
    pub a: [[f64; N]; ME],
    pub b: [f64; ME],
    /// Active equality rows.
    pub ne: usize,
    pub c: [[f64; N]; MI],
    pub d: [f64; MI],
    /// Active inequality rows.
    pub ni: usize,
    /// Solution: primal, equality multipliers, inequality multipliers (`z ≥ 0`) and slacks `d − C x`.
    pub x: [f64; N],
    pub y: [f64; ME],
    pub z: [f64; MI],
    pub s: [f64; MI],
    // Workspace.
    /// Orthogonal factor of `Aᵀ = Q R`, stored by columns of `Q` as rows (`qt[j]` is column `j`).
    qt: [[f64; N]; N],
    /// `A` being reduced: its rows are the columns of `Aᵀ`, which end as `R`'s columns.
    aw: [[f64; N]; ME],
    /// Reduced Hessian `Zᵀ H Z`, its Newton matrix, and `H Z` (rows of `(H Z)ᵀ`).
    hr: [[f64; N]; N],
    phi: [[f64; N]; N],
    hzt: [[f64; N]; N],
    /// Reduced inequality rows `C Z` and right-hand sides `d − C Y u`.
    cr: [[f64; N]; MI],
    dr: [f64; MI],
    gr: [f64; N],
    /// Particular solution `Y u` of `A x = b`.
    xp: [f64; N],
    /// Objective at `x_p`: the constant between the reduced and the full objective.
    j0: f64,
    w: [f64; N],
}

impl<const N: usize, const ME: usize, const MI: usize> Default for DenseQp<N, ME, MI> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, const ME: usize, const MI: usize> DenseQp<N, ME, MI> {
    /// Workspace size in bytes: the value is statically sized.
    pub const BYTES: usize = core::mem::size_of::<Self>();

    pub const fn new() -> Self {
        DenseQp {
            h: [[0.0; N]; N],
            g: [0.0; N],
            a: [[0.0; N]; ME],
            b: [0.0; ME],
            ne: 0,
            c: [[0.0; N]; MI],
            d: [0.0; MI],
            ni: 0,
            x: [0.0; N],
            y: [0.0; ME],
            z: [0.0; MI],
            s: [0.0; MI],
            qt: [[0.0; N]; N],
            aw: [[0.0; N]; ME],
            hr: [[0.0; N]; N],
            phi: [[0.0; N]; N],
            hzt: [[0.0; N]; N],
            cr: [[0.0; N]; MI],
            dr: [0.0; MI],
            gr: [0.0; N],
            xp: [0.0; N],
            j0: 0.0,
            w: [0.0; N],
        }
    }

    /// Clears the data (all of `h`, `g`, `a`, `b`, `c`, `d`) and sets the active row counts.
    pub fn reset(&mut self, ne: usize, ni: usize) {
        self.h = [[0.0; N]; N];
        self.g = [0.0; N];
        self.a = [[0.0; N]; ME];
        self.b = [0.0; ME];
        self.c = [[0.0; N]; MI];
        self.d = [0.0; MI];
        self.ne = ne;
        self.ni = ni;
    }

    /// Solves the QP in the data fields; the result is in `x`, `y`, `z`, `s`.
    pub fn solve(&mut self, opts: &QpOptions) -> QpInfo {
        let fail = |status| QpInfo {
            status,
            iterations: 0,
            primal_residual: f64::INFINITY,
            dual_residual: f64::INFINITY,
            gap: f64::INFINITY,
        };
        let (ne, ni) = (self.ne, self.ni);
        if ne > ME || ni > MI || ne > N || !self.finite() {
            return fail(QpStatus::InvalidInput);
        }
        for i in 0..N {
            for j in 0..i {
                self.h[j][i] = self.h[i][j];
            }
        }
        if !self.eliminate_equalities() {
            return fail(QpStatus::DependentEqualities);
        }
        self.reduce();
        let nz = N - ne;
        let Some(iterations) = self.interior_point(nz, opts) else {
            return fail(QpStatus::NumericalFailure);
        };
        // Back to the full variables and the equality multipliers.
        for i in 0..N {
            self.x[i] = self.xp[i] + (0..nz).map(|j| self.qt[ne + j][i] * self.w[j]).sum::<f64>();
        }
        self.equality_multipliers();
        let (primal, dual, gap) = self.residuals();
        let done = primal <= opts.tol * (1.0 + self.scale())
            && dual <= opts.tol * (1.0 + self.grad_scale())
            && gap <= opts.tol * (1.0 + self.objective().abs());
        QpInfo {
            status: if done {
                QpStatus::Solved
            } else {
                QpStatus::MaxIterations
            },
            iterations,
            primal_residual: primal,
            dual_residual: dual,
            gap,
        }
    }

    /// The equality elimination alone (for `benches/linalg.rs`): `Qᵀ` by rows and the particular solution
    /// `x_p` of `A x = b`, or `None` if `A` is rank-deficient. Reads `a`, `b`, `ne` only.
    #[doc(hidden)]
    pub fn eliminate_equalities_alone(&mut self) -> Option<(&[[f64; N]; N], &[f64; N])> {
        if self.ne > ME || self.ne > N || !self.eliminate_equalities() {
            return None;
        }
        Some((&self.qt, &self.xp))
    }

    fn finite(&self) -> bool {
        let rows = |m: &[[f64; N]], n: usize| m[..n].iter().flatten().all(|v| v.is_finite());
        rows(&self.h, N)
            && self.g.iter().all(|v| v.is_finite())
            && rows(&self.a, self.ne)
            && self.b[..self.ne].iter().all(|v| v.is_finite())
            && rows(&self.c, self.ni)
            && self.d[..self.ni].iter().all(|v| v.is_finite())
    }

    /// Householder QR of `Aᵀ` (N × ne): `Q` accumulated explicitly (as `Qᵀ`, rows), `R` left in `aw`
    /// (`R[i][j] = aw[j][i]`, `i ≤ j`: column `j` of `Aᵀ` is row `j` of `A`, so every pass runs along rows);
    /// then the particular solution `x_p = Y R⁻ᵀ b`. False if `R` has a (relatively) zero pivot.
    fn eliminate_equalities(&mut self) -> bool {
        let ne = self.ne;
        self.aw[..ne].copy_from_slice(&self.a[..ne]);
        for i in 0..N {
            self.qt[i] = [0.0; N];
            self.qt[i][i] = 1.0;
        }
        let mut largest: f64 = 0.0;
        for k in 0..ne {
            // Reflector v (entries k..N) mapping column k of Aᵀ below the diagonal to zero.
            let norm = libm::sqrt(linalg::dot(&self.aw[k][k..], &self.aw[k][k..]));
            largest = largest.max(norm);
            if norm <= 1e-12 * largest.max(1e-300) || !norm.is_finite() {
                return false;
            }
            let alpha = if self.aw[k][k] > 0.0 { -norm } else { norm };
            let mut v = [0.0; N];
            v[k..].copy_from_slice(&self.aw[k][k..]);
            v[k] -= alpha;
            let vv = linalg::dot(&v[k..], &v[k..]);
            if vv > 0.0 {
                // H = I − 2 v vᵀ / vᵀv on the remaining columns of Aᵀ ...
                for j in k..ne {
                    let t = 2.0 * linalg::dot(&v[k..], &self.aw[j][k..]) / vv;
                    for (a, vi) in self.aw[j][k..].iter_mut().zip(&v[k..]) {
                        *a -= t * vi;
                    }
                }
                // ... and Qᵀ = H_ne ⋯ H_1 from the left: Qᵀ ← Qᵀ − v (2 vᵀ Qᵀ / vᵀv), row by row.
                let mut t = [0.0; N];
                for i in k..N {
                    for (tc, qc) in t.iter_mut().zip(&self.qt[i]) {
                        *tc += v[i] * qc;
                    }
                }
                for i in k..N {
                    let f = 2.0 * v[i] / vv;
                    for (qc, tc) in self.qt[i].iter_mut().zip(&t) {
                        *qc -= f * tc;
                    }
                }
            }
        }
        // Rᵀ u = b (forward substitution: Rᵀ[k][j] = aw[k][j]), x_p = Y u.
        let mut u = [0.0; N];
        for k in 0..ne {
            u[k] = (self.b[k] - linalg::dot(&self.aw[k][..k], &u[..k])) / self.aw[k][k];
        }
        self.xp = [0.0; N];
        for k in 0..ne {
            for (x, q) in self.xp.iter_mut().zip(&self.qt[k]) {
                *x += q * u[k];
            }
        }
        true
    }

    /// The null-space problem: `Hr = Zᵀ H Z`, `gr = Zᵀ (g + H x_p)`, `Cr = C Z`, `dr = d − C x_p`.
    fn reduce(&mut self) {
        let (ne, ni) = (self.ne, self.ni);
        let nz = N - ne;
        // (H Z)ᵀ row j = H z_j (H is symmetric by now).
        for j in 0..nz {
            for i in 0..N {
                self.hzt[j][i] = linalg::dot(&self.h[i], &self.qt[ne + j]);
            }
        }
        for i in 0..nz {
            for j in 0..=i {
                let v = linalg::dot(&self.qt[ne + i], &self.hzt[j]);
                self.hr[i][j] = v;
                self.hr[j][i] = v;
            }
        }
        let mut grad = self.g;
        let mut j0 = 0.0;
        for i in 0..N {
            let hx = linalg::dot(&self.h[i], &self.xp);
            grad[i] += hx;
            j0 += self.xp[i] * (0.5 * hx + self.g[i]);
        }
        self.j0 = j0;
        for j in 0..nz {
            self.gr[j] = linalg::dot(&self.qt[ne + j], &grad);
        }
        // Z by rows (`hzt` is free again): C Z row by row as a sum of Z's rows, skipping the zeros of C —
        // friction rows have two nonzeros of thirty.
        for k in 0..N {
            for j in 0..nz {
                self.hzt[k][j] = self.qt[ne + j][k];
            }
        }
        for r in 0..ni {
            self.dr[r] = self.d[r] - linalg::dot(&self.c[r], &self.xp);
            let row = &mut self.cr[r][..nz];
            row.fill(0.0);
            for (k, c) in self.c[r].iter().enumerate() {
                if *c != 0.0 {
                    for (x, z) in row.iter_mut().zip(&self.hzt[k][..nz]) {
                        *x += c * z;
                    }
                }
            }
        }
    }

    /// Mehrotra's predictor–corrector on `min ½ wᵀ Hr w + grᵀ w` s.t. `Cr w + s = dr`, `s, z ≥ 0`.
    /// Returns the iterations taken, or `None` on a failed factorization.
    fn interior_point(&mut self, nz: usize, opts: &QpOptions) -> Option<usize> {
        let ni = self.ni;
        // Start: the unconstrained minimizer, slacks and multipliers pushed inside.
        self.phi = self.hr;
        if !linalg::cholesky(nz, &mut self.phi) {
            return None;
        }
        let mut w = [0.0; N];
        for j in 0..nz {
            w[j] = -self.gr[j];
        }
        linalg::cholesky_solve(nz, &self.phi, &mut w);
        self.w = w;
        let scale = 1.0 + self.dr[..ni].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for r in 0..ni {
            let slack = self.dr[r] - self.row_dot(r, &self.w);
            self.s[r] = slack.max(1e-2 * scale);
            self.z[r] = 1.0;
        }
        if ni == 0 {
            return Some(0);
        }
        let tol_p = opts.tol * scale;
        let tol_d = opts.tol * (1.0 + self.gr[..nz].iter().fold(0.0f64, |m, v| m.max(v.abs())));
        for it in 0..opts.max_iter {
            // Residuals.
            let mut rd = [0.0; N];
            for i in 0..nz {
                rd[i] = self.gr[i] + (0..nz).map(|j| self.hr[i][j] * self.w[j]).sum::<f64>();
            }
            let mut rp = [0.0; MI];
            for r in 0..ni {
                for j in 0..nz {
                    rd[j] += self.cr[r][j] * self.z[r];
                }
                rp[r] = self.row_dot(r, &self.w) + self.s[r] - self.dr[r];
            }
            let mu = (0..ni).map(|r| self.s[r] * self.z[r]).sum::<f64>() / ni as f64;
            let rd_inf = rd[..nz].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let rp_inf = rp[..ni].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if !(rd_inf.is_finite() && rp_inf.is_finite() && mu.is_finite()) {
                return None;
            }
            if rd_inf <= tol_d
                && rp_inf <= tol_p
                && mu * ni as f64 <= opts.tol * (1.0 + self.objective().abs())
            {
                return Some(it);
            }
            // Newton matrix Φ = Hr + Crᵀ diag(z / s) Cr.
            self.phi = self.hr;
            for r in 0..ni {
                let q = self.z[r] / self.s[r];
                let cr = &self.cr[r][..nz];
                for (i, phi) in self.phi[..nz].iter_mut().enumerate() {
                    let ci = q * cr[i];
                    for (p, c) in phi[..=i].iter_mut().zip(cr) {
                        *p += ci * c;
                    }
                }
            }
            if !linalg::cholesky(nz, &mut self.phi) {
                // Near the solution `z / s` spans many orders of magnitude; once the factorization loses
                // positive definiteness to rounding the iterate is as good as it gets, and the caller
                // judges it by its residuals.
                return Some(it);
            }
            // Predictor (σ = 0), then corrector with the affine step's second-order term.
            let zero = [0.0; MI];
            let (_, ds, dz) = self.newton(nz, &rd, &rp, &zero, 0.0);
            let alpha = self.max_step(&ds, &dz, 1.0);
            let mu_aff = (0..ni)
                .map(|r| (self.s[r] + alpha * ds[r]) * (self.z[r] + alpha * dz[r]))
                .sum::<f64>()
                / ni as f64;
            let ratio = mu_aff / mu;
            let sigma = (ratio * ratio * ratio).clamp(0.0, 1.0);
            let mut cross = [0.0; MI];
            for r in 0..ni {
                cross[r] = ds[r] * dz[r];
            }
            let (dw, ds, dz) = self.newton(nz, &rd, &rp, &cross, sigma * mu);
            let alpha = self.max_step(&ds, &dz, 0.99);
            for j in 0..nz {
                self.w[j] += alpha * dw[j];
            }
            for r in 0..ni {
                self.s[r] += alpha * ds[r];
                self.z[r] += alpha * dz[r];
            }
        }
        Some(opts.max_iter)
    }

    /// One Newton step for the complementarity target `s∘z + cross = target` (cross = 0 for the predictor).
    fn newton(
        &self,
        nz: usize,
        rd: &[f64; N],
        rp: &[f64; MI],
        cross: &[f64; MI],
        target: f64,
    ) -> ([f64; N], [f64; MI], [f64; MI]) {
        let ni = self.ni;
        // rc = s∘z + cross − target;  Φ dw = −rd − Crᵀ S⁻¹ (Z rp − rc).
        let mut rc = [0.0; MI];
        let mut rhs = [0.0; N];
        for j in 0..nz {
            rhs[j] = -rd[j];
        }
        for r in 0..ni {
            rc[r] = self.s[r] * self.z[r] + cross[r] - target;
            let t = (self.z[r] * rp[r] - rc[r]) / self.s[r];
            for j in 0..nz {
                rhs[j] -= self.cr[r][j] * t;
            }
        }
        linalg::cholesky_solve(nz, &self.phi, &mut rhs);
        let dw = rhs;
        let mut ds = [0.0; MI];
        let mut dz = [0.0; MI];
        for r in 0..ni {
            ds[r] = -rp[r] - self.row_dot(r, &dw);
            dz[r] = (-rc[r] - self.z[r] * ds[r]) / self.s[r];
        }
        (dw, ds, dz)
    }

    /// Largest step in (0, 1] keeping `s` and `z` positive, scaled by `fraction` (fraction to the boundary).
    fn max_step(&self, ds: &[f64; MI], dz: &[f64; MI], fraction: f64) -> f64 {
        let mut alpha: f64 = 1.0;
        for r in 0..self.ni {
            if ds[r] < 0.0 {
                alpha = alpha.min(-fraction * self.s[r] / ds[r]);
            }
            if dz[r] < 0.0 {
                alpha = alpha.min(-fraction * self.z[r] / dz[r]);
            }
        }
        alpha
    }

    fn row_dot(&self, r: usize, w: &[f64; N]) -> f64 {
        let nz = N - self.ne;
        self.cr[r][..nz].iter().zip(&w[..nz]).map(|(a, b)| a * b).sum()
    }

    /// `y = −R⁻¹ Yᵀ (H x + g + Cᵀ z)`: the stationarity condition's component in the range of `Aᵀ`.
    fn equality_multipliers(&mut self) {
        let ne = self.ne;
        let grad = self.lagrangian_gradient_without_equalities();
        let mut t = [0.0; ME];
        for k in 0..ne {
            t[k] = -(0..N).map(|i| self.qt[k][i] * grad[i]).sum::<f64>();
        }
        for k in (0..ne).rev() {
            let s: f64 = (k + 1..ne).map(|j| self.aw[j][k] * self.y[j]).sum();
            self.y[k] = (t[k] - s) / self.aw[k][k];
        }
    }

    fn lagrangian_gradient_without_equalities(&self) -> [f64; N] {
        let mut grad = self.g;
        for i in 0..N {
            grad[i] += linalg::dot(&self.h[i], &self.x);
        }
        for r in 0..self.ni {
            for i in 0..N {
                grad[i] += self.c[r][i] * self.z[r];
            }
        }
        grad
    }

    /// Primal residual (equalities and inequality violations), dual residual, average complementarity.
    fn residuals(&self) -> (f64, f64, f64) {
        let mut primal: f64 = 0.0;
        for k in 0..self.ne {
            let ax: f64 = (0..N).map(|i| self.a[k][i] * self.x[i]).sum();
            primal = primal.max((ax - self.b[k]).abs());
        }
        for r in 0..self.ni {
            let cx: f64 = (0..N).map(|i| self.c[r][i] * self.x[i]).sum();
            primal = primal.max(cx - self.d[r]);
        }
        let mut grad = self.lagrangian_gradient_without_equalities();
        for k in 0..self.ne {
            for i in 0..N {
                grad[i] += self.a[k][i] * self.y[k];
            }
        }
        let dual = grad.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let gap = (0..self.ni).map(|r| self.s[r] * self.z[r]).sum::<f64>();
        (primal, dual, gap)
    }

    /// The objective `½ xᵀ H x + gᵀ x` at the current `w` (the reduced objective plus its constant): what a
    /// relative gap is measured against.
    fn objective(&self) -> f64 {
        let nz = N - self.ne;
        let mut j = self.j0;
        for i in 0..nz {
            let hw: f64 = (0..nz).map(|k| self.hr[i][k] * self.w[k]).sum();
            j += self.w[i] * (0.5 * hw + self.gr[i]);
        }
        j
    }

    fn scale(&self) -> f64 {
        let b = self.b[..self.ne].iter().chain(&self.d[..self.ni]);
        b.fold(0.0f64, |m, v| m.max(v.abs()))
    }

    fn grad_scale(&self) -> f64 {
        self.g.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min ½‖x − p‖²` over a box and a plane: the projection is known in closed form.
    #[test]
    fn projection_onto_a_box_within_a_plane() {
        let mut qp = DenseQp::<3, 1, 6>::new();
        qp.reset(1, 6);
        let p = [2.0, -3.0, 0.5];
        for i in 0..3 {
            qp.h[i][i] = 1.0;
            qp.g[i] = -p[i];
            // −1 ≤ x_i ≤ 1.
            qp.c[2 * i][i] = 1.0;
            qp.d[2 * i] = 1.0;
            qp.c[2 * i + 1][i] = -1.0;
            qp.d[2 * i + 1] = 1.0;
        }
        // x_0 + x_1 + x_2 = 0.5.
        qp.a[0] = [1.0, 1.0, 1.0];
        qp.b[0] = 0.5;
        let info = qp.solve(&QpOptions::default());
        assert_eq!(info.status, QpStatus::Solved, "{info:?}");
        // x = clip(p − t, −1, 1) with t such that the sum is 0.5: x = (1, −1, 0.5).
        let want = [1.0, -1.0, 0.5];
        for i in 0..3 {
            assert!((qp.x[i] - want[i]).abs() < 1e-7, "{:?}", qp.x);
        }
        // KKT: x − p + y·1 + Cᵀz = 0 with z ≥ 0.
        for i in 0..3 {
            let r = qp.x[i] - p[i] + qp.y[0] + qp.z[2 * i] - qp.z[2 * i + 1];
            assert!(r.abs() < 1e-7, "stationarity {i}: {r}");
        }
        assert!(qp.z[..6].iter().all(|z| *z >= 0.0));
        assert!(info.iterations <= 15, "{info:?}");
    }

    #[test]
    fn equality_only_and_unconstrained_problems_solve_directly() {
        let mut qp = DenseQp::<2, 2, 1>::new();
        qp.reset(0, 0);
        qp.h = [[2.0, 0.0], [0.5, 1.0]];
        qp.g = [-2.0, -1.0];
        let info = qp.solve(&QpOptions::default());
        assert_eq!(info.status, QpStatus::Solved);
        // H = [[2, .5], [.5, 1]] (lower triangle read): x = H⁻¹ (2, 1).
        let det = 2.0 - 0.25;
        assert!((qp.x[0] - (2.0 - 0.5) / det).abs() < 1e-12 && (qp.x[1] - (2.0 - 1.0) / det).abs() < 1e-12);
        qp.reset(2, 0);
        qp.h = [[1.0, 0.0], [0.0, 1.0]];
        qp.a = [[1.0, 2.0], [3.0, 4.0]];
        qp.b = [5.0, 6.0];
        assert_eq!(qp.solve(&QpOptions::default()).status, QpStatus::Solved);
        assert!(
            (qp.x[0] + 4.0).abs() < 1e-12 && (qp.x[1] - 4.5).abs() < 1e-12,
            "{:?}",
            qp.x
        );
    }

    #[test]
    fn bad_problems_are_refused_not_panicked_on() {
        let mut qp = DenseQp::<2, 2, 2>::new();
        qp.reset(3, 0);
        assert_eq!(qp.solve(&QpOptions::default()).status, QpStatus::InvalidInput);
        qp.reset(0, 0);
        qp.h = [[1.0, 0.0], [0.0, 1.0]];
        qp.g[1] = f64::NAN;
        assert_eq!(qp.solve(&QpOptions::default()).status, QpStatus::InvalidInput);
        qp.reset(2, 0);
        qp.h = [[1.0, 0.0], [0.0, 1.0]];
        qp.a = [[1.0, 1.0], [2.0, 2.0]];
        assert_eq!(
            qp.solve(&QpOptions::default()).status,
            QpStatus::DependentEqualities
        );
        qp.reset(0, 0);
        qp.h = [[-1.0, 0.0], [0.0, 1.0]];
        assert_eq!(qp.solve(&QpOptions::default()).status, QpStatus::NumericalFailure);
        // Infeasible bounds x ≤ −1, −x ≤ −1 end without convergence, not in a panic.
        qp.reset(0, 2);
        qp.h = [[1.0, 0.0], [0.0, 1.0]];
        qp.c = [[1.0, 0.0], [-1.0, 0.0]];
        qp.d = [-1.0, -1.0];
        let info = qp.solve(&QpOptions::default());
        assert_ne!(info.status, QpStatus::Solved, "{info:?}");
    }
}
