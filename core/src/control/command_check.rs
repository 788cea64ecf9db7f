//! The last line before the wire: what a host checks of every joint command it is about to send, in the
//! precision it sends it (a Go2's `LowCmd_` carries `f32`), after the torque limiter. The limiter keeps a
//! finite command's torque within the motor's limit; this check catches what no limiter should be trusted
//! with — a NaN that `clamp` passes through, a position target beyond the joint's range, a gain no
//! controller of ours commands, a torque the limiter failed to bound — and turns it into a fault with its
//! own name. Whatever fails here is not sent: the host sends damping instead and the team stops.

use crate::robot::{RobotDescription, NUM_JOINTS};
use crate::wbc::JointCommand;

/// The bounds a joint command must keep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandBounds {
    /// The largest position gain sent (N m/rad) and velocity gain (N m s/rad).
    pub max_kp: f64,
    pub max_kd: f64,
}

impl Default for CommandBounds {
    /// Above anything the runtime commands: the WBC's swing joints take kp 20, kd 1, the stand-up
    /// Unitree's example's kp 60, kd 5.
    fn default() -> Self {
        CommandBounds {
            max_kp: 100.0,
            max_kd: 10.0,
        }
    }
}

/// What was wrong with a command, and the offending value.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum CommandDefect {
    /// A field is NaN or infinite (the first such field's value).
    NonFinite,
    /// A position target outside the joint's range, with a non-zero position gain.
    Position { q_des: f64 },
    /// A gain negative or above its bound.
    Gain { gain: f64 },
    /// The torque the motor would apply at the measured state exceeds its limit.
    Torque { tau: f64 },
}

/// Slack of the torque check (N m): the limiter bounds the torque in `f64`, the wire rounds each of the
/// five numbers to `f32` (a relative 6e-8), which moves the torque by at most about
/// `6e-8 (|τ_ff| + 2 kp |q_des − q| + 2 kd |q̇_des − q̇|)`, below 1e-4 N m for the bounded gains and any
/// angle and rate a Go2 reaches; 1e-3 N m is a tenth of a percent of the smallest motor's limit.
pub const TORQUE_SLACK: f64 = 1e-3;

/// Checks `commands` (motor index order, as they go on the wire) against the joints of `desc`, `bounds`
/// and the torque limits `torque_limit`, at the measured angles `q` and rates `dq`. The first defect found
/// and its joint, if any.
///
/// A term whose gain is zero adds nothing to the torque whatever the measurement (as the limiter counts
/// it); a term with a gain and an unknown (NaN) measurement makes the torque unknown, which is a defect:
/// the command cannot be shown to be within the limit.
pub fn check_commands(
    commands: &[JointCommand; NUM_JOINTS],
    desc: &RobotDescription,
    bounds: &CommandBounds,
    torque_limit: &[f64; NUM_JOINTS],
    q: &[f64; NUM_JOINTS],
    dq: &[f64; NUM_JOINTS],
) -> Option<(usize, CommandDefect)> {
    (0..NUM_JOINTS)
        .find_map(|j| check_one(&commands[j], desc, j, bounds, torque_limit[j], q[j], dq[j]).map(|d| (j, d)))
}

fn check_one(
    c: &JointCommand,
    desc: &RobotDescription,
    joint: usize,
    bounds: &CommandBounds,
    limit: f64,
    q: f64,
    dq: f64,
) -> Option<CommandDefect> {
    if ![c.tau_ff, c.q_des, c.qd_des, c.kp, c.kd]
        .iter()
        .all(|v| v.is_finite())
    {
        return Some(CommandDefect::NonFinite);
    }
    for (gain, max) in [(c.kp, bounds.max_kp), (c.kd, bounds.max_kd)] {
        if !(0.0..=max).contains(&gain) {
            return Some(CommandDefect::Gain { gain });
        }
    }
    let spec = desc.joint(joint);
    // The range as the wire's `f32` carries it: a target clamped to a stop, rounded for the wire, may
    // land a rounding outside the `f64` stop (−2.7227 becomes −2.72270012).
    let wire = |v: f64| f64::from(v as f32);
    if c.kp != 0.0 && !(wire(spec.lower)..=wire(spec.upper)).contains(&c.q_des) {
        return Some(CommandDefect::Position { q_des: c.q_des });
    }
    let tau = c.torque(q, dq);
    // An unknown (NaN) torque is not a bounded one.
    if tau.is_nan() || tau.abs() > limit + TORQUE_SLACK {
        return Some(CommandDefect::Torque { tau });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::safety::damping_command;

    fn setup() -> (RobotDescription, [f64; NUM_JOINTS], [f64; NUM_JOINTS]) {
        let desc = RobotDescription::go2();
        let limit = core::array::from_fn(|j| desc.joint(j).torque_limit);
        let q = core::array::from_fn(|j| 0.5 * (desc.joint(j).lower + desc.joint(j).upper));
        (desc, limit, q)
    }

    #[test]
    fn damping_and_a_stiff_hold_pass() {
        let (desc, limit, q) = setup();
        let b = CommandBounds::default();
        let dq = [0.3; NUM_JOINTS];
        assert_eq!(
            check_commands(&damping_command(2.0), &desc, &b, &limit, &q, &dq),
            None
        );
        let hold = q.map(|q| JointCommand {
            tau_ff: 1.0,
            q_des: q + 0.01,
            qd_des: 0.0,
            kp: 60.0,
            kd: 5.0,
        });
        assert_eq!(check_commands(&hold, &desc, &b, &limit, &q, &dq), None);
    }

    #[test]
    fn each_defect_is_named_with_its_joint() {
        let (desc, limit, q) = setup();
        let b = CommandBounds::default();
        let dq = [0.0; NUM_JOINTS];
        let good = JointCommand {
            q_des: q[4],
            kp: 20.0,
            kd: 1.0,
            ..JointCommand::default()
        };
        let with = |c: JointCommand| {
            let mut all = damping_command(2.0);
            all[4] = c;
            check_commands(&all, &desc, &b, &limit, &q, &dq)
        };
        assert_eq!(with(good), None);
        let cases = [
            (
                JointCommand {
                    tau_ff: f64::NAN,
                    ..good
                },
                CommandDefect::NonFinite,
            ),
            (
                JointCommand {
                    qd_des: f64::INFINITY,
                    ..good
                },
                CommandDefect::NonFinite,
            ),
            (
                JointCommand { kp: 150.0, ..good },
                CommandDefect::Gain { gain: 150.0 },
            ),
            (
                JointCommand { kd: -1.0, ..good },
                CommandDefect::Gain { gain: -1.0 },
            ),
            (
                JointCommand {
                    q_des: desc.joint(4).upper + 0.1,
                    kp: 1.0,
                    ..good
                },
                CommandDefect::Position {
                    q_des: desc.joint(4).upper + 0.1,
                },
            ),
            (
                JointCommand {
                    tau_ff: limit[4] + 0.01,
                    ..good
                },
                CommandDefect::Torque { tau: limit[4] + 0.01 },
            ),
        ];
        for (c, want) in cases {
            assert_eq!(with(c), Some((4, want)), "{c:?}");
        }
        // A position target past the range is harmless without a position gain.
        assert_eq!(
            with(JointCommand {
                q_des: 9.0,
                kp: 0.0,
                ..good
            }),
            None
        );
        // A target at the stop as the wire rounds it passes; one a hair beyond does not.
        let stop = desc.joint(4).upper;
        for (q_des, passes) in [(f64::from(stop as f32), true), (stop + 1e-4, false)] {
            let c = JointCommand {
                q_des,
                kp: 1.0,
                tau_ff: -(q_des - q[4]),
                ..good
            };
            assert_eq!(with(c).is_none(), passes, "{c:?}");
        }
    }

    #[test]
    fn an_unknown_measurement_fails_a_command_with_gains_only() {
        let (desc, limit, q) = setup();
        let b = CommandBounds::default();
        let mut dq = [0.0; NUM_JOINTS];
        dq[0] = f64::NAN;
        let kp_only = q.map(|q| JointCommand {
            q_des: q,
            kp: 20.0,
            ..JointCommand::default()
        });
        assert_eq!(check_commands(&kp_only, &desc, &b, &limit, &q, &dq), None);
        assert!(matches!(
            check_commands(&damping_command(2.0), &desc, &b, &limit, &q, &dq),
            Some((0, CommandDefect::Torque { tau })) if tau.is_nan()
        ));
    }
}
