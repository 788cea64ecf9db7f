//! Properties the dynamics must have whatever the numbers: the algorithms agree with one another, with the
//! calculus (dual-number derivatives of the kinematics) and with the description's own rigid-body sums.

use super::*;
use crate::math::dual::{jacobian, Dual};
use crate::math::max_or_nan;
use crate::math::vec3;
use crate::robot::{RobotDescription, LEGS};
use proptest::prelude::*;

fn robots() -> [RobotDescription; 3] {
    [
        RobotDescription::go2(),
        RobotDescription::go1(),
        RobotDescription::a1(),
    ]
}

fn model(robot: &RobotDescription) -> Model {
    Model::new(robot, 9.81).expect("physical description")
}

/// A configuration of `robot`: base at `p`, orientation `quat` (x, y, z, w) normalised, each joint at the
/// fraction `u` of its range.
fn configuration(robot: &RobotDescription, p: [f64; 3], quat: [f64; 4], u: [f64; 12]) -> [f64; NQ] {
    let n = quat.iter().map(|c| c * c).sum::<f64>().sqrt();
    let mut q = [0.0; NQ];
    q[..3].copy_from_slice(&p);
    for i in 0..4 {
        q[3 + i] = quat[i] / n;
    }
    for leg in LEGS {
        for (j, spec) in robot.leg(leg).joints.iter().enumerate() {
            let k = leg.motor_index(j);
            q[7 + k] = spec.lower + u[k] * (spec.upper - spec.lower);
        }
    }
    q
}

/// `q` moved along the velocity-space direction `d` to first order (all a dual-number derivative sees):
/// `p + R d_lin`, `quat + ½ quat ⊗ (d_ang, 0)`, joints `+ d_joints`.
fn displaced<S: Scalar>(q: &[f64; NQ], r: &vec3::M3<f64>, d: &[S; NV]) -> [S; NQ] {
    let lin = vec3::V3::new(d[0], d[1], d[2]);
    let w = vec3::V3::new(d[3], d[4], d[5]);
    let mut out = q.map(S::c);
    let moved = vec3::mul_const(r, lin);
    for i in 0..3 {
        out[i] += moved[i];
    }
    let u: vec3::V3<S> = vec3::lift(vec3::V3::new(q[3], q[4], q[5]));
    let vector = vec3::add(vec3::scale(w, q[6]), vec3::cross(u, w));
    for i in 0..3 {
        out[3 + i] += vector[i].scale(0.5);
    }
    out[6] -= vec3::dot(u, w).scale(0.5);
    for k in 0..12 {
        out[7 + k] += d[6 + k];
    }
    out
}

fn inf_norm(x: impl IntoIterator<Item = f64>) -> f64 {
    x.into_iter().fold(0.0, |m, v| max_or_nan(m, v.abs()))
}

/// `‖a − b‖∞ ≤ tol · max(1, ‖b‖∞)`.
fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    let err = inf_norm(a.iter().zip(b).map(|(x, y)| x - y));
    err <= tol * inf_norm(b.iter().copied()).max(1.0)
}

/// Cholesky factorization succeeds with positive pivots.
fn positive_definite(m: &[[f64; NV]; NV]) -> bool {
    let mut l = [[0.0; NV]; NV];
    for i in 0..NV {
        for j in 0..=i {
            let s: f64 = m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    return false;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    true
}

fn state_strategy() -> impl Strategy<Value = (usize, [f64; NQ], [f64; NV], [f64; NV])> {
    (
        0usize..3,
        prop::array::uniform3(-2.0f64..2.0),
        prop::array::uniform4(-1.0f64..1.0),
        prop::array::uniform12(0.0f64..1.0),
        prop::array::uniform18(-4.0f64..4.0),
        prop::array::uniform18(-10.0f64..10.0),
    )
        .prop_filter("quaternion away from zero", |(_, _, quat, ..)| {
            quat.iter().map(|c| c * c).sum::<f64>() > 0.01
        })
        .prop_map(|(which, p, quat, u, v, a)| (which, configuration(&robots()[which], p, quat, u), v, a))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn mass_matrix_is_symmetric_positive_definite((which, q, _v, _a) in state_strategy()) {
        let m = model(&robots()[which]);
        let mass = m.mass_matrix(&m.kinematics(&q).unwrap());
        for r in 0..NV {
            for c in 0..NV {
                prop_assert_eq!(mass[r][c], mass[c][r]);
            }
        }
        prop_assert!(positive_definite(&mass));
    }

    /// RNEA and CRBA are independent algorithms: `rnea(q, v, a) = M(q) a + h(q, v)`.
    #[test]
    fn rnea_is_mass_matrix_times_acceleration_plus_bias((which, q, v, a) in state_strategy()) {
        let m = model(&robots()[which]);
        let kin = m.kinematics(&q).unwrap();
        let tau = m.rnea(&kin, &v, &a).unwrap();
        let mass = m.mass_matrix(&kin);
        let h = m.bias_forces(&kin, &v).unwrap();
        let sum: [f64; NV] = core::array::from_fn(|r| (0..NV).map(|c| mass[r][c] * a[c]).sum::<f64>() + h[r]);
        prop_assert!(close(&sum, &tau, 1e-12), "{:?} vs {:?}", sum, tau);
    }

    /// RNEA on dual numbers: its derivative in the acceleration is the CRBA's mass matrix.
    #[test]
    fn rnea_derivative_in_acceleration_is_the_mass_matrix((which, q, v, a) in state_strategy()) {
        let m = model(&robots()[which]);
        let mass = m.mass_matrix(&m.kinematics(&q).unwrap());
        let kin = m.kinematics(&q.map(Dual::<NV>::c)).unwrap();
        let v = v.map(Dual::c);
        let mut jac = [[0.0; NV]; NV];
        jacobian(|a: &[Dual<NV>; NV]| m.rnea(&kin, &v, a).unwrap(), &a, &mut jac);
        for r in 0..NV {
            prop_assert!(close(&jac[r], &mass[r], 1e-12), "row {}: {:?} vs {:?}", r, jac[r], mass[r]);
        }
    }

    /// `J v` is the rate of the foot positions as `q` moves along `v`: the Jacobian is the dual-number
    /// derivative of the forward kinematics (through the base's velocity-to-configuration map).
    #[test]
    fn foot_jacobian_is_the_derivative_of_foot_position((which, q, _v, _a) in state_strategy()) {
        let m = model(&robots()[which]);
        let kin = m.kinematics(&q).unwrap();
        let r = kin.base().rotation;
        let feet = |d: &[Dual<NV>; NV]| {
            let k = m.kinematics(&displaced(&q, &r, d)).unwrap();
            let f = LEGS.map(|leg| k.foot(leg));
            core::array::from_fn::<_, 12, _>(|i| f[i / 3][i % 3])
        };
        let mut want = [[0.0; NV]; 12];
        let values = jacobian(feet, &[0.0; NV], &mut want);
        for leg in LEGS {
            let got = kin.foot_jacobian(leg);
            for row in 0..3 {
                let i = 3 * leg.index() + row;
                prop_assert_eq!(values[i], kin.foot(leg)[row]);
                prop_assert!(close(&got[row], &want[i], 1e-12), "{} row {}", leg.name(), row);
            }
        }
    }

    /// `J̇ v` is the rate of `J(q) v` as `q` moves along `v` with `v` held: a dual-number directional
    /// derivative of the Jacobian.
    #[test]
    fn foot_drift_is_the_derivative_of_jacobian_times_velocity((which, q, v, _a) in state_strategy()) {
        let m = model(&robots()[which]);
        let kin = m.kinematics(&q).unwrap();
        let drifts = m.foot_drifts(&kin, &v).unwrap();
        let along = v.map(|x| Dual::<1> { v: 0.0, d: [x] });
        let moving = m.kinematics(&displaced(&q, &kin.base().rotation, &along)).unwrap();
        for leg in LEGS {
            let jac = moving.foot_jacobian(leg);
            let rate: [f64; 3] = core::array::from_fn(|row| {
                (0..NV).map(|c| jac[row][c].scale(v[c])).fold(Dual::c(0.0), |s, x| s + x).d[0]
            });
            prop_assert!(close(drifts[leg.index()].as_slice(), &rate, 1e-12), "{}: {:?} vs {:?}", leg.name(),
                drifts[leg.index()], rate);
        }
    }

    /// The base block of M is the whole robot's spatial inertia, and at rest the base rows of h are the
    /// weight and its moment: both must match `RobotDescription::composite`, an independent sum of the same
    /// links.
    #[test]
    fn base_block_is_the_composite_rigid_body((which, q, _v, _a) in state_strategy()) {
        let robot = robots()[which];
        let m = model(&robot);
        let kin = m.kinematics(&q).unwrap();
        let mass = m.mass_matrix(&kin);
        let legs: [[f64; 3]; 4] = core::array::from_fn(|l| core::array::from_fn(|j| q[7 + 3 * l + j]));
        let c = robot.composite(&legs);
        let total = robot.total_mass();
        prop_assert!((c.mass - total).abs() <= 1e-12 * total);
        let h = vec3::scale(c.com, total);
        let cc = vec3::dot(c.com, c.com);
        for r in 0..3 {
            for k in 0..3 {
                let identity = if r == k { 1.0 } else { 0.0 };
                prop_assert!((mass[r][k] - total * identity).abs() <= 1e-12 * total);
                let about_origin = c.inertia[(r, k)] + total * (cc * identity - c.com[r] * c.com[k]);
                prop_assert!((mass[3 + r][3 + k] - about_origin).abs() <= 1e-12);
            }
        }
        let hx = [[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]];
        for r in 0..3 {
            for k in 0..3 {
                prop_assert!((mass[3 + r][k] - hx[r][k]).abs() <= 1e-12);
            }
        }
        let bias = m.bias_forces(&kin, &[0.0; NV]).unwrap();
        let rot = &kin.base().rotation;
        let weight = vec3::scale(vec3::V3::new(rot[(2, 0)], rot[(2, 1)], rot[(2, 2)]), total * 9.81);
        let moment = vec3::cross(c.com, weight);
        for i in 0..3 {
            prop_assert!((bias[i] - weight[i]).abs() <= 1e-12 * total * 9.81);
            prop_assert!((bias[3 + i] - moment[i]).abs() <= 1e-12 * total * 9.81);
        }
    }

    /// Every link frame and foot is the description's own forward kinematics (`leg_frames`,
    /// `foot_position`, in the base frame) carried into the world by the base placement.
    #[test]
    fn placements_follow_the_description((which, q, _v, _a) in state_strategy()) {
        let robot = robots()[which];
        let kin = model(&robot).kinematics(&q).unwrap();
        let base = kin.base();
        let world = |p: vec3::V3<f64>| vec3::add(base.position, vec3::mul(&base.rotation, p));
        for leg in LEGS {
            let k = leg.motor_index(0);
            let lq = [q[7 + k], q[8 + k], q[9 + k]];
            let frames = robot.leg_frames(leg, lq);
            let foot = world(robot.foot_position(leg, lq));
            prop_assert!(close(kin.foot(leg).as_slice(), foot.as_slice(), 1e-14));
            for (j, pose) in [frames.hip, frames.thigh, frames.calf].iter().enumerate() {
                let link = &kin.links()[k + j];
                prop_assert!(close(link.position.as_slice(), world(pose.position).as_slice(), 1e-14));
                let rotation = vec3::mat_mul(&base.rotation, &pose.rotation);
                prop_assert!(close(link.rotation.as_slice(), rotation.as_slice(), 1e-14));
            }
        }
    }
}

#[test]
fn bad_input_is_an_error() {
    let robot = RobotDescription::go2();
    let m = model(&robot);
    let mut q = configuration(&robot, [0.0; 3], [0.0, 0.0, 0.0, 1.0], [0.5; 12]);
    let kin = m.kinematics(&q).unwrap();
    let mut nan = [0.0; NV];
    nan[7] = f64::NAN;
    assert_eq!(
        m.rnea(&kin, &nan, &[0.0; NV]).unwrap_err(),
        DynamicsError::NonFinite
    );
    assert_eq!(
        m.rnea(&kin, &[0.0; NV], &nan).unwrap_err(),
        DynamicsError::NonFinite
    );
    assert_eq!(m.bias_forces(&kin, &nan).unwrap_err(), DynamicsError::NonFinite);
    assert_eq!(m.foot_drifts(&kin, &nan).unwrap_err(), DynamicsError::NonFinite);
    q[6] = 1.01;
    assert_eq!(m.kinematics(&q).unwrap_err(), DynamicsError::NotUnitQuaternion);
    q[6] = 0.0;
    assert_eq!(m.kinematics(&q).unwrap_err(), DynamicsError::NotUnitQuaternion);
    q[6] = 1.0;
    q[10] = f64::INFINITY;
    assert_eq!(m.kinematics(&q).unwrap_err(), DynamicsError::NonFinite);
    assert_eq!(
        Model::new(&robot, f64::NAN).unwrap_err(),
        DynamicsError::NonFinite
    );
    let mut broken = robot;
    broken.legs[2].thigh.mass = -1.0;
    assert_eq!(Model::new(&broken, 9.81).unwrap_err(), DynamicsError::Description);
    let mut broken = robot;
    broken.legs[1].calf_offset[2] = f64::NAN;
    assert_eq!(Model::new(&broken, 9.81).unwrap_err(), DynamicsError::Description);
}

/// A quaternion that has drifted from unit length within the tolerance is used normalised.
#[test]
fn nearly_unit_quaternion_is_normalised() {
    let robot = RobotDescription::go2();
    let m = model(&robot);
    let q = configuration(&robot, [0.1, 0.2, 0.3], [0.3, -0.2, 0.5, 0.7], [0.3; 12]);
    let mut scaled = q;
    for c in &mut scaled[3..7] {
        *c *= 1.0 + 2e-7;
    }
    let (a, b) = (m.kinematics(&q).unwrap(), m.kinematics(&scaled).unwrap());
    assert!(close(
        a.base().rotation.as_slice(),
        b.base().rotation.as_slice(),
        1e-15
    ));
}
