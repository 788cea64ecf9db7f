//! Sizes, offsets, the CRC check value, and that no input makes the codecs panic.

use super::crc::crc32_mpeg2;
use super::go2::*;
use super::{payload, WireError, ENCAPSULATION};
use proptest::prelude::*;

/// Offset of the first byte that differs between the encodings of `a` and `b`.
fn first_difference(a: &[u8], b: &[u8]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x != y)
}

fn c_image_cmd(cmd: &LowCmd) -> [u8; LowCmd::C_SIZE] {
    let mut out = [0xAA; LowCmd::C_SIZE];
    cmd.c_image(&mut out);
    out
}

fn c_image_state(state: &LowState) -> [u8; LowState::C_SIZE] {
    let mut out = [0xAA; LowState::C_SIZE];
    state.c_image(&mut out);
    out
}

#[test]
fn sizes() {
    assert_eq!((LowCmd::C_SIZE, LowState::C_SIZE), (812, 1180));
    let mut buf = [0u8; 2048];
    assert_eq!(LowCmd::sdk_default().encode(&mut buf), Ok(808));
    assert_eq!(LowState::default().encode(&mut buf), Ok(1176));
    assert_eq!(LowCmd::sdk_default().encode_sample(&mut buf), Ok(812));
    assert_eq!(buf[..4], ENCAPSULATION);
    assert_eq!(LowState::default().encode_sample(&mut buf), Ok(1180));
}

#[test]
fn crc_engine_is_crc32_mpeg2() {
    // The catalogued check value of CRC-32/MPEG-2.
    assert_eq!(crc32_mpeg2(0xFFFF_FFFF, b"123456789"), 0x0376_E6E7);
}

#[test]
fn sdk_default_crc_is_the_documented_check_value() {
    let mut cmd = LowCmd::sdk_default();
    assert_eq!(cmd.compute_crc(), 0x06E5_77CD);
    assert!(!cmd.crc_ok());
    cmd.set_crc();
    assert!(cmd.crc_ok());
    assert_eq!(cmd.crc, 0x06E5_77CD);
    cmd.motor_cmd[FL + CALF].kp = 60.0;
    assert!(!cmd.crc_ok());
}

#[test]
fn state_crc_covers_everything_but_crc() {
    let mut state = LowState::default();
    state.set_crc();
    assert!(state.crc_ok());
    state.fan_frequency[3] = 1;
    assert!(!state.crc_ok());
}

/// Offsets worked out by hand from the C rules, pinned by distinctive values.
#[test]
fn c_image_offsets_and_zero_padding() {
    let mut cmd = LowCmd {
        bandwidth: 0x0102,
        gpio: 0x22,
        reserve: 0x0708_090A,
        crc: 0x0B0C_0D0E,
        ..LowCmd::default()
    };
    cmd.motor_cmd[0].mode = 0x11;
    cmd.motor_cmd[1].q = f32::from_bits(0x0304_0506);
    let img = c_image_cmd(&cmd);
    assert_eq!(img[20..24], [0x02, 0x01, 0, 0]);
    assert_eq!(img[24..28], [0x11, 0, 0, 0]);
    assert_eq!(img[64..68], [0x06, 0x05, 0x04, 0x03]); // 24 + 36 + 4
    assert_eq!(img[802..808], [0x22, 0, 0x0A, 0x09, 0x08, 0x07]);
    assert_eq!(img[808..812], [0x0E, 0x0D, 0x0C, 0x0B]);

    let mut state = LowState {
        bit_flag: 0x55,
        power_v: f32::from_bits(0x0708_090A),
        crc: 0x0B0C_0D0E,
        ..LowState::default()
    };
    state.imu_state.temperature = 0x33;
    state.motor_state[0].mode = 0x44;
    state.motor_state[19].reserve[1] = 0x0102_0304;
    state.bms_state.cell_vol[14] = 0x0506;
    let img = c_image_state(&state);
    assert_eq!(img[76..84], [0x33, 0, 0, 0, 0x44, 0, 0, 0]);
    assert_eq!(img[1036..1040], [0x04, 0x03, 0x02, 0x01]); // 80 + 20·48 − 4
    assert_eq!(img[1082..1084], [0x06, 0x05]); // 1040 + 14 + 28
    assert_eq!(img[1144..1148], [0x55, 0, 0, 0]);
    assert_eq!(img[1156..1160], [0x0A, 0x09, 0x08, 0x07]);
    assert_eq!(img[1176..1180], [0x0E, 0x0D, 0x0C, 0x0B]);
}

/// CDR has no struct alignment: the first motor's `mode` follows `bandwidth` directly.
#[test]
fn cdr_offsets() {
    let mut cmd = LowCmd {
        crc: 0x0B0C_0D0E,
        ..LowCmd::default()
    };
    cmd.motor_cmd[0].mode = 0x11;
    cmd.motor_cmd[0].q = f32::from_bits(0x0102_0304);
    let mut buf = [0xAA; LowCmd::CDR_SIZE];
    assert_eq!(cmd.encode(&mut buf), Ok(808));
    assert_eq!(buf[22..28], [0x11, 0, 0x04, 0x03, 0x02, 0x01]);
    assert_eq!(buf[804..808], [0x0E, 0x0D, 0x0C, 0x0B]);

    let mut state = LowState::default();
    state.imu_state.temperature = 0x33;
    state.motor_state[0].mode = 0x44;
    state.bms_state.current = -2;
    let mut buf = [0xAA; LowState::CDR_SIZE];
    assert_eq!(state.encode(&mut buf), Ok(1176));
    assert_eq!(buf[76..81], [0x33, 0x44, 0, 0, 0]);
    assert_eq!(buf[1040..1044], [0xFE, 0xFF, 0xFF, 0xFF]);
}

#[test]
fn short_buffers_and_bad_input_are_errors() {
    let cmd = LowCmd::sdk_default();
    let mut buf = [0u8; LowCmd::CDR_SIZE + 4];
    for len in 0..LowCmd::CDR_SIZE {
        assert_eq!(cmd.encode(&mut buf[..len]), Err(WireError::Short), "len {len}");
        assert_eq!(
            cmd.encode_sample(&mut buf[..len + 4]),
            Err(WireError::Short),
            "len {len}"
        );
    }
    let n = cmd.encode_sample(&mut buf).unwrap();
    assert_eq!(LowCmd::decode_sample(&buf[..n]), Ok(cmd));
    assert_eq!(LowCmd::decode_sample(&buf[..n - 1]), Err(WireError::Short));
    assert_eq!(LowState::decode_sample(&buf[..n]), Err(WireError::Short));
    let mut state = [0u8; LowState::CDR_SIZE];
    assert_eq!(LowCmd::decode(&state), Err(WireError::Trailing));
    state[..2].copy_from_slice(&HEAD);
    assert!(LowState::decode(&state).is_ok());
    buf[1] = 0x07; // XCDR2 little endian
    assert_eq!(LowCmd::decode_sample(&buf[..n]), Err(WireError::Header));
}

#[test]
fn options_padding_is_stripped() {
    assert_eq!(payload(&[0, 1, 0, 2, 9, 8, 0, 0]), Ok(&[9u8, 8][..]));
    assert_eq!(payload(&[0, 1, 0, 3, 9]), Err(WireError::Short));
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1300)) {
        let _ = LowCmd::decode(&bytes);
        let _ = LowState::decode(&bytes);
        let _ = LowCmd::decode_sample(&bytes);
        let _ = LowState::decode_sample(&bytes);
    }

    /// Any payload of the right length decodes, and re-encoding is stable bit for bit (NaNs included).
    #[test]
    fn decode_encode_is_stable(bytes in proptest::collection::vec(any::<u8>(), LowState::CDR_SIZE)) {
        let state = LowState::decode(&bytes).unwrap();
        let mut once = [0u8; LowState::CDR_SIZE];
        let mut twice = [0u8; LowState::CDR_SIZE];
        state.encode(&mut once).unwrap();
        LowState::decode(&once).unwrap().encode(&mut twice).unwrap();
        prop_assert_eq!(first_difference(&once, &twice), None);
        let cmd = LowCmd::decode(&bytes[..LowCmd::CDR_SIZE]).unwrap();
        let mut once = [0u8; LowCmd::CDR_SIZE];
        let mut twice = [0u8; LowCmd::CDR_SIZE];
        cmd.encode(&mut once).unwrap();
        LowCmd::decode(&once).unwrap().encode(&mut twice).unwrap();
        prop_assert_eq!(first_difference(&once, &twice), None);
    }
}

#[test]
fn the_damping_command_damps_and_checks() {
    let c = LowCmd::damping(2.0);
    assert!(c.crc_ok() && c.damps());
    assert_eq!((c.head, c.level_flag), (HEAD, LEVEL_LOW));
    for m in &c.motor_cmd {
        assert_eq!(
            (m.mode, m.q, m.dq, m.kp, m.kd, m.tau),
            (MODE_SERVO, POS_STOP_F, 0.0, 0.0, 2.0, 0.0)
        );
    }
    // Stiffness, torque or no damping on any joint is not damping; the unused motors do not count.
    let mut c = LowCmd::damping(2.0);
    c.motor_cmd[JOINTS].kp = 5.0;
    assert!(c.damps());
    for change in [
        |m: &mut MotorCmd| m.kp = 1.0,
        |m: &mut MotorCmd| m.tau = 0.5,
        |m: &mut MotorCmd| m.kd = 0.0,
    ] {
        let mut c = LowCmd::damping(2.0);
        change(&mut c.motor_cmd[JOINTS - 1]);
        assert!(!c.damps());
    }
    assert!(!LowCmd::sdk_default().damps());
}

#[test]
fn the_remote_reads_as_unitrees_sdk_lays_it_out() {
    let mut raw = [0u8; 40];
    // Buttons L2 (bit 5) and B (bit 9), then lx = 0.5 and ly = -1.
    raw[2..4].copy_from_slice(&(Remote::L2 | Remote::B).to_le_bytes());
    raw[4..8].copy_from_slice(&0.5f32.to_le_bytes());
    raw[20..24].copy_from_slice(&(-1.0f32).to_le_bytes());
    let r = Remote::decode(&raw);
    assert_eq!((r.buttons, r.lx, r.ly, r.rx), (0x0220, 0.5, -1.0, 0.0));
    assert!(r.stop());
    // Encoding lays the fields out where the hand-written bytes put them.
    assert_eq!(r.encode(), raw);
    raw[2..4].copy_from_slice(&Remote::L2.to_le_bytes());
    assert!(!Remote::decode(&raw).stop());
}
