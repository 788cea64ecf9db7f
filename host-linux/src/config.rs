//! The runtime's configuration file (TOML): the mission (a scenario file: obstacles, start, goal, payload
//! model, gait), the runtime's rates and start sequence, the safety limits, and per robot its network
//! interface, DDS domain, description and gains. Unknown keys are refused; errors name the key.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use tandem_core::control::safety::SafetyLimits;
use tandem_core::math::vec3::V3;
use tandem_core::wbc::WbcGains;
use tandem_mission::scenario::{RobotName, Scenario};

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

    fn values(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        let three =
            |name, v: &Option<[f64; 3]>| v.iter().flatten().map(move |x| (name, *x)).collect::<Vec<_>>();
        let one = |name, v: &Option<f64>| v.iter().map(move |x| (name, *x)).collect::<Vec<_>>();
        [
            three("kp_com", &self.kp_com),
            three("kd_com", &self.kd_com),
            three("kp_rot", &self.kp_rot),
            three("kd_rot", &self.kd_rot),
            one("kp_swing", &self.kp_swing),
            one("kd_swing", &self.kd_swing),
            one("kd_stance", &self.kd_stance),
            one("kp_swing_joint", &self.kp_swing_joint),
            one("kd_swing_joint", &self.kd_swing_joint),
        ]
        .into_iter()
        .flatten()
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
        let de = toml::Deserializer::new(text);
        let c: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            anyhow::anyhow!("key `{path}`: {}", e.into_inner().message().trim())
        })?;
        c.validate()?;
        Ok(c)
    }

    fn validate(&self) -> Result<()> {
        if self.robot.len() != 2 {
            bail!("key `robot`: a team is two robots, {} given", self.robot.len());
        }
        let r = &self.runtime;
        positive("runtime.wbc_hz", r.wbc_hz)?;
        if r.wbc_hz < 120.0 {
            bail!(
                "key `runtime.wbc_hz`: {} Hz is slower than twice the NMPC's 60 Hz",
                r.wbc_hz
            );
        }
        positive("runtime.connect_timeout_s", r.connect_timeout_s)?;
        non_negative("runtime.stand_up_s", r.stand_up_s)?;
        non_negative("runtime.stand_up_kp", r.stand_up_kp)?;
        non_negative("runtime.stand_up_kd", r.stand_up_kd)?;
        non_negative("runtime.settle_s", r.settle_s)?;
        let s = &self.safety;
        positive("safety.stale_ms", s.stale_ms)?;
        non_negative("safety.joint_margin_rad", s.joint_margin_rad)?;
        non_negative("safety.breach_depth_m", s.breach_depth_m)?;
        positive("safety.damping_kd", s.damping_kd)?;
        non_negative("safety.estimation_margin_m", s.estimation_margin_m)?;
        non_negative("safety.margin_sigmas", s.margin_sigmas)?;
        positive("safety.hold_position_std_m", s.hold_position_std_m)?;
        if self.robot[0].domain == self.robot[1].domain && self.robot[0].interface == self.robot[1].interface
        {
            bail!(
                "key `robot`: both robots on interface `{}` and domain {}: their rt/lowstate would mix",
                self.robot[0].interface,
                self.robot[0].domain
            );
        }
        for (i, robot) in self.robot.iter().enumerate() {
            if robot.domain > 232 {
                bail!(
                    "key `robot[{i}].domain`: {} is above DDS's largest domain id 232",
                    robot.domain
                );
            }
            if let Some(r) = robot.rolling_radius_m {
                non_negative(&format!("robot[{i}].rolling_radius_m"), r)?;
            }
            if let Some(t) = robot.touchdown_settle_s {
                non_negative(&format!("robot[{i}].touchdown_settle_s"), t)?;
            }
            if !robot.contact_force.is_finite() {
                bail!(
                    "key `robot[{i}].contact_force`: must be a number, is {}",
                    robot.contact_force
                );
            }
            if let Some(pose) = &robot.pose {
                pose.validate(&format!("robot[{i}].pose"))?;
            }
            for (name, v) in robot.gains.values() {
                non_negative(&format!("robot[{i}].gains.{name}"), v)?;
            }
        }
        Ok(())
    }
}

impl PoseSource {
    fn validate(&self, key: &str) -> Result<()> {
        if self.topic.is_empty() {
            bail!("key `{key}.topic`: must name a DDS topic");
        }
        for (name, v) in [
            ("frame_origin_m", self.frame_origin_m),
            ("tracked_point_m", self.tracked_point_m),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                bail!("key `{key}.{name}`: must be three numbers, is {v:?}");
            }
        }
        if !self.frame_yaw_rad.is_finite() {
            bail!(
                "key `{key}.frame_yaw_rad`: must be a number, is {}",
                self.frame_yaw_rad
            );
        }
        if let Some(v) = self.position_std_m {
            positive(&format!("{key}.position_std_m"), v)?;
        }
        if let Some(v) = self.heading_std_rad {
            positive(&format!("{key}.heading_std_rad"), v)?;
        }
        if self.kind == PoseKind::PoseStamped && self.position_std_m.is_none() {
            bail!("key `{key}.position_std_m`: a pose_stamped source has no covariance: give its accuracy");
        }
        positive(&format!("{key}.timeout_s"), self.timeout_s)?;
        Ok(())
    }
}

fn positive(key: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        bail!("key `{key}`: must be a positive number, is {v}");
    }
    Ok(())
}

fn non_negative(key: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        bail!("key `{key}`: must be a non-negative number, is {v}");
    }
    Ok(())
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

    #[test]
    fn loopback_has_an_address_and_unknown_interfaces_are_named() {
        assert_eq!(interface_address("lo").unwrap(), Ipv4Addr::LOCALHOST);
        let e = format!("{:#}", interface_address("nonexistent0").unwrap_err());
        assert!(e.contains("nonexistent0") && e.contains("lo"), "{e}");
    }
}
