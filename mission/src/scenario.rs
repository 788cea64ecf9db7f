//! Scenario files (TOML, `host-sim/scenarios/`): the task, what the controller believes, the truth the plant
//! integrates, obstacles and pushes. Every key is documented in the README; unknown keys are refused, and
//! every check names the key it is about.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::Path;
use tandem_core::math::vec3::V3;
use tandem_core::model::friction::FrictionParams;
use tandem_core::model::problem::{ModelParams, MAX_OBSTACLES};
use tandem_core::model::srb::SrbParams;
use tandem_core::model::team::{Integrator, TeamParams, BODIES};
use tandem_core::robot::RobotDescription;

/// Payload inertia of the reference formulation's 5 kg payload (kg m², body-frame diagonal).
const PAYLOAD_INERTIA_5KG: [f64; 3] = [0.0542, 0.2833, 0.3042];

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Seeds sensor noise (and nothing else: without noise a run is deterministic anyway).
    #[serde(default)]
    pub seed: u64,
    /// Desired speed along the line (m/s).
    pub v_des: f64,
    /// Safety distance of the barrier functions (m).
    pub d_thr: f64,
    /// Hand the NMPC the plant's payload state (motion capture) instead of reconstructing it.
    #[serde(default)]
    pub measure_payload: bool,
    /// Robot description: `go2` (default), `go1`, `a1`.
    #[serde(default)]
    pub robot: RobotName,
    pub start: Start,
    pub goal: Goal,
    #[serde(default)]
    pub gait: Gait,
    #[serde(default)]
    pub controller: Controller,
    #[serde(default)]
    pub plant: Plant,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    #[serde(default)]
    pub pushes: Vec<Push>,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RobotName {
    #[default]
    Go2,
    Go1,
    A1,
}

impl RobotName {
    pub fn description(self) -> RobotDescription {
        match self {
            RobotName::Go2 => RobotDescription::go2(),
            RobotName::Go1 => RobotDescription::go1(),
            RobotName::A1 => RobotDescription::a1(),
        }
    }
}

/// The payload's start; robots 1 and 2 stand front and rear of it along `yaw`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Start {
    pub payload_xy: [f64; 2],
    #[serde(default)]
    pub yaw: f64,
}

/// Where the payload goes, and how close it must come for the team to stop there.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    pub payload_xy: [f64; 2],
    /// Once the reference has arrived and the payload is this close to the goal (m), the trot halts and
    /// both robots stand on all feet holding the payload there; zero never halts (the team trots in place
    /// at the goal, as the estimator's drift tests want).
    #[serde(default = "default_goal_tolerance")]
    pub tolerance_m: f64,
}

/// The default goal tolerance (m): the SRB closed loop ends within 0.4 mm of the goal in every shipped
/// scenario; 5 cm leaves room for a full-order plant and an estimator.
fn default_goal_tolerance() -> f64 {
    0.05
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Gait {
    /// Trot period (s), rounded to an even number of NMPC ticks.
    pub period_s: f64,
    /// Standing on all feet before the trot starts (s).
    pub stand_s: f64,
    /// Raibert gain on the velocity error (s).
    pub raibert_gain: f64,
    /// Largest foothold offset from its nominal point (m).
    pub reach_m: f64,
    /// Peak height of a swing foot above the line between lift-off and touchdown (m; full-order plants).
    pub swing_height_m: f64,
}

impl Default for Gait {
    fn default() -> Self {
        Gait {
            period_s: 0.4,
            stand_s: 0.5,
            raibert_gain: 0.03,
            reach_m: 0.12,
            swing_height_m: 0.08,
        }
    }
}

/// `[controller] mode`: how the closed loop runs the NMPC.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SolveMode {
    #[default]
    Converged,
    Rti,
}

/// `[controller] dense_products`: which path the NMPC's dense products take
/// ([`tandem_core::math::gemm::Simd`]).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DenseProducts {
    /// The fastest this CPU runs (AVX2 + FMA where it has them).
    #[default]
    Auto,
    /// The portable path every target has: the same arithmetic on every machine, bit for bit (an x86_64
    /// run then equals an aarch64 or Cortex-M one).
    Portable,
}

impl DenseProducts {
    /// The path on this machine.
    pub fn simd(self) -> tandem_core::math::gemm::Simd {
        match self {
            DenseProducts::Auto => tandem_core::math::gemm::Simd::detect(),
            DenseProducts::Portable => tandem_core::math::gemm::Simd::Portable,
        }
    }
}

/// `[controller] fz_max`: the NMPC's normal-force bound per stance foot, in N (`150.0`, the paper's) or
/// `"motors"`: what the robot's motors push at its home pose
/// ([`RobotDescription::home_normal_force_capacity`], 248 N for the Go2). A model that knows a heavy
/// payload plans the forces it needs; a bound below the motors' then stops it short of what the robot can
/// do, and one above them plans forces the WBC cannot apply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ForceBound {
    Newtons(f64),
    Motors,
}

impl ForceBound {
    /// The bound in N for a robot described by `desc`.
    pub fn newtons(self, desc: &RobotDescription) -> f64 {
        match self {
            ForceBound::Newtons(f) => f,
            ForceBound::Motors => desc.home_normal_force_capacity(),
        }
    }
}

/// What [`ForceBound`] takes, for its errors.
const FORCE_BOUND: &str = "a force in N or \"motors\"";

/// What the key and the command line (`tandem-sim sweep --fz-max`) take.
impl std::str::FromStr for ForceBound {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "motors" => Ok(ForceBound::Motors),
            _ => s
                .parse()
                .map(ForceBound::Newtons)
                .map_err(|_| format!("{s:?}: expected {FORCE_BOUND}")),
        }
    }
}

impl Serialize for ForceBound {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ForceBound::Newtons(f) => s.serialize_f64(*f),
            ForceBound::Motors => s.serialize_str("motors"),
        }
    }
}

impl<'de> Deserialize<'de> for ForceBound {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = ForceBound;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(FORCE_BOUND)
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<ForceBound, E> {
                Ok(ForceBound::Newtons(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ForceBound, E> {
                Ok(ForceBound::Newtons(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ForceBound, E> {
                Ok(ForceBound::Newtons(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ForceBound, E> {
                match v {
                    "motors" => Ok(ForceBound::Motors),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl Controller {
    /// The NMPC's mode from `mode` and `rti_steps`.
    pub fn nmpc_mode(&self) -> tandem_core::nmpc::Mode {
        match self.mode {
            SolveMode::Converged => tandem_core::nmpc::Mode::Converged,
            SolveMode::Rti => tandem_core::nmpc::Mode::RealTimeIteration {
                steps: self.rti_steps,
            },
        }
    }
}

/// What the NMPC believes, and how it is run.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Controller {
    pub payload_mass: f64,
    /// Body-frame inertia diagonal; by default the 5 kg payload's scaled by mass.
    pub payload_inertia: Option<[f64; 3]>,
    pub payload_mounts: [[f64; 3]; 2],
    pub robot_mount: [f64; 3],
    pub max_iter: usize,
    /// `converged` (every tick iterates to `tol` or `max_iter`) or `rti` (real-time iteration: after the
    /// first tick, `rti_steps` interior-point steps per tick from the shifted plan;
    /// [`tandem_core::nmpc::Mode`]).
    pub mode: SolveMode,
    /// With `mode = "rti"`: interior-point steps per tick (1 to `max_iter`).
    pub rti_steps: usize,
    /// `auto` or `portable` ([`DenseProducts`]).
    pub dense_products: DenseProducts,
    pub tol: f64,
    pub mu: f64,
    pub fz_max: ForceBound,
    /// Largest lead of the reference over the payload's progress (m).
    pub lead_m: f64,
    /// Added to `d_thr` in the NMPC's barrier rows (m): the barrier makes the NMPC's forward-Euler
    /// prediction safe, and the continuous plant strays from that prediction by a fraction of a millimetre
    /// per tick; a small tightening keeps the plant itself safe. Zero gives the paper's rows exactly.
    pub margin_m: f64,
    /// Estimate the payload's mass and centre online and hand the NMPC's model the mass each tick
    /// ([`tandem_core::control::payload`]); false keeps the paper's fixed model (`payload_mass`).
    pub estimate_payload: bool,
    /// The estimated mass stays within `[lo, hi]` (kg); `payload_mass` must lie within them.
    pub payload_mass_bounds: [f64; 2],
}

impl Default for Controller {
    fn default() -> Self {
        Controller {
            payload_mass: 5.0,
            payload_inertia: None,
            payload_mounts: [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]],
            robot_mount: [0.0, 0.0, 0.1],
            max_iter: 10,
            mode: SolveMode::Converged,
            rti_steps: 1,
            dense_products: DenseProducts::Auto,
            tol: 1e-8,
            mu: 0.6,
            fz_max: ForceBound::Newtons(150.0),
            lead_m: 0.25,
            margin_m: 0.01,
            estimate_payload: false,
            payload_mass_bounds: [1.0, 30.0],
        }
    }
}

/// The truth. Unset body keys take the controller's values.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    pub payload_mass: Option<f64>,
    pub payload_inertia: Option<[f64; 3]>,
    pub payload_mounts: Option<[[f64; 3]; 2]>,
    pub robot_mount: Option<[f64; 3]>,
    /// Integration substep (s); at most 1 ms.
    pub dt: Option<f64>,
    /// First-order lag of the applied GRFs (s), a stand-in for a whole-body controller.
    pub grf_lag_s: f64,
    /// Pure delay of the applied GRFs (s).
    pub grf_delay_s: f64,
    pub noise: Noise,
}

/// Standard deviations of white measurement noise on the robots' states.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    pub position_m: f64,
    pub angle_rad: f64,
    pub velocity_mps: f64,
    pub rate_radps: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    pub xy: [f64; 2],
    /// Physical radius (m): a body's CoM inside it is a collision, not just a margin breach.
    #[serde(default = "default_radius")]
    pub radius: f64,
}

fn default_radius() -> f64 {
    0.1
}

/// Bodies in state order, as scenario files and summaries name them (a team of another size names its
/// bodies here).
pub const BODY_NAMES: [&str; BODIES] = ["robot1", "robot2", "payload"];

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Body {
    Robot1,
    Robot2,
    Payload,
}

impl Body {
    /// Index in the state (robots 0, 1; payload 2).
    pub fn index(self) -> usize {
        match self {
            Body::Robot1 => 0,
            Body::Robot2 => 1,
            Body::Payload => 2,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Push {
    pub t0: f64,
    pub t1: f64,
    pub body: Body,
    /// World-frame force at the body's CoM (N).
    pub force: [f64; 3],
}

impl Push {
    /// Whether the push acts at scenario time `t` (s): from `t0` up to, not including, `t1`.
    pub fn acts_at(&self, t: f64) -> bool {
        t >= self.t0 && t < self.t1
    }
}

/// The world forces of `pushes` at scenario time `t` (s) on the three bodies' CoMs, in state order (robot 1,
/// robot 2, payload); overlapping pushes add.
pub fn pushes_at(pushes: &[Push], t: f64) -> [V3<f64>; BODIES] {
    let mut f = [V3::zeros(); BODIES];
    for p in pushes.iter().filter(|p| p.acts_at(t)) {
        for c in 0..3 {
            f[p.body.index()][c] += p.force[c];
        }
    }
    f
}

impl Scenario {
    /// Reads and checks a scenario file; errors name the file and the key.
    pub fn read(path: &Path) -> Result<Scenario> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in scenario {}", path.display()))
    }

    pub fn parse(text: &str) -> Result<Scenario> {
        let s: Scenario = parse_toml(text)?;
        s.validate()?;
        Ok(s)
    }

    /// Value checks serde cannot make, naming the key (also for scenarios built in code): every key in the
    /// range [`Scenario::bounds`] gives it, and the checks between keys. Whether a body starts inside an
    /// obstacle is checked by the run, which knows where the bodies stand.
    pub fn validate(&self) -> Result<()> {
        if self.obstacles.len() > MAX_OBSTACLES {
            bail!(
                "key `obstacles`: {} obstacles, this build's NMPC carries at most {MAX_OBSTACLES}",
                self.obstacles.len()
            );
        }
        for (key, v, range) in self.bounds() {
            range.check(&key, v)?;
        }
        let c = &self.controller;
        if c.mode == SolveMode::Converged && c.rti_steps != 1 {
            bail!("key `controller.rti_steps`: only with `controller.mode = \"rti\"`");
        }
        // The goal pose must be safe, or no run can end there.
        for (b, xy) in self.goal_pose().iter().enumerate() {
            for (i, o) in self.obstacles.iter().enumerate() {
                let d = dist(*xy, o.xy);
                if d < self.d_thr {
                    bail!(
                        "key `goal.payload_xy`: at the goal {} would stand {d:.3} m from obstacles[{i}], inside \
                         its d_thr = {} m margin: the team can never rest there safely",
                        BODY_NAMES[b],
                        self.d_thr
                    );
                }
            }
        }
        let c = &self.controller;
        let [lo, hi] = c.payload_mass_bounds;
        if c.estimate_payload && !(lo..=hi).contains(&c.payload_mass) {
            bail!(
                "key `controller.payload_mass`: {} kg is not within `controller.payload_mass_bounds` = [{lo}, {hi}]; \
                 the estimate starts at the model's mass and stays within the bounds",
                c.payload_mass
            );
        }
        let time_needed = dist(self.start.payload_xy, self.goal.payload_xy) / self.v_des + self.gait.stand_s;
        if time_needed > self.duration_s {
            bail!(
                "key `duration_s`: {} s is too short to reach the goal at v_des = {} m/s (needs at least \
                 {time_needed:.1} s)",
                self.duration_s,
                self.v_des
            );
        }
        Ok(())
    }

    /// Every numeric key of the scenario a run reads, with its value and the range it must lie in (the
    /// table of ranges; [`Scenario::validate`] checks them in this order). Absent optional keys are left
    /// out; `seed` takes any value. A range may depend on a key listed before it (`controller.rti_steps`
    /// on `controller.max_iter`, a push's `t1` on its `t0`).
    pub fn bounds(&self) -> Vec<(String, f64, KeyRange)> {
        use KeyRange as R;
        let mut rows: Vec<(String, f64, KeyRange)> = Vec::new();
        let mut one = |key: &str, v: f64, r: KeyRange| rows.push((key.to_string(), v, r));
        let world = R::within(1e3, "m: a mission's world; farther is a typo, not a course");
        one(
            "duration_s",
            self.duration_s,
            R::above(0.0, 3600.0, "s of simulated time: up to an hour"),
        );
        one(
            "v_des",
            self.v_des,
            R::above(0.0, 2.0, "m/s: a trot's speed; the paper walks at 0.3"),
        );
        one("d_thr", self.d_thr, R::closed(0.0, 5.0, "m"));
        for (k, v) in self.start.payload_xy.iter().enumerate() {
            one(&format!("start.payload_xy[{k}]"), *v, world);
        }
        one(
            "start.yaw",
            self.start.yaw,
            R::within(TAU, "rad: a turn either way"),
        );
        for (k, v) in self.goal.payload_xy.iter().enumerate() {
            one(&format!("goal.payload_xy[{k}]"), *v, world);
        }
        one(
            "goal.tolerance_m",
            self.goal.tolerance_m,
            R::closed(0.0, 1.0, "m; 0 never halts"),
        );
        let g = &self.gait;
        one(
            "gait.period_s",
            g.period_s,
            R::closed(0.1, 2.0, "s: at least 6 NMPC ticks, at most a slow walk's step"),
        );
        one("gait.stand_s", g.stand_s, R::closed(0.0, 60.0, "s"));
        one("gait.raibert_gain", g.raibert_gain, R::closed(0.0, 0.5, "s"));
        one(
            "gait.reach_m",
            g.reach_m,
            R::closed(0.0, 0.3, "m: within a Go2's stride (its legs are 0.43 m long)"),
        );
        one("gait.swing_height_m", g.swing_height_m, R::closed(0.0, 0.25, "m"));
        let c = &self.controller;
        // The controller's model: what the team is meant to carry; the plant's truth may be heavier (the
        // sweep's masses run to 20 kg by default).
        let model_mass = R::above(
            0.0,
            50.0,
            "kg: positive, and far beyond what two Go2s carry above 50",
        );
        let true_mass = R::above(
            0.0,
            100.0,
            "kg: positive; up to 100 kg, for sweeps past what the team carries",
        );
        let inertia = R::above(0.0, 100.0, "kg m², body-frame diagonal: positive");
        let payload_mount = R::within(2.0, "m, payload frame");
        let robot_mount = R::within(0.5, "m, trunk frame: a point on the robot");
        let mut body = |prefix: &str,
                        mass: Option<f64>,
                        mass_range: KeyRange,
                        payload_inertia: Option<[f64; 3]>,
                        payload_mounts: Option<[[f64; 3]; 2]>,
                        mount: Option<[f64; 3]>| {
            if let Some(m) = mass {
                one(&format!("{prefix}.payload_mass"), m, mass_range);
            }
            for (k, v) in payload_inertia.iter().flatten().enumerate() {
                one(&format!("{prefix}.payload_inertia[{k}]"), *v, inertia);
            }
            for (b, m) in payload_mounts.iter().flatten().enumerate() {
                for (k, v) in m.iter().enumerate() {
                    one(&format!("{prefix}.payload_mounts[{b}][{k}]"), *v, payload_mount);
                }
            }
            for (k, v) in mount.iter().flatten().enumerate() {
                one(&format!("{prefix}.robot_mount[{k}]"), *v, robot_mount);
            }
        };
        body(
            "controller",
            Some(c.payload_mass),
            model_mass,
            c.payload_inertia,
            Some(c.payload_mounts),
            Some(c.robot_mount),
        );
        let p = &self.plant;
        body(
            "plant",
            p.payload_mass,
            true_mass,
            p.payload_inertia,
            p.payload_mounts,
            p.robot_mount,
        );
        one(
            "controller.max_iter",
            c.max_iter as f64,
            R::closed(1.0, 100.0, "iterations per solve; the paper caps IPOPT at 10"),
        );
        one(
            "controller.rti_steps",
            c.rti_steps as f64,
            R::closed(
                1.0,
                c.max_iter as f64,
                "steps per tick, from 1 to `controller.max_iter`",
            ),
        );
        one(
            "controller.tol",
            c.tol,
            R::closed(
                1e-12,
                1e-2,
                "scaled KKT residual: finer is rounding, coarser is not converged",
            ),
        );
        one("controller.mu", c.mu, R::above(0.0, 1.5, "friction coefficient"));
        if let ForceBound::Newtons(f) = c.fz_max {
            one(
                "controller.fz_max",
                f,
                R::above(0.0, 1000.0, "N per foot: a standing Go2 puts about 40 N on each"),
            );
        }
        one("controller.lead_m", c.lead_m, R::above(0.0, 5.0, "m"));
        one("controller.margin_m", c.margin_m, R::closed(0.0, 0.5, "m"));
        let [lo, hi] = c.payload_mass_bounds;
        one("controller.payload_mass_bounds[0]", lo, model_mass);
        one(
            "controller.payload_mass_bounds[1]",
            hi,
            R::closed(lo, 50.0, "kg: from `controller.payload_mass_bounds[0]`"),
        );

        if let Some(dt) = p.dt {
            one(
                "plant.dt",
                dt,
                R::closed(
                    1e-5,
                    1e-3,
                    "s: the plant integrates at 1 kHz or finer; finer than 10 µs only slows it",
                ),
            );
        }
        one("plant.grf_lag_s", p.grf_lag_s, R::closed(0.0, 1.0, "s"));
        one(
            "plant.grf_delay_s",
            p.grf_delay_s,
            R::closed(0.0, 1.0, "s: the plant's delay line holds at most 1 s"),
        );
        let n = &p.noise;
        one("plant.noise.position_m", n.position_m, R::closed(0.0, 0.5, "m"));
        one("plant.noise.angle_rad", n.angle_rad, R::closed(0.0, 0.5, "rad"));
        one(
            "plant.noise.velocity_mps",
            n.velocity_mps,
            R::closed(0.0, 1.0, "m/s"),
        );
        one(
            "plant.noise.rate_radps",
            n.rate_radps,
            R::closed(0.0, 1.0, "rad/s"),
        );
        for (i, o) in self.obstacles.iter().enumerate() {
            for (k, v) in o.xy.iter().enumerate() {
                one(&format!("obstacles[{i}].xy[{k}]"), *v, world);
            }
            one(
                &format!("obstacles[{i}].radius"),
                o.radius,
                R::closed(0.0, 2.0, "m"),
            );
        }
        for (i, push) in self.pushes.iter().enumerate() {
            one(
                &format!("pushes[{i}].t0"),
                push.t0,
                R::closed(0.0, 3600.0, "s of scenario time"),
            );
            one(
                &format!("pushes[{i}].t1"),
                push.t1,
                R::closed(push.t0, 3600.0, "s: from the push's t0"),
            );
            for (k, v) in push.force.iter().enumerate() {
                one(
                    &format!("pushes[{i}].force[{k}]"),
                    *v,
                    R::within(
                        1000.0,
                        "N: seven times a Go2's weight (the sweep pushes with up to 300)",
                    ),
                );
            }
        }
        rows
    }

    /// Where robot 1, robot 2 and the payload stand in the plane at the goal, yaw along the line (as the
    /// reference puts them).
    pub fn goal_pose(&self) -> [[f64; 2]; 3] {
        let g = self.goal.payload_xy;
        let (dx, dy) = (g[0] - self.start.payload_xy[0], g[1] - self.start.payload_xy[1]);
        let yaw = if dx == 0.0 && dy == 0.0 { 0.0 } else { dy.atan2(dx) };
        let (sn, cs) = yaw.sin_cos();
        let c = &self.controller;
        core::array::from_fn(|b| {
            if b == 2 {
                return g;
            }
            let m = [
                c.payload_mounts[b][0] - c.robot_mount[0],
                c.payload_mounts[b][1] - c.robot_mount[1],
            ];
            [g[0] + cs * m[0] - sn * m[1], g[1] + sn * m[0] + cs * m[1]]
        })
    }

    /// What the NMPC believes: the robot from its description `desc` (its SRB `robot`), the payload from
    /// `[controller]`, the paper's weights and class-K gains.
    pub fn controller_model(
        &self,
        desc: &RobotDescription,
        robot: SrbParams,
        ts: f64,
    ) -> Result<ModelParams> {
        let c = &self.controller;
        let team = team(
            robot,
            c.robot_mount,
            c.payload_mass,
            c.payload_inertia,
            c.payload_mounts,
            ts,
        )?;
        let mut model = ModelParams::paper(team, self.d_thr + c.margin_m);
        model.friction = FrictionParams {
            mu: c.mu,
            fz_max: c.fz_max.newtons(desc),
        };
        model.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(model)
    }

    /// The true bodies: `[plant]` keys over the controller's.
    pub fn plant_team(&self, robot: SrbParams, ts: f64) -> Result<TeamParams> {
        let c = &self.controller;
        let p = &self.plant;
        let mass = p.payload_mass.unwrap_or(c.payload_mass);
        // A heavier payload of the same shape unless the file says otherwise.
        let inertia = p
            .payload_inertia
            .or(c.payload_inertia.map(|i| i.map(|v| v * mass / c.payload_mass)));
        team(
            robot,
            p.robot_mount.unwrap_or(c.robot_mount),
            mass,
            inertia,
            p.payload_mounts.unwrap_or(c.payload_mounts),
            ts,
        )
    }
}

fn team(
    robot: SrbParams,
    robot_mount: [f64; 3],
    mass: f64,
    inertia: Option<[f64; 3]>,
    payload_mounts: [[f64; 3]; 2],
    ts: f64,
) -> Result<TeamParams> {
    let inertia = inertia.unwrap_or(PAYLOAD_INERTIA_5KG.map(|v| v * mass / 5.0));
    Ok(TeamParams {
        robot,
        robot_mount: robot_mount.into(),
        payload: SrbParams::diagonal(mass, inertia)
            .map_err(|e| anyhow::anyhow!("payload of {mass} kg, inertia {inertia:?}: {e:?}"))?,
        payload_mounts: payload_mounts.map(V3::from),
        gravity: 9.81,
        ts,
        integrator: Integrator::Euler,
    })
}

pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Parses TOML text into `T` (a scenario, the Go2 runtime's configuration). An error names the key it is
/// about (``key `start.payload_xy`: invalid length 1, …``), or, when it is about none (text that is not
/// TOML, a duplicate key, a missing top-level key), the line and column where it was found. An array
/// longer than its key holds is refused too (the TOML deserializer fills a fixed-size array from the first
/// entries and drops the rest).
pub fn parse_toml<T: serde::de::DeserializeOwned + Serialize>(text: &str) -> Result<T> {
    let value: T = serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let path = e.path().to_string();
        let e = e.into_inner();
        // Some syntax errors come without a message (`name = ` and the end of the text).
        let message = match e.message().trim() {
            "" => "not valid TOML",
            m => m,
        };
        match e.span() {
            Some(span) if path == "." => {
                // 1-based, in characters, as the TOML parser's own report counts them.
                let before = &text.as_bytes()[..span.start.min(text.len())];
                let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
                let start = before.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
                let column = 1 + before[start..].iter().filter(|&&b| (b & 0xc0) != 0x80).count();
                anyhow::anyhow!("line {line}, column {column}: {message}")
            }
            _ => anyhow::anyhow!("key `{path}`: {message}"),
        }
    })?;
    if let (Ok(doc), Ok(read)) = (toml::from_str(text), toml::Value::try_from(&value)) {
        if let Some((key, found, held)) = longer_array(&doc, &read, String::new()) {
            bail!("key `{key}`: invalid length {found}, expected an array of length {held}");
        }
    }
    Ok(value)
}

/// The first array of `doc` (the text) longer than the same key's in `read` (what was read of it), with
/// both lengths.
fn longer_array(doc: &toml::Value, read: &toml::Value, path: String) -> Option<(String, usize, usize)> {
    match (doc, read) {
        (toml::Value::Array(d), toml::Value::Array(r)) if d.len() > r.len() => Some((path, d.len(), r.len())),
        (toml::Value::Array(d), toml::Value::Array(r)) => {
            (d.iter().zip(r).enumerate()).find_map(|(i, (d, r))| longer_array(d, r, format!("{path}[{i}]")))
        }
        (toml::Value::Table(d), toml::Value::Table(r)) => d.iter().find_map(|(k, d)| {
            let path = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            longer_array(d, r.get(k)?, path)
        }),
        _ => None,
    }
}

/// The value at `path` of `doc`, a key path as [`number_paths`] spells them (`robot[1].gains.kp_com[2]`);
/// `None` where `doc` has none.
pub fn value_at<'a>(doc: &'a mut toml::Value, path: &str) -> Option<&'a mut toml::Value> {
    let mut at = doc;
    for part in path.split('.') {
        let mut pieces = part.split('[');
        at = at.get_mut(pieces.next()?)?;
        for index in pieces {
            at = at.get_mut(index.strip_suffix(']')?.parse::<usize>().ok()?)?;
        }
    }
    Some(at)
}

/// The key paths of every number in `v`, spelled as the range errors spell them (`controller.max_iter`,
/// `obstacles[2].xy[0]`): what a table of ranges must cover, for its tests.
pub fn number_paths(v: &toml::Value) -> Vec<String> {
    fn walk(v: &toml::Value, path: String, out: &mut Vec<String>) {
        let join = |k: &str| {
            if path.is_empty() {
                k.to_string()
            } else {
                format!("{path}.{k}")
            }
        };
        match v {
            toml::Value::Integer(_) | toml::Value::Float(_) => out.push(path),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .for_each(|(i, x)| walk(x, format!("{path}[{i}]"), out)),
            toml::Value::Table(t) => t.iter().for_each(|(k, x)| walk(x, join(k), out)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(v, String::new(), &mut out);
    out
}

/// The values a key admits: from `lo` to `hi`, each bound included unless it is open; `why` gives the
/// unit and, where it is not obvious, the reason. Scenario files ([`Scenario::bounds`]) and the Go2
/// runtime's configuration check every numeric key with one; the error names the key, the value, the range
/// and the reason: ``key `controller.max_iter`: 1000 is outside [1, 100] (iterations per solve; …)``. NaN
/// lies in no range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyRange {
    pub lo: f64,
    pub lo_open: bool,
    pub hi: f64,
    pub hi_open: bool,
    pub why: &'static str,
}

impl KeyRange {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64, why: &'static str) -> KeyRange {
        KeyRange {
            lo,
            lo_open: false,
            hi,
            hi_open: false,
            why,
        }
    }

    /// `(lo, hi]`: above `lo`, up to `hi`.
    pub const fn above(lo: f64, hi: f64, why: &'static str) -> KeyRange {
        KeyRange {
            lo_open: true,
            ..KeyRange::closed(lo, hi, why)
        }
    }

    /// `[lo, hi)`: from `lo`, below `hi`.
    pub const fn below(lo: f64, hi: f64, why: &'static str) -> KeyRange {
        KeyRange {
            hi_open: true,
            ..KeyRange::closed(lo, hi, why)
        }
    }

    /// `[-m, m]`.
    pub const fn within(m: f64, why: &'static str) -> KeyRange {
        KeyRange::closed(-m, m, why)
    }

    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_open { v > self.lo } else { v >= self.lo };
        let below = if self.hi_open { v < self.hi } else { v <= self.hi };
        above && below
    }

    /// Bails naming `key`, `v` and the range unless the range contains `v`.
    pub fn check(&self, key: &str, v: f64) -> Result<()> {
        if self.contains(v) {
            return Ok(());
        }
        let why = if self.why.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.why)
        };
        bail!("key `{key}`: {} is outside {self}{why}", number(v, false))
    }
}

impl std::fmt::Display for KeyRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_open { '(' } else { '[' },
            number(self.lo, true),
            number(self.hi, true),
            if self.hi_open { ')' } else { ']' }
        )
    }
}

/// `x` for an error message: as written, in exponent form if very large or small (`1e300`, not 301 digits),
/// a bound (`round`) to three decimals (`16.667`, not 16.666666666666668).
fn number(x: f64, round: bool) -> String {
    let a = x.abs();
    if x != 0.0 && x.is_finite() && !(1e-4..1e6).contains(&a) {
        return format!("{x:e}");
    }
    let plain = format!("{x}");
    if !round || plain.len() <= 7 {
        return plain;
    }
    let r = format!("{x:.3}");
    r.trim_end_matches('0').trim_end_matches('.').to_string()
}
