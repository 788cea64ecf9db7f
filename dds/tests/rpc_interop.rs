//! The motion_switcher RPC on loopback: tandem's client against a CycloneDDS server standing in for a Go2
//! (tools/motion_switcher_peer.py), tandem's server against a CycloneDDS client as Unitree's SDK calls, and
//! tandem against itself. Each side checks what the other sent, field for field.
//!
//! The Python peers need the project venv (tools/setup-venv.sh); without it those tests skip, unless
//! `CI_REQUIRE_PIN=1`. Domains 71, 72 and 73 are these tests' own, as other tests run in parallel.

use std::net::Ipv4Addr;
use std::path::Path;
use std::process::{Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tandem_core::wire::rpc::{motion_switcher, Response, STATUS_API_NOT_IMPLEMENTED, STATUS_OK};
use tandem_dds::participant;
use tandem_dds::rpc::{Mode, MotionSwitcherClient, MotionSwitcherServer, Served};
use tandem_testkit::{cyclone_loopback, root, venv_python, Proc};

/// What one call may take, discovery included.
const CALL_TIMEOUT: Duration = Duration::from_secs(10);
/// What a whole test may take.
const DEADLINE: Duration = Duration::from_secs(40);
/// An api id the motion switcher does not have.
const UNKNOWN_API: i64 = 1999;

/// tools/motion_switcher_peer.py, pinned to loopback.
struct Peer(Proc);

impl Peer {
    fn spawn(python: &Path, args: &[String]) -> Peer {
        let mut cmd = Command::new(python);
        cmd.arg(root().join("tools/motion_switcher_peer.py"))
            .args(args)
            .env("CYCLONEDDS_URI", cyclone_loopback());
        Peer(Proc::spawn("motion_switcher_peer.py", cmd))
    }

    fn exited(&mut self) -> Option<ExitStatus> {
        self.0.exited()
    }

    /// Waits for the peer to exit by `deadline`; its JSON summary, or a failure with all it printed.
    fn summary(mut self, deadline: Instant) -> Value {
        let limit = deadline.saturating_duration_since(Instant::now());
        let (status, out, err) = self.0.finish(limit);
        assert!(
            status.success(),
            "motion_switcher_peer.py failed ({status})\nstdout:\n{out}\nstderr:\n{err}"
        );
        serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("peer summary {out:?}: {e}"))
    }
}

fn mode(response: &Response) -> Mode {
    Mode::parse(&response.data).unwrap_or_else(|| panic!("CheckMode data {:?}", response.data))
}

/// tandem's client as a controller uses it: CheckMode, ReleaseMode, CheckMode, with the answers expected of
/// a Go2 (or of tandem's server).
fn check_release_check(client: &mut MotionSwitcherClient) -> Vec<Response> {
    let before = client.check_mode(CALL_TIMEOUT).expect("CheckMode");
    assert_eq!(before.header.status.code, STATUS_OK);
    assert_eq!(
        mode(&before),
        Mode {
            form: "0".into(),
            name: "normal".into()
        }
    );
    let release = client.release_mode(CALL_TIMEOUT).expect("ReleaseMode");
    assert_eq!(
        (release.header.status.code, release.data.as_str()),
        (STATUS_OK, "{}")
    );
    let after = client.check_mode(CALL_TIMEOUT).expect("CheckMode");
    assert!(mode(&after).released(), "still active: {:?}", after.data);
    vec![before, release, after]
}

fn identity(response: &Response) -> Value {
    let identity = response.header.identity;
    json!({ "id": identity.id, "api_id": identity.api_id })
}

#[test]
fn client_calls_a_cyclonedds_server() {
    let Some(python) = venv_python("cyclonedds.domain") else {
        return;
    };
    let deadline = Instant::now() + DEADLINE;
    let args = ["server", "--domain", "71", "--count", "3", "--timeout-s", "30"];
    let peer = Peer::spawn(&python, &args.map(String::from));
    let participant = participant(71, Ipv4Addr::LOCALHOST).expect("participant");
    let mut client = MotionSwitcherClient::on(&participant).expect("client");
    let answers = check_release_check(&mut client);
    let summary = peer.summary(deadline);

    // The peer got each call as Unitree's client sends it; repeats (the client sends again while it waits)
    // carry the same id.
    let requests = summary["requests"].as_array().expect("requests");
    let mut calls: Vec<&Value> = requests.iter().collect();
    calls.dedup_by_key(|r| r["header"]["identity"]["id"].clone());
    assert_eq!(calls.len(), 3, "distinct requests: {requests:#?}");
    for (call, answer) in calls.iter().zip(&answers) {
        let header = &call["header"];
        assert_eq!(header["identity"], identity(answer), "answer matched by identity");
        assert_eq!(header["lease"], json!({ "id": 0 }));
        assert_eq!(header["policy"], json!({ "priority": 0, "noreply": false }));
        assert_eq!(call["parameter"], "{}");
        assert_eq!(call["binary"], json!([]));
    }
    let apis: Vec<i64> = answers.iter().map(|a| a.header.identity.api_id).collect();
    assert_eq!(
        apis,
        [
            motion_switcher::CHECK_MODE,
            motion_switcher::RELEASE_MODE,
            motion_switcher::CHECK_MODE
        ]
    );
    let ids: Vec<i64> = answers.iter().map(|a| a.header.identity.id).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "ids rise: {ids:?}");
}

#[test]
fn server_answers_a_cyclonedds_client() {
    let Some(python) = venv_python("cyclonedds.domain") else {
        return;
    };
    let deadline = Instant::now() + DEADLINE;
    let participant = participant(72, Ipv4Addr::LOCALHOST).expect("participant");
    let mut server = MotionSwitcherServer::on(&participant).expect("server");
    let calls = [
        motion_switcher::CHECK_MODE,
        motion_switcher::RELEASE_MODE,
        motion_switcher::CHECK_MODE,
        UNKNOWN_API,
    ];
    let mut args = ["client", "--domain", "72", "--timeout-s", "30"]
        .map(String::from)
        .to_vec();
    args.extend(calls.iter().map(i64::to_string));
    let mut peer = Peer::spawn(&python, &args);
    let mut served = Vec::new();
    while peer.exited().is_none() && Instant::now() < deadline {
        while let Some(s) = server.poll().expect("poll") {
            served.push(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let summary = peer.summary(deadline);

    let served_now = |api_id, code, released_now| Served {
        api_id,
        code,
        released_now,
    };
    assert_eq!(
        served,
        [
            served_now(motion_switcher::CHECK_MODE, STATUS_OK, false),
            served_now(motion_switcher::RELEASE_MODE, STATUS_OK, true),
            served_now(motion_switcher::CHECK_MODE, STATUS_OK, false),
            served_now(UNKNOWN_API, STATUS_API_NOT_IMPLEMENTED, false),
        ]
    );
    assert!(server.released());
    let responses = summary["responses"].as_array().expect("responses");
    let got: Vec<(&Value, &Value, &Value)> = responses
        .iter()
        .map(|r| {
            (
                &r["header"]["identity"]["api_id"],
                &r["header"]["status"]["code"],
                &r["data"],
            )
        })
        .collect();
    let want = [
        json!([1001, 0, r#"{"form":"0","name":"normal"}"#]),
        json!([1003, 0, "{}"]),
        json!([1001, 0, r#"{"form":"0","name":""}"#]),
        json!([UNKNOWN_API, STATUS_API_NOT_IMPLEMENTED, ""]),
    ];
    assert_eq!(got.len(), want.len(), "answers: {responses:#?}");
    for ((api, code, data), want) in got.into_iter().zip(want) {
        assert_eq!(json!([api, code, data]), want);
    }
    assert!(responses.iter().all(|r| r["binary"] == json!([])));
}

/// No Python needed: the two ends of tandem on two participants.
#[test]
fn client_calls_tandems_server() {
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let server = scope.spawn(|| {
            let participant = participant(73, Ipv4Addr::LOCALHOST).expect("server participant");
            let mut server = MotionSwitcherServer::on(&participant).expect("server");
            let mut served = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                while let Some(s) = server.poll().expect("poll") {
                    served.push(s);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            (served, server.released())
        });
        let participant = participant(73, Ipv4Addr::LOCALHOST).expect("client participant");
        let mut client = MotionSwitcherClient::on(&participant).expect("client");
        let answers = check_release_check(&mut client);
        stop.store(true, Ordering::Relaxed);
        let (served, released) = server.join().expect("server thread");
        assert!(released);
        assert!(answers.iter().all(|a| a.binary.is_empty()));
        assert_eq!(served.iter().filter(|s| s.released_now).count(), 1, "{served:?}");
    });
}
