//! `--can-log FILE`: every envelope each end of the HIL link sent, as the CAN-FD frames it is (or would be)
//! on a bus ([`can::segments`]), in candump's log format (`(TIME) can0 IIIIIIII##0DATA`, simulated time),
//! and beside it (`FILE` with `.messages.jsonl`) this side's record of the messages: one JSON line each, its
//! `kind`, `seq` and fields — what `tools/tandem_can.py decode` must read back from the frames.

use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use tandem_core::wire::link::messages::{
    decode_message, Commands, FaultReport, Hello, Message, Plan, Setup, TeamState,
};
use tandem_core::wire::link::{can, encode, Frame, Kind, LinkError, MAX_FRAME};

pub struct CanLog {
    frames: BufWriter<File>,
    messages: BufWriter<File>,
}

/// Where `--can-log FILE` puts its record of the messages.
pub fn messages_path(can_log: &Path) -> PathBuf {
    can_log.with_extension("messages.jsonl")
}

impl CanLog {
    pub fn create(path: &Path) -> Result<CanLog> {
        let file = |p: &Path| {
            File::create(p)
                .map(BufWriter::new)
                .with_context(|| format!("creating {}", p.display()))
        };
        Ok(CanLog {
            frames: file(path)?,
            messages: file(&messages_path(path))?,
        })
    }

    /// Logs the envelope of `frame`, sent at time `t`.
    pub fn log(&mut self, t: f64, frame: &Frame<'_>) -> Result<()> {
        let mut envelope = [0u8; MAX_FRAME];
        let n = encode(frame.kind, frame.seq, frame.body, &mut envelope)
            .map_err(|e| anyhow::anyhow!("re-encoding an envelope: {e:?}"))?;
        let segments = can::segments(&envelope[..n]).map_err(|e| anyhow::anyhow!("segmenting: {e:?}"))?;
        for f in segments {
            let data: String = f.bytes().iter().map(|b| format!("{b:02X}")).collect();
            writeln!(self.frames, "({t:.6}) can0 {:08X}##0{data}", f.id)?;
        }
        let fields =
            message_json(frame).map_err(|e| anyhow::anyhow!("a body that does not decode: {e:?}"))?;
        let mut line = serde_json::Map::new();
        line.insert("kind".into(), kind_name(frame.kind).into());
        line.insert("seq".into(), frame.seq.into());
        if let serde_json::Value::Object(fields) = fields {
            line.extend(fields);
        }
        writeln!(self.messages, "{}", serde_json::Value::Object(line))?;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<()> {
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
