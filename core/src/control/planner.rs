//! From a measured state to the NMPC problem of one tick: the reference of every body along the straight
//! line from start to goal at `v_des`, the trot's contacts over the horizon, and footholds (latched at
//! touchdown, predicted by the Raibert heuristic until then).
//!
//! At the goal, or when a host asks it to ([`Planner::hold`]), the planner halts the trot where the
//! swinging pairs land and keeps the reference still: the team then stands on all feet and the NMPC and WBC
//! hold the payload there, instead of trotting in place forever.

use crate::control::gait::{Footholds, Trot};
use crate::math::rotation::rotation;
use crate::math::vec3::{self, V3};
use crate::model::problem::{ModelParams, Problem, HORIZON, MAX_OBSTACLES};
use crate::model::team::{state_offset, Stance, TeamParams, BODIES, LEGS, NX, PAYLOAD, ROBOTS};
use crate::robot::{DerivedSrb, RobotDescription};

/// The task: carry the payload's CoM from `start` to `goal` in a straight line.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Line {
    /// Payload CoM in the plane at the start and at the goal (m).
    pub start: [f64; 2],
    pub goal: [f64; 2],
    /// Desired speed along the line (m/s).
    pub v_des: f64,
    /// Largest lead of the reference over the payload's progress along the line (m). A team held back by
    /// an obstacle would otherwise face a reference ever further ahead, and a cost that grows with it.
    pub lead: f64,
    /// The robots' CoM height to keep (m); the payload's follows from the mounts.
    pub robot_height: f64,
    /// How close to the goal the measured payload must come (m, strictly) for the team to stop trotting
    /// once the reference has arrived. Tighter than the NMPC gets it, or zero, and the team trots in place
    /// at the goal.
    pub goal_tolerance: f64,
}

impl Line {
    /// Unit direction and length of the line (a zero-length line points along x).
    fn direction(&self) -> ([f64; 2], f64) {
        let d = [self.goal[0] - self.start[0], self.goal[1] - self.start[1]];
        let len = libm::sqrt(d[0] * d[0] + d[1] * d[1]);
        if len > 0.0 {
            ([d[0] / len, d[1] / len], len)
        } else {
            ([1.0, 0.0], 0.0)
        }
    }
}

/// Nominal footholds at the home pose: the feet relative to the SRB's CoM, in its yaw frame.
pub fn nominal_feet(desc: &RobotDescription, srb: &DerivedSrb) -> [[f64; 2]; LEGS] {
    let feet = desc.home_feet_base();
    core::array::from_fn(|l| [feet[l][0] - srb.com_base[0], feet[l][1] - srb.com_base[1]])
}

/// The robots' CoM height standing at the home pose on flat ground (m).
pub fn stand_height(desc: &RobotDescription, srb: &DerivedSrb) -> f64 {
    desc.home_stand_height() + srb.com_base[2]
}

/// The team level at yaw `yaw`, the payload's CoM over `payload_xy`, each robot where its mount meets the
/// payload's at CoM height `robot_height`, every body moving at planar velocity `v` without turning.
pub fn team_pose(
    team: &TeamParams,
    payload_xy: [f64; 2],
    yaw: f64,
    robot_height: f64,
    v: [f64; 2],
) -> [f64; NX] {
    let rz = rotation(V3::new(0.0, 0.0, yaw));
    let payload_z = robot_height + team.robot_mount[2] - team.payload_mounts[0][2];
    let pl = V3::new(payload_xy[0], payload_xy[1], payload_z);
    let mut x = [0.0; NX];
    for b in 0..BODIES {
        let p = if b == PAYLOAD {
            pl
        } else {
            vec3::add(
                pl,
                vec3::mul(&rz, vec3::sub(team.payload_mounts[b], team.robot_mount)),
            )
        };
        let o = state_offset(b);
        x[o..o + 3].copy_from_slice(p.as_slice());
        x[o + 5] = yaw;
        x[o + 6] = v[0];
        x[o + 7] = v[1];
    }
    x
}

/// Builds the NMPC problem tick by tick; keeps the footholds and the reference's progress between ticks.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Planner {
    pub model: ModelParams,
    pub gait: Trot,
    pub footholds: Footholds,
    pub line: Line,
    pub obstacles: heapless::Vec<[f64; 2], MAX_OBSTACLES>,
    /// Foot positions of the current (or last) stance of every foot.
    feet: [[V3<f64>; LEGS]; ROBOTS],
    /// Progress of the reference's stage 0 along the line (m); `None` before the first tick.
    progress: Option<f64>,
    /// Where along the line the reference stops when [`Planner::hold`] stopped it short of the goal (m).
    end: Option<f64>,
}

impl Planner {
    pub fn new(
        model: ModelParams,
        gait: Trot,
        footholds: Footholds,
        line: Line,
        obstacles: heapless::Vec<[f64; 2], MAX_OBSTACLES>,
    ) -> Planner {
        Planner {
            model,
            gait,
            footholds,
            line,
            obstacles,
            feet: [[V3::zeros(); LEGS]; ROBOTS],
            progress: None,
            end: None,
        }
    }

    /// Where along the line the reference stops (m): the goal, or where a hold stopped it.
    fn end(&self) -> f64 {
        let (_, len) = self.line.direction();
        self.end.map_or(len, |e| e.min(len))
    }

    /// Whether the reference moves on at tick `tick`: after the initial stand, and until the trot halts.
    fn walking(&self, tick: u64) -> bool {
        tick >= self.gait.stand && self.gait.halt.is_none()
    }

    /// The tick from which the team stands on all feet, once a hold (at the goal or asked for) has been
    /// latched; it may lie up to a half period ahead, where the swinging pairs land.
    pub fn holding_since(&self) -> Option<u64> {
        self.gait.halt
    }

    /// Stops the team where it is now: the reference stays at its current progress (measured from `x`
    /// before the first tick) and the trot halts at the next phase boundary at or after `tick`. A host calls
    /// it when it can no longer trust where the team is (localization lost); a second call, or one after the
    /// hold at the goal, changes nothing.
    pub fn hold(&mut self, tick: u64, x: &[f64; NX]) {
        if self.gait.halt.is_some() {
            return;
        }
        let here = self
            .progress
            .unwrap_or_else(|| self.progress_of(x).clamp(0.0, self.end()));
        self.end = Some(here);
        self.gait.halt = Some(self.gait.next_boundary(tick));
    }

    /// The reference of the whole team with the payload at `s` along the line and moving at `speed` along
    /// it, yaw along the line.
    pub fn reference_at(&self, s: f64, speed: f64) -> [f64; NX] {
        let (d, _) = self.line.direction();
        let xy = [self.line.start[0] + s * d[0], self.line.start[1] + s * d[1]];
        let v = [speed * d[0], speed * d[1]];
        team_pose(
            &self.model.team,
            xy,
            libm::atan2(d[1], d[0]),
            self.line.robot_height,
            v,
        )
    }

    /// The payload's progress along the line in state `x` (m).
    pub fn progress_of(&self, x: &[f64; NX]) -> f64 {
        let (d, _) = self.line.direction();
        let o = state_offset(PAYLOAD);
        (x[o] - self.line.start[0]) * d[0] + (x[o + 1] - self.line.start[1]) * d[1]
    }

    /// Raibert foothold of `leg` of `robot` for a touchdown `ahead` ticks after the state `x` was measured,
    /// with the CoM carried there at the reference velocity `v_ref`.
    fn landing(&self, robot: usize, leg: usize, x: &[f64; NX], ahead: u64, v_ref: [f64; 2]) -> V3<f64> {
        let ts = self.model.team.ts;
        let o = state_offset(robot);
        let dt = ahead as f64 * ts;
        let at = [x[o] + v_ref[0] * dt, x[o + 1] + v_ref[1] * dt];
        let v = [x[o + 6], x[o + 7]];
        self.footholds
            .foothold(leg, at, x[o + 5], v, v_ref, self.gait.stance_s(ts))
    }

    /// Where a foot in the air at tick `tick` will land, and on which tick: the Raibert foothold of its
    /// next touchdown (the swing target of a whole-body controller). `None` while the foot is on the
    /// ground.
    pub fn swing_target(&self, tick: u64, x: &[f64; NX], robot: usize, leg: usize) -> Option<(V3<f64>, u64)> {
        if self.gait.contact(robot, leg, tick) {
            return None;
        }
        let touchdown =
            (tick + 1..=tick + 2 * self.gait.half_period + 1).find(|&t| self.gait.contact(robot, leg, t))?;
        let (d, _) = self.line.direction();
        let moving = self.walking(tick) && self.progress.is_some_and(|s| s < self.end());
        let speed = if moving { self.line.v_des } else { 0.0 };
        Some((
            self.landing(robot, leg, x, touchdown - tick, [speed * d[0], speed * d[1]]),
            touchdown,
        ))
    }

    /// Moves the foothold of a foot that has been standing since before `tick` to where it was measured: a
    /// full-order plant knows where a foot really landed. A foot that touches down on `tick` itself (its
    /// foothold is latched by [`Planner::problem`]) or is in the air is left alone.
    pub fn correct_stance_foot(&mut self, tick: u64, robot: usize, leg: usize, measured: V3<f64>) {
        if self.progress.is_some() && self.gait.stance_start(robot, leg, tick).is_some_and(|s| s < tick) {
            self.feet[robot][leg] = measured;
        }
    }

    /// Where the stance feet of the current (or last) stance of every foot are.
    pub fn stance_feet(&self) -> &[[V3<f64>; LEGS]; ROBOTS] {
        &self.feet
    }

    /// The NMPC problem of tick `tick` with measured state `x`. The first call places every foot at its
    /// nominal point under the measured robot; later touchdowns latch the Raibert foothold of their tick.
    /// Once the reference has arrived and the measured payload is within the goal tolerance, the trot
    /// halts at the next phase boundary (see [`Planner::holding_since`]); from then on the reference stands
    /// still, so the feet landing at the halt take their Raibert footholds for zero reference velocity.
    pub fn problem(&mut self, tick: u64, x: &[f64; NX]) -> Problem {
        let ts = self.model.team.ts;
        let len = self.end();
        let measured = self.progress_of(x);
        let advance = if self.walking(tick) {
            self.line.v_des * ts
        } else {
            0.0
        };
        let s0 = match self.progress {
            None => measured.clamp(0.0, len),
            Some(s) => (s + advance).min(measured + self.line.lead).min(len).max(0.0),
        };
        let first = self.progress.is_none();
        self.progress = Some(s0);
        let o = state_offset(PAYLOAD);
        let (dx, dy) = (x[o] - self.line.goal[0], x[o + 1] - self.line.goal[1]);
        if self.gait.halt.is_none() && s0 >= len && libm::hypot(dx, dy) < self.line.goal_tolerance {
            self.gait.halt = Some(self.gait.next_boundary(tick));
        }
        let moving = self.walking(tick);
        let step = if moving { self.line.v_des * ts } else { 0.0 };

        let mut xref = [[0.0; NX]; HORIZON + 1];
        for (k, r) in xref.iter_mut().enumerate() {
            let s = s0 + k as f64 * step;
            let speed = if moving && s < len { self.line.v_des } else { 0.0 };
            *r = self.reference_at(s.min(len), speed);
        }

        let mut stages = [Stance {
            contact: [[false; LEGS]; ROBOTS],
            feet: [[V3::zeros(); LEGS]; ROBOTS],
        }; HORIZON];
        for i in 0..ROBOTS {
            let o = state_offset(i);
            for l in 0..LEGS {
                let v_ref0 = [xref[0][o + 6], xref[0][o + 7]];
                if first {
                    let com = [x[o], x[o + 1]];
                    self.feet[i][l] = self.footholds.foothold(l, com, x[o + 5], [0.0; 2], [0.0; 2], 0.0);
                } else if self.gait.stance_start(i, l, tick) == Some(tick) {
                    self.feet[i][l] = self.landing(i, l, x, 0, v_ref0);
                }
                for (k, stage) in stages.iter_mut().enumerate() {
                    let t = tick + k as u64;
                    let start = self.gait.stance_start(i, l, t);
                    stage.contact[i][l] = start.is_some();
                    stage.feet[i][l] = match start {
                        Some(s) if s > tick => {
                            self.landing(i, l, x, s - tick, [xref[k][o + 6], xref[k][o + 7]])
                        }
                        _ => self.feet[i][l],
                    };
                }
            }
        }
        Problem {
            model: self.model,
            x0: *x,
            xref,
            stages,
            obstacles: self.obstacles.clone(),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::coupling::phi;
    use crate::model::team::Integrator;

    /// A Go2 team's planner on a 5 m diagonal line (the link's tests send it too).
    pub(crate) fn planner() -> Planner {
        let desc = RobotDescription::go2();
        let srb = desc.srb().unwrap();
        let team = TeamParams {
            robot: srb.params,
            robot_mount: V3::new(0.0, 0.0, 0.1),
            payload: crate::model::srb::SrbParams::diagonal(5.0, [0.0542, 0.2833, 0.3042]).unwrap(),
            payload_mounts: [V3::new(0.5, 0.0, 0.0), V3::new(-0.5, 0.0, 0.0)],
            gravity: 9.81,
            ts: 1.0 / 60.0,
            integrator: Integrator::Euler,
        };
        let model = ModelParams::paper(team, 0.5);
        Planner::new(
            model,
            Trot {
                half_period: 12,
                stand: 6,
                offset: [0, 0],
                halt: None,
            },
            Footholds {
                nominal: nominal_feet(&desc, &srb),
                gain: 0.03,
                reach: 0.12,
            },
            Line {
                start: [0.0, 0.0],
                goal: [3.0, 4.0],
                v_des: 0.3,
                lead: 0.2,
                robot_height: stand_height(&desc, &srb),
                goal_tolerance: 0.05,
            },
            heapless::Vec::new(),
        )
    }

    /// The references meet the mounts exactly and move at `v_des` along the line, with yaw along it.
    #[test]
    fn references_meet_the_mounts_and_follow_the_line() {
        let mut p = planner();
        let x = p.reference_at(0.0, 0.0);
        let prob = p.problem(10, &x);
        for (k, r) in prob.xref.iter().enumerate() {
            assert!(phi(&p.model.team, r).iter().all(|v| v.abs() < 1e-12), "stage {k}");
            for b in 0..BODIES {
                let o = state_offset(b);
                assert!((r[o + 5] - libm::atan2(4.0, 3.0)).abs() < 1e-12);
                assert!((r[o + 6] - 0.18).abs() < 1e-12 && (r[o + 7] - 0.24).abs() < 1e-12);
            }
        }
        // The first tick starts at the measured payload, stage k is k steps of v_des Ts ahead.
        let s = p.progress_of(&prob.xref[HORIZON]);
        assert!((s - 8.0 * 0.3 / 60.0).abs() < 1e-12, "{s}");
        // The next tick moves on by one step.
        let next = p.problem(11, &x);
        assert!((p.progress_of(&next.xref[0]) - 0.3 / 60.0).abs() < 1e-12);
    }

    /// A team held back does not face a reference running away: the lead stays capped.
    #[test]
    fn reference_lead_is_capped() {
        let mut p = planner();
        let x = p.reference_at(0.0, 0.0);
        let mut prob = p.problem(0, &x);
        for tick in 1..600 {
            prob = p.problem(tick, &x);
        }
        assert!((p.progress_of(&prob.xref[0]) - 0.2).abs() < 1e-12);
        // The reference moves on at v_des, and stops at the goal.
        let goal = p.reference_at(5.0, 0.0);
        for tick in 600..1600 {
            prob = p.problem(tick, &goal);
        }
        assert!((p.progress_of(&prob.xref[HORIZON]) - 5.0).abs() < 1e-12);
        assert!(prob.xref[HORIZON][6] == 0.0);
    }

    /// Contacts follow the trot; a stance foot stays where it landed, landing where Raibert says.
    #[test]
    fn stance_feet_stay_put_and_contacts_follow_the_gait() {
        let mut p = planner();
        let mut landed: [[Option<V3<f64>>; LEGS]; ROBOTS] = [[None; LEGS]; ROBOTS];
        for tick in 0..120u64 {
            // Move the team along at the reference speed.
            let x = p.reference_at(0.3 * tick as f64 / 60.0, 0.3);
            let prob = p.problem(tick, &x);
            for i in 0..ROBOTS {
                for l in 0..LEGS {
                    for k in 0..HORIZON {
                        assert_eq!(
                            prob.stages[k].contact[i][l],
                            p.gait.contact(i, l, tick + k as u64)
                        );
                    }
                    let foot = prob.stages[0].feet[i][l];
                    if prob.stages[0].contact[i][l] {
                        match landed[i][l] {
                            Some(f) if p.gait.stance_start(i, l, tick) != Some(tick) => assert_eq!(f, foot),
                            _ => landed[i][l] = Some(foot),
                        }
                        // Within reach of the nominal point under the moving hip.
                        let o = state_offset(i);
                        let nominal =
                            p.footholds
                                .foothold(l, [x[o], x[o + 1]], x[o + 5], [0.0; 2], [0.0; 2], 0.0);
                        let d = libm::hypot(foot[0] - nominal[0], foot[1] - nominal[1]);
                        assert!(d < 0.2 + 1e-9, "robot {i} leg {l} tick {tick}: {d}");
                    } else {
                        landed[i][l] = None;
                    }
                }
            }
        }
    }

    /// All feet of both robots down in every stage of `prob`.
    fn all_feet_down(prob: &Problem) -> bool {
        prob.stages
            .iter()
            .all(|st| st.contact.iter().flatten().all(|&c| c))
    }

    /// `x` with every body moved by `d` in the plane.
    fn shifted(mut x: [f64; NX], d: [f64; 2]) -> [f64; NX] {
        for b in 0..BODIES {
            x[state_offset(b)] += d[0];
            x[state_offset(b) + 1] += d[1];
        }
        x
    }

    /// The team stops at the goal only once the payload is within the tolerance (0.05 m) of it: 6 cm
    /// beside the goal it trots on in place, 4 cm beside it the trot halts at the next boundary and every
    /// foot stays down.
    #[test]
    fn hold_at_goal_latches_only_within_tolerance() {
        let mut p = planner();
        p.line.goal = [0.3, 0.4];
        // Beside the line's end, across the line (direction (0.6, 0.8)).
        let beside = |m: f64| shifted(p.reference_at(0.5, 0.0), [-0.8 * m, 0.6 * m]);
        let (outside, inside) = (beside(0.06), beside(0.04));
        for tick in 0..400 {
            let prob = p.problem(tick, &outside);
            assert!(p.holding_since().is_none(), "tick {tick}");
            if tick >= 100 {
                assert!((p.progress_of(&prob.xref[0]) - 0.5).abs() < 1e-12);
                assert!(!all_feet_down(&prob), "tick {tick}: still trotting");
            }
        }
        // Tick 400 is mid-phase (6 + 32·12 = 390 .. 402): the swinging pair lands at 402.
        p.problem(400, &inside);
        assert_eq!(p.holding_since(), Some(402));
        for tick in 401..402 {
            assert!(!all_feet_down(&p.problem(tick, &inside)));
        }
        for tick in 402..500 {
            let prob = p.problem(tick, &inside);
            assert!(all_feet_down(&prob), "tick {tick}");
            assert!(prob.xref.iter().all(|r| r[6] == 0.0 && r[7] == 0.0));
        }
    }

    /// A hold mid-line stops the reference where it is, keeps its yaw along the line, halts the trot where
    /// the swinging pair lands, and lands that pair by Raibert with zero reference velocity (the swing
    /// target agreeing with the plan); a later hold changes nothing.
    #[test]
    fn hold_mid_line_stops_the_reference_and_the_trot() {
        let mut p = planner();
        let line = p.clone();
        let walk = |tick: u64| line.reference_at(0.3 * tick as f64 / 60.0, 0.3);
        let mut at = 0.0;
        for tick in 0..100u64 {
            let prob = p.problem(tick, &walk(tick));
            at = p.progress_of(&prob.xref[0]);
        }
        assert!(at > 0.4, "{at}");
        // Still moving at 0.3 m/s when the hold comes, at tick 100 of phase 7 (90..102: FR and RL swing).
        let x = walk(100);
        p.hold(100, &x);
        assert_eq!(p.holding_since(), Some(102));
        let prob = p.problem(100, &x);
        assert!(!all_feet_down(&prob));
        for r in &prob.xref {
            assert!((p.progress_of(r) - at).abs() < 1e-12);
            assert!((r[5] - libm::atan2(4.0, 3.0)).abs() < 1e-12 && r[6] == 0.0 && r[7] == 0.0);
        }
        for i in 0..ROBOTS {
            let o = state_offset(i);
            for l in [0, 3] {
                let (foot, touchdown) = p.swing_target(100, &x, i, l).unwrap();
                assert_eq!(touchdown, 102);
                assert_eq!(foot, prob.stages[2].feet[i][l]);
                // Carried along for 2 ticks at zero reference speed: from where it is now.
                let raibert = p.footholds.foothold(
                    l,
                    [x[o], x[o + 1]],
                    x[o + 5],
                    [x[o + 6], x[o + 7]],
                    [0.0; 2],
                    p.gait.stance_s(1.0 / 60.0),
                );
                assert!((foot - raibert).norm() < 1e-12, "robot {i} leg {l}");
            }
        }
        p.hold(110, &x);
        assert_eq!(p.holding_since(), Some(102));
        for tick in 101..300 {
            let prob = p.problem(tick, &x);
            assert!(
                (p.progress_of(&prob.xref[HORIZON]) - at).abs() < 1e-12,
                "tick {tick}"
            );
            assert_eq!(all_feet_down(&prob), tick >= 102, "tick {tick}");
            if tick >= 102 {
                assert!((0..ROBOTS).all(|i| (0..LEGS).all(|l| p.swing_target(tick, &x, i, l).is_none())));
            }
        }
        // The feet stay where they stood at the halt.
        let feet = *p.stance_feet();
        p.problem(300, &x);
        assert_eq!(feet, *p.stance_feet());
    }
}
