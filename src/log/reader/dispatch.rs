//! Consumer: records → visitor calls, and the parsing of MCAP record
//! bodies.

use std::collections::{BTreeMap, HashMap};

use mcap::records::op;

use super::chunks::{OPCODE_LEN_SIZE, RecordSink};
use super::visitor::*;

pub(super) struct Dispatcher<'v, V: LogVisitor> {
    pub(super) visitor: &'v mut V,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelInfo>,
    /// A record of a batch was not handed over because the visitor was
    /// done.
    pub(super) undelivered: bool,
}

impl<'v, V: LogVisitor> Dispatcher<'v, V> {
    pub(super) fn new(visitor: &'v mut V) -> Self {
        Self {
            visitor,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            undelivered: false,
        }
    }

    /// The records of a batch written by [`Batcher`].
    pub(super) fn batch(&mut self, mut b: &[u8]) {
        while b.len() >= OPCODE_LEN_SIZE {
            if self.visitor.done() {
                self.undelivered = true;
                return;
            }
            let opcode = b[0];
            let mut len = [0u8; 8];
            len.copy_from_slice(&b[1..OPCODE_LEN_SIZE]);
            let len = u64::from_le_bytes(len) as usize;
            let Some(data) = b.get(OPCODE_LEN_SIZE..OPCODE_LEN_SIZE.saturating_add(len)) else {
                return;
            };
            self.dispatch(opcode, data);
            b = &b[OPCODE_LEN_SIZE + len..];
        }
    }

    fn dispatch(&mut self, opcode: u8, data: &[u8]) {
        let mut c = Bytes(data);
        match opcode {
            op::MESSAGE => {
                if let Some(m) = parse_message(data) {
                    self.visitor.message(&m);
                }
            }
            op::HEADER => {
                if let (Some(profile), Some(library)) = (c.str(), c.str()) {
                    self.visitor.header(profile, library);
                }
            }
            op::SCHEMA => {
                let parsed = (|| {
                    let id = c.u16()?;
                    let name = c.str()?.to_string();
                    let encoding = c.str()?.to_string();
                    Some((id, name, encoding))
                })();
                if let Some((id, name, encoding)) = parsed {
                    self.schemas.insert(id, (name, encoding));
                }
            }
            op::CHANNEL => {
                let parsed = (|| {
                    let id = c.u16()?;
                    let schema_id = c.u16()?;
                    let topic = c.str()?.to_string();
                    let message_encoding = c.str()?.to_string();
                    Some((id, schema_id, topic, message_encoding))
                })();
                if let Some((id, schema_id, topic, message_encoding)) = parsed {
                    if self.channels.contains_key(&id) {
                        return;
                    }
                    let (schema_name, schema_encoding) =
                        self.schemas.get(&schema_id).cloned().unwrap_or_default();
                    let ch = ChannelInfo {
                        id,
                        topic,
                        message_encoding,
                        schema_name,
                        schema_encoding,
                    };
                    self.visitor.channel(&ch);
                    self.channels.insert(id, ch);
                }
            }
            op::METADATA => {
                if let Some((name, map)) = parse_metadata(data) {
                    self.visitor.metadata(name, &map);
                }
            }
            op::ATTACHMENT => {
                let parsed = (|| {
                    let _log_time = c.u64()?;
                    let _create_time = c.u64()?;
                    let name = c.str()?;
                    let media = c.str()?;
                    let len = usize::try_from(c.u64()?).ok()?;
                    let bytes = c.take(len)?;
                    Some((name, media, bytes))
                })();
                if let Some((name, media, bytes)) = parsed {
                    self.visitor.attachment(name, media, bytes);
                }
            }
            _ => {}
        }
    }
}

impl<V: LogVisitor> RecordSink for Dispatcher<'_, V> {
    fn record(&mut self, opcode: u8, data: &[u8]) {
        self.dispatch(opcode, data);
    }
    fn progress(&mut self, bytes: u64) {
        self.visitor.progress(bytes);
    }
    fn stop(&self) -> bool {
        self.visitor.done()
    }
}

/// Parses an MCAP message record body.
pub(super) fn parse_message(data: &[u8]) -> Option<MessageRef<'_>> {
    let mut c = Bytes(data);
    Some(MessageRef {
        channel_id: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
        data: c.0,
    })
}

pub(super) fn parse_metadata(data: &[u8]) -> Option<(&str, BTreeMap<String, String>)> {
    let mut c = Bytes(data);
    let name = c.str()?;
    let len = c.u32()? as usize;
    let mut m = Bytes(c.take(len)?);
    let mut map = BTreeMap::new();
    while !m.0.is_empty() {
        let k = m.str()?;
        let v = m.str()?;
        map.insert(k.to_string(), v.to_string());
    }
    Some((name, map))
}

/// Little-endian MCAP record fields.
pub(super) struct Bytes<'a>(&'a [u8]);

impl<'a> Bytes<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if n > self.0.len() {
            return None;
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Some(a)
    }
    fn array<const N: usize>(&mut self) -> Option<[u8; N]> {
        self.take(N)?.try_into().ok()
    }
    fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.array()?))
    }
    fn str(&mut self) -> Option<&'a str> {
        let n = self.u32()? as usize;
        std::str::from_utf8(self.take(n)?).ok()
    }
}
