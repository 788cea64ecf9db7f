//! Telemetry: the control loops hand plain `Copy` records to a bounded channel without blocking (a full
//! channel drops the record and counts it), and a writer thread turns them into an MCAP file for Foxglove
//! (`run.mcap`: `/tandem/wbc/robotN` every WBC tick, `/tandem/nmpc` every NMPC tick, `/tandem/event` for
//! release, phases, stalls and faults, `/tandem/summary` at the end) and `summary.json`.
//!
//! Every record carries the loop's own time `t` (s, its tick clock) and `mono_ns`, the host's
//! `CLOCK_MONOTONIC`, which lines up with the simulator bridge's log.

use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use tandem_core::control::command_check::CommandDefect;
use tandem_core::control::payload::PayloadEstimate;
use tandem_core::control::safety::Fault;
use tandem_core::model::problem::HORIZON;
use tandem_core::model::team::{BODIES, NX, ROBOTS};

use crate::pose::PoseCounts;
use tandem_mission::mcap::McapWriter;

/// Where a robot's loop is in its start sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for the first state.
    Connecting,
    /// Interpolating to the home pose.
    StandUp,
    /// Standing under the WBC, waiting for the NMPC.
    Settle,
    /// Following the NMPC's plans.
    Follow,
    /// Damping after a fault or stop.
    Damping,
}

/// One WBC tick of one robot.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct WbcRecord {
    pub robot: usize,
    pub tick: u64,
    pub t: f64,
    pub mono_ns: u64,
    pub late_ms: f64,
    /// The tick started more than a period late.
    pub missed: bool,
    pub phase: Phase,
    /// Ticks since the last state arrived.
    pub state_age_ticks: u64,
    /// States taken this tick.
    pub states: usize,
    /// The robot's own clock (`tick`, ms) in the newest state taken; none before the first. What the
    /// health monitor's frozen-clock check watches.
    pub robot_tick: Option<u32>,
    /// The SRB estimate (p, θ, ṗ, ω).
    pub estimate: [f64; 12],
    /// The standard deviation of its horizontal position (m) and the heading offset the pose source
    /// found on the IMU's yaw (rad).
    pub position_std_m: f64,
    pub heading_offset_rad: f64,
    /// The pose source's counts (none without one), and whether it is lost now.
    pub pose: Option<PoseCounts>,
    pub pose_lost: bool,
    /// Measured joint angles (motor index order).
    pub q: [f64; 12],
    /// Commanded feed-forward torques and gains.
    pub tau_ff: [f64; 12],
    pub kp: [f64; 12],
    pub kd: [f64; 12],
    /// WBC QP iterations (0 outside the WBC phases).
    pub qp_iterations: usize,
    pub damping: bool,
    /// Following: the age of the newest plan (ms, from the measurement it was solved from).
    pub plan_age_ms: Option<f64>,
    /// Command writes that failed so far.
    pub write_errors: u64,
}

/// One NMPC tick.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct NmpcRecord {
    pub tick: u64,
    pub t: f64,
    pub mono_ns: u64,
    pub late_ms: f64,
    /// The tick started more than a period late.
    pub missed: bool,
    #[serde(with = "serde_big_array")]
    pub x: [f64; NX],
    /// The plan: CoM positions of the bodies at every stage `0..=N`.
    pub plan_p: [[[f64; 3]; BODIES]; HORIZON + 1],
    pub solve_ms: f64,
    /// The barrier distance the NMPC's rows kept this tick (m): the scenario's, the fixed margins and
    /// `k σ`.
    pub barrier_distance_m: f64,
    /// Each robot's position standard deviation (m).
    pub position_std_m: [f64; ROBOTS],
    /// The team holds (stands) where it is.
    pub holding: bool,
    pub iterations: usize,
    pub status: &'static str,
    /// Smallest `h` (against `d_thr`) over the bodies' estimates and obstacles, per body.
    pub min_h: [f64; BODIES],
    /// With `[controller] estimate_payload`: the payload estimate the NMPC planned with this tick.
    pub payload_estimate: Option<PayloadEstimate>,
}

/// What happened, once.
#[derive(Clone, Copy, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    ReleaseMode {
        code: i32,
    },
    FirstState,
    Phase {
        phase: Phase,
    },
    Fault {
        fault: FaultInfo,
    },
    Stall {
        late_ms: f64,
    },
    Stop {
        reason: &'static str,
    },
    /// A following robot's newest plan became too old to follow (`hold`), too old to stand on (`damp`),
    /// or fresh again (`follow`); `age` in s.
    PlanUse {
        plan: &'static str,
        age: f64,
    },
    /// A thread of the runtime died (`what`: `panic`, `error`, `returned`) or stalled past the limit
    /// (`stall`, `value` its silence in s); the supervisor damps the team.
    Thread {
        thread: &'static str,
        what: &'static str,
        value: f64,
    },
    /// The team stopped walking and stands: at the goal (`value` its progress along the line, m) or
    /// because a position estimate grew too uncertain (`value` its standard deviation, m).
    Hold {
        reason: &'static str,
        value: f64,
    },
    /// A robot's pose source went silent for longer than its timeout (`age` s since its last sample),
    /// or came back.
    PoseLost {
        age: f64,
    },
    PoseRegained,
    /// A pose fix was taken whole after a run of outliers (the correction's length, m).
    Relocalized {
        jump_m: f64,
    },
}

/// [`Fault`] for the log.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FaultInfo {
    pub what: &'static str,
    /// The age (s), joint angle (rad), `h` (m), commanded value (rad, gain, N m) or count that tripped it.
    pub value: f64,
    pub joint: Option<usize>,
}

impl From<Fault> for FaultInfo {
    fn from(f: Fault) -> Self {
        let (what, value, joint) = match f {
            Fault::Stale { age } => ("stale_state", age, None),
            Fault::Crc => ("crc_mismatch", f64::NAN, None),
            Fault::NonFinite => ("non_finite", f64::NAN, None),
            Fault::JointLimit { joint, q } => ("joint_limit", q, Some(joint)),
            Fault::Barrier { h } => ("barrier_breach", h, None),
            Fault::Stop => ("stop", f64::NAN, None),
            Fault::PlanStale { age } => ("plan_stale", age, None),
            Fault::Command { joint, defect } => match defect {
                CommandDefect::NonFinite => ("command_non_finite", f64::NAN, Some(joint)),
                CommandDefect::Position { q_des } => ("command_position", q_des, Some(joint)),
                CommandDefect::Gain { gain } => ("command_gain", gain, Some(joint)),
                CommandDefect::Torque { tau } => ("command_torque", tau, Some(joint)),
            },
            Fault::WriteErrors { count } => ("write_errors", f64::from(count), None),
            Fault::SolveFailures { count } => ("solve_failures", f64::from(count), None),
            Fault::Estimator => ("estimator", f64::NAN, None),
            Fault::Wbc => ("wbc", f64::NAN, None),
            Fault::WbcFailures { count } => ("wbc_failures", f64::from(count), None),
            Fault::RemoteStop => ("remote_stop", f64::NAN, None),
            Fault::FrozenTick { age } => ("frozen_tick", age, None),
            Fault::Tilt { angle } => ("tilt", angle, None),
            Fault::TrunkLow { height } => ("trunk_low", height, None),
            Fault::JointSpeed { joint, dq } => ("joint_speed", dq, Some(joint)),
            Fault::MotorTemperature { joint, celsius } => {
                ("motor_temperature", f64::from(celsius), Some(joint))
            }
            Fault::MotorError { joint, bits } => ("motor_error", f64::from(bits), Some(joint)),
            Fault::MotorLost { joint, count } => ("motor_lost", f64::from(count), Some(joint)),
            Fault::Battery { percent } => ("battery", f64::from(percent), None),
        };
        FaultInfo { what, value, joint }
    }
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct Event {
    /// The robot it is about, 1-based; none for the team.
    pub robot: Option<usize>,
    pub t: f64,
    pub mono_ns: u64,
    #[serde(flatten)]
    pub kind: EventKind,
}

/// Records travel by value through the channel's preallocated slots; boxing the large one would allocate
/// on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum Record {
    Wbc(WbcRecord),
    Nmpc(NmpcRecord),
    Event(Event),
}

/// Big arrays for serde (serde derives up to 32 elements).
mod serde_big_array {
    use serde::Serializer;
    pub fn serialize<S: Serializer, const N: usize>(a: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(a.iter())
    }
}

/// The loops' end of the channel.
#[derive(Clone)]
pub struct Sink {
    tx: SyncSender<Record>,
    dropped: Arc<AtomicU64>,
}

impl Sink {
    /// Hands `r` over without blocking; a full channel drops it (counted in the summary).
    pub fn send(&self, r: Record) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(r) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn event(&self, robot: Option<usize>, t: f64, kind: EventKind) {
        self.send(Record::Event(Event {
            robot: robot.map(|i| i + 1),
            t,
            mono_ns: tandem_dds::monotonic_ns(),
            kind,
        }));
    }
}

/// Per-robot totals of a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RobotSummary {
    pub wbc_ticks: u64,
    pub states: u64,
    pub deadline_misses: u64,
    pub stalls: u64,
    pub longest_stall_ms: f64,
    /// The first fault and when (the loop's time).
    pub fault: Option<String>,
    pub fault_t: Option<f64>,
    pub damping_from_t: Option<f64>,
    pub largest_tau_ff: f64,
    /// The largest and the last standard deviation of the position estimate (m).
    pub max_position_std_m: f64,
    pub final_position_std_m: f64,
    /// The pose source's counts at the end, how often it was lost, how often it relocalized the estimate.
    pub pose: Option<PoseCounts>,
    pub pose_lost: u64,
    pub relocalizations: u64,
    /// Times the robot held a stance because its newest plan was too old to follow.
    pub plan_holds: u64,
    pub longest_plan_age_ms: f64,
    pub write_errors: u64,
}

/// `summary.json` of a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    pub robots: [RobotSummary; ROBOTS],
    pub nmpc_ticks: u64,
    pub nmpc_deadline_misses: u64,
    pub nmpc_stalls: u64,
    pub solve_ms_median: Option<f64>,
    pub solve_ms_p99: Option<f64>,
    pub solve_ms_max: Option<f64>,
    pub status_counts: BTreeMap<&'static str, u64>,
    pub min_h_estimated_m: Option<f64>,
    /// When the team started to hold (the NMPC's time, s) and why (`goal`, `position_uncertainty`).
    pub hold_t: Option<f64>,
    pub hold_reason: Option<&'static str>,
    /// The largest barrier distance the NMPC kept (m): the scenario's and the margins.
    pub max_barrier_distance_m: Option<f64>,
    pub stop: Option<&'static str>,
    /// The first fault that is the team's, not one robot's (the NMPC's failures), or a thread's death or
    /// stall (`thread: what`).
    pub team_fault: Option<String>,
    pub release_mode: Vec<i32>,
    pub records_dropped: u64,
    /// With `[controller] estimate_payload`: the estimate of the NMPC's last tick, what the run ended
    /// believing the payload to be; none without the estimate (or without a tick).
    pub payload_estimate: Option<PayloadEstimate>,
}

/// The writer's end: call [`Writer::run`] on its own thread.
pub struct Writer {
    rx: Receiver<Record>,
    dropped: Arc<AtomicU64>,
}

/// A channel for `capacity` records.
pub fn channel(capacity: usize) -> (Sink, Writer) {
    let (tx, rx) = std::sync::mpsc::sync_channel(capacity);
    let dropped = Arc::new(AtomicU64::new(0));
    (
        Sink {
            tx,
            dropped: dropped.clone(),
        },
        Writer { rx, dropped },
    )
}

impl Writer {
    /// Writes `dir/run.mcap` until every sink is gone, then `dir/summary.json`; returns the summary.
    /// `header` goes on `/tandem/config` first.
    pub fn run(self, dir: &Path, header: &serde_json::Value) -> Result<Summary> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("run.mcap");
        let file = std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = McapWriter::new(std::io::BufWriter::new(file))?;
        let object = r#"{"type": "object"}"#;
        let config = w.channel("/tandem/config", "tandem.RuntimeConfig", object)?;
        let wbc = [
            w.channel("/tandem/wbc/robot1", "tandem.WbcRecord", object)?,
            w.channel("/tandem/wbc/robot2", "tandem.WbcRecord", object)?,
        ];
        let nmpc = w.channel("/tandem/nmpc", "tandem.NmpcRecord", object)?;
        let event = w.channel("/tandem/event", "tandem.Event", object)?;
        let summary_ch = w.channel("/tandem/summary", "tandem.RuntimeSummary", object)?;
        let start = tandem_dds::monotonic_ns();
        let at = |mono: u64| mono.saturating_sub(start);
        w.message(config, 0, &serde_json::to_vec(header)?)?;

        let mut s = Summary::default();
        let mut solve = Vec::new();
        let mut last_ns = 0;
        for r in self.rx.iter() {
            match r {
                Record::Wbc(rec) => {
                    let rs = &mut s.robots[rec.robot];
                    rs.wbc_ticks += 1;
                    rs.states += rec.states as u64;
                    rs.deadline_misses += u64::from(rec.missed);
                    rs.largest_tau_ff = rec.tau_ff.iter().fold(rs.largest_tau_ff, |m, t| m.max(t.abs()));
                    rs.max_position_std_m = rs.max_position_std_m.max(rec.position_std_m);
                    rs.final_position_std_m = rec.position_std_m;
                    rs.pose = rec.pose;
                    rs.write_errors = rec.write_errors;
                    if let Some(age) = rec.plan_age_ms {
                        rs.longest_plan_age_ms = rs.longest_plan_age_ms.max(age);
                    }
                    if rec.damping && rs.damping_from_t.is_none() {
                        rs.damping_from_t = Some(rec.t);
                    }
                    last_ns = at(rec.mono_ns);
                    w.message(wbc[rec.robot], last_ns, &serde_json::to_vec(&rec)?)?;
                }
                Record::Nmpc(rec) => {
                    s.nmpc_ticks += 1;
                    s.nmpc_deadline_misses += u64::from(rec.missed);
                    solve.push(rec.solve_ms);
                    s.max_barrier_distance_m = Some(
                        s.max_barrier_distance_m
                            .map_or(rec.barrier_distance_m, |m: f64| m.max(rec.barrier_distance_m)),
                    );
                    *s.status_counts.entry(rec.status).or_insert(0) += 1;
                    let h = rec.min_h.iter().copied().fold(f64::INFINITY, f64::min);
                    if h.is_finite() {
                        s.min_h_estimated_m = Some(s.min_h_estimated_m.map_or(h, |m: f64| m.min(h)));
                    }
                    s.payload_estimate = rec.payload_estimate;
                    last_ns = at(rec.mono_ns);
                    w.message(nmpc, last_ns, &serde_json::to_vec(&rec)?)?;
                }
                Record::Event(e) => {
                    match e.kind {
                        EventKind::Fault { fault } => match e.robot {
                            Some(i) => {
                                let rs = &mut s.robots[i - 1];
                                if rs.fault.is_none() {
                                    rs.fault = Some(fault.what.to_string());
                                    rs.fault_t = Some(e.t);
                                }
                            }
                            None => {
                                s.team_fault.get_or_insert_with(|| fault.what.to_string());
                            }
                        },
                        EventKind::Thread { thread, what, .. } => {
                            s.team_fault.get_or_insert_with(|| format!("{thread}: {what}"));
                        }
                        EventKind::PlanUse { plan, .. } => {
                            if let (Some(i), "hold") = (e.robot, plan) {
                                s.robots[i - 1].plan_holds += 1;
                            }
                        }
                        EventKind::Stall { late_ms } => match e.robot {
                            Some(i) => {
                                let rs = &mut s.robots[i - 1];
                                rs.stalls += 1;
                                rs.longest_stall_ms = rs.longest_stall_ms.max(late_ms);
                            }
                            None => s.nmpc_stalls += 1,
                        },
                        EventKind::Stop { reason } => {
                            s.stop.get_or_insert(reason);
                        }
                        EventKind::ReleaseMode { code } => s.release_mode.push(code),
                        EventKind::Hold { reason, .. } => {
                            if s.hold_t.is_none() {
                                (s.hold_t, s.hold_reason) = (Some(e.t), Some(reason));
                            }
                        }
                        EventKind::PoseLost { .. } => {
                            if let Some(i) = e.robot {
                                s.robots[i - 1].pose_lost += 1;
                            }
                        }
                        EventKind::Relocalized { .. } => {
                            if let Some(i) = e.robot {
                                s.robots[i - 1].relocalizations += 1;
                            }
                        }
                        EventKind::FirstState | EventKind::Phase { .. } | EventKind::PoseRegained => {}
                    }
                    last_ns = at(e.mono_ns);
                    w.message(event, last_ns, &serde_json::to_vec(&e)?)?;
                }
            }
        }
        solve.sort_by(f64::total_cmp);
        let pick =
            |q: f64| (!solve.is_empty()).then(|| solve[((solve.len() - 1) as f64 * q).round() as usize]);
        s.solve_ms_median = pick(0.5);
        s.solve_ms_p99 = pick(0.99);
        s.solve_ms_max = pick(1.0);
        s.records_dropped = self.dropped.load(Ordering::Relaxed);
        w.message(summary_ch, last_ns, &serde_json::to_vec(&s)?)?;
        w.finish()?;
        let summary = dir.join("summary.json");
        std::fs::write(&summary, serde_json::to_string_pretty(&s)? + "\n")
            .with_context(|| format!("writing {}", summary.display()))?;
        Ok(s)
    }
}
