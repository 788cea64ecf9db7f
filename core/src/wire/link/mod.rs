//! The controller's own link between a host and the microcontroller that runs the controller: every
//! message travels in one envelope that carries the link's version, the message's kind, a sequence number,
//! its length and a CRC, so that a receiver can tell a message from another version, a corrupted one and a
//! lost one apart. Two transports carry envelopes: a byte stream (a UART) with [`cobs`] framing, and a
//! CAN-FD bus, where [`can`] cuts an envelope into 64-byte frames and reassembles it.
//!
//! Envelope, little endian: `version: u8, kind: u8, seq: u16, len: u16, body: [u8; len], crc: u32`, the
//! CRC-32/MPEG-2 ([`crc32_mpeg2`]) of everything before it. The bodies are the [`messages`], postcard-encoded.
//!
//! Every decoder here takes arbitrary bytes: it never panics and says why it rejects ([`LinkError`]).

pub mod can;
pub mod cobs;
pub mod messages;
#[cfg(test)]
mod tests;

use super::crc::crc32_mpeg2;

/// The link's version: a receiver refuses envelopes of another.
pub const VERSION: u8 = 1;
/// Bytes before the body: version, kind, sequence number, length.
pub const HEADER: usize = 6;
/// Bytes after the body: the CRC.
pub const TRAILER: usize = 4;
/// The largest envelope (bytes): the buffers of every receiver are this size.
pub const MAX_FRAME: usize = 8192;
/// The largest body an envelope carries.
pub const MAX_BODY: usize = MAX_FRAME - HEADER - TRAILER;

/// What a message is, the envelope's `kind` byte. Five bits of a CAN identifier carry it ([`can`]), so
/// lower values win the bus's arbitration: a fault goes first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// A fault, either way.
    Fault = 1,
    /// The version exchange at the start.
    Hello = 2,
    /// Host to controller: the team's measured state.
    State = 3,
    /// Controller to host: per-robot joint commands.
    Commands = 4,
    /// Controller to host: the NMPC's plan.
    Plan = 5,
    /// Host to controller: the planner and solver options, once after the hello.
    Setup = 6,
}

impl Kind {
    /// The kind a `kind` byte names.
    pub fn from_byte(b: u8) -> Result<Kind, LinkError> {
        Ok(match b {
            1 => Kind::Fault,
            2 => Kind::Hello,
            3 => Kind::State,
            4 => Kind::Commands,
            5 => Kind::Plan,
            6 => Kind::Setup,
            other => return Err(LinkError::Kind(other)),
        })
    }
}

/// Why bytes were rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkError {
    /// The output buffer is too small, or the input ends before the envelope does.
    Short,
    /// Bytes follow the envelope's CRC.
    Trailing,
    /// An envelope of another link version (the byte it carried).
    Version(u8),
    /// A `kind` byte that names no message.
    Kind(u8),
    /// A body longer than [`MAX_BODY`], or a stream frame longer than the receiver's buffer.
    TooLong,
    /// The CRC does not match the bytes: corrupted.
    Crc,
    /// COBS: a zero byte inside a frame, or a code that points past its end.
    Cobs,
    /// CAN: an identifier outside this link's scheme (more than 29 bits, no segments, an index past the
    /// count) or that disagrees with the envelope it carries.
    Identifier,
    /// An envelope of another kind than the message asked for.
    Unexpected(Kind),
    /// The body does not decode as its kind's message (a bad tag, a short or overlong varint, bytes left
    /// over).
    Body,
    /// CAN: a data length CAN-FD does not have, a segment shorter than 64 bytes before the last, or
    /// segments that do not add up to the envelope's length.
    SegmentSize,
    /// CAN: a segment that was already received (a repeated frame, or a message received twice).
    Duplicate,
    /// CAN: a segment that is not the next one of its message: one was lost or they were reordered. The
    /// message is dropped.
    OutOfOrder,
}

/// An envelope decoded: its kind, sequence number and body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    pub kind: Kind,
    pub seq: u16,
    pub body: &'a [u8],
}

/// Writes the envelope of `body` into `out`; returns its length.
pub fn encode(kind: Kind, seq: u16, body: &[u8], out: &mut [u8]) -> Result<usize, LinkError> {
    if body.len() > MAX_BODY {
        return Err(LinkError::TooLong);
    }
    out.get_mut(HEADER..HEADER + body.len())
        .ok_or(LinkError::Short)?
        .copy_from_slice(body);
    seal(kind, seq, body.len(), out)
}

/// Completes the envelope whose body of `len` bytes is already in place after the header in `out`: writes
/// the header and the CRC; returns the envelope's length.
fn seal(kind: Kind, seq: u16, len: usize, out: &mut [u8]) -> Result<usize, LinkError> {
    let len16 = u16::try_from(len)
        .ok()
        .filter(|_| len <= MAX_BODY)
        .ok_or(LinkError::TooLong)?;
    let total = HEADER + len + TRAILER;
    let out = out.get_mut(..total).ok_or(LinkError::Short)?;
    out[0] = VERSION;
    out[1] = kind as u8;
    out[2..4].copy_from_slice(&seq.to_le_bytes());
    out[4..6].copy_from_slice(&len16.to_le_bytes());
    let (signed, crc) = out.split_at_mut(HEADER + len);
    crc.copy_from_slice(&crc32_mpeg2(0xFFFF_FFFF, signed).to_le_bytes());
    Ok(total)
}

/// The length of the envelope whose first bytes are `head`, from its length field (at least [`HEADER`]
/// bytes needed).
pub fn envelope_len(head: &[u8]) -> Result<usize, LinkError> {
    let len = head.get(4..6).ok_or(LinkError::Short)?;
    let len = usize::from(u16::from_le_bytes([len[0], len[1]]));
    if len > MAX_BODY {
        return Err(LinkError::TooLong);
    }
    Ok(HEADER + len + TRAILER)
}

/// Decodes one envelope, exactly `bytes`: version, kind, length and CRC checked.
pub fn decode(bytes: &[u8]) -> Result<Frame<'_>, LinkError> {
    let head = bytes.get(..HEADER).ok_or(LinkError::Short)?;
    if head[0] != VERSION {
        return Err(LinkError::Version(head[0]));
    }
    let total = envelope_len(head)?;
    if bytes.len() < total {
        return Err(LinkError::Short);
    }
    if bytes.len() > total {
        return Err(LinkError::Trailing);
    }
    let (signed, crc) = bytes.split_at(total - TRAILER);
    if crc32_mpeg2(0xFFFF_FFFF, signed).to_le_bytes() != crc {
        return Err(LinkError::Crc);
    }
    Ok(Frame {
        kind: Kind::from_byte(head[1])?,
        seq: u16::from_le_bytes([head[2], head[3]]),
        body: &signed[HEADER..],
    })
}
