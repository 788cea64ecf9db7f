//! `tandem-sim run --controller firmware`: the NMPC and its planner on the Cortex-M7 firmware
//! (`tandem-hil`) under QEMU's `mps2-an500`, the link's envelopes COBS-framed over its UART0, which QEMU
//! connects to a loopback TCP socket of this process. Lockstep: every tick the host sends the team's
//! measured state and waits for the firmware's plan, however long QEMU takes; simulated time does not move
//! meanwhile.
//!
//! The link can be made to lose or corrupt frames (`--link-fault drop:P` / `corrupt:P`, seeded from the
//! scenario's seed): once the first plan has arrived, a frame, either way, is dropped or has one bit
//! flipped with probability `P`. A state
//! that never arrives, or arrives corrupted, gets no answer (the firmware rejects what fails its checks and
//! says so on its semihosting stderr); a plan that is lost or fails the host's checks is no plan. Either
//! way the tick has no plan by its deadline and the loop goes on without one ([`crate::run`]).

use crate::noise::Rng;
use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tandem_core::wire::link::cobs::{self, StreamDecoder};
use tandem_core::wire::link::messages::{
    decode_message, encode_message, Commands, FaultReport, Hello, Message, Plan, Setup, TeamState,
};
use tandem_core::wire::link::{can, decode, Frame, Kind, LinkError, MAX_FRAME};

/// The emulator and the board it runs the firmware on.
pub const QEMU: &str = "qemu-system-arm";
const BOARD: [&str; 4] = ["-cpu", "cortex-m7", "-machine", "mps2-an500"];
/// Where `cargo build` (README, Firmware) puts the firmware, relative to the workspace.
pub const DEFAULT_ELF: &str = "target/firmware-m7/thumbv7em-none-eabihf/release/tandem-hil";
/// How to build it.
pub const BUILD: &str = "CARGO_TARGET_DIR=target/firmware-m7 cargo build --release -p tandem-firmware \
    --target thumbv7em-none-eabihf --features controller --config \
    'target.thumbv7em-none-eabihf.rustflags=[\"-C\", \"target-cpu=cortex-m7\"]'";
/// The longest the host waits for QEMU to connect or for one answer (wall clock). Lockstep does not need a
/// deadline; this one only keeps a firmware that hangs from hanging the run.
const PATIENCE: Duration = Duration::from_secs(120);

/// What the simulated link does to a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    Drop,
    Corrupt,
}

/// `--link-fault drop:P` or `corrupt:P`: each frame, either way, suffers the fault with probability `P`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkFault {
    pub kind: FaultKind,
    pub probability: f64,
}

impl FromStr for LinkFault {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<LinkFault> {
        let (kind, p) = s
            .split_once(':')
            .with_context(|| format!("--link-fault: expected drop:P or corrupt:P, got `{s}`"))?;
        let kind = match kind {
            "drop" => FaultKind::Drop,
            "corrupt" => FaultKind::Corrupt,
            other => bail!("--link-fault: `{other}` is neither drop nor corrupt"),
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
        let kind = match self.kind {
            FaultKind::Drop => "drop",
            FaultKind::Corrupt => "corrupt",
        };
        write!(f, "{kind}:{}", self.probability)
    }
}

/// The link's record in `summary.json` (a firmware run only).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct LinkSummary {
    /// The simulated fault (`drop:P`, `corrupt:P`), null for a clean link.
    pub fault: Option<String>,
    pub states_sent: u64,
    pub plans_received: u64,
    /// Frames the simulated link lost or corrupted, host to firmware and back.
    pub dropped_to_firmware: u64,
    pub corrupted_to_firmware: u64,
    pub dropped_from_firmware: u64,
    pub corrupted_from_firmware: u64,
    /// Frames the host's decoder refused, by reason (`Crc`, `Cobs`, …).
    pub rejected_by_host: BTreeMap<String, u64>,
    /// Frames the firmware reported refusing (its `# rejected:` lines).
    pub rejected_by_firmware: u64,
    /// Ticks without a plan, and the longest run of them.
    pub ticks_without_plan: u64,
    pub longest_without_plan: u64,
}

/// The firmware under QEMU and this end of its link.
pub struct Firmware {
    qemu: Child,
    stream: BufReader<TcpStream>,
    rx: StreamDecoder,
    seq: u16,
    fault: Option<LinkFault>,
    rng: Rng,
    /// What QEMU printed (the firmware's semihosting output), collected by a thread.
    console: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
    can_log: Option<CanLog>,
    /// Simulated time of the frames being exchanged (s), for the CAN log.
    t: f64,
    pub stats: LinkSummary,
}

/// `--can-log FILE`: every envelope each end sent, as the CAN-FD frames it would be on a bus
/// ([`can::segments`]), in candump's log format (`(TIME) can0 IIIIIIII##0DATA`, simulated time), and beside
/// it (`FILE` with `.messages.jsonl`) this side's record of the messages: one JSON line each, its `kind`,
/// `seq` and fields — what `tools/tandem_can.py decode` must read back from the frames.
struct CanLog {
    frames: std::io::BufWriter<std::fs::File>,
    messages: std::io::BufWriter<std::fs::File>,
}

/// Where `--can-log FILE` puts its record of the messages.
pub fn messages_path(can_log: &Path) -> PathBuf {
    can_log.with_extension("messages.jsonl")
}

impl CanLog {
    fn create(path: &Path) -> Result<CanLog> {
        let file = |p: &Path| {
            std::fs::File::create(p)
                .map(std::io::BufWriter::new)
                .with_context(|| format!("creating {}", p.display()))
        };
        Ok(CanLog {
            frames: file(path)?,
            messages: file(&messages_path(path))?,
        })
    }

    /// Logs `envelope`, sent at time `t`.
    fn log(&mut self, t: f64, envelope: &[u8]) -> Result<()> {
        let segments = can::segments(envelope).map_err(|e| anyhow::anyhow!("segmenting: {e:?}"))?;
        for f in segments {
            let data: String = f.bytes().iter().map(|b| format!("{b:02X}")).collect();
            writeln!(self.frames, "({t:.6}) can0 {:08X}##0{data}", f.id)?;
        }
        let frame =
            decode(envelope).map_err(|e| anyhow::anyhow!("an envelope that does not decode: {e:?}"))?;
        let fields =
            message_json(&frame).map_err(|e| anyhow::anyhow!("a body that does not decode: {e:?}"))?;
        let mut line = serde_json::Map::new();
        line.insert("kind".into(), kind_name(frame.kind).into());
        line.insert("seq".into(), frame.seq.into());
        if let serde_json::Value::Object(fields) = fields {
            line.extend(fields);
        }
        writeln!(self.messages, "{}", serde_json::Value::Object(line))?;
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.frames.flush()?;
        self.messages.flush()?;
        Ok(())
    }
}

/// The name of a kind in the logs' JSON.
pub fn kind_name(kind: Kind) -> &'static str {
    match kind {
        Kind::Fault => "fault",
        Kind::Hello => "hello",
        Kind::State => "state",
        Kind::Commands => "commands",
        Kind::Plan => "plan",
        Kind::Setup => "setup",
    }
}

/// The message `frame` carries, as JSON.
fn message_json(frame: &Frame<'_>) -> std::result::Result<serde_json::Value, LinkError> {
    fn json<M: Message>(frame: &Frame<'_>) -> std::result::Result<serde_json::Value, LinkError> {
        serde_json::to_value(decode_message::<M>(frame)?).map_err(|_| LinkError::Body)
    }
    match frame.kind {
        Kind::Fault => json::<FaultReport>(frame),
        Kind::Hello => json::<Hello>(frame),
        Kind::State => json::<TeamState>(frame),
        Kind::Commands => json::<Commands>(frame),
        Kind::Plan => json::<Plan>(frame),
        Kind::Setup => json::<Setup>(frame),
    }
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

impl Firmware {
    /// Starts QEMU on `elf`, exchanges hellos (refusing a firmware of another link version, horizon or
    /// team size) and sends `setup`.
    pub fn start(
        elf: &Path,
        setup: &Setup,
        fault: Option<LinkFault>,
        seed: u64,
        can_log: Option<&Path>,
    ) -> Result<Firmware> {
        let listener = TcpListener::bind("127.0.0.1:0").context("binding a loopback port for QEMU's UART")?;
        let port = listener.local_addr()?.port();
        let mut qemu = Command::new(QEMU)
            .args(BOARD)
            .args(["-display", "none", "-monitor", "none"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .args(["-serial", &format!("tcp:127.0.0.1:{port}")])
            .arg("-kernel")
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {QEMU} (apt-get install qemu-system-arm)"))?;
        let console = Arc::new(Mutex::new(String::new()));
        let reader = Some(collect(&mut qemu, &console));
        let stream = accept(&listener, &mut qemu, &console)?;
        stream.set_read_timeout(Some(PATIENCE))?;
        stream.set_nodelay(true)?;
        let mut fw = Firmware {
            qemu,
            stream: BufReader::with_capacity(cobs::MAX_FRAMED, stream),
            rx: StreamDecoder::default(),
            seq: 0,
            fault,
            rng: Rng::new(seed ^ 0x4C49_4E4B),
            console,
            reader,
            can_log: can_log.map(CanLog::create).transpose()?,
            t: 0.0,
            stats: LinkSummary {
                fault: fault.map(|f| f.to_string()),
                ..LinkSummary::default()
            },
        };
        fw.send(&Hello::ours(), false)?;
        let theirs: Hello = match fw.receive(false)? {
            Ok(h) => h,
            Err(e) => bail!("the firmware's hello did not decode ({e:?}){}", fw.console_tail()),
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
        fw.send(setup, false)?;
        Ok(fw)
    }

    /// The plan for `state`, or `None` when the link lost it either way.
    pub fn plan(&mut self, state: &TeamState) -> Result<Option<Plan>> {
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
            Err(Refused::Lost) => None,
            Err(Refused::Link(e)) => {
                *self.stats.rejected_by_host.entry(format!("{e:?}")).or_default() += 1;
                None
            }
            Err(Refused::Fault(f)) => bail!(
                "the firmware reported {f:?}: it has no setup{}",
                self.console_tail()
            ),
        };
        self.stats.plans_received += u64::from(plan.is_some());
        Ok(plan)
    }

    /// Sends `msg`; with `faulty`, through the simulated fault. Whether it reached the firmware intact.
    fn send<M: Message>(&mut self, msg: &M, faulty: bool) -> Result<bool> {
        let mut env = vec![0u8; MAX_FRAME];
        let n = encode_message(self.seq, msg, &mut env).map_err(|e| anyhow::anyhow!("encoding: {e:?}"))?;
        self.seq = self.seq.wrapping_add(1);
        let mut stuffed = vec![0u8; cobs::MAX_FRAMED];
        let m = cobs::frame(&env[..n], &mut stuffed).map_err(|e| anyhow::anyhow!("framing: {e:?}"))?;
        if let Some(log) = &mut self.can_log {
            log.log(self.t, &env[..n])?;
        }
        let stuffed = &mut stuffed[..m];
        let intact = match self.strike(faulty) {
            Some(FaultKind::Drop) => {
                self.stats.dropped_to_firmware += 1;
                return Ok(false);
            }
            Some(FaultKind::Corrupt) => {
                self.stats.corrupted_to_firmware += 1;
                self.flip(stuffed);
                false
            }
            None => true,
        };
        let console = self.console_tail();
        self.stream
            .get_mut()
            .write_all(stuffed)
            .with_context(|| format!("writing to the firmware's UART{console}"))?;
        Ok(intact)
    }

    /// Reads the next frame and decodes it as `M`; with `faulty`, through the simulated fault.
    fn receive<M: Message>(&mut self, faulty: bool) -> Result<std::result::Result<M, Refused>> {
        let mut raw = Vec::with_capacity(cobs::MAX_FRAMED);
        let start = Instant::now();
        if let Err(e) = self.stream.read_until(0, &mut raw) {
            bail!(
                "no answer from the firmware after {:.1} s ({e}){}",
                start.elapsed().as_secs_f64(),
                self.console_tail()
            );
        }
        ensure!(
            raw.last() == Some(&0),
            "the firmware closed its UART{}",
            self.console_tail()
        );
        if let Some(log) = &mut self.can_log {
            // What the firmware sent, before the simulated link's fault.
            let mut env = vec![0u8; MAX_FRAME];
            let n = cobs::unstuff(&raw[..raw.len() - 1], &mut env)
                .map_err(|e| anyhow::anyhow!("the firmware sent a frame that does not unstuff: {e:?}"))?;
            log.log(self.t, &env[..n])?;
        }
        match self.strike(faulty) {
            Some(FaultKind::Drop) => {
                self.stats.dropped_from_firmware += 1;
                return Ok(Err(Refused::Lost));
            }
            Some(FaultKind::Corrupt) => {
                self.stats.corrupted_from_firmware += 1;
                let body = raw.len() - 1;
                self.flip(&mut raw[..body]);
            }
            None => {}
        }
        // A flipped bit can make a zero inside the frame: the decoder then sees two, both refused.
        let mut result = Err(Refused::Lost);
        for &b in &raw {
            let Some(frame) = self.rx.push(b) else {
                continue;
            };
            result = match frame {
                Ok(f) if f.kind == Kind::Fault => match decode_message::<FaultReport>(&f) {
                    Ok(r) => Err(Refused::Fault(r)),
                    Err(e) => Err(Refused::Link(e)),
                },
                Ok(f) => decode_message::<M>(&f).map_err(Refused::Link),
                Err(e) => Err(Refused::Link(e)),
            };
        }
        Ok(result)
    }

    /// Whether the simulated fault strikes this frame.
    fn strike(&mut self, faulty: bool) -> Option<FaultKind> {
        let fault = self.fault.filter(|_| faulty)?;
        (self.rng.uniform() < fault.probability).then_some(fault.kind)
    }

    /// Flips one bit of `bytes`, chosen by the link's random source.
    fn flip(&mut self, bytes: &mut [u8]) {
        if bytes.is_empty() {
            return;
        }
        let at = (self.rng.next_u64() % bytes.len() as u64) as usize;
        bytes[at] ^= 1 << (self.rng.next_u64() % 8);
    }

    /// The last lines QEMU printed, for an error message.
    fn console_tail(&self) -> String {
        let console = self.console.lock().map(|c| c.clone()).unwrap_or_default();
        let lines: Vec<&str> = console.lines().collect();
        let tail = lines[lines.len().saturating_sub(10)..].join("\n  ");
        if tail.is_empty() {
            String::new()
        } else {
            format!("; QEMU printed:\n  {tail}")
        }
    }

    /// Stops QEMU; the link's record with the firmware's own count of refused frames.
    pub fn finish(mut self) -> Result<LinkSummary> {
        if let Some(log) = &mut self.can_log {
            log.flush().context("writing the CAN log")?;
        }
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let console = self.console.lock().map(|c| c.clone()).unwrap_or_default();
        self.stats.rejected_by_firmware =
            console.lines().filter(|l| l.starts_with("# rejected:")).count() as u64;
        Ok(std::mem::take(&mut self.stats))
    }
}

impl Drop for Firmware {
    fn drop(&mut self) {
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
    }
}

/// Why a frame gave no message.
#[derive(Debug)]
enum Refused {
    /// The simulated link lost it.
    Lost,
    /// It failed a check.
    Link(LinkError),
    /// The firmware reported a fault instead of answering.
    Fault(FaultReport),
}

/// Copies QEMU's stdout and stderr into `console` until it exits.
fn collect(qemu: &mut Child, console: &Arc<Mutex<String>>) -> JoinHandle<()> {
    let pipes: Vec<Box<dyn Read + Send>> = [
        qemu.stdout.take().map(|p| Box::new(p) as Box<dyn Read + Send>),
        qemu.stderr.take().map(|p| Box::new(p) as Box<dyn Read + Send>),
    ]
    .into_iter()
    .flatten()
    .collect();
    let console = Arc::clone(console);
    std::thread::spawn(move || {
        let readers: Vec<_> = pipes
            .into_iter()
            .map(|p| {
                let console = Arc::clone(&console);
                std::thread::spawn(move || {
                    for line in BufReader::new(p).lines().map_while(|l| l.ok()) {
                        if let Ok(mut c) = console.lock() {
                            c.push_str(&line);
                            c.push('\n');
                        }
                    }
                })
            })
            .collect();
        for r in readers {
            let _ = r.join();
        }
    })
}

/// Waits for QEMU to connect its UART to `listener`.
fn accept(listener: &TcpListener, qemu: &mut Child, console: &Arc<Mutex<String>>) -> Result<TcpStream> {
    listener.set_nonblocking(true)?;
    let start = Instant::now();
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false)?;
                return Ok(stream);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e).context("accepting QEMU's UART connection"),
        }
        if let Some(status) = qemu.try_wait()? {
            std::thread::sleep(Duration::from_millis(100));
            let printed = console.lock().map(|c| c.clone()).unwrap_or_default();
            bail!("{QEMU} exited ({status}) before connecting its UART:\n{printed}");
        }
        ensure!(
            start.elapsed() < PATIENCE,
            "{QEMU} did not connect its UART within {} s",
            PATIENCE.as_secs()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}
