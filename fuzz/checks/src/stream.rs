//! The byte stream: `cobs::StreamDecoder::push` fed the input byte by byte, and `cobs::unstuff` on every
//! frame of it.

use tandem_core::wire::link::cobs::{frame, unstuff, StreamDecoder, MAX_FRAMED};
use tandem_core::wire::link::{self, Frame, Kind, LinkError, MAX_FRAME};

/// A decoded envelope, owned, to compare the stream's answer with one computed apart.
type Owned = Result<(Kind, u16, Vec<u8>), LinkError>;

fn owned(r: Result<Frame<'_>, LinkError>) -> Owned {
    r.map(|f| (f.kind, f.seq, f.body.to_vec()))
}

/// The stream decoder answers at each delimiter, and only there, what the frame since the previous one
/// decodes to on its own: whatever came before, it resynchronizes at every zero.
pub fn link_stream(data: &[u8]) {
    let mut rx = StreamDecoder::default();
    let mut start = 0;
    for (i, &byte) in data.iter().enumerate() {
        let got = rx.push(byte).map(owned);
        if byte != 0 {
            assert!(got.is_none(), "an answer at byte {i}, not a delimiter");
            continue;
        }
        let raw = &data[start..i];
        start = i + 1;
        cobs(raw);
        assert_eq!(
            got,
            alone(raw),
            "the frame at {}..{i} decoded otherwise alone",
            i - raw.len()
        );
    }
    cobs(&data[start..]);
}

/// What one frame (without its delimiter) decodes to on its own: nothing if empty, [`LinkError::TooLong`]
/// beyond the receiver's buffers, else the envelope unstuffed.
fn alone(raw: &[u8]) -> Option<Owned> {
    if raw.is_empty() {
        return None;
    }
    if raw.len() > MAX_FRAMED {
        return Some(Err(LinkError::TooLong));
    }
    let mut out = vec![0; MAX_FRAME];
    Some(match unstuff(raw, &mut out) {
        Ok(n) => owned(link::decode(&out[..n])),
        Err(LinkError::Short) => Err(LinkError::TooLong),
        Err(e) => Err(e),
    })
}

/// `unstuff` accepts exactly the well-formed frames, never needs more room than the frame's own length
/// and says [`LinkError::Short`] with one byte less than it needs; stuffing what it unstuffed gives the
/// frame back, up to the empty last block that a frame ending in a full one may omit.
fn cobs(raw: &[u8]) {
    let mut out = vec![0; raw.len()];
    let result = unstuff(raw, &mut out);
    assert_eq!(result.is_ok(), well_formed(raw), "unstuff said {result:?}");
    let n = match result {
        Ok(n) => n,
        Err(e) => return assert_eq!(e, LinkError::Cobs),
    };
    if let Some(less) = n.checked_sub(1) {
        assert_eq!(unstuff(raw, &mut vec![0; less]), Err(LinkError::Short));
    }
    let mut stuffed = vec![0; n + n / 254 + 2];
    let m = frame(&out[..n], &mut stuffed).expect("a frame's worth of room");
    let again = &stuffed[..m - 1];
    assert!(
        again == raw || (again.strip_suffix(&[1]) == Some(raw)),
        "unstuff then stuff changed the frame"
    );
}

/// No zero, and the chain of codes (each the distance to the next) ends exactly at the frame's end.
fn well_formed(raw: &[u8]) -> bool {
    let mut at = 0;
    while let Some(&code) = raw.get(at) {
        if code == 0 {
            return false;
        }
        at += usize::from(code);
    }
    at == raw.len() && !raw.contains(&0)
}
