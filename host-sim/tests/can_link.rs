//! The HIL link over a CAN-FD socket (`--firmware-link can:IFACE`) without a bus: the host's CAN
//! transport on one end of a Unix `SOCK_SEQPACKET` pair, which carries the 72-byte `canfd_frame` records a
//! raw CAN socket would, one a datagram — only `socket()` and `bind()` differ from a SocketCAN interface,
//! which this machine's kernel does not have (`socketcan::tests::opening_a_missing_bus_says_why`). On the
//! other end a thread plays the board: the same socket code, `can::Reassembler`, the firmware's
//! `hil::Server` and `can::segments` for its answers.

use std::thread::JoinHandle;
use std::time::Duration;
use tandem_core::nmpc::{Nmpc, Options};
use tandem_core::wire::link::can::{self, LinkStats, Reassembler};
use tandem_core::wire::link::MAX_FRAME;
use tandem_firmware::hil::Server;
use tandem_mission::scenario::Scenario;
use tandem_sim::firmware::{Board, LinkSummary};
use tandem_sim::run::{run, ControllerKind, RunOutput};
use tandem_sim::socketcan::CanBus;

/// Simulated seconds of exp1 per run: its stand and first trot steps, 90 ticks.
const DURATION_S: f64 = 1.5;

fn exp1() -> Scenario {
    let mut s = Scenario::read(&tandem_testkit::shipped_scenario("exp1")).unwrap();
    s.duration_s = DURATION_S;
    s
}

/// The board's end until the host closes its own: each message reassembled, answered by the server, the
/// answer sent back in its frames. What its reassembler saw.
fn board(bus: CanBus) -> JoinHandle<LinkStats> {
    std::thread::spawn(move || {
        let mut server = Server::new();
        let mut nmpc = Box::new(Nmpc::new(Options::default()));
        let mut rx = Box::new(Reassembler::default());
        let mut out = vec![0u8; MAX_FRAME];
        while let Ok(Some(f)) = bus.read(Duration::from_secs(60)) {
            let Ok(Some(frame)) = rx.push(f.id, f.bytes()) else {
                continue;
            };
            if let Ok(Some(n)) = server.answer(&frame, &mut nmpc, &mut out) {
                for segment in can::segments(&out[..n]).unwrap() {
                    bus.write(&segment).unwrap();
                }
            }
        }
        rx.stats
    })
}

/// exp1 with the controller on the board across the socket pair, `fault` simulated.
fn over_can(fault: Option<&str>) -> (RunOutput, LinkSummary, LinkStats) {
    let [host, board_end] = CanBus::pair(["pair", "board"]).unwrap();
    let board = board(board_end);
    let kind = ControllerKind::Firmware {
        board: Board::Can(host),
        fault: fault.map(|f| f.parse().unwrap()),
        can_log: None,
    };
    let out = run(&exp1(), &kind, &mut |_, _| {}).unwrap();
    drop(kind);
    let link = out
        .summary
        .link
        .clone()
        .expect("a firmware run has a link record");
    (out, link, board.join().unwrap())
}

/// The summary without its wall-clock keys and the link's record, and the steps without their solve times.
fn deterministic(out: &RunOutput) -> (serde_json::Value, Vec<serde_json::Value>) {
    let mut summary = serde_json::to_value(&out.summary).unwrap();
    for key in ["solve_ms", "realtime_factor", "link"] {
        summary.as_object_mut().unwrap().remove(key);
    }
    let steps = out
        .steps
        .iter()
        .map(|s| {
            let mut v = serde_json::to_value(s).unwrap();
            v.as_object_mut().unwrap().remove("solve_ms");
            v
        })
        .collect();
    (summary, steps)
}

fn assert_same_run(a: &RunOutput, b: &RunOutput, what: &str) {
    let ((sa, steps_a), (sb, steps_b)) = (deterministic(a), deterministic(b));
    assert_eq!(sa, sb, "{what}: summaries differ");
    assert_eq!(steps_a.len(), steps_b.len(), "{what}");
    for (k, (x, y)) in steps_a.iter().zip(&steps_b).enumerate() {
        assert_eq!(x, y, "{what}: step {k} differs");
    }
}

/// Through the CAN transport exp1 runs as in this process, bit for bit (the board's server solves the same
/// problems with the same code on this CPU) — and so it does with repeated frames both ways, which the
/// reassemblers refuse and count while every message still arrives.
#[test]
fn exp1_over_a_can_socket_equals_the_in_process_controller() {
    let host = run(&exp1(), &ControllerKind::InProcess, &mut |_, _| {}).unwrap();
    let ticks = host.steps.len() as u64;
    assert_eq!(ticks, (DURATION_S * 60.0).round() as u64);

    let (clean, link, board) = over_can(None);
    assert_same_run(&clean, &host, "clean link");
    assert_eq!(link.transport, "can:pair");
    assert_eq!(
        (link.states_sent, link.plans_received, link.ticks_without_plan),
        (ticks, ticks, 0),
        "{link:?}"
    );
    assert!(link.rejected_by_host.is_empty(), "{link:?}");
    assert_eq!(
        link.rejected_by_firmware, None,
        "a board on a bus reports no refusals"
    );
    // Hello, setup, a state a tick: reassembled whole, nothing refused, none missing.
    assert_eq!(
        board,
        LinkStats {
            messages: 2 + ticks as u32,
            ..LinkStats::default()
        }
    );

    let (repeated, link, board) = over_can(Some("duplicate:0.02"));
    assert_same_run(&repeated, &host, "duplicate:0.02");
    assert!(
        link.duplicated_to_firmware > 0 && link.duplicated_from_firmware > 0,
        "{link:?}"
    );
    assert_eq!(
        u64::from(board.rejected),
        link.duplicated_to_firmware,
        "{board:?}"
    );
    assert_eq!(
        link.rejected_by_host.get("Duplicate"),
        Some(&link.duplicated_from_firmware),
        "{link:?}"
    );
    assert_eq!(
        (link.plans_received, link.ticks_without_plan),
        (ticks, 0),
        "{link:?}"
    );
}

/// Frames lost, corrupted or swapped either way are detected by the receiving end's reassembler (the
/// board's, the host's: `OutOfOrder`, `Crc`, …) and counted; each message they hit is one tick without a
/// plan, which the loop rides out on the last plan.
#[test]
fn lost_corrupted_and_reordered_can_frames_are_counted_and_ridden_out() {
    for fault in ["drop:0.003", "corrupt:0.003", "reorder:0.004"] {
        let (out, l, board) = over_can(Some(fault));
        let s = &out.summary;
        assert!(s.aborted.is_none(), "{fault}: {s:?}");
        let to = l.dropped_to_firmware + l.corrupted_to_firmware + l.reordered_to_firmware;
        let from = l.dropped_from_firmware + l.corrupted_from_firmware + l.reordered_from_firmware;
        assert!(to > 0 && from > 0, "{fault}: {l:?}");
        assert!(
            board.rejected > 0,
            "{fault}: the board refused nothing: {board:?}"
        );
        let by_host: u64 = l.rejected_by_host.values().sum();
        assert!(by_host > 0, "{fault}: {l:?}");
        // A struck message is lost whole; two strikes may hit one message.
        assert!(
            l.ticks_without_plan >= 1 && l.ticks_without_plan <= to + from,
            "{fault}: {l:?}"
        );
        assert_eq!(
            l.plans_received + l.ticks_without_plan,
            l.states_sent,
            "{fault}: {l:?}"
        );
        assert_eq!(
            s.status_counts.get("no_plan").copied(),
            Some(l.ticks_without_plan as usize),
            "{fault}"
        );
        eprintln!("{fault}: {l:?}\n  board: {board:?}");
    }
}
