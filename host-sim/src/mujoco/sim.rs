//! A thin wrapper over `mujoco-rs` for the team scene of [`super::scene`].
//!
//! [`TeamSim`] owns the compiled model and its data. Indices are looked up by name once, so nothing here
//! depends on how MuJoCo numbers `qpos`: joints are read and torques written in the **Unitree SDK order**
//! (FR, FL, RR, RL × hip, thigh, calf; the scene also lists the legs in that order, so MuJoCo's body,
//! `qpos` and actuator orders agree with it, but the wrapper does not rely on that).
//!
//! # Conventions of what is read
//!
//! - [`BodyState`]: a body frame's origin (world), its orientation as a quaternion `w, x, y, z` (body →
//!   world, MuJoCo's) and as a rotation matrix, the origin's velocity (world) and the angular velocity in
//!   **world** axes. MuJoCo's free joints keep the linear velocity in world axes and the angular velocity
//!   in the body's own axes; [`BodyState`] rotates the latter into the world.
//! - [`TeamSim::robot_srb_state`], [`TeamSim::payload_srb_state`]: tandem's SRB state
//!   `x = (p, θ, ṗ, ω)` of FORMULATION.md — CoM position (world), ZYX Euler angles roll, pitch, yaw with
//!   `R = Rz Ry Rx`, CoM velocity (world), angular velocity (world). A robot's SRB CoM is taken as the
//!   composite CoM **at the home pose**, fixed in the trunk at `com_base` ([`RobotDescription::srb`]):
//!   the same point the NMPC's mount offset `robot_mount` is measured from, so the SRB state's mount point
//!   `p + R m_R` is exactly the scene's mount. This ignores the legs' motion (a few millimetres while
//!   walking); [`TeamSim::robot_composite_com`] gives MuJoCo's true composite CoM of the robot's own bodies
//!   for comparison. The payload's SRB CoM is the `payload` frame's origin (its CoM).
//!
//! [`RobotDescription::srb`]: tandem_core::robot::RobotDescription::srb

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::MjtObjBase;

use super::scene::{names, SceneError, SceneParams};
use tandem_core::math::rotation::zyx_angles;
use tandem_core::math::vec3::{self, M3, V3};
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{state_offset, NX, PAYLOAD, ROBOTS};
use tandem_core::robot::{LEGS, NUM_JOINTS};

/// Why the simulator could not be made.
#[derive(Debug)]
pub enum SimError {
    /// The scene parameters were refused.
    Scene(SceneError),
    /// MuJoCo refused the model.
    Load(String),
    /// The model lacks an element the wrapper needs (a model not made by [`super::scene`]).
    Missing(String),
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimError::Scene(e) => write!(f, "{e}"),
            SimError::Load(e) => write!(f, "MuJoCo could not load the scene: {e}"),
            SimError::Missing(e) => write!(f, "the MuJoCo model has no {e}"),
        }
    }
}

impl std::error::Error for SimError {}

impl From<SceneError> for SimError {
    fn from(e: SceneError) -> Self {
        SimError::Scene(e)
    }
}

/// Pose and velocity of one body frame (see the module docs for the conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Frame origin, world, m.
    pub pos: V3<f64>,
    /// Orientation body → world, quaternion `w, x, y, z`.
    pub quat: [f64; 4],
    /// The same orientation as a rotation matrix (body → world).
    pub rot: M3<f64>,
    /// Velocity of the frame origin, world, m/s.
    pub lin_vel: V3<f64>,
    /// Angular velocity, world axes, rad/s.
    pub ang_vel: V3<f64>,
}

/// One robot's measured state: its base (trunk frame) and its joints in SDK order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotState {
    pub base: BodyState,
    /// Joint angles, SDK order (FR, FL, RR, RL × hip, thigh, calf), rad.
    pub q: [f64; NUM_JOINTS],
    /// Joint speeds, SDK order, rad/s.
    pub dq: [f64; NUM_JOINTS],
}

/// Addresses of one free body.
#[derive(Clone, Copy, Debug)]
struct FreeBody {
    body: usize,
    qpos: usize,
    dof: usize,
}

#[derive(Clone, Debug)]
struct RobotIds {
    root: FreeBody,
    /// Every body of the robot (trunk first, then the leg links).
    bodies: Vec<usize>,
    joint_qpos: [usize; NUM_JOINTS],
    joint_dof: [usize; NUM_JOINTS],
    actuator: [usize; NUM_JOINTS],
    foot_geom: [usize; 4],
}

/// The team in MuJoCo: two robots and the payload.
pub struct TeamSim {
    data: MjData<Box<MjModel>>,
    params: SceneParams,
    com_base: V3<f64>,
    robots: [RobotIds; ROBOTS],
    payload: FreeBody,
    floor: usize,
    key: usize,
}

impl TeamSim {
    /// Generates the scene of `params`, loads it and resets to the keyframe.
    pub fn new(params: &SceneParams) -> Result<Self, SimError> {
        let xml = params.to_mjcf()?;
        let model = MjModel::from_xml_string(&xml).map_err(|e| SimError::Load(e.to_string()))?;
        let com_base = params
            .robot
            .srb()
            .map_err(|_| SimError::Scene(SceneError::Invalid("robot description".into())))?
            .com_base;

        let id = |kind: MjtObjBase, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| SimError::Missing(format!("{kind:?} `{name}`")))
        };
        let joint = |name: &str| -> Result<(usize, usize), SimError> {
            let j = id(MjtObjBase::mjOBJ_JOINT, name)?;
            Ok((model.jnt_qposadr()[j] as usize, model.jnt_dofadr()[j] as usize))
        };
        let free = |body: &str, root: &str| -> Result<FreeBody, SimError> {
            let (qpos, dof) = joint(root)?;
            Ok(FreeBody {
                body: id(MjtObjBase::mjOBJ_BODY, body)?,
                qpos,
                dof,
            })
        };
        let mut robots = Vec::with_capacity(ROBOTS);
        for i in 0..ROBOTS {
            let root = free(&names::base(i), &names::root(i))?;
            let mut bodies = vec![root.body];
            let mut joint_qpos = [0; NUM_JOINTS];
            let mut joint_dof = [0; NUM_JOINTS];
            let mut actuator = [0; NUM_JOINTS];
            let mut foot_geom = [0; 4];
            for leg in LEGS {
                for (j, link) in names::JOINTS.iter().enumerate() {
                    let k = leg.motor_index(j);
                    (joint_qpos[k], joint_dof[k]) = joint(&names::joint(i, leg, j))?;
                    actuator[k] = id(MjtObjBase::mjOBJ_ACTUATOR, &names::motor(i, leg, j))?;
                    bodies.push(id(MjtObjBase::mjOBJ_BODY, &names::link(i, leg, link))?);
                }
                if let Some(foot) = model.name_to_id(MjtObjBase::mjOBJ_BODY, &names::link(i, leg, "foot")) {
                    bodies.push(foot);
                }
                foot_geom[leg.index()] = id(MjtObjBase::mjOBJ_GEOM, &names::foot(i, leg))?;
            }
            robots.push(RobotIds {
                root,
                bodies,
                joint_qpos,
                joint_dof,
                actuator,
                foot_geom,
            });
        }
        let payload = free(names::PAYLOAD, names::PAYLOAD_ROOT)?;
        let floor = id(MjtObjBase::mjOBJ_GEOM, names::FLOOR)?;
        let key = id(MjtObjBase::mjOBJ_KEY, names::HOME_KEY)?;
        let robots: [RobotIds; ROBOTS] = robots
            .try_into()
            .map_err(|_| SimError::Missing("robots".into()))?;

        let data = MjData::new(Box::new(model));
        let mut sim = TeamSim {
            data,
            params: params.clone(),
            com_base,
            robots,
            payload,
            floor,
            key,
        };
        sim.reset();
        Ok(sim)
    }

    /// Back to the keyframe (both robots standing at the home pose, mounts coincident, at rest), zero
    /// torques, zero applied wrenches, time 0; kinematics recomputed.
    pub fn reset(&mut self) {
        // The key exists: it was looked up by name when the model was loaded.
        let _ = self.data.reset_keyframe(self.key);
        self.data.forward();
    }

    /// Every robot's legs at joint angles `q` ([`LEGS`] order; e.g. folded, as a Go2 lies), both robots and
    /// the payload lowered by the home stand height less this pose's
    /// ([`RobotDescription::stand_height`](tandem_core::robot::RobotDescription::stand_height)): the feet
    /// just touch the floor and the mounts stay coincident (every body moves by the same height, the
    /// robots stay level). Everything at rest; kinematics recomputed.
    pub fn set_leg_pose(&mut self, q: &[[f64; 3]; 4]) {
        let robot = &self.params.robot;
        let drop = robot.home_stand_height() - robot.stand_height(q);
        let qpos = self.data.qpos_mut();
        for r in &self.robots {
            qpos[r.root.qpos + 2] -= drop;
            for leg in LEGS {
                for (j, &angle) in q[leg.index()].iter().enumerate() {
                    qpos[r.joint_qpos[leg.motor_index(j)]] = angle;
                }
            }
        }
        qpos[self.payload.qpos + 2] -= drop;
        self.data.qvel_mut().fill(0.0);
        self.data.forward();
    }

    /// One time step ([`SceneParams::timestep`]) with the current torques and applied wrenches.
    pub fn step(&mut self) {
        self.data.step();
    }

    /// `n` time steps.
    pub fn step_n(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    /// Recomputes every derived quantity (positions, velocities, contacts and their forces) for the
    /// current state without advancing time: call after writing `qpos`/`qvel` through [`Self::data_mut`].
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// The parameters the scene was made from.
    pub fn params(&self) -> &SceneParams {
        &self.params
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// MuJoCo's data, for anything this wrapper does not cover.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// MuJoCo's data, mutable (e.g. to set `qpos`/`qvel` by hand; call [`Self::forward`] after).
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// Sets robot `robot`'s (0 front, 1 rear) 12 joint torques, SDK order, N m. MuJoCo clamps them to
    /// the description's torque limits (the motors' `ctrlrange`).
    pub fn set_torques(&mut self, robot: usize, tau: &[f64; NUM_JOINTS]) {
        let act = self.robots[robot].actuator;
        let ctrl = self.data.ctrl_mut();
        for k in 0..NUM_JOINTS {
            ctrl[act[k]] = tau[k];
        }
    }

    /// Sets every robot's joint torques, robot by robot, each in SDK order, N m.
    pub fn set_all_torques(&mut self, tau: &[[f64; NUM_JOINTS]; ROBOTS]) {
        for (i, t) in tau.iter().enumerate() {
            self.set_torques(i, t);
        }
    }

    /// Applies (and holds until changed) a force and a torque, both world axes, at robot `robot`'s trunk
    /// body CoM (MuJoCo `xfrc_applied`).
    pub fn set_robot_wrench(&mut self, robot: usize, force: V3<f64>, torque: V3<f64>) {
        let b = self.robots[robot].root.body;
        self.set_body_wrench(b, force, torque);
    }

    /// Applies (and holds) a force and a torque, world axes, at the payload body's CoM.
    pub fn set_payload_wrench(&mut self, force: V3<f64>, torque: V3<f64>) {
        let b = self.payload.body;
        self.set_body_wrench(b, force, torque);
    }

    fn set_body_wrench(&mut self, body: usize, force: V3<f64>, torque: V3<f64>) {
        let w = &mut self.data.xfrc_applied_mut()[body];
        w[..3].copy_from_slice(force.as_slice());
        w[3..].copy_from_slice(torque.as_slice());
    }

    fn free_state(&self, f: FreeBody) -> BodyState {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let pos = V3::new(qpos[f.qpos], qpos[f.qpos + 1], qpos[f.qpos + 2]);
        let quat = normalized(&qpos[f.qpos + 3..f.qpos + 7]);
        let rot = quat_to_matrix(quat);
        let lin_vel = V3::new(qvel[f.dof], qvel[f.dof + 1], qvel[f.dof + 2]);
        let ang_local = V3::new(qvel[f.dof + 3], qvel[f.dof + 4], qvel[f.dof + 5]);
        BodyState {
            pos,
            quat,
            rot,
            lin_vel,
            ang_vel: vec3::mul(&rot, ang_local),
        }
    }

    /// Robot `robot`'s base and joints.
    pub fn robot_state(&self, robot: usize) -> RobotState {
        let r = &self.robots[robot];
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        RobotState {
            base: self.free_state(r.root),
            q: core::array::from_fn(|k| qpos[r.joint_qpos[k]]),
            dq: core::array::from_fn(|k| qvel[r.joint_dof[k]]),
        }
    }

    /// The payload body's frame (its origin is the payload's CoM).
    pub fn payload_state(&self) -> BodyState {
        self.free_state(self.payload)
    }

    /// Robot `robot`'s SRB state `(p, θ, ṗ, ω)` in tandem's convention, with the CoM at the home pose's
    /// composite CoM fixed in the trunk (see the module docs).
    pub fn robot_srb_state(&self, robot: usize) -> [f64; 12] {
        let b = self.robot_state(robot).base;
        let offset = vec3::mul(&b.rot, self.com_base);
        srb_state(
            &b,
            vec3::add(b.pos, offset),
            vec3::add(b.lin_vel, vec3::cross(b.ang_vel, offset)),
        )
    }

    /// The payload's SRB state `(p, θ, ṗ, ω)` in tandem's convention.
    pub fn payload_srb_state(&self) -> [f64; 12] {
        let b = self.payload_state();
        srb_state(&b, b.pos, b.lin_vel)
    }

    /// Every body's SRB state in FORMULATION.md's order: the robots, then the payload.
    pub fn team_srb_state(&self) -> [f64; NX] {
        let mut x = [0.0; NX];
        for i in 0..ROBOTS {
            x[state_offset(i)..state_offset(i) + NX_SRB].copy_from_slice(&self.robot_srb_state(i));
        }
        x[state_offset(PAYLOAD)..].copy_from_slice(&self.payload_srb_state());
        x
    }

    /// Relative orientation of robot `robot`'s trunk in the payload's frame, `R_Lᵀ R_i`: about the z axis
    /// only while the mount holds.
    pub fn relative_rotation(&self, robot: usize) -> M3<f64> {
        let r = self.robot_state(robot).base.rot;
        let l = self.payload_state().rot;
        vec3::mat_mul(&l.transpose(), &r)
    }

    /// Robot `robot`'s yaw relative to the payload (the mount's free rotation), rad: the yaw of
    /// [`Self::relative_rotation`].
    pub fn mount_yaw(&self, robot: usize) -> f64 {
        let r = self.relative_rotation(robot);
        r[(1, 0)].atan2(r[(0, 0)])
    }

    /// Angle between robot `robot`'s z axis and the payload's, rad: the mount's relative roll and pitch.
    pub fn mount_tilt(&self, robot: usize) -> f64 {
        let r = self.relative_rotation(robot);
        // The robot's z axis in the payload frame is the third column.
        (r[(0, 2)] * r[(0, 2)] + r[(1, 2)] * r[(1, 2)])
            .sqrt()
            .atan2(r[(2, 2)])
    }

    /// Distance between robot `robot`'s mount point and the payload's, m.
    pub fn mount_separation(&self, robot: usize) -> f64 {
        let d = vec3::sub(self.robot_mount_world(robot), self.payload_mount_world(robot));
        vec3::dot(d, d).sqrt()
    }

    /// MuJoCo's true composite CoM (world) of robot `robot`'s bodies at the current joint angles.
    pub fn robot_composite_com(&self, robot: usize) -> V3<f64> {
        let mass = self.model().body_mass();
        let xipos = self.data.xipos();
        let mut m = 0.0;
        let mut c = V3::<f64>::zeros();
        for &b in &self.robots[robot].bodies {
            m += mass[b];
            for k in 0..3 {
                c[k] += mass[b] * xipos[b][k];
            }
        }
        c.map(|ck| ck / m)
    }

    /// Total mass of robot `robot`'s bodies as compiled by MuJoCo, kg.
    pub fn robot_mass(&self, robot: usize) -> f64 {
        let mass = self.model().body_mass();
        self.robots[robot].bodies.iter().map(|&b| mass[b]).sum()
    }

    /// Mass of the payload as compiled by MuJoCo, kg.
    pub fn payload_mass(&self) -> f64 {
        self.model().body_mass()[self.payload.body]
    }

    /// Body ids: robot `robot`'s trunk.
    pub fn robot_body(&self, robot: usize) -> usize {
        self.robots[robot].root.body
    }

    /// Body id of the payload.
    pub fn payload_body(&self) -> usize {
        self.payload.body
    }

    /// Body ids of robot `robot`'s bodies (trunk first, then the leg links in SDK leg order).
    pub fn robot_bodies(&self, robot: usize) -> &[usize] {
        &self.robots[robot].bodies
    }

    /// World position of robot `robot`'s mount point (on the trunk: base frame `com_base + robot_mount`).
    pub fn robot_mount_world(&self, robot: usize) -> V3<f64> {
        let b = self.robot_state(robot).base;
        vec3::add(b.pos, vec3::mul(&b.rot, self.params.mount_base()))
    }

    /// World position of the payload's mount point for robot `robot` (`m_Li` in the payload frame).
    pub fn payload_mount_world(&self, robot: usize) -> V3<f64> {
        let b = self.payload_state();
        vec3::add(b.pos, vec3::mul(&b.rot, self.params.payload_mounts[robot]))
    }

    /// Foot sphere centres of robot `robot` (SDK leg order), world, m.
    pub fn foot_positions(&self, robot: usize) -> [V3<f64>; 4] {
        let xpos = self.data.geom_xpos();
        self.robots[robot].foot_geom.map(|g| V3::from(xpos[g]))
    }

    /// Ground reaction force on each of robot `robot`'s feet (SDK leg order FR, FL, RR, RL), world axes,
    /// N: the sum over the foot's contacts with the floor, zero in swing. Valid after a step or
    /// [`Self::forward`].
    pub fn foot_forces(&self, robot: usize) -> [V3<f64>; 4] {
        let feet = self.robots[robot].foot_geom;
        let mut out = [V3::zeros(); 4];
        for (c, contact) in self.data.contact().iter().enumerate() {
            let g = [contact.geom[0] as usize, contact.geom[1] as usize];
            let (leg, sign) = if g[0] == self.floor {
                // The contact force acts on geom 2 along the frame's normal (from geom 1 to geom 2).
                match feet.iter().position(|&f| f == g[1]) {
                    Some(l) => (l, 1.0),
                    None => continue,
                }
            } else if g[1] == self.floor {
                match feet.iter().position(|&f| f == g[0]) {
                    Some(l) => (l, -1.0),
                    None => continue,
                }
            } else {
                continue;
            };
            let f = self.data.contact_force(c);
            let fr = &contact.frame;
            for k in 0..3 {
                // Rows of `frame` are the contact axes (normal, tangent 1, tangent 2) in world.
                out[leg][k] += sign * (f[0] * fr[k] + f[1] * fr[3 + k] + f[2] * fr[6 + k]);
            }
        }
        out
    }
}

/// `(p, θ, ṗ, ω)` from a frame's rotation and angular velocity and the CoM's position and velocity.
fn srb_state(b: &BodyState, p: V3<f64>, v: V3<f64>) -> [f64; 12] {
    let th = zyx_angles(&b.rot);
    let mut x = [0.0; 12];
    x[..3].copy_from_slice(p.as_slice());
    x[3..6].copy_from_slice(th.as_slice());
    x[6..9].copy_from_slice(v.as_slice());
    x[9..].copy_from_slice(b.ang_vel.as_slice());
    x
}

fn normalized(q: &[f64]) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Rotation matrix (body → world) of a unit quaternion `w, x, y, z`.
pub fn quat_to_matrix(q: [f64; 4]) -> M3<f64> {
    let [w, x, y, z] = q;
    M3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}
