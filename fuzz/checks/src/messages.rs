//! `link::messages::decode_message::<M>`: the input is a body, decoded as every message type.

use tandem_core::wire::link::messages::{
    decode_message, encode_message, Commands, FaultReport, Hello, Message, Plan, Setup, TeamState,
};
use tandem_core::wire::link::{self, Frame, Kind, LinkError, HEADER, MAX_FRAME, TRAILER};

pub fn link_messages(body: &[u8]) {
    message::<Hello>(body);
    message::<Setup>(body);
    message::<TeamState>(body);
    message::<Plan>(body);
    message::<Commands>(body);
    message::<FaultReport>(body);
}

/// A body of another kind is [`LinkError::Unexpected`], one that is not exactly an `M` is
/// [`LinkError::Body`]; an `M` re-encodes to the same bytes unless they were longer (postcard reads an
/// overlong varint, and writes the shortest), and what it re-encodes to is a fixed point.
fn message<M: Message>(body: &[u8]) {
    let other = if M::KIND == Kind::Fault {
        Kind::Hello
    } else {
        Kind::Fault
    };
    let frame = Frame {
        kind: other,
        seq: 0,
        body,
    };
    assert_eq!(
        decode_message::<M>(&frame).err(),
        Some(LinkError::Unexpected(other))
    );
    let msg = match decode_message::<M>(&Frame {
        kind: M::KIND,
        ..frame
    }) {
        Ok(msg) => msg,
        Err(e) => return assert_eq!(e, LinkError::Body),
    };
    let once = encoded(&msg);
    assert!(
        once == body || once.len() < body.len(),
        "decode then encode changed the body"
    );
    let again = decoded::<M>(&once);
    assert_eq!(encoded(&again), once, "encoding is not a fixed point");
}

/// `msg`'s body, through its envelope.
fn encoded<M: Message>(msg: &M) -> Vec<u8> {
    let mut out = vec![0; MAX_FRAME];
    let n = encode_message(7, msg, &mut out).expect("a decoded message fits an envelope");
    let frame = link::decode(&out[..n]).expect("encode_message writes a valid envelope");
    assert_eq!((frame.kind, frame.seq), (M::KIND, 7));
    out[HEADER..n - TRAILER].to_vec()
}

fn decoded<M: Message>(body: &[u8]) -> M {
    decode_message(&Frame {
        kind: M::KIND,
        seq: 0,
        body,
    })
    .expect("an encoded message decodes")
}
