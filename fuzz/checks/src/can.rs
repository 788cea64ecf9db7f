//! The CAN-FD bus: `can::Reassembler::push` fed a sequence of arbitrary frames, `can::Identifier::parse`
//! on each identifier.
//!
//! Input format, one record per frame: the identifier (u32, little endian), the data's length (u8, up to
//! 255: lengths CAN-FD does not have are part of what is fed), the data; a last record cut short keeps
//! what is there.

use tandem_core::wire::link::can::{segments, Identifier, Reassembler, DATA, LENGTHS};
use tandem_core::wire::link::{self, LinkError, HEADER, MAX_BODY};

/// The input of [`link_can`] that feeds `frames` (identifier, data) in order: how seeds are written.
pub fn input<'a>(frames: impl IntoIterator<Item = (u32, &'a [u8])>) -> Vec<u8> {
    let mut out = Vec::new();
    for (id, data) in frames {
        let len = u8::try_from(data.len()).expect("a record holds up to 255 data bytes");
        out.extend_from_slice(&id.to_le_bytes());
        out.push(len);
        out.extend_from_slice(data);
    }
    out
}

/// The frames of an input, as [`input`] writes them.
fn frames(mut data: &[u8]) -> impl Iterator<Item = (u32, &[u8])> {
    std::iter::from_fn(move || {
        let (head, rest) = data.split_first_chunk::<5>()?;
        let id = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let (bytes, rest) = rest.split_at(usize::from(head[4]).min(rest.len()));
        data = rest;
        Some((id, bytes))
    })
}

/// A message the reassembler yields is exactly the frames it accepted last (the message's count of them,
/// in order, under its identifiers: any other frame accepted in between would have abandoned it), and an
/// envelope the core would cut into frames with the same identifiers; a rejection's reason is true of the
/// frame and of what came before; the statistics count what happened.
pub fn link_can(data: &[u8]) {
    let mut rx = Reassembler::default();
    let mut accepted: Vec<(u32, &[u8])> = Vec::new();
    let mut seen: Vec<u32> = Vec::new();
    let (mut messages, mut rejected) = (0u32, 0u32);
    for (id, bytes) in frames(data) {
        let parsed = identifier(id);
        match rx.push(id, bytes) {
            Ok(None) => accepted.push((id, bytes)),
            Ok(Some(frame)) => {
                messages += 1;
                accepted.push((id, bytes));
                let parsed = parsed.expect("an accepted frame has a valid identifier");
                let envelope = reassembled(&accepted, parsed);
                assert_eq!(
                    link::decode(&envelope),
                    Ok(frame),
                    "the message is not the frames fed"
                );
                let recut: Vec<u32> = segments(&envelope)
                    .expect("a valid envelope")
                    .map(|f| f.id)
                    .collect();
                let fed: Vec<u32> = accepted[accepted.len() - usize::from(parsed.count)..]
                    .iter()
                    .map(|f| f.0)
                    .collect();
                assert_eq!(recut, fed, "the frames fed are not the message's segments");
            }
            Err(e) => {
                rejected += 1;
                why(e, id, bytes, parsed, &seen, &accepted);
            }
        }
        seen.push(id);
    }
    assert_eq!((rx.stats.messages, rx.stats.rejected), (messages, rejected));
}

/// `parse` accepts exactly this scheme's identifiers, and they are what it read.
fn identifier(id: u32) -> Option<Identifier> {
    let [kind, _, count, index] = id.to_be_bytes();
    let valid = kind <= 0x1F && count > 0 && index < count;
    match Identifier::parse(id) {
        Ok(parsed) => {
            assert!(valid, "parse accepted {id:#x}");
            assert_eq!(parsed.id(), id);
            Some(parsed)
        }
        Err(e) => {
            assert!(!valid, "parse refused {id:#x}");
            assert_eq!(e, LinkError::Identifier);
            None
        }
    }
}

/// The envelope that the last `last.count` accepted frames, the last under `last`, carry: their data one
/// after the other, cut at the length its header gives.
fn reassembled(accepted: &[(u32, &[u8])], last: Identifier) -> Vec<u8> {
    let parts = &accepted[accepted.len() - usize::from(last.count)..];
    let mut envelope = Vec::new();
    for (index, &(id, bytes)) in parts.iter().enumerate() {
        let p = Identifier::parse(id).expect("accepted");
        assert_eq!(
            (p.kind, p.seq, p.count, usize::from(p.index)),
            (last.kind, last.seq, last.count, index)
        );
        envelope.extend_from_slice(bytes);
    }
    let total = link::envelope_len(&envelope[..HEADER]).expect("checked at the first frame");
    envelope.truncate(total);
    envelope
}

/// That `e` is true of the frame `id`, `bytes` fed after the frames `seen` (of which `accepted` were).
fn why(
    e: LinkError,
    id: u32,
    bytes: &[u8],
    parsed: Option<Identifier>,
    seen: &[u32],
    accepted: &[(u32, &[u8])],
) {
    let seq_seen = || seen.iter().any(|&s| s.to_be_bytes()[1] == id.to_be_bytes()[1]);
    let ok = match (e, parsed) {
        (LinkError::Identifier, None) => true,
        (LinkError::Identifier, Some(p)) => {
            // The first frame's header disagrees with its identifier.
            let total = link::envelope_len(bytes).expect("a header that gives a length");
            p.index == 0
                && (total.div_ceil(DATA) != usize::from(p.count) || bytes[1] != p.kind || bytes[2] != p.seq)
        }
        (LinkError::SegmentSize, Some(p)) => {
            !LENGTHS.contains(&bytes.len())
                || (p.index + 1 < p.count && bytes.len() != DATA)
                || bytes.len() < DATA
        }
        (LinkError::TooLong, Some(p)) => {
            p.index == 0 && usize::from(u16::from_le_bytes([bytes[4], bytes[5]])) > MAX_BODY
        }
        (LinkError::Duplicate, Some(_)) => seq_seen(),
        (LinkError::OutOfOrder, Some(p)) => p.index > 0 || seq_seen(),
        // The frame completed its message, whose envelope the link then refused.
        (LinkError::Crc | LinkError::Version(_) | LinkError::Kind(_), Some(p)) => {
            let mut fed = accepted.to_vec();
            fed.push((id, bytes));
            link::decode(&reassembled(&fed, p)) == Err(e)
        }
        _ => false,
    };
    assert!(
        ok,
        "push refused {id:#x} with {e:?}, which the frames fed do not bear out"
    );
}
