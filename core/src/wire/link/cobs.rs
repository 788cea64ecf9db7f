//! Consistent-overhead byte stuffing (Cheshire & Baker, 1999) for envelopes on a byte stream: an encoded
//! frame holds no zero byte, so a zero ends every frame and a receiver that starts mid-stream, or loses
//! bytes, finds the next frame at the next zero. The overhead is one byte per 254, plus the delimiter.

use super::{decode as decode_envelope, Frame, LinkError, MAX_FRAME};

/// The longest stream frame (delimiter included) of an envelope of `n` bytes.
pub const fn max_framed(n: usize) -> usize {
    n + n / 254 + 2
}

/// The longest stream frame of any envelope: the size of a receiver's buffer.
pub const MAX_FRAMED: usize = max_framed(MAX_FRAME);

/// Writes `src` stuffed, followed by the zero delimiter, into `out`; returns the bytes written.
pub fn frame(src: &[u8], out: &mut [u8]) -> Result<usize, LinkError> {
    let mut code_at = 0;
    let mut code = 1u8;
    let mut o = 1;
    for &b in src {
        if b != 0 {
            *out.get_mut(o).ok_or(LinkError::Short)? = b;
            o += 1;
            code += 1;
        }
        if b == 0 || code == 0xFF {
            *out.get_mut(code_at).ok_or(LinkError::Short)? = code;
            code_at = o;
            o += 1;
            code = 1;
        }
    }
    *out.get_mut(code_at).ok_or(LinkError::Short)? = code;
    *out.get_mut(o).ok_or(LinkError::Short)? = 0;
    Ok(o + 1)
}

/// Unstuffs one frame `src` (without its delimiter) into `out`; returns the bytes written.
pub fn unstuff(src: &[u8], out: &mut [u8]) -> Result<usize, LinkError> {
    let mut i = 0;
    let mut o = 0;
    while let Some(&code) = src.get(i) {
        if code == 0 {
            return Err(LinkError::Cobs);
        }
        i += 1;
        let run = src.get(i..i + usize::from(code) - 1).ok_or(LinkError::Cobs)?;
        if run.contains(&0) {
            return Err(LinkError::Cobs);
        }
        out.get_mut(o..o + run.len())
            .ok_or(LinkError::Short)?
            .copy_from_slice(run);
        i += run.len();
        o += run.len();
        if code != 0xFF && i < src.len() {
            *out.get_mut(o).ok_or(LinkError::Short)? = 0;
            o += 1;
        }
    }
    Ok(o)
}

/// A receiver on a byte stream: fed one byte at a time, it yields an envelope (or why not) at each
/// delimiter. A frame longer than its buffer is reported at its delimiter, and the stream resumes there.
pub struct StreamDecoder {
    raw: [u8; MAX_FRAMED],
    len: usize,
    overflow: bool,
    out: [u8; MAX_FRAME],
}

impl Default for StreamDecoder {
    fn default() -> Self {
        StreamDecoder {
            raw: [0; MAX_FRAMED],
            len: 0,
            overflow: false,
            out: [0; MAX_FRAME],
        }
    }
}

impl StreamDecoder {
    /// Takes the next byte of the stream: at a delimiter that ends a frame, the frame decoded or why it
    /// was rejected; otherwise nothing (empty frames, e.g. a sender's leading delimiter, are skipped).
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame<'_>, LinkError>> {
        if byte != 0 {
            match self.raw.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(LinkError::TooLong));
        }
        if len == 0 {
            return None;
        }
        let n = match unstuff(&self.raw[..len], &mut self.out) {
            Ok(n) => n,
            Err(LinkError::Short) => return Some(Err(LinkError::TooLong)),
            Err(e) => return Some(Err(e)),
        };
        Some(decode_envelope(&self.out[..n]))
    }
}
