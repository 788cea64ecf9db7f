//! Small fixed-size vector and matrix algebra over any [`Scalar`].
//!
//! Plain arrays rather than a linear-algebra crate: the models need a handful of 3-vector operations, and
//! they must work for dual numbers as well as `f64`.

use crate::math::scalar::Scalar;

pub type V3<S> = [S; 3];
/// Row-major 3×3 matrix.
pub type M3<S> = [[S; 3]; 3];

pub fn add<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn sub<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn scale<S: Scalar>(a: V3<S>, k: f64) -> V3<S> {
    [a[0].scale(k), a[1].scale(k), a[2].scale(k)]
}

pub fn neg<S: Scalar>(a: V3<S>) -> V3<S> {
    [-a[0], -a[1], -a[2]]
}

pub fn dot<S: Scalar>(a: V3<S>, b: V3<S>) -> S {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross<S: Scalar>(a: V3<S>, b: V3<S>) -> V3<S> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A constant vector lifted into the scalar type.
pub fn lift<S: Scalar>(a: [f64; 3]) -> V3<S> {
    [S::c(a[0]), S::c(a[1]), S::c(a[2])]
}

/// `m · a`.
pub fn mul<S: Scalar>(m: &M3<S>, a: V3<S>) -> V3<S> {
    [dot(m[0], a), dot(m[1], a), dot(m[2], a)]
}

/// `mᵀ · a`.
pub fn mul_t<S: Scalar>(m: &M3<S>, a: V3<S>) -> V3<S> {
    [
        m[0][0] * a[0] + m[1][0] * a[1] + m[2][0] * a[2],
        m[0][1] * a[0] + m[1][1] * a[1] + m[2][1] * a[2],
        m[0][2] * a[0] + m[1][2] * a[1] + m[2][2] * a[2],
    ]
}

/// `a · b`.
pub fn mat_mul<S: Scalar>(a: &M3<S>, b: &M3<S>) -> M3<S> {
    core::array::from_fn(|i| {
        core::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
    })
}

/// `mᵀ`.
pub fn transpose<S: Scalar>(m: &M3<S>) -> M3<S> {
    core::array::from_fn(|i| core::array::from_fn(|j| m[j][i]))
}

/// `k · a` for a constant matrix `k`.
pub fn mul_const<S: Scalar>(k: &M3<f64>, a: V3<S>) -> V3<S> {
    let row = |r: &[f64; 3]| a[0].scale(r[0]) + a[1].scale(r[1]) + a[2].scale(r[2]);
    [row(&k[0]), row(&k[1]), row(&k[2])]
}

/// Inverse of a symmetric positive-definite 3×3 matrix (`None` if it is singular or not finite).
pub fn inverse(m: &M3<f64>) -> Option<M3<f64>> {
    let c = |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let adj = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    let det = m[0][0] * adj[0][0] + m[0][1] * adj[1][0] + m[0][2] * adj[2][0];
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for (r, row) in inv.iter_mut().enumerate() {
        for (cc, e) in row.iter_mut().enumerate() {
            *e = adj[r][cc] / det;
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_round_trip() {
        let m = [[2.0, 0.1, 0.0], [0.1, 3.0, -0.2], [0.0, -0.2, 1.5]];
        let inv = inverse(&m).unwrap();
        for r in 0..3 {
            let col: V3<f64> = [inv[0][r], inv[1][r], inv[2][r]];
            let e = mul(&m, col);
            for (i, v) in e.iter().enumerate() {
                let want = if i == r { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-14);
            }
        }
        assert!(inverse(&[[0.0; 3]; 3]).is_none());
    }
}
