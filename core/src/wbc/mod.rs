//! The whole-body controller of one robot: at 500 Hz, a QP over the generalized accelerations and the four
//! feet's GRFs that respects the full-order dynamics and turns the NMPC's plan (SRB CoM, orientation,
//! velocities, GRFs) and the gait's swing-foot trajectories into joint commands of the Go2's motor form
//! (feed-forward torque, desired position and velocity, kp, kd).
//!
//! ```text
//! variables   x = (a, f)            a = v̇ ∈ R¹⁸ (dynamics module convention), f ∈ R¹² world GRFs
//! equalities  (M a + h − Σ Jᵢᵀ fᵢ)_base = 0            floating-base Newton–Euler rows (6)
//!             Jᵢ a + J̇ᵢ v = −k_slip Jᵢ v              stance foot i held (3 each)
//!             fᵢ = 0                                  swing foot i (3 each)
//! inequality  friction pyramid and fz ≤ fz_max         stance feet (the pyramid implies fz ≥ 0)
//!             |τⱼ + kp vⱼ dt + (½ kp dt² + kd dt) aⱼ| ≤ τ_max    joint j's motor at the measured state,
//!             τ = (M a + h − Σ Jᵢᵀ fᵢ)_joints                    (vⱼ, aⱼ: joint j's rate, acceleration)
//! cost        CoM and orientation accelerations toward the plan (PD + feed-forward), swing feet toward
//!             their trajectories, GRFs toward the NMPC's, small regularization of a and τ
//! ```
//!
//! The SRB's CoM is the base-fixed point at the composite CoM of the home pose (as the NMPC's model has it).
//! Solved by [`DenseQp`], statically sized: 30 variables, 18 equality and up to 44 inequality rows.

pub mod dense_qp;

use self::dense_qp::{DenseQp, QpInfo, QpOptions, QpStatus};
use crate::dynamics::{DynamicsError, Kinematics, Model, NQ, NV};
use crate::math::rotation::rotation;
use crate::math::vec3::{self, M3, V3};
use crate::model::friction::FrictionParams;
use crate::robot::{RobotDescription, JOINTS_PER_LEG, LEGS, NUM_JOINTS};

/// QP variables: accelerations and four GRFs.
pub const NX_WBC: usize = NV + 12;
/// Equality rows: base dynamics and three per foot.
pub const NE_WBC: usize = 6 + 12;
/// Inequality rows: five per stance foot (four pyramid faces, the normal-force bound) and two per joint.
pub const NI_WBC: usize = 5 * 4 + 2 * NUM_JOINTS;

/// What the WBC tracks at this instant (world frame throughout).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WbcTargets {
    /// SRB CoM position, velocity and feed-forward acceleration.
    pub com: V3<f64>,
    pub com_vel: V3<f64>,
    pub com_acc: V3<f64>,
    /// SRB orientation (ZYX roll, pitch, yaw) and angular velocity (world).
    pub rpy: V3<f64>,
    pub omega: V3<f64>,
    /// Stance flags, FR, FL, RR, RL.
    pub contact: [bool; 4],
    /// The NMPC's GRFs (stance feet; swing entries are ignored).
    pub grf: [V3<f64>; 4],
    /// Swing-foot position, velocity and acceleration (stance entries are ignored).
    pub foot: [V3<f64>; 4],
    pub foot_vel: [V3<f64>; 4],
    pub foot_acc: [V3<f64>; 4],
    /// The wrench the payload exerts on the robot at its mount point (the NMPC's interaction wrench):
    /// force and torque, world frame. Zero for a robot on its own.
    pub mount_force: V3<f64>,
    pub mount_torque: V3<f64>,
}

/// Gains and weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WbcGains {
    pub kp_com: V3<f64>,
    pub kd_com: V3<f64>,
    pub kp_rot: V3<f64>,
    pub kd_rot: V3<f64>,
    pub kp_swing: f64,
    pub kd_swing: f64,
    /// Damping of residual stance-foot velocity (1/s).
    pub k_slip: f64,
    pub w_com: f64,
    pub w_rot: f64,
    pub w_swing: f64,
    pub w_grf: f64,
    pub w_acc: f64,
    pub w_tau: f64,
    /// Joint PD gains sent with the torques, for stance and swing legs.
    pub kp_stance: f64,
    pub kd_stance: f64,
    pub kp_swing_joint: f64,
    pub kd_swing_joint: f64,
}

impl Default for WbcGains {
    fn default() -> Self {
        WbcGains {
            // Stiff enough to carry a payload heavier than the NMPC's model (exp2 in MuJoCo needs this;
            // with half these gains the trunk sinks and a robot falls), critically damped.
            kp_com: V3::new(200.0, 200.0, 400.0),
            kd_com: V3::new(28.3, 28.3, 40.0),
            kp_rot: V3::new(300.0, 300.0, 200.0),
            kd_rot: V3::new(30.0, 30.0, 22.5),
            kp_swing: 400.0,
            kd_swing: 40.0,
            k_slip: 10.0,
            w_com: 10.0,
            w_rot: 10.0,
            w_swing: 10.0,
            w_grf: 1e-3,
            w_acc: 1e-4,
            w_tau: 1e-5,
            kp_stance: 0.0,
            kd_stance: 1.0,
            kp_swing_joint: 20.0,
            kd_swing_joint: 1.0,
        }
    }
}

impl WbcGains {
    /// The joint PD gains `(kp, kd)` sent with a stance or a swing leg's commands when the QP solved (a
    /// failed QP's damping command has its own).
    fn joint(&self, stance: bool) -> (f64, f64) {
        if stance {
            (self.kp_stance, self.kd_stance)
        } else {
            (self.kp_swing_joint, self.kd_swing_joint)
        }
    }
}

/// One motor's command in the Go2's low-level form: `τ = τ_ff + kp (q_des − q) + kd (q̇_des − q̇)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointCommand {
    pub tau_ff: f64,
    pub q_des: f64,
    pub qd_des: f64,
    pub kp: f64,
    pub kd: f64,
}

impl JointCommand {
    /// The PD part of the motor law at joint angle `q` and rate `dq`, `kp (q_des − q) + kd (q̇_des − q̇)`.
    /// A term whose gain is zero adds nothing whatever the measurement: a damper's unknown angle is no
    /// unknown torque.
    pub fn pd_torque(&self, q: f64, dq: f64) -> f64 {
        let term = |gain: f64, error: f64| if gain == 0.0 { 0.0 } else { gain * error };
        term(self.kp, self.q_des - q) + term(self.kd, self.qd_des - dq)
    }

    /// The torque the Go2's motor law produces from this command at joint angle `q` and rate `dq`:
    /// `τ_ff` plus [`Self::pd_torque`].
    pub fn torque(&self, q: f64, dq: f64) -> f64 {
        self.tau_ff + self.pd_torque(q, dq)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WbcError {
    Dynamics(DynamicsError),
    /// A target is NaN or infinite.
    NonFiniteTarget,
}

/// The controller of one robot, with its model and QP workspace.
#[derive(Clone, Debug)]
pub struct Wbc {
    model: Model,
    pub gains: WbcGains,
    pub friction: FrictionParams,
    /// Torque limits by motor index.
    tau_max: [f64; NUM_JOINTS],
    /// The SRB CoM in the base frame.
    com_base: V3<f64>,
    /// The payload mount in the base frame, where [`WbcTargets::mount_force`] acts (at the CoM until
    /// [`Wbc::set_mount`]).
    mount_base: V3<f64>,
    /// Control period (s): desired joint positions and velocities are the QP's accelerations integrated
    /// over it.
    pub dt: f64,
    pub options: QpOptions,
    gravity: f64,
    qp: DenseQp<NX_WBC, NE_WBC, NI_WBC>,
}

/// What a step returns beside the commands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WbcInfo {
    pub qp: QpInfo,
    /// Joint torques of the solution (`τ_QP`, before PD terms), by motor index: the commands' `τ_ff`
    /// before its clip to the limits. The QP bounds the motor's torque at the measured state, `τ_QP` plus
    /// the commands' PD terms ([`Wbc::step`]); `τ_QP` alone may pass a limit by the PD part.
    pub tau: [f64; NUM_JOINTS],
    /// GRFs of the solution.
    pub grf: [V3<f64>; 4],
}

/// Largest normal force the WBC of a robot in the team may ask of a foot (N). The NMPC plans within 150 N
/// per foot (the formulation's choice); when its model is wrong — exp2's 11.2 kg payload against a 5 kg
/// model — a stance foot of a trotting robot needs more, and capping it at the plan's limit lets the trunk
/// sink (measured: exp2 in MuJoCo falls at t ≈ 9 s with 150 N, reaches the goal with 400 N). The torque
/// limits bound what is really applied.
pub const TEAM_FZ_MAX: f64 = 400.0;

/// What the WBC's QP may leave of a violated torque row (N m): it stops as `Solved` at a primal residual of
/// `tol · (1 + its largest |datum|)`, `tol` being the default's (1e-8) and the largest datum the
/// normal-force bound [`TEAM_FZ_MAX`] (the torque rows' bounds are tens of N m, the base rows' weights about
/// 200 N): 4e-6 N m, 2e-7 of the smallest limit. A torque demanded beyond its limit by more than this is the
/// controller's, not the QP's residual.
pub fn torque_row_slack() -> f64 {
    QpOptions::default().tol * (1.0 + TEAM_FZ_MAX)
}

impl Wbc {
    /// Workspace size in bytes.
    pub const BYTES: usize = core::mem::size_of::<Wbc>();

    pub fn new(
        desc: &RobotDescription,
        gravity: f64,
        friction: FrictionParams,
        gains: WbcGains,
        dt: f64,
    ) -> Result<Wbc, WbcError> {
        let model = Model::new(desc, gravity).map_err(WbcError::Dynamics)?;
        let srb = desc
            .srb()
            .map_err(|_| WbcError::Dynamics(DynamicsError::Description))?;
        let mut tau_max = [0.0; NUM_JOINTS];
        for leg in LEGS {
            for j in 0..3 {
                tau_max[leg.motor_index(j)] = desc.leg(leg).joints[j].torque_limit;
            }
        }
        Ok(Wbc {
            model,
            gains,
            friction,
            tau_max,
            com_base: srb.com_base,
            mount_base: srb.com_base,
            dt,
            options: QpOptions::default(),
            gravity,
            qp: DenseQp::new(),
        })
    }

    /// The WBC of a robot carrying the payload at `robot_mount` (the NMPC's `m_R`): the NMPC's friction
    /// cone with the normal force bounded by [`TEAM_FZ_MAX`] instead of the plan's bound.
    pub fn carrying(
        desc: &RobotDescription,
        gravity: f64,
        friction: FrictionParams,
        robot_mount: V3<f64>,
        gains: WbcGains,
        dt: f64,
    ) -> Result<Wbc, WbcError> {
        let friction = FrictionParams {
            fz_max: TEAM_FZ_MAX,
            ..friction
        };
        let mut wbc = Wbc::new(desc, gravity, friction, gains, dt)?;
        wbc.set_mount(robot_mount);
        Ok(wbc)
    }

    /// Torque limit of joint `j` (motor index), N m.
    pub fn torque_limit(&self, j: usize) -> f64 {
        self.tau_max[j]
    }

    /// Places the payload mount at `robot_mount` from the SRB CoM, body frame (the NMPC's `m_R`).
    pub fn set_mount(&mut self, robot_mount: V3<f64>) {
        self.mount_base = vec3::add(self.com_base, robot_mount);
    }

    /// Targets that hold configuration `q` where it is: the CoM and feet in place, level, at rest, the
    /// weight `total_mass · g` shared by the stance feet in `contact`.
    pub fn hold_targets(
        &self,
        q: &[f64; NQ],
        contact: [bool; 4],
        total_mass: f64,
    ) -> Result<WbcTargets, WbcError> {
        let kin = self.model.kinematics(q).map_err(WbcError::Dynamics)?;
        let com = vec3::add(
            kin.base().position,
            vec3::mul(&kin.base().rotation, self.com_base),
        );
        let stance = contact.iter().filter(|c| **c).count().max(1) as f64;
        Ok(WbcTargets {
            com,
            com_vel: V3::zeros(),
            com_acc: V3::zeros(),
            rpy: V3::zeros(),
            omega: V3::zeros(),
            contact,
            grf: contact.map(|c| {
                V3::new(
                    0.0,
                    0.0,
                    if c {
                        total_mass * self.gravity / stance
                    } else {
                        0.0
                    },
                )
            }),
            foot: LEGS.map(|l| kin.foot(l)),
            foot_vel: [V3::zeros(); 4],
            foot_acc: [V3::zeros(); 4],
            mount_force: V3::zeros(),
            mount_torque: V3::zeros(),
        })
    }

    /// One control step from the measured configuration `q` and velocity `v` (dynamics-module layout).
    /// Whatever the QP's status, the commands are finite and `τ_ff` is within the torque limits. From a
    /// solved (or iteration-capped) QP, the torque the motor law produces at the measured state,
    /// `τ_ff + kp (q_des − q) + kd (q̇_des − q̇)`, is within the limits too, to the QP's primal residual:
    /// the QP's torque rows carry the commands' PD terms (module docs). A failed QP yields the
    /// gravity-free damping command (`τ_ff = 0`, `kp = 0`), whose torque at the measured state is zero.
    pub fn step(
        &mut self,
        q: &[f64; NQ],
        v: &[f64; NV],
        t: &WbcTargets,
    ) -> Result<([JointCommand; NUM_JOINTS], WbcInfo), WbcError> {
        if !targets_finite(t) {
            return Err(WbcError::NonFiniteTarget);
        }
        let kin = self.model.kinematics(q).map_err(WbcError::Dynamics)?;
        let m = self.model.mass_matrix(&kin);
        let h = self.model.bias_forces(&kin, v).map_err(WbcError::Dynamics)?;
        let drifts = self.model.foot_drifts(&kin, v).map_err(WbcError::Dynamics)?;
        let jac = LEGS.map(|leg| kin.foot_jacobian(leg));
        // The payload's wrench as generalized forces: on the base only, `(Rᵀ F, r × Rᵀ F + Rᵀ T)`; it enters
        // the dynamics as `M a + h = Sᵀ τ + Σ Jᵀ f + ext`, so below `h − ext` plays the part of `h`.
        let r = &kin.base().rotation;
        let f_b = vec3::mul_t(r, t.mount_force);
        let t_b = vec3::add(vec3::cross(self.mount_base, f_b), vec3::mul_t(r, t.mount_torque));
        let mut h = h;
        for c in 0..3 {
            h[c] -= f_b[c];
            h[3 + c] -= t_b[c];
        }
        // Joint torques are affine in the QP's variables: rows of `M a + h − Σ Jᵀ f`, made once.
        let torque_rows: [([f64; NX_WBC], f64); NUM_JOINTS] =
            core::array::from_fn(|j| torque_row_affine(6 + j, &m, &h, &jac));
        self.build(&kin, v, &m, &h, &jac, &drifts, &torque_rows, t);
        let info = self.qp.solve(&self.options);
        let ok = matches!(info.status, QpStatus::Solved | QpStatus::MaxIterations);
        let x = self.qp.x;
        let mut tau = [0.0; NUM_JOINTS];
        let mut grf = [V3::zeros(); 4];
        if ok {
            for l in 0..4 {
                grf[l] = V3::new(x[NV + 3 * l], x[NV + 3 * l + 1], x[NV + 3 * l + 2]);
            }
            for (j, (row, c)) in torque_rows.iter().enumerate() {
                tau[j] = c + row.iter().zip(&x).map(|(r, xi)| r * xi).sum::<f64>();
            }
        }
        let mut cmd = [JointCommand::default(); NUM_JOINTS];
        for leg in LEGS {
            let stance = t.contact[leg.index()];
            for k in 0..3 {
                let j = leg.motor_index(k);
                let (qj, vj) = (q[7 + j], v[6 + j]);
                let acc = if ok { x[6 + j] } else { 0.0 };
                let (kp, kd) = if !ok {
                    (0.0, self.gains.kd_stance.max(self.gains.kd_swing_joint))
                } else {
                    self.gains.joint(stance)
                };
                cmd[j] = JointCommand {
                    // `τ_QP` itself, so that the motor law at this state reproduces the total the QP
                    // bounded. The clip is a safety net on the feed-forward alone: it binds only where
                    // the PD part opposes a `τ_QP` beyond the limit, and then moves the total toward zero
                    // (staying within the limit while the PD part is below twice it — under 1 N m at
                    // these gains in the tests, against limits of 23.7–45.4 N m).
                    tau_ff: tau[j].clamp(-self.tau_max[j], self.tau_max[j]),
                    q_des: qj + vj * self.dt + 0.5 * acc * self.dt * self.dt,
                    qd_des: vj + acc * self.dt,
                    kp,
                    kd,
                };
            }
        }
        Ok((cmd, WbcInfo { qp: info, tau, grf }))
    }

    /// Fills the QP; `torque_rows` are the joint torques `τ_QP`.
    #[allow(clippy::too_many_arguments)]
    fn build(
        &mut self,
        kin: &Kinematics<f64>,
        v: &[f64; NV],
        m: &[[f64; NV]; NV],
        h: &[f64; NV],
        jac: &[[[f64; NV]; 3]; 4],
        drifts: &[V3<f64>; 4],
        torque_rows: &[([f64; NX_WBC], f64); NUM_JOINTS],
        t: &WbcTargets,
    ) {
        let g = self.gains;
        let stance_count = t.contact.iter().filter(|c| **c).count();
        let ni = 5 * stance_count + 2 * NUM_JOINTS;
        self.qp.reset(NE_WBC, ni);
        let qp = &mut self.qp;

        // Equalities: base rows of M a + h − Σ Jᵀ f = 0.
        for r in 0..6 {
            qp.a[r][..NV].copy_from_slice(&m[r]);
            for l in 0..4 {
                for k in 0..3 {
                    qp.a[r][NV + 3 * l + k] = -jac[l][k][r];
                }
            }
            qp.b[r] = -h[r];
        }
        // Stance feet held (with slip damping); swing feet carry no force.
        for l in 0..4 {
            for k in 0..3 {
                let row = 6 + 3 * l + k;
                if t.contact[l] {
                    qp.a[row][..NV].copy_from_slice(&jac[l][k]);
                    let vel: f64 = (0..NV).map(|c| jac[l][k][c] * v[c]).sum();
                    qp.b[row] = -drifts[l][k] - g.k_slip * vel;
                } else {
                    qp.a[row][NV + 3 * l + k] = 1.0;
                }
            }
        }

        // Cost: ½ w ‖J a + c − a_des‖² adds w JᵀJ to H and w Jᵀ(c − a_des) to g.
        let base = kin.base();
        let r = &base.rotation;
        let omega_b = V3::new(v[3], v[4], v[5]);
        let omega_w = vec3::mul(r, omega_b);
        // CoM: world acceleration of the base-fixed point com_base.
        let rc = self.com_base;
        let vel_b = vec3::add(V3::new(v[0], v[1], v[2]), vec3::cross(omega_b, rc));
        let com = vec3::add(base.position, vec3::mul(r, rc));
        let com_vel = vec3::mul(r, vel_b);
        let com_drift = vec3::mul(r, vec3::cross(omega_b, vel_b));
        let mut com_jac = [[0.0; NV]; 3];
        for row in 0..3 {
            for c in 0..3 {
                com_jac[row][c] = r[(row, c)];
                // R (α × rc) = −R [rc]× α.
                let e = V3::new(
                    if c == 0 { 1.0 } else { 0.0 },
                    if c == 1 { 1.0 } else { 0.0 },
                    if c == 2 { 1.0 } else { 0.0 },
                );
                com_jac[row][3 + c] = vec3::mul(r, vec3::cross(e, rc))[row];
            }
        }
        for k in 0..3 {
            let a_des =
                t.com_acc[k] + g.kp_com[k] * (t.com[k] - com[k]) + g.kd_com[k] * (t.com_vel[k] - com_vel[k]);
            add_task(qp, g.w_com, &com_jac[k], com_drift[k] - a_des);
        }
        // Orientation: world angular acceleration R a_ang toward a PD on the rotation error.
        let err = rotation_error(&rotation(t.rpy), r);
        for k in 0..3 {
            let mut row = [0.0; NV];
            row[3..6].copy_from_slice(&[r[(k, 0)], r[(k, 1)], r[(k, 2)]]);
            let a_des = g.kp_rot[k] * err[k] + g.kd_rot[k] * (t.omega[k] - omega_w[k]);
            add_task(qp, g.w_rot, &row, -a_des);
        }
        // Swing feet toward their trajectories; GRFs toward the NMPC's.
        for l in 0..4 {
            if t.contact[l] {
                for k in 0..3 {
                    let i = NV + 3 * l + k;
                    qp.h[i][i] += g.w_grf;
                    qp.g[i] -= g.w_grf * t.grf[l][k];
                }
            } else {
                let p = kin.foot(LEGS[l]);
                for k in 0..3 {
                    let vel: f64 = (0..NV).map(|c| jac[l][k][c] * v[c]).sum();
                    let a_des = t.foot_acc[l][k]
                        + g.kp_swing * (t.foot[l][k] - p[k])
                        + g.kd_swing * (t.foot_vel[l][k] - vel);
                    add_task(qp, g.w_swing, &jac[l][k], drifts[l][k] - a_des);
                }
            }
        }
        // Regularization: accelerations, and torques (rows of M a − Jᵀ f, affine in x).
        for i in 0..NV {
            qp.h[i][i] += g.w_acc;
        }
        for (row, c) in torque_rows {
            add_task(qp, g.w_tau, row, *c);
        }

        // Inequalities: friction pyramid and normal-force bounds at stance feet; torque limits on the
        // motors' torques.
        let mut n = 0;
        let mu = self.friction.mu;
        for l in 0..4 {
            if !t.contact[l] {
                continue;
            }
            let (ix, iy, iz) = (NV + 3 * l, NV + 3 * l + 1, NV + 3 * l + 2);
            for (comp, sign) in [(ix, 1.0), (ix, -1.0), (iy, 1.0), (iy, -1.0)] {
                // ±f_t − μ fz ≤ 0.
                qp.c[n][comp] = sign;
                qp.c[n][iz] = -mu;
                n += 1;
            }
            // fz ≤ fz_max; fz ≥ 0 needs no row of its own: the faces give μ fz ≥ |fx| ≥ 0.
            qp.c[n][iz] = 1.0;
            qp.d[n] = self.friction.fz_max;
            n += 1;
        }
        for (j, torque) in torque_rows.iter().enumerate() {
            // The motor's torque at this state, PD terms included (the gains follow from the contact
            // flags alone): τ_motor = row·x + c ≤ τ_max and −τ_motor ≤ τ_max.
            let (kp, kd) = g.joint(t.contact[j / JOINTS_PER_LEG]);
            let (row, c) = motor_row(torque, j, v[6 + j], kp, kd, self.dt);
            qp.c[n] = row;
            qp.d[n] = self.tau_max[j] - c;
            qp.c[n + 1] = row.map(|e| -e);
            qp.d[n + 1] = self.tau_max[j] + c;
            n += 2;
        }
    }
}

/// The configuration of a robot standing level at its home pose over the origin, feet on flat ground.
pub fn home_configuration(desc: &RobotDescription) -> [f64; NQ] {
    let mut q = [0.0; NQ];
    q[2] = desc.home_stand_height();
    q[6] = 1.0;
    for leg in LEGS {
        for k in 0..3 {
            q[7 + leg.motor_index(k)] = desc.home.q[leg.index()][k];
        }
    }
    q
}

/// Row `r` of `M a + h − Σ Jᵀ f` as `(coefficients on x, constant)`.
fn torque_row_affine(
    r: usize,
    m: &[[f64; NV]; NV],
    h: &[f64; NV],
    jac: &[[[f64; NV]; 3]; 4],
) -> ([f64; NX_WBC], f64) {
    let mut row = [0.0; NX_WBC];
    row[..NV].copy_from_slice(&m[r]);
    for l in 0..4 {
        for k in 0..3 {
            row[NV + 3 * l + k] = -jac[l][k][r];
        }
    }
    (row, h[r])
}

/// The torque motor `j` produces at the measured state, affine in the QP's variables, from the joint
/// torque's row `τ_QP = row·x + c`, the joint's measured rate `v_j` and the command's gains `kp`, `kd`.
///
/// Bounding `τ_QP` alone would not bound what the motor applies: the command is `τ_ff = τ_QP`,
/// `q_des = q + v_j dt + ½ a_j dt²`, `q̇_des = v_j + a_j dt` (`a_j = x[6 + j]`, the QP's joint
/// acceleration), and the motor law `τ_ff + kp (q_des − q) + kd (q̇_des − q̇)` at the very state the WBC
/// measured gives `τ_QP + kp v_j dt + (½ kp dt² + kd dt) a_j` — `τ_QP` plus PD terms a bound on `τ_QP`
/// alone does not see (with that bound, exp2 in MuJoCo had robot 2's FR thigh demand 23.75 N m of its
/// 23.7 N m at a WBC step). Those terms are affine in `x` with gains known before the solve, so the limit
/// goes on the total: `row + (½ kp dt² + kd dt) e_{6+j}`, `c + kp v_j dt`. Between WBC steps the driver's
/// PD works on fresher measurements; what it applies there is the driver's to clip.
fn motor_row(
    (row, c): &([f64; NX_WBC], f64),
    j: usize,
    v_j: f64,
    kp: f64,
    kd: f64,
    dt: f64,
) -> ([f64; NX_WBC], f64) {
    let mut row = *row;
    row[6 + j] += 0.5 * kp * dt * dt + kd * dt;
    (row, c + kp * v_j * dt)
}

/// Adds `½ w (row·x + c)²` to the cost, `row` covering the first `row.len()` variables (the accelerations
/// only, or all).
fn add_task(qp: &mut DenseQp<NX_WBC, NE_WBC, NI_WBC>, w: f64, row: &[f64], c: f64) {
    for (a, ra) in row.iter().enumerate() {
        if *ra == 0.0 {
            continue;
        }
        for (b, rb) in row[..=a].iter().enumerate() {
            qp.h[a][b] += w * ra * rb;
        }
        qp.g[a] += w * ra * c;
    }
}

/// The rotation vector (world frame) that turns `r` into `r_des`, for small errors: the vee of the
/// antisymmetric part of `r_des rᵀ`, scaled so that it equals the angle for small angles.
fn rotation_error(r_des: &M3<f64>, r: &M3<f64>) -> V3<f64> {
    let e = vec3::mat_mul(r_des, &r.transpose());
    V3::new(
        0.5 * (e[(2, 1)] - e[(1, 2)]),
        0.5 * (e[(0, 2)] - e[(2, 0)]),
        0.5 * (e[(1, 0)] - e[(0, 1)]),
    )
}

fn targets_finite(t: &WbcTargets) -> bool {
    let vs = [
        t.com,
        t.com_vel,
        t.com_acc,
        t.rpy,
        t.omega,
        t.mount_force,
        t.mount_torque,
    ];
    vs.iter()
        .flatten()
        .chain(t.grf.iter().flatten())
        .chain(t.foot.iter().flatten())
        .chain(t.foot_vel.iter().flatten())
        .chain(t.foot_acc.iter().flatten())
        .all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing() -> (RobotDescription, [f64; NQ], Wbc) {
        let desc = RobotDescription::go2();
        let friction = FrictionParams {
            mu: 0.6,
            fz_max: 150.0,
        };
        let wbc = Wbc::new(&desc, 9.81, friction, WbcGains::default(), 0.002).unwrap();
        (desc, home_configuration(&desc), wbc)
    }

    fn hold(wbc: &Wbc, q: &[f64; NQ], weight: f64) -> WbcTargets {
        wbc.hold_targets(q, [true; 4], weight / 9.81).unwrap()
    }

    /// Standing still at the home pose: the QP holds the robot (base accelerations within 1e-3 m/s² of zero —
    /// the tasks are soft, and the torque regularization pulls a little), Newton's law holds exactly for
    /// the whole robot, the torques balance gravity and stay within the limits.
    #[test]
    fn holds_a_standing_robot() {
        let (desc, q, mut wbc) = standing();
        let weight = desc.total_mass() * 9.81;
        let t = hold(&wbc, &q, weight);
        let (cmd, info) = wbc.step(&q, &[0.0; NV], &t).unwrap();
        assert_eq!(info.qp.status, QpStatus::Solved, "{info:?}");
        // The base barely accelerates (the joints follow it through the held feet).
        let a = &wbc.qp.x[..NV];
        assert!(a[..6].iter().all(|x| x.abs() < 1e-3), "{a:?}");
        // Vertical momentum balance of the whole robot: Σ fz − m g = m × (CoM vertical acceleration). The base
        // is level and at rest, so the whole-robot CoM acceleration is the CoM row of M a over m.
        let kin = wbc.model.kinematics(&q).unwrap();
        let m = wbc.model.mass_matrix(&kin);
        let fz: f64 = info.grf.iter().map(|f| f[2]).sum();
        let momentum_rate: f64 = (0..NV).map(|c| m[2][c] * a[c]).sum();
        assert!(
            (fz - weight - momentum_rate).abs() < 1e-6,
            "{fz} − {weight} vs {momentum_rate}"
        );
        assert!((fz - weight).abs() < 1e-4 * weight, "{fz} vs {weight}");
        // The torques are the joint rows of M a + h − Jᵀ f.
        let h = wbc.model.bias_forces(&kin, &[0.0; NV]).unwrap();
        for leg in LEGS {
            let jac = kin.foot_jacobian(leg);
            for k in 0..3 {
                let j = leg.motor_index(k);
                let inertial: f64 = (0..NV).map(|c| m[6 + j][c] * a[c]).sum();
                let statics = inertial + h[6 + j]
                    - (0..3)
                        .map(|r| jac[r][6 + j] * info.grf[leg.index()][r])
                        .sum::<f64>();
                assert!(
                    (info.tau[j] - statics).abs() < 1e-6,
                    "joint {j}: {} vs {statics}",
                    info.tau[j]
                );
                assert!(cmd[j].tau_ff.abs() <= wbc.tau_max[j]);
            }
        }
    }

    /// A CoM target far above asks for more than the motors give (with fz_max lifted so that the torques
    /// bind first), standing still and with the joints moving at ±3 rad/s and a foot swinging toward a
    /// target 0.3 m off: the torques stop at their limits and the forces stay inside the friction
    /// pyramid. The limits hold for what the motors apply — the motor law at the measured state, `τ_ff`
    /// plus the PD terms (`kd a dt` on stance joints, also `kp (v dt + ½ a dt²)` on swing ones) — where the
    /// QP's torque alone stays inside by the PD part (here 0.46–0.82 N m at the joints at their limits).
    /// Tolerance: the solver's own largest violation of its inequality rows at the returned point
    /// (`primal_residual`; `Solved` means it is within `tol · (1 + largest |datum|)`, 1e-8 · (1 + 2000)
    /// with the lifted fz_max the largest datum), plus 1e-9 N m for evaluating the motor law from the
    /// command's numbers instead of the QP's row (rounding of terms of tens of N m).
    #[test]
    fn respects_torque_limits_and_friction() {
        let (desc, q, mut wbc) = standing();
        wbc.friction.fz_max = 2000.0;
        for moving in [false, true] {
            let mut t = hold(&wbc, &q, desc.total_mass() * 9.81);
            t.com[2] += 0.5;
            let mut v = [0.0; NV];
            if moving {
                for j in 0..NUM_JOINTS {
                    v[6 + j] = if j % 2 == 0 { 3.0 } else { -3.0 };
                }
                t.contact[3] = false;
                t.foot[3][0] += 0.3;
            }
            let (cmd, info) = wbc.step(&q, &v, &t).unwrap();
            assert!(matches!(info.qp.status, QpStatus::Solved), "{info:?}");
            assert!(info.qp.primal_residual <= 1e-8 * 2001.0, "{info:?}");
            let slack = info.qp.primal_residual + 1e-9;
            let mut at_limit = 0;
            for j in 0..NUM_JOINTS {
                let limit = wbc.tau_max[j];
                let tau = cmd[j].torque(q[7 + j], v[6 + j]);
                assert!(
                    tau.abs() <= limit + slack,
                    "moving {moving}, joint {j}: {tau} N m"
                );
                // The feed-forward is the QP's torque (no clip needed here), within the limit itself.
                assert_eq!(cmd[j].tau_ff, info.tau[j], "joint {j}");
                assert!(info.tau[j].abs() <= limit);
                if tau.abs() > limit - 1e-5 {
                    // At its limit through the PD terms: bounding τ_QP alone would have let this pass.
                    assert!(
                        (tau - info.tau[j]).abs() > 0.3 && info.tau[j].abs() < limit - 0.3,
                        "moving {moving}, joint {j}: τ_QP {} N m, at the motor {tau} N m",
                        info.tau[j]
                    );
                    at_limit += 1;
                }
            }
            assert!(
                at_limit >= 4,
                "moving {moving}: {at_limit} motors at their limits: {cmd:?}"
            );
            for (l, f) in info.grf.iter().enumerate() {
                if t.contact[l] {
                    assert!(f[2] >= -1e-9 && f[2] <= wbc.friction.fz_max + 1e-6);
                    assert!(f[0].abs() <= 0.6 * f[2] + 1e-6 && f[1].abs() <= 0.6 * f[2] + 1e-6);
                } else {
                    assert!(f.iter().all(|x| x.abs() < 1e-9), "{f:?}");
                }
            }
        }
    }

    /// A swing foot carries no force and the others hold the robot; bad targets are refused.
    #[test]
    fn swing_feet_carry_nothing_and_bad_targets_are_refused() {
        let (desc, q, mut wbc) = standing();
        let mut t = hold(&wbc, &q, desc.total_mass() * 9.81);
        t.contact = [true, false, false, true];
        t.foot[1][2] += 0.05;
        let (cmd, info) = wbc.step(&q, &[0.0; NV], &t).unwrap();
        assert!(
            matches!(info.qp.status, QpStatus::Solved | QpStatus::MaxIterations),
            "{info:?}"
        );
        assert!(info.grf[1].iter().chain(&info.grf[2]).all(|f| f.abs() < 1e-9));
        assert!(cmd.iter().all(|c| c.tau_ff.is_finite() && c.q_des.is_finite()));
        t.com[0] = f64::NAN;
        assert_eq!(
            wbc.step(&q, &[0.0; NV], &t).err(),
            Some(WbcError::NonFiniteTarget)
        );
    }
}
