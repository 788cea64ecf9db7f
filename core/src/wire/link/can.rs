//! Envelopes on a CAN-FD bus: cut into frames of 64 data bytes, each sent under a 29-bit extended
//! identifier that says which envelope and which piece it is, and reassembled in order.
//!
//! Identifier, most significant bits first: `kind: 5 | seq: 8 | count: 8 | index: 8`, where `kind` is the
//! envelope's [`Kind`](super::Kind) (lower wins arbitration: faults first), `seq` the low byte of its
//! sequence number, `count` the number of frames it takes and `index` this frame's place among them. Every
//! frame but the last carries 64 bytes; the last is padded with zeros up to the next data length CAN-FD
//! has (0–8, 12, 16, 20, 24, 32, 48, 64), and the envelope's own length field says where it ends.
//!
//! One bus delivers frames in order, so the receiver accepts each message's frames only in order: a frame
//! already seen is a [`Duplicate`](LinkError::Duplicate), one that skips ahead is
//! [`OutOfOrder`](LinkError::OutOfOrder) (a frame lost, or reordered by a gateway) and drops its message,
//! whose remaining frames are refused the same way; a message abandoned for a new one and gaps in the
//! sequence numbers are counted ([`LinkStats`]).

use super::{decode as decode_envelope, envelope_len, Frame, Kind, LinkError, HEADER, MAX_FRAME};

/// Data bytes of a full CAN-FD frame.
pub const DATA: usize = 64;
/// The data lengths a CAN-FD frame can have.
pub const LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// One CAN-FD frame: its extended identifier and its data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFrame {
    pub id: u32,
    pub len: u8,
    pub data: [u8; DATA],
}

impl CanFrame {
    /// The frame's data, `len` bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len).min(DATA)]
    }
}

/// The fields of an identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identifier {
    pub kind: u8,
    pub seq: u8,
    pub count: u8,
    pub index: u8,
}

impl Identifier {
    /// The 29-bit identifier.
    pub fn id(&self) -> u32 {
        u32::from(self.kind & 0x1F) << 24
            | u32::from(self.seq) << 16
            | u32::from(self.count) << 8
            | u32::from(self.index)
    }

    /// The fields of `id`, if it is one of this scheme's.
    pub fn parse(id: u32) -> Result<Identifier, LinkError> {
        let [kind, seq, count, index] = id.to_be_bytes();
        if kind > 0x1F || count == 0 || index >= count {
            return Err(LinkError::Identifier);
        }
        Ok(Identifier {
            kind,
            seq,
            count,
            index,
        })
    }
}

/// The frames an envelope takes on the bus, in the order to send them.
pub fn segments(envelope: &[u8]) -> Result<impl Iterator<Item = CanFrame> + '_, LinkError> {
    let head = envelope.get(..HEADER).ok_or(LinkError::Short)?;
    if envelope_len(head)? != envelope.len() {
        return Err(LinkError::SegmentSize);
    }
    let kind = Kind::from_byte(head[1])? as u8;
    let count = u8::try_from(envelope.len().div_ceil(DATA)).map_err(|_| LinkError::TooLong)?;
    let seq = head[2];
    Ok(envelope.chunks(DATA).zip(0..).map(move |(chunk, index)| {
        let mut data = [0; DATA];
        data[..chunk.len()].copy_from_slice(chunk);
        let len = LENGTHS
            .iter()
            .copied()
            .find(|&l| l >= chunk.len())
            .unwrap_or(DATA);
        CanFrame {
            id: Identifier {
                kind,
                seq,
                count,
                index,
            }
            .id(),
            len: len as u8,
            data,
        }
    }))
}

/// What a receiver has seen besides good messages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Messages reassembled and decoded.
    pub messages: u32,
    /// Messages never seen, from gaps in the sequence numbers of those that arrived.
    pub missing: u32,
    /// Messages begun and abandoned when another began (their remaining frames lost).
    pub incomplete: u32,
    /// Frames rejected, for any reason.
    pub rejected: u32,
}

/// The sequence number of the last message begun, and whether it was completed.
#[derive(Clone, Copy, Debug)]
struct Last {
    seq: u8,
    done: bool,
}

/// The message being reassembled.
#[derive(Clone, Copy, Debug)]
struct Progress {
    id: Identifier,
    next: u8,
    total: usize,
}

/// Reassembles envelopes from the bus's frames, one message at a time.
pub struct Reassembler {
    buf: [u8; MAX_FRAME],
    current: Option<Progress>,
    last: Option<Last>,
    pub stats: LinkStats,
}

impl Default for Reassembler {
    fn default() -> Self {
        Reassembler {
            buf: [0; MAX_FRAME],
            current: None,
            last: None,
            stats: LinkStats::default(),
        }
    }
}

impl Reassembler {
    /// Takes the next frame off the bus: the message it completes, nothing while one is incomplete, or why
    /// the frame was rejected.
    pub fn push(&mut self, id: u32, data: &[u8]) -> Result<Option<Frame<'_>>, LinkError> {
        let total = match self.accept(id, data) {
            Ok(Some(total)) => total,
            Ok(None) => return Ok(None),
            Err(e) => {
                self.stats.rejected += 1;
                return Err(e);
            }
        };
        match decode_envelope(&self.buf[..total]) {
            Ok(frame) => {
                self.stats.messages += 1;
                Ok(Some(frame))
            }
            Err(e) => {
                self.stats.rejected += 1;
                Err(e)
            }
        }
    }

    /// Places the frame; the envelope's length once it is complete.
    fn accept(&mut self, id: u32, data: &[u8]) -> Result<Option<usize>, LinkError> {
        let id = Identifier::parse(id)?;
        if !LENGTHS.contains(&data.len()) || (id.index + 1 < id.count && data.len() != DATA) {
            return Err(LinkError::SegmentSize);
        }
        if let Some(p) = self.current {
            if (p.id.kind, p.id.seq, p.id.count) != (id.kind, id.seq, id.count) {
                self.stats.incomplete += 1;
                self.current = None;
            }
        }
        let p = match self.current {
            Some(p) if id.index < p.next => return Err(LinkError::Duplicate),
            Some(p) if id.index > p.next => {
                self.current = None;
                return Err(LinkError::OutOfOrder);
            }
            Some(p) => p,
            None => self.begin(id, data)?,
        };
        let at = usize::from(id.index) * DATA;
        let take = (p.total - at).min(DATA);
        let piece = data.get(..take).ok_or(LinkError::SegmentSize)?;
        self.buf[at..at + take].copy_from_slice(piece);
        if id.index + 1 < id.count {
            self.current = Some(Progress {
                next: id.index + 1,
                ..p
            });
            return Ok(None);
        }
        self.current = None;
        self.last = Some(Last {
            seq: id.seq,
            done: true,
        });
        Ok(Some(p.total))
    }

    /// Starts a message at its first frame, checking its identifier against its envelope's header.
    fn begin(&mut self, id: Identifier, data: &[u8]) -> Result<Progress, LinkError> {
        match self.last {
            // A message received whole again, or the rest of one dropped for a frame out of order.
            Some(l) if l.seq == id.seq && l.done => return Err(LinkError::Duplicate),
            Some(l) if l.seq == id.seq => return Err(LinkError::OutOfOrder),
            _ => {}
        }
        if id.index != 0 {
            return Err(LinkError::OutOfOrder);
        }
        let head = data.get(..HEADER).ok_or(LinkError::SegmentSize)?;
        let total = envelope_len(head)?;
        if total.div_ceil(DATA) != usize::from(id.count) || head[1] != id.kind || head[2] != id.seq {
            return Err(LinkError::Identifier);
        }
        if let Some(last) = self.last {
            self.stats.missing += u32::from(id.seq.wrapping_sub(last.seq).wrapping_sub(1));
        }
        self.last = Some(Last {
            seq: id.seq,
            done: false,
        });
        Ok(Progress { id, next: 0, total })
    }
}
