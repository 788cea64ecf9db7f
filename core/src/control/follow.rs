//! Following an NMPC plan with a whole-body controller: what one robot's WBC needs of one plan
//! ([`RobotPlan`], small and `Copy` so that a host can hand it from the NMPC's thread to the WBC's without
//! locks), and the WBC's targets at any instant of the plan's tick ([`PlanFollower`]).
//!
//! Within each of the plan's first [`PLAN_STAGES`] stages the SRB state is interpolated linearly between the
//! stage's ends, and the stage's GRFs, interaction wrench and stance flags apply; a foot in the air follows
//! [`swing`] from where it lifted off to the planner's foothold, arriving at its touchdown time.
//!
//! A plan is followed from the time its first stage starts (the measurement it was solved from), but on a
//! robot it arrives only when its solve is done: 9–24 ms later on a loaded two-core computer, against a
//! sample time of 16.7 ms. Carried past its first stage, it is still followed at the stage of the moment
//! until the next one arrives; holding it at the end of its first would freeze the reference state and keep
//! its contacts past a touchdown or lift-off for most of each tick. Beyond its last stage the state is held
//! at that stage's end (how old a plan may be before it is not followed at all is the host's to decide).

use crate::control::gait::swing;
use crate::control::planner::Planner;
use crate::math::vec3::V3;
use crate::model::problem::{Problem, Trajectory};
use crate::model::team::{grf_offset, lambda_offset, state_offset, LEGS, NX, ROBOTS};
use crate::nmpc::Outcome;
use crate::wbc::WbcTargets;

/// Where a foot in the air lands (the ground point of its foothold, world) and when (host time, s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landing {
    pub foothold: V3<f64>,
    pub touchdown: f64,
}

/// Stages of a plan a robot carries: enough to be followed two sample times late.
pub const PLAN_STAGES: usize = 3;

/// One robot's share of one NMPC plan: its first [`PLAN_STAGES`] stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotPlan {
    /// Host time of the plan's stage 0 (s) and the NMPC's sample time.
    pub t0: f64,
    pub ts: f64,
    /// The robot's SRB state at the stages' ends, `x[s]` starting stage `s` (FORMULATION.md's
    /// `(p, θ, ṗ, ω)`).
    pub x: [[f64; 12]; PLAN_STAGES + 1],
    /// The GRFs to apply (stance feet) per stage, FR, FL, RR, RL.
    pub grf: [[V3<f64>; LEGS]; PLAN_STAGES],
    /// The interaction wrench the payload exerts at the mount (world) per stage: force and torque.
    pub mount_force: [V3<f64>; PLAN_STAGES],
    pub mount_torque: [V3<f64>; PLAN_STAGES],
    /// Stance flags per stage.
    pub contact: [[bool; LEGS]; PLAN_STAGES],
    /// The next landing of every foot that is in the air at one of the stages (`None` for a foot standing
    /// throughout, or when the planner has none).
    pub landing: [Option<Landing>; LEGS],
}

impl RobotPlan {
    /// Robot `robot`'s share of the plan `plan` of tick `tick` (stage 0 at host time `t0`) for `problem`,
    /// made by `planner` from the measured state `measured`; `grf` are the GRFs of stage 0 (the plan's
    /// first), or after a failed solve (`failed`, see [`hold_grfs`]) the last good ones, which then apply
    /// at every stage: a plan that failed is not trusted for its later forces either.
    #[allow(clippy::too_many_arguments)]
    pub fn from_nmpc(
        robot: usize,
        tick: u64,
        t0: f64,
        problem: &Problem,
        plan: &Trajectory,
        planner: &Planner,
        measured: &[f64; NX],
        (grf, failed): (&[V3<f64>; LEGS], bool),
    ) -> RobotPlan {
        let o = state_offset(robot);
        let ts = problem.model.team.ts;
        let lam = lambda_offset(robot);
        let contact: [[bool; LEGS]; PLAN_STAGES] = core::array::from_fn(|s| problem.stages[s].contact[robot]);
        RobotPlan {
            t0,
            ts,
            x: core::array::from_fn(|s| core::array::from_fn(|k| plan.x[s][o + k])),
            grf: core::array::from_fn(|s| {
                if s == 0 || failed {
                    *grf
                } else {
                    core::array::from_fn(|l| {
                        let g = grf_offset(robot, l);
                        V3::new(plan.u[s][g], plan.u[s][g + 1], plan.u[s][g + 2])
                    })
                }
            }),
            mount_force: core::array::from_fn(|s| {
                V3::new(plan.u[s][lam], plan.u[s][lam + 1], plan.u[s][lam + 2])
            }),
            mount_torque: core::array::from_fn(|s| V3::new(plan.u[s][lam + 3], plan.u[s][lam + 4], 0.0)),
            contact,
            // A foot's landing as planned at the first stage it is in the air.
            landing: core::array::from_fn(|l| {
                (0..PLAN_STAGES).find(|&s| !contact[s][l]).and_then(|s| {
                    let at = tick + s as u64;
                    planner
                        .swing_target(at, measured, robot, l)
                        .map(|(foothold, touchdown)| Landing {
                            foothold,
                            touchdown: t0 + (touchdown - tick) as f64 * ts,
                        })
                })
            }),
        }
    }

    /// The stage in force at host time `t` and the fraction of it gone (before stage 0: its start; past
    /// the last stage: its end).
    pub fn stage_at(&self, t: f64) -> (usize, f64) {
        let gone = if self.ts > 0.0 {
            ((t - self.t0) / self.ts).max(0.0)
        } else {
            0.0
        };
        // A float-to-integer cast saturates (and takes NaN to 0): no time makes this panic.
        let s = (gone as usize).min(PLAN_STAGES - 1);
        (s, (gone - s as f64).clamp(0.0, 1.0))
    }

    /// The stance flags in force at host time `t`.
    pub fn contact_at(&self, t: f64) -> [bool; LEGS] {
        self.contact[self.stage_at(t).0]
    }
}

/// The GRFs to apply after a solve of outcome `outcome`: the plan's first into `held` when the solve gave
/// a plan; a failed one ([`Outcome::failed`]) leaves no plan to trust, `held` keeps the last good GRFs, and
/// the result says so (the next solve should start cold).
pub fn hold_grfs(outcome: Outcome, plan: &Trajectory, held: &mut [[V3<f64>; LEGS]; ROBOTS]) -> bool {
    let failed = outcome.failed();
    if let (false, Some(first)) = (failed, stage_grfs(plan, 0)) {
        *held = first;
    }
    failed
}

/// Every robot's GRFs at stage `stage` of `plan`, per foot (world); `None` past the plan's last stage.
pub fn stage_grfs(plan: &Trajectory, stage: usize) -> Option<[[V3<f64>; LEGS]; ROBOTS]> {
    let u = plan.u.get(stage)?;
    Some(core::array::from_fn(|i| {
        core::array::from_fn(|l| {
            let g = grf_offset(i, l);
            V3::new(u[g], u[g + 1], u[g + 2])
        })
    }))
}

/// Where a foot lifted off and when.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Liftoff {
    at: V3<f64>,
    t: f64,
}

/// Turns the plans of one robot into WBC targets, remembering where each swing began.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanFollower {
    foot_radius: f64,
    swing_height: f64,
    liftoff: [Liftoff; LEGS],
    was_stance: [bool; LEGS],
}

impl PlanFollower {
    /// A follower for feet of radius `foot_radius` (a foothold is a ground point, the WBC tracks the foot
    /// sphere's centre) swinging `swing_height` above the straight line between lift-off and landing.
    pub fn new(foot_radius: f64, swing_height: f64) -> PlanFollower {
        PlanFollower {
            foot_radius,
            swing_height,
            liftoff: [Liftoff::default(); LEGS],
            was_stance: [true; LEGS],
        }
    }

    /// The targets at host time `t` under `plan`, with the feet (sphere centres, world) at `feet`. A foot
    /// that has just left the ground starts its swing from where it is now.
    pub fn targets(&mut self, plan: &RobotPlan, t: f64, feet: &[V3<f64>; LEGS]) -> WbcTargets {
        let (s, alpha) = plan.stage_at(t);
        let (x0, x1) = (&plan.x[s], &plan.x[s + 1]);
        let lerp = |k: usize| x0[k] + alpha * (x1[k] - x0[k]);
        let rate = if plan.ts > 0.0 { 1.0 / plan.ts } else { 0.0 };
        let mut targets = WbcTargets {
            com: V3::new(lerp(0), lerp(1), lerp(2)),
            com_vel: V3::new(lerp(6), lerp(7), lerp(8)),
            com_acc: V3::from_fn(|k, _| (x1[6 + k] - x0[6 + k]) * rate),
            rpy: V3::new(lerp(3), lerp(4), lerp(5)),
            omega: V3::new(lerp(9), lerp(10), lerp(11)),
            contact: plan.contact[s],
            grf: plan.grf[s],
            foot: *feet,
            foot_vel: [V3::zeros(); LEGS],
            foot_acc: [V3::zeros(); LEGS],
            mount_force: plan.mount_force[s],
            mount_torque: plan.mount_torque[s],
        };
        for l in 0..LEGS {
            if plan.contact[s][l] {
                self.was_stance[l] = true;
                continue;
            }
            if self.was_stance[l] {
                self.liftoff[l] = Liftoff { at: feet[l], t };
                self.was_stance[l] = false;
            }
            let Some(landing) = plan.landing[l] else {
                continue;
            };
            let lift = self.liftoff[l];
            let to = V3::new(
                landing.foothold[0],
                landing.foothold[1],
                landing.foothold[2] + self.foot_radius,
            );
            let p = swing(
                lift.at,
                to,
                self.swing_height,
                t - lift.t,
                landing.touchdown - lift.t,
            );
            targets.foot[l] = p.p;
            targets.foot_vel[l] = p.v;
            targets.foot_acc[l] = p.a;
        }
        targets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan of sample time 20 ms from t = 1 s: moving +x at 0.6 m/s and on at 0.3 m/s from stage 1, the
    /// front-left foot in the air landing at 1.1 s, the rear-left lifting off at stage 1.
    fn plan() -> RobotPlan {
        let mut x = [[0.0; 12]; PLAN_STAGES + 1];
        for (s, xs) in x.iter_mut().enumerate() {
            xs[0] = 0.012 * s as f64 - if s > 0 { 0.002 } else { 0.0 };
            xs[6] = if s == 0 { 0.6 } else { 0.3 };
        }
        x[1][6] = 0.6;
        RobotPlan {
            t0: 1.0,
            ts: 0.02,
            x,
            grf: core::array::from_fn(|s| [V3::new(0.0, 0.0, 40.0 + s as f64); LEGS]),
            mount_force: core::array::from_fn(|s| V3::new(1.0, 2.0, 3.0 + s as f64)),
            mount_torque: [V3::new(0.5, 0.25, 0.0); PLAN_STAGES],
            contact: [
                [true, false, true, true],
                [true, false, false, true],
                [true, false, false, true],
            ],
            landing: [
                None,
                Some(Landing {
                    foothold: V3::new(0.3, 0.2, 0.0),
                    touchdown: 1.1,
                }),
                Some(Landing {
                    foothold: V3::new(-0.2, 0.2, 0.0),
                    touchdown: 1.3,
                }),
                None,
            ],
        }
    }

    #[test]
    fn interpolates_the_srb_state_within_the_tick() {
        let mut f = PlanFollower::new(0.02, 0.08);
        let feet = [V3::zeros(); LEGS];
        let t = f.targets(&plan(), 1.005, &feet);
        assert!((t.com[0] - 0.0025).abs() < 1e-12);
        assert!((t.com_vel[0] - 0.6).abs() < 1e-12);
        assert!((t.com_acc[0] - 0.0).abs() < 1e-9);
        assert_eq!(t.mount_force, V3::new(1.0, 2.0, 3.0));
        assert_eq!(t.grf[0], V3::new(0.0, 0.0, 40.0));
        assert_eq!(t.contact, [true, false, true, true]);
        // Before the plan its start is held; past its last stage, that stage's end.
        assert_eq!(f.targets(&plan(), 0.0, &feet).com[0], 0.0);
        let past = f.targets(&plan(), 5.0, &feet);
        assert!((past.com[0] - 0.034).abs() < 1e-12, "{}", past.com[0]);
        assert_eq!(past.grf[0], V3::new(0.0, 0.0, 42.0));
    }

    /// A plan that arrives late (a slow solve) is followed at the stage of the moment, with that stage's
    /// state, forces and contacts, not held at the end of its first.
    #[test]
    fn a_late_plan_is_followed_at_the_stage_of_the_moment() {
        let mut f = PlanFollower::new(0.02, 0.08);
        let feet = [V3::zeros(); LEGS];
        let t = f.targets(&plan(), 1.025, &feet);
        // A quarter into stage 1: from x = 0.010 at 0.6 m/s to 0.022 at 0.3 m/s.
        assert!((t.com[0] - 0.013).abs() < 1e-12, "{}", t.com[0]);
        assert!((t.com_vel[0] - 0.525).abs() < 1e-12);
        assert!((t.com_acc[0] + 15.0).abs() < 1e-9);
        assert_eq!(t.grf[2], V3::new(0.0, 0.0, 41.0));
        assert_eq!(t.mount_force, V3::new(1.0, 2.0, 4.0));
        // The rear-left foot lifted off at stage 1: it swings towards its landing.
        assert_eq!(t.contact, [true, false, false, true]);
        let later = f.targets(&plan(), 1.045, &feet);
        let p = later.foot[2];
        assert!(p[0] < 0.0 && p[1] > 0.0 && p[2] > 0.0, "{p:?}");
    }

    #[test]
    fn a_swing_starts_where_the_foot_lifted_off_and_ends_on_the_foothold() {
        let mut f = PlanFollower::new(0.02, 0.08);
        let mut feet = [V3::zeros(); LEGS];
        feet[1] = V3::new(0.1, 0.2, 0.02);
        let start = f.targets(&plan(), 1.0, &feet);
        assert_eq!(start.foot[1], V3::new(0.1, 0.2, 0.02));
        // The lift-off point is latched: the foot's later measurement does not move the trajectory.
        feet[1] = V3::new(0.5, 0.5, 0.5);
        let end = f.targets(&plan(), 1.1, &feet);
        assert!((end.foot[1][0] - 0.3).abs() < 1e-9 && (end.foot[1][2] - 0.02).abs() < 1e-9);
        // A foot in the air without a landing holds where it is; a stance foot is the measurement.
        assert_eq!(end.foot[2], feet[2]);
        assert_eq!(end.foot[0], feet[0]);
    }
}
