//! The SRB estimator against synthetic measurements: a Go2 base moving and rotating with its stance feet
//! fixed on flat ground, joint angles solved by Newton's method on the core's own foot kinematics, joint
//! rates by central differences of those solutions, IMU readings from the analytic trajectory.

use proptest::prelude::*;
use tandem_core::control::estimator::{EstimatorError, EstimatorMeasurement, EstimatorParams, SrbEstimator};
use tandem_core::dynamics::{Model, NQ};
use tandem_core::math::max_or_nan;
use tandem_core::math::rotation;
use tandem_core::robot::{RobotDescription, LEGS};

/// The core's 3-vector (nalgebra); this file's own maths stays on arrays, independent of the core's.
type V3Na = tandem_core::math::vec3::V3<f64>;

const G: f64 = 9.81;
const DT: f64 = 0.002;

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

/// The core's rotation (nalgebra) as this file's row-major array.
fn rotation(theta: V3) -> M3 {
    let r = rotation::rotation(theta.into());
    core::array::from_fn(|i| core::array::from_fn(|j| r[(i, j)]))
}
fn mul(m: &M3, a: V3) -> V3 {
    core::array::from_fn(|i| m[i][0] * a[0] + m[i][1] * a[1] + m[i][2] * a[2])
}
fn mul_t(m: &M3, a: V3) -> V3 {
    core::array::from_fn(|i| m[0][i] * a[0] + m[1][i] * a[1] + m[2][i] * a[2])
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}
fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Solve the 3×3 system `m x = b` (Cramer).
fn solve3(m: &M3, b: V3) -> V3 {
    let det = |m: &M3| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    core::array::from_fn(|c| {
        let mut mc = *m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        det(&mc) / d
    })
}

/// (w, x, y, z) of `Rz(yaw) Ry(pitch) Rx(roll)`.
fn quaternion_wxyz(th: V3) -> [f64; 4] {
    let (sr, cr) = (0.5 * th[0]).sin_cos();
    let (sp, cp) = (0.5 * th[1]).sin_cos();
    let (sy, cy) = (0.5 * th[2]).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Base motion: position, velocity, acceleration of the base origin, ZYX angles and their rates.
struct Trajectory {
    p0: V3,
    amp: V3,
    freq: V3,
    th0: V3,
    th_amp: V3,
    th_freq: V3,
}

struct Truth {
    p: V3,
    v: V3,
    a: V3,
    theta: V3,
    omega: V3,
}

impl Trajectory {
    fn at(&self, t: f64) -> Truth {
        let s = |i: usize| (self.freq[i] * t).sin();
        let c = |i: usize| (self.freq[i] * t).cos();
        let p = core::array::from_fn(|i| self.p0[i] + self.amp[i] * s(i));
        let v = core::array::from_fn(|i| self.amp[i] * self.freq[i] * c(i));
        let a = core::array::from_fn(|i| -self.amp[i] * self.freq[i] * self.freq[i] * s(i));
        let theta: V3 = core::array::from_fn(|i| self.th0[i] + self.th_amp[i] * (self.th_freq[i] * t).sin());
        let rate: V3 =
            core::array::from_fn(|i| self.th_amp[i] * self.th_freq[i] * (self.th_freq[i] * t).cos());
        // ω = ṙ Rz Ry e_x + ṗ Rz e_y + ẏ e_z.
        let rzy = rotation([0.0, theta[1], theta[2]]);
        let rz = rotation([0.0, 0.0, theta[2]]);
        let ex = [rzy[0][0], rzy[1][0], rzy[2][0]];
        let ey = [rz[0][1], rz[1][1], rz[2][1]];
        let omega = core::array::from_fn(|i| rate[0] * ex[i] + rate[1] * ey[i] + [0.0, 0.0, rate[2]][i]);
        Truth {
            p,
            v,
            a,
            theta,
            omega,
        }
    }
}

struct Scenario {
    desc: RobotDescription,
    model: Model,
    com: V3,
    traj: Trajectory,
    feet: [V3; 4],
    q_guess: [f64; 12],
}

fn config(p: V3, theta: V3, joints: &[f64; 12]) -> [f64; NQ] {
    let w = quaternion_wxyz(theta);
    let mut q = [0.0; NQ];
    q[0..3].copy_from_slice(&p);
    q[3..7].copy_from_slice(&[w[1], w[2], w[3], w[0]]);
    q[7..].copy_from_slice(joints);
    q
}

impl Scenario {
    fn new(traj: Trajectory) -> Self {
        let desc = RobotDescription::go2();
        let model = Model::new(&desc, G).unwrap();
        let com = desc.srb().unwrap().com_base.into();
        let mut q_guess = [0.0; 12];
        for leg in LEGS {
            for j in 0..3 {
                q_guess[leg.motor_index(j)] = desc.home.q[leg.index()][j];
            }
        }
        let t0 = traj.at(0.0);
        let kin = model.kinematics(&config(t0.p, t0.theta, &q_guess)).unwrap();
        let feet = LEGS.map(|leg| {
            let f = kin.foot(leg);
            [f[0], f[1], desc.foot_radius]
        });
        let mut s = Scenario {
            desc,
            model,
            com,
            traj,
            feet,
            q_guess,
        };
        s.q_guess = s.joints(0.0);
        s
    }

    /// Joint angles that put every foot sphere centre at its fixed world point at time `t`.
    fn joints(&self, t: f64) -> [f64; 12] {
        let tr = self.traj.at(t);
        let mut q = self.q_guess;
        for _ in 0..30 {
            let kin = self.model.kinematics(&config(tr.p, tr.theta, &q)).unwrap();
            let mut worst: f64 = 0.0;
            for leg in LEGS {
                let f = kin.foot(leg);
                let err: V3 = core::array::from_fn(|i| f[i] - self.feet[leg.index()][i]);
                worst = worst.max(norm(&err));
                let jac = kin.foot_jacobian(leg);
                let m: M3 =
                    core::array::from_fn(|r| core::array::from_fn(|c| jac[r][6 + leg.motor_index(c)]));
                let dq = solve3(&m, err);
                for j in 0..3 {
                    q[leg.motor_index(j)] -= dq[j];
                }
            }
            if worst < 1e-14 {
                break;
            }
        }
        q
    }

    fn measurement(&self, t: f64) -> EstimatorMeasurement {
        let tr = self.traj.at(t);
        let r = rotation(tr.theta);
        let h = 1e-5;
        let (qp, qm) = (self.joints(t + h), self.joints(t - h));
        let q = self.joints(t);
        let dq = core::array::from_fn(|k| (qp[k] - qm[k]) / (2.0 * h));
        EstimatorMeasurement {
            quaternion: quaternion_wxyz(tr.theta),
            gyro: mul_t(&r, tr.omega).into(),
            accel: mul_t(&r, [tr.a[0], tr.a[1], tr.a[2] + G]).into(),
            q,
            dq,
            stance: [true; 4],
        }
    }

    /// True SRB state (CoM) at `t`.
    fn state(&self, t: f64) -> [f64; 12] {
        let tr = self.traj.at(t);
        let c = mul(&rotation(tr.theta), self.com);
        let p = add(tr.p, c);
        let v = add(tr.v, cross(tr.omega, c));
        [
            p[0],
            p[1],
            p[2],
            tr.theta[0],
            tr.theta[1],
            tr.theta[2],
            v[0],
            v[1],
            v[2],
            tr.omega[0],
            tr.omega[1],
            tr.omega[2],
        ]
    }
}

fn trot_like() -> Trajectory {
    let h = RobotDescription::go2().home_stand_height();
    Trajectory {
        p0: [0.3, -0.2, h],
        amp: [0.04, 0.03, 0.025],
        freq: [5.0, 7.0, 9.0],
        th0: [0.0, 0.0, 0.4],
        th_amp: [0.06, 0.08, 0.1],
        th_freq: [6.0, 4.0, 3.0],
    }
}

struct Errors {
    pos: f64,
    z: f64,
    theta: f64,
    vel: f64,
    omega: f64,
}

fn errors(est: &[f64; 12], truth: &[f64; 12]) -> Errors {
    let d: Vec<f64> = (0..12).map(|i| est[i] - truth[i]).collect();
    Errors {
        pos: norm(&d[0..3]),
        z: d[2].abs(),
        theta: (3..6).map(|i| wrap(d[i]).abs()).fold(0.0, max_or_nan),
        vel: norm(&d[6..9]),
        omega: norm(&d[9..12]),
    }
}

/// Simple seeded Gaussian noise (xorshift64* and Box–Muller).
struct Noise(u64);
impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self, sigma: f64) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        sigma * (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[test]
fn synthetic_measurements_are_consistent() {
    // The synthesized feet really stay put, and the finite-difference joint rates keep them still.
    let s = Scenario::new(trot_like());
    for k in 0..20 {
        let t = 0.037 * k as f64;
        let tr = s.traj.at(t);
        let m = s.measurement(t);
        let kin = s.model.kinematics(&config(tr.p, tr.theta, &m.q)).unwrap();
        let r = rotation(tr.theta);
        let vb = mul_t(&r, tr.v);
        let mut v = [0.0; 18];
        v[0..3].copy_from_slice(&vb);
        v[3..6].copy_from_slice(m.gyro.as_slice());
        v[6..].copy_from_slice(&m.dq);
        for leg in LEGS {
            let f = kin.foot(leg);
            let err: Vec<f64> = (0..3).map(|i| f[i] - s.feet[leg.index()][i]).collect();
            assert!(norm(&err) < 1e-12, "foot {leg:?} off by {}", norm(&err));
            let jac = kin.foot_jacobian(leg);
            let fv: Vec<f64> = (0..3).map(|i| (0..18).map(|k| jac[i][k] * v[k]).sum()).collect();
            assert!(norm(&fv) < 1e-7, "foot {leg:?} moves at {}", norm(&fv));
        }
    }
}

#[test]
fn velocity_converges_orientation_exact_position_drift_small() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    // Start with the truth, but 0.3 m/s, 0.2 m/s, 0.1 m/s off in velocity and 2 cm off in height.
    let mut x0 = s.state(0.0);
    x0[2] += 0.02;
    x0[6] += 0.3;
    x0[7] -= 0.2;
    x0[8] += 0.1;
    est.reset(&x0).unwrap();
    let (mut max_vel, mut max_theta, mut max_omega, mut max_z) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let steps = (3.0 / DT) as usize;
    let mut last = Errors {
        pos: 0.0,
        z: 0.0,
        theta: 0.0,
        vel: 0.0,
        omega: 0.0,
    };
    for k in 1..=steps {
        let t = k as f64 * DT;
        let x = est.update(DT, &s.measurement(t)).unwrap();
        let e = errors(&x, &s.state(t));
        max_theta = max_theta.max(e.theta);
        max_omega = max_omega.max(e.omega);
        if t >= 0.5 {
            max_vel = max_vel.max(e.vel);
        }
        if t >= 1.0 {
            max_z = max_z.max(e.z);
        }
        last = e;
    }
    eprintln!(
        "noise-free: max |v err| after 0.5 s {max_vel:.2e} m/s, max θ err {max_theta:.2e}, \
         max ω err {max_omega:.2e}, max z err after 1 s {max_z:.2e} m, final |p err| {:.2e} m",
        last.pos
    );
    assert!(max_vel < 1e-4, "velocity error {max_vel}");
    assert!(max_theta < 1e-12, "orientation error {max_theta}");
    assert!(max_omega < 1e-12, "ω error {max_omega}");
    assert!(max_z < 1e-5, "height error {max_z}");
    // The horizontal position picks up the initial velocity error integrated over ~τ_v (0.3 m/s · 0.05 s
    // ≈ 1.5 cm, then frozen): bounded, not growing.
    assert!(last.pos < 0.03, "position error {}", last.pos);
}

#[test]
fn exact_start_drifts_little_over_ten_seconds() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(&s.state(0.0)).unwrap();
    let mut max = (0.0f64, 0.0f64);
    let steps = (10.0 / DT) as usize;
    for k in 1..=steps {
        let t = k as f64 * DT;
        let x = est.update(DT, &s.measurement(t)).unwrap();
        let e = errors(&x, &s.state(t));
        max = (max.0.max(e.pos), max.1.max(e.vel));
    }
    eprintln!(
        "exact start, 10 s: max |p err| {:.2e} m, max |v err| {:.2e} m/s",
        max.0, max.1
    );
    assert!(max.0 < 1e-5, "position drift {}", max.0);
    assert!(max.1 < 1e-4, "velocity error {}", max.1);
}

/// The whole-body state of an estimate on the moving, turning base: the true base pose and velocity (base
/// frame) as far as the estimate has them, the encoders and gyroscope of the sample, the feet where they
/// stand; contact points a sphere radius below the centres, none for a foot out of stance.
#[test]
fn the_body_state_is_the_estimated_base_with_the_samples_joints() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(&s.state(0.0)).unwrap();
    let t = 1.0;
    for k in 1..=(t / DT).round() as usize {
        est.update(DT, &s.measurement(k as f64 * DT)).unwrap();
    }
    let mut m = s.measurement(t);
    m.stance = [true, false, true, true];
    let body = est.body_state(&m).unwrap();
    let tr = s.traj.at(t);
    let r = rotation(tr.theta);
    let truth_q = config(tr.p, tr.theta, &m.q);
    for k in 0..NQ {
        assert!(
            (body.q[k] - truth_q[k]).abs() < 1e-5,
            "q[{k}]: {} against {}",
            body.q[k],
            truth_q[k]
        );
    }
    let v_base = mul_t(&r, tr.v);
    for k in 0..3 {
        assert!(
            (body.v[k] - v_base[k]).abs() < 1e-4,
            "v[{k}]: {} against {}",
            body.v[k],
            v_base[k]
        );
        assert_eq!(body.v[3 + k], m.gyro[k]);
    }
    assert_eq!(body.v[6..], m.dq[..]);
    let contacts = body.stance_contacts();
    assert!(contacts[1].is_none());
    for l in [0, 2, 3] {
        for c in 0..3 {
            assert!(
                (body.feet[l][c] - s.feet[l][c]).abs() < 1e-5,
                "foot {l}: {:?}",
                body.feet[l]
            );
        }
        let p = contacts[l].unwrap();
        assert!((p[0], p[1]) == (body.feet[l][0], body.feet[l][1]));
        assert!((p[2] - (body.feet[l][2] - s.desc.foot_radius)).abs() < 1e-15 && p[2].abs() < 1e-5);
    }
}

#[test]
fn first_update_starts_at_leg_odometry() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    let t = 0.123;
    let x = est.update(DT, &s.measurement(t)).unwrap();
    let truth = s.state(t);
    let e = errors(&x, &truth);
    assert!(e.vel < 1e-6, "velocity {}", e.vel);
    assert!(e.z < 1e-9, "height {}", e.z);
    assert!(e.theta < 1e-12 && e.omega < 1e-12);
    // Horizontal position starts at the base origin over (0, 0).
    let (pb, _) = est.base();
    assert_eq!((pb[0], pb[1]), (0.0, 0.0));
}

#[test]
fn swing_legs_are_ignored() {
    // FL and RR in swing with garbage joint rates: the estimate is as good as with four feet.
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(&s.state(0.0)).unwrap();
    let mut max_vel = 0.0f64;
    for k in 1..=1000 {
        let t = k as f64 * DT;
        let mut m = s.measurement(t);
        m.stance = [true, false, false, true];
        for j in 0..3 {
            m.dq[3 + j] = 10.0 * (t * (j + 1) as f64).sin();
            m.dq[6 + j] = -7.0;
        }
        let x = est.update(DT, &m).unwrap();
        max_vel = max_vel.max(errors(&x, &s.state(t)).vel);
    }
    assert!(max_vel < 1e-4, "velocity error {max_vel}");
}

/// Landing feet (FL and RR every 0.2 s, reported in stance while their joints still move, as a foot that
/// sinks and slides into its contact for 30 ms): ignored until they have been in stance for
/// `touchdown_settle` (40 ms), the estimate as good as with the two planted feet alone; counted from
/// their first stance sample (settle 0), they drag the velocity off.
#[test]
fn landing_feet_join_the_odometry_once_settled() {
    let s = Scenario::new(trot_like());
    let run = |touchdown_settle: f64| {
        let params = EstimatorParams {
            touchdown_settle,
            ..EstimatorParams::default()
        };
        let mut est = SrbEstimator::new(&s.desc, G, params).unwrap();
        est.reset(&s.state(0.0)).unwrap();
        let mut max_vel = 0.0f64;
        for k in 1..=1000 {
            let t = k as f64 * DT;
            let mut m = s.measurement(t);
            let phase = k % 100;
            let landing = (50..65).contains(&phase);
            m.stance = [true, phase >= 50, phase >= 50, true];
            if phase < 65 {
                // Swinging, then landing: FL's and RR's joints move as the true (still) feet's do not.
                for j in 0..3 {
                    m.dq[3 + j] += if landing {
                        3.0
                    } else {
                        10.0 * (t * (j + 1) as f64).sin()
                    };
                    m.dq[6 + j] -= if landing { 2.0 } else { 7.0 };
                }
            }
            let x = est.update(DT, &m).unwrap();
            max_vel = max_vel.max(errors(&x, &s.state(t)).vel);
        }
        max_vel
    };
    let settled = run(EstimatorParams::default().touchdown_settle);
    let unsettled = run(0.0);
    eprintln!("landing feet: max |v err| {settled:.2e} m/s settled, {unsettled:.2e} m/s counted at once");
    assert!(settled < 1e-4, "velocity error {settled}");
    assert!(unsettled > 0.05, "velocity error {unsettled}");
}

#[test]
fn flight_integrates_the_imu() {
    // No stance foot: velocity and position follow the accelerometer alone (ballistic with R f + g).
    let desc = RobotDescription::go2();
    let mut est = SrbEstimator::new(&desc, G, EstimatorParams::default()).unwrap();
    let x0 = [0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 0.0];
    est.reset(&x0).unwrap();
    let m = EstimatorMeasurement {
        quaternion: [1.0, 0.0, 0.0, 0.0],
        gyro: V3Na::zeros(),
        accel: V3Na::zeros(), // free fall
        q: [0.0; 12],
        dq: [0.0; 12],
        stance: [false; 4],
    };
    let mut x = x0;
    for _ in 0..100 {
        x = est.update(0.002, &m).unwrap();
    }
    let t = 0.2;
    assert!((x[6] - 1.0).abs() < 1e-12);
    assert!((x[8] - (2.0 - G * t)).abs() < 1e-9, "vz {}", x[8]);
    assert!((x[0] - 0.2).abs() < 1e-9);
    // Trapezoidal integration is exact for a constant acceleration.
    let z = 0.5 + 2.0 * t - 0.5 * G * t * t;
    assert!((x[2] - z).abs() < 1e-9, "z {} vs {z}", x[2]);
}

#[test]
fn imu_noise_and_bias_stay_bounded() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(&s.state(0.0)).unwrap();
    let mut noise = Noise(0x1234_5678_9abc_def1);
    // Gyro σ 0.02 rad/s, accelerometer σ 0.2 m/s² plus a bias (0.1, −0.1, 0.1) m/s², orientation σ 0.005 rad,
    // per sample at 500 Hz.
    let bias = [0.1, -0.1, 0.1];
    let (mut max_vel, mut max_theta, mut max_z, mut rms_vel, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0, 0);
    let steps = (5.0 / DT) as usize;
    let mut last_pos = 0.0;
    for k in 1..=steps {
        let t = k as f64 * DT;
        let mut m = s.measurement(t);
        let tr = s.traj.at(t);
        let th: V3 = core::array::from_fn(|i| tr.theta[i] + noise.gauss(0.005));
        m.quaternion = quaternion_wxyz(th);
        for i in 0..3 {
            m.gyro[i] += noise.gauss(0.02);
            m.accel[i] += bias[i] + noise.gauss(0.2);
        }
        let x = est.update(DT, &m).unwrap();
        let e = errors(&x, &s.state(t));
        max_theta = max_theta.max(e.theta);
        if t >= 0.5 {
            max_vel = max_vel.max(e.vel);
            max_z = max_z.max(e.z);
            rms_vel += e.vel * e.vel;
            n += 1;
        }
        last_pos = e.pos;
    }
    let rms_vel = (rms_vel / n as f64).sqrt();
    eprintln!(
        "IMU noise: max |v err| {max_vel:.2e} m/s (rms {rms_vel:.2e}), max θ err {max_theta:.2e} rad, \
         max z err {max_z:.2e} m, |p err| after 5 s {last_pos:.2e} m"
    );
    assert!(max_theta < 0.03, "orientation error {max_theta}");
    assert!(max_vel < 0.05, "velocity error {max_vel}");
    assert!(rms_vel < 0.02, "velocity rms error {rms_vel}");
    assert!(max_z < 0.01, "height error {max_z}");
    assert!(last_pos < 0.1, "position error {last_pos}");
}

#[test]
fn bad_input_is_an_error_and_leaves_the_estimate() {
    let s = Scenario::new(trot_like());
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(&s.state(0.0)).unwrap();
    let good = s.measurement(DT);
    let before = *est.state();
    let check = |est: &mut SrbEstimator, dt: f64, m: &EstimatorMeasurement, want: EstimatorError| {
        assert_eq!(est.update(dt, m), Err(want));
        assert_eq!(*est.state(), before);
    };
    for dt in [0.0, -DT, f64::NAN, f64::INFINITY, 0.2] {
        check(&mut est, dt, &good, EstimatorError::BadTimeStep);
    }
    let mut m = good;
    m.quaternion = [1.5, 0.0, 0.0, 0.0];
    check(&mut est, DT, &m, EstimatorError::NotUnitQuaternion);
    m.quaternion = [0.0; 4];
    check(&mut est, DT, &m, EstimatorError::NotUnitQuaternion);
    m.quaternion = [1e200, 0.0, 0.0, 1e200];
    check(&mut est, DT, &m, EstimatorError::NotUnitQuaternion);
    for field in 0..5 {
        let mut m = good;
        match field {
            0 => m.quaternion[2] = f64::NAN,
            1 => m.gyro[1] = f64::NAN,
            2 => m.accel[0] = f64::INFINITY,
            3 => m.q[7] = f64::NAN,
            _ => m.dq[11] = f64::NEG_INFINITY,
        }
        check(&mut est, DT, &m, EstimatorError::NonFinite);
    }
    // Overflowing (finite) rates: refused, not stored.
    let mut m = good;
    m.dq = [1e308; 12];
    m.gyro = V3Na::repeat(1e308);
    assert!(est.update(DT, &m).is_err());
    assert_eq!(*est.state(), before);
    let mut x = s.state(0.0);
    x[4] = f64::NAN;
    assert_eq!(est.reset(&x), Err(EstimatorError::NonFinite));
    assert_eq!(*est.state(), before);
    // Still works afterwards.
    assert!(est.update(DT, &good).is_ok());

    let bad_params = [
        EstimatorParams {
            velocity_time_constant: -1.0,
            ..Default::default()
        },
        EstimatorParams {
            height_time_constant: f64::NAN,
            ..Default::default()
        },
        EstimatorParams {
            max_dt: 0.0,
            ..Default::default()
        },
        EstimatorParams {
            quaternion_tolerance: 0.0,
            ..Default::default()
        },
        EstimatorParams {
            imu_position: V3Na::new(f64::NAN, 0.0, 0.0),
            ..Default::default()
        },
        EstimatorParams {
            touchdown_settle: -0.01,
            ..Default::default()
        },
        EstimatorParams {
            touchdown_settle: f64::NAN,
            ..Default::default()
        },
    ];
    for p in bad_params {
        assert_eq!(
            SrbEstimator::new(&s.desc, G, p).err(),
            Some(EstimatorError::BadParams)
        );
    }
    assert_eq!(
        SrbEstimator::new(&s.desc, f64::NAN, EstimatorParams::default()).err(),
        Some(EstimatorError::Description)
    );
    let mut desc = s.desc;
    desc.trunk.mass = f64::NAN;
    assert_eq!(
        SrbEstimator::new(&desc, G, EstimatorParams::default()).err(),
        Some(EstimatorError::Description)
    );
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -10.0f64..10.0,
        prop::num::f64::ANY,
        Just(f64::NAN),
        Just(1e308),
        Just(-1e308),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    /// Arbitrary numbers never panic, and an accepted update gives a finite state.
    #[test]
    fn arbitrary_input_never_panics(
        quat in prop::array::uniform4(any_f64()),
        gyro in prop::array::uniform3(any_f64()),
        accel in prop::array::uniform3(any_f64()),
        q in prop::array::uniform12(any_f64()),
        dq in prop::array::uniform12(any_f64()),
        stance in prop::array::uniform4(any::<bool>()),
        dt in any_f64(),
        normalize in any::<bool>(),
        steps in 1usize..4,
    ) {
        let desc = RobotDescription::go2();
        let mut est = SrbEstimator::new(&desc, G, EstimatorParams::default()).unwrap();
        let n = norm(&quat);
        let quaternion = if normalize && n.is_finite() && n > 1e-3 {
            quat.map(|c| c / n)
        } else {
            quat
        };
        let (gyro, accel) = (gyro.into(), accel.into());
        let m = EstimatorMeasurement { quaternion, gyro, accel, q, dq, stance };
        for _ in 0..steps {
            if let Ok(x) = est.update(dt, &m) {
                prop_assert!(x.iter().all(|v| v.is_finite()));
            }
        }
    }
}

/// Rolling feet: joint rates chosen so that every stance sphere rolls without slipping while the base moves
/// with a known velocity; the odometry with the foot's radius as its rolling radius gives that velocity
/// exactly, the one of spheres held in place does not.
#[test]
fn rolling_feet_odometry_recovers_the_base_velocity() {
    let desc = RobotDescription::go2();
    let model = Model::new(&desc, G).unwrap();
    let mut joints = [0.0; 12];
    for leg in LEGS {
        for j in 0..3 {
            joints[leg.motor_index(j)] = desc.home.q[leg.index()][j] + 0.05 * (j as f64 - 1.0);
        }
    }
    let theta = [0.03, -0.05, 0.4];
    let p_base = [0.0, 0.0, 0.3];
    let kin = model.kinematics(&config(p_base, theta, &joints)).unwrap();
    let r = rotation(theta);
    let gyro = [0.1, -0.6, 0.2];
    let omega = mul(&r, gyro);
    let v_base = [0.35, -0.1, 0.02];
    let up = [0.0, 0.0, desc.foot_radius];
    let mut dq = [0.0; 12];
    for leg in LEGS {
        // Σ_k (a_k × (p_c − p_k − r ẑ)) q̇_k = ω × r ẑ − v_b − ω × (p_c − p_b)
        let c = kin.foot(leg);
        let cols: [V3; 3] = core::array::from_fn(|j| {
            let k = leg.motor_index(j);
            let p = kin.links()[k].position;
            cross(
                kin.axes()[k].into(),
                [c[0] - p[0] - up[0], c[1] - p[1] - up[1], c[2] - p[2] - up[2]],
            )
        });
        let m: M3 = core::array::from_fn(|row| core::array::from_fn(|col| cols[col][row]));
        let arm = [c[0] - p_base[0], c[1] - p_base[1], c[2] - p_base[2]];
        let rhs = add(
            cross(omega, up),
            add(v_base.map(|v| -v), cross(omega, arm).map(|v| -v)),
        );
        let x = solve3(&m, rhs);
        for j in 0..3 {
            dq[leg.motor_index(j)] = x[j];
        }
    }
    let m = EstimatorMeasurement {
        quaternion: quaternion_wxyz(theta),
        gyro: gyro.into(),
        accel: mul_t(&r, [0.0, 0.0, G]).into(),
        q: joints,
        dq,
        stance: [true; 4],
    };
    let odometry = |rolling_radius: f64| {
        let params = EstimatorParams {
            rolling_radius,
            ..EstimatorParams::default()
        };
        let mut est = SrbEstimator::new(&desc, G, params).unwrap();
        est.update(DT, &m).unwrap();
        let o = est.odometry().unwrap();
        norm(&[o[0] - v_base[0], o[1] - v_base[1], o[2] - v_base[2]])
    };
    let (rolling, held) = (odometry(desc.foot_radius), odometry(0.0));
    assert!(rolling < 1e-9, "rolling odometry off by {rolling} m/s");
    assert!(
        held > 0.005,
        "a held sphere should misread a rolling one, off by only {held} m/s"
    );
}

/// A run of the trot-like motion from `x0` with pose fixes of the true base origin every 0.1 s, each
/// `latency_updates` updates late and with white noise `sigma` (m), stamped `taken_at_arrival` (wrong) or
/// at the update they are of (right); `imu_yaw_error` added to the IMU's yaw. Returns the largest
/// horizontal position error of the last second, the last yaw error and the estimator.
fn run_with_fixes(
    s: &Scenario,
    x0: &[f64; 12],
    latency_updates: usize,
    sigma: f64,
    taken_at_arrival: bool,
    imu_yaw_error: f64,
) -> (f64, f64, SrbEstimator) {
    use tandem_core::control::localization::PoseFix;
    let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
    est.reset(x0).unwrap();
    let mut noise = Noise(11);
    let steps = (3.0 / DT) as usize;
    let (mut worst, mut yaw_err) = (0.0f64, 0.0);
    for k in 1..=steps {
        let t = k as f64 * DT;
        let mut m = s.measurement(t);
        let mut theta = s.traj.at(t).theta;
        theta[2] += imu_yaw_error;
        m.quaternion = quaternion_wxyz(theta);
        let x = est.update(DT, &m).unwrap();
        if k % 50 == 0 && k > latency_updates {
            let then = (k - latency_updates) as f64 * DT;
            let tr = s.traj.at(then);
            let fix = PoseFix {
                taken: if taken_at_arrival {
                    est.localization().time()
                } else {
                    est.localization().time() - latency_updates as f64 * DT
                },
                xy: [tr.p[0] + noise.gauss(sigma), tr.p[1] + noise.gauss(sigma)],
                variance: [(sigma * sigma).max(1e-6); 2],
                heading: Some((tr.theta[2], 1e-4)),
            };
            // Outliers are counted by the estimator (the decimetres test asserts how many).
            let _ = est.fuse(&fix);
        }
        let truth = s.state(t);
        if t > 2.0 {
            worst = worst.max(libm::hypot(x[0] - truth[0], x[1] - truth[1]));
        }
        yaw_err = wrap(est.state()[5] - truth[5]);
    }
    (worst, yaw_err, est)
}

#[test]
fn delayed_pose_fixes_are_fused_at_the_time_they_were_taken() {
    // Noise-free fixes 80 ms late of a base swaying at up to 0.2 m/s: compared with the estimate of the
    // time they were taken they agree with it (the estimate stays exact); taken as fixes of their arrival
    // they drag it toward where the base was.
    let s = Scenario::new(trot_like());
    let (right, _, _) = run_with_fixes(&s, &s.state(0.0), 40, 0.0, false, 0.0);
    let (wrong, _, _) = run_with_fixes(&s, &s.state(0.0), 40, 0.0, true, 0.0);
    eprintln!("80 ms late fixes: max |xy err| {right:.2e} m at their time, {wrong:.2e} m at their arrival");
    assert!(right < 1e-5, "error {right}");
    assert!(wrong > 3e-3, "error {wrong}");
}

#[test]
fn pose_fixes_take_back_a_start_pose_off_by_decimetres() {
    // The start 25 cm off: the first fixes are outliers (the gate), the eleventh relocalizes, and the
    // noisy fixes (1.5 cm) then hold the estimate within a few millimetres.
    let s = Scenario::new(trot_like());
    let mut x0 = s.state(0.0);
    x0[0] += 0.2;
    x0[1] -= 0.15;
    let (worst, _, est) = run_with_fixes(&s, &x0, 40, 0.015, false, 0.0);
    let (accepted, rejected, relocalized) = est.localization().counts();
    eprintln!(
        "start 25 cm off: max |xy err| in the last second {worst:.2e} m; fixes {accepted} fused, \
         {rejected} outliers, {relocalized} relocalization; σ {:.2e} m",
        est.localization().position_std()
    );
    assert_eq!((rejected, relocalized), (11, 1));
    assert!(worst < 0.015, "error {worst}");
    assert!(est.localization().position_std() < 0.01);
}

#[test]
fn heading_fixes_take_out_the_imu_yaw_error() {
    // The IMU's yaw 0.05 rad off: the odometry turns the base's motion by it. Fixes with the true heading
    // (variance 1e-4 rad²) learn the offset.
    let s = Scenario::new(trot_like());
    let (_, yaw_err, est) = run_with_fixes(&s, &s.state(0.0), 40, 0.0, false, 0.05);
    let (_, no_fix_err, _) = {
        let mut est = SrbEstimator::new(&s.desc, G, EstimatorParams::default()).unwrap();
        est.reset(&s.state(0.0)).unwrap();
        let mut theta = s.traj.at(DT).theta;
        theta[2] += 0.05;
        let mut m = s.measurement(DT);
        m.quaternion = quaternion_wxyz(theta);
        est.update(DT, &m).unwrap();
        (0.0, wrap(est.state()[5] - s.state(DT)[5]), ())
    };
    eprintln!(
        "IMU yaw 0.05 rad off: yaw error {yaw_err:.2e} rad after 3 s of fixes ({no_fix_err:.2e} without), \
         offset learnt {:.4} rad",
        est.localization().heading_offset()
    );
    assert!((no_fix_err - 0.05).abs() < 1e-9);
    assert!(yaw_err.abs() < 0.004, "yaw error {yaw_err}");
    assert!((est.localization().heading_offset() + 0.05).abs() < 0.004);
}
