//! The DDS samples: `wire::payload` and the `decode`/`decode_sample` of the Go2's messages, the pose
//! messages and the RPC envelope. Each target's input is one sample, decoded as both types of its family.

use tandem_core::wire::go2::{LowCmd, LowState};
use tandem_core::wire::pose::{Odometry, PoseStamped};
use tandem_core::wire::rpc::{Request, Response};
use tandem_core::wire::{payload, WireError, ENCAPSULATION};

pub fn dds_go2(data: &[u8]) {
    sample::<LowCmd>(data);
    sample::<LowState>(data);
}

pub fn dds_pose(data: &[u8]) {
    sample::<Odometry>(data);
    sample::<PoseStamped>(data);
}

pub fn dds_rpc(data: &[u8]) {
    sample::<Request>(data);
    sample::<Response>(data);
}

/// What the check needs of a message type: its codec, its largest payload, and the reasons its decoder
/// has to refuse a payload.
trait Sample: Sized {
    const MAX_CDR_SIZE: usize;
    /// Whether every payload is [`Self::MAX_CDR_SIZE`] long: then [`WireError::Short`] and
    /// [`WireError::Trailing`] mean shorter and longer.
    const FIXED: bool;
    const REASONS: &[WireError];
    fn decode(payload: &[u8]) -> Result<Self, WireError>;
    fn decode_sample(sample: &[u8]) -> Result<Self, WireError>;
    fn encode(&self, out: &mut [u8]) -> Result<usize, WireError>;
    fn encode_sample(&self, out: &mut [u8]) -> Result<usize, WireError>;
}

macro_rules! sample {
    ($t:ty, $max:expr, fixed = $fixed:literal, $($reason:ident),*) => {
        impl Sample for $t {
            const MAX_CDR_SIZE: usize = $max;
            const FIXED: bool = $fixed;
            const REASONS: &[WireError] = &[WireError::Short, WireError::Trailing, $(WireError::$reason),*];
            fn decode(payload: &[u8]) -> Result<Self, WireError> {
                <$t>::decode(payload)
            }
            fn decode_sample(sample: &[u8]) -> Result<Self, WireError> {
                <$t>::decode_sample(sample)
            }
            fn encode(&self, out: &mut [u8]) -> Result<usize, WireError> {
                <$t>::encode(self, out)
            }
            fn encode_sample(&self, out: &mut [u8]) -> Result<usize, WireError> {
                <$t>::encode_sample(self, out)
            }
        }
    };
}

// The Go2's messages pass NaN through and hold no boolean or string: a payload is refused only by its
// length.
sample!(LowCmd, LowCmd::CDR_SIZE, fixed = true,);
sample!(LowState, LowState::CDR_SIZE, fixed = true,);
sample!(
    Odometry,
    Odometry::MAX_CDR_SIZE,
    fixed = false,
    Invalid,
    Capacity,
    NonFinite
);
sample!(
    PoseStamped,
    PoseStamped::MAX_CDR_SIZE,
    fixed = false,
    Invalid,
    Capacity,
    NonFinite
);
sample!(Request, Request::MAX_CDR_SIZE, fixed = false, Invalid, Capacity);
sample!(Response, Response::MAX_CDR_SIZE, fixed = false, Invalid, Capacity);

/// `decode_sample` is `payload` then `decode`. A message that decodes re-encodes to the payload up to its
/// alignment padding (which the decoder skips and the encoder zeroes: the same length, differing only
/// where the encoder wrote zeros), and to a fixed point; a refusal is one of the type's reasons.
fn sample<M: Sample>(data: &[u8]) {
    let whole = M::decode_sample(data).map(|m| encoded(&m));
    let Some(p) = checked_payload(data) else {
        return assert_eq!(
            whole.err(),
            payload(data).err(),
            "decode_sample is not payload then decode"
        );
    };
    let msg = match M::decode(p) {
        Ok(msg) => msg,
        Err(e) => {
            assert_eq!(whole, Err(e), "decode_sample is not payload then decode");
            assert!(
                M::REASONS.contains(&e),
                "decode refused with {e:?}, not one of its reasons"
            );
            if M::FIXED {
                let short = p.len() < M::MAX_CDR_SIZE;
                assert_eq!(
                    e,
                    if short {
                        WireError::Short
                    } else {
                        WireError::Trailing
                    }
                );
            }
            return;
        }
    };
    let once = encoded(&msg);
    assert_eq!(
        whole.as_ref(),
        Ok(&once),
        "decode_sample is not payload then decode"
    );
    assert_eq!(
        once.len(),
        p.len(),
        "decode then encode changed the payload's length"
    );
    let changed = once.iter().zip(p).position(|(a, b)| a != b && *a != 0);
    assert_eq!(
        changed, None,
        "decode then encode changed a byte that is not padding"
    );
    let again = M::decode(&once).expect("an encoded message decodes");
    assert_eq!(encoded(&again), once, "encoding is not a fixed point");
    let mut out = vec![0; 4 + M::MAX_CDR_SIZE];
    let n = msg.encode_sample(&mut out).expect("room for any message");
    assert_eq!((&out[..4], &out[4..n]), (&ENCAPSULATION[..], &once[..]));
}

/// `msg`'s payload.
fn encoded<M: Sample>(msg: &M) -> Vec<u8> {
    let mut out = vec![0; M::MAX_CDR_SIZE];
    let n = msg.encode(&mut out).expect("a decoded message encodes");
    out.truncate(n);
    out
}

/// `payload(data)`, checked against the encapsulation's definition: the representation `00 01`, the
/// options' two low bits of end padding dropped.
fn checked_payload(data: &[u8]) -> Option<&[u8]> {
    let got = payload(data);
    let Some((header, rest)) = data.split_first_chunk::<4>() else {
        assert_eq!(got, Err(WireError::Short));
        return None;
    };
    if header[..2] != ENCAPSULATION[..2] {
        assert_eq!(got, Err(WireError::Header));
        return None;
    }
    let Some(len) = rest.len().checked_sub(usize::from(header[3] & 0x03)) else {
        assert_eq!(got, Err(WireError::Short));
        return None;
    };
    assert_eq!(got, Ok(&rest[..len]));
    got.ok()
}
