//! Between the core's plain numbers and the Go2's messages: the sensor sample of a `LowState_`, the
//! `LowCmd_` of twelve joint commands, never beyond the torque limits.

use tandem_core::control::estimator::EstimatorMeasurement;
use tandem_core::math::vec3::V3;
use tandem_core::robot::NUM_JOINTS;
use tandem_core::wbc::JointCommand;
use tandem_core::wire::go2::{LowCmd, LowState};

/// The estimator's sample of a state; `stance` as the gait has it.
pub fn measurement(s: &LowState, stance: [bool; 4]) -> EstimatorMeasurement {
    let imu = &s.imu_state;
    EstimatorMeasurement {
        quaternion: imu.quaternion.map(f64::from),
        gyro: V3::from(imu.gyroscope.map(f64::from)),
        accel: V3::from(imu.accelerometer.map(f64::from)),
        q: core::array::from_fn(|j| f64::from(s.motor_state[j].q)),
        dq: core::array::from_fn(|j| f64::from(s.motor_state[j].dq)),
        stance,
    }
}

/// A command whose torque, as the motor driver computes it at the measured `q`, `dq`
/// (`τ = τ_ff + kp (q_des − q) + kd (q̇_des − q̇)`), stays within `±limit`, and whose `τ_ff` does too: `τ_ff`
/// is clipped first; if the PD terms alone would still push the total past the limit, `kp` and `kd` are
/// scaled down together. A term whose gain is zero adds nothing whatever the measurement; when the
/// measurement leaves the PD terms unknown (NaN) only `τ_ff` is clipped.
pub fn limited(c: &JointCommand, q: f64, dq: f64, limit: f64) -> JointCommand {
    let pd = c.pd_torque(q, dq);
    if !pd.is_finite() {
        return JointCommand {
            tau_ff: c.tau_ff.clamp(-limit, limit),
            ..*c
        };
    }
    let tau_ff = c.tau_ff.clamp(-limit - pd, limit - pd).clamp(-limit, limit);
    let total = tau_ff + pd;
    let scale = if total.abs() > limit && pd != 0.0 {
        ((limit.copysign(total) - tau_ff) / pd).clamp(0.0, 1.0)
    } else {
        1.0
    };
    JointCommand {
        tau_ff,
        kp: c.kp * scale,
        kd: c.kd * scale,
        ..*c
    }
}

/// The `LowCmd_` of `commands` (motor index order) on Unitree's starting command
/// ([`LowCmd::sdk_default`]: the eight motor slots a Go2 does not have stay in servo mode with no gains),
/// CRC set.
pub fn low_cmd(commands: &[JointCommand; NUM_JOINTS]) -> LowCmd {
    let mut cmd = LowCmd::sdk_default();
    for (m, c) in cmd.motor_cmd.iter_mut().zip(commands) {
        m.q = c.q_des as f32;
        m.dq = c.qd_des as f32;
        m.kp = c.kp as f32;
        m.kd = c.kd as f32;
        m.tau = c.tau_ff as f32;
    }
    cmd.set_crc();
    cmd
}

/// The joint commands `cmd` carries, back in `f64` (exactly: every `f32` is an `f64`): what the motors
/// will be told, for the last check before the wire.
pub fn sent(cmd: &LowCmd) -> [JointCommand; NUM_JOINTS] {
    core::array::from_fn(|j| {
        let m = &cmd.motor_cmd[j];
        JointCommand {
            tau_ff: f64::from(m.tau),
            q_des: f64::from(m.q),
            qd_des: f64::from(m.dq),
            kp: f64::from(m.kp),
            kd: f64::from(m.kd),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_commands_stay_within_the_limit_at_the_measured_state() {
        let limit = 23.7;
        let mut worst: f64 = 0.0;
        for (tau_ff, kp, q_des, kd, qd_des) in [
            (100.0, 0.0, 0.0, 0.0, 0.0),
            (-100.0, 20.0, 0.3, 1.0, 0.0),
            (10.0, 60.0, 1.0, 5.0, 10.0),
            (0.0, 300.0, -1.0, 0.0, 0.0),
            (5.0, 20.0, 0.1, 1.0, 0.0),
        ] {
            let c = JointCommand {
                tau_ff,
                q_des,
                qd_des,
                kp,
                kd,
            };
            let (q, dq) = (0.05, -0.5);
            let l = limited(&c, q, dq, limit);
            let total = l.torque(q, dq);
            assert!(
                total.abs() <= limit + 1e-9 && l.tau_ff.abs() <= limit,
                "{c:?} → {l:?}: {total}"
            );
            worst = worst.max(total.abs());
        }
        // A command within the limit is passed through unchanged.
        let c = JointCommand {
            tau_ff: 1.0,
            q_des: 0.1,
            qd_des: 0.0,
            kp: 20.0,
            kd: 1.0,
        };
        assert_eq!(limited(&c, 0.0, 0.0, limit), c);
        assert!(worst > limit * 0.99);
    }

    #[test]
    fn an_unknown_measurement_does_not_panic_and_clips_the_torque() {
        let damping = JointCommand {
            kd: 2.0,
            ..JointCommand::default()
        };
        assert_eq!(limited(&damping, f64::NAN, 0.5, 10.0), damping);
        let c = JointCommand {
            tau_ff: 50.0,
            kp: 20.0,
            ..JointCommand::default()
        };
        let l = limited(&c, f64::NAN, f64::INFINITY, 10.0);
        assert_eq!((l.tau_ff, l.kp), (10.0, 20.0));
    }

    #[test]
    fn measurement_reads_the_imu_and_joints() {
        let mut s = LowState::default();
        s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        s.imu_state.accelerometer = [0.0, 0.0, 9.81];
        s.motor_state[4].q = 0.5;
        let m = measurement(&s, [true; 4]);
        assert_eq!(m.quaternion, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.q[4], 0.5);
        assert!((m.accel[2] - 9.81).abs() < 1e-6);
    }
}
