//! Where every variable and inequality row of one NMPC stage lives.
//!
//! Rows have fixed slots whatever the contact schedule (five friction rows per foot, one barrier row per
//! body × obstacle slot), so a warm start can carry slacks and duals across solves row by row; a mask says
//! which slots are active at a stage.

use crate::model::barrier::BODIES;
use crate::model::problem::{Problem, MAX_OBSTACLES};
use crate::model::team::{grf_offset, lambda_offset, Stance, LEGS, NLAMBDA, ROBOTS};

/// Feet of the team.
pub const FEET: usize = ROBOTS * LEGS;
/// GRF components of the team (the most stance-force variables a stage can have).
pub const NF: usize = 3 * FEET;
/// Interaction-wrench components of the team.
pub const NLAM: usize = ROBOTS * NLAMBDA;
/// Friction rows per stance foot: four pyramid faces and the upper bound on `fz` (the faces imply `fz ≥ 0`).
pub const FRICTION_ROWS: usize = 5;
/// Friction row slots per stage.
pub const NRF: usize = FEET * FRICTION_ROWS;
/// Barrier row slots per stage.
pub const NRB: usize = BODIES * MAX_OBSTACLES;
/// Inequality row slots per stage.
pub const NR: usize = NRF + NRB;

/// Input index of GRF component `c` (0..24: foot-major, robot 1 first).
pub const fn grf_index(c: usize) -> usize {
    let foot = c / 3;
    grf_offset(foot / LEGS, foot % LEGS) + c % 3
}

/// Input index of interaction-wrench component `j` (0..10: robot 1's five, then robot 2's).
pub const fn lambda_index(j: usize) -> usize {
    lambda_offset(j / NLAMBDA) + j % NLAMBDA
}

/// Slot of barrier row (body, obstacle) among a stage's rows.
pub const fn barrier_row(body: usize, obstacle: usize) -> usize {
    NRF + body * MAX_OBSTACLES + obstacle
}

/// The active variables and rows of one stage.
#[derive(Clone, Copy, Debug)]
pub struct StageLayout {
    /// Active stance-force variables: input indices, `nv` of them.
    pub vidx: [usize; NF],
    pub nv: usize,
    /// Which row slots are in use.
    pub active: [bool; NR],
}

impl StageLayout {
    pub fn new(stance: &Stance, obstacles: usize) -> Self {
        let mut l = StageLayout {
            vidx: [0; NF],
            nv: 0,
            active: [false; NR],
        };
        for foot in 0..FEET {
            if stance.contact[foot / LEGS][foot % LEGS] {
                for c in 0..3 {
                    l.vidx[l.nv] = grf_index(3 * foot + c);
                    l.nv += 1;
                }
                for r in 0..FRICTION_ROWS {
                    l.active[foot * FRICTION_ROWS + r] = true;
                }
            }
        }
        for b in 0..BODIES {
            for o in 0..obstacles {
                l.active[barrier_row(b, o)] = true;
            }
        }
        l
    }

    /// Layouts of every stage of a problem.
    pub fn all(problem: &Problem) -> [StageLayout; crate::model::problem::HORIZON] {
        core::array::from_fn(|k| StageLayout::new(&problem.stages[k], problem.obstacles.len()))
    }
}
