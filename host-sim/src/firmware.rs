//! `tandem-sim run --controller firmware`: the NMPC and its planner on a board, the host's end of the
//! link. The board is the Cortex-M7 firmware (`tandem-hil`) under QEMU's `mps2-an500`, the link's envelopes
//! COBS-framed over its UART0, which QEMU connects to a loopback TCP socket of this process
//! ([`Board::Qemu`], the default); or a board on a CAN-FD bus, the envelopes as the frames of
//! [`can::segments`](tandem_core::wire::link::can::segments) through SocketCAN ([`Board::Can`]). The link
//! itself — hello, setup, a plan per state, the simulated faults, the CAN log — is written once over the
//! [`Transport`] that carries it. Lockstep: every tick the host sends the team's measured state and waits
//! for the board's plan, however long it takes; simulated time does not move meanwhile.
//!
//! The link can be made to lose, corrupt, repeat or reorder the transport's units (`--link-fault
//! drop:P`, `corrupt:P`, `duplicate:P`, `reorder:P`, seeded from the scenario's seed): once the first plan
//! has arrived, a unit (a COBS frame on the UART, a CAN-FD frame on a bus), either way, suffers the fault
//! with probability `P`. A state that never arrives whole gets no answer (the board refuses what fails its
//! checks: the firmware under QEMU says so on its semihosting stderr); a plan that is lost or fails the
//! host's checks is no plan. Either way the tick has no plan by its deadline and the loop goes on without
//! one ([`crate::run`]). A repeated CAN frame is refused by the reassembler and its message still arrives.

use crate::can_log::CanLog;
use crate::noise::Rng;
use crate::qemu::Qemu;
use crate::socketcan::CanBus;
use crate::transport::{Transport, Uart};
use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant};
use tandem_core::wire::link::messages::{
    decode_message, encode_message, FaultReport, Hello, Message, Plan, Setup, TeamState,
};
use tandem_core::wire::link::{decode, Kind, LinkError, MAX_FRAME};

/// Where `cargo build` (README, Firmware) puts the firmware, relative to the workspace.
pub const DEFAULT_ELF: &str = "target/firmware-m7/thumbv7em-none-eabihf/release/tandem-hil";
/// How to build it.
pub const BUILD: &str = "CARGO_TARGET_DIR=target/firmware-m7 cargo build --release -p tandem-firmware \
    --target thumbv7em-none-eabihf --features controller --config \
    'target.thumbv7em-none-eabihf.rustflags=[\"-C\", \"target-cpu=cortex-m7\"]'";
/// The longest the host waits for an answer to begin (wall clock). Lockstep does not need a deadline; this
/// one only keeps a board that hangs from hanging the run.
const PATIENCE: Duration = Duration::from_secs(120);
/// Once an answer has begun, the longest the host waits for its next unit: a board sends an envelope's
/// CAN frames back to back, and one lost on the bus leaves the rest of the message missing.
const GAP: Duration = Duration::from_millis(200);

/// The board the controller runs on, and what carries the link to it.
#[derive(Debug)]
pub enum Board {
    /// The `tandem-hil` firmware at `elf` under QEMU, over its UART.
    Qemu { elf: PathBuf },
    /// A board on a CAN-FD bus, through this socket (`--firmware-link can:IFACE`). The board would run the
    /// link's board side (`tandem_firmware::hil::Server`) behind a CAN-FD driver: this repository
    /// has no such firmware build yet, only the one over QEMU's UART.
    Can(CanBus),
}

/// `--firmware-link uart` (QEMU, the default) or `can:IFACE` (a board on the SocketCAN interface `IFACE`).
#[derive(Clone, Debug, PartialEq)]
pub enum FirmwareLink {
    Uart,
    Can(String),
}

impl FromStr for FirmwareLink {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<FirmwareLink> {
        match s.split_once(':') {
            None if s == "uart" => Ok(FirmwareLink::Uart),
            Some(("can", iface)) if !iface.is_empty() => Ok(FirmwareLink::Can(iface.to_string())),
            _ => bail!("--firmware-link: expected uart or can:IFACE (can:can0), got `{s}`"),
        }
    }
}

/// What the simulated link does to a unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    Drop,
    Corrupt,
    /// Sends it twice (a CAN frame repeated, as after a lost acknowledgement).
    Duplicate,
    /// Swaps it with the next unit of its envelope (CAN frames reordered by a gateway).
    Reorder,
}

/// The faults by their names on the command line.
const FAULT_NAMES: [(FaultKind, &str); 4] = [
    (FaultKind::Drop, "drop"),
    (FaultKind::Corrupt, "corrupt"),
    (FaultKind::Duplicate, "duplicate"),
    (FaultKind::Reorder, "reorder"),
];

/// `--link-fault KIND:P`: each unit, either way, suffers the fault with probability `P`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkFault {
    pub kind: FaultKind,
    pub probability: f64,
}

impl FromStr for LinkFault {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<LinkFault> {
        let (name, p) = s.split_once(':').with_context(|| {
            format!("--link-fault: expected drop:P, corrupt:P, duplicate:P or reorder:P, got `{s}`")
        })?;
        let Some(&(kind, _)) = FAULT_NAMES.iter().find(|(_, n)| *n == name) else {
            bail!("--link-fault: `{name}` is none of drop, corrupt, duplicate, reorder");
        };
        let probability: f64 = p
            .parse()
            .with_context(|| format!("--link-fault: `{p}` is not a probability"))?;
        ensure!(
            (0.0..=1.0).contains(&probability),
            "--link-fault: the probability must lie in [0, 1], got {probability}"
        );
        Ok(LinkFault { kind, probability })
    }
}

impl std::fmt::Display for LinkFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = FAULT_NAMES
            .iter()
            .find(|(k, _)| *k == self.kind)
            .map_or("?", |(_, n)| n);
        write!(f, "{name}:{}", self.probability)
    }
}

/// The link's record in `summary.json` (a firmware run only). Frames are the transport's units: COBS
/// frames on the UART, CAN-FD frames on a bus.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct LinkSummary {
    /// What carried the link: `uart` (QEMU's) or `can:IFACE`.
    #[serde(default)]
    pub transport: String,
    /// The simulated fault (`drop:P`, …), null for a clean link.
    pub fault: Option<String>,
    pub states_sent: u64,
    pub plans_received: u64,
    /// Frames the simulated link lost, corrupted, repeated or reordered, host to firmware and back.
    pub dropped_to_firmware: u64,
    pub corrupted_to_firmware: u64,
    #[serde(default)]
    pub duplicated_to_firmware: u64,
    #[serde(default)]
    pub reordered_to_firmware: u64,
    pub dropped_from_firmware: u64,
    pub corrupted_from_firmware: u64,
    #[serde(default)]
    pub duplicated_from_firmware: u64,
    #[serde(default)]
    pub reordered_from_firmware: u64,
    /// Frames the host's receiver refused, by reason (`Crc`, `Cobs`, `OutOfOrder`, `Duplicate`, …).
    pub rejected_by_host: BTreeMap<String, u64>,
    /// Frames the firmware reported refusing (its `# rejected:` lines under QEMU); null where the board
    /// does not report them (on a bus).
    pub rejected_by_firmware: Option<u64>,
    /// Ticks without a plan, and the longest run of them.
    pub ticks_without_plan: u64,
    pub longest_without_plan: u64,
}

/// The firmware ELF at `elf`, or the default build's; a clear error with the build command if absent.
pub fn firmware_elf(elf: Option<&Path>) -> Result<PathBuf> {
    let path = match elf {
        Some(p) => p.to_path_buf(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(DEFAULT_ELF),
    };
    ensure!(
        path.is_file(),
        "no firmware at {}: build it with\n  {BUILD}\n(and `apt-get install qemu-system-arm` to run it)",
        path.display()
    );
    Ok(path)
}

/// The host's end of the link to the board, whatever carries it.
pub struct Firmware(Box<dyn Exchange>);

/// The link's exchanges, whatever the transport.
trait Exchange {
    fn plan(&mut self, state: &TeamState) -> Result<Option<Plan>>;
    fn finish(self: Box<Self>) -> Result<LinkSummary>;
}

impl Firmware {
    /// Starts the board (QEMU) or reaches it (a bus), exchanges hellos (refusing a firmware of another link
    /// version, horizon or team size) and sends `setup`.
    pub fn start(
        board: &Board,
        setup: &Setup,
        fault: Option<LinkFault>,
        seed: u64,
        can_log: Option<&Path>,
    ) -> Result<Firmware> {
        let can_log = can_log.map(CanLog::create).transpose()?;
        let link: Box<dyn Exchange> = match board {
            Board::Qemu { elf } => {
                ensure!(
                    fault.is_none_or(|f| matches!(f.kind, FaultKind::Drop | FaultKind::Corrupt)),
                    "--link-fault duplicate and reorder are a CAN bus's faults (a frame repeated, frames \
                     reordered) that a UART stream does not have: use them with --firmware-link can:IFACE"
                );
                let (qemu, stream) = Qemu::start(elf)?;
                let uart = Uart::new(stream)?;
                Box::new(Link::start(
                    uart,
                    "uart",
                    Some(qemu),
                    setup,
                    fault,
                    seed,
                    can_log,
                )?)
            }
            Board::Can(bus) => {
                let transport = format!("can:{}", bus.name());
                Box::new(Link::start(
                    bus.try_clone()?,
                    &transport,
                    None,
                    setup,
                    fault,
                    seed,
                    can_log,
                )?)
            }
        };
        Ok(Firmware(link))
    }

    /// The plan for `state`, or `None` when the link lost it either way.
    pub fn plan(&mut self, state: &TeamState) -> Result<Option<Plan>> {
        self.0.plan(state)
    }

    /// Stops the board if this process started it; the link's record.
    pub fn finish(self) -> Result<LinkSummary> {
        self.0.finish()
    }
}

/// This end of the link over `T`.
struct Link<T: Transport> {
    transport: T,
    rx: T::Receiver,
    /// The firmware under QEMU, when this process runs it.
    qemu: Option<Qemu>,
    seq: u16,
    fault: Option<LinkFault>,
    rng: Rng,
    /// The log and its own receiver of the board's units, before the simulated faults.
    can_log: Option<(CanLog, T::Receiver)>,
    /// Simulated time of the frames being exchanged (s), for the CAN log.
    t: f64,
    stats: LinkSummary,
}

/// What the simulated link did to one envelope's units.
#[derive(Default)]
struct Struck {
    dropped: u64,
    corrupted: u64,
    duplicated: u64,
    reordered: u64,
}

impl Struck {
    /// Whether the envelope is lost: a unit dropped or corrupted, or units reordered (a reassembler drops
    /// a message whose frames skip ahead). A repeated unit is refused and the envelope still arrives.
    fn loses(&self) -> bool {
        self.dropped + self.corrupted + self.reordered > 0
    }
}

/// Why a frame gave no message.
#[derive(Debug)]
enum Refused {
    /// The link lost it.
    Lost,
    /// It failed a check.
    Link(LinkError),
    /// The firmware reported a fault instead of answering.
    Fault(FaultReport),
}

impl<T: Transport> Link<T> {
    fn start(
        transport: T,
        name: &str,
        qemu: Option<Qemu>,
        setup: &Setup,
        fault: Option<LinkFault>,
        seed: u64,
        can_log: Option<CanLog>,
    ) -> Result<Link<T>> {
        let mut link = Link {
            transport,
            rx: T::Receiver::default(),
            qemu,
            seq: 0,
            fault,
            rng: Rng::new(seed ^ 0x4C49_4E4B),
            can_log: can_log.map(|log| (log, T::Receiver::default())),
            t: 0.0,
            stats: LinkSummary {
                transport: name.to_string(),
                fault: fault.map(|f| f.to_string()),
                ..LinkSummary::default()
            },
        };
        link.send(&Hello::ours(), false)?;
        let theirs: Hello = match link.receive(false)? {
            Ok(h) => h,
            Err(e) => bail!("the firmware's hello did not decode ({e:?}){}", link.context()),
        };
        let ours = Hello::ours();
        ensure!(
            (theirs.link, theirs.horizon, theirs.robots) == (ours.link, ours.horizon, ours.robots),
            "the firmware speaks link version {} for a horizon of {} and {} robots; this host speaks {} for {} \
             and {}: rebuild it from this checkout",
            theirs.link,
            theirs.horizon,
            theirs.robots,
            ours.link,
            ours.horizon,
            ours.robots
        );
        link.send(setup, false)?;
        Ok(link)
    }

    /// Sends `msg`; with `faulty`, through the simulated fault. Whether it reached the board whole.
    fn send<M: Message>(&mut self, msg: &M, faulty: bool) -> Result<bool> {
        let mut env = vec![0u8; MAX_FRAME];
        let n = encode_message(self.seq, msg, &mut env).map_err(|e| anyhow::anyhow!("encoding: {e:?}"))?;
        self.seq = self.seq.wrapping_add(1);
        let env = &env[..n];
        if let Some((log, _)) = &mut self.can_log {
            let frame =
                decode(env).map_err(|e| anyhow::anyhow!("an envelope that does not decode: {e:?}"))?;
            log.log(self.t, &frame)?;
        }
        let units = T::units(env).map_err(|e| anyhow::anyhow!("cutting an envelope into units: {e:?}"))?;
        let (units, struck) = self.inflict(units, faulty);
        let s = &mut self.stats;
        s.dropped_to_firmware += struck.dropped;
        s.corrupted_to_firmware += struck.corrupted;
        s.duplicated_to_firmware += struck.duplicated;
        s.reordered_to_firmware += struck.reordered;
        for u in &units {
            if let Err(e) = self.transport.write(u) {
                bail!("writing to {}: {e:#}{}", self.transport.name(), self.context());
            }
        }
        Ok(!struck.loses())
    }

    /// Reads the board's next envelope and decodes it as `M`; with `faulty`, through the simulated fault.
    fn receive<M: Message>(&mut self, faulty: bool) -> Result<std::result::Result<M, Refused>> {
        let units = self.read_answer()?;
        if let Some((log, clean)) = &mut self.can_log {
            // What the board sent, before the simulated link's fault.
            let mut logged = Ok(());
            for u in &units {
                T::join(clean, u, |f| {
                    if let (Ok(f), Ok(())) = (f, &logged) {
                        logged = log.log(self.t, &f);
                    }
                });
            }
            logged?;
        }
        let (units, struck) = self.inflict(units, faulty);
        let s = &mut self.stats;
        s.dropped_from_firmware += struck.dropped;
        s.corrupted_from_firmware += struck.corrupted;
        s.duplicated_from_firmware += struck.duplicated;
        s.reordered_from_firmware += struck.reordered;
        // The first message decoded wins (a repeated frame after it is refused); else the last refusal.
        let mut result = Err(Refused::Lost);
        let mut rejected = Vec::new();
        for u in &units {
            T::join(&mut self.rx, u, |frame| {
                let got = match frame {
                    Ok(f) if f.kind == Kind::Fault => match decode_message::<FaultReport>(&f) {
                        Ok(r) => Err(Refused::Fault(r)),
                        Err(e) => Err(Refused::Link(e)),
                    },
                    Ok(f) => decode_message::<M>(&f).map_err(Refused::Link),
                    Err(e) => Err(Refused::Link(e)),
                };
                if let Err(Refused::Link(e)) = &got {
                    rejected.push(*e);
                }
                if result.is_err() {
                    result = got;
                }
            });
        }
        for e in rejected {
            *self.stats.rejected_by_host.entry(format!("{e:?}")).or_default() += 1;
        }
        Ok(result)
    }

    /// The units of the board's next envelope as they arrive: up to the last of its envelope, or until
    /// the rest stays away (lost on the way).
    fn read_answer(&mut self) -> Result<Vec<T::Unit>> {
        let start = Instant::now();
        let mut units = Vec::new();
        loop {
            let patience = if units.is_empty() { PATIENCE } else { GAP };
            let unit = match self.transport.read(patience) {
                Ok(Some(u)) => u,
                Ok(None) if units.is_empty() => bail!(
                    "no answer from the firmware over {} after {:.1} s{}",
                    self.transport.name(),
                    start.elapsed().as_secs_f64(),
                    self.context()
                ),
                Ok(None) => return Ok(units),
                Err(e) => bail!("{e:#}{}", self.context()),
            };
            let last = T::ends_envelope(&unit);
            units.push(unit);
            if last {
                return Ok(units);
            }
        }
    }

    /// `units` as the simulated link delivers them (with `faulty`), and what it did to them.
    fn inflict(&mut self, units: Vec<T::Unit>, faulty: bool) -> (Vec<T::Unit>, Struck) {
        let mut struck = Struck::default();
        let Some(fault) = self.fault.filter(|_| faulty) else {
            return (units, struck);
        };
        let mut delivered = Vec::with_capacity(units.len() + 1);
        let mut units = units.into_iter();
        while let Some(mut u) = units.next() {
            if self.rng.uniform() >= fault.probability {
                delivered.push(u);
                continue;
            }
            match fault.kind {
                FaultKind::Drop => struck.dropped += 1,
                FaultKind::Corrupt => {
                    self.flip(T::payload(&mut u));
                    struck.corrupted += 1;
                    delivered.push(u);
                }
                FaultKind::Duplicate => {
                    delivered.push(u.clone());
                    delivered.push(u);
                    struck.duplicated += 1;
                }
                FaultKind::Reorder => {
                    // The last unit of an envelope has none to swap with.
                    if let Some(next) = units.next() {
                        delivered.push(next);
                        struck.reordered += 1;
                    }
                    delivered.push(u);
                }
            }
        }
        (delivered, struck)
    }

    /// Flips one bit of `bytes`, chosen by the link's random source.
    fn flip(&mut self, bytes: &mut [u8]) {
        if bytes.is_empty() {
            return;
        }
        let at = (self.rng.next_u64() % bytes.len() as u64) as usize;
        bytes[at] ^= 1 << (self.rng.next_u64() % 8);
    }

    /// What the board printed last, for an error message (QEMU's console; nothing from a bus).
    fn context(&self) -> String {
        self.qemu.as_ref().map(Qemu::console_tail).unwrap_or_default()
    }
}

impl<T: Transport> Exchange for Link<T> {
    fn plan(&mut self, state: &TeamState) -> Result<Option<Plan>> {
        self.stats.states_sent += 1;
        self.t = state.t;
        // The faults start once the link has carried a plan: a team does not start on a link that has
        // never answered.
        let faulty = self.stats.plans_received > 0;
        if !self.send(state, faulty)? {
            return Ok(None);
        }
        let plan = match self.receive::<Plan>(faulty)? {
            Ok(p) if p.tick == state.tick => Some(p),
            Ok(p) => bail!(
                "the firmware answered tick {} with the plan of tick {}",
                state.tick,
                p.tick
            ),
            Err(Refused::Lost | Refused::Link(_)) => None,
            Err(Refused::Fault(f)) => bail!("the firmware reported {f:?}: it has no setup{}", self.context()),
        };
        self.stats.plans_received += u64::from(plan.is_some());
        Ok(plan)
    }

    fn finish(mut self: Box<Self>) -> Result<LinkSummary> {
        if let Some((log, _)) = &mut self.can_log {
            log.flush().context("writing the CAN log")?;
        }
        self.stats.rejected_by_firmware = self.qemu.as_mut().map(Qemu::finish);
        Ok(std::mem::take(&mut self.stats))
    }
}
