//! Scoring a candidate solution of a [`Problem`]: its cost, broken down, and the largest violation of each
//! constraint family. Any solver's output can be judged by the same numbers.

use crate::math::max_or_nan;
use crate::math::vec3::V3;
use crate::model::barrier::{psi2, BODIES};
use crate::model::cost::CostBreakdown;
use crate::model::coupling;
use crate::model::problem::{Problem, Trajectory, HORIZON};
use crate::model::team::{self, grf_offset, LEGS, NX, ROBOTS};

/// Largest violation of each constraint family, each in its own units.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Violations {
    /// `max |x_{k+1} − F(x_k, u_k)|`.
    pub dynamics: f64,
    /// `max |φ̈ + k_d φ̇ + k_p φ|` over stages `0..N−1`.
    pub coupling: f64,
    /// Distance outside the friction pyramids and force bounds; swing-foot forces (N).
    pub friction: f64,
    /// `max(0, −ψ₂,k)` over bodies, obstacles, stages.
    pub barrier: f64,
    /// `max |x_0 − x_measured|`.
    pub initial_state: f64,
}

impl Violations {
    /// The largest of the five, NaN if any is (a NaN residual is no pass).
    pub fn max(&self) -> f64 {
        [
            self.dynamics,
            self.coupling,
            self.friction,
            self.barrier,
            self.initial_state,
        ]
        .iter()
        .fold(0.0, |m, v| max_or_nan(m, *v))
    }
}

/// The score of a candidate.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Evaluation {
    pub cost: CostBreakdown,
    pub violations: Violations,
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0, |m, (x, y)| max_or_nan(m, (x - y).abs()))
}

/// The cost of `traj`, broken down.
pub fn evaluate_cost(problem: &Problem, traj: &Trajectory) -> CostBreakdown {
    let w = &problem.model.weights;
    let mut cost = CostBreakdown::default();
    for k in 0..HORIZON {
        cost.stage_state += w.state_cost(&traj.x[k], &problem.xref[k], 1.0);
        let (grf, lam) = w.input_cost(&traj.u[k]);
        cost.grf += grf;
        cost.lambda += lam;
    }
    cost.terminal = w.state_cost::<f64>(&traj.x[HORIZON], &problem.xref[HORIZON], w.terminal_factor);
    cost
}

/// Cost and violations of `traj` as a solution of `problem`.
pub fn evaluate(problem: &Problem, traj: &Trajectory) -> Evaluation {
    let m = &problem.model;
    let mut v = Violations {
        initial_state: max_abs_diff(&traj.x[0], &problem.x0),
        ..Default::default()
    };
    for k in 0..HORIZON {
        let (x, u, stance) = (&traj.x[k], &traj.u[k], &problem.stages[k]);
        let next = team::discrete(&m.team, stance, x, u);
        v.dynamics = max_or_nan(v.dynamics, max_abs_diff(&next, &traj.x[k + 1]));
        let c = coupling::residual(&m.team, &m.baumgarte, stance, x, u);
        v.coupling = c.iter().fold(v.coupling, |a, r| max_or_nan(a, r.abs()));
        for i in 0..ROBOTS {
            for leg in 0..LEGS {
                let o = grf_offset(i, leg);
                let f = V3::new(u[o], u[o + 1], u[o + 2]);
                v.friction = max_or_nan(v.friction, m.friction.violation(f, stance.contact[i][leg]));
            }
        }
        for body in 0..BODIES {
            for obstacle in problem.obstacles.iter() {
                let p2 = psi2(&m.cbf, m.team.ts, x, &traj.x[k + 1], body, *obstacle);
                v.barrier = max_or_nan(v.barrier, -p2);
            }
        }
    }
    Evaluation {
        cost: evaluate_cost(problem, traj),
        violations: v,
    }
}

/// Number of decision variables of the problem as FORMULATION.md counts them.
pub const fn decision_variables() -> usize {
    (HORIZON + 1) * NX + HORIZON * team::NU
}

/// Number of constraints as FORMULATION.md counts them, for `obstacles` obstacles: initial state, and per
/// stage dynamics, coupling, four pyramid faces per foot, and one barrier row per body and obstacle.
pub const fn constraints(obstacles: usize) -> usize {
    NX + HORIZON * (NX + coupling::NPHI + ROBOTS * LEGS * crate::model::friction::FACES + BODIES * obstacles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_paper() {
        assert_eq!(decision_variables(), 596);
        assert_eq!(constraints(6), 804);
    }

    /// A NaN in any family makes the largest violation NaN: it fails every `≤` tolerance instead of
    /// scoring as the other families' value.
    #[test]
    fn a_nan_violation_is_the_largest() {
        let finite = Violations {
            dynamics: 1e-9,
            coupling: 2e-9,
            friction: 0.0,
            barrier: 3e-9,
            initial_state: 0.0,
        };
        assert_eq!(finite.max(), 3e-9);
        for family in 0..5 {
            let mut v = finite;
            *[
                &mut v.dynamics,
                &mut v.coupling,
                &mut v.friction,
                &mut v.barrier,
                &mut v.initial_state,
            ][family] = f64::NAN;
            assert!(v.max().is_nan(), "family {family}: {}", v.max());
        }
        assert!(max_abs_diff(&[0.0, 1.0, 2.0], &[0.0, f64::NAN, 2.5]).is_nan());
    }
}
