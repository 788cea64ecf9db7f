//! The runtime's configuration file (TOML): the mission (a scenario file: obstacles, start, goal, payload
//! model, gait), the runtime's rates and start sequence, the safety limits, and per robot its network
//! interface, DDS domain, description and gains. Unknown keys are refused; every number has a range
//! (the table is [`Config::bounds`]); errors name the key, and the range with its reason.
//!
//! Self-contained (no `crate::` paths): the fuzz checks compile this file on their own
//! (`fuzz/checks/src/lib.rs`), without the runtime's DDS.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use tandem_core::control::command_check::CommandBounds;
use tandem_core::control::health::HealthLimits;
use tandem_core::control::safety::SafetyLimits;
use tandem_core::math::vec3::V3;
use tandem_core::wbc::WbcGains;
use tandem_mission::scenario::{parse_toml, KeyRange, RobotName, Scenario};

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The scenario file of the mission, relative to the configuration file.
    pub scenario: PathBuf,
    #[serde(default)]
    pub runtime: Runtime,
    #[serde(default)]
    pub safety: Safety,
    pub robot: Vec<Robot>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Runtime {
    /// WBC rate per robot (Hz); the NMPC runs at the model's 60 Hz.
    pub wbc_hz: f64,
    /// Ask for SCHED_FIFO for the control threads (needs CAP_SYS_NICE; refused → a warning, runs on).
    pub realtime_priority: bool,
    /// Release the robots' sport mode over the `motion_switcher` RPC before taking low-level control.
    pub release_mode: bool,
    /// How long to wait for each robot's first state and for the RPC's answer (s).
    pub connect_timeout_s: f64,
    /// Stand-up interpolation from where the robot lies to the home pose (s), and its joint gains.
    pub stand_up_s: f64,
    pub stand_up_kp: f64,
    pub stand_up_kd: f64,
    /// Standing under the WBC before the NMPC takes over (s).
    pub settle_s: f64,
    /// Where the telemetry goes (relative to the working directory), unless `--out` says otherwise.
    pub out: PathBuf,
    /// The NMPC's solve stops after the iteration that ends past this (ms), inside its 16.7 ms period:
    /// a late plan is followed as it is, a missing one is not.
    pub nmpc_budget_ms: f64,
    /// Failed solves in a row (no plan to trust: a numerical failure, a refused problem) that stop the
    /// team.
    pub solve_failures: u32,
    /// A thread of the runtime (a robot loop, the NMPC, the supervisor itself) silent for longer than
    /// this (ms) stops the team. Above the ~150 ms a shared machine may freeze a process for.
    pub stall_limit_ms: f64,
}

impl Default for Runtime {
    fn default() -> Self {
        Runtime {
            wbc_hz: 500.0,
            realtime_priority: false,
            release_mode: true,
            connect_timeout_s: 5.0,
            stand_up_s: 1.5,
            stand_up_kp: 60.0,
            stand_up_kd: 5.0,
            settle_s: 0.5,
            out: PathBuf::from("out/go2"),
            nmpc_budget_ms: 13.0,
            solve_failures: 3,
            stall_limit_ms: 250.0,
        }
    }
}

/// [`SafetyLimits`] in the file's units.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// A state older than this many milliseconds of the runtime's own clock is stale.
    pub stale_ms: f64,
    pub joint_margin_rad: f64,
    pub breach_depth_m: f64,
    pub damping_kd: f64,
    /// Added to the NMPC's barrier distance (m) whatever the estimate's uncertainty: what the position's
    /// standard deviation does not cover (the estimate's lag behind fast motion, the bodies' tracking of
    /// the plan).
    pub estimation_margin_m: f64,
    /// The NMPC's barrier distance also grows by this many standard deviations of the worse robot's
    /// position estimate ([`tandem_core::control::localization`]): small with a pose source, growing
    /// with the distance walked on leg odometry alone.
    pub margin_sigmas: f64,
    /// Past this standard deviation of a robot's position (m) the team holds where it is: it stops
    /// walking and stands (an uncertainty the margin cannot honestly cover).
    pub hold_position_std_m: f64,
    /// A following robot whose newest plan is older than this (ms, from the measurement it was solved
    /// from) holds a balanced stance; older than `plan_damp_ms`, it damps.
    pub plan_hold_ms: f64,
    pub plan_damp_ms: f64,
    /// Command writes failed in a row that fault.
    pub write_errors: u32,
    /// WBC QPs failed in a row that fault.
    pub wbc_failures: u32,
    /// The largest joint gains a command may carry (N m/rad, N m s/rad); every command is checked
    /// before it is sent.
    pub max_kp: f64,
    pub max_kd: f64,
    /// The robots' own sensors ([`tandem_core::control::health`]): the trunk's tilt from upright (rad)
    /// and height (m, while standing), a joint's speed as a fraction of its rated one, a motor's
    /// temperature (°C) and its packets lost within a second, the battery's charge (%), how long the
    /// robot's clock may stand still while its states arrive (ms).
    pub max_tilt_rad: f64,
    pub min_trunk_height_m: f64,
    pub joint_speed_fraction: f64,
    pub max_motor_temperature_c: u8,
    pub max_motor_lost_per_s: u32,
    pub min_battery_percent: u8,
    pub frozen_tick_ms: f64,
}

impl Default for Safety {
    fn default() -> Self {
        let d = SafetyLimits::default();
        Safety {
            stale_ms: d.stale_s * 1e3,
            joint_margin_rad: d.joint_margin_rad,
            breach_depth_m: d.breach_depth_m,
            damping_kd: d.damping_kd,
            estimation_margin_m: 0.03,
            margin_sigmas: 3.0,
            hold_position_std_m: 0.1,
            plan_hold_ms: d.plan_hold_s * 1e3,
            plan_damp_ms: d.plan_damp_s * 1e3,
            write_errors: d.write_errors,
            wbc_failures: d.wbc_failures,
            max_kp: d.commands.max_kp,
            max_kd: d.commands.max_kd,
            max_tilt_rad: d.health.max_tilt_rad,
            min_trunk_height_m: d.health.min_trunk_height_m,
            joint_speed_fraction: d.health.joint_speed_fraction,
            max_motor_temperature_c: d.health.max_motor_temperature_c,
            max_motor_lost_per_s: d.health.max_motor_lost_per_s,
            min_battery_percent: d.health.min_battery_percent,
            frozen_tick_ms: d.health.frozen_tick_s * 1e3,
        }
    }
}

impl Safety {
    pub fn limits(&self) -> SafetyLimits {
        SafetyLimits {
            stale_s: self.stale_ms * 1e-3,
            joint_margin_rad: self.joint_margin_rad,
            breach_depth_m: self.breach_depth_m,
            damping_kd: self.damping_kd,
            plan_hold_s: self.plan_hold_ms * 1e-3,
            plan_damp_s: self.plan_damp_ms * 1e-3,
            write_errors: self.write_errors,
            wbc_failures: self.wbc_failures,
            commands: CommandBounds {
                max_kp: self.max_kp,
                max_kd: self.max_kd,
            },
            health: HealthLimits {
                max_tilt_rad: self.max_tilt_rad,
                min_trunk_height_m: self.min_trunk_height_m,
                joint_speed_fraction: self.joint_speed_fraction,
                max_motor_temperature_c: self.max_motor_temperature_c,
                max_motor_lost_per_s: self.max_motor_lost_per_s,
                min_battery_percent: self.min_battery_percent,
                frozen_tick_s: self.frozen_tick_ms * 1e-3,
            },
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    pub name: String,
    /// The network interface the robot is wired to (its IPv4 address is what DDS uses), e.g. `lo`,
    /// `enp3s0`.
    pub interface: String,
    /// DDS domain of the robot (0 on a real Go2; the simulator bridge puts each robot on its own).
    pub domain: u16,
    /// Robot description: `go2`, `go1`, `a1`; must match the scenario's.
    #[serde(default)]
    pub description: RobotName,
    /// A foot whose `foot_force` reads above this is on the ground, in the sensor's units: newtons from
    /// `tandem-sim bridge`; a real Go2's raw readings need their own threshold (calibrate it standing and
    /// with the foot lifted). Leg odometry uses a foot only while the gait and this agree it is down.
    #[serde(default = "default_contact_force")]
    pub contact_force: f64,
    /// The feet's effective rolling radius for leg odometry, m (default the description's foot radius:
    /// MuJoCo's feet roll with it once settled; the former 0.65 × it was hiding the touchdown bias, see
    /// `tandem_core::control::estimator`; calibrate a real robot's by walking a measured line).
    pub rolling_radius_m: Option<f64>,
    /// How long a foot must have been in stance before leg odometry uses it, s (default 0.12: a landing
    /// foot still sinks and slides for 20–40 ms in MuJoCo and rebounds until about 120 ms; see
    /// `tandem_core::control::estimator`).
    pub touchdown_settle_s: Option<f64>,
    /// The robot's absolute pose source (its LiDAR-inertial odometry, motion capture), fused into the
    /// estimate; without one the estimate runs on leg odometry alone.
    pub pose: Option<PoseSource>,
    #[serde(default)]
    pub gains: Gains,
}

/// Which ROS 2 message a pose topic carries.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PoseKind {
    /// `nav_msgs/msg/Odometry`: pose with covariance (the Go2's LiDAR odometry).
    Odometry,
    /// `geometry_msgs/msg/PoseStamped`: a pose without covariance (motion capture, most localizers).
    PoseStamped,
}

/// The clock a pose source stamps its samples with (`header.stamp`), read here to know their age.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StampClock {
    /// This computer's `CLOCK_MONOTONIC`: a publisher on the same machine (`tandem-sim bridge`).
    Monotonic,
    /// Wall-clock time since the UNIX epoch, as ROS 2 stamps by default: a robot whose clock NTP or PTP
    /// keeps with this computer's.
    #[default]
    Realtime,
}

/// A robot's pose topic, on the robot's own DDS domain and interface.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSource {
    /// The DDS topic (ROS 2's `rt/` prefix included), e.g. `rt/utlidar/robot_odom`.
    pub topic: String,
    pub kind: PoseKind,
    /// Where the source's frame lies in the mission's world frame: origin (m) and heading (rad). A LiDAR
    /// odometry's frame is where the robot booted; the default puts it at the world's origin.
    #[serde(default)]
    pub frame_origin_m: [f64; 3],
    #[serde(default)]
    pub frame_yaw_rad: f64,
    /// The point the poses are of, in the base frame (m): zero for `base_link`, the LiDAR's mount for a
    /// sensor-frame odometry.
    #[serde(default)]
    pub tracked_point_m: [f64; 3],
    /// Standard deviation of the position (m): overrides the message's covariance (an Odometry's xx and yy
    /// are used without it); required for `pose_stamped`, which has none.
    pub position_std_m: Option<f64>,
    /// Standard deviation of the heading (rad); without it the heading is not fused.
    pub heading_std_rad: Option<f64>,
    /// The clock of the samples' stamps.
    #[serde(default)]
    pub stamp_clock: StampClock,
    /// A source silent for longer than this (s) is lost (an event in the telemetry; the estimate runs
    /// on leg odometry alone and its uncertainty grows).
    #[serde(default = "default_pose_timeout")]
    pub timeout_s: f64,
}

fn default_pose_timeout() -> f64 {
    0.5
}

fn default_contact_force() -> f64 {
    20.0
}

/// Overrides of the WBC's gains ([`WbcGains`]); absent keys keep the defaults.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub kp_com: Option<[f64; 3]>,
    pub kd_com: Option<[f64; 3]>,
    pub kp_rot: Option<[f64; 3]>,
    pub kd_rot: Option<[f64; 3]>,
    pub kp_swing: Option<f64>,
    pub kd_swing: Option<f64>,
    pub kd_stance: Option<f64>,
    pub kp_swing_joint: Option<f64>,
    pub kd_swing_joint: Option<f64>,
}

impl Gains {
    pub fn wbc(&self) -> WbcGains {
        let d = WbcGains::default();
        WbcGains {
            kp_com: self.kp_com.map_or(d.kp_com, V3::from),
            kd_com: self.kd_com.map_or(d.kd_com, V3::from),
            kp_rot: self.kp_rot.map_or(d.kp_rot, V3::from),
            kd_rot: self.kd_rot.map_or(d.kd_rot, V3::from),
            kp_swing: self.kp_swing.unwrap_or(d.kp_swing),
            kd_swing: self.kd_swing.unwrap_or(d.kd_swing),
            kd_stance: self.kd_stance.unwrap_or(d.kd_stance),
            kp_swing_joint: self.kp_swing_joint.unwrap_or(d.kp_swing_joint),
            kd_swing_joint: self.kd_swing_joint.unwrap_or(d.kd_swing_joint),
            ..d
        }
    }

    /// The given gains, named as the file's keys (`kp_com[2]`).
    fn values(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        for (name, v) in [
            ("kp_com", &self.kp_com),
            ("kd_com", &self.kd_com),
            ("kp_rot", &self.kp_rot),
            ("kd_rot", &self.kd_rot),
        ] {
            out.extend(
                v.iter()
                    .flatten()
                    .enumerate()
                    .map(|(k, x)| (format!("{name}[{k}]"), *x)),
            );
        }
        for (name, v) in [
            ("kp_swing", self.kp_swing),
            ("kd_swing", self.kd_swing),
            ("kd_stance", self.kd_stance),
            ("kp_swing_joint", self.kp_swing_joint),
            ("kd_swing_joint", self.kd_swing_joint),
        ] {
            out.extend(v.map(|x| (name.to_string(), x)));
        }
        out
    }
}

/// A configuration with its mission loaded.
pub struct Loaded {
    pub config: Config,
    pub scenario: Scenario,
}

impl Config {
    /// Reads and checks `path` and the scenario it names.
    pub fn load(path: &Path) -> Result<Loaded> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config = Config::parse(&text).with_context(|| format!("in configuration {}", path.display()))?;
        let scenario_path = path.parent().unwrap_or(Path::new(".")).join(&config.scenario);
        let scenario = Scenario::read(&scenario_path)
            .with_context(|| format!("key `scenario` of {}", path.display()))?;
        for (i, r) in config.robot.iter().enumerate() {
            if r.description != scenario.robot {
                bail!(
                    "key `robot[{i}].description`: {:?}, but the scenario's robots are {:?}",
                    r.description,
                    scenario.robot
                );
            }
        }
        Ok(Loaded { config, scenario })
    }

    pub fn parse(text: &str) -> Result<Config> {
        let c: Config = parse_toml(text)?;
        c.validate()?;
        Ok(c)
    }

    /// The checks serde cannot make, naming the key: every key in the range [`Config::bounds`] gives it,
    /// and the checks between keys and robots.
    fn validate(&self) -> Result<()> {
        if self.robot.len() != 2 {
            bail!("key `robot`: a team is two robots, {} given", self.robot.len());
        }
        for (key, v, range) in self.bounds() {
            range.check(&key, v)?;
        }
        if self.robot[0].domain == self.robot[1].domain && self.robot[0].interface == self.robot[1].interface
        {
            bail!(
                "key `robot`: both robots on interface `{}` and domain {}: their rt/lowstate would mix",
                self.robot[0].interface,
                self.robot[0].domain
            );
        }
        for (i, robot) in self.robot.iter().enumerate() {
            if let Some(pose) = &robot.pose {
                let key = format!("robot[{i}].pose");
                if pose.topic.is_empty() {
                    bail!("key `{key}.topic`: must name a DDS topic");
                }
                if pose.kind == PoseKind::PoseStamped && pose.position_std_m.is_none() {
                    bail!(
                        "key `{key}.position_std_m`: a pose_stamped source has no covariance: give its accuracy"
                    );
                }
            }
        }
        Ok(())
    }

    /// Every numeric key of the configuration, with its value and the range it must lie in: the table of
    /// ranges ([`Config::validate`] checks them in this order; absent optional keys are left out). A range
    /// may depend on a key listed before it: the stand-up's and the WBC's joint gains and the damping
    /// gain on `safety.max_kp` and `max_kd` (every command is checked against those before it is sent, so
    /// a configuration whose own commands would fail that check is refused), `safety.plan_damp_ms` on
    /// `plan_hold_ms`.
    pub fn bounds(&self) -> Vec<(String, f64, KeyRange)> {
        use KeyRange as R;
        let mut rows: Vec<(String, f64, KeyRange)> = Vec::new();
        let mut one = |key: &str, v: f64, r: KeyRange| rows.push((key.to_string(), v, r));
        let s = &self.safety;
        let kp = R::closed(
            0.0,
            s.max_kp,
            "N m/rad, at most `safety.max_kp`: every command is checked against it",
        );
        let kd = R::closed(
            0.0,
            s.max_kd,
            "N m s/rad, at most `safety.max_kd`: every command is checked against it",
        );
        one("safety.max_kp", s.max_kp, R::above(0.0, 500.0, "N m/rad"));
        one("safety.max_kd", s.max_kd, R::above(0.0, 50.0, "N m s/rad"));
        let r = &self.runtime;
        one(
            "runtime.wbc_hz",
            r.wbc_hz,
            R::closed(
                120.0,
                1000.0,
                "Hz: at least twice the NMPC's 60 Hz, at most the Go2's 1 kHz",
            ),
        );
        one(
            "runtime.connect_timeout_s",
            r.connect_timeout_s,
            R::above(0.0, 60.0, "s"),
        );
        one("runtime.stand_up_s", r.stand_up_s, R::closed(0.0, 10.0, "s"));
        one("runtime.stand_up_kp", r.stand_up_kp, kp);
        one("runtime.stand_up_kd", r.stand_up_kd, kd);
        one("runtime.settle_s", r.settle_s, R::closed(0.0, 10.0, "s"));
        one(
            "runtime.nmpc_budget_ms",
            r.nmpc_budget_ms,
            R::closed(1.0, 16.6, "inside the NMPC's 16.7 ms period"),
        );
        one(
            "runtime.solve_failures",
            r.solve_failures.into(),
            R::closed(1.0, 60.0, "solves in a row: at most a second of the NMPC's"),
        );
        one(
            "runtime.stall_limit_ms",
            r.stall_limit_ms,
            R::closed(
                25.0,
                2000.0,
                "ms: above the loops' 20 ms stall report, below a standing robot's patience",
            ),
        );
        one(
            "safety.stale_ms",
            s.stale_ms,
            R::closed(
                1.0,
                500.0,
                "ms: older is no longer the robot's state (a simulator on a shared machine needs 400)",
            ),
        );
        one(
            "safety.joint_margin_rad",
            s.joint_margin_rad,
            R::closed(0.0, 0.5, "rad"),
        );
        one(
            "safety.breach_depth_m",
            s.breach_depth_m,
            R::closed(0.0, 0.5, "m"),
        );
        one(
            "safety.damping_kd",
            s.damping_kd,
            R::above(
                0.0,
                s.max_kd,
                "N m s/rad, at most `safety.max_kd`: the damping command is checked too",
            ),
        );
        one(
            "safety.estimation_margin_m",
            s.estimation_margin_m,
            R::closed(0.0, 0.5, "m"),
        );
        one(
            "safety.margin_sigmas",
            s.margin_sigmas,
            R::closed(0.0, 10.0, "standard deviations"),
        );
        one(
            "safety.hold_position_std_m",
            s.hold_position_std_m,
            R::above(0.0, 1.0, "m"),
        );
        one(
            "safety.plan_hold_ms",
            s.plan_hold_ms,
            R::closed(
                1e3 / 60.0,
                5000.0,
                "ms: at least one NMPC period (plans are up to 1.5 periods old when followed)",
            ),
        );
        one(
            "safety.plan_damp_ms",
            s.plan_damp_ms,
            R::closed(
                s.plan_hold_ms,
                5000.0,
                "ms, from `safety.plan_hold_ms`: a robot holds before it damps",
            ),
        );
        one(
            "safety.write_errors",
            s.write_errors.into(),
            R::closed(1.0, 500.0, "writes in a row: at most a second at 500 Hz"),
        );
        one(
            "safety.wbc_failures",
            s.wbc_failures.into(),
            R::closed(1.0, 500.0, "QPs in a row: at most a second at 500 Hz"),
        );
        one(
            "safety.max_tilt_rad",
            s.max_tilt_rad,
            R::closed(
                0.1,
                1.5,
                "rad from upright: a trot tilts a few degrees, a fall past 90°",
            ),
        );
        one(
            "safety.min_trunk_height_m",
            s.min_trunk_height_m,
            R::closed(0.0, 0.5, "m: a Go2 stands at about 0.3 m"),
        );
        one(
            "safety.joint_speed_fraction",
            s.joint_speed_fraction,
            R::above(0.0, 2.0, "of a joint's rated speed"),
        );
        one(
            "safety.max_motor_temperature_c",
            s.max_motor_temperature_c.into(),
            R::closed(20.0, 120.0, "°C"),
        );
        one(
            "safety.max_motor_lost_per_s",
            s.max_motor_lost_per_s.into(),
            R::closed(0.0, 1000.0, "packets a second"),
        );
        one(
            "safety.min_battery_percent",
            s.min_battery_percent.into(),
            R::closed(0.0, 100.0, "%"),
        );
        one(
            "safety.frozen_tick_ms",
            s.frozen_tick_ms,
            R::closed(1.0, 500.0, "ms, as `safety.stale_ms`"),
        );
        for (i, robot) in self.robot.iter().enumerate() {
            let key = |name: &str| format!("robot[{i}].{name}");
            one(
                &key("domain"),
                robot.domain.into(),
                R::closed(0.0, 232.0, "DDS's largest domain id is 232"),
            );
            one(
                &key("contact_force"),
                robot.contact_force,
                R::closed(0.0, 2000.0, "the foot sensor's units: N from `tandem-sim bridge`"),
            );
            if let Some(v) = robot.rolling_radius_m {
                one(
                    &key("rolling_radius_m"),
                    v,
                    R::closed(0.0, 0.1, "m: a Go2's foot is 0.022 m in radius"),
                );
            }
            if let Some(v) = robot.touchdown_settle_s {
                one(&key("touchdown_settle_s"), v, R::closed(0.0, 0.5, "s"));
            }
            if let Some(p) = &robot.pose {
                let world = R::within(1e3, "m: a mission's world");
                for (k, v) in p.frame_origin_m.iter().enumerate() {
                    one(&key(&format!("pose.frame_origin_m[{k}]")), *v, world);
                }
                one(
                    &key("pose.frame_yaw_rad"),
                    p.frame_yaw_rad,
                    R::within(TAU, "rad: a turn either way"),
                );
                for (k, v) in p.tracked_point_m.iter().enumerate() {
                    one(
                        &key(&format!("pose.tracked_point_m[{k}]")),
                        *v,
                        R::within(1.0, "m, base frame: a point on the robot"),
                    );
                }
                if let Some(v) = p.position_std_m {
                    one(&key("pose.position_std_m"), v, R::above(0.0, 10.0, "m"));
                }
                if let Some(v) = p.heading_std_rad {
                    one(
                        &key("pose.heading_std_rad"),
                        v,
                        R::above(0.0, PI, "rad: half a turn"),
                    );
                }
                one(&key("pose.timeout_s"), p.timeout_s, R::above(0.0, 10.0, "s"));
            }
            for (name, v) in robot.gains.values() {
                let range = match name.as_str() {
                    // Joint gains the WBC sends as they are.
                    "kp_swing_joint" => kp,
                    "kd_swing_joint" | "kd_stance" => kd,
                    _ => R::closed(0.0, 1e4, "task-space gain"),
                };
                one(&key(&format!("gains.{name}")), v, range);
            }
        }
        rows
    }
}

/// The IPv4 address of network interface `name` (what rustdds is restricted to).
pub fn interface_address(name: &str) -> Result<Ipv4Addr> {
    let interfaces = if_addrs::get_if_addrs().context("listing the network interfaces")?;
    let found: Vec<_> = interfaces.iter().filter(|i| i.name == name).collect();
    if found.is_empty() {
        let names: std::collections::BTreeSet<_> = interfaces.iter().map(|i| i.name.as_str()).collect();
        bail!(
            "no network interface `{name}` (there are: {})",
            names.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    found
        .iter()
        .find_map(|i| match i.ip() {
            std::net::IpAddr::V4(a) => Some(a),
            std::net::IpAddr::V6(_) => None,
        })
        .with_context(|| format!("network interface `{name}` has no IPv4 address"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_mission::scenario::{number_paths, value_at};
    use tandem_mission::setup::Setup;

    const GOOD: &str = r#"
scenario = "exp1.toml"
[[robot]]
name = "robot1"
interface = "lo"
domain = 1
[[robot]]
name = "robot2"
interface = "lo"
domain = 2
[robot.gains]
kp_com = [100.0, 100.0, 200.0]
"#;

    #[test]
    fn parses_with_defaults_and_gain_overrides() {
        let c = Config::parse(GOOD).unwrap();
        assert_eq!(c.runtime.wbc_hz, 500.0);
        assert_eq!(c.safety.limits(), SafetyLimits::default());
        assert_eq!(c.robot[1].gains.wbc().kp_com, V3::new(100.0, 100.0, 200.0));
        assert_eq!(c.robot[0].gains.wbc(), WbcGains::default());
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            (GOOD.replace("domain = 2", "domain = 1"), "key `robot`"),
            (GOOD.replace("domain = 2", "domain = 300"), "robot[1].domain"),
            (
                GOOD.replace("kp_com = [100.0", "kp_com = [-1.0"),
                "robot[1].gains.kp_com",
            ),
            (
                GOOD.replace(
                    "interface = \"lo\"\ndomain = 1",
                    "interfaces = \"lo\"\ndomain = 1",
                ),
                "interfaces",
            ),
            (format!("{GOOD}\n[runtime]\nwbc_hz = 60.0\n"), "runtime.wbc_hz"),
            (format!("{GOOD}\n[safety]\nstale_ms = 0.0\n"), "safety.stale_ms"),
            (
                format!("{GOOD}\n[safety]\nmargin_sigmas = -1.0\n"),
                "safety.margin_sigmas",
            ),
            (
                format!("{GOOD}\n[safety]\nhold_position_std_m = 0.0\n"),
                "safety.hold_position_std_m",
            ),
            (
                GOOD.replace(
                    "[robot.gains]",
                    "[robot.pose]\ntopic = \"rt/pose\"\nkind = \"pose_stamped\"\n[robot.gains]",
                ),
                "robot[1].pose.position_std_m",
            ),
            (
                GOOD.replace(
                    "[robot.gains]",
                    "[robot.pose]\ntopic = \"rt/pose\"\nkind = \"odometry\"\ntimeout_s = 0.0\n[robot.gains]",
                ),
                "robot[1].pose.timeout_s",
            ),
            (
                GOOD.replace(
                    "[robot.gains]",
                    "[robot.pose]\ntopic = \"rt/pose\"\nkind = \"lidar\"\n[robot.gains]",
                ),
                "robot[1].pose.kind",
            ),
        ];
        for (text, key) in cases {
            let e = format!("{:#}", Config::parse(&text).unwrap_err());
            assert!(e.contains(key), "{key}: {e}");
        }
    }

    /// Both configurations shipped in `host-linux/config/` load, with their scenarios.
    #[test]
    fn shipped_configurations_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        for name in ["go2-pair.toml", "sim.toml"] {
            let loaded = Config::load(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            assert_eq!(loaded.scenario.name, "exp1", "{name}");
        }
    }

    /// The shipped simulator configuration, loaded on a copy of its scenario whose `[controller]` table
    /// gains `lines`.
    fn load_with_controller(lines: &str) -> Result<Loaded> {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml");
        let text = std::fs::read_to_string(&shipped).unwrap();
        let named = Config::parse(&text).unwrap().scenario;
        let scenario = std::fs::read_to_string(shipped.parent().unwrap().join(&named)).unwrap();
        assert!(
            scenario.contains("\n[controller]\n"),
            "the scenario has a [controller] table"
        );
        let scenario = scenario.replacen("\n[controller]\n", &format!("\n[controller]\n{lines}\n"), 1);
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("mission.toml"), scenario).unwrap();
        let line = format!("scenario = \"{}\"", named.display());
        assert!(text.contains(&line), "{line}");
        let config = text.replacen(&line, "scenario = \"mission.toml\"", 1);
        std::fs::write(dir.path().join("sim.toml"), config).unwrap();
        Config::load(&dir.path().join("sim.toml"))
    }

    /// A scenario that asks for the payload estimate is taken, and the setup the runtime builds from it
    /// gives the estimator, starting at the model's payload; without the key there is none.
    #[test]
    fn a_scenario_estimating_the_payload_is_taken() {
        let loaded = load_with_controller("estimate_payload = true").unwrap();
        assert!(loaded.scenario.controller.estimate_payload);
        let setup = Setup::new(&loaded.scenario).unwrap();
        let estimator = setup.payload_estimator().unwrap().expect("an estimator");
        assert_eq!(estimator.payload_params(), setup.model.team.payload);
        let fixed = load_with_controller("estimate_payload = false").unwrap();
        assert!(Setup::new(&fixed.scenario)
            .unwrap()
            .payload_estimator()
            .unwrap()
            .is_none());
    }

    /// Mass bounds the estimator could not keep are refused when the configuration loads, naming the key.
    #[test]
    fn bad_payload_mass_bounds_are_refused_by_key() {
        for (bounds, key) in [
            ("[0.0, 1.0]", "key `controller.payload_mass_bounds[0]`"),
            ("[20.0, 10.0]", "key `controller.payload_mass_bounds[1]`"),
            // The model's 5 kg outside them: the estimate starts there.
            ("[6.0, 30.0]", "key `controller.payload_mass`"),
        ] {
            let lines = format!("estimate_payload = true\npayload_mass_bounds = {bounds}");
            let e = format!("{:#}", load_with_controller(&lines).err().unwrap());
            assert!(e.contains(key), "{bounds}: {e}");
        }
    }

    /// Every key a configuration has, the optional ones included. The joint gains are zero and
    /// `damping_kd` tiny so that `safety.max_kp` and `max_kd` can take their smallest values.
    const EVERY_KEY: &str = r#"
scenario = "exp1.toml"
[runtime]
wbc_hz = 500.0
stand_up_kp = 0.0
stand_up_kd = 0.0
[safety]
damping_kd = 1e-6
plan_damp_ms = 5000.0
[[robot]]
name = "robot1"
interface = "lo"
domain = 1
contact_force = 20.0
rolling_radius_m = 0.022
touchdown_settle_s = 0.12
[robot.pose]
topic = "rt/pose"
kind = "pose_stamped"
frame_origin_m = [1.0, 2.0, 0.0]
frame_yaw_rad = 0.5
tracked_point_m = [0.2, 0.0, 0.1]
position_std_m = 0.01
heading_std_rad = 0.02
timeout_s = 0.5
[robot.gains]
kp_com = [100.0, 100.0, 200.0]
kd_com = [20.0, 20.0, 30.0]
kp_rot = [300.0, 300.0, 200.0]
kd_rot = [30.0, 30.0, 22.5]
kp_swing = 400.0
kd_swing = 40.0
kd_stance = 0.0
kp_swing_joint = 0.0
kd_swing_joint = 0.0
[[robot]]
name = "robot2"
interface = "lo"
domain = 2
"#;

    /// `EVERY_KEY` with every default written out: robot 2 copies robot 1's optional keys.
    fn every_key() -> toml::Value {
        let mut doc = toml::Value::try_from(Config::parse(EVERY_KEY).unwrap()).unwrap();
        let robots = doc["robot"].as_array_mut().unwrap();
        let mut second = robots[0].clone();
        second["name"] = "robot2".into();
        second["domain"] = 2.into();
        robots[1] = second;
        doc
    }

    /// `doc` with the value at `path` replaced by `v` (an integer if the key holds one), parsed.
    fn parse_with(doc: &toml::Value, path: &str, v: f64) -> Result<Config> {
        let mut doc = doc.clone();
        let value = value_at(&mut doc, path).unwrap_or_else(|| panic!("no `{path}`"));
        *value = if value.is_integer() {
            toml::Value::Integer(v as i64)
        } else {
            toml::Value::Float(v)
        };
        Config::parse(&toml::to_string(&doc).unwrap())
    }

    /// The table of ranges covers every number of a configuration, and each range is enforced: a value
    /// just outside is refused, naming the key and the range; the bound itself is taken.
    #[test]
    fn every_key_is_bounded_and_its_range_enforced() {
        let doc = every_key();
        let config = Config::parse(&toml::to_string(&doc).unwrap()).unwrap();
        let rows = config.bounds();
        let paths = number_paths(&doc);
        let keys: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
        for path in &paths {
            assert!(
                keys.contains(&path.as_str()),
                "`{path}` has no range in Config::bounds"
            );
        }
        assert_eq!(keys.len(), paths.len(), "{keys:?}");
        let step = |b: f64| 1e-6 * b.abs().max(1.0);
        let mut refused = 0;
        for (key, _, range) in rows {
            let integer = value_at(&mut doc.clone(), &key).is_some_and(|v| v.is_integer());
            let unit = |b: f64| if integer { 1.0 } else { step(b) };
            for (bound, open, out) in [(range.lo, range.lo_open, -1.0), (range.hi, range.hi_open, 1.0)] {
                let outside = if open { bound } else { bound + out * unit(bound) };
                // An unsigned key cannot be written below zero: serde refuses it.
                if !(integer && outside < 0.0) {
                    let e = format!("{:#}", parse_with(&doc, &key, outside).unwrap_err());
                    assert!(
                        e.starts_with(&format!("key `{key}`: ")) && e.contains(&format!("outside {range}")),
                        "{key} = {outside}: {e}"
                    );
                    refused += 1;
                }
                let inside = if open { bound - out * unit(bound) } else { bound };
                if let Err(e) = parse_with(&doc, &key, inside) {
                    panic!("{key} = {inside}: {e:#}");
                }
            }
        }
        assert!(refused > 100, "{refused}");
    }

    /// A timeout that `Duration` arithmetic could not hold (huge, negative, not a number) is refused with
    /// the key, not a panic.
    #[test]
    fn huge_and_negative_timeouts_are_refused() {
        let doc = every_key();
        for key in [
            "runtime.connect_timeout_s",
            "runtime.stand_up_s",
            "runtime.settle_s",
            "runtime.nmpc_budget_ms",
            "runtime.stall_limit_ms",
            "safety.stale_ms",
            "safety.plan_hold_ms",
            "safety.plan_damp_ms",
            "robot[0].touchdown_settle_s",
            "robot[1].pose.timeout_s",
        ] {
            for v in [1e300, -1.0, f64::INFINITY, f64::NAN] {
                let e = format!("{:#}", parse_with(&doc, key, v).unwrap_err());
                assert!(
                    e.starts_with(&format!("key `{key}`: ")) && e.contains(" is outside "),
                    "{e}"
                );
                assert!(e.len() < 200, "{e}");
            }
        }
        let e = format!(
            "{:#}",
            parse_with(&doc, "runtime.nmpc_budget_ms", 20.0).unwrap_err()
        );
        assert_eq!(
            e,
            "key `runtime.nmpc_budget_ms`: 20 is outside [1, 16.6] (inside the NMPC's 16.7 ms period)"
        );
        let e = format!(
            "{:#}",
            parse_with(&doc, "runtime.connect_timeout_s", 1e300).unwrap_err()
        );
        assert_eq!(e, "key `runtime.connect_timeout_s`: 1e300 is outside (0, 60] (s)");
    }

    #[test]
    fn loopback_has_an_address_and_unknown_interfaces_are_named() {
        assert_eq!(interface_address("lo").unwrap(), Ipv4Addr::LOCALHOST);
        let e = format!("{:#}", interface_address("nonexistent0").unwrap_err());
        assert!(e.contains("nonexistent0") && e.contains("lo"), "{e}");
    }
}
