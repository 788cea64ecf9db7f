//! Safety first, as plain logic a runtime calls every control step: what puts a robot — and then the
//! team — into damping, the damping command itself, and the stand-up by interpolation that runs before the
//! NMPC takes over. No clocks here: the host passes its own times.
//!
//! A fault latches: once a robot is damping it stays so until the host resets it (an operator's
//! decision), and one robot's fault damps the whole team, because the other robot cannot carry the payload
//! alone.

use crate::control::command_check::{CommandBounds, CommandDefect};
use crate::control::health::HealthLimits;
use crate::model::team::ROBOTS;
use crate::robot::{RobotDescription, LEGS, NUM_JOINTS};
use crate::wbc::JointCommand;

/// Thresholds of the monitors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyLimits {
    /// A state older than this is stale (s); Unitree's robots publish at 500 Hz–1 kHz.
    pub stale_s: f64,
    /// A joint closer than this to either end of its range faults (rad), once it has been further: a
    /// robot lying with its legs folded rests its calves near their stops, and standing up takes them out.
    pub joint_margin_rad: f64,
    /// A barrier `h` below minus this faults (m): the NMPC tolerates brief shallow breaches (pushes),
    /// not deep ones.
    pub breach_depth_m: f64,
    /// Damping gain of the damping command (N m s/rad).
    pub damping_kd: f64,
    /// How old a plan may be and still be followed (s, from the measurement it was solved from); past it
    /// the robot holds a balanced stance on its feet.
    pub plan_hold_s: f64,
    /// How old the newest plan may be before the robot damps (s): the hold is for a late NMPC, not for
    /// one that has stopped.
    pub plan_damp_s: f64,
    /// Consecutive failed command writes that fault.
    pub write_errors: u32,
    /// Consecutive failed WBC QPs that fault.
    pub wbc_failures: u32,
    /// The bounds every command sent must keep ([`crate::control::command_check`]).
    pub commands: CommandBounds,
    /// The thresholds of the robot's own sensors' monitors ([`crate::control::health`]).
    pub health: HealthLimits,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        SafetyLimits {
            stale_s: 0.010,
            joint_margin_rad: 0.05,
            breach_depth_m: 0.05,
            damping_kd: 2.0,
            // Three NMPC periods: plans arrive up to 1.5 periods late on a loaded two-core computer.
            plan_hold_s: 3.0 / 60.0,
            plan_damp_s: 0.5,
            // 10 ms at 500 Hz: longer than a lost packet or two, shorter than the robot's own watchdog.
            write_errors: 5,
            // 10 ms at 500 Hz: a QP that fails now and then sends a gravity-free damped step; one that
            // keeps failing leaves the robot unsupported.
            wbc_failures: 5,
            commands: CommandBounds::default(),
            health: HealthLimits::default(),
        }
    }
}

/// What a robot does with a plan of a given age ([`SafetyLimits::plan_hold_s`], `plan_damp_s`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanUse {
    Follow,
    /// Too old to follow: hold a balanced stance.
    Hold,
    /// Too old to stand on: damp ([`Fault::PlanStale`]).
    Damp,
}

impl PlanUse {
    /// The log's spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            PlanUse::Follow => "follow",
            PlanUse::Hold => "hold",
            PlanUse::Damp => "damp",
        }
    }
}

impl SafetyLimits {
    /// What to do with a plan `age` seconds old (an unknown age is too old).
    pub fn plan_use(&self, age: f64) -> PlanUse {
        if age <= self.plan_hold_s {
            PlanUse::Follow
        } else if age <= self.plan_damp_s {
            PlanUse::Hold
        } else {
            PlanUse::Damp
        }
    }
}

/// Why a robot went into damping.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Fault {
    /// No state for `age` seconds.
    Stale { age: f64 },
    /// A state arrived with a bad checksum.
    Crc,
    /// A state carried NaN or infinite numbers.
    NonFinite,
    /// Joint `joint` (motor index) is within the margin of its limit at angle `q`.
    JointLimit { joint: usize, q: f64 },
    /// A barrier function reached `h` (m), deeper than allowed.
    Barrier { h: f64 },
    /// The operator stopped the team (SIGINT, e-stop) or the other robot faulted.
    Stop,
    /// The newest plan is `age` seconds old, past [`SafetyLimits::plan_damp_s`].
    PlanStale { age: f64 },
    /// The command for joint `joint` failed the last check before the wire.
    Command { joint: usize, defect: CommandDefect },
    /// `count` command writes in a row failed.
    WriteErrors { count: u32 },
    /// The NMPC failed `count` solves in a row (no plan to trust).
    SolveFailures { count: u32 },
    /// The state estimator refused a measurement or lost its state (non-finite, a bad quaternion).
    Estimator,
    /// The WBC refused its inputs (a non-finite target, a configuration its dynamics cannot take).
    Wbc,
    /// The WBC's QP failed `count` steps in a row (each such step sends damping-like commands).
    WbcFailures { count: u32 },
    /// The stop combination on the robot's remote ([`crate::wire::go2::Remote::stop`]).
    RemoteStop,
    /// The robot's clock has not advanced for `age` seconds while its states arrived.
    FrozenTick { age: f64 },
    /// The trunk is tilted `angle` (rad) from upright ([`crate::control::health`]).
    Tilt { angle: f64 },
    /// The trunk sank to `height` (m).
    TrunkLow { height: f64 },
    /// Joint `joint` turns at `dq` (rad/s), past its rated speed.
    JointSpeed { joint: usize, dq: f64 },
    /// Motor `joint` is at `celsius` °C.
    MotorTemperature { joint: usize, celsius: u8 },
    /// Motor `joint` reports the error word `bits`.
    MotorError { joint: usize, bits: u32 },
    /// Motor `joint` lost `count` packets within a second.
    MotorLost { joint: usize, count: u32 },
    /// The battery is at `percent` %.
    Battery { percent: u8 },
}

/// What one robot's monitor sees at one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation<'a> {
    /// Host time now and when the last state arrived (s).
    pub now: f64,
    pub last_state: f64,
    /// Whether the last state's CRC matched.
    pub crc_ok: bool,
    /// Joint angles and rates, motor index order.
    pub q: &'a [f64; NUM_JOINTS],
    pub dq: &'a [f64; NUM_JOINTS],
    /// Smallest barrier value of this robot against any obstacle (m), if known.
    pub min_h: Option<f64>,
}

/// One robot's latched fault monitor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotMonitor {
    limits: SafetyLimits,
    /// Joint ranges by motor index.
    lower: [f64; NUM_JOINTS],
    upper: [f64; NUM_JOINTS],
    /// Joint `j` has been inside its range less the margin: from then on the margin is its limit.
    armed: [bool; NUM_JOINTS],
    fault: Option<Fault>,
}

impl RobotMonitor {
    pub fn new(desc: &RobotDescription, limits: SafetyLimits) -> RobotMonitor {
        RobotMonitor {
            limits,
            lower: core::array::from_fn(|j| desc.joint(j).lower),
            upper: core::array::from_fn(|j| desc.joint(j).upper),
            armed: [false; NUM_JOINTS],
            fault: None,
        }
    }

    /// Joint `j` at `q` is inside its range less the margin (NaN is not).
    fn inside(&self, j: usize, q: f64) -> bool {
        let m = self.limits.joint_margin_rad;
        q >= self.lower[j] + m && q <= self.upper[j] - m
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Latches `fault` unless one is latched already (the first cause is the one worth reporting).
    pub fn trip(&mut self, fault: Fault) {
        self.fault.get_or_insert(fault);
    }

    /// Clears the latch (an operator's reset).
    pub fn reset(&mut self) {
        self.fault = None;
    }

    /// Checks one observation; returns the latched fault (this step's or an earlier one).
    pub fn check(&mut self, o: &Observation) -> Option<Fault> {
        for j in 0..NUM_JOINTS {
            self.armed[j] |= self.inside(j, o.q[j]);
        }
        if let Some(f) = self.detect(o) {
            self.trip(f);
        }
        self.fault
    }

    fn detect(&self, o: &Observation) -> Option<Fault> {
        let age = o.now - o.last_state;
        // A non-finite clock is as good as no state at all.
        if age.is_nan() || age > self.limits.stale_s {
            return Some(Fault::Stale { age });
        }
        if !o.crc_ok {
            return Some(Fault::Crc);
        }
        if !o.q.iter().chain(o.dq.iter()).all(|v| v.is_finite()) || o.min_h.is_some_and(|h| !h.is_finite()) {
            return Some(Fault::NonFinite);
        }
        if let Some(joint) = (0..NUM_JOINTS).find(|&j| self.armed[j] && !self.inside(j, o.q[j])) {
            return Some(Fault::JointLimit { joint, q: o.q[joint] });
        }
        match o.min_h {
            Some(h) if h < -self.limits.breach_depth_m => Some(Fault::Barrier { h }),
            _ => None,
        }
    }
}

/// The team's supervisor: one robot's fault stops both.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeamSupervisor {
    pub robots: [RobotMonitor; ROBOTS],
}

impl TeamSupervisor {
    pub fn new(desc: &RobotDescription, limits: SafetyLimits) -> TeamSupervisor {
        TeamSupervisor {
            robots: [RobotMonitor::new(desc, limits); ROBOTS],
        }
    }

    /// Checks every robot; if one has faulted, the others are stopped too. Returns the faults.
    pub fn check(&mut self, observations: [&Observation; ROBOTS]) -> [Option<Fault>; ROBOTS] {
        for (m, o) in self.robots.iter_mut().zip(observations) {
            m.check(o);
        }
        if self.robots.iter().any(|m| m.fault().is_some()) {
            for m in &mut self.robots {
                m.trip(Fault::Stop);
            }
        }
        core::array::from_fn(|i| self.robots[i].fault())
    }

    /// The operator's stop (SIGINT, keyboard e-stop).
    pub fn stop(&mut self) {
        for m in &mut self.robots {
            m.trip(Fault::Stop);
        }
    }

    pub fn damping(&self) -> bool {
        self.robots.iter().any(|m| m.fault().is_some())
    }
}

/// The damping command: no stiffness, no torque, moderate damping; the robot sinks slowly to the ground.
pub fn damping_command(kd: f64) -> [JointCommand; NUM_JOINTS] {
    [JointCommand {
        tau_ff: 0.0,
        q_des: 0.0,
        qd_des: 0.0,
        kp: 0.0,
        kd,
    }; NUM_JOINTS]
}

/// Standing up by interpolation: joint PD from where the robot lies (`from`) to the home pose over
/// `duration`, smoothstep in time so that the targets start and end at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StandUp {
    pub from: [f64; NUM_JOINTS],
    pub to: [f64; NUM_JOINTS],
    pub duration: f64,
    pub kp: f64,
    pub kd: f64,
}

impl StandUp {
    /// From `from` to `desc`'s home pose, with Unitree's example gains (kp 60, kd 5). `from` is taken
    /// into the joints' ranges: a folded leg pressed by the robot's weight reads a little past its calf's
    /// stop, and the first command must not aim there.
    pub fn to_home(desc: &RobotDescription, from: [f64; NUM_JOINTS], duration: f64) -> StandUp {
        let from = core::array::from_fn(|j| desc.joint(j).clamp(from[j]));
        let mut to = [0.0; NUM_JOINTS];
        for leg in LEGS {
            for k in 0..3 {
                to[leg.motor_index(k)] = desc.home.q[leg.index()][k];
            }
        }
        StandUp {
            from,
            to,
            duration,
            kp: 60.0,
            kd: 5.0,
        }
    }

    /// The command `elapsed` seconds into the stand-up (held at the pose afterwards).
    pub fn command(&self, elapsed: f64) -> [JointCommand; NUM_JOINTS] {
        let s = if self.duration > 0.0 {
            (elapsed / self.duration).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let (b, db) = (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s));
        let rate = if self.duration > 0.0 {
            db / self.duration
        } else {
            0.0
        };
        core::array::from_fn(|j| JointCommand {
            tau_ff: 0.0,
            q_des: self.from[j] + b * (self.to[j] - self.from[j]),
            qd_des: rate * (self.to[j] - self.from[j]),
            kp: self.kp,
            kd: self.kd,
        })
    }

    pub fn done(&self, elapsed: f64) -> bool {
        elapsed >= self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn home() -> [f64; NUM_JOINTS] {
        let d = RobotDescription::go2();
        StandUp::to_home(&d, [0.0; NUM_JOINTS], 1.0).to
    }

    /// An observation and the test its fault must pass.
    type Case<'a> = (Observation<'a>, fn(&Fault) -> bool);

    fn obs<'a>(q: &'a [f64; NUM_JOINTS], dq: &'a [f64; NUM_JOINTS]) -> Observation<'a> {
        Observation {
            now: 1.0,
            last_state: 0.998,
            crc_ok: true,
            q,
            dq,
            min_h: Some(0.2),
        }
    }

    #[test]
    fn healthy_states_pass_and_each_fault_is_caught_and_latched() {
        let desc = RobotDescription::go2();
        let mut m = RobotMonitor::new(&desc, SafetyLimits::default());
        let (q, dq) = (home(), [0.0; NUM_JOINTS]);
        assert_eq!(m.check(&obs(&q, &dq)), None);
        let stale = Observation {
            last_state: 0.985,
            ..obs(&q, &dq)
        };
        assert!(matches!(m.check(&stale), Some(Fault::Stale { age }) if (age - 0.015).abs() < 1e-12));
        // Latched: a healthy state afterwards does not clear it, and the first cause stays.
        assert!(matches!(m.check(&obs(&q, &dq)), Some(Fault::Stale { .. })));
        m.reset();
        assert_eq!(m.check(&obs(&q, &dq)), None);

        let cases: [Case; 4] = [
            (
                Observation {
                    crc_ok: false,
                    ..obs(&q, &dq)
                },
                |f| *f == Fault::Crc,
            ),
            (
                Observation {
                    min_h: Some(-0.06),
                    ..obs(&q, &dq)
                },
                |f| matches!(f, Fault::Barrier { .. }),
            ),
            (
                Observation {
                    min_h: Some(f64::NAN),
                    ..obs(&q, &dq)
                },
                |f| *f == Fault::NonFinite,
            ),
            (
                Observation {
                    now: f64::NAN,
                    ..obs(&q, &dq)
                },
                |f| matches!(f, Fault::Stale { .. }),
            ),
        ];
        for (o, want) in cases {
            m.reset();
            let f = m.check(&o).expect("a fault");
            assert!(want(&f), "{f:?}");
        }
        // A shallow breach is tolerated; a knee at its limit is not.
        m.reset();
        assert_eq!(
            m.check(&Observation {
                min_h: Some(-0.01),
                ..obs(&q, &dq)
            }),
            None
        );
        let mut bent = q;
        bent[2] = desc.leg(crate::robot::Leg::FR).joints[2].upper - 0.01;
        assert!(matches!(
            m.check(&obs(&bent, &dq)),
            Some(Fault::JointLimit { joint: 2, .. })
        ));
        let mut nan = dq;
        nan[7] = f64::NAN;
        m.reset();
        assert_eq!(m.check(&obs(&q, &nan)), Some(Fault::NonFinite));
    }

    #[test]
    fn a_joint_that_starts_at_its_stop_is_limited_once_it_has_left_it() {
        let desc = RobotDescription::go2();
        let mut m = RobotMonitor::new(&desc, SafetyLimits::default());
        let dq = [0.0; NUM_JOINTS];
        let calf = desc.leg(crate::robot::Leg::FR).joints[2];
        let stand: [f64; NUM_JOINTS] = core::array::from_fn(|j| desc.home.q[j / 3][j % 3]);
        // Lying: the calves folded against their stops.
        let mut lying = stand;
        for c in [2, 5, 8, 11] {
            lying[c] = calf.lower + 0.02;
        }
        for _ in 0..3 {
            assert_eq!(m.check(&obs(&lying, &dq)), None);
        }
        // Standing up arms them; folding one back faults.
        assert_eq!(m.check(&obs(&stand, &dq)), None);
        let mut bent = stand;
        bent[5] = calf.lower + 0.02;
        assert_eq!(
            m.check(&obs(&bent, &dq)),
            Some(Fault::JointLimit {
                joint: 5,
                q: calf.lower + 0.02
            })
        );
    }

    #[test]
    fn a_late_plan_is_held_and_an_old_one_damps() {
        let l = SafetyLimits::default();
        assert_eq!(l.plan_use(0.0), PlanUse::Follow);
        assert_eq!(l.plan_use(l.plan_hold_s), PlanUse::Follow);
        assert_eq!(l.plan_use(l.plan_hold_s + 1e-6), PlanUse::Hold);
        assert_eq!(l.plan_use(l.plan_damp_s + 1e-6), PlanUse::Damp);
        assert_eq!(l.plan_use(f64::NAN), PlanUse::Damp);
    }

    #[test]
    fn one_robots_fault_damps_the_team() {
        let desc = RobotDescription::go2();
        let mut team = TeamSupervisor::new(&desc, SafetyLimits::default());
        let (q, dq) = (home(), [0.0; NUM_JOINTS]);
        let good = obs(&q, &dq);
        assert_eq!(team.check([&good, &good]), [None, None]);
        assert!(!team.damping());
        let bad = Observation {
            crc_ok: false,
            ..good
        };
        assert_eq!(team.check([&good, &bad]), [Some(Fault::Stop), Some(Fault::Crc)]);
        assert!(team.damping());
        let mut team = TeamSupervisor::new(&desc, SafetyLimits::default());
        team.stop();
        assert_eq!(team.check([&good, &good]), [Some(Fault::Stop); 2]);
        let d = damping_command(2.0);
        assert!(d.iter().all(|c| c.kp == 0.0 && c.tau_ff == 0.0 && c.kd == 2.0));
    }

    #[test]
    fn stand_up_interpolates_from_rest_to_rest() {
        let desc = RobotDescription::go2();
        let lying = [0.0, 1.36, -2.65].repeat(4);
        let from: [f64; NUM_JOINTS] = core::array::from_fn(|j| lying[j]);
        let s = StandUp::to_home(&desc, from, 1.5);
        let (start, mid, end) = (s.command(0.0), s.command(0.75), s.command(2.0));
        for j in 0..NUM_JOINTS {
            assert_eq!(start[j].q_des, from[j]);
            assert!((end[j].q_des - s.to[j]).abs() < 1e-15);
            assert!((mid[j].q_des - 0.5 * (from[j] + s.to[j])).abs() < 1e-12);
            assert!(start[j].qd_des == 0.0 && end[j].qd_des == 0.0);
        }
        assert!(s.done(1.5) && !s.done(1.4));
        // A calf pressed past its stop: the stand-up starts from the stop.
        let mut pressed = from;
        pressed[2] = desc.joint(2).lower - 0.01;
        let s = StandUp::to_home(&desc, pressed, 1.5);
        assert_eq!(s.command(0.0)[2].q_des, desc.joint(2).lower);
    }
}
