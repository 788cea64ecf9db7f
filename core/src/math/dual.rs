//! Forward-mode dual numbers and the Jacobian driver built on them.
//!
//! A [`Dual<K>`] carries a value and `K` directional derivatives. [`jacobian`] seeds `K` input columns at a
//! time, so the width trades stack size (small `K` on a microcontroller) against passes over the model.

use crate::math::scalar::Scalar;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A value and its derivatives along `K` seeded directions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const K: usize> {
    pub v: f64,
    pub d: [f64; K],
}

impl<const K: usize> Dual<K> {
    /// The `i`-th seeded variable with value `v` (derivative 1 along direction `i`).
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; K];
        if i < K {
            d[i] = 1.0;
        }
        Dual { v, d }
    }

    /// Chain rule for a scalar function with value `f` and derivative `df` at `self.v`.
    #[inline]
    fn chain(self, f: f64, df: f64) -> Self {
        let mut d = self.d;
        for di in d.iter_mut() {
            *di *= df;
        }
        Dual { v: f, d }
    }
}

impl<const K: usize> Add for Dual<K> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}
impl<const K: usize> AddAssign for Dual<K> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for (a, b) in self.d.iter_mut().zip(o.d.iter()) {
            *a += b;
        }
    }
}
impl<const K: usize> Sub for Dual<K> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}
impl<const K: usize> SubAssign for Dual<K> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for (a, b) in self.d.iter_mut().zip(o.d.iter()) {
            *a -= b;
        }
    }
}
impl<const K: usize> Mul for Dual<K> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; K];
        for (i, di) in d.iter_mut().enumerate() {
            *di = self.d[i] * o.v + self.v * o.d[i];
        }
        Dual { v: self.v * o.v, d }
    }
}
impl<const K: usize> MulAssign for Dual<K> {
    #[inline]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}
impl<const K: usize> Div for Dual<K> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let q = self.v / o.v;
        let inv = 1.0 / o.v;
        let mut d = [0.0; K];
        for (i, di) in d.iter_mut().enumerate() {
            *di = (self.d[i] - q * o.d[i]) * inv;
        }
        Dual { v: q, d }
    }
}
impl<const K: usize> Neg for Dual<K> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self.chain(-self.v, -1.0)
    }
}

impl<const K: usize> Scalar for Dual<K> {
    #[inline]
    fn c(v: f64) -> Self {
        Dual { v, d: [0.0; K] }
    }
    #[inline]
    fn value(self) -> f64 {
        self.v
    }
    fn sin(self) -> Self {
        self.chain(libm::sin(self.v), libm::cos(self.v))
    }
    fn cos(self) -> Self {
        self.chain(libm::cos(self.v), -libm::sin(self.v))
    }
    fn tan(self) -> Self {
        let t = libm::tan(self.v);
        self.chain(t, 1.0 + t * t)
    }
    fn sqrt(self) -> Self {
        let r = libm::sqrt(self.v);
        self.chain(r, 0.5 / r)
    }
    #[inline]
    fn scale(self, k: f64) -> Self {
        self.chain(self.v * k, k)
    }
}

/// Values and Jacobian of `f` at `x`: `jac[o][i] = ∂f_o/∂x_i`.
///
/// `f` is evaluated `ceil(NI / K)` times, each pass seeding `K` consecutive input columns. The values
/// returned are those of the first pass (every pass computes the same values).
pub fn jacobian<const NI: usize, const NO: usize, const K: usize, F>(
    f: F,
    x: &[f64; NI],
    jac: &mut [[f64; NI]; NO],
) -> [f64; NO]
where
    F: Fn(&[Dual<K>; NI]) -> [Dual<K>; NO],
{
    jacobian_into(f, x, |o, i, d| jac[o][i] = d)
}

/// As [`jacobian`], handing each entry to `sink(o, i, ∂f_o/∂x_i)` instead of storing one dense block: a
/// caller that keeps the Jacobian in pieces needs no `NO × NI` block besides them.
pub fn jacobian_into<const NI: usize, const NO: usize, const K: usize, F, S>(
    f: F,
    x: &[f64; NI],
    mut sink: S,
) -> [f64; NO]
where
    F: Fn(&[Dual<K>; NI]) -> [Dual<K>; NO],
    S: FnMut(usize, usize, f64),
{
    let mut values = [0.0; NO];
    let mut c0 = 0;
    while c0 < NI {
        let seeded: [Dual<K>; NI] = core::array::from_fn(|i| {
            if i >= c0 && i < c0 + K {
                Dual::var(x[i], i - c0)
            } else {
                Dual::c(x[i])
            }
        });
        let out = f(&seeded);
        for (o, y) in out.iter().enumerate() {
            if c0 == 0 {
                values[o] = y.v;
            }
            for j in 0..K.min(NI - c0) {
                sink(o, c0 + j, y.d[j]);
            }
        }
        c0 += K.max(1);
    }
    values
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_rules() {
        let x = Dual::<1>::var(0.7, 0);
        let y = (x.sin() * x.cos() + x.tan() / x.sqrt()).scale(2.0) - x * x;
        let v = 0.7_f64;
        let dy = 2.0
            * (libm::cos(2.0 * v)
                + ((1.0 + libm::tan(v).powi(2)) * libm::sqrt(v) - libm::tan(v) * 0.5 / libm::sqrt(v)) / v)
            - 2.0 * v;
        assert!((y.d[0] - dy).abs() < 1e-12, "{} vs {}", y.d[0], dy);
    }

    #[test]
    fn jacobian_in_chunks_matches_full_width() {
        let f = |x: &[Dual<2>; 3]| [x[0] * x[1], x[2].sin() + x[0]];
        let g = |x: &[Dual<3>; 3]| [x[0] * x[1], x[2].sin() + x[0]];
        let x = [1.5, -2.0, 0.3];
        let (mut j1, mut j2) = ([[0.0; 3]; 2], [[0.0; 3]; 2]);
        let v1 = jacobian(f, &x, &mut j1);
        let v2 = jacobian(g, &x, &mut j2);
        assert_eq!(v1, v2);
        assert_eq!(j1, j2);
        assert_eq!(j1, [[-2.0, 1.5, 0.0], [1.0, 0.0, libm::cos(0.3)]]);
    }
}
