//! A minimal MCAP writer (<https://mcap.dev/spec>): the log format Foxglove opens. One file holds a header,
//! JSON-schema schemas, channels and time-stamped JSON messages, and a footer — unchunked and without a
//! summary section, which the format allows and readers index on opening. Enough for tandem's telemetry;
//! no compression.

use std::io::{self, Write};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Record opcodes used here.
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_DATA_END: u8 = 0x0F;

pub struct McapWriter<W: Write> {
    out: W,
    next_id: u16,
    sequence: u32,
}

/// A length-prefixed MCAP string.
fn string(buf: &mut Vec<u8>, s: &str) {
    buf.extend_from_slice(&(s.len() as u32).to_le_bytes());
    buf.extend_from_slice(s.as_bytes());
}

impl<W: Write> McapWriter<W> {
    /// Starts a file: magic and header (profile empty, as for JSON messages).
    pub fn new(out: W) -> io::Result<Self> {
        let mut w = McapWriter {
            out,
            next_id: 1,
            sequence: 0,
        };
        w.out.write_all(MAGIC)?;
        let mut header = Vec::new();
        string(&mut header, "");
        string(&mut header, concat!("tandem-sim ", env!("CARGO_PKG_VERSION")));
        w.record(OP_HEADER, &header)?;
        Ok(w)
    }

    fn record(&mut self, op: u8, content: &[u8]) -> io::Result<()> {
        self.out.write_all(&[op])?;
        self.out.write_all(&(content.len() as u64).to_le_bytes())?;
        self.out.write_all(content)
    }

    /// Adds a channel of JSON messages on `topic` described by the JSON Schema `schema` (named
    /// `schema_name`); returns its id for [`McapWriter::message`].
    pub fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> io::Result<u16> {
        let id = self.next_id;
        self.next_id += 1;
        let mut s = Vec::new();
        s.extend_from_slice(&id.to_le_bytes());
        string(&mut s, schema_name);
        string(&mut s, "jsonschema");
        s.extend_from_slice(&(schema.len() as u32).to_le_bytes());
        s.extend_from_slice(schema.as_bytes());
        self.record(OP_SCHEMA, &s)?;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        c.extend_from_slice(&id.to_le_bytes());
        string(&mut c, topic);
        string(&mut c, "json");
        // An empty metadata map.
        c.extend_from_slice(&0u32.to_le_bytes());
        self.record(OP_CHANNEL, &c)?;
        Ok(id)
    }

    /// Writes one message (`json`, UTF-8 JSON text) on `channel` at `time_ns` (log and publish time).
    pub fn message(&mut self, channel: u16, time_ns: u64, json: &[u8]) -> io::Result<()> {
        let mut m = Vec::with_capacity(22 + json.len());
        m.extend_from_slice(&channel.to_le_bytes());
        m.extend_from_slice(&self.sequence.to_le_bytes());
        m.extend_from_slice(&time_ns.to_le_bytes());
        m.extend_from_slice(&time_ns.to_le_bytes());
        m.extend_from_slice(json);
        self.sequence = self.sequence.wrapping_add(1);
        self.record(OP_MESSAGE, &m)
    }

    /// Ends the data section and the file (no summary; CRCs 0 = not computed).
    pub fn finish(mut self) -> io::Result<W> {
        self.record(OP_DATA_END, &0u32.to_le_bytes())?;
        let mut footer = Vec::new();
        footer.extend_from_slice(&0u64.to_le_bytes());
        footer.extend_from_slice(&0u64.to_le_bytes());
        footer.extend_from_slice(&0u32.to_le_bytes());
        self.record(OP_FOOTER, &footer)?;
        self.out.write_all(MAGIC)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte layout of the records, read back by hand: magic, header, schema, channel, message, data
    /// end, footer, magic.
    #[test]
    fn records_are_laid_out_as_the_spec_says() {
        let mut w = McapWriter::new(Vec::new()).unwrap();
        let ch = w.channel("/t", "s", "{}").unwrap();
        w.message(ch, 42, b"{\"a\":1}").unwrap();
        let bytes = w.finish().unwrap();
        assert_eq!(&bytes[..8], MAGIC);
        assert_eq!(&bytes[bytes.len() - 8..], MAGIC);
        let mut at = 8;
        let mut ops = Vec::new();
        while at < bytes.len() - 8 {
            let op = bytes[at];
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            if op == OP_MESSAGE {
                let c = &bytes[at + 9..at + 9 + len];
                assert_eq!(u16::from_le_bytes([c[0], c[1]]), ch);
                assert_eq!(u64::from_le_bytes(c[6..14].try_into().unwrap()), 42);
                assert_eq!(&c[22..], b"{\"a\":1}");
            }
            ops.push(op);
            at += 9 + len;
        }
        assert_eq!(at, bytes.len() - 8);
        assert_eq!(
            ops,
            [
                OP_HEADER,
                OP_SCHEMA,
                OP_CHANNEL,
                OP_MESSAGE,
                OP_DATA_END,
                OP_FOOTER
            ]
        );
    }
}
