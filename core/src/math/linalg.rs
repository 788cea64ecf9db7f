//! Dense kernels on fixed-capacity row-major blocks with a run-time active size.
//!
//! The NMPC's blocks have compile-time capacities (36 states, up to 24 stance-force components) but the
//! active input size changes with the contact schedule, so kernels take the active sizes as arguments and
//! never touch entries beyond them. Loops run `i, k, j` so the innermost one walks a row (vectorizes).
//!
//! Why not nalgebra (`cargo bench -p tandem-core --bench linalg`; nalgebra 0.33 no_std, Xeon @ 2.00 GHz,
//! 2 shared cores, medians of six alternating runs): its fixed-size `Cholesky` must run at the capacity,
//! padded by identity, because `nv` varies at run time — factor and solve against 36 columns 26.2 µs here
//! vs 56.4 at `nv` = 24, 7.19 vs 56.4 padded (17.5 exact-size) at `nv` = 12. Its `gemm_tr`/`gemm` are
//! faster than row-update products, but the tiled ones of [`super::gemm`] beat both (the bench prints all
//! three side by side).

use super::flops;

/// A block of `R` rows of capacity `C`.
pub type Block<const R: usize, const C: usize> = [[f64; C]; R];

/// `out[..n][..m] = a[..m][..n]ᵀ`.
pub fn transpose_into<const CA: usize, const CO: usize>(
    m: usize,
    n: usize,
    a: &[[f64; CA]],
    out: &mut [[f64; CO]],
) {
    for i in 0..m {
        for j in 0..n {
            out[j][i] = a[i][j];
        }
    }
}

/// Entries of a packed triangle of an `n × n` matrix (diagonal included).
pub const fn packed_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Index of entry `(i, j)`, `j ≤ i`, of a lower triangle packed by rows ([`pack_lower`]); the same for every
/// size, so a triangle of a smaller active size packs into the front of the same storage.
#[inline]
fn lower_index(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

/// Packs the upper triangle of the leading `n × n` block by rows into `out[..packed_len(n)]`: the storage
/// of a symmetric matrix.
#[inline]
pub fn pack_upper<const C: usize>(n: usize, a: &[[f64; C]], out: &mut [f64]) {
    let mut o = 0;
    for i in 0..n {
        out[o..o + n - i].copy_from_slice(&a[i][i..n]);
        o += n - i;
    }
}

/// The full `n × n` symmetric matrix whose upper triangle `p` holds ([`pack_upper`]).
#[inline]
pub fn unpack_symmetric<const C: usize>(n: usize, p: &[f64], out: &mut [[f64; C]]) {
    let mut o = 0;
    for i in 0..n {
        out[i][i..n].copy_from_slice(&p[o..o + n - i]);
        o += n - i;
    }
    for i in 0..n {
        for j in 0..i {
            out[i][j] = out[j][i];
        }
    }
}

/// `y[..n] (+)= S x[..n]` for the symmetric `S` packed by [`pack_upper`]. Each entry is the dense row's sum
/// in column order (left to right), yet the packed rows are only read
/// contiguously: the part of row `r` left of the diagonal is column `r` above it, so it is accumulated in
/// `head[r]` while the rows above are walked. Rows go in pairs so that two sums advance at once (a single
/// one would wait on its own additions).
#[inline]
pub fn mul_sym_packed_v<const C: usize>(n: usize, p: &[f64], x: &[f64; C], y: &mut [f64; C], acc: bool) {
    flops::add(2 * n * n);
    let mut head = [0.0; C];
    let store = |y: &mut [f64; C], i: usize, s: f64| y[i] = if acc { y[i] + s } else { s };
    let mut rest = p;
    let mut i = 0;
    while i + 1 < n {
        let (r0, tail) = rest.split_at(n - i);
        let (r1, tail) = tail.split_at(n - i - 1);
        rest = tail;
        let (x0, x1) = (x[i], x[i + 1]);
        let mut s0 = head[i] + r0[0] * x0 + r0[1] * x1;
        let mut s1 = head[i + 1] + r0[1] * x0 + r1[0] * x1;
        let right = r0[2..].iter().zip(&r1[1..]).zip(&x[i + 2..n]);
        for (((a, b), xj), h) in right.zip(&mut head[i + 2..n]) {
            s0 += a * xj;
            s1 += b * xj;
            *h = *h + a * x0 + b * x1;
        }
        store(y, i, s0);
        store(y, i + 1, s1);
        i += 2;
    }
    if i < n {
        store(y, i, head[i] + rest[0] * x[i]);
    }
}

/// Packs the lower triangle of the leading `n × n` block by rows into `out[..packed_len(n)]` (a triangular
/// factor).
#[inline]
pub fn pack_lower<const C: usize>(n: usize, a: &[[f64; C]], out: &mut [f64]) {
    for i in 0..n {
        let o = lower_index(i, 0);
        out[o..=o + i].copy_from_slice(&a[i][..=i]);
    }
}

/// `y[..m] (+)= a[..m][..n] · x[..n]`, each entry a [`dot`].
pub fn mul_nv<const CA: usize>(m: usize, n: usize, a: &[[f64; CA]], x: &[f64], y: &mut [f64], acc: bool) {
    for i in 0..m {
        let s = dot(&a[i][..n], &x[..n]);
        y[i] = if acc { y[i] + s } else { s };
    }
}

/// `a · b` over the shorter length, with four partial sums so that the multiply-adds pipeline (a single
/// running sum serializes on its own latency, and cannot be vectorized without changing its rounding).
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    flops::add(2 * n);
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `y[..n] (+)= a[..m][..n]ᵀ · x[..m]`.
pub fn mul_tv<const CA: usize>(m: usize, n: usize, a: &[[f64; CA]], x: &[f64], y: &mut [f64], acc: bool) {
    if !acc {
        y[..n].fill(0.0);
    }
    for i in 0..m {
        let xi = x[i];
        if xi != 0.0 {
            flops::add(2 * n);
            for (yj, aij) in y[..n].iter_mut().zip(&a[i][..n]) {
                *yj += aij * xi;
            }
        }
    }
}

/// In-place Cholesky `a = L Lᵀ` of the leading `n × n` block (lower triangle used and overwritten).
/// Returns `false` if a pivot is not positive and finite.
pub fn cholesky<const C: usize>(n: usize, a: &mut [[f64; C]]) -> bool {
    for j in 0..n {
        // The pivot (2j and a square root), then each entry below it (2j and a division).
        flops::add((2 * j + 1) * (n - j));
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = libm::sqrt(d);
        a[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place for one vector, `l` from [`cholesky`].
pub fn cholesky_solve<const C: usize>(n: usize, l: &[[f64; C]], b: &mut [f64]) {
    cholesky_solve_by(n, |i, j| l[i][j], b);
}

/// [`cholesky_solve`] with the factor packed by [`pack_lower`].
#[inline]
pub fn cholesky_solve_packed(n: usize, l: &[f64], b: &mut [f64]) {
    cholesky_solve_by(n, |i, j| l[lower_index(i, j)], b);
}

/// Forward and back substitution with the factor's entries `l(i, j)`, `j ≤ i`, however they are stored.
#[inline(always)]
fn cholesky_solve_by(n: usize, l: impl Fn(usize, usize) -> f64, b: &mut [f64]) {
    flops::add(2 * n * n);
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l(i, k) * b[k];
        }
        b[i] = s / l(i, i);
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l(k, i) * b[k];
        }
        b[i] = s / l(i, i);
    }
}

/// Solves `L Lᵀ X = B` in place for `m` right-hand-side columns stored as the rows' first `m` entries of
/// `b[..n]` (that is, `B` is `n × m`, row-major).
pub fn cholesky_solve_cols<const C: usize, const CB: usize>(
    n: usize,
    m: usize,
    l: &[[f64; C]],
    b: &mut [[f64; CB]],
) {
    for i in 0..n {
        for k in 0..i {
            let lik = l[i][k];
            if lik != 0.0 {
                flops::add(2 * m);
                let (head, tail) = b.split_at_mut(i);
                for (x, y) in tail[0][..m].iter_mut().zip(&head[k][..m]) {
                    *x -= lik * y;
                }
            }
        }
        let inv = 1.0 / l[i][i];
        flops::add(m + 1);
        for x in b[i][..m].iter_mut() {
            *x *= inv;
        }
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let lki = l[k][i];
            if lki != 0.0 {
                flops::add(2 * m);
                let (head, tail) = b.split_at_mut(k);
                for (x, y) in head[i][..m].iter_mut().zip(&tail[0][..m]) {
                    *x -= lki * y;
                }
            }
        }
        let inv = 1.0 / l[i][i];
        flops::add(m + 1);
        for x in b[i][..m].iter_mut() {
            *x *= inv;
        }
    }
}

/// LU factorization with partial pivoting of the leading `n × n` block, in place. Returns `false` when a
/// pivot is below `tiny` times the largest entry (numerically singular) or not finite.
pub fn lu<const C: usize>(n: usize, a: &mut [[f64; C]], piv: &mut [usize]) -> bool {
    let scale = a
        .iter()
        .take(n)
        .flat_map(|r| r[..n].iter())
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    for j in 0..n {
        let mut p = j;
        for i in j + 1..n {
            if a[i][j].abs() > a[p][j].abs() {
                p = i;
            }
        }
        piv[j] = p;
        if p != j {
            a.swap(p, j);
        }
        let d = a[j][j];
        // Written so that a NaN pivot fails too.
        if d.abs().partial_cmp(&(1e-13 * scale)) != Some(core::cmp::Ordering::Greater) {
            return false;
        }
        for i in j + 1..n {
            let f = a[i][j] / d;
            a[i][j] = f;
            flops::add(1);
            if f != 0.0 {
                flops::add(2 * (n - j - 1));
                let (head, tail) = a.split_at_mut(i);
                for (x, y) in tail[0][j + 1..n].iter_mut().zip(&head[j][j + 1..n]) {
                    *x -= f * y;
                }
            }
        }
    }
    true
}

/// Solves `A x = b` in place with the factors from [`lu`].
pub fn lu_solve<const C: usize>(n: usize, a: &[[f64; C]], piv: &[usize], b: &mut [f64]) {
    flops::add(n * (2 * n).saturating_sub(1));
    for j in 0..n {
        b.swap(j, piv[j]);
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i][k] * b[k];
        }
        b[i] = s;
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[i][k] * b[k];
        }
        b[i] = s / a[i][i];
    }
}

/// Solves `Aᵀ x = b` in place with the factors from [`lu`] (`P A = L U`, so `Aᵀ = Uᵀ Lᵀ P`).
pub fn lu_solve_t<const C: usize>(n: usize, a: &[[f64; C]], piv: &[usize], b: &mut [f64]) {
    flops::add(n * (2 * n).saturating_sub(1));
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[k][i] * b[k];
        }
        b[i] = s / a[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k][i] * b[k];
        }
        b[i] = s;
    }
    for j in (0..n).rev() {
        b.swap(j, piv[j]);
    }
}

/// Solves `A X = B` in place for the `m` columns of `B` (`n × m`, row-major) with the factors from [`lu`].
pub fn lu_solve_cols<const C: usize, const CB: usize>(
    n: usize,
    m: usize,
    a: &[[f64; C]],
    piv: &[usize],
    b: &mut [[f64; CB]],
) {
    for j in 0..n {
        b.swap(j, piv[j]);
    }
    for i in 0..n {
        let (head, tail) = b.split_at_mut(i);
        for k in 0..i {
            let f = a[i][k];
            if f != 0.0 {
                flops::add(2 * m);
                for (x, y) in tail[0][..m].iter_mut().zip(&head[k][..m]) {
                    *x -= f * y;
                }
            }
        }
    }
    for i in (0..n).rev() {
        let (head, tail) = b.split_at_mut(i + 1);
        for k in i + 1..n {
            let f = a[i][k];
            if f != 0.0 {
                flops::add(2 * m);
                for (x, y) in head[i][..m].iter_mut().zip(&tail[k - i - 1][..m]) {
                    *x -= f * y;
                }
            }
        }
        let inv = 1.0 / a[i][i];
        flops::add(m + 1);
        for x in head[i][..m].iter_mut() {
            *x *= inv;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_and_lu_solve() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let mut l = a;
        assert!(cholesky(3, &mut l));
        let mut x = [1.0, 2.0, 3.0];
        cholesky_solve(3, &l, &mut x);
        let mut ax = [0.0; 3];
        mul_nv(3, 3, &a, &x, &mut ax, false);
        for (v, w) in ax.iter().zip([1.0, 2.0, 3.0]) {
            assert!((v - w).abs() < 1e-13);
        }
        let mut cols = [[1.0, 0.0], [2.0, 1.0], [3.0, 0.0]];
        cholesky_solve_cols(3, 2, &l, &mut cols);
        assert!((cols[0][0] - x[0]).abs() < 1e-14 && (cols[2][0] - x[2]).abs() < 1e-14);

        let g = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]];
        let (mut f, mut piv) = (g, [0; 3]);
        assert!(lu(3, &mut f, &mut piv));
        let mut y = [1.0, -1.0, 2.0];
        lu_solve(3, &f, &piv, &mut y);
        let mut gy = [0.0; 3];
        mul_nv(3, 3, &g, &y, &mut gy, false);
        for (v, w) in gy.iter().zip([1.0, -1.0, 2.0]) {
            assert!((v - w).abs() < 1e-13);
        }
        let mut yt = [1.0, -1.0, 2.0];
        lu_solve_t(3, &f, &piv, &mut yt);
        let gt = [
            [g[0][0], g[1][0], g[2][0]],
            [g[0][1], g[1][1], g[2][1]],
            [g[0][2], g[1][2], g[2][2]],
        ];
        mul_nv(3, 3, &gt, &yt, &mut gy, false);
        for (v, w) in gy.iter().zip([1.0, -1.0, 2.0]) {
            assert!((v - w).abs() < 1e-13);
        }
        let mut cols = [[1.0, 5.0], [-1.0, 0.0], [2.0, 1.0]];
        lu_solve_cols(3, 2, &f, &piv, &mut cols);
        assert!((cols[0][0] - y[0]).abs() < 1e-13 && (cols[2][0] - y[2]).abs() < 1e-13);
        let mut c1 = [5.0, 0.0, 1.0];
        lu_solve(3, &f, &piv, &mut c1);
        assert!((cols[1][1] - c1[1]).abs() < 1e-13);
        let mut sing = [[1.0, 2.0], [2.0, 4.0]];
        assert!(!lu(2, &mut sing, &mut [0; 2]));
        assert!(!cholesky(2, &mut [[1.0, 2.0], [2.0, 1.0]]));
    }

    /// `Σ_{j<n} a[j] x[j]`, left to right.
    fn sequential_sum(n: usize, a: &[f64], x: &[f64]) -> f64 {
        (0..n).fold(0.0, |s, j| s + a[j] * x[j])
    }

    #[test]
    fn packed_storage_gives_the_dense_results() {
        let a = [
            [4.0, 1.0, 0.5, 0.1],
            [1.0, 3.0, 0.2, -0.3],
            [0.5, 0.2, 2.0, 0.7],
            [0.1, -0.3, 0.7, 5.0],
        ];
        let n = 4;
        let mut up = [0.0; packed_len(4)];
        pack_upper(n, &a, &mut up);
        let mut full = [[0.0; 4]; 4];
        unpack_symmetric(n, &up, &mut full);
        assert_eq!(full, a);
        let x = [0.3, -1.7, 2.9, 0.11];
        let mut y2 = [1.0; 4];
        mul_sym_packed_v(n, &up, &x, &mut y2, true);
        assert_eq!(y2, core::array::from_fn(|i| 1.0 + sequential_sum(n, &a[i], &x)));
        // Exactly the dense sums, for odd and even sizes.
        for m in [1, 2, 5, 36, 37] {
            let s: [[f64; 37]; 37] = core::array::from_fn(|i| {
                core::array::from_fn(|j| libm::sin((1 + i * j + i + j) as f64) / (1.0 + (i + j) as f64))
            });
            let mut sp = [0.0; packed_len(37)];
            pack_upper(m, &s, &mut sp);
            let x: [f64; 37] = core::array::from_fn(|i| libm::cos(3.0 * i as f64) * 1e3);
            let mut y2 = [0.0; 37];
            mul_sym_packed_v(m, &sp, &x, &mut y2, false);
            let y1: [f64; 37] =
                core::array::from_fn(|i| if i < m { sequential_sum(m, &s[i], &x) } else { 0.0 });
            assert_eq!(y1, y2, "size {m}");
        }
        // A factor of a smaller active size (3) in storage for 4.
        let mut l = a;
        assert!(cholesky(3, &mut l));
        let mut lp = [f64::NAN; packed_len(4)];
        pack_lower(3, &l, &mut lp);
        let (mut b1, mut b2) = (x, x);
        cholesky_solve(3, &l, &mut b1);
        cholesky_solve_packed(3, &lp, &mut b2);
        assert_eq!(b1, b2);
    }

    #[test]
    fn products_respect_active_sizes() {
        let a = [[1.0, 2.0, 9.0], [3.0, 4.0, 9.0]];
        let mut y = [0.0; 3];
        mul_tv(2, 3, &a, &[1.0, 1.0], &mut y, false);
        assert_eq!(y, [4.0, 6.0, 18.0]);
    }
}
