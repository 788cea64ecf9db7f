//! Wire messages as plain data: the Unitree Go2's low-level DDS messages ([`go2`]), their checksum
//! ([`crc`]), Unitree's RPC envelope ([`rpc`], which the `motion_switcher` service speaks), the ROS 2 pose
//! messages its LiDAR odometry is published as ([`pose`]) and their XCDR1 encoding, so that any transport
//! (a DDS stack on a host, a serial bridge to an MCU) can carry them without this crate doing I/O; and
//! tandem's own link between a host and a controller on a microcontroller ([`link`]: a versioned,
//! sequenced, CRC-checked envelope, on a byte stream with COBS framing or on CAN-FD in 64-byte frames).
//!
//! A DDS sample is a 4-byte encapsulation header followed by the payload. The messages' `encode`/`decode`
//! handle the payload; `encode_sample`/`decode_sample` add and strip the header with [`write_header`] and
//! [`payload`].

pub mod crc;
pub mod go2;
mod layout;
pub mod link;
pub mod pose;
pub mod rpc;
#[cfg(test)]
mod tests;

/// Why a message could not be encoded or decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireError {
    /// The output buffer cannot hold the message, or the input ends before the message does.
    Short,
    /// Bytes are left over after the message: another type, or a corrupt sample.
    Trailing,
    /// The encapsulation header is not XCDR1 little endian (`00 01`).
    Header,
    /// A value the type does not allow: a boolean other than 0 or 1, a string without its terminating NUL,
    /// with a NUL inside, or not UTF-8.
    Invalid,
    /// A string or sequence longer than this crate's fixed capacity for it.
    Capacity,
    /// A floating-point field that is NaN or infinite where the message means a measurement (the pose
    /// messages of [`pose`]; the Go2's own messages pass NaN through, for the safety checks to see).
    NonFinite,
}

/// The encapsulation header of an XCDR1 little-endian sample (representation `CDR_LE`, options 0).
pub const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Writes [`ENCAPSULATION`] at the start of `out` and returns the rest, for the payload.
pub fn write_header(out: &mut [u8]) -> Result<&mut [u8], WireError> {
    let (header, rest) = out.split_at_mut_checked(4).ok_or(WireError::Short)?;
    header.copy_from_slice(&ENCAPSULATION);
    Ok(rest)
}

/// The payload of an XCDR1 little-endian sample: checks the representation identifier and drops the end
/// padding the options' two low bits announce (XTypes 1.3, 7.6.3.1.2).
pub fn payload(sample: &[u8]) -> Result<&[u8], WireError> {
    let (header, rest) = sample.split_at_checked(4).ok_or(WireError::Short)?;
    if header[..2] != ENCAPSULATION[..2] {
        return Err(WireError::Header);
    }
    let padding = usize::from(header[3] & 0x03);
    let len = rest.len().checked_sub(padding).ok_or(WireError::Short)?;
    Ok(&rest[..len])
}
