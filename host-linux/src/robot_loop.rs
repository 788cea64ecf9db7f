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

use tandem_core::control::command_check::check_commands;
use tandem_core::control::estimator::{BodyState, EstimatorParams, SrbEstimator};
use tandem_core::control::follow::{PlanFollower, RobotPlan};
use tandem_core::control::health::{HealthMonitor, Reading};
use tandem_core::control::safety::{
    damping_command, Fault, Observation, PlanUse, RobotMonitor, SafetyLimits, StandUp,
};
use tandem_core::math::vec3::V3;
use tandem_core::model::team::{LEGS as FEET, ROBOTS};
use tandem_core::robot::{RobotDescription, NUM_JOINTS};
use tandem_core::wbc::dense_qp::QpStatus;
use tandem_core::wbc::{JointCommand, Wbc, WbcTargets};
use tandem_core::wire::go2::{LowState, Remote};
use tandem_dds::ControllerLink;

use crate::clock::Ticker;
use crate::command::{limited, low_cmd, measurement, sent};
use crate::inject::{Acted, Fuse, Injected};
use crate::pose::PoseInput;
use crate::stop::{Reason, Stop};
use crate::supervisor::Heartbeats;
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
    /// The feet's commanded forces integrated up to this state, for the NMPC's payload estimator; `None`
    /// while the loop does not know them (see [`Impulse`]).
    pub impulse: Option<Impulse>,
}

/// The forces the WBC commanded to every foot, integrated over time since `since`. The payload estimator
/// needs each of its sample intervals' mean foot forces, paired with the velocity change over the same
/// interval ([`tandem_core::control::payload`]); the NMPC reads the estimates at its own rate, so this loop
/// cannot know those intervals, but the difference of a running integral between any two readings over the
/// time between them is exactly their interval's mean, whatever the loop did between them: nothing to lock,
/// no force missed. A stretch of known forces ends where the loop stops knowing them (outside the WBC's
/// phases, a failed QP, a command replaced by damping or lost, the WBC standing on a foot still in the air
/// or lifting one still on the ground); the next known force begins a new one.
///
/// The forces are the WBC's solution, not the Go2's foot force sensors (uncalibrated counts, a contact
/// flag at best).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Impulse {
    /// `∫ f dt` of every foot, world frame (N s): each tick's solution force held from its command until the
    /// next state.
    pub feet: [V3<f64>; FEET],
    /// `∫ dt` over the same steps (s): the robot's own clock, as the estimator integrates the velocities
    /// whose change the mean force is paired with. Not the loop's clock: that runs on while the robot does
    /// not (a simulator frozen by its machine, states the robot did not send).
    pub duration: f64,
    /// The loop's time when this stretch began (s): two readings belong together only within one stretch.
    pub since: f64,
}

impl Impulse {
    /// `impulse`, or a new stretch from `now` if there is none, with the forces `f` held for `dt` more.
    fn add(impulse: Option<Impulse>, now: f64, f: &[V3<f64>; FEET], dt: f64) -> Impulse {
        let mut i = impulse.unwrap_or(Impulse {
            feet: [V3::zeros(); FEET],
            duration: 0.0,
            since: now,
        });
        for (acc, f) in i.feet.iter_mut().zip(f) {
            *acc += f * dt;
        }
        i.duration += dt;
        i
    }

    /// Every foot's mean force from `earlier` to `self` (N) and the time between them (s); `None` unless
    /// both lie in one stretch and time passed between them.
    pub fn mean_since(&self, earlier: &Impulse) -> Option<([V3<f64>; FEET], f64)> {
        let dt = self.duration - earlier.duration;
        (self.since == earlier.since && dt > 0.0).then(|| {
            (
                core::array::from_fn(|l| (self.feet[l] - earlier.feet[l]) / dt),
                dt,
            )
        })
    }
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
    /// The watched threads' heartbeats, for the supervisor.
    pub beats: Heartbeats,
}

impl Shared {
    pub fn new(stop: Stop) -> Shared {
        let nan = || AtomicU64::new(f64::NAN.to_bits());
        Shared {
            stop,
            ready: core::array::from_fn(|_| AtomicBool::new(false)),
            exit: AtomicBool::new(false),
            min_h: core::array::from_fn(|_| nan()),
            beats: Heartbeats::default(),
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
    /// A test's injected fault in this loop, if any ([`crate::inject`]).
    pub fuse: Fuse,
}

/// A tick's joint commands and, when known, the foot forces they apply (world frame, N).
type WbcCommand = ([JointCommand; NUM_JOINTS], Option<[V3<f64>; FEET]>);

/// The loop's changing state.
struct Run {
    phase: Phase,
    since: f64,
    last: Option<(LowState, u64)>,
    estimated_at: u64,
    stand: Option<StandUp>,
    hold: Option<WbcTargets>,
    commands: [JointCommand; NUM_JOINTS],
    /// The foot forces of `commands` (world frame, N) when they are known: the WBC's solution when its
    /// commands went out and its stance is the robot's ([`RobotLoop::whole_body`]); `None` otherwise.
    grf: Option<[V3<f64>; FEET]>,
    /// The running integral of `grf` up to the last state ([`Impulse`]).
    impulse: Option<Impulse>,
    /// Each foot the WBC stands on has been on the ground since it was put down (its force sensor read
    /// contact); false for the others.
    landed: [bool; FEET],
    qp_iterations: usize,
    /// The whole-body state of the last estimate (the WBC's frame).
    body: Option<BodyState>,
    /// Following: what the plan's age allows ([`SafetyLimits::plan_use`]), and that age (s).
    plan_use: PlanUse,
    plan_age: Option<f64>,
    /// WBC QPs that failed in a row.
    wbc_failures: u32,
    /// Command writes that failed in a row, and in all.
    write_failures: u32,
    write_errors: u64,
}

impl RobotLoop {
    /// Runs until the team's exit flag.
    pub fn run(&mut self) -> anyhow::Result<()> {
        let params = EstimatorParams {
            rolling_radius: self.rolling_radius,
            touchdown_settle: self.touchdown_settle,
            ..EstimatorParams::default()
        };
        let mut estimator = SrbEstimator::new(&self.desc, self.gravity, params)
            .map_err(|e| anyhow::anyhow!("estimator: {e:?}"))?;
        let mut monitor = RobotMonitor::new(&self.desc, self.limits);
        let mut health = HealthMonitor::new(&self.desc, self.limits.health);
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
            grf: None,
            impulse: None,
            landed: [false; FEET],
            qp_iterations: 0,
            body: None,
            plan_use: PlanUse::Follow,
            plan_age: None,
            wbc_failures: 0,
            write_failures: 0,
            write_errors: 0,
        };
        let i = self.index;
        while !self.shared.exit.load(Ordering::Relaxed) {
            let wake = ticker.wait();
            let (tick, t) = (ticker.tick(), ticker.time());
            self.shared.beats.beat(i);
            let nan_torque = match self.fuse.act(t) {
                Acted::Error => anyhow::bail!("injected error at {t} s"),
                Acted::Return => return Ok(()),
                Acted::Own(Injected::NanTorque) => true,
                Acted::Own(_) | Acted::Nothing => false,
            };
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
            let scheduled = match (run.phase, run.plan_use, self.plans.read()) {
                (Phase::Follow, PlanUse::Follow, Some(plan)) => plan.contact_at(t),
                _ => [true; 4],
            };
            // Leg odometry trusts a foot only while the gait has it down and its force sensor agrees: a foot
            // still (or already) in the air would read as the base moving against it.
            let stance = |s: &LowState| {
                let ground = on_ground(s, self.contact_force);
                core::array::from_fn(|l| scheduled[l] && ground[l])
            };
            let mut estimator_fault = None;
            let mut health_fault = None;
            if let Some(s) = newest {
                if run.last.is_none() {
                    self.sink.event(Some(i), t, EventKind::FirstState);
                    // The odometry starts where the mission says the robot stands, at the height its legs
                    // hold it now (a Go2 after ReleaseMode lies with its legs folded); the IMU gives the
                    // orientation from the first update on.
                    let q = joints(&s);
                    if estimator.reset(&start_at(&self.start, &self.desc, &q)).is_err() {
                        estimator_fault = Some(Fault::Estimator);
                    }
                    let mut stand = StandUp::to_home(&self.desc, q, self.sequence.stand_up_s);
                    stand.kp = self.sequence.stand_up_kp;
                    stand.kd = self.sequence.stand_up_kd;
                    run.stand = Some(stand);
                    run.estimated_at = tick.saturating_sub(1);
                    set_phase(&mut run, Phase::StandUp, t, &self.sink, i);
                }
                let step = sample_interval(run.last.map(|(prev, _)| prev.tick), s.tick)
                    .unwrap_or((tick - run.estimated_at).max(1) as f64 * dt);
                // The force commanded on the last tick acted until this state.
                run.impulse = run.grf.map(|f| Impulse::add(run.impulse, t, &f, step));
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
                                    impulse: run.impulse,
                                });
                                run.body = Some(body);
                            }
                            Err(_) => estimator_fault = Some(Fault::Estimator),
                        }
                    }
                    Err(_) => estimator_fault = Some(Fault::Estimator),
                }
                run.estimated_at = tick;
                run.last = Some((s, tick));
                // The trunk's height is kept once the robot stands.
                let standing = matches!(run.phase, Phase::Settle | Phase::Follow);
                let height = standing.then(|| estimator.state()[2]);
                health_fault = health.check(&reading(&s, t, height));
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
            if let Some(f) = estimator_fault.or(health_fault) {
                monitor.trip(f);
            }
            if self.shared.stop.reason().is_some() {
                monitor.trip(Fault::Stop);
            }
            self.judge_plan(&mut run, &mut monitor, t);
            self.report_fault(before, &monitor, &mut run, t);

            // Commands.
            let Some((state, _)) = run.last else {
                self.record(tick, t, &wake, &run, taken, &estimator, &[0.0; NUM_JOINTS]);
                continue;
            };
            let (q, dq) = (joints(&state), rates(&state));
            run.qp_iterations = 0;
            let (commands, mut grf) = match run.phase {
                Phase::Damping | Phase::Connecting => (damping_command(self.limits.damping_kd), None),
                Phase::StandUp => {
                    let stand = run.stand.unwrap_or_else(|| StandUp::to_home(&self.desc, q, 0.0));
                    if stand.done(t - run.since) {
                        set_phase(&mut run, Phase::Settle, t, &self.sink, i);
                    }
                    (stand.command(t - run.since), None)
                }
                Phase::Settle | Phase::Follow => match self.whole_body(&mut run, t) {
                    Ok(c) => c,
                    Err(fault) => {
                        let before = monitor.fault();
                        monitor.trip(fault);
                        self.report_fault(before, &monitor, &mut run, t);
                        (damping_command(self.limits.damping_kd), None)
                    }
                },
            };
            run.commands = commands;
            if nan_torque {
                run.commands[0].tau_ff = f64::NAN;
            }
            let limited: [JointCommand; NUM_JOINTS] =
                core::array::from_fn(|j| limited(&run.commands[j], q[j], dq[j], torque_limit[j]));
            // The last line before the wire: what is checked is what goes out, in the wire's precision.
            let mut cmd = low_cmd(&limited);
            let bounds = &self.limits.commands;
            if let Some((joint, defect)) =
                check_commands(&sent(&cmd), &self.desc, bounds, &torque_limit, &q, &dq)
            {
                let before = monitor.fault();
                monitor.trip(Fault::Command { joint, defect });
                self.report_fault(before, &monitor, &mut run, t);
                cmd = low_cmd(&damping_command(self.limits.damping_kd));
                grf = None;
            }
            run.commands = sent(&cmd);
            // A failed write is a lost command, as a lost packet would be: counted, and a run of them is a
            // fault (the robot's own watchdog would otherwise be the only one to notice). What the robot
            // does instead is not known, nor its force.
            match self.link.write(cmd) {
                Ok(()) => run.write_failures = 0,
                Err(_) => {
                    grf = None;
                    run.write_failures += 1;
                    run.write_errors += 1;
                    if run.write_failures >= self.limits.write_errors {
                        let before = monitor.fault();
                        monitor.trip(Fault::WriteErrors {
                            count: run.write_failures,
                        });
                        self.report_fault(before, &monitor, &mut run, t);
                    }
                }
            }
            run.grf = grf;
            self.record(tick, t, &wake, &run, taken, &estimator, &q);
        }
        Ok(())
    }

    /// After this loop died ([`crate::supervisor::guard`]): damping commands through its link every
    /// period until the team's exit, so that its robot is not left on its last command.
    pub fn damp_until_exit(&mut self) {
        let mut ticker = Ticker::new(self.period);
        let damping = low_cmd(&damping_command(self.limits.damping_kd));
        while !self.shared.exit.load(Ordering::Relaxed) {
            ticker.wait();
            let _ = self.link.write(damping);
        }
    }

    /// Following: how old the newest plan is (from the measurement it was solved from) and what that
    /// allows — follow it, hold a balanced stance on the feet where they are (a late NMPC), or damp (one
    /// that has stopped). The changes are events.
    fn judge_plan(&mut self, run: &mut Run, monitor: &mut RobotMonitor, t: f64) {
        if run.phase != Phase::Follow {
            run.plan_age = None;
            return;
        }
        let age = self.plans.read().map_or(f64::INFINITY, |p| t - p.t0);
        let now = self.limits.plan_use(age);
        if now != run.plan_use {
            self.sink.event(
                Some(self.index),
                t,
                EventKind::PlanUse {
                    plan: now.as_str(),
                    age,
                },
            );
            if now == PlanUse::Hold {
                // Stand where the robot is now, not where it settled before the walk.
                run.hold = None;
            }
        }
        if now == PlanUse::Damp {
            monitor.trip(Fault::PlanStale { age });
        }
        run.plan_use = now;
        run.plan_age = Some(age);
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

    /// The WBC's commands while settling (holding the stand) or following the latest plan, with their foot
    /// forces (world frame) when they are the ones applied: the QP solved (a failed one's commands are
    /// damping, whose force is not known) and the force sensors find on the ground just the feet the WBC
    /// stands on. The fault when there are no commands to trust.
    fn whole_body(&mut self, run: &mut Run, t: f64) -> Result<WbcCommand, Fault> {
        let BodyState { q, v, feet, .. } = run.body.ok_or(Fault::Estimator)?;
        if run.phase == Phase::Settle {
            if t - run.since >= self.sequence.settle_s {
                self.shared.ready[self.index].store(true, Ordering::Relaxed);
            }
            if self.plans.read().is_some() {
                set_phase(run, Phase::Follow, t, &self.sink, self.index);
            }
        }
        let targets = match (run.phase, *self.plans.read()) {
            (Phase::Follow, Some(plan)) if run.plan_use == PlanUse::Follow => {
                self.follower.targets(&plan, t, &feet)
            }
            _ => match run.hold {
                Some(h) => h,
                None => {
                    let h = self
                        .wbc
                        .hold_targets(&q, [true; 4], self.sequence.settle_mass)
                        .map_err(|_| Fault::Wbc)?;
                    run.hold = Some(h);
                    h
                }
            },
        };
        let (commands, info) = self.wbc.step(&q, &v, &targets).map_err(|_| Fault::Wbc)?;
        run.qp_iterations = info.qp.iterations;
        let solved = matches!(info.qp.status, QpStatus::Solved | QpStatus::MaxIterations);
        run.wbc_failures = if solved { 0 } else { run.wbc_failures + 1 };
        if run.wbc_failures >= self.limits.wbc_failures {
            return Err(Fault::WbcFailures {
                count: run.wbc_failures,
            });
        }
        // The solution's forces are the feet's only while the feet the WBC stands on are the feet on the
        // ground. It switches stance at the schedule's time and the feet land when they land: measured on the
        // bridge's exp2 trot, the new pair is commanded its full share about 20 ms before it touches down,
        // while the pair released still carries the robot; counting those ticks put the estimated payload
        // 8-23 % heavy (three runs). A stance foot counts from its touchdown on: a lightly loaded one may
        // read below the contact threshold later (standing, its force is then small too); one not yet down
        // may not (without that latch a standing robot's light foot kept the estimate from the hold).
        let ground = run
            .last
            .map_or([false; FEET], |(s, _)| on_ground(&s, self.contact_force));
        let mut applied = solved;
        for l in 0..FEET {
            run.landed[l] = targets.contact[l] && (run.landed[l] || ground[l]);
            applied &= if targets.contact[l] {
                run.landed[l]
            } else {
                !ground[l]
            };
        }
        Ok((commands, applied.then_some(info.grf)))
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
            robot_tick: run.last.map(|(s, _)| s.tick),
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
            plan_age_ms: run.plan_age.map(|a| a * 1e3),
            write_errors: run.write_errors,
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

/// Which feet of state `s` are on the ground: their force sensors read above `threshold` (the sensors'
/// units: a Go2's are uncalibrated counts, good for contact and nothing more).
fn on_ground(s: &LowState, threshold: f64) -> [bool; FEET] {
    s.foot_force.map(|f| f64::from(f) > threshold)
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

/// The health monitors' readings of state `s` at the loop's time `t`, the trunk's estimated height
/// `height` where it is kept. A Go2's `MotorState_` names no error field: its first reserved word reads 0
/// on a healthy robot (Unitree's low-level examples' dumps) and is taken as the motor's error word.
fn reading(s: &LowState, t: f64, height: Option<f64>) -> Reading {
    let motors = &s.motor_state[..NUM_JOINTS];
    Reading {
        t,
        tick: s.tick,
        quaternion: s.imu_state.quaternion.map(f64::from),
        trunk_height: height,
        dq: rates(s),
        temperature: core::array::from_fn(|j| motors[j].temperature),
        motor_error: core::array::from_fn(|j| motors[j].reserve[0]),
        motor_lost: core::array::from_fn(|j| motors[j].lost),
        battery_percent: s.bms_state.soc,
        remote_stop: Remote::decode(&s.wireless_remote).stop(),
    }
}

/// The mission's start state `start` (standing at the home pose) for a robot whose joints read `q`: its
/// CoM lowered by the home stand height less the height these legs hold a level base at.
fn start_at(start: &[f64; 12], desc: &RobotDescription, q: &[f64; NUM_JOINTS]) -> [f64; 12] {
    let legs = core::array::from_fn(|l| core::array::from_fn(|j| q[3 * l + j]));
    let mut x = *start;
    x[2] -= desc.home_stand_height() - desc.stand_height(&legs);
    x
}

fn joints(s: &LowState) -> [f64; NUM_JOINTS] {
    core::array::from_fn(|j| f64::from(s.motor_state[j].q))
}

fn rates(s: &LowState) -> [f64; NUM_JOINTS] {
    core::array::from_fn(|j| f64::from(s.motor_state[j].dq))
}

#[cfg(test)]
mod tests {
    use super::{reading, readings_finite, sample_interval, start_at, Impulse};
    use tandem_core::math::vec3::V3;
    use tandem_core::robot::RobotDescription;
    use tandem_core::wire::go2::{LowState, Remote};

    #[test]
    fn the_health_readings_are_the_states_fields() {
        let mut s = LowState {
            tick: 1234,
            ..LowState::default()
        };
        s.bms_state.soc = 57;
        s.motor_state[3].temperature = 61;
        s.motor_state[4].reserve[0] = 0x20;
        s.motor_state[5].lost = 9;
        s.motor_state[6].dq = 2.5;
        s.wireless_remote[2..4].copy_from_slice(&Remote::STOP.to_le_bytes());
        let r = reading(&s, 1.5, Some(0.28));
        assert_eq!(
            (r.t, r.tick, r.trunk_height, r.battery_percent),
            (1.5, 1234, Some(0.28), 57)
        );
        assert_eq!(
            (r.temperature[3], r.motor_error[4], r.motor_lost[5], r.dq[6]),
            (61, 0x20, 9, 2.5)
        );
        assert!(r.remote_stop);
    }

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

    /// Two readings of a stretch give the mean force between them, whatever the steps in between; a
    /// reading of another stretch (the force was unknown in between) or of no time later gives none.
    #[test]
    fn an_impulse_gives_the_mean_force_between_two_readings() {
        let force = |k: f64| core::array::from_fn(|l| V3::new(k, -2.0 * k, 10.0 * k + l as f64));
        let first = Impulse::add(None, 1.0, &force(1.0), 0.002);
        let steps = [(force(2.0), 0.002), (force(3.0), 0.004), (force(5.0), 0.001)];
        let later = steps
            .iter()
            .fold(first, |i, (f, dt)| Impulse::add(Some(i), 9.0, f, *dt));
        let (mean, dt) = later.mean_since(&first).unwrap();
        assert!((dt - 0.007).abs() < 1e-15, "{dt}");
        for l in 0..4 {
            let want = steps.iter().map(|(f, dt)| f[l] * *dt).sum::<V3<f64>>() / 0.007;
            assert!(
                (mean[l] - want).norm() < 1e-9,
                "foot {l}: {} against {want}",
                mean[l]
            );
        }
        assert_eq!(later.since, first.since);
        assert_eq!(later.mean_since(&later), None);
        let restarted = Impulse::add(None, 2.0, &force(2.0), 0.010);
        assert_eq!(restarted.mean_since(&first), None);
    }

    #[test]
    fn a_robot_lying_starts_at_its_legs_height() {
        let d = RobotDescription::go2();
        let start = [1.0, 2.0, 0.33, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let home: [f64; 12] = core::array::from_fn(|m| d.home.q[m / 3][m % 3]);
        assert_eq!(start_at(&start, &d, &home), start);
        let folded: [f64; 12] = core::array::from_fn(|m| [0.0, 1.36, -2.65][m % 3]);
        let x = start_at(&start, &d, &folded);
        let drop = d.home_stand_height() - d.stand_height(&[[0.0, 1.36, -2.65]; 4]);
        assert!(drop > 0.15, "the folded legs lower the base {drop} m");
        assert!((x[2] - (0.33 - drop)).abs() < 1e-12);
        assert_eq!((x[0], x[1], x[5]), (1.0, 2.0, 0.5));
    }
}
