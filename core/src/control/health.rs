//! What a robot's own sensors say about it, checked at every state it sends: a trunk tilted or sunk as a
//! fall begins, a joint spinning past its rated speed, a motor too hot, reporting an error or losing its
//! packets, a battery nearly empty, a sensor stream whose clock has stopped (a frozen or replayed stream
//! passes its checksum), and the operator's stop on the robot's own remote. Each is a latched fault with
//! its own name ([`Fault`]); the host maps its robot's message into a [`Reading`].

use crate::control::safety::Fault;
use crate::robot::{RobotDescription, NUM_JOINTS};

/// Thresholds of the health monitors.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HealthLimits {
    /// The trunk's tilt from upright (rad) that faults: a trot rolls and pitches a few degrees, a push
    /// some 15°; past 40° the robot is falling.
    pub max_tilt_rad: f64,
    /// The trunk's height (m, the estimate's) below which a standing robot faults (the Go2 stands at
    /// about 0.3 m and lies at about 0.1 m).
    pub min_trunk_height_m: f64,
    /// A joint faster than this fraction of its rated speed faults.
    pub joint_speed_fraction: f64,
    /// A motor hotter than this faults (°C; the Go2's motors report whole degrees).
    pub max_motor_temperature_c: u8,
    /// More packets lost by one motor than this within a second fault.
    pub max_motor_lost_per_s: u32,
    /// A battery charge below this faults (%).
    pub min_battery_percent: u8,
    /// A robot clock (`tick`) that has not advanced for this long while states arrive faults (s).
    pub frozen_tick_s: f64,
}

impl Default for HealthLimits {
    fn default() -> Self {
        HealthLimits {
            max_tilt_rad: 0.7,
            min_trunk_height_m: 0.15,
            joint_speed_fraction: 1.0,
            // Unitree's motors protect themselves at about 90 °C.
            max_motor_temperature_c: 85,
            // A tenth of a 500 Hz stream.
            max_motor_lost_per_s: 50,
            min_battery_percent: 10,
            // The stale-state threshold's 10 ms.
            frozen_tick_s: 0.010,
        }
    }
}

/// One state's health readings, in the robot's terms mapped to plain numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Host time of the state (s).
    pub t: f64,
    /// The robot's own clock (its `tick`).
    pub tick: u32,
    /// The IMU's orientation, `(w, x, y, z)`, trunk to world.
    pub quaternion: [f64; 4],
    /// The trunk's estimated height (m), when the robot is meant to stand (`None` while it lies or stands
    /// up).
    pub trunk_height: Option<f64>,
    /// Joint rates (rad/s), motor temperatures (°C), error words and lost-packet counters, motor index
    /// order.
    pub dq: [f64; NUM_JOINTS],
    pub temperature: [u8; NUM_JOINTS],
    pub motor_error: [u32; NUM_JOINTS],
    pub motor_lost: [u32; NUM_JOINTS],
    /// Battery charge (%).
    pub battery_percent: u8,
    /// The stop combination is held on the robot's remote.
    pub remote_stop: bool,
}

/// The tilt of the trunk's z axis from the world's (rad) for an orientation `(w, x, y, z)`: `acos` of the
/// rotation matrix's `R₃₃ = 1 − 2(x² + y²)` (of the normalized quaternion).
pub fn tilt(q: &[f64; 4]) -> f64 {
    let n = q.iter().map(|c| c * c).sum::<f64>();
    let r33 = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) / n;
    libm::acos(r33.clamp(-1.0, 1.0))
}

/// The health monitor of one robot: the limits, the joints' rated speeds, and what it remembers between
/// states (the robot's clock, the lost-packet counts a second ago).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HealthMonitor {
    limits: HealthLimits,
    max_speed: [f64; NUM_JOINTS],
    /// The last tick and when it was first seen.
    clock: Option<(u32, f64)>,
    /// The lost counts at the start of the current second, and its start.
    lost: Option<([u32; NUM_JOINTS], f64)>,
}

impl HealthMonitor {
    pub fn new(desc: &RobotDescription, limits: HealthLimits) -> HealthMonitor {
        HealthMonitor {
            limits,
            max_speed: core::array::from_fn(|j| desc.joint(j).velocity_limit * limits.joint_speed_fraction),
            clock: None,
            lost: None,
        }
    }

    /// Checks one state's readings: the first fault they show, if any.
    pub fn check(&mut self, r: &Reading) -> Option<Fault> {
        let frozen = self.clock_stopped(r.t, r.tick);
        let lost = self.lost_in_a_second(r.t, &r.motor_lost);
        let l = &self.limits;
        if r.remote_stop {
            return Some(Fault::RemoteStop);
        }
        if let Some(age) = frozen {
            return Some(Fault::FrozenTick { age });
        }
        let angle = tilt(&r.quaternion);
        // NaN (a broken quaternion) is no tilt to trust either.
        if angle.is_nan() || angle > l.max_tilt_rad {
            return Some(Fault::Tilt { angle });
        }
        if let Some(height) = r.trunk_height.filter(|h| h.is_nan() || *h < l.min_trunk_height_m) {
            return Some(Fault::TrunkLow { height });
        }
        if let Some(joint) = (0..NUM_JOINTS).find(|&j| r.dq[j].is_nan() || r.dq[j].abs() > self.max_speed[j])
        {
            return Some(Fault::JointSpeed {
                joint,
                dq: r.dq[joint],
            });
        }
        if let Some(joint) = (0..NUM_JOINTS).find(|&j| r.temperature[j] > l.max_motor_temperature_c) {
            return Some(Fault::MotorTemperature {
                joint,
                celsius: r.temperature[joint],
            });
        }
        if let Some(joint) = (0..NUM_JOINTS).find(|&j| r.motor_error[j] != 0) {
            return Some(Fault::MotorError {
                joint,
                bits: r.motor_error[joint],
            });
        }
        if let Some((joint, count)) = lost {
            return Some(Fault::MotorLost { joint, count });
        }
        if r.battery_percent < l.min_battery_percent {
            return Some(Fault::Battery {
                percent: r.battery_percent,
            });
        }
        None
    }

    /// How long the robot's clock has stood still at host time `t` (it reads `tick`), when past the limit.
    fn clock_stopped(&mut self, t: f64, tick: u32) -> Option<f64> {
        match self.clock {
            Some((last, since)) if last == tick => {
                let age = t - since;
                (age > self.limits.frozen_tick_s).then_some(age)
            }
            _ => {
                self.clock = Some((tick, t));
                None
            }
        }
    }

    /// A motor that lost more packets than the limit since the current second began (counters wrap).
    fn lost_in_a_second(&mut self, t: f64, counts: &[u32; NUM_JOINTS]) -> Option<(usize, u32)> {
        let (start, since) = match self.lost {
            Some((start, since)) if t - since < 1.0 => (start, since),
            _ => (*counts, t),
        };
        self.lost = Some((start, since));
        (0..NUM_JOINTS)
            .map(|j| (j, counts[j].wrapping_sub(start[j])))
            .find(|&(_, n)| n > self.limits.max_motor_lost_per_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn healthy(t: f64) -> Reading {
        Reading {
            t,
            tick: (t * 1e3) as u32,
            quaternion: [1.0, 0.0, 0.0, 0.0],
            trunk_height: Some(0.3),
            dq: [1.0; NUM_JOINTS],
            temperature: [40; NUM_JOINTS],
            motor_error: [0; NUM_JOINTS],
            motor_lost: [0; NUM_JOINTS],
            battery_percent: 80,
            remote_stop: false,
        }
    }

    #[test]
    fn tilt_is_the_angle_from_upright() {
        let half = 0.3_f64 / 2.0;
        // 0.3 rad about x, then unnormalized: the same tilt.
        assert!((tilt(&[half.cos(), half.sin(), 0.0, 0.0]) - 0.3).abs() < 1e-12);
        assert!((tilt(&[2.0 * half.cos(), 0.0, 2.0 * half.sin(), 0.0]) - 0.3).abs() < 1e-12);
        // A turn about the vertical is no tilt.
        assert!(tilt(&[0.5_f64.cos(), 0.0, 0.0, 0.5_f64.sin()]).abs() < 1e-7);
    }

    /// A reading and the test its fault must pass.
    type Case = (Reading, fn(&Fault) -> bool);

    #[test]
    fn each_monitor_names_its_fault() {
        let desc = RobotDescription::go2();
        let fresh = || HealthMonitor::new(&desc, HealthLimits::default());
        let mut m = fresh();
        for k in 0..100 {
            assert_eq!(m.check(&healthy(k as f64 * 0.002)), None);
        }
        let base = healthy(1.0);
        let half = 0.4_f64;
        let cases: [Case; 9] = [
            (
                Reading {
                    remote_stop: true,
                    ..base
                },
                |f| *f == Fault::RemoteStop,
            ),
            (
                Reading {
                    quaternion: [half.cos(), half.sin(), 0.0, 0.0],
                    ..base
                },
                |f| matches!(f, Fault::Tilt { angle } if (angle - 0.8).abs() < 1e-9),
            ),
            (
                Reading {
                    quaternion: [f64::NAN; 4],
                    ..base
                },
                |f| matches!(f, Fault::Tilt { angle } if angle.is_nan()),
            ),
            (
                Reading {
                    trunk_height: Some(0.1),
                    ..base
                },
                |f| *f == Fault::TrunkLow { height: 0.1 },
            ),
            (
                Reading {
                    dq: core::array::from_fn(|j| if j == 2 { 16.0 } else { 1.0 }),
                    ..base
                },
                |f| *f == Fault::JointSpeed { joint: 2, dq: 16.0 },
            ),
            (
                Reading {
                    temperature: core::array::from_fn(|j| if j == 7 { 90 } else { 40 }),
                    ..base
                },
                |f| {
                    *f == Fault::MotorTemperature {
                        joint: 7,
                        celsius: 90,
                    }
                },
            ),
            (
                Reading {
                    motor_error: core::array::from_fn(|j| if j == 3 { 0x10 } else { 0 }),
                    ..base
                },
                |f| *f == Fault::MotorError { joint: 3, bits: 0x10 },
            ),
            (
                Reading {
                    battery_percent: 5,
                    ..base
                },
                |f| *f == Fault::Battery { percent: 5 },
            ),
            (
                // Standing up: no height to keep.
                Reading {
                    trunk_height: None,
                    battery_percent: 9,
                    ..base
                },
                |f| *f == Fault::Battery { percent: 9 },
            ),
        ];
        for (r, want) in cases {
            let f = fresh().check(&r);
            assert!(f.as_ref().is_some_and(want), "{r:?} → {f:?}");
        }
    }

    #[test]
    fn a_stopped_clock_and_lost_packets_are_seen_over_time() {
        let desc = RobotDescription::go2();
        let mut m = HealthMonitor::new(&desc, HealthLimits::default());
        let frozen = |t: f64| Reading {
            tick: 7,
            ..healthy(t)
        };
        assert_eq!(m.check(&frozen(0.0)), None);
        assert_eq!(m.check(&frozen(0.008)), None);
        assert!(
            matches!(m.check(&frozen(0.012)), Some(Fault::FrozenTick { age }) if (age - 0.012).abs() < 1e-12)
        );

        let mut m = HealthMonitor::new(&desc, HealthLimits::default());
        let lossy = |t: f64, n: u32| Reading {
            motor_lost: core::array::from_fn(|j| if j == 5 { n } else { 0 }),
            ..healthy(t)
        };
        // 40 lost in one second, then the count starts over; 51 within the next faults, across a wrap.
        assert_eq!(m.check(&lossy(0.0, u32::MAX - 40)), None);
        assert_eq!(m.check(&lossy(0.9, u32::MAX)), None);
        assert_eq!(m.check(&lossy(1.0, u32::MAX)), None);
        assert_eq!(
            m.check(&lossy(1.5, 50)),
            Some(Fault::MotorLost { joint: 5, count: 51 })
        );
    }
}
