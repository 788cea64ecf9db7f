//! Robot descriptions as plain data: everything the controller knows about a quadruped's body.
//!
//! One [`RobotDescription`] per robot ([`RobotDescription::go2`], the default; [`RobotDescription::go1`],
//! [`RobotDescription::a1`]). The SRB parameters ([`RobotDescription::srb`]), the whole-body controller's
//! kinematic tree and the simulator's scene are all derived from it, so porting the stack to another
//! quadruped is one new description.
//!
//! # Units and frames
//!
//! SI throughout: m, kg, kg m², rad, N m, rad/s.
//!
//! - **Base frame**: the trunk body frame of the model file (MJCF body `base` for the Go2, URDF link `trunk`
//!   = `base` for the Go1 and A1): x forward, y left, z up, origin at the trunk body origin (not at the CoM).
//! - **Link frames**: the frame of each leg body, as in the model file. All bodies are unrotated in their
//!   parent at zero joint angle, so with joint angles `q = (q_hip, q_thigh, q_calf)`:
//!   - hip frame: origin `hip_pos` (base frame), rotation `Rx(q_hip)` (the hip/abduction joint turns about x);
//!   - thigh frame: origin `thigh_offset` in the hip frame (lateral, outward), rotation `Ry(q_thigh)`;
//!   - calf frame: origin `calf_offset` in the thigh frame (the knee, at the end of the thigh), rotation
//!     `Ry(q_calf)`;
//!   - foot: the contact sphere's centre at `foot_offset` in the calf frame, radius `foot_radius`.
//!
//!   A positive thigh angle swings the foot backwards (−x), a negative calf angle folds it forwards again;
//!   the home pose `(0, 0.9, −1.8)` puts the foot nearly under the hip.
//! - **Inertials**: mass, CoM in the link's own frame, and the full 3×3 inertia about the CoM with axes
//!   parallel to the link frame (rows `(ixx, ixy, ixz)`, `(ixy, iyy, iyz)`, `(ixz, iyz, izz)`, the URDF
//!   convention: off-diagonal entries are `−∫ x y dm` etc.).
//!
//! # Leg order
//!
//! Legs run FR, FL, RR, RL ([`LEGS`]), the order of the Unitree SDK's motor indices (FR hip/thigh/calf = 0, 1,
//! 2; FL = 3..5; RR = 6..8; RL = 9..11). MuJoCo models list bodies (and so `qpos`) FL, FR, RL, RR: anyone
//! mapping to or from a MuJoCo `qpos` must reorder.
//!
//! # Mirror symmetry
//!
//! Left legs are mirror images of right legs through the base x–z plane ([`Inertial::mirrored_y`]); rear hips
//! are mirror images of front hips through the y–z plane ([`Inertial::mirrored_x`]). Mirroring a leg maps a
//! hip angle `q_hip` to `−q_hip` and leaves the thigh and calf angles alone. The Go2 numbers are nevertheless
//! stored leg by leg exactly as the MJCF gives them (its quaternions are rounded to 6 digits, so its mirrored
//! legs agree only to ~1e-18 kg m², and a later check compares against that very file to 1e-9). The Go1 and
//! A1 legs are derived from the left-front leg by Unitree's own xacro sign rules ([`unitree_urdf_leg`]),
//! which reproduce their URDFs exactly.

use crate::math::dual::jacobian;
use crate::math::rotation::rotation;
use crate::math::scalar::Scalar;
use crate::math::vec3::{self, M3, V3};
use crate::model::srb::{SrbError, SrbParams};

/// Joints per leg (hip/abduction, thigh/hip-pitch, calf/knee).
pub const JOINTS_PER_LEG: usize = 3;
/// Actuated joints of a quadruped.
pub const NUM_JOINTS: usize = 4 * JOINTS_PER_LEG;

/// One leg. The discriminant is the leg's index in every per-leg array of this crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Leg {
    FR = 0,
    FL = 1,
    RR = 2,
    RL = 3,
}

/// All legs in the crate's (and the Unitree SDK's) order.
pub const LEGS: [Leg; 4] = [Leg::FR, Leg::FL, Leg::RR, Leg::RL];

impl Leg {
    /// Index into per-leg arrays (FR 0, FL 1, RR 2, RL 3).
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Left legs (FL, RL) sit at +y.
    pub const fn is_left(self) -> bool {
        matches!(self, Leg::FL | Leg::RL)
    }

    /// Front legs (FR, FL) sit at +x.
    pub const fn is_front(self) -> bool {
        matches!(self, Leg::FR | Leg::FL)
    }

    /// `+1` for left legs, `−1` for right legs: the sign of the leg's y coordinates.
    pub const fn side_sign(self) -> f64 {
        if self.is_left() {
            1.0
        } else {
            -1.0
        }
    }

    /// `+1` for front legs, `−1` for rear legs: the sign of the hip's x coordinate.
    pub const fn front_sign(self) -> f64 {
        if self.is_front() {
            1.0
        } else {
            -1.0
        }
    }

    /// The leg on the other side (FR ↔ FL, RR ↔ RL).
    pub const fn mirror(self) -> Leg {
        match self {
            Leg::FR => Leg::FL,
            Leg::FL => Leg::FR,
            Leg::RR => Leg::RL,
            Leg::RL => Leg::RR,
        }
    }

    /// Unitree SDK motor index of joint `joint` (0 hip, 1 thigh, 2 calf) of this leg.
    pub const fn motor_index(self, joint: usize) -> usize {
        JOINTS_PER_LEG * self.index() + joint
    }

    pub const fn name(self) -> &'static str {
        match self {
            Leg::FR => "FR",
            Leg::FL => "FL",
            Leg::RR => "RR",
            Leg::RL => "RL",
        }
    }
}

/// Mass properties of one rigid link, in the link's own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// kg.
    pub mass: f64,
    /// Centre of mass in the link frame, m.
    pub com: V3<f64>,
    /// Inertia about the CoM, axes parallel to the link frame, kg m² (symmetric).
    pub inertia: M3<f64>,
}

impl Inertial {
    /// From a URDF `<inertial>`: mass, `origin xyz`, and the six numbers `[ixx, iyy, izz, ixy, ixz, iyz]`.
    pub const fn from_urdf(mass: f64, com: V3<f64>, i: [f64; 6]) -> Self {
        let [ixx, iyy, izz, ixy, ixz, iyz] = i;
        Inertial {
            mass,
            com,
            inertia: M3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz),
        }
    }

    /// Mirror image through the link's x–z plane (`y → −y`): CoM y and the products `ixy`, `iyz` change sign.
    pub fn mirrored_y(&self) -> Self {
        let mut m = *self;
        m.com[1] = -m.com[1];
        for (r, c) in [(0, 1), (1, 0), (1, 2), (2, 1)] {
            m.inertia[(r, c)] = -m.inertia[(r, c)];
        }
        m
    }

    /// Mirror image through the link's y–z plane (`x → −x`): CoM x and the products `ixy`, `ixz` change sign.
    pub fn mirrored_x(&self) -> Self {
        let mut m = *self;
        m.com[0] = -m.com[0];
        for (r, c) in [(0, 1), (1, 0), (0, 2), (2, 0)] {
            m.inertia[(r, c)] = -m.inertia[(r, c)];
        }
        m
    }

    /// This link with `other` rigidly attached (lumped), `other` given in a frame whose origin is `origin`
    /// in this link's frame and whose axes are parallel to it — what a dynamics library does with a body on
    /// a fixed joint. The result is expressed in this link's frame. A massless `other` changes nothing.
    pub fn with_attached(&self, other: &Inertial, origin: V3<f64>) -> Self {
        let mass = self.mass + other.mass;
        if other.mass == 0.0 || mass.is_nan() || mass <= 0.0 {
            return *self;
        }
        let c2 = vec3::add(origin, other.com);
        let com = V3::from_fn(|i, _| (self.mass * self.com[i] + other.mass * c2[i]) / mass);
        let mut inertia = M3::zeros();
        for (m, c, i) in [
            (self.mass, self.com, &self.inertia),
            (other.mass, c2, &other.inertia),
        ] {
            let shifted = parallel_axis(i, m, vec3::sub(c, com));
            for r in 0..3 {
                for k in 0..3 {
                    inertia[(r, k)] += shifted[(r, k)];
                }
            }
        }
        Inertial {
            mass,
            com,
            inertia: symmetrized(&inertia),
        }
    }
}

/// Limits and passive dynamics of one joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSpec {
    /// Lower end of the range, rad.
    pub lower: f64,
    /// Upper end of the range, rad.
    pub upper: f64,
    /// Largest torque magnitude the actuator delivers, N m (symmetric: `[−limit, limit]`).
    pub torque_limit: f64,
    /// Largest speed, rad/s.
    pub velocity_limit: f64,
    /// Viscous damping, N m s/rad (as in the model file; the simulator's, not the real actuator's).
    pub damping: f64,
    /// Rotor inertia reflected to the joint, kg m² (MJCF `armature`; added to the joint's diagonal of the
    /// mass matrix by MuJoCo). Zero where the model file has none.
    pub armature: f64,
    /// Dry (Coulomb) friction, N m (MJCF `frictionloss`, URDF `friction`).
    pub friction: f64,
}

impl JointSpec {
    /// Whether `q` lies in `[lower, upper]`.
    pub fn contains(&self, q: f64) -> bool {
        self.lower <= q && q <= self.upper
    }

    /// How far `q` lies inside the range, rad: its distance to the nearer end (negative outside; NaN for a
    /// NaN `q`). The Go2 runtime faults below its `joint_margin_rad`.
    pub fn margin(&self, q: f64) -> f64 {
        // Not `f64::min`, which would answer the other operand for a NaN.
        let (below, above) = (q - self.lower, self.upper - q);
        if below < above {
            below
        } else {
            above
        }
    }

    /// `q` clamped into the range (NaN stays NaN).
    pub fn clamp(&self, q: f64) -> f64 {
        if q < self.lower {
            self.lower
        } else if q > self.upper {
            self.upper
        } else {
            q
        }
    }
}

/// One leg: kinematic chain, link inertials, joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegDescription {
    /// Hip (abduction) joint origin in the base frame, m.
    pub hip_pos: V3<f64>,
    /// Thigh joint origin in the hip frame (lateral offset, outward), m.
    pub thigh_offset: V3<f64>,
    /// Calf (knee) joint origin in the thigh frame (the end of the thigh), m.
    pub calf_offset: V3<f64>,
    /// Foot sphere centre in the calf frame (the end of the calf), m.
    pub foot_offset: V3<f64>,
    /// Hip link (turns with the hip joint), in the hip frame.
    pub hip: Inertial,
    /// Thigh link, in the thigh frame.
    pub thigh: Inertial,
    /// Calf link, in the calf frame. For the Go2 this includes the foot (the MJCF has no foot body).
    pub calf: Inertial,
    /// A separate foot body fixed to the calf, in the foot frame (origin at `foot_offset` in the calf frame,
    /// axes parallel to the calf frame), where the model file has one (Go1, A1 URDFs); `None` otherwise.
    pub foot: Option<Inertial>,
    /// Hip, thigh and calf joints.
    pub joints: [JointSpec; JOINTS_PER_LEG],
}

/// The home (nominal standing) pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HomePose {
    /// Height of the base-frame origin above the ground, m.
    pub base_height: f64,
    /// Joint angles (hip, thigh, calf) per leg, in [`LEGS`] order, rad.
    pub q: [[f64; JOINTS_PER_LEG]; 4],
}

/// A quadruped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotDescription {
    pub name: &'static str,
    /// Trunk, in the base frame.
    pub trunk: Inertial,
    /// Legs in [`LEGS`] order.
    pub legs: [LegDescription; 4],
    /// Radius of the foot contact spheres, m.
    pub foot_radius: f64,
    pub home: HomePose,
}

/// Position and orientation of a link frame in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Link → base rotation.
    pub rotation: M3<f64>,
    /// Link frame origin in the base frame, m.
    pub position: V3<f64>,
}

impl Pose {
    /// A point given in the link frame, in the base frame.
    pub fn transform(&self, p: V3<f64>) -> V3<f64> {
        vec3::add(self.position, vec3::mul(&self.rotation, p))
    }
}

/// Every frame of one leg at given joint angles, in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegFrames {
    pub hip: Pose,
    pub thigh: Pose,
    pub calf: Pose,
    /// Foot sphere centre, m.
    pub foot: V3<f64>,
}

/// Whole-body mass properties at some joint configuration, in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Composite {
    /// kg.
    pub mass: f64,
    /// Composite CoM in the base frame, m.
    pub com: V3<f64>,
    /// Composite inertia about `com`, base-frame axes, kg m².
    pub inertia: M3<f64>,
}

/// The single-rigid-body model derived from a description at its home pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DerivedSrb {
    /// Total mass and composite inertia about the composite CoM (base-frame axes).
    pub params: SrbParams,
    /// Composite CoM in the base frame, m (the SRB's body frame sits here, axes parallel to the base).
    pub com_base: V3<f64>,
}

impl Default for RobotDescription {
    fn default() -> Self {
        Self::go2()
    }
}

impl RobotDescription {
    /// One leg.
    pub fn leg(&self, leg: Leg) -> &LegDescription {
        &self.legs[leg.index()]
    }

    /// The joint of Unitree SDK motor index `motor` ([`Leg::motor_index`]; indices past the last wrap).
    pub fn joint(&self, motor: usize) -> &JointSpec {
        let motor = motor % NUM_JOINTS;
        &self.legs[motor / JOINTS_PER_LEG].joints[motor % JOINTS_PER_LEG]
    }

    /// Sum of every link mass: trunk, and per leg hip + thigh + calf (+ foot where the model has one). kg.
    pub fn total_mass(&self) -> f64 {
        let mut m = self.trunk.mass;
        for l in &self.legs {
            m += l.hip.mass + l.thigh.mass + l.calf.mass;
            if let Some(f) = &l.foot {
                m += f.mass;
            }
        }
        m
    }

    /// Every frame of `leg` at joint angles `q = (hip, thigh, calf)`, in the base frame (hand-written forward
    /// kinematics of the chain described in the module docs).
    pub fn leg_frames(&self, leg: Leg, q: [f64; 3]) -> LegFrames {
        let l = self.leg(leg);
        let r_hip = rotation(V3::new(q[0], 0.0, 0.0));
        let hip = Pose {
            rotation: r_hip,
            position: l.hip_pos,
        };
        let r_thigh = vec3::mat_mul(&r_hip, &rotation(V3::new(0.0, q[1], 0.0)));
        let thigh = Pose {
            rotation: r_thigh,
            position: hip.transform(l.thigh_offset),
        };
        let r_calf = vec3::mat_mul(&r_thigh, &rotation(V3::new(0.0, q[2], 0.0)));
        let calf = Pose {
            rotation: r_calf,
            position: thigh.transform(l.calf_offset),
        };
        let foot = calf.transform(l.foot_offset);
        LegFrames {
            hip,
            thigh,
            calf,
            foot,
        }
    }

    /// Foot sphere centre of `leg` in the base frame at joint angles `q`, m.
    ///
    /// Generic over [`Scalar`] so that dual numbers give the foot Jacobian from this same code; `f64` gives
    /// the value. Written out by hand: `p = p_hip + Rx(q₀)(t + Ry(q₁)(c + Ry(q₂) f))` with `t`, `c`, `f` the
    /// thigh, calf and foot offsets, and `Ry(q₁)Ry(q₂) = Ry(q₁ + q₂)`.
    pub fn foot_position<S: Scalar>(&self, leg: Leg, q: [S; 3]) -> V3<S> {
        let l = self.leg(leg);
        let (t, c, f) = (l.thigh_offset, l.calf_offset, l.foot_offset);
        let (s1, c1) = (q[1].sin(), q[1].cos());
        let q12 = q[1] + q[2];
        let (s12, c12) = (q12.sin(), q12.cos());
        // Point in the hip frame: t + Ry(q1) c + Ry(q1 + q2) f.
        let x = c1.scale(c[0]) + s1.scale(c[2]) + c12.scale(f[0]) + s12.scale(f[2]) + S::c(t[0]);
        let y = S::c(t[1] + c[1] + f[1]);
        let z = c1.scale(c[2]) - s1.scale(c[0]) + c12.scale(f[2]) - s12.scale(f[0]) + S::c(t[2]);
        let (s0, c0) = (q[0].sin(), q[0].cos());
        V3::new(
            x + S::c(l.hip_pos[0]),
            c0 * y - s0 * z + S::c(l.hip_pos[1]),
            s0 * y + c0 * z + S::c(l.hip_pos[2]),
        )
    }

    /// Contact point of `leg`'s foot in the base frame: the sphere's centre lowered by its radius along the
    /// base z axis (the lowest point when the base is level). m.
    pub fn foot_contact(&self, leg: Leg, q: [f64; 3]) -> V3<f64> {
        let p = self.foot_position(leg, q);
        V3::new(p[0], p[1], p[2] - self.foot_radius)
    }

    /// Foot contact points (sphere bottoms) in the base frame at the home joint angles, [`LEGS`] order, m.
    pub fn home_feet_base(&self) -> [V3<f64>; 4] {
        LEGS.map(|leg| self.foot_contact(leg, self.home.q[leg.index()]))
    }

    /// Base height at which the feet, at the home joint angles and with the base level, just touch flat
    /// ground (minus the mean contact-point z). For the Go2 this is about 0.288 m, above the MJCF keyframe's
    /// 0.27 m: in that keyframe the feet start about 18 mm into the floor.
    pub fn home_stand_height(&self) -> f64 {
        self.stand_height(&self.home.q)
    }

    /// Base height at which the feet, at joint angles `q` ([`LEGS`] order) and with the base level, just
    /// touch flat ground: minus the mean contact-point z. Where a robot that lies or crouches is, from
    /// its encoders alone.
    pub fn stand_height(&self, q: &[[f64; JOINTS_PER_LEG]; 4]) -> f64 {
        let z: f64 = LEGS
            .iter()
            .map(|&leg| self.foot_contact(leg, q[leg.index()])[2])
            .sum();
        -z / 4.0
    }

    /// Whole-body mass, CoM and inertia about that CoM at joint angles `q` ([`LEGS`] order), in the base
    /// frame: each link's inertia rotated into the base frame (`R I Rᵀ`) and moved to the composite CoM by the
    /// parallel-axis theorem, summed over every link.
    pub fn composite(&self, q: &[[f64; 3]; 4]) -> Composite {
        // (mass, CoM in base, inertia about own CoM in base axes) of every link.
        let mut links = [(0.0, V3::zeros(), M3::zeros()); 1 + 4 * 4];
        let mut n = 0;
        let mut push = |inertial: &Inertial, pose: &Pose| {
            let r = &pose.rotation;
            links[n] = (
                inertial.mass,
                pose.transform(inertial.com),
                vec3::mat_mul(&vec3::mat_mul(r, &inertial.inertia), &r.transpose()),
            );
            n += 1;
        };
        let identity = Pose {
            rotation: rotation(V3::zeros()),
            position: V3::zeros(),
        };
        push(&self.trunk, &identity);
        for leg in LEGS {
            let l = self.leg(leg);
            let fr = self.leg_frames(leg, q[leg.index()]);
            push(&l.hip, &fr.hip);
            push(&l.thigh, &fr.thigh);
            push(&l.calf, &fr.calf);
            if let Some(foot) = &l.foot {
                push(
                    foot,
                    &Pose {
                        rotation: fr.calf.rotation,
                        position: fr.foot,
                    },
                );
            }
        }
        let links = &links[..n];
        let mass: f64 = links.iter().map(|l| l.0).sum();
        let com = V3::from_fn(|i, _| links.iter().map(|l| l.0 * l.1[i]).sum::<f64>() / mass);
        let mut inertia = M3::zeros();
        for (m, c, i) in links {
            let shifted = parallel_axis(i, *m, vec3::sub(*c, com));
            for r in 0..3 {
                for k in 0..3 {
                    inertia[(r, k)] += shifted[(r, k)];
                }
            }
        }
        Composite {
            mass,
            com,
            inertia: symmetrized(&inertia),
        }
    }

    /// The largest normal force (N, along the base's z axis) `leg`'s foot can push at joint angles `q`
    /// with each of its joints within its torque limit. A ground force `f` at the foot needs the joint
    /// torques `Jᵀ f` (`J` the foot's Jacobian in the base frame), so a normal force `fz` needs `|J₂ⱼ| fz`
    /// of joint `j`: the weakest joint, relative to its lever, sets the bound. At the Go2's home pose the
    /// calf's lever is the shank's horizontal reach, and its 45.43 N m give 248 N.
    pub fn normal_force_capacity(&self, leg: Leg, q: [f64; 3]) -> f64 {
        let mut jac = [[0.0; 3]; 3];
        jacobian::<3, 3, 3, _>(|q| self.foot_position(leg, *q).into(), &q, &mut jac);
        let joints = &self.leg(leg).joints;
        (0..3)
            .map(|j| joints[j].torque_limit / jac[2][j].abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// [`Self::normal_force_capacity`] of the weakest leg at the home pose: what a model's normal-force bound
    /// per foot may ask of the motors of a robot standing as it walks.
    pub fn home_normal_force_capacity(&self) -> f64 {
        LEGS.iter()
            .map(|&leg| self.normal_force_capacity(leg, self.home.q[leg.index()]))
            .fold(f64::INFINITY, f64::min)
    }

    /// The single rigid body at the home pose: total mass, composite CoM in the base frame, and composite
    /// inertia about it (base-frame axes). Fails only if the description is not physical.
    pub fn srb(&self) -> Result<DerivedSrb, SrbError> {
        let c = self.composite(&self.home.q);
        Ok(DerivedSrb {
            params: SrbParams::new(c.mass, c.inertia)?,
            com_base: c.com,
        })
    }
}

// ---------------------------------------------------------------------------------------------------------
// Small f64 algebra the vector helpers of `vec3` do not have.
// ---------------------------------------------------------------------------------------------------------

fn symmetrized(a: &M3<f64>) -> M3<f64> {
    M3::from_fn(|i, j| 0.5 * (a[(i, j)] + a[(j, i)]))
}

/// `I + m (|d|² E − d dᵀ)`: an inertia about a body's CoM moved to a point at `−d` from that CoM.
fn parallel_axis(i: &M3<f64>, m: f64, d: V3<f64>) -> M3<f64> {
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    M3::from_fn(|r, c| i[(r, c)] + m * (if r == c { dd } else { 0.0 } - d[r] * d[c]))
}

mod go2;
mod unitree_urdf;

pub use unitree_urdf::{unitree_urdf_leg, unitree_urdf_robot, Attached, UrdfLegTemplate, MENAGERIE_HOME};

#[cfg(test)]
// The MJCF's joint limits (1.0472, 1.5708, ...) are compared verbatim; index loops read best over 3×3 matrices.
#[allow(clippy::approx_constant, clippy::needless_range_loop)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn all() -> [RobotDescription; 3] {
        [
            RobotDescription::go2(),
            RobotDescription::go1(),
            RobotDescription::a1(),
        ]
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    fn assert_vec(a: V3<f64>, b: V3<f64>, tol: f64, what: &str) {
        for k in 0..3 {
            assert!(
                close(a[k], b[k], tol),
                "{what}[{k}]: {} vs {} (tol {tol})",
                a[k],
                b[k]
            );
        }
    }

    fn assert_mat(a: &M3<f64>, b: &M3<f64>, tol: f64, what: &str) {
        for r in 0..3 {
            for c in 0..3 {
                assert!(
                    close(a[(r, c)], b[(r, c)], tol),
                    "{what}[({r}, {c})]: {} vs {} (tol {tol})",
                    a[(r, c)],
                    b[(r, c)]
                );
            }
        }
    }

    fn mirror_y(p: V3<f64>) -> V3<f64> {
        V3::new(p[0], -p[1], p[2])
    }

    #[test]
    fn leg_order_and_motor_indices() {
        assert_eq!(LEGS.map(Leg::index), [0, 1, 2, 3]);
        assert_eq!(LEGS.map(Leg::name), ["FR", "FL", "RR", "RL"]);
        assert_eq!(Leg::RR.motor_index(1), 7);
        assert_eq!(Leg::RL.motor_index(2), NUM_JOINTS - 1);
        assert_eq!(LEGS.map(Leg::mirror), [Leg::FL, Leg::FR, Leg::RL, Leg::RR]);
        assert_eq!(RobotDescription::default(), RobotDescription::go2());
    }

    #[test]
    fn go2_srb_mass_is_the_sum_of_link_masses() {
        let d = RobotDescription::go2();
        let by_hand = 6.921 + 4.0 * (0.678 + 1.152 + 0.241352);
        assert!(close(d.total_mass(), by_hand, 1e-12), "{}", d.total_mass());
        for d in all() {
            let srb = d.srb().expect("physical description");
            assert!(
                close(srb.params.mass, d.total_mass(), 1e-12),
                "{}: {} vs {}",
                d.name,
                srb.params.mass,
                d.total_mass()
            );
        }
    }

    #[test]
    fn total_masses_match_go2_md() {
        let go2 = RobotDescription::go2().total_mass();
        assert!(
            close(go2, 15.2, 0.05) && close(go2, 15.206408, 1e-12),
            "go2 {go2}"
        );
        let go1 = RobotDescription::go1().total_mass();
        assert!(
            close(go1, 13.1, 0.05)
                && close(
                    go1,
                    5.204 + 4.0 * (0.591 + 0.92 + 0.135862 + 0.06 + 3.0 * 0.089),
                    1e-12
                ),
            "go1 {go1}"
        );
        let a1 = RobotDescription::a1().total_mass();
        assert!(
            close(a1, 13.7, 0.05) && close(a1, 6.0 + 4.0 * (0.696 + 1.013 + 0.166 + 0.06), 1e-12),
            "a1 {a1}"
        );
    }

    #[test]
    fn go2_trunk_matches_go2_md() {
        let t = RobotDescription::go2().trunk;
        assert_eq!(t.mass, 6.921);
        assert_eq!(t.com, V3::new(0.021112, 0.0, -0.005366));
        let i = t.inertia;
        // GO2.md gives these rounded to 4-5 significant digits.
        for (got, want) in [
            (i[(0, 0)], 0.02448),
            (i[(1, 1)], 0.098077),
            (i[(2, 2)], 0.107),
            (i[(0, 1)], 1.2166e-4),
            (i[(0, 2)], 1.4849e-3),
            (i[(1, 2)], -3.12e-5),
        ] {
            assert!(close(got, want, 2e-7), "{got} vs {want}");
        }
        let leg = RobotDescription::go2().legs[0];
        assert_eq!(
            (leg.hip.mass, leg.thigh.mass, leg.calf.mass),
            (0.678, 1.152, 0.241352)
        );
    }

    #[test]
    fn composite_inertia_is_symmetric_positive_definite() {
        for d in all() {
            let srb = d.srb().expect("physical description");
            let i = srb.params.inertia_body;
            for r in 0..3 {
                for c in 0..3 {
                    assert_eq!(i[(r, c)], i[(c, r)], "{}: not symmetric", d.name);
                }
            }
            let m2 = i[(0, 0)] * i[(1, 1)] - i[(0, 1)] * i[(1, 0)];
            let det = i[(0, 0)] * (i[(1, 1)] * i[(2, 2)] - i[(1, 2)] * i[(2, 1)])
                - i[(0, 1)] * (i[(1, 0)] * i[(2, 2)] - i[(1, 2)] * i[(2, 0)])
                + i[(0, 2)] * (i[(1, 0)] * i[(2, 1)] - i[(1, 1)] * i[(2, 0)]);
            assert!(
                i[(0, 0)] > 0.0 && m2 > 0.0 && det > 0.0,
                "{}: not positive definite {:?}",
                d.name,
                i
            );
            // Triangle inequality of principal moments holds for any rigid body: each diagonal entry is
            // below the sum of the other two.
            assert!(
                i[(0, 0)] < i[(1, 1)] + i[(2, 2)]
                    && i[(1, 1)] < i[(0, 0)] + i[(2, 2)]
                    && i[(2, 2)] < i[(0, 0)] + i[(1, 1)]
            );
        }
    }

    /// The composite printed by `tools/mjcf_go2_inertials.py` (an independent pure-Python computation from
    /// the MJCF) agrees with `srb()`. MuJoCo 4.0.1 loading the same file (body masses, `xipos`, `ximat`,
    /// `body_inertia` at the home keyframe with the base at the origin) gives the same numbers to 1e-17.
    #[test]
    fn go2_srb_matches_the_python_extraction() {
        let srb = RobotDescription::go2().srb().expect("physical description");
        assert!(close(srb.params.mass, 15.206408000000003, 1e-12));
        assert_vec(
            srb.com_base,
            V3::new(-0.0021691216052525694, 0.0, -0.021406452922425545),
            1e-15,
            "com",
        );
        #[rustfmt::skip]
        let want = M3::new(
            0.17029035110332966, 0.00012165981636169838, -0.016474584207199418,
            0.00012165981636169838, 0.4837366419461956, -3.120047282548048e-05,
            -0.01647458420719942, -3.120047282548048e-05, 0.5353720744060803,
        );
        assert_mat(&srb.params.inertia_body, &want, 1e-14, "inertia");
    }

    /// Go2 home pose (0, 0.9, −1.8): thigh 0.213 m at 0.9 rad back, calf 0.213 m at −0.9 rad, so the foot
    /// centre is 2·0.213·cos 0.9 ≈ 0.2648 m (plus 1.6 mm from the foot's −2 mm x offset) below the hip, and
    /// 1.2 mm behind it; the contact point is 0.022 m lower, at −0.2884 m — about 18 mm below the keyframe's
    /// 0.27 m base height.
    #[test]
    fn go2_home_feet_are_under_the_hips() {
        let d = RobotDescription::go2();
        let feet = d.home_feet_base();
        for leg in LEGS {
            let hip = d.leg(leg).hip_pos;
            let centre = d.foot_position(leg, d.home.q[leg.index()]);
            let foot = feet[leg.index()];
            assert!(
                close(foot[0], hip[0], 0.002),
                "{}: foot x {} vs hip x {}",
                leg.name(),
                foot[0],
                hip[0]
            );
            assert!(
                close(foot[1], leg.side_sign() * (0.0465 + 0.0955), 1e-15),
                "{}: y {}",
                leg.name(),
                foot[1]
            );
            assert!(
                close(centre[2], -0.266372500302558, 1e-14),
                "{}: centre z {}",
                leg.name(),
                centre[2]
            );
            assert!(close(foot[2], centre[2] - 0.022, 1e-15));
            assert!(
                close(foot[2], -0.288372500302558, 1e-14),
                "{}: contact z {}",
                leg.name(),
                foot[2]
            );
        }
        assert_vec(
            feet[0],
            V3::new(0.19215678006345865, -0.142, -0.288372500302558),
            1e-14,
            "FR",
        );
        assert_vec(
            feet[3],
            V3::new(-0.1946432199365413, 0.142, -0.288372500302558),
            1e-14,
            "RL",
        );
        // Base height at which the home feet just touch the ground.
        assert!(close(d.home_stand_height(), 0.288372500302558, 1e-14));
        assert!(d.home_stand_height() > d.home.base_height);
    }

    #[test]
    fn home_pose_is_inside_the_joint_limits() {
        for d in all() {
            assert!(d.home.base_height > 0.2 && d.home.base_height < 0.35);
            for leg in LEGS {
                for (j, spec) in d.leg(leg).joints.iter().enumerate() {
                    let q = d.home.q[leg.index()][j];
                    assert!(
                        spec.contains(q),
                        "{} {} joint {j}: {q} outside [{}, {}]",
                        d.name,
                        leg.name(),
                        spec.lower,
                        spec.upper
                    );
                    assert!(spec.lower < spec.upper && spec.torque_limit > 0.0 && spec.velocity_limit > 0.0);
                    assert_eq!(spec.clamp(q), q);
                }
            }
        }
    }

    #[test]
    fn a_joint_margin_is_the_distance_to_the_nearer_end() {
        let calf = RobotDescription::go2().leg(Leg::FR).joints[2];
        assert!((calf.margin(-2.6227) - 0.1).abs() < 1e-12);
        assert!((calf.margin(-0.93776) - 0.1).abs() < 1e-12);
        assert!((calf.margin(-0.7) + 0.13776).abs() < 1e-12, "outside: negative");
        assert!(calf.margin(f64::NAN).is_nan());
        let d = RobotDescription::go2();
        for leg in LEGS {
            for k in 0..JOINTS_PER_LEG {
                assert_eq!(d.joint(leg.motor_index(k)), &d.leg(leg).joints[k]);
            }
        }
    }

    #[test]
    fn go2_joint_limits_follow_the_mjcf() {
        let d = RobotDescription::go2();
        for leg in LEGS {
            let j = d.leg(leg).joints;
            assert_eq!((j[0].lower, j[0].upper), (-1.0472, 1.0472));
            let thigh = if leg.is_front() {
                (-1.5708, 3.4907)
            } else {
                (-0.5236, 4.5379)
            };
            assert_eq!((j[1].lower, j[1].upper), thigh);
            assert_eq!((j[2].lower, j[2].upper), (-2.7227, -0.83776));
            assert_eq!(j.map(|s| s.torque_limit), [23.7, 23.7, 45.43]);
            assert_eq!(j.map(|s| s.velocity_limit), [30.1, 30.1, 15.70]);
            assert_eq!(
                j.map(|s| (s.damping, s.armature, s.friction)),
                [(2.0, 0.01, 0.2); 3]
            );
        }
    }

    /// Left legs are the right legs reflected through the x–z plane, and rear hips the front hips reflected
    /// through the y–z plane (Go2: to the rounding of the MJCF's quaternions; Go1/A1 calves are not
    /// mirrored by Unitree, so only the kinematics is checked there).
    #[test]
    fn mirrored_legs_are_mirror_images() {
        for d in all() {
            for leg in [Leg::FR, Leg::RR] {
                let (r, l) = (d.leg(leg), d.leg(leg.mirror()));
                assert_eq!(l.hip_pos, mirror_y(r.hip_pos));
                assert_eq!(l.thigh_offset, mirror_y(r.thigh_offset));
                assert_eq!(l.calf_offset, mirror_y(r.calf_offset));
                assert_eq!(l.foot_offset, mirror_y(r.foot_offset));
                assert_eq!(l.joints[1..], r.joints[1..]);
                assert_eq!(
                    (l.joints[0].lower, l.joints[0].upper),
                    (-r.joints[0].upper, -r.joints[0].lower)
                );
                for (a, b) in [(&l.hip, &r.hip), (&l.thigh, &r.thigh)] {
                    let m = b.mirrored_y();
                    assert_eq!(a.mass, m.mass);
                    assert_vec(a.com, m.com, 0.0, "com");
                    assert_mat(&a.inertia, &m.inertia, 1e-17, "inertia");
                }
            }
            let (front, rear) = (d.leg(Leg::FR), d.leg(Leg::RR));
            assert_eq!(
                rear.hip_pos,
                V3::new(-front.hip_pos[0], front.hip_pos[1], front.hip_pos[2])
            );
            let m = front.hip.mirrored_x();
            assert_vec(rear.hip.com, m.com, 0.0, "hip com");
            assert_mat(&rear.hip.inertia, &m.inertia, 1e-17, "hip inertia");
            assert_eq!(rear.thigh, front.thigh);
            assert_eq!(rear.calf, front.calf);
        }
        let go2 = RobotDescription::go2();
        for (a, b) in [(Leg::FL, Leg::FR), (Leg::RL, Leg::RR)] {
            let m = go2.leg(b).calf.mirrored_y();
            assert_vec(go2.leg(a).calf.com, m.com, 0.0, "calf com");
            assert_mat(&go2.leg(a).calf.inertia, &m.inertia, 1e-17, "calf inertia");
        }
        // Symmetric robot, symmetric body: the Go2's composite CoM is on the x–z plane.
        let srb = go2.srb().expect("physical description");
        assert!(srb.com_base[1].abs() < 1e-15);
    }

    /// The URDF-derived legs reproduce numbers the URDFs give for legs other than the left-front template.
    #[test]
    fn unitree_mirroring_reproduces_the_urdfs() {
        let a1 = RobotDescription::a1();
        // a1.urdf RR_hip and FR_thigh.
        let rr = a1.leg(Leg::RR);
        assert_eq!(rr.hip_pos, V3::new(-0.1805, -0.047, 0.0));
        assert_eq!(
            rr.hip,
            Inertial::from_urdf(
                0.696,
                V3::new(0.003311, -0.000635, 3.1e-05),
                [
                    0.000469246,
                    0.00080749,
                    0.000552929,
                    -9.409e-06,
                    3.42e-07,
                    4.66e-07
                ]
            )
        );
        assert_eq!(
            a1.leg(Leg::FR).thigh,
            Inertial::from_urdf(
                1.013,
                V3::new(-0.003237, 0.022327, -0.027326),
                [
                    0.005529065,
                    0.005139339,
                    0.001367788,
                    -4.825e-06,
                    0.000343869,
                    -2.2448e-05
                ]
            )
        );
        assert_eq!(a1.leg(Leg::FR).thigh_offset, V3::new(0.0, -0.0838, 0.0));
        // Go1: rotors lumped into their parents, as MuJoCo Menagerie's go1.xml also did for the thigh and
        // calf rotors (its FR hip: 0.68 kg at (−0.0049166, 0.00762615, −8.865e-05); thigh 1.009 kg at
        // (−0.00304722, 0.019315, −0.0305004), printed to 6 digits).
        let go1 = RobotDescription::go1();
        let fr = go1.leg(Leg::FR);
        assert!(close(fr.hip.mass, 0.68, 1e-15) && close(fr.thigh.mass, 1.009, 1e-15));
        assert_vec(
            fr.hip.com,
            V3::new(-0.0049166, 0.00762615, -8.865e-05),
            5e-8,
            "go1 FR hip com",
        );
        assert_vec(
            fr.thigh.com,
            V3::new(-0.00304722, 0.019315, -0.0305004),
            5e-8,
            "go1 FR thigh com",
        );
        assert!(close(go1.trunk.mass, 5.204 + 4.0 * 0.089, 1e-14));
        assert!(go1.trunk.com[1].abs() - 5.204 * 0.002 / go1.trunk.mass < 1e-15);
        assert_eq!(go1.leg(Leg::RL).hip_pos, V3::new(-0.1881, 0.04675, 0.0));
    }

    #[test]
    fn attaching_bodies_applies_the_parallel_axis_theorem() {
        // Two 1 kg point masses at x = ±0.5: 2 kg at the origin with Iyy = Izz = 2·0.25, Ixx = 0.
        let point = Inertial::from_urdf(1.0, V3::zeros(), [0.0; 6]);
        let left = Inertial {
            com: V3::new(-0.5, 0.0, 0.0),
            ..point
        };
        let both = left.with_attached(&point, V3::new(0.5, 0.0, 0.0));
        assert_eq!(both.mass, 2.0);
        assert_vec(both.com, V3::zeros(), 1e-16, "com");
        assert_mat(
            &both.inertia,
            &M3::new(0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.5),
            1e-16,
            "inertia",
        );
        let massless = Inertial::from_urdf(0.0, V3::repeat(1.0), [1.0; 6]);
        assert_eq!(left.with_attached(&massless, V3::repeat(1.0)), left);
    }

    /// Each leg's capacity loads its weakest joint, relative to its lever, to its limit and no joint past
    /// it, the torques from virtual work (central differences of the foot's height).
    #[test]
    fn normal_force_capacity_is_the_weakest_joints_by_virtual_work() {
        let d = RobotDescription::go2();
        for leg in LEGS {
            let q = d.home.q[leg.index()];
            // Virtual work: a normal force fz at the foot loads joint j with fz ∂z/∂q_j (central differences).
            let h = 1e-6;
            let lever = |j: usize| {
                let (mut qp, mut qm) = (q, q);
                qp[j] += h;
                qm[j] -= h;
                (d.foot_position(leg, qp)[2] - d.foot_position(leg, qm)[2]) / (2.0 * h)
            };
            let fz = d.normal_force_capacity(leg, q);
            let torques: [f64; 3] = core::array::from_fn(|j| (fz * lever(j)).abs());
            let limits = d.leg(leg).joints.map(|j| j.torque_limit);
            assert!(
                (0..3).all(|j| torques[j] <= limits[j] * (1.0 + 1e-6)),
                "{}",
                leg.name()
            );
            assert!(
                (0..3).any(|j| close(torques[j], limits[j], 1e-6)),
                "{}",
                leg.name()
            );
        }
        // The calf's 45.43 N m over the shank's reach at the home pose.
        let home = d.home_normal_force_capacity();
        assert!((200.0..350.0).contains(&home), "{home}");
    }

    /// `foot_position` differentiated by dual numbers against central differences of itself (a test-only
    /// check; the controller never uses finite differences).
    #[test]
    fn foot_jacobian_from_dual_numbers() {
        let d = RobotDescription::go2();
        let q = [0.1, 0.8, -1.6];
        for leg in LEGS {
            let mut jac = [[0.0; 3]; 3];
            let p = jacobian::<3, 3, 3, _>(|q| d.foot_position(leg, *q).into(), &q, &mut jac);
            assert_eq!(V3::from(p), d.foot_position(leg, q));
            let h = 1e-6;
            for k in 0..3 {
                let (mut qp, mut qm) = (q, q);
                qp[k] += h;
                qm[k] -= h;
                let (fp, fm) = (d.foot_position(leg, qp), d.foot_position(leg, qm));
                for r in 0..3 {
                    assert!(
                        close(jac[r][k], (fp[r] - fm[r]) / (2.0 * h), 1e-8),
                        "{} d{r}/dq{k}",
                        leg.name()
                    );
                }
            }
        }
    }

    proptest! {
        /// The closed-form `foot_position` and the frame-by-frame `leg_frames` agree, and a left leg at
        /// `(q₀, q₁, q₂)` is the mirror image of the right leg at `(−q₀, q₁, q₂)`.
        #[test]
        fn forward_kinematics_is_consistent_and_mirrored(
            q0 in -1.0f64..1.0, q1 in -1.5f64..3.4, q2 in -2.7f64..-0.84, which in 0usize..3,
        ) {
            let d = &all()[which];
            for leg in LEGS {
                let q = [q0, q1, q2];
                let fr = d.leg_frames(leg, q);
                let p = d.foot_position(leg, q);
                for k in 0..3 {
                    prop_assert!(close(fr.foot[k], p[k], 1e-15));
                }
                let m = d.foot_position(leg.mirror(), [-q0, q1, q2]);
                let want = mirror_y(p);
                for k in 0..3 {
                    prop_assert!(close(m[k], want[k], 1e-15), "{} {:?} vs {:?}", leg.name(), m, want);
                }
                // Thigh and calf lengths are preserved.
                let l = d.leg(leg);
                let knee_to_foot = vec3::sub(fr.foot, fr.calf.position);
                let len = |v: V3<f64>| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                prop_assert!(close(len(knee_to_foot), len(l.foot_offset), 1e-14));
                prop_assert!(close(len(vec3::sub(fr.calf.position, fr.thigh.position)), len(l.calf_offset), 1e-14));
            }
        }
    }
}
