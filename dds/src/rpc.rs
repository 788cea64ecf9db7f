//! The Go2's `motion_switcher` RPC over rustdds, both ends: [`MotionSwitcherClient`], which a controller
//! uses to release the robot's sport mode before it writes `rt/lowcmd`, and [`MotionSwitcherServer`], which
//! `tandem-sim bridge` runs to play a simulated robot's side. The envelope and its codec are
//! [`tandem_core::wire::rpc`]'s.
//!
//! QoS: Unitree's SDK passes none, so its endpoints have CycloneDDS's defaults, which both ends here copy:
//! writers reliable, readers best effort, volatile, keep last. That also matches whatever a peer chose, as a
//! reliable writer serves readers of either kind and a best-effort reader takes from writers of either.
//! In effect delivery is best effort, so the client sends again while it waits (see
//! [`MotionSwitcherClient::check_mode`]).

use std::thread::sleep;
use std::time::{Duration, Instant};

use rustdds::policy::{Durability, History, Reliability};
use rustdds::{DomainParticipant, QosPolicies, QosPolicyBuilder};
use serde_json::Value;
use tandem_core::wire::rpc::{
    motion_switcher, Request, Response, NO_PARAMETER, STATUS_API_NOT_IMPLEMENTED, STATUS_OK,
};
use tandem_core::wire::WireError;

use crate::{monotonic_ns, CodecError, Go2Message, Link, LinkError};

/// How often a waiting client looks for its answer.
const POLL: Duration = Duration::from_millis(1);
/// How long a client waits for an answer before it sends the same request again.
const RESEND: Duration = Duration::from_millis(500);
/// Samples a reader keeps between polls.
const DEPTH: i32 = 16;
/// The Go2's `form` in CheckMode's answer: "0" standard (legs), "1" wheel-legged.
const FORM_STANDARD: &str = "0";
/// The controller a Go2 starts in.
const SPORT_MODE: &str = "normal";

/// CycloneDDS's default QoS of a reader (`Reliability::BestEffort`) or a writer (`Reliable`, blocking 100 ms).
fn qos(reliability: Reliability) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(reliability)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: DEPTH })
        .build()
}

/// The reader and writer of one end: `In` from the other end, `Out` to it.
fn link<In: Go2Message + 'static, Out: Go2Message + 'static>(
    participant: &DomainParticipant,
) -> Result<Link<In, Out>, LinkError> {
    let writer = qos(Reliability::Reliable {
        max_blocking_time: rustdds::Duration::from_millis(100),
    });
    Link::with_qos(participant, &qos(Reliability::BestEffort), writer)
}

fn codec(e: WireError) -> LinkError {
    LinkError(CodecError(e).to_string())
}

/// What CheckMode reports: the robot's `form` and the `name` of the active motion controller, empty once
/// released.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mode {
    pub form: String,
    pub name: String,
}

impl Mode {
    /// The mode in a CheckMode answer's `data`, e.g. `{"form":"0","name":"normal"}`.
    pub fn parse(data: &str) -> Option<Self> {
        let json: Value = serde_json::from_str(data).ok()?;
        let field = |key: &str| json.get(key)?.as_str().map(String::from);
        Some(Self {
            form: field("form")?,
            name: field("name")?,
        })
    }

    /// Whether no controller is active, so that low-level commands drive the joints.
    pub fn released(&self) -> bool {
        self.name.is_empty()
    }

    fn json(&self) -> String {
        serde_json::json!({ "form": self.form, "name": self.name }).to_string()
    }
}

/// The client's end: writes `rt/api/motion_switcher/request`, reads `.../response`.
pub struct MotionSwitcherClient {
    link: Link<Response, Request>,
    last_id: i64,
}

impl MotionSwitcherClient {
    /// The client's reader and writer on `participant`; nothing is sent until a call.
    pub fn on(participant: &DomainParticipant) -> Result<Self, LinkError> {
        Ok(Self {
            link: link(participant)?,
            last_id: 0,
        })
    }

    /// CheckMode: the answer's `data` is the active [`Mode`]. A status other than 0 is in the answer, not an
    /// error.
    ///
    /// Waits up to `timeout` in all, first for a server to be matched both ways (a best-effort reader drops
    /// what comes before it knows the writer), then for the answer with this call's id, sending the request
    /// again every 500 ms meanwhile (a lost request or answer would otherwise cost the whole timeout; both
    /// calls are idempotent, and a late copy's answer is skipped as not awaited).
    pub fn check_mode(&mut self, timeout: Duration) -> Result<Response, LinkError> {
        self.call(motion_switcher::CHECK_MODE, timeout)
    }

    /// ReleaseMode: stops the active controller; status 0 on success. Waits as [`Self::check_mode`].
    pub fn release_mode(&mut self, timeout: Duration) -> Result<Response, LinkError> {
        self.call(motion_switcher::RELEASE_MODE, timeout)
    }

    fn call(&mut self, api_id: i64, timeout: Duration) -> Result<Response, LinkError> {
        let deadline = Instant::now() + timeout;
        while self.link.matched_readers() == 0 || self.link.matched_writers() == 0 {
            if Instant::now() > deadline {
                return Err(LinkError(format!(
                    "no motion_switcher server matched within {timeout:?} on domain {}",
                    self.link.domain_id()
                )));
            }
            sleep(POLL);
        }
        let request = Request::call(self.next_id(), api_id, NO_PARAMETER).map_err(codec)?;
        let mut resend = Instant::now();
        loop {
            if Instant::now() >= resend {
                self.link.write(request.clone())?;
                resend = Instant::now() + RESEND;
            }
            while let Some(response) = self.link.try_take()? {
                if response.header.identity == request.header.identity {
                    return Ok(response);
                }
            }
            if Instant::now() > deadline {
                return Err(LinkError(format!(
                    "motion_switcher: no answer to api {api_id} within {timeout:?}"
                )));
            }
            sleep(POLL);
        }
    }

    /// A request id above every earlier one: the monotonic clock in ns, as Unitree's SDK takes, bumped if
    /// two calls fall in one tick.
    fn next_id(&mut self) -> i64 {
        let now = i64::try_from(monotonic_ns()).unwrap_or(i64::MAX);
        self.last_id = now.max(self.last_id + 1);
        self.last_id
    }
}

/// What [`MotionSwitcherServer::poll`] did with one request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Served {
    /// The call.
    pub api_id: i64,
    /// The status answered (also when the request asked for no answer).
    pub code: i32,
    /// This request released the sport mode (it was active before).
    pub released_now: bool,
}

/// The motion switcher of a simulated Go2: a sport controller that is active until released. CheckMode
/// reports it, ReleaseMode stops it; other calls (SelectMode included, as the simulation has no sport
/// controller to start) answer [`STATUS_API_NOT_IMPLEMENTED`], as Unitree's servers answer an api id they
/// lack.
#[derive(Debug)]
struct Switcher {
    mode: Mode,
}

impl Switcher {
    fn new() -> Self {
        Self {
            mode: Mode {
                form: FORM_STANDARD.into(),
                name: SPORT_MODE.into(),
            },
        }
    }

    /// The answer to `request`; `data` is empty with an error status, as Unitree's servers send it.
    fn answer(&mut self, request: &Request) -> Result<(Served, Response), WireError> {
        let api_id = request.header.identity.api_id;
        let was_released = self.mode.released();
        let (code, data) = match api_id {
            motion_switcher::CHECK_MODE => (STATUS_OK, self.mode.json()),
            motion_switcher::RELEASE_MODE => {
                self.mode.name.clear();
                (STATUS_OK, NO_PARAMETER.into())
            }
            _ => (STATUS_API_NOT_IMPLEMENTED, String::new()),
        };
        let served = Served {
            api_id,
            code,
            released_now: !was_released && self.mode.released(),
        };
        Ok((served, Response::answer(request, code, &data)?))
    }
}

/// The server's end: reads `rt/api/motion_switcher/request`, answers on `.../response`. Starts with the
/// sport mode active, as a Go2 boots.
pub struct MotionSwitcherServer {
    link: Link<Request, Response>,
    switcher: Switcher,
}

impl MotionSwitcherServer {
    /// The server's reader and writer on `participant`.
    pub fn on(participant: &DomainParticipant) -> Result<Self, LinkError> {
        Ok(Self {
            link: link(participant)?,
            switcher: Switcher::new(),
        })
    }

    /// Whether the sport mode has been released.
    pub fn released(&self) -> bool {
        self.switcher.mode.released()
    }

    /// Answers the next request received, if any (non-blocking: call it from a loop that does other work,
    /// until it returns `None`). An answer to a client not matched yet is lost; the client sends again.
    pub fn poll(&mut self) -> Result<Option<Served>, LinkError> {
        let Some(request) = self.link.try_take()? else {
            return Ok(None);
        };
        let (served, response) = self.switcher.answer(&request).map_err(codec)?;
        if !request.header.policy.noreply {
            self.link.write(response)?;
        }
        Ok(Some(served))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn call(switcher: &mut Switcher, api_id: i64) -> (Served, Response) {
        let request = Request::call(42, api_id, NO_PARAMETER).unwrap();
        let (served, response) = switcher.answer(&request).unwrap();
        assert_eq!(response.header.identity, request.header.identity);
        assert_eq!(
            (served.api_id, served.code),
            (api_id, response.header.status.code)
        );
        (served, response)
    }

    #[test]
    fn check_release_check() {
        let mut s = Switcher::new();
        let (served, response) = call(&mut s, motion_switcher::CHECK_MODE);
        assert_eq!(response.data, r#"{"form":"0","name":"normal"}"#);
        assert!(!served.released_now);
        let mode = Mode::parse(&response.data).unwrap();
        assert_eq!((mode.form.as_str(), mode.name.as_str()), ("0", "normal"));
        assert!(!mode.released());

        let (served, response) = call(&mut s, motion_switcher::RELEASE_MODE);
        assert_eq!((served.code, served.released_now), (STATUS_OK, true));
        assert_eq!(response.data, "{}");
        assert!(s.mode.released());
        let (served, _) = call(&mut s, motion_switcher::RELEASE_MODE);
        assert_eq!((served.code, served.released_now), (STATUS_OK, false));

        let (_, response) = call(&mut s, motion_switcher::CHECK_MODE);
        assert_eq!(response.data, r#"{"form":"0","name":""}"#);
        assert!(Mode::parse(&response.data).unwrap().released());
    }

    #[test]
    fn other_calls_are_not_implemented() {
        let mut s = Switcher::new();
        for api_id in [motion_switcher::SELECT_MODE, 1, -1] {
            let (served, response) = call(&mut s, api_id);
            assert_eq!(served.code, STATUS_API_NOT_IMPLEMENTED);
            assert_eq!(response.data, "");
        }
        assert!(!s.mode.released());
    }

    #[test]
    fn mode_parse_rejects_other_data() {
        assert_eq!(Mode::parse(""), None);
        assert_eq!(Mode::parse("{}"), None);
        assert_eq!(Mode::parse(r#"{"form":0,"name":""}"#), None);
    }
}
