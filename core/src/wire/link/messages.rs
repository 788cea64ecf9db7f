//! The link's messages, each the body of one envelope of its [`Kind`], encoded with `postcard` (serde's
//! compact, allocation-free format: integers as varints, `f64` as 8 little-endian bytes, `Option` and
//! `bool` as one tag byte that the decoder checks).
//!
//! [`Hello`] opens the link both ways; the host's [`Setup`] then gives the controller its planner and
//! solver options (the scenario, which a board has no file to read from). A tick on the link: the host
//! sends the team's measured [`TeamState`]; the controller answers with its [`Plan`] at the NMPC's ticks
//! and each robot's [`Commands`] at the WBC's. [`FaultReport`] reports a robot's fault either way.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::{seal, Frame, Kind, LinkError, HEADER, MAX_BODY, TRAILER, VERSION};
use crate::control::planner::Planner;
use crate::control::safety::Fault;
use crate::model::problem::{Trajectory, HORIZON};
use crate::model::srb::NX_SRB;
use crate::model::team::{state_offset, BODIES, LEGS, NU, NU_ROBOT, NX, ROBOTS};
use crate::nmpc::{Options, Outcome, SolveInfo};
use crate::robot::NUM_JOINTS;
use crate::wbc::JointCommand;

/// A message of the link: its body's type and the [`Kind`] its envelope carries.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: Kind;
}

/// Both ends' versions and the sizes they were built for; a peer that differs is refused before any
/// state flows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// The link's version ([`VERSION`]).
    pub link: u8,
    /// The sender's software version (major, minor, patch).
    pub software: [u16; 3],
    /// The NMPC's horizon and the number of robots the sender was built for.
    pub horizon: u8,
    pub robots: u8,
}

/// A decimal version component of this crate's manifest, read at compile time.
const fn version_part(digits: &str) -> u16 {
    let bytes = digits.as_bytes();
    let mut value: u16 = 0;
    let mut i = 0;
    while i < bytes.len() {
        value = value * 10 + (bytes[i] - b'0') as u16;
        i += 1;
    }
    value
}

/// This crate's version (major, minor, patch), as [`Hello::software`] carries it.
pub const SOFTWARE: [u16; 3] = [
    version_part(env!("CARGO_PKG_VERSION_MAJOR")),
    version_part(env!("CARGO_PKG_VERSION_MINOR")),
    version_part(env!("CARGO_PKG_VERSION_PATCH")),
];

impl Hello {
    /// This build's hello.
    pub fn ours() -> Hello {
        Hello {
            link: VERSION,
            software: SOFTWARE,
            horizon: HORIZON as u8,
            robots: ROBOTS as u8,
        }
    }
}

/// One robot as its host measures it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotMeasurement {
    /// The SRB estimate (FORMULATION.md's `(p, θ, ṗ, ω)`) and the standard deviation of its horizontal
    /// position (m).
    pub x: [f64; NX_SRB],
    pub position_std: f64,
    /// Joint angles and velocities by motor index.
    pub q: [f64; NUM_JOINTS],
    pub qd: [f64; NUM_JOINTS],
    /// The contact point (world) of each foot in stance, FR, FL, RR, RL; `None` in the air.
    pub feet: [Option<[f64; 3]>; LEGS],
}

/// Host to controller, once after the hello: the planner as the scenario sets it up (at its first tick)
/// and the NMPC's options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    pub planner: Planner,
    pub options: Options,
}

/// Host to controller, every control tick: both robots' measurements.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TeamState {
    /// The control tick and the host's time of the measurements (s).
    pub tick: u64,
    pub t: f64,
    /// The gait's phase in [0, 1).
    pub phase: f64,
    pub robots: [RobotMeasurement; ROBOTS],
    /// The payload's SRB state where the host measures it; `None`: the controller reconstructs it from
    /// the robots' ([`crate::control::reconstruct::payload_state`]).
    pub payload: Option<[f64; NX_SRB]>,
}

/// Controller to host, at each NMPC tick: the solve's verdict and the whole plan (every stage's states
/// and inputs, so that a host can follow it at the stage of the moment when a later plan is late).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The tick of the measurement the plan starts from.
    pub tick: u64,
    pub outcome: Outcome,
    pub iterations: u16,
    pub relaxed_rows: u16,
    pub cost: f64,
    /// The planned states of every body at stages 0 to N.
    pub x: [[[f64; NX_SRB]; BODIES]; HORIZON + 1],
    /// Each robot's inputs at stages 0 to N − 1: its four feet's GRFs (N, world) and its interaction
    /// wrench `(fx, fy, fz, τx, τy)` ([`crate::model::team::grf_offset`], `lambda_offset`).
    pub u: [[[f64; NU_ROBOT]; ROBOTS]; HORIZON],
}

impl Plan {
    /// The plan of a solve (counts beyond the fields' range saturate).
    pub fn new(tick: u64, info: &SolveInfo, plan: &Trajectory) -> Plan {
        Plan {
            tick,
            outcome: info.status.outcome(),
            iterations: u16::try_from(info.iterations).unwrap_or(u16::MAX),
            relaxed_rows: u16::try_from(info.relaxed_rows).unwrap_or(u16::MAX),
            cost: info.cost,
            x: core::array::from_fn(|k| {
                core::array::from_fn(|b| core::array::from_fn(|c| plan.x[k][state_offset(b) + c]))
            }),
            u: core::array::from_fn(|k| {
                core::array::from_fn(|i| core::array::from_fn(|c| plan.u[k][NU_ROBOT * i + c]))
            }),
        }
    }

    /// The plan as the solver's trajectory.
    pub fn trajectory(&self) -> Trajectory {
        let mut t = Trajectory {
            x: [[0.0; NX]; HORIZON + 1],
            u: [[0.0; NU]; HORIZON],
        };
        for (k, bodies) in self.x.iter().enumerate() {
            for (b, x) in bodies.iter().enumerate() {
                t.x[k][state_offset(b)..state_offset(b) + NX_SRB].copy_from_slice(x);
            }
        }
        for (k, robots) in self.u.iter().enumerate() {
            for (i, u) in robots.iter().enumerate() {
                t.u[k][NU_ROBOT * i..NU_ROBOT * (i + 1)].copy_from_slice(u);
            }
        }
        t
    }
}

/// Controller to host, every control tick: one robot's joint commands by motor index.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Commands {
    pub tick: u64,
    pub robot: u8,
    pub joints: [JointCommand; NUM_JOINTS],
}

/// Either way: a robot's fault at a tick (`robot` `None`: the team's).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaultReport {
    pub tick: u64,
    pub robot: Option<u8>,
    pub fault: Fault,
}

impl Message for Hello {
    const KIND: Kind = Kind::Hello;
}
impl Message for Setup {
    const KIND: Kind = Kind::Setup;
}
impl Message for TeamState {
    const KIND: Kind = Kind::State;
}
impl Message for Plan {
    const KIND: Kind = Kind::Plan;
}
impl Message for Commands {
    const KIND: Kind = Kind::Commands;
}
impl Message for FaultReport {
    const KIND: Kind = Kind::Fault;
}

/// Writes `msg` in its envelope into `out`; returns the envelope's length.
pub fn encode_message<M: Message>(seq: u16, msg: &M, out: &mut [u8]) -> Result<usize, LinkError> {
    let room = out.len().saturating_sub(HEADER + TRAILER).min(MAX_BODY);
    let body = out.get_mut(HEADER..HEADER + room).ok_or(LinkError::Short)?;
    let len = postcard::to_slice(msg, body)
        .map_err(|e| match e {
            postcard::Error::SerializeBufferFull if room < MAX_BODY => LinkError::Short,
            postcard::Error::SerializeBufferFull => LinkError::TooLong,
            _ => LinkError::Body,
        })?
        .len();
    seal(M::KIND, seq, len, out)
}

/// The message an envelope carries, if it is of kind `M` and its body is exactly one `M`.
pub fn decode_message<M: Message>(frame: &Frame<'_>) -> Result<M, LinkError> {
    if frame.kind != M::KIND {
        return Err(LinkError::Unexpected(frame.kind));
    }
    match postcard::take_from_bytes(frame.body) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(LinkError::Body),
    }
}
