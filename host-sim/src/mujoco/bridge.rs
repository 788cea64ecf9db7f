//! `tandem-sim bridge`: the MuJoCo simulation of a scenario seen as two real Go2s over DDS, so that the
//! controller runtime runs against it exactly as against the robots. Each robot is a [`RobotLink`] on its
//! own DDS domain over loopback (as Unitree's simulator bridge uses domain 1 on `lo`): it reads `rt/lowcmd`
//! and publishes `rt/lowstate` at 500 Hz while MuJoCo steps at 1 kHz in wall-clock real time.
//!
//! # What a robot does
//!
//! - **Its start** (`--start`): `lying` (the default) is a Go2 after its operator's StandDown and
//!   ReleaseMode — on the floor, legs folded at [`LYING_Q`], the calves near their limit, the payload
//!   lowered with the trunks — from where the runtime must stand it up; `standing` is the sport mode's
//!   stand at the home pose.
//! - **Sport mode** until [`Bridge::release`]: the bridge holds the robot in its start posture with a
//!   joint PD ([`HOLD_KP`], [`HOLD_KD`]), its stand-in for the Go2's built-in controller, and ignores (but
//!   counts) low-level commands. Each robot serves the `motion_switcher` RPC on its domain
//!   ([`MotionSwitcherServer`]): CheckMode reports the mode, ReleaseMode releases the robot (logged as
//!   `rpc` and `release` events); `--released` releases both robots at the start.
//! - **Released**: every MuJoCo step applies the robot's latest valid `LowCmd` per motor with the motor
//!   drivers' law (see [`motor_torque`]), clipped to the description's torque limits. Until a released
//!   robot's first valid command arrives there is nothing to apply and the hold stays on, so a robot
//!   released before its controller speaks keeps its posture instead of collapsing (a real Go2 released
//!   while standing would drop: its controller is expected to command right after releasing). The latest command stays
//!   applied until the next one, however old.
//! - A command with a bad CRC or a non-finite motor field is ignored and counted as bad.
//! - **Faults** (`--fault KIND@T`, repeatable, into `--fault-robot`'s states from simulated time `T`): see
//!   [`StateFault`]. Each is logged as a `fault` event at the state it first strikes, its `mono_ns` taken
//!   before that state is written.
//! - **LiDAR odometry**: each robot publishes its trunk's pose as `nav_msgs/Odometry` on
//!   `rt/utlidar/robot_odom` (the Go2's topic, on the robot's domain), with the rate, latency, noise and
//!   drift of [`super::lio`] (`--pose-rate`, `--pose-latency-ms`), from MuJoCo's truth, the noise seeded
//!   from the scenario's seed. `--pose-fault drop_at:T` stops the fault robot's odometry from simulated
//!   time `T` on (the LiDAR or its odometry died; `rt/lowstate` goes on).
//! - **Pushes**: the scenario's, at its times plus `--push-offset` (a runtime walks only after its start
//!   sequence), as forces at the bodies' CoMs as in `run --plant mujoco`; each logged as it begins.
//!
//! # Clocks
//!
//! `LowState::tick` is the simulated time in ms, the robot's own clock. An odometry message's header
//! stamp is the host's `CLOCK_MONOTONIC` ([`monotonic_ns`]) at the step the pose was taken: the runtime
//! reads the same clock when a `LowState` arrives, so it can place the pose among the states it received
//! (the `LowState` of that step left within the same step, under a millisecond earlier or later) whatever
//! the stalls did to simulated time. A real Go2 stamps with its own clock instead, and its offset to the
//! host's must be estimated there. The log's `pose` lines carry both: `taken_t` and `tick` (simulated)
//! and `stamp_ns` (monotonic).
//!
//! # What a `LowState` holds
//!
//! `head`, `level_flag` (low level), `tick` = simulated time in ms, the 12 motors' `q`, `dq`, `tau_est`
//! (the torque applied in the last step, after clipping) and `temperature` (a steady
//! [`MOTOR_TEMPERATURE_C`]: no thermal model), the battery's `soc` (100 %: no battery model), the remote's
//! bytes (nothing pressed), the IMU (trunk frame: quaternion `w, x, y, z`
//! trunk → world, gyroscope = angular velocity in trunk axes, `rpy` = ZYX roll, pitch, yaw, accelerometer =
//! specific force `Rᵀ (a − g)`, +9.81 m/s² up at rest, where `a` is the finite difference of the trunk
//! frame origin's world velocity over the 2 ms since the previous publication — MuJoCo's integrated
//! acceleration over that period, no lever arm to the real IMU's mounting point), `foot_force` = normal
//! ground force per foot (FR, FL, RR, RL) in **newtons**, rounded (the real Go2 reports uncalibrated sensor
//! counts there; consumers should use it as contact/no contact only), then the CRC.
//!
//! # Pacing
//!
//! The bridge steps to its own `Instant` clock: ahead, it sleeps; behind by up to [`STALL_THRESHOLD`], it
//! steps without sleeping to catch up; further behind (the machine froze the process), it counts and logs a
//! stall and carries on from now, without replaying the lost time.
//!
//! # Outputs (`--out DIR`), written as they go
//!
//! `bridge.jsonl`, one object per line, `robot` numbered 1 and 2, `t` simulated seconds, `mono_ns`
//! [`monotonic_ns`]: `header` (scenario, domains, obstacles, d_thr, start, goal, released, duration,
//! timestep, publication period), `release`, `matched` (readers of a robot's `rt/lowstate` changed),
//! `command` (every `LowCmd` received: `crc_ok`, `finite`, `applied`, `damping` = all 12 motors kp 0,
//! kd > 0, tau 0, `tau_max` = the largest |tau| of the 12), `receive_error`, `fault`, `stall`, `push` (body,
//! force, duration), `state` every
//! 10 ms (payload xy, trunk heights, min h over bodies and obstacles), `pose` (every odometry message due:
//! `t` of publication, `taken_t`, `tick` = `taken_t` in ms, `stamp_ns`, `published` — false once dropped
//! by `--pose-fault` —, `truth` and `measured` position and orientation w x y z, the white noise
//! `noise_position` and `noise_rotation`, the frame's `drift_position` and `drift_yaw`), `end`. Flushed every simulated second
//! and at every rare event. At the end `summary.json`: [`BridgeSummary`].

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use tandem_core::math::rotation::{from_quaternion, zyx_angles};
use tandem_core::math::vec3::{self, V3};
use tandem_core::model::barrier::{min_h_body, CbfParams};
use tandem_core::model::team::{state_offset, BODIES, NX, PAYLOAD, ROBOTS};
use tandem_core::robot::{LEGS, NUM_JOINTS};
use tandem_core::wire::go2::{
    LowCmd, LowState, MotorCmd, Remote, HEAD, LEVEL_LOW, MODE_SERVO, POS_STOP_F, VEL_STOP_F,
};
use tandem_core::wire::pose::Odometry;
use tandem_dds::pose::{PoseWriter, ROBOT_ODOM_TOPIC};
use tandem_dds::rpc::MotionSwitcherServer;
use tandem_dds::{monotonic_ns, participant, DomainParticipant, RobotLink};

use super::lio::{Lio, LioParams, LioSample};

use super::plant::scene;
use super::sim::TeamSim;
use tandem_mission::scenario::{pushes_at, Push, Scenario};
use tandem_mission::setup::Setup;

/// Joint stiffness of the sport-mode stand-in (N m/rad): Unitree's stand examples' gain. A bare PD sags
/// under the robot's and the payload's weight (the calves by about 0.1 rad); the real controller would not.
pub const HOLD_KP: f64 = 60.0;
/// Joint damping of the sport-mode stand-in (N m s/rad).
pub const HOLD_KD: f64 = 5.0;
/// `LowState` period (s): 500 Hz, as Unitree's robots publish.
pub const PUBLISH_PERIOD_S: f64 = 0.002;
/// Period of the `state` lines of the log (s).
pub const LOG_PERIOD_S: f64 = 0.01;
/// Falling behind the wall clock by more than this is a stall, not a delay to catch up on.
pub const STALL_THRESHOLD: Duration = Duration::from_millis(20);
/// A lying Go2's joint angles (hip, thigh, calf), every leg: the folded pose Unitree's low-level stand
/// example starts from and returns to (rad; its calf 0.07 rad off the −2.72 rad limit).
pub const LYING_Q: [f64; 3] = [0.0, 1.36, -2.65];
/// Every motor's temperature while nothing is wrong (°C).
pub const MOTOR_TEMPERATURE_C: u8 = 40;
/// What the faults of [`StateFault`] report: a tilt of the IMU (rad, about the trunk's x axis; the
/// runtime faults past 0.7), a motor's temperature (°C; past 85), its error word, the battery (%; below
/// 10).
pub const FAULT_TILT_RAD: f64 = 0.9;
pub const FAULT_TEMPERATURE_C: u8 = 95;
pub const FAULT_MOTOR_ERROR: u32 = 0x1;
pub const FAULT_BATTERY_PERCENT: u8 = 5;

/// Where the robots are at the start (`--start`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// On the floor with folded legs ([`LYING_Q`]), as after StandDown and ReleaseMode.
    Lying,
    /// Standing at the home pose, as in sport mode.
    Standing,
}

impl std::str::FromStr for Start {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lying" => Ok(Start::Lying),
            "standing" => Ok(Start::Standing),
            _ => Err(format!("--start: expected `lying` or `standing`, got `{s}`")),
        }
    }
}

/// A fault of a robot's `LowState` stream (`--fault KIND@T`). The first two strike one state; the others
/// last from `T` to the end, as the condition would on a robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateFault {
    /// `corrupt_crc`: one state with a wrong CRC.
    CorruptCrc,
    /// `nan`: one state with a NaN in motor 0's `q` (and a CRC over it).
    Nan,
    /// `frozen_tick`: `tick` stops at its value at `T` (the readings go on; the CRC is right): a sensor
    /// stream whose clock froze, or one replayed.
    FrozenTick,
    /// `tilt`: the IMU's orientation (`quaternion`, `rpy`) reads [`FAULT_TILT_RAD`] rolled: a tilted or
    /// loosened IMU, or a fall as the IMU sees it.
    Tilt,
    /// `hot_motor`: motor 0 reports [`FAULT_TEMPERATURE_C`].
    HotMotor,
    /// `motor_error`: motor 0's error word (its first reserved word) reads [`FAULT_MOTOR_ERROR`].
    MotorError,
    /// `motor_lost`: motor 0's lost-packet counter rises by one every state (500 a second; the runtime
    /// faults past 50 in a second).
    MotorLost,
    /// `battery_low`: the battery reports [`FAULT_BATTERY_PERCENT`].
    BatteryLow,
    /// `remote_stop`: the remote's stop combination (L2 + B, [`Remote::STOP`]) is held.
    RemoteStop,
}

impl StateFault {
    /// Every kind, by its name on the command line and in the log.
    pub const ALL: [(StateFault, &'static str); 9] = [
        (StateFault::CorruptCrc, "corrupt_crc"),
        (StateFault::Nan, "nan"),
        (StateFault::FrozenTick, "frozen_tick"),
        (StateFault::Tilt, "tilt"),
        (StateFault::HotMotor, "hot_motor"),
        (StateFault::MotorError, "motor_error"),
        (StateFault::MotorLost, "motor_lost"),
        (StateFault::BatteryLow, "battery_low"),
        (StateFault::RemoteStop, "remote_stop"),
    ];

    pub fn name(self) -> &'static str {
        StateFault::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("", |(_, name)| name)
    }

    /// It strikes one state only.
    fn once(self) -> bool {
        matches!(self, StateFault::CorruptCrc | StateFault::Nan)
    }

    /// `KIND@T`: a kind of [`StateFault::ALL`] from simulated time `T` (s).
    pub fn parse(s: &str) -> Result<(StateFault, f64), String> {
        let kinds = || StateFault::ALL.map(|(_, n)| n).join(", ");
        let (kind, at) = s
            .split_once('@')
            .ok_or_else(|| format!("--fault: expected KIND@T (T in s), got `{s}`; kinds: {}", kinds()))?;
        let kind = StateFault::ALL
            .iter()
            .find(|(_, n)| *n == kind)
            .map(|(k, _)| *k)
            .ok_or_else(|| format!("--fault: no fault `{kind}`; kinds: {}", kinds()))?;
        // Its range is `Bridge::new`'s to check, as for options made in code.
        at.parse::<f64>()
            .map(|t| (kind, t))
            .map_err(|_| format!("--fault {}: T must be a time in s, got `{at}`", kind.name()))
    }

    /// Puts the fault into state `st`'s fields (`corrupt_crc` has none: it is the CRC); `since` is the tick
    /// of the first state it struck (where the clock froze), `strikes` the states it struck before this
    /// one. The CRC is the caller's.
    fn strike(self, st: &mut LowState, since: u32, strikes: u32) {
        match self {
            StateFault::CorruptCrc => {}
            StateFault::Nan => st.motor_state[0].q = f32::NAN,
            StateFault::FrozenTick => st.tick = since,
            StateFault::MotorLost => st.motor_state[0].lost = strikes + 1,
            StateFault::Tilt => {
                let imu = &mut st.imu_state;
                let q = imu.quaternion.map(f64::from);
                let (s, c) = (0.5 * FAULT_TILT_RAD).sin_cos();
                // q ⊗ (c, s, 0, 0): the trunk frame rolled about its own x axis.
                let tilted = [
                    q[0] * c - q[1] * s,
                    q[1] * c + q[0] * s,
                    q[2] * c + q[3] * s,
                    q[3] * c - q[2] * s,
                ];
                imu.quaternion = tilted.map(|v| v as f32);
                let [w, x, y, z] = tilted;
                let r = from_quaternion([x, y, z, w]);
                imu.rpy = zyx_angles(&r).map(|v| v as f32).into();
            }
            StateFault::HotMotor => st.motor_state[0].temperature = FAULT_TEMPERATURE_C,
            StateFault::MotorError => st.motor_state[0].reserve[0] = FAULT_MOTOR_ERROR,
            StateFault::BatteryLow => st.bms_state.soc = FAULT_BATTERY_PERCENT,
            StateFault::RemoteStop => {
                st.wireless_remote = Remote {
                    buttons: Remote::STOP,
                    ..Remote::default()
                }
                .encode();
            }
        }
    }
}

/// What `tandem-sim bridge` is asked to do.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    /// DDS domain of robot 1 and of robot 2.
    pub domains: [u16; ROBOTS],
    /// Simulated seconds; the scenario's duration if none.
    pub duration_s: Option<f64>,
    /// Output folder.
    pub out: PathBuf,
    /// Start with both robots released (low-level commands applied from the start).
    pub released: bool,
    /// Where the robots start.
    pub start: Start,
    /// The faults of the fault robot's states and the simulated times they begin at (s).
    pub faults: Vec<(StateFault, f64)>,
    /// The robot the faults are injected into, 0 or 1.
    pub fault_robot: usize,
    /// Both robots' LiDAR odometry.
    pub lio: LioParams,
    /// What goes wrong with the fault robot's odometry, if anything.
    pub pose_fault: Option<PoseFault>,
    /// The scenario's pushes come this much later than its times (s): the runtime walks only after its start
    /// sequence, where the simulator's closed loop walks from time 0.
    pub push_offset_s: f64,
    /// No progress or stall lines on stderr.
    pub quiet: bool,
}

/// A fault of a robot's LiDAR odometry (`--pose-fault`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseFault {
    /// `drop_at:T`: nothing is published from simulated time `T` (s) on.
    DropAt(f64),
}

impl std::str::FromStr for PoseFault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let at = s
            .strip_prefix("drop_at:")
            .ok_or_else(|| format!("--pose-fault: expected drop_at:T (T in s), got `{s}`"))?;
        match at.parse::<f64>() {
            Ok(t) if t.is_finite() && t >= 0.0 => Ok(PoseFault::DropAt(t)),
            _ => Err(format!(
                "--pose-fault drop_at: T must be a time ≥ 0 s, got `{at}`"
            )),
        }
    }
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndedBy {
    Duration,
    Signal,
}

/// One robot's part of [`BridgeSummary`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotSummary {
    pub domain: u16,
    /// Every `LowCmd` taken from the reader.
    pub commands_received: u64,
    /// Valid commands applied (received after the release).
    pub commands_applied: u64,
    /// Valid commands received before the release (sport mode).
    pub commands_ignored: u64,
    /// Commands with a bad CRC or a non-finite field, and samples the reader failed on.
    pub commands_bad: u64,
    /// Simulated time of the first command received (any), s.
    pub first_command_t: Option<f64>,
    /// Simulated time of the release, s.
    pub released_t: Option<f64>,
    pub states_published: u64,
    /// Odometry messages published, and those dropped by `--pose-fault`.
    pub poses_published: u64,
    pub poses_dropped: u64,
    /// Lowest trunk frame origin over the run, m.
    pub min_trunk_z_m: f64,
    /// Lowest trunk frame origin over the last simulated second, m.
    pub min_trunk_z_last_s_m: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeSummary {
    pub scenario: String,
    /// Simulated time, s.
    pub duration_s: f64,
    pub wall_s: f64,
    pub ended_by: EndedBy,
    pub robots: Vec<RobotSummary>,
    /// The earliest command of either robot, s.
    pub first_command_t: Option<f64>,
    /// Smallest `h` (as `run` measures it: MuJoCo's true body CoMs, the scenario's `d_thr`) over every
    /// step, body and obstacle; none without obstacles.
    pub min_h_m: Option<f64>,
    /// The same from the first command on.
    pub min_h_after_first_command_m: Option<f64>,
    pub payload_start_xy: [f64; 2],
    pub payload_end_xy: [f64; 2],
    /// Distance the payload covered along the start → goal direction, m.
    pub progress_m: f64,
    pub final_distance_to_goal_m: f64,
    pub stalls: Stalls,
}

/// Times the bridge fell more than [`STALL_THRESHOLD`] behind the wall clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stalls {
    pub count: u64,
    /// The largest lag, s.
    pub longest_s: f64,
}

#[derive(Clone, Copy, Debug)]
struct Fault {
    kind: StateFault,
    at: f64,
    robot: usize,
    /// The tick of the first state it struck, once it has, and how many it struck.
    struck: Option<u32>,
    strikes: u32,
}

/// One simulated robot's DDS end and bookkeeping.
struct Robot {
    link: RobotLink,
    /// The link's participant, kept alive (dropping it stops rustdds's discovery and event threads);
    /// dropped after `link` (field order).
    _participant: DomainParticipant,
    /// The robot's `motion_switcher` service: its ReleaseMode ends the sport mode.
    switcher: MotionSwitcherServer,
    /// Its LiDAR odometry: the model and the writer of `rt/utlidar/robot_odom`.
    lio: Lio,
    odom: PoseWriter<Odometry>,
    /// Simulated time from which its odometry is dropped.
    pose_drop_at: Option<f64>,
    released: bool,
    /// The latest valid command received since the release.
    cmd: Option<LowCmd>,
    /// Torques applied in the last step, SDK order.
    applied: [f64; NUM_JOINTS],
    /// Trunk velocity (world) and time at the last publication, for the accelerometer (at rest at t = 0:
    /// the first publication, at t = 0, reads no acceleration).
    v_pub: V3<f64>,
    t_pub: f64,
    matched: usize,
    /// Trunk heights of the last second, for [`RobotSummary::min_trunk_z_last_s_m`].
    recent_z: VecDeque<(f64, f64)>,
    summary: RobotSummary,
}

/// The running bridge: MuJoCo, the two robots' links and the logs.
pub struct Bridge {
    sim: TeamSim,
    robots: [Robot; ROBOTS],
    /// The sport mode's posture: the start's joint angles, SDK order.
    hold: [f64; NUM_JOINTS],
    limits: [f64; NUM_JOINTS],
    cbf: CbfParams,
    obstacles: Vec<[f64; 2]>,
    goal: [f64; 2],
    faults: Vec<Fault>,
    log: BufWriter<File>,
    out: PathBuf,
    quiet: bool,
    scenario: String,
    dt: f64,
    /// Steps taken; the simulated time is `step * dt`.
    step: u64,
    steps: u64,
    publish_every: u64,
    log_every: u64,
    second: u64,
    payload_start: [f64; 2],
    min_h: Option<f64>,
    min_h_after_command: Option<f64>,
    stalls: Stalls,
    /// The scenario's pushes, at its times plus `push_offset`.
    pushes: Vec<Push>,
    push_offset: f64,
}

impl Bridge {
    /// Builds the scenario's scene (robots standing at the home keyframe at the start pose), one DDS
    /// participant and link per robot, and the log with its header; releases both robots if asked.
    pub fn new(scenario: &Scenario, opts: &BridgeOptions) -> Result<Bridge> {
        let duration = opts.duration_s.unwrap_or(scenario.duration_s);
        ensure!(
            duration.is_finite() && duration > 0.0,
            "--duration must be a positive number of seconds, got {duration}"
        );
        ensure!(
            opts.push_offset_s.is_finite() && opts.push_offset_s >= 0.0,
            "--push-offset must be a number of seconds ≥ 0, got {}",
            opts.push_offset_s
        );
        // RTPS's port mapping (7400 + 250 × domain + …) leaves the u16 port range past domain 232.
        ensure!(
            opts.domains.iter().all(|&d| d <= 232),
            "--domains: DDS domains run 0 to 232, got {:?}",
            opts.domains
        );
        ensure!(
            opts.domains[0] != opts.domains[1],
            "--domains: the robots need two different domains, got {} twice",
            opts.domains[0]
        );
        ensure!(opts.fault_robot < ROBOTS, "--fault-robot must be 1 or 2");
        opts.lio.check().map_err(anyhow::Error::msg)?;
        let mut faults = Vec::new();
        for &(kind, at) in &opts.faults {
            ensure!(
                at.is_finite() && at >= 0.0,
                "--fault {}: T must be a time ≥ 0 s, got {at}",
                kind.name()
            );
            faults.push(Fault {
                kind,
                at,
                robot: opts.fault_robot,
                struck: None,
                strikes: 0,
            });
        }

        let setup = Setup::new(scenario)?;
        let params = scene(&setup).context("building the scenario's MuJoCo scene")?;
        let desc = params.robot;
        let mut sim = TeamSim::new(&params).map_err(|e| anyhow::anyhow!("MuJoCo scene: {e}"))?;
        let posture = match opts.start {
            Start::Lying => [LYING_Q; 4],
            Start::Standing => desc.home.q,
        };
        sim.set_leg_pose(&posture);
        let dt = sim.params().timestep;
        let every = |period: f64| ((period / dt).round() as u64).max(1);
        let mut hold = [0.0; NUM_JOINTS];
        let mut limits = [0.0; NUM_JOINTS];
        for leg in LEGS {
            for j in 0..3 {
                hold[leg.motor_index(j)] = posture[leg.index()][j];
                limits[leg.motor_index(j)] = desc.leg(leg).joints[j].torque_limit;
            }
        }
        let cbf = setup.safety();

        let robot = |i: usize| -> Result<Robot> {
            let domain = opts.domains[i];
            let p = participant(domain, std::net::Ipv4Addr::LOCALHOST)
                .with_context(|| format!("DDS participant of robot {} on domain {domain}", i + 1))?;
            let link = RobotLink::on(&p).with_context(|| format!("DDS link of robot {}", i + 1))?;
            let switcher = MotionSwitcherServer::on(&p)
                .with_context(|| format!("motion_switcher service of robot {}", i + 1))?;
            let odom = PoseWriter::on(&p, ROBOT_ODOM_TOPIC)
                .with_context(|| format!("odometry writer of robot {}", i + 1))?;
            let pose_drop_at = match opts.pose_fault {
                Some(PoseFault::DropAt(t)) if i == opts.fault_robot => Some(t),
                _ => None,
            };
            // A stream per robot from the scenario's seed (the constant only separates them).
            let seed = scenario.seed ^ (0x4C49_4F00 + i as u64);
            Ok(Robot {
                link,
                _participant: p,
                switcher,
                lio: Lio::new(opts.lio, seed),
                odom,
                pose_drop_at,
                released: false,
                cmd: None,
                applied: [0.0; NUM_JOINTS],
                v_pub: V3::zeros(),
                t_pub: 0.0,
                matched: 0,
                recent_z: VecDeque::new(),
                summary: RobotSummary {
                    domain,
                    commands_received: 0,
                    commands_applied: 0,
                    commands_ignored: 0,
                    commands_bad: 0,
                    first_command_t: None,
                    released_t: None,
                    states_published: 0,
                    poses_published: 0,
                    poses_dropped: 0,
                    min_trunk_z_m: f64::INFINITY,
                    min_trunk_z_last_s_m: f64::INFINITY,
                },
            })
        };
        let robots = [robot(0)?, robot(1)?];

        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("cannot create {}", opts.out.display()))?;
        let path = opts.out.join("bridge.jsonl");
        let log =
            BufWriter::new(File::create(&path).with_context(|| format!("cannot create {}", path.display()))?);
        let x = sim.team_srb_state();
        let mut bridge = Bridge {
            sim,
            robots,
            hold,
            limits,
            cbf,
            obstacles: scenario.obstacles.iter().map(|o| o.xy).collect(),
            goal: scenario.goal.payload_xy,
            faults,
            log,
            out: opts.out.clone(),
            quiet: opts.quiet,
            scenario: scenario.name.clone(),
            dt,
            step: 0,
            steps: ((duration / dt).round() as u64).max(1),
            publish_every: every(PUBLISH_PERIOD_S),
            log_every: every(LOG_PERIOD_S),
            second: every(1.0),
            payload_start: payload_xy(&x),
            min_h: None,
            min_h_after_command: None,
            stalls: Stalls::default(),
            pushes: scenario.pushes.clone(),
            push_offset: opts.push_offset_s,
        };
        bridge.line(&json!({
            "event": "header",
            "scenario": scenario.name,
            "domains": opts.domains,
            "obstacles": scenario.obstacles,
            "d_thr": scenario.d_thr,
            "start": scenario.start,
            "goal": scenario.goal.payload_xy,
            "released": opts.released,
            "start": format!("{:?}", opts.start).to_lowercase(),
            "faults": opts.faults.iter().map(|(k, at)| json!({"kind": k.name(), "at": at})).collect::<Vec<_>>(),
            "duration_s": duration,
            "timestep_s": dt,
            "publish_period_s": bridge.publish_every as f64 * dt,
            "pose": {"topic": ROBOT_ODOM_TOPIC, "rate_hz": opts.lio.rate_hz,
                "latency_s": opts.lio.latency_s, "position_sigma_m": opts.lio.position_sigma_m,
                "angle_sigma_rad": opts.lio.angle_sigma_rad,
                "drift_m_per_sqrt_m": opts.lio.drift_m_per_sqrt_m,
                "yaw_drift_rad_per_sqrt_m": opts.lio.yaw_drift_rad_per_sqrt_m,
                "drop_at": opts.pose_fault.map(|PoseFault::DropAt(t)| t),
                "fault_robot": opts.fault_robot + 1},
        }))?;
        if opts.released {
            for i in 0..ROBOTS {
                bridge.release(i)?;
            }
        }
        bridge.track();
        Ok(bridge)
    }

    /// Ends robot `robot`'s (0 or 1) sport mode: from now on its valid low-level commands are applied
    /// (what the `motion_switcher` ReleaseMode RPC does). Releasing twice changes nothing.
    pub fn release(&mut self, robot: usize) -> Result<()> {
        ensure!(robot < ROBOTS, "no robot {robot}: robots are 0 and 1");
        if self.robots[robot].released {
            return Ok(());
        }
        let t = self.time();
        self.robots[robot].released = true;
        self.robots[robot].summary.released_t = Some(t);
        self.event(json!({"event": "release", "robot": robot + 1, "t": t, "mono_ns": monotonic_ns()}))
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Runs in real time until the duration or `stop`, then writes the summary. The robots'
    /// `motion_switcher` services are polled in this loop beside the step; a ReleaseMode calls
    /// [`Self::release`].
    pub fn run(&mut self, stop: &AtomicBool) -> Result<BridgeSummary> {
        let wall = Instant::now();
        // The wall instant that corresponds to a simulated time: moved to now after a stall.
        let (mut wall_origin, mut sim_origin) = (wall, 0.0);
        let ended_by = loop {
            self.publish_due()?;
            if self.step >= self.steps {
                break EndedBy::Duration;
            }
            if stop.load(Ordering::Relaxed) {
                break EndedBy::Signal;
            }
            let due = wall_origin + Duration::from_secs_f64((self.time() - sim_origin).max(0.0));
            let now = Instant::now();
            if now > due + STALL_THRESHOLD {
                self.stall(now - due, now - wall)?;
                (wall_origin, sim_origin) = (now, self.time());
            } else if due > now {
                std::thread::sleep(due - now);
            }
            self.advance()?;
        };
        self.finish(ended_by, wall.elapsed().as_secs_f64())
    }

    /// One MuJoCo step: take the commands received, apply each robot's torques, step, track the state.
    fn advance(&mut self) -> Result<()> {
        for i in 0..ROBOTS {
            self.serve(i)?;
            self.receive(i)?;
        }
        let tau = [self.torques(0), self.torques(1)];
        for i in 0..ROBOTS {
            self.robots[i].applied = tau[i];
        }
        self.sim.set_all_torques(&tau);
        self.push()?;
        self.sim.step();
        self.step += 1;
        ensure!(
            self.sim.team_srb_state().iter().all(|v| v.is_finite()),
            "MuJoCo's state is not finite at t = {:.3} s",
            self.time()
        );
        self.track();
        Ok(())
    }

    /// Applies the scenario's pushes due now (at the scenario's times plus the offset) to the bodies' CoMs,
    /// logging each as it begins.
    fn push(&mut self) -> Result<()> {
        let t = self.time() - self.push_offset;
        let f = pushes_at(&self.pushes, t);
        for i in 0..ROBOTS {
            self.sim.set_robot_wrench(i, f[i], V3::zeros());
        }
        self.sim.set_payload_wrench(f[PAYLOAD], V3::zeros());
        // A push begins at the step that first finds it acting.
        let begun: Vec<Value> = self
            .pushes
            .iter()
            .filter(|p| p.acts_at(t) && !p.acts_at(t - self.dt))
            .map(|p| {
                json!({"event": "push", "t": self.time(), "mono_ns": monotonic_ns(),
                    "body": p.body, "force": p.force, "duration_s": p.t1 - p.t0})
            })
            .collect();
        for line in &begun {
            self.line(line)?;
        }
        Ok(())
    }

    /// Answers robot `i`'s `motion_switcher` calls; a ReleaseMode releases the robot.
    fn serve(&mut self, i: usize) -> Result<()> {
        while let Some(served) = self.robots[i].switcher.poll()? {
            let t = self.time();
            self.event(
                json!({"event": "rpc", "robot": i + 1, "t": t, "mono_ns": monotonic_ns(),
                "api_id": served.api_id, "code": served.code}),
            )?;
            if served.released_now {
                self.release(i)?;
            }
        }
        Ok(())
    }

    /// Drains robot `i`'s reader: logs and counts every command, keeps the latest valid one once released.
    fn receive(&mut self, i: usize) -> Result<()> {
        let t = self.time();
        loop {
            let cmd = match self.robots[i].link.try_take() {
                Ok(Some(cmd)) => cmd,
                Ok(None) => return Ok(()),
                Err(e) => {
                    self.robots[i].summary.commands_bad += 1;
                    let error = e.to_string();
                    return self.event(json!({"event": "receive_error", "robot": i + 1, "t": t,
                        "mono_ns": monotonic_ns(), "error": error}));
                }
            };
            let crc_ok = cmd.crc_ok();
            let finite = cmd
                .motor_cmd
                .iter()
                .all(|m| [m.q, m.dq, m.tau, m.kp, m.kd].iter().all(|v| v.is_finite()));
            let motors = &cmd.motor_cmd[..NUM_JOINTS];
            let damping = cmd.damps();
            let tau_max = motors.iter().map(|m| f64::from(m.tau).abs()).fold(0.0, f64::max);
            let r = &mut self.robots[i];
            let s = &mut r.summary;
            s.commands_received += 1;
            s.first_command_t.get_or_insert(t);
            let applied = crc_ok && finite && r.released;
            if !(crc_ok && finite) {
                s.commands_bad += 1;
            } else if r.released {
                s.commands_applied += 1;
                r.cmd = Some(cmd);
            } else {
                s.commands_ignored += 1;
            }
            self.line(
                &json!({"event": "command", "robot": i + 1, "t": t, "mono_ns": monotonic_ns(),
                "damping": damping, "crc_ok": crc_ok, "finite": finite, "applied": applied,
                "tau_max": tau_max}),
            )?;
        }
    }

    /// Robot `i`'s motor torques now: its latest command once released, else the sport-mode hold.
    fn torques(&self, i: usize) -> [f64; NUM_JOINTS] {
        let s = self.sim.robot_state(i);
        let cmd = self.robots[i].cmd.as_ref();
        core::array::from_fn(|j| {
            let tau = match cmd {
                Some(c) => motor_torque(&c.motor_cmd[j], s.q[j], s.dq[j]),
                None => HOLD_KP * (self.hold[j] - s.q[j]) - HOLD_KD * s.dq[j],
            };
            tau.clamp(-self.limits[j], self.limits[j])
        })
    }

    /// The true-state measures of the summary, after every step.
    fn track(&mut self) {
        let t = self.time();
        let x = self.sim.team_srb_state();
        let h = self.h_now(&x);
        self.min_h = min_opt(self.min_h, h);
        if self.robots.iter().any(|r| r.summary.first_command_t.is_some()) {
            self.min_h_after_command = min_opt(self.min_h_after_command, h);
        }
        for i in 0..ROBOTS {
            let z = self.sim.robot_state(i).base.pos[2];
            let r = &mut self.robots[i];
            r.summary.min_trunk_z_m = r.summary.min_trunk_z_m.min(z);
            r.recent_z.push_back((t, z));
            while r.recent_z.front().is_some_and(|&(ti, _)| ti < t - 1.0) {
                r.recent_z.pop_front();
            }
        }
    }

    /// The smallest `h` over bodies and obstacles of the team state `x`.
    fn h_now(&self, x: &[f64; NX]) -> Option<f64> {
        let h = (0..BODIES)
            .map(|b| min_h_body(&self.cbf, x, b, &self.obstacles))
            .fold(f64::INFINITY, f64::min);
        (!self.obstacles.is_empty()).then_some(h)
    }

    /// Whatever falls on this step: the robots' odometry and states, the log's `state` line, the progress
    /// line.
    fn publish_due(&mut self) -> Result<()> {
        for i in 0..ROBOTS {
            self.odometry(i)?;
        }
        if self.step % self.publish_every == 0 {
            for i in 0..ROBOTS {
                self.publish(i)?;
            }
        }
        if self.step % self.log_every == 0 {
            let x = self.sim.team_srb_state();
            let trunk_z: [f64; ROBOTS] = core::array::from_fn(|i| self.sim.robot_state(i).base.pos[2]);
            self.line(
                &json!({"event": "state", "t": self.time(), "mono_ns": monotonic_ns(),
                "payload_xy": payload_xy(&x), "trunk_z": trunk_z, "min_h": self.h_now(&x)}),
            )?;
        }
        if self.step % self.second == 0 && self.step > 0 {
            self.log.flush().context("writing bridge.jsonl")?;
            if !self.quiet {
                let [px, py] = payload_xy(&self.sim.team_srb_state());
                let [a, b] = [0, 1].map(|i| self.robots[i].summary.commands_received);
                eprintln!(
                    "bridge: t {:.1} s  payload ({px:.3}, {py:.3}) m  commands {a} / {b}  stalls {}",
                    self.time(),
                    self.stalls.count
                );
            }
        }
        Ok(())
    }

    /// Publishes robot `i`'s `LowState` (see the module docs), with a fault injected if one is due.
    fn publish(&mut self, i: usize) -> Result<()> {
        let t = self.time();
        let s = self.sim.robot_state(i);
        let b = &s.base;
        let feet = self.sim.foot_forces(i);
        let g = self.sim.params().gravity;
        let r = &mut self.robots[i];
        let a = if t > r.t_pub {
            vec3::sub(b.lin_vel, r.v_pub).map(|d| d / (t - r.t_pub))
        } else {
            V3::zeros()
        };
        (r.v_pub, r.t_pub) = (b.lin_vel, t);
        let f32s = |v: V3<f64>| -> [f32; 3] { v.map(|c| c as f32).into() };
        let mut st = LowState {
            head: HEAD,
            level_flag: LEVEL_LOW,
            tick: (t * 1e3).round() as u32,
            ..LowState::default()
        };
        st.imu_state.quaternion = b.quat.map(|c| c as f32);
        st.imu_state.gyroscope = f32s(vec3::mul_t(&b.rot, b.ang_vel));
        st.imu_state.accelerometer = f32s(vec3::mul_t(&b.rot, V3::new(a[0], a[1], a[2] + g)));
        st.imu_state.rpy = f32s(zyx_angles(&b.rot));
        // No battery is modelled: it reads full, as a real one must for the runtime's battery monitor.
        st.bms_state.soc = 100;
        for j in 0..NUM_JOINTS {
            let m = &mut st.motor_state[j];
            m.mode = MODE_SERVO;
            m.q = s.q[j] as f32;
            m.dq = s.dq[j] as f32;
            m.tau_est = r.applied[j] as f32;
            m.temperature = MOTOR_TEMPERATURE_C;
        }
        st.foot_force = feet.map(|f| f[2].round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16);
        st.set_crc();
        let mut injected = Vec::new();
        for f in self.faults.iter_mut().filter(|f| f.robot == i && t >= f.at) {
            if f.struck.is_some() && f.kind.once() {
                continue;
            }
            let since = *f.struck.get_or_insert_with(|| {
                injected.push(f.kind.name());
                st.tick
            });
            f.kind.strike(&mut st, since, f.strikes);
            f.strikes += 1;
        }
        st.set_crc();
        if injected.contains(&StateFault::CorruptCrc.name()) {
            st.crc = !st.compute_crc();
        }
        // The injection's time is taken before the write: a latency measured from it is not shortened.
        let sent_ns = monotonic_ns();
        r.link
            .write(st)
            .with_context(|| format!("publishing robot {}'s LowState", i + 1))?;
        r.summary.states_published += 1;
        let matched = r.link.matched_readers();
        let matched_changed = matched != r.matched;
        r.matched = matched;
        for kind in injected {
            self.event(
                json!({"event": "fault", "kind": kind, "robot": i + 1, "t": t, "tick": st.tick,
                "mono_ns": sent_ns}),
            )?;
        }
        if matched_changed {
            self.event(
                json!({"event": "matched", "robot": i + 1, "t": t, "mono_ns": monotonic_ns(),
                "readers": matched}),
            )?;
        }
        Ok(())
    }

    /// Robot `i`'s odometry on this step: a pose taken if one is due in simulated time (stamped now),
    /// those whose latency has passed in the stamps' clock published, or dropped under `--pose-fault`.
    fn odometry(&mut self, i: usize) -> Result<()> {
        let t = self.time();
        let r = &mut self.robots[i];
        if r.lio.take_due(t) {
            let b = &self.sim.robot_state(i).base;
            let stamp = i64::try_from(monotonic_ns()).context("CLOCK_MONOTONIC beyond i64 ns")?;
            r.lio
                .take(t, stamp, b.pos, b.quat)
                .map_err(|e| anyhow::anyhow!("robot {}'s odometry message: {e:?}", i + 1))?;
        }
        let now = i64::try_from(monotonic_ns()).context("CLOCK_MONOTONIC beyond i64 ns")?;
        while let Some(sample) = self.robots[i].lio.pop_due(now) {
            let r = &mut self.robots[i];
            let published = r.pose_drop_at.is_none_or(|at| t < at);
            if published {
                r.odom
                    .write(sample.message.clone())
                    .with_context(|| format!("publishing robot {}'s odometry", i + 1))?;
                r.summary.poses_published += 1;
            } else {
                if r.summary.poses_dropped == 0 {
                    self.event(
                        json!({"event": "fault", "kind": "pose_drop", "robot": i + 1, "t": t,
                        "tick": (t * 1e3).round() as u64, "mono_ns": monotonic_ns()}),
                    )?;
                }
                self.robots[i].summary.poses_dropped += 1;
            }
            self.line(&pose_line(i, t, published, &sample))?;
        }
        Ok(())
    }

    /// Logs a stall of `lag` behind the wall clock at `wall` since the start.
    fn stall(&mut self, lag: Duration, wall: Duration) -> Result<()> {
        let lag = lag.as_secs_f64();
        self.stalls.count += 1;
        self.stalls.longest_s = self.stalls.longest_s.max(lag);
        if !self.quiet {
            eprintln!(
                "bridge: stall at t {:.3} s (wall {:.3} s): {:.1} ms behind, continuing from now",
                self.time(),
                wall.as_secs_f64(),
                lag * 1e3
            );
        }
        self.event(
            json!({"event": "stall", "t": self.time(), "mono_ns": monotonic_ns(),
            "wall_s": wall.as_secs_f64(), "behind_s": lag}),
        )
    }

    fn finish(&mut self, ended_by: EndedBy, wall_s: f64) -> Result<BridgeSummary> {
        let x = self.sim.team_srb_state();
        let end = payload_xy(&x);
        let start = self.payload_start;
        let dir = [self.goal[0] - start[0], self.goal[1] - start[1]];
        let len = dir[0].hypot(dir[1]);
        let progress = if len > 1e-9 {
            ((end[0] - start[0]) * dir[0] + (end[1] - start[1]) * dir[1]) / len
        } else {
            0.0
        };
        let robots: Vec<RobotSummary> = self
            .robots
            .iter()
            .map(|r| RobotSummary {
                min_trunk_z_last_s_m: r.recent_z.iter().map(|&(_, z)| z).fold(f64::INFINITY, f64::min),
                ..r.summary.clone()
            })
            .collect();
        let summary = BridgeSummary {
            scenario: self.scenario.clone(),
            duration_s: self.time(),
            wall_s,
            ended_by,
            first_command_t: robots.iter().filter_map(|r| r.first_command_t).reduce(f64::min),
            robots,
            min_h_m: self.min_h,
            min_h_after_first_command_m: self.min_h_after_command,
            payload_start_xy: start,
            payload_end_xy: end,
            progress_m: progress,
            final_distance_to_goal_m: (self.goal[0] - end[0]).hypot(self.goal[1] - end[1]),
            stalls: self.stalls,
        };
        self.event(
            json!({"event": "end", "t": self.time(), "mono_ns": monotonic_ns(),
            "ended_by": ended_by}),
        )?;
        let path = self.out.join("summary.json");
        std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(summary)
    }

    /// Writes one log line in one piece (so that a buffer flushed by a kill ends at a line boundary).
    fn line(&mut self, v: &Value) -> Result<()> {
        let mut text = serde_json::to_string(v)?;
        text.push('\n');
        self.log
            .write_all(text.as_bytes())
            .context("writing bridge.jsonl")
    }

    /// A rare line, flushed at once.
    fn event(&mut self, v: Value) -> Result<()> {
        self.line(&v)?;
        self.log.flush().context("writing bridge.jsonl")
    }
}

/// A Go2 motor driver's torque for command `m` at joint angle `q` and speed `dq`: mode 0 is off (no
/// torque), any other mode `τ = tau + kp (q_des − q) + kd (dq_des − dq)`, where `q_des = PosStopF` drops the
/// position term and `dq_des = VelStopF` the velocity term (Unitree's semantics: a damper is kp 0, kd > 0,
/// `dq = 0`; with `dq = VelStopF` kd does nothing). Not clipped.
pub fn motor_torque(m: &MotorCmd, q: f64, dq: f64) -> f64 {
    if m.mode == 0 {
        return 0.0;
    }
    let mut tau = f64::from(m.tau);
    if m.q != POS_STOP_F {
        tau += f64::from(m.kp) * (f64::from(m.q) - q);
    }
    if m.dq != VEL_STOP_F {
        tau += f64::from(m.kd) * (f64::from(m.dq) - dq);
    }
    tau
}

/// The log's `pose` line of robot `i`'s odometry sample due at `t`.
fn pose_line(i: usize, t: f64, published: bool, s: &LioSample) -> Value {
    let pose = &s.message.pose.pose;
    let (p, q) = (&pose.position, &pose.orientation);
    let v = |v: V3<f64>| [v[0], v[1], v[2]];
    json!({"event": "pose", "robot": i + 1, "t": t, "taken_t": s.taken_t,
        "tick": (s.taken_t * 1e3).round() as u64, "stamp_ns": s.message.header.stamp.ns(),
        "mono_ns": monotonic_ns(), "published": published,
        "truth": {"position": v(s.truth_position), "orientation": s.truth_orientation},
        "measured": {"position": [p.x, p.y, p.z], "orientation": [q.w, q.x, q.y, q.z]},
        "noise_position": v(s.noise_position), "noise_rotation": v(s.noise_rotation),
        "drift_position": v(s.drift_position), "drift_yaw": s.drift_yaw})
}

fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// The payload's CoM position in the plane from the team state.
fn payload_xy(x: &[f64; NX]) -> [f64; 2] {
    let o = state_offset(PAYLOAD);
    [x[o], x[o + 1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motor_law_follows_the_stop_values() {
        let mut m = MotorCmd {
            mode: MODE_SERVO,
            q: 1.0,
            dq: 0.5,
            tau: 2.0,
            kp: 10.0,
            kd: 3.0,
            reserve: [0; 3],
        };
        assert!((motor_torque(&m, 0.5, 0.0) - (2.0 + 5.0 + 1.5)).abs() < 1e-9);
        m.q = POS_STOP_F;
        assert!((motor_torque(&m, 0.5, 0.0) - (2.0 + 1.5)).abs() < 1e-9);
        m.dq = VEL_STOP_F;
        assert_eq!(motor_torque(&m, 0.5, 4.0), 2.0);
        m.mode = 0;
        assert_eq!(motor_torque(&m, 0.5, 4.0), 0.0);
    }
}
