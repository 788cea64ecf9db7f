//! Friction pyramids at the feet (FORMULATION.md, "Friction cone").
//!
//! Stance foot: `|fx| ≤ μ fz`, `|fy| ≤ μ fz`, `0 ≤ fz ≤ fz_max`. Swing foot: `f = 0`.

use crate::math::max_or_nan;
use crate::math::vec3::V3;

/// Friction coefficient and the largest normal force of one foot.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrictionParams {
    pub mu: f64,
    pub fz_max: f64,
}

/// Pyramid faces per stance foot (`±fx`, `±fy` against `μ fz`).
pub const FACES: usize = 4;

impl FrictionParams {
    /// The four pyramid rows `μ fz ∓ fx`, `μ fz ∓ fy`, each ≥ 0 when satisfied.
    pub fn faces(&self, f: V3<f64>) -> [f64; FACES] {
        let m = self.mu * f[2];
        [m - f[0], m + f[0], m - f[1], m + f[1]]
    }

    /// How far a GRF lies outside its admissible set (0 inside), in newtons; NaN for a force with a NaN
    /// component.
    pub fn violation(&self, f: V3<f64>, stance: bool) -> f64 {
        if !stance {
            return f.iter().fold(0.0, |m, v| max_or_nan(m, v.abs()));
        }
        let faces = self.faces(f).iter().fold(0.0, |m, v| max_or_nan(m, -v));
        max_or_nan(max_or_nan(faces, -f[2]), f[2] - self.fz_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn violation_measures_distance_outside() {
        let p = FrictionParams {
            mu: 0.5,
            fz_max: 100.0,
        };
        assert_eq!(p.violation(V3::new(1.0, -2.0, 10.0), true), 0.0);
        assert_eq!(p.violation(V3::new(7.0, 0.0, 10.0), true), 2.0);
        assert_eq!(p.violation(V3::new(0.0, 0.0, 120.0), true), 20.0);
        assert_eq!(p.violation(V3::new(0.0, 0.0, -3.0), true), 3.0);
        assert_eq!(p.violation(V3::new(0.0, -0.25, 0.0), false), 0.25);
        for c in 0..3 {
            let mut f = V3::new(1.0, -2.0, 10.0);
            f[c] = f64::NAN;
            assert!(p.violation(f, true).is_nan(), "stance, component {c}");
            assert!(p.violation(f, false).is_nan(), "swing, component {c}");
        }
    }
}
