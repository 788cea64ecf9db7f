//! The Unitree Go2's low-level messages (`unitree_go::msg::dds_::LowCmd_` on `rt/lowcmd`, `LowState_` on
//! `rt/lowstate`), field for field as Unitree's IDL, with fixed arrays only.
//!
//! Motor index order (the SDK's and the actuators', not MuJoCo's body order): FR hip/thigh/calf = 0, 1, 2;
//! FL = 3..5; RR = 6..8; RL = 9..11; 12..19 unused. See [`FR`], [`HIP`].

use super::crc::go2_crc;
use super::layout::{wire_struct, Field, Layout, Reader, Writer};
use super::{payload, write_header, WireError};

/// `head` of every message.
pub const HEAD: [u8; 2] = [0xFE, 0xEF];
/// `level_flag` for low-level control.
pub const LEVEL_LOW: u8 = 0xFF;
/// `MotorCmd::mode` of a motor under servo (PD + feed-forward torque) control.
pub const MODE_SERVO: u8 = 0x01;
/// `MotorCmd::q` that switches the position term off (`PosStopF` in the SDK).
pub const POS_STOP_F: f32 = 2.146e9;
/// `MotorCmd::dq` that switches the velocity term off (`VelStopF` in the SDK).
pub const VEL_STOP_F: f32 = 16000.0;
/// Motor slots in each message; the Go2 uses the first 12.
pub const NUM_MOTORS: usize = 20;
/// The motors a Go2 has: its twelve joints, motor indices 0..12.
pub const JOINTS: usize = 12;
/// First motor of the front-right leg (the SDK's leg order is FR, FL, RR, RL).
pub const FR: usize = 0;
/// First motor of the front-left leg.
pub const FL: usize = 3;
/// First motor of the rear-right leg.
pub const RR: usize = 6;
/// First motor of the rear-left leg.
pub const RL: usize = 9;
/// Joint offset within a leg: motor `FL + CALF` is the front-left calf.
pub const HIP: usize = 0;
/// Joint offset within a leg.
pub const THIGH: usize = 1;
/// Joint offset within a leg.
pub const CALF: usize = 2;

wire_struct! {
    /// `MotorCmd_`: one joint's command; torque = kp (q − q_meas) + kd (dq − dq_meas) + tau.
    pub struct MotorCmd {
        pub mode: u8,
        pub q: f32,
        pub dq: f32,
        pub tau: f32,
        pub kp: f32,
        pub kd: f32,
        pub reserve: [u32; 3],
    }
}

wire_struct! {
    /// `BmsCmd_`.
    pub struct BmsCmd {
        pub off: u8,
        pub reserve: [u8; 3],
    }
}

wire_struct! {
    /// `LowCmd_`, host → robot.
    pub struct LowCmd {
        pub head: [u8; 2],
        pub level_flag: u8,
        pub frame_reserve: u8,
        pub sn: [u32; 2],
        pub version: [u32; 2],
        pub bandwidth: u16,
        pub motor_cmd: [MotorCmd; NUM_MOTORS],
        pub bms_cmd: BmsCmd,
        pub wireless_remote: [u8; 40],
        pub led: [u8; 12],
        pub fan: [u8; 2],
        pub gpio: u8,
        pub reserve: u32,
        pub crc: u32,
    }
}

wire_struct! {
    /// `IMUState_`.
    pub struct ImuState {
        /// w, x, y, z.
        pub quaternion: [f32; 4],
        pub gyroscope: [f32; 3],
        pub accelerometer: [f32; 3],
        pub rpy: [f32; 3],
        pub temperature: u8,
    }
}

wire_struct! {
    /// `MotorState_`.
    pub struct MotorState {
        pub mode: u8,
        pub q: f32,
        pub dq: f32,
        pub ddq: f32,
        pub tau_est: f32,
        pub q_raw: f32,
        pub dq_raw: f32,
        pub ddq_raw: f32,
        pub temperature: u8,
        pub lost: u32,
        pub reserve: [u32; 2],
    }
}

wire_struct! {
    /// `BmsState_`.
    pub struct BmsState {
        pub version_high: u8,
        pub version_low: u8,
        pub status: u8,
        pub soc: u8,
        pub current: i32,
        pub cycle: u16,
        pub bq_ntc: [u8; 2],
        pub mcu_ntc: [u8; 2],
        pub cell_vol: [u16; 15],
    }
}

wire_struct! {
    /// `LowState_`, robot → host.
    pub struct LowState {
        pub head: [u8; 2],
        pub level_flag: u8,
        pub frame_reserve: u8,
        pub sn: [u32; 2],
        pub version: [u32; 2],
        pub bandwidth: u16,
        pub imu_state: ImuState,
        pub motor_state: [MotorState; NUM_MOTORS],
        pub bms_state: BmsState,
        pub foot_force: [i16; 4],
        pub foot_force_est: [i16; 4],
        pub tick: u32,
        pub wireless_remote: [u8; 40],
        pub bit_flag: u8,
        pub adc_reel: f32,
        pub temperature_ntc1: u8,
        pub temperature_ntc2: u8,
        pub power_v: f32,
        pub power_a: f32,
        pub fan_frequency: [u16; 4],
        pub reserve: u32,
        pub crc: u32,
    }
}

/// The methods both top-level messages share: C image and CRC, CDR payload and sample.
macro_rules! message {
    ($name:ident, c_size = $c:literal, cdr_size = $cdr:literal) => {
        const _: () = assert!(<$name as Field>::C_SIZE == $c);

        impl $name {
            /// Size of the C struct image (natural alignment), computed by the C rules.
            pub const C_SIZE: usize = <Self as Field>::C_SIZE;
            /// Size of the XCDR1 payload, without the 4-byte encapsulation header.
            pub const CDR_SIZE: usize = $cdr;

            /// The C struct image, little endian, padding zeroed: the bytes Unitree's firmware and SDK
            /// checksum. The CRC is defined over this in-memory image, not over the CDR wire bytes (which
            /// lack the C padding), so it has to be rebuilt here.
            pub fn c_image(&self, out: &mut [u8; Self::C_SIZE]) {
                let mut w = Writer::new(out, Layout::C);
                self.put(&mut w);
                debug_assert_eq!(w.finish(), Ok(Self::C_SIZE));
            }

            /// The CRC of the C image's words before `crc` (the value of `crc` does not enter).
            pub fn compute_crc(&self) -> u32 {
                let mut image = [0u8; Self::C_SIZE];
                self.c_image(&mut image);
                go2_crc(&image)
            }

            /// Sets `crc` to [`Self::compute_crc`]; call last, after every other field is final.
            pub fn set_crc(&mut self) {
                self.crc = self.compute_crc();
            }

            /// Whether `crc` matches the other fields.
            pub fn crc_ok(&self) -> bool {
                self.crc == self.compute_crc()
            }

            /// Writes the XCDR1 little-endian payload into `out`; returns its length, [`Self::CDR_SIZE`].
            pub fn encode(&self, out: &mut [u8]) -> Result<usize, WireError> {
                let mut w = Writer::new(out, Layout::Cdr);
                self.put(&mut w);
                w.finish()
            }

            /// Reads an XCDR1 little-endian payload of exactly one message.
            pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
                let mut r = Reader::new(bytes);
                let msg = Self::get(&mut r)?;
                r.finish()?;
                Ok(msg)
            }

            /// Writes a whole DDS sample (header and payload); returns its length, 4 + [`Self::CDR_SIZE`].
            pub fn encode_sample(&self, out: &mut [u8]) -> Result<usize, WireError> {
                Ok(4 + self.encode(write_header(out)?)?)
            }

            /// Reads a whole DDS sample (header and payload).
            pub fn decode_sample(bytes: &[u8]) -> Result<Self, WireError> {
                Self::decode(payload(bytes)?)
            }
        }
    };
}

message!(LowCmd, c_size = 812, cdr_size = 808);
message!(LowState, c_size = 1180, cdr_size = 1176);

impl LowCmd {
    /// The command Unitree's examples start from: `head` and `level_flag` set, every motor in servo mode with
    /// the position and velocity terms off, all else zero (`crc` too: [`Self::set_crc`] before sending).
    pub fn sdk_default() -> Self {
        let mut cmd = Self {
            head: HEAD,
            level_flag: LEVEL_LOW,
            ..Self::default()
        };
        for m in &mut cmd.motor_cmd {
            m.mode = MODE_SERVO;
            m.q = POS_STOP_F;
            m.dq = VEL_STOP_F;
        }
        cmd
    }

    /// The damping command: [`Self::sdk_default`] with every motor at kp 0, kd `kd` toward zero speed
    /// (`dq` 0: [`VEL_STOP_F`] would switch the damping off too) and no torque; CRC set.
    pub fn damping(kd: f32) -> Self {
        let mut cmd = Self::sdk_default();
        for m in &mut cmd.motor_cmd {
            m.dq = 0.0;
            m.kd = kd;
        }
        cmd.set_crc();
        cmd
    }

    /// Whether the command damps the robot's joints (the first [`JOINTS`] motors): kp 0, kd > 0, no torque.
    pub fn damps(&self) -> bool {
        self.motor_cmd[..JOINTS]
            .iter()
            .all(|m| m.kp == 0.0 && m.kd > 0.0 && m.tau == 0.0)
    }
}

/// The remote controller's 40 bytes a Go2 forwards in `LowState_::wireless_remote`, as Unitree's SDK reads
/// them (its `xRockerBtnDataStruct`: `head` u8[2], the buttons a 16-bit field, then `lx`, `rx`, `ry`, `L2`,
/// `ly` as `f32`, 16 idle bytes; little-endian like the rest of the message).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Remote {
    /// One bit a button, [`Remote::R1`] (bit 0) to [`Remote::LEFT`] (bit 15) in the SDK's order.
    pub buttons: u16,
    /// The sticks, each in [-1, 1], and the L2 trigger's travel.
    pub lx: f32,
    pub rx: f32,
    pub ry: f32,
    pub l2: f32,
    pub ly: f32,
}

impl Remote {
    pub const R1: u16 = 1 << 0;
    pub const L1: u16 = 1 << 1;
    pub const START: u16 = 1 << 2;
    pub const SELECT: u16 = 1 << 3;
    pub const R2: u16 = 1 << 4;
    pub const L2: u16 = 1 << 5;
    pub const F1: u16 = 1 << 6;
    pub const F2: u16 = 1 << 7;
    pub const A: u16 = 1 << 8;
    pub const B: u16 = 1 << 9;
    pub const X: u16 = 1 << 10;
    pub const Y: u16 = 1 << 11;
    pub const UP: u16 = 1 << 12;
    pub const RIGHT: u16 = 1 << 13;
    pub const DOWN: u16 = 1 << 14;
    pub const LEFT: u16 = 1 << 15;
    /// The stop: L2 and B held together, the combination Unitree's low-level examples (unitree_guide's
    /// `WirelessHandle`) take for their passive, damping state.
    pub const STOP: u16 = Remote::L2 | Remote::B;

    pub fn decode(raw: &[u8; 40]) -> Remote {
        let f = |at: usize| f32::from_le_bytes([raw[at], raw[at + 1], raw[at + 2], raw[at + 3]]);
        Remote {
            buttons: u16::from_le_bytes([raw[2], raw[3]]),
            lx: f(4),
            rx: f(8),
            ry: f(12),
            l2: f(16),
            ly: f(20),
        }
    }

    /// The 40 bytes [`Remote::decode`] reads back: `head` zero, the idle bytes zero. What a simulated
    /// robot forwards from its remote.
    pub fn encode(&self) -> [u8; 40] {
        let mut raw = [0u8; 40];
        raw[2..4].copy_from_slice(&self.buttons.to_le_bytes());
        for (k, v) in [self.lx, self.rx, self.ry, self.l2, self.ly].iter().enumerate() {
            raw[4 + 4 * k..8 + 4 * k].copy_from_slice(&v.to_le_bytes());
        }
        raw
    }

    /// Whether the stop combination is held.
    pub fn stop(&self) -> bool {
        self.buttons & Remote::STOP == Remote::STOP
    }
}
