//! The trot schedule and Raibert-style footholds.
//!
//! Time is counted in NMPC ticks (`Ts`), so that contact switches fall on sample instants: the plan's stage
//! `k` and the plant's tick `n + k` then agree on which feet carry load. A trot lifts the diagonal pairs
//! FR+RL and FL+RR in turn; both robots start from a stand with all feet down, and a halt (the team at its
//! goal, or told to stop) ends the trot on all feet again.

use crate::math::vec3::V3;
use crate::model::team::{LEGS, ROBOTS};

/// Diagonal pair of a leg in [`LEGS`](crate::robot::LEGS) order (FR, FL, RR, RL): FR and RL are pair 0.
const PAIR: [u64; LEGS] = [0, 1, 1, 0];

/// A trot schedule in ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Trot {
    /// Ticks each diagonal pair stays in stance (half the gait period); zero means standing throughout.
    pub half_period: u64,
    /// Ticks of standing on all feet before the trot starts.
    pub stand: u64,
    /// Phase offset of each robot in ticks (0 for both: the robots trot in step).
    pub offset: [u64; ROBOTS],
    /// The tick from which no foot lifts off any more (`None`: trot on). A swing under way at the halt
    /// lands as planned and its foot stays down, so a halt never cuts a swing short; placed by
    /// [`Trot::next_boundary`] it falls where the swinging pairs land, and every foot is down from it on.
    pub halt: Option<u64>,
}

impl Trot {
    /// The schedule for a gait period and an initial stand given in seconds, rounded to whole ticks of `ts`
    /// (the half period to at least one tick).
    pub fn from_seconds(period_s: f64, stand_s: f64, ts: f64) -> Trot {
        let ticks = |s: f64| {
            if s.is_finite() && s > 0.0 {
                libm::round(s / ts) as u64
            } else {
                0
            }
        };
        Trot {
            half_period: ticks(0.5 * period_s).max(1),
            stand: ticks(stand_s),
            offset: [0; ROBOTS],
            halt: None,
        }
    }

    /// Stance duration of one foot (s).
    pub fn stance_s(&self, ts: f64) -> f64 {
        self.half_period as f64 * ts
    }

    /// The trot's phase (half period) of `robot` covering tick `tick`, counted from the end of the stand;
    /// `None` while standing (before the trot, or throughout with a zero half period).
    fn phase(&self, robot: usize, tick: u64) -> Option<u64> {
        if tick < self.stand || self.half_period == 0 {
            return None;
        }
        Some((tick - self.stand).saturating_add(self.offset[robot]) / self.half_period)
    }

    /// How far `robot` is into its gait period (two half periods) during tick `tick`, in [0, 1); 0 while
    /// standing. The link's team state carries it ([`crate::wire::link::messages::TeamState::phase`]).
    pub fn cycle_fraction(&self, robot: usize, tick: u64) -> f64 {
        if tick < self.stand || self.half_period == 0 {
            return 0.0;
        }
        let period = self.half_period.saturating_mul(2);
        let into = (tick - self.stand).saturating_add(self.offset[robot]) % period;
        into as f64 / period as f64
    }

    /// The first tick of phase `phase` of `robot` (the stand's end for a phase the offset cuts into).
    fn phase_start(&self, robot: usize, phase: u64) -> u64 {
        let into = phase
            .saturating_mul(self.half_period)
            .saturating_sub(self.offset[robot]);
        self.stand.saturating_add(into)
    }

    /// Whether the unhalted trot has `leg` of `robot` on the ground during tick `tick`.
    fn trot_contact(&self, robot: usize, leg: usize, tick: u64) -> bool {
        // Pair 1 lifts first: the first half period after the stand belongs to pair 0's stance.
        self.phase(robot, tick).is_none_or(|p| p % 2 == PAIR[leg])
    }

    /// Whether `leg` of `robot` is on the ground during tick `tick`: the trot's, except that from the halt
    /// on only a swing that began before it is still in the air.
    pub fn contact(&self, robot: usize, leg: usize, tick: u64) -> bool {
        if self.trot_contact(robot, leg, tick) {
            return true;
        }
        match (self.halt, self.phase(robot, tick)) {
            (Some(halt), Some(p)) => self.phase_start(robot, p) >= halt,
            _ => false,
        }
    }

    /// The tick on which the stance of `leg` that covers tick `tick` began, or `None` if the foot is in the
    /// air then. A stance that runs on from the initial stand began at tick 0; the stance a halt leaves a
    /// foot in began where its last swing before the halt landed.
    pub fn stance_start(&self, robot: usize, leg: usize, tick: u64) -> Option<u64> {
        if !self.contact(robot, leg, tick) {
            return None;
        }
        // From the halt on a foot stays in the stance it is in at the halt's eve, or lands from the swing
        // it is in then at that swing's end.
        let at = match self.halt {
            Some(halt) if tick >= halt => match halt.checked_sub(1) {
                None => return Some(0),
                Some(eve) if self.trot_contact(robot, leg, eve) => eve,
                Some(eve) => {
                    // In the air at the eve of the halt, so in the trot then.
                    let p = self.phase(robot, eve).unwrap_or(0);
                    return Some(self.phase_start(robot, p.saturating_add(1)));
                }
            },
            _ => tick,
        };
        Some(match self.phase(robot, at) {
            None => 0,
            Some(p) if p.saturating_mul(self.half_period) <= self.offset[robot] => 0,
            Some(p) => self.phase_start(robot, p),
        })
    }

    /// The first tick at or after `tick` that ends a phase of some robot, where its swinging pair lands: a
    /// halt placed there stops the trot as soon as no swing would be cut short. `tick` itself while the team
    /// stands.
    pub fn next_boundary(&self, tick: u64) -> u64 {
        (0..ROBOTS)
            .map(|robot| match self.phase(robot, tick) {
                None => tick,
                Some(p) if self.phase_start(robot, p) == tick => tick,
                Some(p) => self.phase_start(robot, p.saturating_add(1)),
            })
            .min()
            .unwrap_or(tick)
    }
}

/// Where a foot should land: under its hip at mid-stance, corrected by the velocity error (Raibert's
/// heuristic, as in the MIT Cheetah's convex MPC, whose half-stance lead is of the measured velocity).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Footholds {
    /// Nominal foot positions relative to the robot's CoM in its yaw frame (x forward, y left), per leg (m).
    pub nominal: [[f64; 2]; LEGS],
    /// Gain on the velocity error (s): `k (v − v_ref)` moves the foot toward where the body is going.
    pub gain: f64,
    /// Largest distance of a foothold from its nominal point (m), a stand-in for the leg's reach.
    pub reach: f64,
}

impl Footholds {
    /// The foothold of `leg` for a touchdown with the CoM at `com_xy` and yaw `yaw`: the nominal point, half
    /// a stance of the measured velocity `v` ahead (so the foot is under the hip at mid-stance if the body
    /// keeps moving as it does), plus the velocity-error term, limited to the reach. On flat ground at
    /// height 0.
    ///
    /// The lead is of the measured velocity, not of the reference `v_ref`: a team moving off its line (round
    /// an obstacle, or back to the line after one) has no reference velocity across it, and feet led by the
    /// reference alone landed behind the body by half a stance of that motion. At the halt they stayed
    /// there: in MuJoCo, exp2's team stood with its feet 7–10 cm to one side of its CoMs, the loads on
    /// one side's feet, and tipped over them in the hold (plans 12 ms late; with the true payload mass
    /// in the model it fell in the first turn).
    pub fn foothold(
        &self,
        leg: usize,
        com_xy: [f64; 2],
        yaw: f64,
        v: [f64; 2],
        v_ref: [f64; 2],
        stance_s: f64,
    ) -> V3<f64> {
        let (s, c) = (libm::sin(yaw), libm::cos(yaw));
        let n = self.nominal[leg];
        let mut d = [0.0; 2];
        for a in 0..2 {
            d[a] = 0.5 * stance_s * v[a] + self.gain * (v[a] - v_ref[a]);
        }
        let len = libm::sqrt(d[0] * d[0] + d[1] * d[1]);
        if len > self.reach {
            d = [d[0] * self.reach / len, d[1] * self.reach / len];
        }
        V3::new(
            com_xy[0] + c * n[0] - s * n[1] + d[0],
            com_xy[1] + s * n[0] + c * n[1] + d[1],
            0.0,
        )
    }
}

/// A swing foot's position, velocity and acceleration (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingPoint {
    pub p: V3<f64>,
    pub v: V3<f64>,
    pub a: V3<f64>,
}

/// The swing trajectory from lift-off `from` to touchdown `to` over `duration` seconds, at `elapsed` into
/// it: a smoothstep `3s² − 2s³` in every coordinate (zero velocity at both ends) plus a bump
/// `16 s² (1 − s)² · height` in z that peaks at mid-swing and leaves and lands vertically at rest.
pub fn swing(from: V3<f64>, to: V3<f64>, height: f64, elapsed: f64, duration: f64) -> SwingPoint {
    let t = if duration > 0.0 { duration } else { 1.0 };
    let s = (elapsed / t).clamp(0.0, 1.0);
    let (b, db, ddb) = (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s), 6.0 - 12.0 * s);
    let (z, dz, ddz) = (
        16.0 * s * s * (1.0 - s) * (1.0 - s),
        32.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
        32.0 * (1.0 - 6.0 * s + 6.0 * s * s),
    );
    let mut out = SwingPoint {
        p: V3::zeros(),
        v: V3::zeros(),
        a: V3::zeros(),
    };
    for c in 0..3 {
        let d = to[c] - from[c];
        out.p[c] = from[c] + d * b;
        out.v[c] = d * db / t;
        out.a[c] = d * ddb / (t * t);
    }
    out.p[2] += height * z;
    out.v[2] += height * dz / t;
    out.a[2] += height * ddz / (t * t);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trot() -> Trot {
        Trot {
            half_period: 12,
            stand: 6,
            offset: [0, 0],
            halt: None,
        }
    }

    #[test]
    fn stands_then_alternates_diagonal_pairs() {
        let g = trot();
        for t in 0..6 {
            assert!((0..4).all(|l| g.contact(0, l, t)));
        }
        for t in 6..18 {
            assert_eq!(
                [0, 1, 2, 3].map(|l| g.contact(1, l, t)),
                [true, false, false, true]
            );
        }
        for t in 18..30 {
            assert_eq!(
                [0, 1, 2, 3].map(|l| g.contact(1, l, t)),
                [false, true, true, false]
            );
        }
        // Exactly two feet down at any tick of the trot.
        for t in 6..200 {
            assert_eq!((0..4).filter(|&l| g.contact(0, l, t)).count(), 2);
        }
    }

    #[test]
    fn stance_starts_are_the_first_stance_ticks() {
        for (offset, halt) in [0, 5]
            .into_iter()
            .flat_map(|o| [None, Some(0), Some(4), Some(30), Some(37)].map(|h| (o, h)))
        {
            let g = Trot {
                offset: [offset, 0],
                halt,
                ..trot()
            };
            for t in 0..200u64 {
                for l in 0..4 {
                    match g.stance_start(0, l, t) {
                        None => assert!(!g.contact(0, l, t)),
                        Some(s) => {
                            assert!(
                                (s..=t).all(|u| g.contact(0, l, u)),
                                "offset {offset} halt {halt:?} leg {l} tick {t}"
                            );
                            assert!(
                                s == 0 || !g.contact(0, l, s - 1),
                                "offset {offset} halt {halt:?} leg {l} tick {t}"
                            );
                        }
                    }
                }
            }
        }
        // FL lifts at 6 and lands at 18; FR stands on from the start.
        assert_eq!(trot().stance_start(0, 1, 20), Some(18));
        assert_eq!(trot().stance_start(0, 0, 10), Some(0));
    }

    /// The halted schedule: the trot's before the halt; from it on no foot lifts, a swing under way lands
    /// on time and stays down. At the boundary the planner picks every foot is down from the halt on.
    #[test]
    fn a_halt_ends_the_trot_on_all_feet() {
        let g = trot();
        // Tick 20 is mid-swing of pair 0 (FR, RL in the air over 18..30): the next boundary is its landing.
        assert_eq!(g.next_boundary(20), 30);
        assert_eq!(g.next_boundary(30), 30);
        assert_eq!(g.next_boundary(3), 3, "standing: at once");
        let halted = Trot {
            halt: Some(g.next_boundary(20)),
            ..g
        };
        for t in 0..30 {
            for l in 0..4 {
                assert_eq!(halted.contact(1, l, t), g.contact(1, l, t), "tick {t} leg {l}");
            }
        }
        for t in 30..300 {
            assert!(
                (0..4).all(|l| halted.contact(0, l, t) && halted.contact(1, l, t)),
                "tick {t}"
            );
        }
        // Pair 0 (FR, RL) swings 18..30 and lands at the halt; pair 1 stands since it landed at 18.
        assert_eq!(halted.stance_start(0, 0, 30), Some(30));
        assert_eq!(halted.stance_start(0, 3, 200), Some(30));
        assert_eq!(halted.stance_start(0, 1, 30), Some(18));
        assert_eq!(halted.stance_start(0, 2, 200), Some(18));

        // A halt mid-swing (tick 24) lets pair 0 finish its swing to 30; pair 1 does not lift at 30.
        let mid = Trot { halt: Some(24), ..g };
        for t in 24..30 {
            assert_eq!(
                [0, 1, 2, 3].map(|l| mid.contact(0, l, t)),
                [false, true, true, false]
            );
        }
        assert!((30..300).all(|t| (0..4).all(|l| mid.contact(0, l, t))));
        // A halt during the stand: the trot never starts.
        let early = Trot { halt: Some(2), ..g };
        assert!((0..300).all(|t| (0..4).all(|l| early.stance_start(0, l, t) == Some(0))));
    }

    #[test]
    fn from_seconds_rounds_to_ticks() {
        let g = Trot::from_seconds(0.4, 0.1, 1.0 / 60.0);
        assert_eq!((g.half_period, g.stand), (12, 6));
        assert_eq!(Trot::from_seconds(f64::NAN, -1.0, 1.0 / 60.0).half_period, 1);
    }

    #[test]
    fn foothold_leads_by_half_a_stance_and_is_limited_by_reach() {
        let f = Footholds {
            nominal: [[0.19, -0.14], [0.19, 0.14], [-0.19, -0.14], [-0.19, 0.14]],
            gain: 0.03,
            reach: 0.12,
        };
        let p = f.foothold(0, [1.0, 2.0], 0.0, [0.3, 0.0], [0.3, 0.0], 0.2);
        assert!((p[0] - (1.19 + 0.03)).abs() < 1e-12 && (p[1] - 1.86).abs() < 1e-12);
        // Turned by 90°: the nominal point rotates with the body.
        let q = f.foothold(
            1,
            [0.0, 0.0],
            core::f64::consts::FRAC_PI_2,
            [0.0; 2],
            [0.0; 2],
            0.2,
        );
        assert!((q[0] + 0.14).abs() < 1e-12 && (q[1] - 0.19).abs() < 1e-12);
        // A huge velocity error is clipped to the reach.
        let r = f.foothold(0, [0.0, 0.0], 0.0, [50.0, 0.0], [0.0, 0.0], 0.2);
        assert!((r[0] - (0.19 + 0.12)).abs() < 1e-12);
        // Moving across a reference along x: the foot leads by half a stance of the motion across it, and
        // the velocity error adds its gain's share.
        let a = f.foothold(1, [0.0, 0.0], 0.0, [0.3, -0.2], [0.3, 0.0], 0.2);
        assert!((a[0] - (0.19 + 0.03)).abs() < 1e-12);
        assert!((a[1] - (0.14 - 0.02 - 0.006)).abs() < 1e-12, "{a:?}");
    }

    /// The swing starts and ends at rest at its end points, peaks `height` above them at mid-swing, and
    /// its velocity and acceleration are the derivatives of its position (dual numbers would need a
    /// generic version; a fine central difference suffices for a check).
    #[test]
    fn swing_is_smooth_and_consistent() {
        let (from, to, h, t) = (V3::new(0.1, -0.2, 0.0), V3::new(0.25, -0.15, 0.0), 0.08, 0.2);
        let start = swing(from, to, h, 0.0, t);
        let end = swing(from, to, h, t, t);
        assert_eq!(start.p, from);
        assert!((0..3).all(|c| (end.p[c] - to[c]).abs() < 1e-15));
        assert!(start.v.iter().chain(&end.v).all(|v| v.abs() < 1e-15));
        assert!((swing(from, to, h, 0.5 * t, t).p[2] - h).abs() < 1e-15);
        let e = 1e-6;
        for k in 1..20 {
            let at = t * k as f64 / 20.0;
            let (m, c, p) = (
                swing(from, to, h, at - e, t),
                swing(from, to, h, at, t),
                swing(from, to, h, at + e, t),
            );
            for i in 0..3 {
                assert!((c.v[i] - (p.p[i] - m.p[i]) / (2.0 * e)).abs() < 1e-6);
                assert!((c.a[i] - (p.v[i] - m.v[i]) / (2.0 * e)).abs() < 1e-5);
            }
        }
    }
}
