//! The numbers the models compute with: the [`Scalar`](scalar::Scalar) trait, forward-mode
//! [`Dual`](dual::Dual) numbers for exact Jacobians, 3-vectors and ZYX rotations, and the dense kernels of
//! the NMPC's Riccati recursion (its tiled products, with their SIMD path, in [`gemm`]), and [`max_or_nan`],
//! the maximum every check and reported worst case takes.

pub mod dual;
pub mod flops;
pub mod gemm;
pub mod linalg;
pub mod rotation;
pub mod scalar;
pub mod vec3;

/// The larger of `a` and `b`, and NaN if either is NaN. `f64::max` returns the other operand when one is
/// NaN, so `fold(0.0, f64::max)` over residuals scores a NaN residual as zero and a check on it passes;
/// this is the maximum for checks and reported worst cases (`xs.fold(0.0, max_or_nan)`), where a NaN must
/// come out as NaN and fail every `≤` bound.
pub fn max_or_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

#[cfg(test)]
mod tests {
    use super::max_or_nan;

    #[test]
    fn max_or_nan_propagates_nan_where_f64_max_drops_it() {
        assert_eq!(max_or_nan(1.0, 2.0), 2.0);
        assert_eq!(max_or_nan(-3.0, -4.0), -3.0);
        assert_eq!(max_or_nan(f64::NEG_INFINITY, 0.0), 0.0);
        assert_eq!(max_or_nan(1.0, f64::INFINITY), f64::INFINITY);
        assert!(max_or_nan(f64::NAN, 1.0).is_nan());
        assert!(max_or_nan(1.0, f64::NAN).is_nan());
        // Anywhere in a fold, first, in the middle or last, the NaN is the result.
        for at in 0..3 {
            let mut r = [0.5, 2.0, 1.0];
            r[at] = f64::NAN;
            assert_eq!(
                r.iter().copied().fold(0.0, f64::max),
                if at == 1 { 1.0 } else { 2.0 }
            );
            let worst = r.iter().copied().fold(0.0, max_or_nan);
            assert!(worst.is_nan(), "NaN at {at}: {worst}");
            let within = worst <= 1e-9;
            assert!(!within, "a bound on the maximum passes a NaN residual");
        }
        assert_eq!([0.5, 2.0, 1.0].iter().copied().fold(0.0, max_or_nan), 2.0);
    }
}
