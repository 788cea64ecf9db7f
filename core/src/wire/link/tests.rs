//! The link's envelope, COBS and CAN-FD transports: round trips, every rejection, and no panic on any input.

use super::can::{segments, CanFrame, Identifier, Reassembler, DATA, LENGTHS};
use super::cobs::{frame, max_framed, unstuff, StreamDecoder};
use super::*;
use proptest::prelude::*;

fn envelope(kind: Kind, seq: u16, body: &[u8]) -> heapless::Vec<u8, MAX_FRAME> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(kind, seq, body, &mut out).unwrap();
    heapless::Vec::from_slice(&out[..n]).unwrap()
}

fn body(n: usize, salt: u8) -> heapless::Vec<u8, MAX_BODY> {
    (0..n).map(|i| (i as u8).wrapping_mul(31) ^ salt).collect()
}

fn frames(env: &[u8]) -> heapless::Vec<CanFrame, { MAX_FRAME / DATA }> {
    segments(env).unwrap().collect()
}

#[test]
fn envelope_round_trip_and_rejections() {
    let b = body(100, 7);
    let env = envelope(Kind::Plan, 0xBEEF, &b);
    assert_eq!(env.len(), HEADER + 100 + TRAILER);
    assert_eq!(
        decode(&env),
        Ok(Frame {
            kind: Kind::Plan,
            seq: 0xBEEF,
            body: &b
        })
    );
    let mut bad = env.clone();
    bad[HEADER + 3] ^= 0x10;
    assert_eq!(decode(&bad), Err(LinkError::Crc));
    let mut bad = env.clone();
    bad[0] = 2;
    assert_eq!(decode(&bad), Err(LinkError::Version(2)));
    assert_eq!(decode(&env[..env.len() - 1]), Err(LinkError::Short));
    let mut long = env.clone();
    long.push(0).unwrap();
    assert_eq!(decode(&long), Err(LinkError::Trailing));
    // A kind byte no message has, under a CRC that matches it: refused by kind, not by CRC.
    let mut bad = env.clone();
    bad[1] = 9;
    let n = bad.len() - TRAILER;
    let crc = crc32_mpeg2(0xFFFF_FFFF, &bad[..n]).to_le_bytes();
    bad[n..].copy_from_slice(&crc);
    assert_eq!(decode(&bad), Err(LinkError::Kind(9)));
    let mut out = [0u8; MAX_FRAME + 8];
    assert_eq!(
        encode(Kind::State, 0, &[0; MAX_BODY + 1], &mut out),
        Err(LinkError::TooLong)
    );
    assert_eq!(encode(Kind::State, 0, &b, &mut out[..50]), Err(LinkError::Short));
}

#[test]
fn cobs_known_vectors() {
    // From the COBS paper's and Wikipedia's examples.
    let cases: [(&[u8], &[u8]); 5] = [
        (&[0x00], &[0x01, 0x01, 0x00]),
        (&[0x00, 0x00], &[0x01, 0x01, 0x01, 0x00]),
        (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33, 0x00]),
        (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01, 0x00]),
        (&[], &[0x01, 0x00]),
    ];
    for (raw, stuffed) in cases {
        let mut out = [0u8; 16];
        let n = frame(raw, &mut out).unwrap();
        assert_eq!(&out[..n], stuffed);
        let mut back = [0u8; 16];
        let m = unstuff(&stuffed[..stuffed.len() - 1], &mut back).unwrap();
        assert_eq!(&back[..m], raw);
    }
    // 254 non-zero bytes: one full block and an empty one.
    let raw: heapless::Vec<u8, 254> = (1..=254).collect();
    let mut out = [0u8; 300];
    let n = frame(&raw, &mut out).unwrap();
    assert_eq!((n, out[0], out[255], out[256]), (257, 0xFF, 0x01, 0x00));
    assert_eq!(unstuff(&[0x03, 0x11], &mut [0u8; 8]), Err(LinkError::Cobs));
    assert_eq!(unstuff(&[0x02, 0x00], &mut [0u8; 8]), Err(LinkError::Cobs));
}

#[test]
fn the_stream_resynchronizes_after_garbage_and_reports_each_bad_frame() {
    let mut stream = heapless::Vec::<u8, 2048>::new();
    let mut push = |bytes: &[u8]| stream.extend_from_slice(bytes).unwrap();
    let mut buf = [0u8; 1024];
    push(&[0x00, 0x42, 0x17]); // a receiver joining mid-frame
    push(&[0x00]);
    let good = envelope(Kind::State, 1, &body(40, 1));
    let n = frame(&good, &mut buf).unwrap();
    push(&buf[..n]);
    let mut corrupt = envelope(Kind::State, 2, &body(40, 2));
    corrupt[10] ^= 1;
    let n = frame(&corrupt, &mut buf).unwrap();
    push(&buf[..n]);
    let last = envelope(Kind::Fault, 3, &[]);
    let n = frame(&last, &mut buf).unwrap();
    push(&buf[..n]);
    let mut rx = StreamDecoder::default();
    let mut got = heapless::Vec::<Result<(Kind, u16), LinkError>, 8>::new();
    for &b in stream.iter() {
        if let Some(r) = rx.push(b) {
            got.push(r.map(|f| (f.kind, f.seq))).unwrap();
        }
    }
    assert_eq!(
        got.as_slice(),
        [
            Err(LinkError::Cobs),
            Ok((Kind::State, 1)),
            Err(LinkError::Crc),
            Ok((Kind::Fault, 3))
        ]
    );
}

#[test]
fn a_stream_frame_longer_than_the_buffer_is_refused_and_the_next_is_read() {
    let mut rx = StreamDecoder::default();
    for _ in 0..cobs::MAX_FRAMED + 10 {
        assert!(rx.push(0x55).is_none());
    }
    assert_eq!(rx.push(0).map(|r| r.err()), Some(Some(LinkError::TooLong)));
    let env = envelope(Kind::Hello, 9, b"tandem");
    let mut buf = [0u8; 64];
    let n = frame(&env, &mut buf).unwrap();
    let got: heapless::Vec<_, 2> = buf[..n]
        .iter()
        .filter_map(|&b| rx.push(b).map(|r| r.map(|f| f.body.len())))
        .collect();
    assert_eq!(got.as_slice(), [Ok(6)]);
}

#[test]
fn can_segments_use_the_identifier_scheme_and_the_lengths_can_fd_has() {
    let env = envelope(Kind::Commands, 0x0203, &body(200, 3));
    let f = frames(&env);
    assert_eq!(f.len(), 4); // 210 bytes: 64 + 64 + 64 + 18 → padded to 20
    for (i, fr) in f.iter().enumerate() {
        let id = Identifier::parse(fr.id).unwrap();
        assert_eq!((id.kind, id.seq, id.count, id.index), (4, 0x03, 4, i as u8));
        assert!(fr.id < 1 << 29);
    }
    let lens: heapless::Vec<usize, 64> = f.iter().map(|fr| usize::from(fr.len)).collect();
    assert_eq!(lens.as_slice(), [64, 64, 64, 20]);
    let mut rx = Reassembler::default();
    let mut done = None;
    for fr in &f {
        if let Some(m) = rx.push(fr.id, fr.bytes()).unwrap() {
            done = Some((m.kind, m.seq, m.body.len()));
        }
    }
    assert_eq!(done, Some((Kind::Commands, 0x0203, 200)));
    assert_eq!(rx.stats.messages, 1);
}

/// Feeds the frames `f` in order; every push's result: the sequence number of a completed message, or why not.
fn feed(
    rx: &mut Reassembler,
    f: &[CanFrame],
) -> heapless::Vec<Result<Option<u16>, LinkError>, { MAX_FRAME / DATA }> {
    f.iter()
        .map(|fr| rx.push(fr.id, fr.bytes()).map(|m| m.map(|m| m.seq)))
        .collect()
}

#[test]
fn reassembly_detects_loss_duplicates_and_reordering() {
    let a = frames(&envelope(Kind::Plan, 10, &body(150, 1))); // 3 frames
    let b = frames(&envelope(Kind::Plan, 11, &body(150, 2)));
    let c = frames(&envelope(Kind::Plan, 12, &body(150, 3)));
    let d = frames(&envelope(Kind::Plan, 14, &body(10, 4))); // 13 never sent

    let mut rx = Reassembler::default();
    // a, with its middle frame repeated.
    let got = feed(&mut rx, &[a[0], a[1], a[1], a[2]]);
    assert_eq!(
        got.as_slice(),
        [Ok(None), Ok(None), Err(LinkError::Duplicate), Ok(Some(10))]
    );
    // a again, whole: a duplicated message.
    assert!(feed(&mut rx, &a).iter().all(|r| *r == Err(LinkError::Duplicate)));
    // b with its last two frames swapped: dropped.
    let got = feed(&mut rx, &[b[0], b[2], b[1]]);
    assert_eq!(
        got.as_slice(),
        [Ok(None), Err(LinkError::OutOfOrder), Err(LinkError::OutOfOrder)]
    );
    // c's first frame, then d: c abandoned, the gap of 13 counted.
    let got = feed(&mut rx, &[c[0], d[0]]);
    assert_eq!(got.as_slice(), [Ok(None), Ok(Some(14))]);
    assert_eq!(rx.stats.incomplete, 1);
    assert_eq!(rx.stats.missing, 1);
    assert_eq!(rx.stats.messages, 2);
    // A corrupted byte in a frame is caught by the envelope's CRC.
    let e = frames(&envelope(Kind::State, 15, &body(100, 5)));
    let mut bad = e[1];
    bad.data[5] ^= 0x80;
    assert_eq!(
        feed(&mut rx, &[e[0], bad]).as_slice(),
        [Ok(None), Err(LinkError::Crc)]
    );
}

#[test]
fn reassembly_refuses_frames_outside_the_scheme() {
    let mut rx = Reassembler::default();
    let f = frames(&envelope(Kind::State, 1, &body(100, 0)));
    assert_eq!(
        rx.push(f[0].id | 1 << 29, f[0].bytes()),
        Err(LinkError::Identifier)
    );
    assert_eq!(rx.push(f[0].id, &f[0].data[..40]), Err(LinkError::SegmentSize));
    assert_eq!(rx.push(f[0].id, &f[0].data[..9]), Err(LinkError::SegmentSize));
    let wrong_count = Identifier {
        count: 3,
        ..Identifier::parse(f[0].id).unwrap()
    };
    assert_eq!(
        rx.push(wrong_count.id(), f[0].bytes()),
        Err(LinkError::Identifier)
    );
    let index_past = Identifier {
        index: 2,
        ..Identifier::parse(f[0].id).unwrap()
    };
    assert_eq!(rx.push(index_past.id(), f[0].bytes()), Err(LinkError::Identifier));
    assert_eq!(rx.stats.rejected, 5);
    assert_eq!(LENGTHS.len(), 16);
    assert_eq!(DATA, 64);
}

proptest! {
    #[test]
    fn envelopes_survive_both_transports(
        len in 0..MAX_BODY, salt in any::<u8>(), seq in any::<u16>()
    ) {
        let b = body(len, salt);
        let env = envelope(Kind::State, seq, &b);
        let mut stuffed = [0u8; cobs::MAX_FRAMED];
        let n = frame(&env, &mut stuffed).unwrap();
        prop_assert!(n <= max_framed(env.len()));
        prop_assert!(!stuffed[..n - 1].contains(&0));
        let mut rx = StreamDecoder::default();
        let got: heapless::Vec<_, 1> = stuffed[..n].iter().filter_map(|&x| rx.push(x).map(|r| r.map(|f| f.body == b.as_slice()))).collect();
        prop_assert_eq!(got.as_slice(), [Ok(true)]);
        let mut rx = Reassembler::default();
        let f = frames(&env);
        let last = feed(&mut rx, &f);
        prop_assert_eq!(last.last(), Some(&Ok(Some(seq))));
    }

    #[test]
    fn decoders_never_panic_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode(&bytes);
        let _ = unstuff(&bytes, &mut [0u8; 700]);
        let mut rx = StreamDecoder::default();
        for &b in &bytes {
            let _ = rx.push(b);
        }
    }

    #[test]
    fn reassembly_never_panics_on_arbitrary_frames(
        frames in proptest::collection::vec((any::<u32>(), proptest::collection::vec(any::<u8>(), 0..65)), 0..40)
    ) {
        let mut rx = Reassembler::default();
        for (id, data) in &frames {
            // Identifiers near the scheme's, so that frames get past the first checks.
            let _ = rx.push(id & 0x1F03_0303, data);
            let _ = rx.push(*id, data);
        }
    }
}

mod messages {
    use super::super::messages::*;
    use super::*;
    use crate::control::planner::tests::planner;
    use crate::control::safety::Fault;
    use crate::nmpc::{Options, Outcome};
    use crate::wbc::JointCommand;

    fn state(seed: f64) -> TeamState {
        let robot = |r: f64| RobotMeasurement {
            x: core::array::from_fn(|i| seed + r + i as f64 * 0.1),
            position_std: 0.004,
            q: core::array::from_fn(|i| -0.5 + i as f64 * 0.01 * r),
            qd: core::array::from_fn(|i| i as f64 * -1e-3),
            feet: [Some([1.0, -0.2, 0.0]), None, None, Some([0.7, 0.1, -0.01])],
        };
        TeamState {
            tick: 123_456,
            t: 2057.75,
            phase: 0.375,
            robots: [robot(1.0), robot(2.0)],
            payload: Some(core::array::from_fn(|i| seed - i as f64)),
        }
    }

    fn plan() -> Plan {
        Plan {
            tick: 77,
            outcome: Outcome::MaxIterations,
            iterations: 6,
            relaxed_rows: 2,
            cost: 1.25e6,
            x: core::array::from_fn(|k| {
                core::array::from_fn(|b| core::array::from_fn(|c| (k * 100 + b * 10 + c) as f64))
            }),
            u: core::array::from_fn(|k| {
                core::array::from_fn(|i| core::array::from_fn(|c| (k * 100 + i * 10) as f64 - c as f64 * 0.5))
            }),
        }
    }

    /// Through an envelope, COBS on a stream and CAN-FD frames, `msg` comes back equal; returns the
    /// envelope's size and its CAN frames.
    fn both_ways<M: Message + PartialEq + core::fmt::Debug>(msg: &M) -> (usize, usize) {
        let mut env = [0u8; MAX_FRAME];
        let n = encode_message(42, msg, &mut env).unwrap();
        let env = &env[..n];
        let mut stuffed = [0u8; cobs::MAX_FRAMED];
        let m = frame(env, &mut stuffed).unwrap();
        let mut rx = StreamDecoder::default();
        let mut got = None;
        for &b in &stuffed[..m] {
            if let Some(f) = rx.push(b) {
                let f = f.unwrap();
                assert_eq!((f.kind, f.seq), (M::KIND, 42));
                got = Some(decode_message::<M>(&f).unwrap());
            }
        }
        assert_eq!(got.as_ref(), Some(msg));
        let frames = frames(env);
        let mut rx = Reassembler::default();
        let last = frames
            .iter()
            .map(|fr| {
                rx.push(fr.id, fr.bytes())
                    .unwrap()
                    .map(|f| decode_message::<M>(&f).unwrap())
            })
            .last()
            .flatten();
        assert_eq!(last.as_ref(), Some(msg));
        (n, frames.len())
    }

    #[test]
    fn every_message_round_trips_on_both_transports() {
        assert_eq!(both_ways(&Hello::ours()).1, 1);
        assert_eq!(
            SOFTWARE.map(|v| v.to_string()).join("."),
            env!("CARGO_PKG_VERSION")
        );
        let (n, can) = both_ways(&state(0.5));
        assert!(n < 1024 && can <= 16, "{n} bytes, {can} frames");
        let (n, can) = both_ways(&plan());
        // The plan's 9 × 3 × 12 states and 8 × 2 × 17 inputs, 8 bytes each, are most of it (4786 bytes):
        // 75 frames a 60 Hz tick.
        assert!(n < MAX_FRAME && can <= 80, "{n} bytes, {can} frames");
        let p = plan();
        assert_eq!(
            Plan {
                tick: 77,
                ..Plan::new(77, &info(&p), &p.trajectory())
            },
            p
        );
        let setup = Setup {
            planner: planner(),
            options: Options::default(),
        };
        let (n, _) = both_ways(&setup);
        assert!(n < 2048, "{n} bytes");
        let commands = Commands {
            tick: 9,
            robot: 1,
            joints: core::array::from_fn(|j| JointCommand {
                tau_ff: j as f64,
                q_des: -1.2,
                qd_des: 0.0,
                kp: 20.0,
                kd: 1.0,
            }),
        };
        assert!(both_ways(&commands).1 <= 8);
        for fault in [
            Fault::Stale { age: 0.012 },
            Fault::JointLimit { joint: 11, q: -2.7 },
            Fault::Stop,
        ] {
            both_ways(&FaultReport {
                tick: 3,
                robot: Some(0),
                fault,
            });
        }
        // NaN travels as it is, for the receiver's checks to see.
        let mut s = state(0.0);
        s.robots[1].q[4] = f64::NAN;
        let mut env = [0u8; MAX_FRAME];
        let n = encode_message(1, &s, &mut env).unwrap();
        let back: TeamState = decode_message(&decode(&env[..n]).unwrap()).unwrap();
        assert!(back.robots[1].q[4].is_nan());
    }

    #[test]
    fn bodies_of_the_wrong_kind_or_shape_are_refused() {
        let mut env = [0u8; MAX_FRAME];
        let n = encode_message(5, &Hello::ours(), &mut env).unwrap();
        let f = decode(&env[..n]).unwrap();
        assert_eq!(
            decode_message::<TeamState>(&f),
            Err(LinkError::Unexpected(Kind::Hello))
        );
        let body = heapless::Vec::<u8, 64>::from_slice(f.body).unwrap();
        // One byte short, one byte over, an Option tag that is neither 0 nor 1.
        let n = encode(Kind::Hello, 6, &body[..body.len() - 1], &mut env).unwrap();
        assert_eq!(
            decode_message::<Hello>(&decode(&env[..n]).unwrap()),
            Err(LinkError::Body)
        );
        let mut over = body.clone();
        over.push(0).unwrap();
        let n = encode(Kind::Hello, 7, &over, &mut env).unwrap();
        assert_eq!(
            decode_message::<Hello>(&decode(&env[..n]).unwrap()),
            Err(LinkError::Body)
        );
        let report = FaultReport {
            tick: 1,
            robot: Some(1),
            fault: Fault::Crc,
        };
        let n = encode_message(8, &report, &mut env).unwrap();
        let mut body = heapless::Vec::<u8, 64>::from_slice(&env[HEADER..n - TRAILER]).unwrap();
        assert_eq!(
            decode_message::<FaultReport>(&decode(&env[..n]).unwrap()),
            Ok(report)
        );
        body[1] = 2; // after the tick's one varint byte: the Option tag of `robot`
        let n = encode(Kind::Fault, 8, &body, &mut env).unwrap();
        assert_eq!(
            decode_message::<FaultReport>(&decode(&env[..n]).unwrap()),
            Err(LinkError::Body)
        );
    }

    /// What a solve reported to make `p`.
    fn info(p: &Plan) -> crate::nmpc::SolveInfo {
        crate::nmpc::SolveInfo {
            status: crate::nmpc::Status::MaxIterations,
            iterations: usize::from(p.iterations),
            cost: p.cost,
            max_violation: 0.0,
            kkt_residual: 0.0,
            relaxed_rows: usize::from(p.relaxed_rows),
            max_relaxation: 0.0,
        }
    }

    #[test]
    fn a_buffer_too_small_for_the_message_is_short() {
        let mut out = [0u8; 200];
        assert_eq!(encode_message(0, &plan(), &mut out), Err(LinkError::Short));
    }

    proptest! {
        #[test]
        fn message_decoders_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
            for kind in [Kind::Hello, Kind::Setup, Kind::State, Kind::Plan, Kind::Commands, Kind::Fault] {
                let f = Frame { kind, seq: 0, body: &bytes };
                let _ = decode_message::<Hello>(&f);
                let _ = decode_message::<Setup>(&f);
                let _ = decode_message::<TeamState>(&f);
                let _ = decode_message::<Plan>(&f);
                let _ = decode_message::<Commands>(&f);
                let _ = decode_message::<FaultReport>(&f);
            }
        }
    }
}
