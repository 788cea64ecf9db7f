//! State estimation of one robot: its SRB state `x = (p, θ, ṗ, ω)` (FORMULATION.md: CoM position and
//! velocity in the world, ZYX roll/pitch/yaw, angular velocity in the world) from what a Go2 measures —
//! the IMU's orientation quaternion, gyroscope and accelerometer, the joint encoders, and which feet the
//! gait has in stance.
//!
//! # The filter
//!
//! The usual one of the MIT Cheetah and Unitree's legged SDK examples, in its complementary-filter form:
//!
//! - **Orientation and ω** straight from the IMU: `R` from the quaternion (w, x, y, z; normalised), `θ`
//!   its ZYX angles, `ω = R ω_gyro` (the gyroscope reads the base's rate in the base frame).
//! - **Leg odometry.** Each settled stance foot's sphere centre is taken as fixed in the world (or rolling,
//!   below), so the foot Jacobian of [`dynamics`](crate::dynamics) gives `0 = J (v_b, ω_b, q̇)`, i.e. the
//!   world velocity of the base origin `v_odo,i = −(ω × (p_foot,i − p_base) + J_leg,i q̇_leg,i) =
//!   −J_i (0, ω_b, q̇)`, averaged over those feet. A foot is *settled* once it has been reported in stance
//!   for [`EstimatorParams::touchdown_settle`] (see *Touchdown* below); at the first update after
//!   [`SrbEstimator::new`], [`SrbEstimator::reset`] or [`SrbEstimator::clear`] every stance foot is (it
//!   landed unseen).
//! - **Velocity** of the base origin (world), predicted by the accelerometer and corrected toward leg
//!   odometry by a first-order complementary filter with time constant `τ_v`:
//!
//!   ```text
//!   aₖ  = R (f_imu − ω_b × (ω_b × r_imu)) + (0, 0, −g)       f_imu the specific force a − g, base axes
//!   v⁻  = vₖ₋₁ + dt · (aₖ₋₁ + aₖ) / 2                        (dt · aₖ right after new/reset)
//!   vₖ  = v⁻ + k_v (v_odo − v⁻),   k_v = dt / (τ_v + dt)       (no stance foot: vₖ = v⁻)
//!   ```
//!
//!   The low frequencies come from the legs (drift-free while the feet stick), the high ones from the IMU
//!   (smooth through impacts and stance switches). A constant accelerometer bias `b` leaves a velocity
//!   error `τ_v b`.
//! - **Position** of the base origin: `pₖ = pₖ₋₁ + dt · (vₖ₋₁ + vₖ) / 2`; its height is corrected toward what the stance feet
//!   imply on flat ground (sphere centres at `ground_height + foot_radius`), with time constant `τ_z`:
//!   `z += k_z (mean_i(ground_height + foot_radius − (p_foot,i − p_base)_z) − z)`, `k_z = dt / (τ_z + dt)`.
//!   The horizontal position is not observable and drifts with the velocity error.
//! - **Absolute pose** ([`SrbEstimator::fuse`]): fixes of the base's horizontal position and heading from
//!   a LiDAR odometry or any pose source, fused at the time they were taken, with a variance that grows
//!   between them ([`localization`]); the heading's correction is an offset added to the IMU's yaw
//!   ([`SrbEstimator::quaternion`] is the corrected orientation).
//! - **Output:** the SRB's CoM is the base-fixed point `c` = [`DerivedSrb::com_base`] (the composite CoM of
//!   the home pose, as the NMPC's model has it): `p = p_b + R c`, `ṗ = v_b + ω × R c`.
//!
//! The first update after [`SrbEstimator::new`] starts the velocity at the leg odometry (zero without a
//! stance foot), the height at the feet's and the horizontal position at zero; [`SrbEstimator::reset`]
//! sets all of it instead.
//!
//! With an [`EstimatorParams::rolling_radius`] `r` a stance foot's sphere rolls on the ground: its centre
//! moves with `ω_calf × (0, 0, r)` while the contact point sticks, and the odometry adds that velocity (0 by
//! default: a sphere held in place; the geometric foot radius is what MuJoCo's settled feet do, below).
//!
//! # Touchdown: the bias this filter had
//!
//! A landing foot is not yet still when its force sensor first reads contact: it arrives at about 0.9 m/s
//! down and, in the trot of tandem's gait, 0.2–0.4 m/s backwards, and the contact takes 20–40 ms to stop
//! it (it sinks into the soft contact and slides). Measured in MuJoCo on exp1's trot
//! (`host-sim/src/mujoco/odometry.rs`, the sphere centre's velocity from MuJoCo against the time since
//! the estimator first counted the foot in stance; mean x velocity, mm/s):
//!
//! ```text
//!                       0–10 ms   10–20 ms   20–40 ms   40–80 ms   80–120 ms   120–200 ms
//! trot in place (15 s)   −421      −157        −46        −7         −1          0 … +1
//! exp1 (25 s: walking    −235       −95        −21        +9        +14        +17 … +19
//!   0.28 m/s, in place)
//!   rolling, geometric r   +73       +33        +16       +13        +15        +18 … +20
//! ```
//!
//! Counted as a still foot, that motion reads as the base moving the other way: the estimate ran ahead of
//! MuJoCo's trunk (x drift per 5 s window of exp1, cm/s) by +3.4 … +3.8 trotting in place and +0.9 … +1.8
//! walking with 0.65 of the foot radius as rolling radius (the runtime's former default), +3.7 … +3.9 and
//! +1.9 … +2.9 with the geometric radius, +3.4 and −0.1 … −1.0 with none (the under-read rolling hiding
//! it while walking). That is the "walks backwards at the goal" of issue 12 (3.9 cm/s on the bridge).
//! Leaving each foot out of the odometry and the height for its first 40 ms in stance (the IMU carries
//! the velocity meanwhile) removes it; then the settled feet's centres do roll with the geometric radius
//! (the table's last rows), and with `r` = the foot radius the drift is 0.04 cm/s in place and
//! 0.3 cm/s walking (about 1 % of the 0.28 m/s walked: the contact's creep, and the part of the landing
//! after 40 ms). The 0.65 calibration of the rolling radius was compensating the touchdown bias while
//! walking; it is no longer wanted. 60 ms would leave 0.01 and 0.2 cm/s, at the cost of a third of a
//! 0.2 s stance without odometry.
//!
//! # Touchdown, vertically: the settle is 120 ms
//!
//! The same landing sinks the foot into the contact over its first 20 ms and then rebounds it (the
//! sphere centre's mean z velocity, mm/s, exp1 and exp2 in MuJoCo, the heavy payload alike):
//!
//! ```text
//!            0–10 ms   10–20 ms   20–40 ms   40–80 ms   80–120 ms   120–160 ms   160–200 ms
//! exp1        −859      −241        +59       +120        +47          +7           −6
//! exp2        −810      −244        +46       +109        +48         +10           −5
//! ```
//!
//! Counted as still after 40 ms, the rising foot reads as the base sinking: the vertical velocity came out
//! −42 / −38 mm/s on average walking exp1 (robot 1 / 2), −29 / −27 mm/s over exp2; 80 ms left −13 / −9,
//! 120 ms leaves −4 / +3 (`host-sim/tests/estimator_mujoco.rs`), the horizontal drift as good or better
//! (0.02 cm/s in place, 0.24–0.31 cm/s walking). Through the Go2 runtime that bias had the NMPC and the
//! WBCs see a team sinking at 4–5 cm/s that was not: exp2's 11.2 kg team slid sideways and fell past the
//! goal, where with MuJoCo's true vertical velocity put into the estimate, or the 120 ms settle, it held
//! (`tandem-sim run --plant mujoco --estimate`, the runtime's estimation in lockstep). While no settled
//! foot is down (the first 120 ms of each trot phase) the IMU carries the velocity alone.
//!
//! Neglected: the IMU's tangential acceleration `α × r_imu` (zero with the
//! IMU at the base origin, the default), slipping feet. The filter never panics: bad input is an [`EstimatorError`] and leaves the estimate
//! unchanged.
//!
//! [`DerivedSrb::com_base`]: crate::robot::DerivedSrb::com_base

use super::localization::{self, FixCorrection, FixRejection, Localization, LocalizationParams, PoseFix};
use crate::dynamics::{DynamicsError, Model, NQ, NV};
use crate::math::rotation::zyx_angles;
use crate::math::vec3::{self, V3};
use crate::robot::{RobotDescription, LEGS, NUM_JOINTS};

/// Size of the SRB state this estimator gives.
pub const NX_ESTIMATE: usize = 12;

/// Why the estimator refused an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimatorError {
    /// A measurement or state entry is NaN or infinite.
    NonFinite,
    /// The IMU quaternion's norm is off 1 by more than [`EstimatorParams::quaternion_tolerance`].
    NotUnitQuaternion,
    /// `dt` is not finite, not positive or above [`EstimatorParams::max_dt`].
    BadTimeStep,
    /// A parameter is out of range (negative or non-finite time constant, ...).
    BadParams,
    /// The robot description is not physical, or gravity not finite.
    Description,
    /// The kinematics refused the configuration (should not happen after the checks above).
    Dynamics(DynamicsError),
}

impl From<DynamicsError> for EstimatorError {
    fn from(e: DynamicsError) -> Self {
        EstimatorError::Dynamics(e)
    }
}

/// Tuning of [`SrbEstimator`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorParams {
    /// Time constant `τ_v` of the velocity's correction toward leg odometry, s (0: odometry alone while in
    /// stance).
    pub velocity_time_constant: f64,
    /// Time constant `τ_z` of the height's correction toward the stance feet, s (0: the feet's height alone).
    pub height_time_constant: f64,
    /// Height of the flat ground, m.
    pub ground_height: f64,
    /// Accelerometer position in the base frame, m (the centripetal term it sees is removed).
    pub imu_position: V3<f64>,
    /// Largest accepted time step, s.
    pub max_dt: f64,
    /// Largest accepted `| |q| − 1 |` of the IMU quaternion (it is used normalised).
    pub quaternion_tolerance: f64,
    /// Effective rolling radius of a stance foot, m: its sphere's centre moves with `ω_calf × (0, 0, r)`
    /// while the contact point sticks. 0 holds the centre in place; the geometric foot radius is pure
    /// rolling; a soft or slipping foot rolls less (an odometry calibration, like a wheel's effective
    /// radius). Walking feet roll: ignoring it under-reads the speed.
    pub rolling_radius: f64,
    /// Time a foot must have been reported in stance before it joins the leg odometry and the height
    /// correction, s (0: from its first stance sample; default 0.12). A foot landing is still moving while
    /// its force sensor already reads contact: it sinks, slides and rebounds until the contact has taken it
    /// (see the module docs for what that did to the estimate).
    pub touchdown_settle: f64,
    /// The fusion of an absolute pose source ([`SrbEstimator::fuse`]) and the growth of the position's
    /// uncertainty without one.
    pub localization: LocalizationParams,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        Self {
            velocity_time_constant: 0.05,
            height_time_constant: 0.1,
            ground_height: 0.0,
            imu_position: V3::zeros(),
            max_dt: 0.1,
            quaternion_tolerance: 1e-2,
            rolling_radius: 0.0,
            touchdown_settle: 0.12,
            localization: LocalizationParams::default(),
        }
    }
}

impl EstimatorParams {
    fn valid(&self) -> bool {
        let time_constant = |t: f64| t.is_finite() && t >= 0.0;
        time_constant(self.velocity_time_constant)
            && time_constant(self.height_time_constant)
            && self.ground_height.is_finite()
            && self.imu_position.iter().all(|v| v.is_finite())
            && self.max_dt.is_finite()
            && self.max_dt > 0.0
            && self.quaternion_tolerance.is_finite()
            && self.quaternion_tolerance > 0.0
            && self.quaternion_tolerance < 0.5
            && self.rolling_radius.is_finite()
            && self.rolling_radius >= 0.0
            && self.touchdown_settle.is_finite()
            && self.touchdown_settle >= 0.0
            && self.localization.valid()
    }
}

/// One sample of a Go2's sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorMeasurement {
    /// IMU orientation, base → world, as (w, x, y, z) (Unitree's `imu_state.quaternion` order).
    pub quaternion: [f64; 4],
    /// Gyroscope: the base's angular velocity in the base frame, rad/s.
    pub gyro: V3<f64>,
    /// Accelerometer: specific force `a − g` in the base frame (reads `+g` up when at rest), m/s².
    pub accel: V3<f64>,
    /// Joint angles by motor index (FR, FL, RR, RL × hip, thigh, calf), rad.
    pub q: [f64; NUM_JOINTS],
    /// Joint rates by motor index, rad/s.
    pub dq: [f64; NUM_JOINTS],
    /// Feet in stance, [`LEGS`] order.
    pub stance: [bool; 4],
}

/// A robot's whole-body state as the estimate has it, for the dynamics module and a whole-body
/// controller ([`SrbEstimator::body_state`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Configuration: the estimated base position, the corrected orientation (x, y, z, w), the joint angles.
    pub q: [f64; NQ],
    /// Velocity: the estimated base velocity in the base frame, the gyroscope, the joint rates.
    pub v: [f64; NV],
    /// The foot spheres' centres, world, [`LEGS`] order.
    pub feet: [V3<f64>; 4],
    /// The sample's stance feet.
    pub stance: [bool; 4],
    foot_radius: f64,
}

impl BodyState {
    /// The contact points (the spheres' bottoms on flat ground, world) of the stance feet, `None` for the
    /// others.
    pub fn stance_contacts(&self) -> [Option<V3<f64>>; 4] {
        core::array::from_fn(|l| {
            self.stance[l].then(|| vec3::sub(self.feet[l], V3::new(0.0, 0.0, self.foot_radius)))
        })
    }
}

/// The filter of the module docs for one robot. Statically sized and `Copy`.
#[derive(Clone, Copy, Debug)]
pub struct SrbEstimator {
    model: Model,
    com_base: V3<f64>,
    foot_radius: f64,
    gravity: f64,
    params: EstimatorParams,
    /// Base origin, world, m.
    p_base: V3<f64>,
    /// Base origin velocity, world, m/s.
    v_base: V3<f64>,
    /// Whether the position and velocity have been set (by `reset` or a first update).
    initialized: bool,
    state: [f64; NX_ESTIMATE],
    odometry: Option<V3<f64>>,
    /// The previous update's world acceleration of the base origin (trapezoidal prediction).
    a_prev: Option<V3<f64>>,
    /// Per foot ([`LEGS`] order), the time it has been reported in stance without a break, s (the
    /// current update's `dt` included; 0 in swing).
    stance_time: [f64; 4],
    /// Whether an update has succeeded since `new`, `reset` or `clear` (without one, a foot in stance
    /// has landed unseen, long enough ago: it counts as settled).
    seen: bool,
    /// The pose source's fusion: the estimator's clock, the position's uncertainty, the heading offset.
    localization: Localization,
    /// The last update's orientation (x, y, z, w): the IMU's, normalised and turned by the heading offset.
    quaternion: [f64; 4],
}

impl SrbEstimator {
    /// An estimator for `desc` under gravity `gravity` (m/s², along −z), its SRB CoM the description's
    /// [`srb`](RobotDescription::srb) `com_base`.
    pub fn new(
        desc: &RobotDescription,
        gravity: f64,
        params: EstimatorParams,
    ) -> Result<Self, EstimatorError> {
        if !params.valid() {
            return Err(EstimatorError::BadParams);
        }
        if !gravity.is_finite() || !desc.foot_radius.is_finite() {
            return Err(EstimatorError::Description);
        }
        let model = Model::new(desc, gravity).map_err(|_| EstimatorError::Description)?;
        let srb = desc.srb().map_err(|_| EstimatorError::Description)?;
        if !srb.com_base.iter().all(|v| v.is_finite()) {
            return Err(EstimatorError::Description);
        }
        Ok(Self {
            model,
            com_base: srb.com_base,
            foot_radius: desc.foot_radius,
            gravity,
            params,
            p_base: V3::zeros(),
            v_base: V3::zeros(),
            initialized: false,
            state: [0.0; NX_ESTIMATE],
            odometry: None,
            a_prev: None,
            stance_time: [0.0; 4],
            seen: false,
            localization: Localization::new(params.localization),
            quaternion: [0.0, 0.0, 0.0, 1.0],
        })
    }

    /// Restart from the SRB state `x = (p, θ, ṗ, ω)` (CoM, FORMULATION.md convention). The next update
    /// filters from there. Fails on a non-finite entry, leaving the estimator as it was.
    pub fn reset(&mut self, initial_state: &[f64; NX_ESTIMATE]) -> Result<(), EstimatorError> {
        if !initial_state.iter().all(|v| v.is_finite()) {
            return Err(EstimatorError::NonFinite);
        }
        let x = initial_state;
        let r = crate::math::rotation::rotation(V3::new(x[3], x[4], x[5]));
        let c = vec3::mul(&r, self.com_base);
        let omega = V3::new(x[9], x[10], x[11]);
        self.p_base = vec3::sub(V3::new(x[0], x[1], x[2]), c);
        self.v_base = vec3::sub(V3::new(x[6], x[7], x[8]), vec3::cross(omega, c));
        self.initialized = true;
        self.state = *x;
        self.odometry = None;
        self.a_prev = None;
        self.stance_time = [0.0; 4];
        self.seen = false;
        self.localization.restart();
        Ok(())
    }

    /// Forget the estimate: the next update starts as after [`SrbEstimator::new`].
    pub fn clear(&mut self) {
        self.p_base = V3::zeros();
        self.v_base = V3::zeros();
        self.initialized = false;
        self.state = [0.0; NX_ESTIMATE];
        self.odometry = None;
        self.a_prev = None;
        self.stance_time = [0.0; 4];
        self.seen = false;
        self.localization.restart();
    }

    /// The last estimate (the last successful update's or reset's).
    pub fn state(&self) -> &[f64; NX_ESTIMATE] {
        &self.state
    }

    /// The base origin's estimated position and velocity, world frame.
    pub fn base(&self) -> (V3<f64>, V3<f64>) {
        (self.p_base, self.v_base)
    }

    /// The last update's leg odometry (base origin velocity, world), `None` without a settled stance foot.
    pub fn odometry(&self) -> Option<V3<f64>> {
        self.odometry
    }

    /// The parameters.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// The orientation of the last update as the kinematics take it, (x, y, z, w): the IMU's, normalised,
    /// with the heading offset the pose source has found (what a whole-body controller must use too, so
    /// that its frame is the plan's).
    pub fn quaternion(&self) -> [f64; 4] {
        self.quaternion
    }

    /// The whole-body state of the last update with the encoders, gyroscope and stance of `m` (the sample
    /// it was given): the frame a whole-body controller must work in for its targets to be the plan's.
    pub fn body_state(&self, m: &EstimatorMeasurement) -> Result<BodyState, EstimatorError> {
        let mut q = [0.0; NQ];
        q[..3].copy_from_slice(self.p_base.as_slice());
        q[3..7].copy_from_slice(&self.quaternion);
        q[7..].copy_from_slice(&m.q);
        let kin = self.model.kinematics(&q)?;
        let mut v = [0.0; NV];
        v[..3].copy_from_slice(vec3::mul_t(&kin.base().rotation, self.v_base).as_slice());
        v[3..6].copy_from_slice(m.gyro.as_slice());
        v[6..].copy_from_slice(&m.dq);
        if !v.iter().all(|c| c.is_finite()) {
            return Err(EstimatorError::NonFinite);
        }
        Ok(BodyState {
            q,
            v,
            feet: LEGS.map(|l| kin.foot(l)),
            stance: m.stance,
            foot_radius: self.foot_radius,
        })
    }

    /// The pose source's fusion: clock, uncertainty, heading offset, counts.
    pub fn localization(&self) -> &Localization {
        &self.localization
    }

    /// Fuse an absolute pose fix taken at `fix.taken` on [`Localization::time`]'s clock (at most
    /// [`localization::HISTORY`] updates ago), and correct the current estimate by what it says about that
    /// time (see [`localization`]). A rejected fix leaves the estimate unchanged and says why.
    pub fn fuse(&mut self, fix: &PoseFix) -> Result<FixCorrection, FixRejection> {
        let c = self.localization.fuse(fix)?;
        self.p_base[0] += c.position[0];
        self.p_base[1] += c.position[1];
        self.v_base = localization::rotate_z(c.heading, self.v_base);
        self.state[0] += c.position[0];
        self.state[1] += c.position[1];
        self.state[5] = localization::wrap(self.state[5] + c.heading);
        let v = localization::rotate_z(c.heading, V3::new(self.state[6], self.state[7], self.state[8]));
        self.state[6..9].copy_from_slice(v.as_slice());
        Ok(c)
    }

    /// Advance by `dt` seconds with the sensors' sample `m`, and return the SRB state estimate
    /// `(p, θ, ṗ, ω)`. On an error the estimate is left unchanged.
    pub fn update(
        &mut self,
        dt: f64,
        m: &EstimatorMeasurement,
    ) -> Result<[f64; NX_ESTIMATE], EstimatorError> {
        let finite = m
            .quaternion
            .iter()
            .chain(&m.gyro)
            .chain(&m.accel)
            .chain(&m.q)
            .chain(&m.dq)
            .all(|v| v.is_finite());
        if !finite {
            return Err(EstimatorError::NonFinite);
        }
        if !(dt.is_finite() && dt > 0.0 && dt <= self.params.max_dt) {
            return Err(EstimatorError::BadTimeStep);
        }
        let [w, x, y, z] = m.quaternion;
        let norm = libm::sqrt(w * w + x * x + y * y + z * z);
        if !norm.is_finite() || (norm - 1.0).abs() > self.params.quaternion_tolerance {
            return Err(EstimatorError::NotUnitQuaternion);
        }
        // The IMU's orientation turned by the heading offset the pose source has taken out of its yaw.
        let half = 0.5 * self.localization.heading_offset();
        let (sz, cz) = (libm::sin(half), libm::cos(half));
        let [w, x, y, z] = [w / norm, x / norm, y / norm, z / norm];
        let quat = [cz * x - sz * y, cz * y + sz * x, cz * z + sz * w, cz * w - sz * z];

        // Kinematics at the current estimate of the base position (only differences to it are used).
        let mut q = [0.0; NQ];
        q[0..3].copy_from_slice(self.p_base.as_slice());
        q[3..7].copy_from_slice(&quat);
        q[7..].copy_from_slice(&m.q);
        let kin = self.model.kinematics(&q)?;
        let r = kin.base().rotation;
        let omega = vec3::mul(&r, m.gyro);

        // Leg odometry and the feet's height, averaged over the stance feet.
        let mut v = [0.0; NV];
        v[3..6].copy_from_slice(m.gyro.as_slice());
        v[6..].copy_from_slice(&m.dq);
        let mut odo_sum = V3::zeros();
        let mut height_sum = 0.0;
        let mut n = 0usize;
        // Time in stance, this sample included; a foot counts once it has settled. At the first update
        // since new/reset/clear a stance foot landed unseen: it counts as settled.
        let settle = self.params.touchdown_settle;
        let stance_time: [f64; 4] = core::array::from_fn(|l| match (m.stance[l], self.seen) {
            (false, _) => 0.0,
            (true, true) => self.stance_time[l] + dt,
            (true, false) => settle.max(dt),
        });
        let settled = |l: usize| m.stance[l] && stance_time[l] >= settle - 0.5 * dt;
        for leg in LEGS {
            if !settled(leg.index()) {
                continue;
            }
            let jac = kin.foot_jacobian(leg);
            let foot_velocity: V3<f64> =
                V3::from_fn(|i, _| jac[i].iter().zip(&v).map(|(a, b)| a * b).sum::<f64>());
            odo_sum = vec3::sub(odo_sum, foot_velocity);
            if self.params.rolling_radius > 0.0 {
                // Rolling without slipping on flat ground: the centre moves with ω_calf × (0, 0, r).
                let omega_calf = (0..3).fold(omega, |w, j| {
                    let k = leg.motor_index(j);
                    vec3::add(w, vec3::scale(kin.axes()[k], m.dq[k]))
                });
                let up = V3::new(0.0, 0.0, self.params.rolling_radius);
                odo_sum = vec3::add(odo_sum, vec3::cross(omega_calf, up));
            }
            let rel_z = kin.foot(leg)[2] - self.p_base[2];
            height_sum += self.params.ground_height + self.foot_radius - rel_z;
            n += 1;
        }
        let stance = if n > 0 {
            let k = 1.0 / n as f64;
            Some((vec3::scale(odo_sum, k), height_sum * k))
        } else {
            None
        };

        let centripetal = vec3::cross(m.gyro, vec3::cross(m.gyro, self.params.imu_position));
        let mut a = vec3::mul(&r, vec3::sub(m.accel, centripetal));
        a[2] -= self.gravity;
        let (mut p_base, mut v_base) = (self.p_base, self.v_base);
        if self.initialized {
            // Predict with the IMU (trapezoidal in the acceleration once there is a previous sample).
            let a_step = self.a_prev.map_or(a, |ap| vec3::scale(vec3::add(ap, a), 0.5));
            v_base = vec3::add(v_base, vec3::scale(a_step, dt));
            if let Some((odo, _)) = stance {
                let k = gain(dt, self.params.velocity_time_constant);
                v_base = vec3::add(v_base, vec3::scale(vec3::sub(odo, v_base), k));
            }
            // Trapezoidal in the velocity.
            let v_step = vec3::scale(vec3::add(self.v_base, v_base), 0.5);
            p_base = vec3::add(p_base, vec3::scale(v_step, dt));
            if let Some((_, height)) = stance {
                let k = gain(dt, self.params.height_time_constant);
                p_base[2] += k * (height - p_base[2]);
            }
        } else if let Some((odo, height)) = stance {
            v_base = odo;
            p_base = V3::new(0.0, 0.0, height);
        } else {
            v_base = V3::zeros();
            p_base = V3::zeros();
        }

        let c = vec3::mul(&r, self.com_base);
        let p_com = vec3::add(p_base, c);
        let v_com = vec3::add(v_base, vec3::cross(omega, c));
        let theta = zyx_angles(&r);
        let state = [
            p_com[0], p_com[1], p_com[2], theta[0], theta[1], theta[2], v_com[0], v_com[1], v_com[2],
            omega[0], omega[1], omega[2],
        ];
        if !state.iter().all(|v| v.is_finite()) {
            return Err(EstimatorError::NonFinite);
        }
        self.p_base = p_base;
        self.v_base = v_base;
        self.initialized = true;
        self.state = state;
        self.odometry = stance.map(|s| s.0);
        self.a_prev = Some(a);
        self.stance_time = stance_time;
        self.seen = true;
        self.localization.record(dt, [p_base[0], p_base[1]], theta[2]);
        self.quaternion = quat;
        Ok(state)
    }
}

/// Discrete first-order gain of time constant `tau` over `dt`: `dt / (tau + dt)`, in (0, 1].
fn gain(dt: f64, tau: f64) -> f64 {
    dt / (tau + dt)
}
