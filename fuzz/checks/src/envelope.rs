//! `link::decode`, the envelope: a canonical format, so what decodes re-encodes to the very bytes; what is
//! refused is refused for a reason the bytes bear out.

use tandem_core::wire::crc::crc32_mpeg2;
use tandem_core::wire::link::{self, Kind, LinkError, HEADER, MAX_BODY, MAX_FRAME, TRAILER, VERSION};

/// Checks the bytes as they are, then under a CRC that matches them: arbitrary bytes almost never carry
/// their own CRC, and the second pass takes them past it to the kind byte.
pub fn link_envelope(data: &[u8]) {
    envelope(data);
    if let Some(signed) = data.len().checked_sub(TRAILER) {
        let mut sealed = data.to_vec();
        let crc = crc32_mpeg2(0xFFFF_FFFF, &data[..signed]);
        sealed[signed..].copy_from_slice(&crc.to_le_bytes());
        envelope(&sealed);
    }
}

fn envelope(data: &[u8]) {
    match link::decode(data) {
        Ok(frame) => {
            let mut out = vec![0; MAX_FRAME];
            let n = link::encode(frame.kind, frame.seq, frame.body, &mut out)
                .expect("a decoded envelope encodes");
            assert_eq!(&out[..n], data, "decode then encode changed the envelope");
        }
        Err(e) => why(data, e),
    }
}

/// That `e` is true of `data`, from the format's definition rather than from the decoder's code.
fn why(data: &[u8], e: LinkError) {
    let declared = data
        .get(4..6)
        .map(|len| usize::from(u16::from_le_bytes([len[0], len[1]])));
    let total = declared.map(|len| HEADER + len + TRAILER);
    let crc_ok = || {
        let (signed, crc) = data.split_at(data.len() - TRAILER);
        crc32_mpeg2(0xFFFF_FFFF, signed).to_le_bytes() == crc
    };
    let ok = match e {
        LinkError::Short => total.is_none_or(|t| data.len() < t),
        LinkError::Version(v) => data[0] == v && v != VERSION,
        LinkError::TooLong => declared.is_some_and(|len| len > MAX_BODY),
        LinkError::Trailing => total.is_some_and(|t| data.len() > t),
        LinkError::Crc => total == Some(data.len()) && !crc_ok(),
        LinkError::Kind(k) => data[1] == k && Kind::from_byte(k).is_err() && crc_ok(),
        other => panic!("decode rejected with {other:?}, which is not one of its reasons"),
    };
    assert!(ok, "decode rejected with {e:?}, which the bytes do not bear out");
}
