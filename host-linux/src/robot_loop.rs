//! One robot's control loop (its own thread, 500 Hz by default): every tick it takes the robot's states
//! off `rt/lowstate`, checks them (CRC, NaN, joint limits, staleness in ticks, the NMPC's barrier values,
//! the team's stop), updates the SRB estimate, runs the start sequence (stand-up by interpolation, then
//! standing under the WBC) or follows the NMPC's latest plan through the WBC, and writes one `LowCmd_` —
//! within the torque limits at the measured state — to `rt/lowcmd`. Any fault, its own or the team's,
//! latches damping.
//!
//! Nothing of ours on this path locks or allocates: plans come in and estimates go out through
//! wait-free triple buffers, telemetry leaves through a bounded channel that drops rather than waits. The
//! DDS stack underneath does allocate per sample (rustdds's serializer interface hands it a `Bytes`).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tandem_core::control::estimator::{BodyState, EstimatorParams, SrbEstimator};
use tandem_core::control::follow::{PlanFollower, RobotPlan};
use tandem_core::control::safety::{
    damping_command, Fault, Observation, RobotMonitor, SafetyLimits, StandUp,
};
use tandem_core::math::vec3::V3;
use tandem_core::model::team::{LEGS as FEET, ROBOTS};
use tandem_core::robot::{RobotDescription, NUM_JOINTS};
use tandem_core::wbc::{JointCommand, Wbc, WbcTargets};
use tandem_core::wire::go2::LowState;
use tandem_dds::ControllerLink;

use crate::clock::Ticker;
use crate::command::{limited, low_cmd, measurement};
use crate::pose::PoseInput;
use crate::stop::{Reason, Stop};
use crate::telemetry::{EventKind, Phase, Record, Sink, WbcRecord};

/// A robot's SRB estimate at its loop's time `t`, with the standard deviation of its horizontal position
/// (m) and where its stance feet are.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    pub t: f64,
    pub x: [f64; 12],
    pub position_std: f64,
    /// The contact point (world, in the estimate's frame) of every foot the loop has in stance — the gait
    /// has it down and its force sensor agrees — from the encoders at the estimated base; `None` for the
    /// others. The planner moves its footholds there ([`Planner::correct_stance_foot`]): a foot lands
    /// where the robot put it, not where it was planned, and the NMPC's moment arms are the real ones.
    ///
    /// [`Planner::correct_stance_foot`]: tandem_core::control::planner::Planner::correct_stance_foot
    pub feet: [Option<V3<f64>>; FEET],
}

/// What the threads share besides the triple buffers: all atomics.
pub struct Shared {
    pub stop: Stop,
    /// Robot `i` has stood up and settled: the NMPC may start.
    pub ready: [AtomicBool; ROBOTS],
    /// The loops leave after the stop's grace period.
    pub exit: AtomicBool,
    /// Smallest barrier value (m, `f64` bits; NaN unknown) of robot `i` and the payload, from the NMPC.
    pub min_h: [AtomicU64; ROBOTS],
}

impl Shared {
    pub fn new(stop: Stop) -> Shared {
        let nan = || AtomicU64::new(f64::NAN.to_bits());
        Shared {
            stop,
            ready: core::array::from_fn(|_| AtomicBool::new(false)),
            exit: AtomicBool::new(false),
            min_h: core::array::from_fn(|_| nan()),
        }
    }
}

/// The start sequence's settings.
#[derive(Clone, Copy, Debug)]
pub struct Sequence {
    pub stand_up_s: f64,
    pub stand_up_kp: f64,
    pub stand_up_kd: f64,
    pub settle_s: f64,
    pub connect_timeout_s: f64,
    /// Mass the robot carries while settling: itself and its share of the payload (kg).
    pub settle_mass: f64,
}

pub struct RobotLoop {
    pub index: usize,
    pub link: ControllerLink,
    pub desc: RobotDescription,
    pub gravity: f64,
    pub wbc: Box<Wbc>,
    pub follower: PlanFollower,
    pub limits: SafetyLimits,
    /// A foot whose `foot_force` reads above this is on the ground (the sensor's units).
    pub contact_force: f64,
    /// The feet's effective rolling radius for leg odometry (m, [`EstimatorParams::rolling_radius`]).
    pub rolling_radius: f64,
    /// How long a foot must have been in stance before leg odometry uses it (s,
    /// [`EstimatorParams::touchdown_settle`]).
    pub touchdown_settle: f64,
    /// The robot's absolute pose source, if it has one.
    pub pose: Option<PoseInput>,
    pub sequence: Sequence,
    pub period: Duration,
    /// The robot's SRB state where the mission starts (its odometry's origin).
    pub start: [f64; 12],
    pub shared: Arc<Shared>,
    pub sink: Sink,
    pub estimates: triple_buffer::Input<Estimate>,
    pub plans: triple_buffer::Output<Option<RobotPlan>>,
}

/// The loop's changing state.
struct Run {
    phase: Phase,
    since: f64,
    last: Option<(LowState, u64)>,
    estimated_at: u64,
    stand: Option<StandUp>,
    hold: Option<WbcTargets>,
    commands: [JointCommand; NUM_JOINTS],
    qp_iterations: usize,
    /// The whole-body state of the last estimate (the WBC's frame).
    body: Option<BodyState>,
}

impl RobotLoop {
    /// Runs until the team's exit flag.
    pub fn run(mut self) -> anyhow::Result<()> {
        let params = EstimatorParams {
            rolling_radius: self.rolling_radius,
            touchdown_settle: self.touchdown_settle,
            ..EstimatorParams::default()
        };
        let mut estimator = SrbEstimator::new(&self.desc, self.gravity, params)
            .map_err(|e| anyhow::anyhow!("estimator: {e:?}"))?;
        let mut monitor = RobotMonitor::new(&self.desc, self.limits);
        let torque_limit: [f64; NUM_JOINTS] = core::array::from_fn(|j| self.wbc.torque_limit(j));
        let dt = self.period.as_secs_f64();
        let mut ticker = Ticker::new(self.period);
        let mut run = Run {
            phase: Phase::Connecting,
            since: 0.0,
            last: None,
            estimated_at: 0,
            stand: None,
            hold: None,
            commands: damping_command(self.limits.damping_kd),
            qp_iterations: 0,
            body: None,
        };
        let i = self.index;
        while !self.shared.exit.load(Ordering::Relaxed) {
            let wake = ticker.wait();
            let (tick, t) = (ticker.tick(), ticker.time());
            if wake.stalled {
                self.sink.event(
                    Some(i),
                    t,
                    EventKind::Stall {
                        late_ms: wake.late_s * 1e3,
                    },
                );
            }

            // States: every one is checked (checksum and finite readings: a bad sample followed by a good
            // one within the tick would otherwise pass unseen), the newest is used.
            let (mut taken, mut crc_ok, mut finite) = (0usize, true, true);
            let mut newest = None;
            loop {
                match self.link.try_take() {
                    Ok(Some(s)) => {
                        taken += 1;
                        if s.crc_ok() {
                            finite &= readings_finite(&s);
                            newest = Some(s);
                        } else {
                            crc_ok = false;
                        }
                    }
                    Ok(None) => break,
                    // A sample that does not decode is as bad as a wrong checksum.
                    Err(_) => {
                        crc_ok = false;
                        break;
                    }
                }
            }
            let scheduled = match (run.phase, self.plans.read()) {
                (Phase::Follow, Some(plan)) => plan.contact_at(t),
                _ => [true; 4],
            };
            // Leg odometry trusts a foot only while the gait has it down and its force sensor agrees: a foot
            // still (or already) in the air would read as the base moving against it.
            let stance = |s: &LowState| {
                core::array::from_fn(|l| scheduled[l] && f64::from(s.foot_force[l]) > self.contact_force)
            };
            let mut estimator_fault = None;
            if let Some(s) = newest {
                if run.last.is_none() {
                    self.sink.event(Some(i), t, EventKind::FirstState);
                    // The odometry starts where the mission says the robot stands; the IMU gives the
                    // orientation from the first update on.
                    if estimator.reset(&self.start).is_err() {
                        estimator_fault = Some(Fault::NonFinite);
                    }
                    let q = joints(&s);
                    let mut stand = StandUp::to_home(&self.desc, q, self.sequence.stand_up_s);
                    stand.kp = self.sequence.stand_up_kp;
                    stand.kd = self.sequence.stand_up_kd;
                    run.stand = Some(stand);
                    run.estimated_at = tick.saturating_sub(1);
                    set_phase(&mut run, Phase::StandUp, t, &self.sink, i);
                }
                let step = sample_interval(run.last.map(|(prev, _)| prev.tick), s.tick)
                    .unwrap_or((tick - run.estimated_at).max(1) as f64 * dt);
                let m = measurement(&s, stance(&s));
                match estimator.update(step, &m) {
                    Ok(_) => {
                        if let Some(pose) = &mut self.pose {
                            let sink = &self.sink;
                            pose.poll(t, &mut estimator, |kind| sink.event(Some(i), t, kind));
                        }
                        match estimator.body_state(&m) {
                            Ok(body) => {
                                self.estimates.write(Estimate {
                                    t,
                                    x: *estimator.state(),
                                    position_std: estimator.localization().position_std(),
                                    feet: body.stance_contacts(),
                                });
                                run.body = Some(body);
                            }
                            Err(_) => estimator_fault = Some(Fault::NonFinite),
                        }
                    }
                    Err(_) => estimator_fault = Some(Fault::NonFinite),
                }
                run.estimated_at = tick;
                run.last = Some((s, tick));
            }

            // Safety.
            let before = monitor.fault();
            match &run.last {
                Some((s, at)) => {
                    let (q, dq) = (joints(s), rates(s));
                    let h = f64::from_bits(self.shared.min_h[i].load(Ordering::Relaxed));
                    monitor.check(&Observation {
                        now: t,
                        last_state: *at as f64 * dt,
                        crc_ok,
                        q: &q,
                        dq: &dq,
                        min_h: (!h.is_nan()).then_some(h),
                    });
                }
                None if t > self.sequence.connect_timeout_s => monitor.trip(Fault::Stale { age: t }),
                None => {}
            }
            if !crc_ok {
                monitor.trip(Fault::Crc);
            }
            if !finite {
                monitor.trip(Fault::NonFinite);
            }
            if let Some(f) = estimator_fault {
                monitor.trip(f);
            }
            if self.shared.stop.reason().is_some() {
                monitor.trip(Fault::Stop);
            }
            self.report_fault(before, &monitor, &mut run, t);

            // Commands.
            let Some((state, _)) = run.last else {
                self.record(tick, t, &wake, &run, taken, &estimator, &[0.0; NUM_JOINTS]);
                continue;
            };
            let (q, dq) = (joints(&state), rates(&state));
            run.qp_iterations = 0;
            run.commands = match run.phase {
                Phase::Damping | Phase::Connecting => damping_command(self.limits.damping_kd),
                Phase::StandUp => {
                    let stand = run.stand.unwrap_or_else(|| StandUp::to_home(&self.desc, q, 0.0));
                    if stand.done(t - run.since) {
                        set_phase(&mut run, Phase::Settle, t, &self.sink, i);
                    }
                    stand.command(t - run.since)
                }
                Phase::Settle | Phase::Follow => match self.whole_body(&mut run, t) {
                    Ok(c) => c,
                    Err(()) => {
                        let before = monitor.fault();
                        monitor.trip(Fault::NonFinite);
                        self.report_fault(before, &monitor, &mut run, t);
                        damping_command(self.limits.damping_kd)
                    }
                },
            };
            let commands: [JointCommand; NUM_JOINTS] =
                core::array::from_fn(|j| limited(&run.commands[j], q[j], dq[j], torque_limit[j]));
            run.commands = commands;
            // A failed write is a lost command, as a lost packet would be; the robot's own watchdog and
            // the state's staleness cover a link that is gone.
            let _ = self.link.write(low_cmd(&commands));
            self.record(tick, t, &wake, &run, taken, &estimator, &q);
        }
        Ok(())
    }

    /// What follows a fault that `monitor` latched since it held `before`: the event, the team's stop
    /// (unless the stop is the fault), damping.
    fn report_fault(&self, before: Option<Fault>, monitor: &RobotMonitor, run: &mut Run, t: f64) {
        let (None, Some(fault)) = (before, monitor.fault()) else {
            return;
        };
        self.sink
            .event(Some(self.index), t, EventKind::Fault { fault: fault.into() });
        if fault != Fault::Stop {
            self.shared.stop.request(Reason::RobotFault);
        }
        set_phase(run, Phase::Damping, t, &self.sink, self.index);
    }

    /// The WBC's commands while settling (holding the stand) or following the latest plan.
    fn whole_body(&mut self, run: &mut Run, t: f64) -> Result<[JointCommand; NUM_JOINTS], ()> {
        let BodyState { q, v, feet, .. } = run.body.ok_or(())?;
        if run.phase == Phase::Settle {
            if t - run.since >= self.sequence.settle_s {
                self.shared.ready[self.index].store(true, Ordering::Relaxed);
            }
            if self.plans.read().is_some() {
                set_phase(run, Phase::Follow, t, &self.sink, self.index);
            }
        }
        let targets = match (run.phase, *self.plans.read()) {
            (Phase::Follow, Some(plan)) => self.follower.targets(&plan, t, &feet),
            _ => match run.hold {
                Some(h) => h,
                None => {
                    let h = self
                        .wbc
                        .hold_targets(&q, [true; 4], self.sequence.settle_mass)
                        .map_err(|_| ())?;
                    run.hold = Some(h);
                    h
                }
            },
        };
        let (commands, info) = self.wbc.step(&q, &v, &targets).map_err(|_| ())?;
        run.qp_iterations = info.qp.iterations;
        Ok(commands)
    }

    #[allow(clippy::too_many_arguments)]
    fn record(
        &self,
        tick: u64,
        t: f64,
        wake: &crate::clock::Wake,
        run: &Run,
        taken: usize,
        estimator: &SrbEstimator,
        q: &[f64; NUM_JOINTS],
    ) {
        self.sink.send(Record::Wbc(WbcRecord {
            robot: self.index,
            tick,
            t,
            mono_ns: tandem_dds::monotonic_ns(),
            late_ms: wake.late_s * 1e3,
            missed: wake.missed,
            phase: run.phase,
            state_age_ticks: run.last.map_or(tick, |(_, at)| tick - at),
            states: taken,
            estimate: *estimator.state(),
            position_std_m: estimator.localization().position_std(),
            heading_offset_rad: estimator.localization().heading_offset(),
            pose: self.pose.as_ref().map(|p| p.counts),
            pose_lost: self.pose.as_ref().is_some_and(PoseInput::lost),
            q: *q,
            tau_ff: run.commands.map(|c| c.tau_ff),
            kp: run.commands.map(|c| c.kp),
            kd: run.commands.map(|c| c.kd),
            qp_iterations: run.qp_iterations,
            damping: run.phase == Phase::Damping,
        }));
    }
}

fn set_phase(run: &mut Run, phase: Phase, t: f64, sink: &Sink, robot: usize) {
    if run.phase != phase && run.phase != Phase::Damping {
        run.phase = phase;
        run.since = t;
        sink.event(Some(robot), t, EventKind::Phase { phase });
    }
}

/// The time between two states by the robot's own clock (`tick`, ms), when it is plausible (0 < Δ ≤
/// 100 ms). The estimator integrates over the robot's sampling interval, not the runtime's: when the two
/// drift apart — the runtime delayed, or a simulator frozen while the runtime runs on — the runtime's
/// clock would count time in which the robot did not move.
fn sample_interval(previous: Option<u32>, now: u32) -> Option<f64> {
    let ms = now.wrapping_sub(previous?);
    (1..=100).contains(&ms).then(|| f64::from(ms) * 1e-3)
}

/// Whether every reading the controller uses is finite: the joints' angles and rates, the IMU.
fn readings_finite(s: &LowState) -> bool {
    let imu = &s.imu_state;
    let motors = s.motor_state[..NUM_JOINTS].iter().flat_map(|m| [m.q, m.dq]);
    motors
        .chain(imu.quaternion)
        .chain(imu.gyroscope)
        .chain(imu.accelerometer)
        .chain(imu.rpy)
        .all(f32::is_finite)
}

fn joints(s: &LowState) -> [f64; NUM_JOINTS] {
    core::array::from_fn(|j| f64::from(s.motor_state[j].q))
}

fn rates(s: &LowState) -> [f64; NUM_JOINTS] {
    core::array::from_fn(|j| f64::from(s.motor_state[j].dq))
}

#[cfg(test)]
mod tests {
    use super::{readings_finite, sample_interval};
    use tandem_core::wire::go2::LowState;

    #[test]
    fn a_non_finite_joint_or_imu_reading_is_seen() {
        assert!(readings_finite(&LowState::default()));
        for bad in [f32::NAN, f32::INFINITY] {
            let mut s = LowState::default();
            s.motor_state[11].dq = bad;
            assert!(!readings_finite(&s));
            let mut s = LowState::default();
            s.imu_state.accelerometer[2] = bad;
            assert!(!readings_finite(&s));
        }
        // Motors past the twelve joints are not read.
        let mut s = LowState::default();
        s.motor_state[12].q = f32::NAN;
        assert!(readings_finite(&s));
    }

    #[test]
    fn the_robots_clock_gives_the_sampling_interval() {
        assert_eq!(sample_interval(Some(1000), 1002), Some(0.002));
        assert_eq!(sample_interval(Some(u32::MAX), 1), Some(0.002));
        assert_eq!(sample_interval(None, 1002), None);
        assert_eq!(sample_interval(Some(1002), 1002), None);
        assert_eq!(sample_interval(Some(1000), 1500), None);
    }
}
