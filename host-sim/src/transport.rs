//! What carries the HIL link's envelopes between the host and the board: a byte stream (the UART, one
//! COBS frame an envelope, [`cobs`]) or a CAN-FD bus (an envelope's frames of [`can::segments`], put back
//! together by [`can::Reassembler`]). [`crate::firmware`] runs the link once over either; a transport's
//! units — a COBS frame, a CAN-FD frame — are what the simulated faults strike.

use crate::socketcan::CanBus;
use anyhow::{bail, Result};
use std::io::{BufRead, BufReader, ErrorKind, Write};
use std::net::TcpStream;
use std::time::Duration;
use tandem_core::wire::link::can::{self, CanFrame, Identifier, Reassembler};
use tandem_core::wire::link::cobs::{self, StreamDecoder};
use tandem_core::wire::link::{Frame, LinkError};

/// A medium for the link's envelopes.
pub trait Transport {
    /// What the medium carries one at a time.
    type Unit: Clone;
    /// The receiving end's reassembly of units into envelopes.
    type Receiver: Default;

    /// The units of `envelope`, in the order to send them.
    fn units(envelope: &[u8]) -> Result<Vec<Self::Unit>, LinkError>;
    /// The bytes of `unit` a corruption flips a bit of.
    fn payload(unit: &mut Self::Unit) -> &mut [u8];
    /// Whether `unit` is the last of its envelope: the sender sends nothing more until answered.
    fn ends_envelope(unit: &Self::Unit) -> bool;
    /// Feeds `unit` to `rx`; `each` gets every envelope it completes, or why one was rejected.
    fn join(rx: &mut Self::Receiver, unit: &Self::Unit, each: impl FnMut(Result<Frame<'_>, LinkError>));
    /// The medium's name in messages.
    fn name(&self) -> &str;
    fn write(&mut self, unit: &Self::Unit) -> Result<()>;
    /// The next unit, `None` if none came within `patience`.
    fn read(&mut self, patience: Duration) -> Result<Option<Self::Unit>>;
}

/// A byte stream (QEMU's UART0 as a TCP socket): one COBS frame, its zero delimiter included, a unit.
pub struct Uart(BufReader<TcpStream>);

impl Uart {
    pub fn new(stream: TcpStream) -> Result<Uart> {
        stream.set_nodelay(true)?;
        Ok(Uart(BufReader::with_capacity(cobs::MAX_FRAMED, stream)))
    }
}

impl Transport for Uart {
    type Unit = Vec<u8>;
    type Receiver = Box<StreamDecoder>;

    fn units(envelope: &[u8]) -> Result<Vec<Vec<u8>>, LinkError> {
        let mut stuffed = vec![0u8; cobs::max_framed(envelope.len())];
        let n = cobs::frame(envelope, &mut stuffed)?;
        stuffed.truncate(n);
        Ok(vec![stuffed])
    }

    /// All but the delimiter: a flipped delimiter would join two frames into one, a corruption of both.
    fn payload(unit: &mut Vec<u8>) -> &mut [u8] {
        let body = unit.len().saturating_sub(1);
        &mut unit[..body]
    }

    fn ends_envelope(_: &Vec<u8>) -> bool {
        true
    }

    /// A flipped bit can make a zero inside the frame: the decoder then sees two, both refused.
    fn join(rx: &mut Box<StreamDecoder>, unit: &Vec<u8>, mut each: impl FnMut(Result<Frame<'_>, LinkError>)) {
        for &b in unit {
            if let Some(frame) = rx.push(b) {
                each(frame);
            }
        }
    }

    fn name(&self) -> &str {
        "the firmware's UART"
    }

    fn write(&mut self, unit: &Vec<u8>) -> Result<()> {
        Ok(self.0.get_mut().write_all(unit)?)
    }

    fn read(&mut self, patience: Duration) -> Result<Option<Vec<u8>>> {
        self.0
            .get_ref()
            .set_read_timeout(Some(patience.max(Duration::from_millis(1))))?;
        let mut raw = Vec::with_capacity(cobs::MAX_FRAMED);
        match self.0.read_until(0, &mut raw) {
            Ok(_) if raw.last() == Some(&0) => Ok(Some(raw)),
            Ok(_) => bail!("the firmware closed its UART"),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(None),
            Err(e) => Err(e.into()),
        }
    }
}

/// A CAN-FD bus: one frame a unit.
impl Transport for CanBus {
    type Unit = CanFrame;
    type Receiver = Box<Reassembler>;

    fn units(envelope: &[u8]) -> Result<Vec<CanFrame>, LinkError> {
        Ok(can::segments(envelope)?.collect())
    }

    fn payload(unit: &mut CanFrame) -> &mut [u8] {
        let len = usize::from(unit.len).min(can::DATA);
        &mut unit.data[..len]
    }

    fn ends_envelope(unit: &CanFrame) -> bool {
        Identifier::parse(unit.id).is_ok_and(|id| id.index + 1 == id.count)
    }

    fn join(rx: &mut Box<Reassembler>, unit: &CanFrame, mut each: impl FnMut(Result<Frame<'_>, LinkError>)) {
        match rx.push(unit.id, unit.bytes()) {
            Ok(Some(frame)) => each(Ok(frame)),
            Ok(None) => {}
            Err(e) => each(Err(e)),
        }
    }

    fn name(&self) -> &str {
        CanBus::name(self)
    }

    fn write(&mut self, unit: &CanFrame) -> Result<()> {
        CanBus::write(self, unit)
    }

    fn read(&mut self, patience: Duration) -> Result<Option<CanFrame>> {
        CanBus::read(self, patience)
    }
}
