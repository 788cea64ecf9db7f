//! One NMPC problem instance, statically sized: the model, the measured state, the references, the contact
//! schedule with footholds, and the obstacles (FORMULATION.md, "Problem instance file").

use crate::model::barrier::CbfParams;
use crate::model::cost::Weights;
use crate::model::coupling::Baumgarte;
use crate::model::friction::FrictionParams;
use crate::model::team::{Stance, TeamParams, NU, NX};

/// Horizon length N (stages); the reference formulation's 8.
pub const HORIZON: usize = 8;
/// Most obstacles a problem can carry.
pub const MAX_OBSTACLES: usize = 16;

/// The model block of an instance.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModelParams {
    pub team: TeamParams,
    pub friction: FrictionParams,
    pub weights: Weights,
    pub cbf: CbfParams,
    pub baumgarte: Baumgarte,
}

/// A whole NMPC problem.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub model: ModelParams,
    /// Measured state; `x₀` is fixed to it.
    pub x0: [f64; NX],
    /// References `x_ref,0..N`.
    pub xref: [[f64; NX]; HORIZON + 1],
    /// Contacts and footholds of stages `0..N`.
    pub stages: [Stance; HORIZON],
    /// Obstacle centres in the plane (m).
    pub obstacles: heapless::Vec<[f64; 2], MAX_OBSTACLES>,
}

/// A candidate solution: states `x_0..N` and inputs `u_0..N−1`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub x: [[f64; NX]; HORIZON + 1],
    pub u: [[f64; NU]; HORIZON],
}

/// What was wrong with an input, naming the field as the instance file does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InvalidInput {
    pub field: &'static str,
    pub reason: Reason,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reason {
    /// NaN or infinite.
    NotFinite,
    /// A quantity that must be positive (mass, time step, friction, …) is not.
    NotPositive,
    /// A quantity outside its meaningful range (e.g. a class-K gain outside (0, 1]).
    OutOfRange,
    /// More obstacles than [`MAX_OBSTACLES`].
    TooMany,
}

impl core::fmt::Display for InvalidInput {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let why = match self.reason {
            Reason::NotFinite => "is NaN or infinite",
            Reason::NotPositive => "must be positive",
            Reason::OutOfRange => "is out of range",
            Reason::TooMany => "has more entries than the compile-time capacity",
        };
        write!(f, "`{}` {}", self.field, why)
    }
}

fn check_finite<'a>(
    field: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<(), InvalidInput> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(InvalidInput {
            field,
            reason: Reason::NotFinite,
        })
    }
}

fn check_positive(field: &'static str, v: f64) -> Result<(), InvalidInput> {
    check_finite(field, [&v])?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(InvalidInput {
            field,
            reason: Reason::NotPositive,
        })
    }
}

fn check_unit_gain(field: &'static str, v: f64) -> Result<(), InvalidInput> {
    check_finite(field, [&v])?;
    if v > 0.0 && v <= 1.0 {
        Ok(())
    } else {
        Err(InvalidInput {
            field,
            reason: Reason::OutOfRange,
        })
    }
}

/// The SRB parameters' fields are public: a caller may have set them by hand, so they are checked again
/// here — finite, and the stored inverse really the inverse of a positive definite inertia.
fn check_inertia(field: &'static str, p: &crate::model::srb::SrbParams) -> Result<(), InvalidInput> {
    check_finite(field, p.inertia_body.iter().chain(p.inertia_body_inv.iter()))?;
    match crate::model::srb::SrbParams::new(p.mass, p.inertia_body) {
        Ok(fresh) => {
            let close = fresh
                .inertia_body_inv
                .iter()
                .zip(p.inertia_body_inv.iter())
                .all(|(a, b)| (a - b).abs() <= 1e-9 * (1.0 + a.abs()));
            if close {
                Ok(())
            } else {
                Err(InvalidInput {
                    field,
                    reason: Reason::OutOfRange,
                })
            }
        }
        Err(_) => Err(InvalidInput {
            field,
            reason: Reason::OutOfRange,
        }),
    }
}

impl ModelParams {
    /// The reference formulation's model of `team` (FORMULATION.md, "Paper values"): μ = 0.6,
    /// fz_max = 150 N, the paper's weights, α₁ = 0.4, α₂ = 0.04 with margin `d_thr`, no Baumgarte terms.
    pub fn paper(team: TeamParams, d_thr: f64) -> ModelParams {
        ModelParams {
            team,
            friction: FrictionParams {
                mu: 0.6,
                fz_max: 150.0,
            },
            weights: Weights::PAPER,
            cbf: CbfParams {
                d_thr,
                alpha1: 0.4,
                alpha2: 0.04,
            },
            baumgarte: Baumgarte::default(),
        }
    }

    /// Checks the scalars that [`SrbParams`](crate::model::srb::SrbParams) does not already guard.
    pub fn validate(&self) -> Result<(), InvalidInput> {
        let t = &self.team;
        check_positive("model.ts", t.ts)?;
        check_positive("model.gravity", t.gravity)?;
        check_positive("model.mu", self.friction.mu)?;
        check_positive("model.fz_max", self.friction.fz_max)?;
        check_positive("model.robot.mass", t.robot.mass)?;
        check_positive("model.payload.mass", t.payload.mass)?;
        check_finite("model.robot.mount_body", &t.robot_mount)?;
        check_finite("model.payload.mounts_body", t.payload_mounts.iter().flatten())?;
        let w = &self.weights;
        check_finite("model.weights.q", &w.q)?;
        check_finite("model.weights.r_lambda", &w.r_lambda)?;
        check_finite("model.weights.terminal_factor", [&w.terminal_factor])?;
        check_finite("model.weights.r_grf", [&w.r_grf])?;
        let nonneg =
            w.q.iter()
                .chain(w.r_lambda.iter())
                .chain([&w.terminal_factor, &w.r_grf])
                .all(|v| *v >= 0.0);
        if !nonneg {
            return Err(InvalidInput {
                field: "model.weights",
                reason: Reason::OutOfRange,
            });
        }
        check_finite("model.cbf.d_thr", [&self.cbf.d_thr])?;
        if self.cbf.d_thr < 0.0 {
            return Err(InvalidInput {
                field: "model.cbf.d_thr",
                reason: Reason::OutOfRange,
            });
        }
        check_inertia("model.robot.inertia_body", &t.robot)?;
        check_inertia("model.payload.inertia_body", &t.payload)?;
        check_unit_gain("model.cbf.alpha1", self.cbf.alpha1)?;
        check_unit_gain("model.cbf.alpha2", self.cbf.alpha2)?;
        check_finite("model.baumgarte", [&self.baumgarte.kp, &self.baumgarte.kd])
    }
}

impl Problem {
    /// Refuses anything a solver should not be handed: NaN or infinite numbers, non-physical parameters.
    pub fn validate(&self) -> Result<(), InvalidInput> {
        self.model.validate()?;
        check_finite("x0", &self.x0)?;
        check_finite("xref", self.xref.iter().flatten())?;
        check_finite(
            "feet",
            self.stages.iter().flat_map(|s| s.feet.iter().flatten().flatten()),
        )?;
        check_finite("obstacles", self.obstacles.iter().flatten())
    }
}

impl Problem {
    /// The same task one sample later, as a closed loop sees it: measured state `x0`, references and
    /// contact stages moved forward one stage (the last reference extrapolated along its last step, the
    /// last stage's contacts repeated with its footholds carried along by the robot's reference motion).
    pub fn shifted(&self, x0: &[f64; NX]) -> Problem {
        let mut next = self.clone();
        next.x0 = *x0;
        next.xref.copy_within(1.., 0);
        for i in 0..NX {
            next.xref[HORIZON][i] = 2.0 * self.xref[HORIZON][i] - self.xref[HORIZON - 1][i];
        }
        next.stages.copy_within(1.., 0);
        let last = &mut next.stages[HORIZON - 1];
        for (i, feet) in last.feet.iter_mut().enumerate() {
            let o = crate::model::team::state_offset(i);
            for foot in feet.iter_mut() {
                for c in 0..2 {
                    foot[c] += self.xref[HORIZON][o + c] - self.xref[HORIZON - 1][o + c];
                }
            }
        }
        next
    }
}

impl Trajectory {
    pub fn validate(&self) -> Result<(), InvalidInput> {
        check_finite("x", self.x.iter().flatten())?;
        check_finite("u", self.u.iter().flatten())
    }
}
