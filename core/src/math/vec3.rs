//! Small fixed-size vector and matrix algebra over any [`Scalar`].
//!
//! Plain arrays and hand-written products rather than `nalgebra`'s operators: the models run over dual
//! numbers, and nalgebra's matrix products go through `gemv`/`gemm`, whose `alpha = 1` scalings and
//! `beta = 1` accumulations are free for `f64` but a full dual product each for `Dual<K>`. Measured with
//! criterion on the SRB accelerations ([`accelerations`](crate::model::srb::accelerations)) over
//! `Dual<12>` (the NMPC's Jacobian width; nalgebra 0.35, whose `gemv` is 0.33's; Xeon @ 2.00 GHz, 2
//! cores, four alternating runs): these helpers 1.08–1.46 µs (median 1.19), nalgebra's `*` and `tr_mul`
//! 1.98–3.55 µs (median 2.46, 2.1×), with bit-identical values and derivatives; a lone 3×3
//! matrix–vector product 0.22 µs against 0.77 µs. The same hand-written products over
//! `nalgebra::Matrix3`/`Vector3` storage measured 1.08–1.22 µs, as fast as the arrays. The 3×3
//! [`inverse`] (f64, at setup) is nalgebra's.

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

/// Inverse of a 3×3 matrix (`None` if it is singular or the inverse not finite), by `nalgebra`'s cofactor
/// formula: the same products in the same order as the adjugate written out, so bit for bit the same.
pub fn inverse(m: &M3<f64>) -> Option<M3<f64>> {
    let inv = nalgebra::Matrix3::from_fn(|r, c| m[r][c]).try_inverse()?;
    inv.iter()
        .all(|v| v.is_finite())
        .then(|| core::array::from_fn(|r| core::array::from_fn(|c| inv[(r, c)])))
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
