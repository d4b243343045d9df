//! Streaming reader of torqueloop MCAP logs, and fast views of their CDR
//! messages.
//!
//! * [`read_file`] / [`read_stream`] / [`read_bytes`] walk a log from start
//!   to end with `mcap`'s sans-io [`LinearReader`] and hand every schema,
//!   channel, message, metadata and attachment record to a [`LogVisitor`].
//!   Memory is bounded by the largest chunk (the recorder closes chunks at
//!   4 MiB or 100 ms), never by the file.
//! * A file without a summary (a killed recorder) or cut in the middle of a
//!   chunk is not an error: reading stops after the last complete chunk and
//!   [`ReadReport::note`] says why ("truncated after N messages: …").
//!   Only whole chunks are ever handed on: the outer reader yields a chunk
//!   once all its bytes are in, an inner reader decompresses it (and, by
//!   default, checks its CRC before yielding any of its records).
//! * A file that does not start with the MCAP magic is
//!   [`ReadError::NotMcap`].
//! * [`read_file`] with [`ReadOptions::threaded`] reads and decompresses on
//!   a second thread while the visitor runs on the caller's.
//!
//! The CDR views ([`decode_joint_state`], [`decode_pose`],
//! [`decode_plant_timing`], [`decode_controller_timing`],
//! [`decode_controller_status`]) decode the fixed ROS 2 layouts of
//! [`crate::log::ros`] into reused buffers without allocating; they accept
//! both CDR byte orders like the `cdr` crate and agree with
//! [`crate::log::ros::decode`] on every message the writer produces.
//!
//! Nothing here panics on any input ([`fuzz_one`] is the entry point for
//! fuzzing): every length is checked, every error is a value.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufReader, Read};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use mcap::McapError;
use mcap::records::op;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::ros::{Contact, ControllerStatus, ControllerTiming, Event, Histogram, PlantTiming};

/// Reading a log failed before anything useful could be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Not an MCAP file (bad or missing magic).
    #[error("not an MCAP file: {0}")]
    NotMcap(String),
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// A channel of the log with its schema.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Empty if the channel has no (known) schema.
    pub schema_name: String,
    pub schema_encoding: String,
}

/// One message record, borrowed from the reader's buffer.
#[derive(Clone, Copy, Debug)]
pub struct MessageRef<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    /// Plant time [ns] in torqueloop logs.
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// What a caller does with the records of a log. Every method but
/// [`message`](Self::message) has an empty default.
pub trait LogVisitor {
    /// The header record (profile, writing library).
    fn header(&mut self, _profile: &str, _library: &str) {}
    /// A channel record (each channel once, before its messages).
    fn channel(&mut self, _channel: &ChannelInfo) {}
    /// A message record.
    fn message(&mut self, msg: &MessageRef<'_>);
    /// A metadata record.
    fn metadata(&mut self, _name: &str, _entries: &BTreeMap<String, String>) {}
    /// An attachment record.
    fn attachment(&mut self, _name: &str, _media_type: &str, _data: &[u8]) {}
    /// Bytes of the file read so far (called about once per chunk).
    fn progress(&mut self, _bytes: u64) {}
    /// Return true to stop reading early (checked about once per chunk).
    fn done(&self) -> bool {
        false
    }
}

/// How to read.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Largest record or (de)compressed chunk accepted [bytes]; larger
    /// ones end the read with a note. Bounds the memory a damaged or hostile
    /// file can make the reader allocate.
    pub record_length_limit: usize,
    /// Check each chunk's CRC before any of its records is handed on (so a
    /// damaged chunk contributes nothing).
    pub validate_chunk_crcs: bool,
    /// [`read_file`]: read and decompress on a second thread.
    pub threaded: bool,
    /// Threaded: records handed over per batch [bytes].
    pub batch_bytes: usize,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            record_length_limit: 64 << 20,
            validate_chunk_crcs: true,
            threaded: true,
            batch_bytes: 1 << 20,
        }
    }
}

/// How a read ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Bytes read from the source.
    pub bytes: u64,
    /// Message records handed to the visitor.
    pub messages: u64,
    /// Chunks read completely.
    pub chunks: u64,
    /// The data section ended with its Data End record (the recorder
    /// finished the file; a summary follows it).
    pub finalized: bool,
    /// The visitor was done while records were left: read but not handed
    /// over, or not read at all.
    pub stopped_early: bool,
    /// Why reading ended before the Data End record, if it did:
    /// "truncated after N messages: …".
    pub note: Option<String>,
}

/// Reads the log at `path` (see the module docs).
pub fn read_file<V: LogVisitor>(
    path: &Path,
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    // only a regular file: a FIFO would block the reader forever
    let file = crate::model::open_regular(path).map_err(|source| ReadError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let input = BufReader::with_capacity(1 << 20, file);
    let r = if opts.threaded {
        read_threaded(input, visitor, opts)
    } else {
        read_stream(input, visitor, opts)
    };
    r.map_err(|e| match e {
        ReadError::Io { source, .. } => ReadError::Io {
            path: path.display().to_string(),
            source,
        },
        e => e,
    })
}

/// Reads a log from `bytes` on the calling thread.
pub fn read_bytes<V: LogVisitor>(
    bytes: &[u8],
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    read_stream(bytes, visitor, opts)
}

/// Reads a log from any byte source on the calling thread.
pub fn read_stream<R: Read, V: LogVisitor>(
    input: R,
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    let mut sink = Dispatcher::new(visitor);
    let mut report = produce(input, &mut sink, opts)?;
    report.stopped_early = sink.visitor.done() && report.note.is_none() && !report.finalized;
    Ok(report)
}

/// Everything the fuzzer exercises on one input: the reader and the CDR
/// views of every torqueloop topic. Returns the number of messages read.
/// Never panics.
pub fn fuzz_one(bytes: &[u8]) -> u64 {
    struct All {
        topics: HashMap<u16, String>,
        js: JointStateBuf,
        n: u64,
    }
    impl LogVisitor for All {
        fn channel(&mut self, c: &ChannelInfo) {
            self.topics.insert(c.id, c.topic.clone());
        }
        fn message(&mut self, m: &MessageRef<'_>) {
            self.n += 1;
            let _ = decode_joint_state(m.data, &mut self.js, true);
            let _ = decode_pose(m.data);
            let _ = decode_plant_timing(m.data);
            let _ = decode_controller_timing(m.data);
            let _ = decode_controller_status(m.data);
            let _ = decode_event(m.data);
            if let Ok(h) = decode_histogram(m.data)
                && hdr_v2_is_safe(&h.hdr_v2)
            {
                let _ = crate::rt::hist::decode_v2(&h.hdr_v2);
            }
        }
    }
    let mut v = All {
        topics: HashMap::new(),
        js: JointStateBuf::default(),
        n: 0,
    };
    let opts = ReadOptions {
        record_length_limit: 1 << 20,
        ..ReadOptions::default()
    };
    let _ = read_bytes(bytes, &mut v, &opts);
    v.n
}

// ---------------------------------------------------------------------------
// Producer: bytes → complete records (chunks decompressed).

/// Receives the records of the file in order (chunk contents inline).
trait RecordSink {
    fn record(&mut self, opcode: u8, data: &[u8]);
    fn progress(&mut self, bytes: u64);
    fn stop(&self) -> bool;
}

const OPCODE_LEN_SIZE: usize = 9;
const MAGIC_LEN: u64 = 8;

fn eof_note(messages: u64, what: String) -> Option<String> {
    Some(format!("truncated after {messages} messages: {what}"))
}

fn produce<R: Read, S: RecordSink>(
    mut input: R,
    sink: &mut S,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    let limit = opts.record_length_limit.max(1024);
    let mut outer = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    );
    let mut inner = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(opts.validate_chunk_crcs)
            .with_validate_chunk_crcs(opts.validate_chunk_crcs)
            .with_record_length_limit(limit),
    );
    let mut report = ReadReport::default();
    // Bytes of complete records (and the magic) consumed.
    let mut consumed: u64 = 0;
    let mut last_progress = 0u64;
    loop {
        let event = match outer.next_event() {
            None => {
                // Clean end of input without a Data End record.
                if !report.finalized {
                    report.note = eof_note(
                        report.messages,
                        format!(
                            "the file ends after {consumed} bytes without its summary (the recording did not finish)"
                        ),
                    );
                }
                break;
            }
            Some(Ok(ev)) => ev,
            Some(Err(e)) => {
                let bad_start = matches!(e, McapError::BadMagic) || report.bytes < MAGIC_LEN;
                if consumed == 0 && bad_start {
                    let why = match e {
                        McapError::BadMagic => "it does not start with the MCAP magic".to_string(),
                        McapError::UnexpectedEof => {
                            format!("only {} bytes, shorter than the MCAP magic", report.bytes)
                        }
                        e => e.to_string(),
                    };
                    return Err(ReadError::NotMcap(why));
                }
                let consumed = consumed.max(MAGIC_LEN);
                let what = match e {
                    McapError::UnexpectedEof if report.bytes > consumed => format!(
                        "the file is cut {} bytes into a record at byte {consumed} (no summary; the partial chunk is ignored)",
                        report.bytes - consumed
                    ),
                    McapError::UnexpectedEof => format!(
                        "the file ends after {consumed} bytes without its summary (the recording did not finish)"
                    ),
                    e => format!("damaged record at byte {consumed}: {e}"),
                };
                report.note = eof_note(report.messages, what);
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                if sink.stop() {
                    break;
                }
                let want = need.clamp(64 << 10, 1 << 20);
                let buf = outer.insert(want);
                let n = loop {
                    match input.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(source) => {
                            return Err(ReadError::Io {
                                path: String::new(),
                                source,
                            });
                        }
                    }
                };
                outer.notify_read(n);
                report.bytes += n as u64;
                if report.bytes - last_progress >= 1 << 20 || n == 0 {
                    last_progress = report.bytes;
                    sink.progress(report.bytes);
                }
            }
            LinearReadEvent::Record { opcode, data } => {
                if consumed == 0 {
                    consumed = MAGIC_LEN;
                }
                let record_len = (OPCODE_LEN_SIZE + data.len()) as u64;
                match opcode {
                    op::CHUNK => {
                        if let Err(what) = inner_chunk(&mut inner, data, sink, &mut report.messages)
                        {
                            report.note = eof_note(
                                report.messages,
                                format!("damaged chunk at byte {consumed}: {what}"),
                            );
                            break;
                        }
                        report.chunks += 1;
                    }
                    op::DATA_END => {
                        report.finalized = true;
                        break;
                    }
                    op::MESSAGE => {
                        report.messages += 1;
                        sink.record(opcode, data);
                    }
                    _ => sink.record(opcode, data),
                }
                consumed += record_len;
                if sink.stop() {
                    break;
                }
            }
        }
    }
    sink.progress(report.bytes);
    Ok(report)
}

/// Decompresses one complete chunk record through `inner` and hands its
/// records to `sink`. Err: the chunk is damaged (nothing after it is read).
fn inner_chunk<S: RecordSink>(
    inner: &mut LinearReader,
    body: &[u8],
    sink: &mut S,
    messages: &mut u64,
) -> Result<(), String> {
    let uncompressed = chunk_uncompressed_size(body).ok_or("short chunk header")?;
    check_uncompressed_framing(body)?;
    let total = OPCODE_LEN_SIZE + body.len();
    let buf = inner.insert(total);
    buf[0] = op::CHUNK;
    buf[1..OPCODE_LEN_SIZE].copy_from_slice(&(body.len() as u64).to_le_bytes());
    buf[OPCODE_LEN_SIZE..].copy_from_slice(body);
    inner.notify_read(total);
    let mut produced: u64 = 0;
    loop {
        match inner.next_event() {
            None | Some(Ok(LinearReadEvent::ReadRequest(_))) => break,
            Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                produced += (OPCODE_LEN_SIZE + data.len()) as u64;
                if opcode == op::MESSAGE {
                    *messages += 1;
                }
                sink.record(opcode, data);
            }
            Some(Err(e)) => return Err(e.to_string()),
        }
    }
    if produced != uncompressed {
        return Err(format!(
            "its records hold {produced} of the {uncompressed} bytes its header declares"
        ));
    }
    Ok(())
}

/// For a chunk stored without compression: its records must tile its
/// records field exactly. mcap 0.26's linear reader subtracts a record's
/// length from the bytes left without checking, so a record that overruns
/// the chunk underflows (a panic in builds with overflow checks, garbage
/// reads without; found by fuzzing, `tests/data/fuzz/mcap_reader/`).
/// Compressed chunks are checked by the decompressor and the reader.
fn check_uncompressed_framing(body: &[u8]) -> Result<(), String> {
    let u32_at = |at: usize| -> Option<u32> {
        Some(u32::from_le_bytes(
            body.get(at..at.checked_add(4)?)?.try_into().ok()?,
        ))
    };
    let u64_at = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            body.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    // start time, end time, uncompressed size (8 each), crc (4), then the
    // compression name (u32 length + bytes) and the records (u64 length +
    // bytes).
    let name_len = u32_at(28).ok_or("short chunk header")? as usize;
    let records_at = 32usize
        .checked_add(name_len)
        .ok_or("bad compression name")?;
    if body.get(32..records_at).ok_or("short chunk header")? != b"" {
        return Ok(());
    }
    let declared = u64_at(records_at).ok_or("short chunk header")?;
    let mut rest = body
        .get(records_at + 8..)
        .filter(|r| declared <= r.len() as u64)
        .map(|r| &r[..declared as usize])
        .ok_or_else(|| format!("its records field of {declared} bytes overruns the chunk"))?;
    while !rest.is_empty() {
        let len = rest
            .get(1..OPCODE_LEN_SIZE)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
            .ok_or("a record header is cut short")?;
        if len > (rest.len() - OPCODE_LEN_SIZE) as u64 {
            return Err(format!("a record of {len} bytes overruns the chunk"));
        }
        rest = &rest[OPCODE_LEN_SIZE + len as usize..];
    }
    Ok(())
}

/// `uncompressed_size` of a chunk record body.
fn chunk_uncompressed_size(body: &[u8]) -> Option<u64> {
    let b = body.get(16..24)?;
    Some(u64::from_le_bytes(b.try_into().ok()?))
}

// ---------------------------------------------------------------------------
// Threaded mode: the producer runs on a scoped thread, batches of records
// travel over a bounded channel and their buffers come back for reuse.

const BATCHES_IN_FLIGHT: usize = 4;

struct Batch {
    data: Vec<u8>,
    bytes_read: u64,
}

struct Batcher {
    tx: mpsc::SyncSender<Batch>,
    free: mpsc::Receiver<Vec<u8>>,
    cur: Vec<u8>,
    bytes_read: u64,
    batch_bytes: usize,
    stop: Arc<AtomicBool>,
}

impl Batcher {
    fn send(&mut self) {
        if self.cur.is_empty() {
            return;
        }
        let mut next = self
            .free
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(self.batch_bytes + 4096));
        next.clear();
        let data = std::mem::replace(&mut self.cur, next);
        if self
            .tx
            .send(Batch {
                data,
                bytes_read: self.bytes_read,
            })
            .is_err()
        {
            self.stop.store(true, Ordering::Relaxed);
        }
    }
}

impl RecordSink for Batcher {
    fn record(&mut self, opcode: u8, data: &[u8]) {
        self.cur.push(opcode);
        self.cur
            .extend_from_slice(&(data.len() as u64).to_le_bytes());
        self.cur.extend_from_slice(data);
        if self.cur.len() >= self.batch_bytes {
            self.send();
        }
    }
    fn progress(&mut self, bytes: u64) {
        self.bytes_read = bytes;
    }
    fn stop(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

fn read_threaded<R: Read + Send, V: LogVisitor>(
    input: R,
    visitor: &mut V,
    opts: &ReadOptions,
) -> Result<ReadReport, ReadError> {
    let (tx, rx) = mpsc::sync_channel::<Batch>(BATCHES_IN_FLIGHT);
    let (free_tx, free_rx) = mpsc::channel::<Vec<u8>>();
    let stop = Arc::new(AtomicBool::new(false));
    let mut dispatcher = Dispatcher::new(visitor);
    let mut sent_after_stop = false;
    let result = std::thread::scope(|s| {
        let stop2 = Arc::clone(&stop);
        let producer = s.spawn(move || {
            let mut b = Batcher {
                tx,
                free: free_rx,
                cur: Vec::with_capacity(opts.batch_bytes.max(1) + 4096),
                bytes_read: 0,
                batch_bytes: opts.batch_bytes.max(1),
                stop: stop2,
            };
            let r = produce(input, &mut b, opts);
            b.send();
            r
        });
        for batch in rx.iter() {
            dispatcher.batch(&batch.data);
            dispatcher.visitor.progress(batch.bytes_read);
            let _ = free_tx.send(batch.data);
            if dispatcher.visitor.done() {
                stop.store(true, Ordering::Relaxed);
                // The producer stops at its next record and sends what it
                // has; that was read but not delivered.
                sent_after_stop = rx.iter().next().is_some();
                break;
            }
        }
        drop(rx);
        producer.join()
    });
    let mut report = match result {
        Ok(r) => r?,
        Err(_) => {
            return Err(ReadError::Io {
                path: String::new(),
                source: std::io::Error::other("the reader thread panicked"),
            });
        }
    };
    // Stopped early: the visitor was done while records were left, either
    // read and not delivered or not read at all (the producer stopped before
    // the end of the data without a truncation note).
    report.stopped_early = dispatcher.visitor.done()
        && (dispatcher.undelivered
            || sent_after_stop
            || (report.note.is_none() && !report.finalized));
    Ok(report)
}

// ---------------------------------------------------------------------------
// Consumer: records → visitor calls.

struct Dispatcher<'v, V: LogVisitor> {
    visitor: &'v mut V,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelInfo>,
    /// A record of a batch was not handed over because the visitor was
    /// done.
    undelivered: bool,
}

impl<'v, V: LogVisitor> Dispatcher<'v, V> {
    fn new(visitor: &'v mut V) -> Self {
        Self {
            visitor,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            undelivered: false,
        }
    }

    /// The records of a batch written by [`Batcher`].
    fn batch(&mut self, mut b: &[u8]) {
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
fn parse_message(data: &[u8]) -> Option<MessageRef<'_>> {
    let mut c = Bytes(data);
    Some(MessageRef {
        channel_id: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
        data: c.0,
    })
}

fn parse_metadata(data: &[u8]) -> Option<(&str, BTreeMap<String, String>)> {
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
struct Bytes<'a>(&'a [u8]);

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

// ---------------------------------------------------------------------------
// CDR views of the fixed layouts.

/// A CDR message did not have the expected layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrViewError(&'static str);

/// XCDR1 plain CDR cursor: alignment relative to the end of the 4-byte
/// encapsulation header, either byte order.
struct Cdr<'a> {
    b: &'a [u8],
    pos: usize,
    le: bool,
}

const SHORT: CdrViewError = CdrViewError("message too short");

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, CdrViewError> {
        let (head, b) = data.split_at_checked(4).ok_or(SHORT)?;
        let le = match (head[0], head[1]) {
            (0, 0) => false,
            (0, 1) => true,
            _ => return Err(CdrViewError("not plain CDR (encapsulation header)")),
        };
        Ok(Self { b, pos: 0, le })
    }

    #[inline]
    fn align(&mut self, n: usize) {
        self.pos = (self.pos + (n - 1)) & !(n - 1);
    }

    #[inline]
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], CdrViewError> {
        self.align(N);
        let end = self.pos.checked_add(N).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    #[inline]
    fn u32(&mut self) -> Result<u32, CdrViewError> {
        let a = self.bytes::<4>()?;
        Ok(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    #[inline]
    fn u64(&mut self) -> Result<u64, CdrViewError> {
        let a = self.bytes::<8>()?;
        Ok(if self.le {
            u64::from_le_bytes(a)
        } else {
            u64::from_be_bytes(a)
        })
    }

    #[inline]
    fn f64(&mut self) -> Result<f64, CdrViewError> {
        Ok(f64::from_bits(self.u64()?))
    }

    #[inline]
    fn bool(&mut self) -> Result<bool, CdrViewError> {
        let [v] = self.bytes::<1>()?;
        match v {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(CdrViewError("bool is neither 0 nor 1")),
        }
    }

    /// A string (length with the NUL), returned without the NUL.
    fn str(&mut self) -> Result<&'a [u8], CdrViewError> {
        let n = self.u32()? as usize;
        let end = self.pos.checked_add(n).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        Ok(s.strip_suffix(&[0]).unwrap_or(s))
    }

    /// A `string[]`: read past, or into `out` (cleared first) when given.
    fn str_seq(&mut self, mut out: Option<&mut Vec<String>>) -> Result<(), CdrViewError> {
        let n = self.u32()? as usize;
        if let Some(o) = out.as_deref_mut() {
            o.clear();
        }
        for _ in 0..n {
            let s = self.str()?;
            if let Some(o) = out.as_deref_mut() {
                o.push(String::from_utf8_lossy(s).into_owned());
            }
        }
        Ok(())
    }

    /// A `float64[]` into `out` (cleared first; keeps its allocation).
    fn f64_seq(&mut self, out: &mut Vec<f64>) -> Result<(), CdrViewError> {
        let n = self.u32()? as usize;
        out.clear();
        if n == 0 {
            return Ok(());
        }
        self.align(8);
        let len = n.checked_mul(8).ok_or(SHORT)?;
        let end = self.pos.checked_add(len).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        out.reserve(n);
        let le = self.le;
        out.extend(s.chunks_exact(8).map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            f64::from_bits(if le {
                u64::from_le_bytes(a)
            } else {
                u64::from_be_bytes(a)
            })
        }));
        Ok(())
    }

    fn string(&mut self) -> Result<String, CdrViewError> {
        Ok(String::from_utf8_lossy(self.str()?).into_owned())
    }

    /// A `uint8[]` (allocates only the bytes present).
    fn u8_seq(&mut self) -> Result<Vec<u8>, CdrViewError> {
        let n = self.u32()? as usize;
        let end = self.pos.checked_add(n).ok_or(SHORT)?;
        let s = self.b.get(self.pos..end).ok_or(SHORT)?;
        self.pos = end;
        Ok(s.to_vec())
    }

    fn stamp_ns(&mut self) -> Result<u64, CdrViewError> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        Ok(sec.max(0) as u64 * 1_000_000_000 + nanosec as u64)
    }
}

/// The parts of a `sensor_msgs/msg/JointState` the analysis uses, in
/// reused buffers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointStateBuf {
    pub stamp_ns: u64,
    /// Filled only when asked for (names are the same in every message).
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// Decodes a `JointState` into `out`; `names`: also decode the joint
/// names (allocates), else skip them.
pub fn decode_joint_state(
    data: &[u8],
    out: &mut JointStateBuf,
    names: bool,
) -> Result<(), CdrViewError> {
    let mut c = Cdr::new(data)?;
    out.stamp_ns = c.stamp_ns()?;
    c.str()?; // frame_id
    c.str_seq(names.then_some(&mut out.name))?;
    c.f64_seq(&mut out.position)?;
    c.f64_seq(&mut out.velocity)?;
    c.f64_seq(&mut out.effort)?;
    Ok(())
}

/// A `geometry_msgs/msg/PoseStamped`: stamp, position, quaternion (x, y, z, w).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseView {
    pub stamp_ns: u64,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

pub fn decode_pose(data: &[u8]) -> Result<PoseView, CdrViewError> {
    let mut c = Cdr::new(data)?;
    let stamp_ns = c.stamp_ns()?;
    c.str()?;
    let mut p = [0.0; 3];
    for v in &mut p {
        *v = c.f64()?;
    }
    let mut q = [0.0; 4];
    for v in &mut q {
        *v = c.f64()?;
    }
    Ok(PoseView {
        stamp_ns,
        position: p,
        orientation: q,
    })
}

/// A `geometry_msgs/msg/WrenchStamped`: stamp and `[f; m]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WrenchView {
    pub stamp_ns: u64,
    pub wrench: [f64; 6],
}

pub fn decode_wrench(data: &[u8]) -> Result<WrenchView, CdrViewError> {
    let mut c = Cdr::new(data)?;
    let stamp_ns = c.stamp_ns()?;
    c.str()?;
    let mut w = [0.0; 6];
    for v in &mut w {
        *v = c.f64()?;
    }
    Ok(WrenchView {
        stamp_ns,
        wrench: w,
    })
}

/// A `torqueloop_msgs/msg/Contact` ([`crate::log::ros::Contact`]).
pub fn decode_contact(data: &[u8]) -> Result<Contact, CdrViewError> {
    use crate::log::ros::{CONTACT_SLOTS, Vector3};
    let mut c = Cdr::new(data)?;
    let seq = c.u64()?;
    let count = c.u32()?;
    let active = c.u32()?;
    let mut in_contact = [false; CONTACT_SLOTS];
    for v in &mut in_contact {
        *v = c.bool()?;
    }
    let mut arr = || -> Result<[f64; CONTACT_SLOTS], CdrViewError> {
        let mut a = [0.0; CONTACT_SLOTS];
        for v in &mut a {
            *v = c.f64()?;
        }
        Ok(a)
    };
    let penetration = arr()?;
    let normal_force = arr()?;
    let mut force = [Vector3::default(); CONTACT_SLOTS];
    for f in &mut force {
        *f = Vector3 {
            x: c.f64()?,
            y: c.f64()?,
            z: c.f64()?,
        };
    }
    Ok(Contact {
        seq,
        count,
        active,
        in_contact,
        penetration,
        normal_force,
        force,
    })
}

pub fn decode_plant_timing(data: &[u8]) -> Result<PlantTiming, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(PlantTiming {
        seq: c.u64()?,
        scheduled_ns: c.u64()?,
        woken_ns: c.u64()?,
        done_ns: c.u64()?,
        lateness_ns: c.u64()? as i64,
        compute_ns: c.u64()? as i64,
        round_trip_ns: c.u64()? as i64,
        answered_seq: c.u64()? as i64,
        missed: c.bool()?,
        overrun: c.bool()?,
        safe_mode: c.bool()?,
        saturated: c.bool()?,
        state_flags: c.u32()?,
        events: c.u32()?,
    })
}

pub fn decode_controller_timing(data: &[u8]) -> Result<ControllerTiming, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(ControllerTiming {
        seq: c.u64()?,
        answers_seq: c.u64()?,
        state_published_ns: c.u64()?,
        received_ns: c.u64()?,
        sent_ns: c.u64()?,
        receive_latency_ns: c.u64()? as i64,
        compute_ns: c.u64()? as i64,
    })
}

pub fn decode_controller_status(data: &[u8]) -> Result<ControllerStatus, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(ControllerStatus {
        answers_seq: c.u64()?,
        saturated: c.bool()?,
        singular: c.bool()?,
        nonfinite_guard: c.bool()?,
        ik_failed: c.bool()?,
        tracks_orientation: c.bool()?,
        plant_safe_mode: c.bool()?,
        manipulability: c.f64()?,
        command_flags: c.u32()?,
    })
}

/// Decodes a `torqueloop_msgs/msg/Event`. Unlike the `cdr` crate, which
/// allocates a string's declared length before reading it, this allocates
/// only bytes that are in the message.
pub fn decode_event(data: &[u8]) -> Result<Event, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(Event {
        tick: c.u64()?,
        t_plant: c.f64()?,
        source: c.string()?,
        kind: c.string()?,
        detail: c.string()?,
    })
}

/// Decodes a `torqueloop_msgs/msg/Histogram` (bounded allocation, see
/// [`decode_event`]).
pub fn decode_histogram(data: &[u8]) -> Result<Histogram, CdrViewError> {
    let mut c = Cdr::new(data)?;
    Ok(Histogram {
        source: c.string()?,
        metric: c.string()?,
        count: c.u64()?,
        min_us: c.f64()?,
        p50_us: c.f64()?,
        p90_us: c.f64()?,
        p99_us: c.f64()?,
        p999_us: c.f64()?,
        p9999_us: c.f64()?,
        max_us: c.f64()?,
        mean_us: c.f64()?,
        hdr_v2: c.u8_seq()?,
    })
}

/// Whether `bytes` is an uncompressed HdrHistogram V2 encoding whose
/// header is consistent with its length and whose bounds are modest, so
/// that decoding it allocates at most a few tens of MB (the `hdrhistogram`
/// deserializer allocates the declared payload length before reading it).
pub fn hdr_v2_is_safe(bytes: &[u8]) -> bool {
    const V2_COOKIE: u32 = 0x1c84_9313;
    const HEADER: usize = 40;
    let be32 = |i: usize| {
        bytes
            .get(i..i + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_be_bytes)
    };
    let be64 = |i: usize| {
        bytes
            .get(i..i + 8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_be_bytes)
    };
    let (Some(cookie), Some(payload), Some(digits), Some(low), Some(high)) =
        (be32(0), be32(4), be32(12), be64(16), be64(24))
    else {
        return false;
    };
    cookie == V2_COOKIE
        && payload as usize <= bytes.len().saturating_sub(HEADER)
        && digits <= 5
        && low >= 1
        && high <= 1 << 53
}

/// The numbers of a `torqueloop_msgs/msg/ParameterEstimate`, in reused
/// buffers (the names are skipped unless asked for).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParameterEstimateBuf {
    pub stamp_ns: u64,
    pub answers_seq: u64,
    pub name: Vec<String>,
    pub estimate: Vec<f64>,
    pub sliding: Vec<f64>,
    pub lyapunov: f64,
    pub lyapunov_kinetic: f64,
    pub lyapunov_parameter: f64,
}

/// Decodes a `ParameterEstimate` into `out`; `names`: also the names
/// (allocates only bytes that are in the message).
pub fn decode_parameter_estimate(
    data: &[u8],
    out: &mut ParameterEstimateBuf,
    names: bool,
) -> Result<(), CdrViewError> {
    let mut c = Cdr::new(data)?;
    out.stamp_ns = c.stamp_ns()?;
    c.str()?; // frame_id
    out.answers_seq = c.u64()?;
    c.str_seq(names.then_some(&mut out.name))?;
    c.f64_seq(&mut out.estimate)?;
    c.f64_seq(&mut out.sliding)?;
    out.lyapunov = c.f64()?;
    out.lyapunov_kinetic = c.f64()?;
    out.lyapunov_parameter = c.f64()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::ros::{self, *};

    fn js() -> JointState {
        JointState {
            header: Header {
                stamp: Time::from_ns(3_000_000_007),
                frame_id: "abc".into(),
            },
            name: vec!["j1".into(), "joint_2".into(), "x".into()],
            position: vec![0.5, -1.25, 3.0],
            velocity: vec![1.0, 2.0, 3.0],
            effort: vec![-7.0, 8.5, 1e-300],
        }
    }

    #[test]
    fn parameter_estimate_view_agrees_with_serde() {
        let m = crate::log::ros::ParameterEstimate {
            header: crate::log::ros::Header {
                stamp: crate::log::ros::Time { sec: 3, nanosec: 7 },
                frame_id: String::new(),
            },
            answers_seq: 3000,
            name: vec!["joint2.m".into(), "joint2.mc_x".into()],
            estimate: vec![1.5, -0.25],
            sliding: vec![0.125, 2.0],
            lyapunov: 4.0,
            lyapunov_kinetic: 1.0,
            lyapunov_parameter: 3.0,
        };
        let bytes = crate::log::ros::encode(&m).unwrap();
        let mut b = ParameterEstimateBuf::default();
        decode_parameter_estimate(&bytes, &mut b, true).unwrap();
        assert_eq!(b.stamp_ns, 3_000_000_007);
        assert_eq!(b.answers_seq, 3000);
        assert_eq!(b.name, m.name);
        assert_eq!(b.estimate, m.estimate);
        assert_eq!(b.sliding, m.sliding);
        assert_eq!(
            (b.lyapunov, b.lyapunov_kinetic, b.lyapunov_parameter),
            (4.0, 1.0, 3.0)
        );
        assert_eq!(
            crate::log::ros::decode::<crate::log::ros::ParameterEstimate>(&bytes).unwrap(),
            m
        );
        assert!(decode_parameter_estimate(&bytes[..bytes.len() - 3], &mut b, false).is_err());
    }

    #[test]
    fn views_agree_with_serde_in_both_byte_orders() {
        let m = js();
        let le = ros::encode(&m).unwrap();
        let mut be = Vec::new();
        cdr::serialize_into::<_, _, _, cdr::CdrBe>(&mut be, &m, cdr::Infinite).unwrap();
        for bytes in [&le, &be] {
            let mut b = JointStateBuf::default();
            decode_joint_state(bytes, &mut b, true).unwrap();
            assert_eq!(b.stamp_ns, 3_000_000_007);
            assert_eq!(b.name, m.name);
            assert_eq!(
                (b.position.clone(), b.velocity.clone(), b.effort.clone()),
                (m.position.clone(), m.velocity.clone(), m.effort.clone())
            );
            // Truncations are errors, never panics.
            for cut in 0..bytes.len() {
                let _ = decode_joint_state(&bytes[..cut], &mut b, true);
            }
        }
        let p = PoseStamped {
            header: Header {
                stamp: Time::from_ns(5),
                frame_id: "world".into(),
            },
            pose: Pose {
                position: Point {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: Quaternion {
                    x: 0.1,
                    y: 0.2,
                    z: 0.3,
                    w: 0.9,
                },
            },
        };
        let v = decode_pose(&ros::encode(&p).unwrap()).unwrap();
        assert_eq!(v.position, [1.0, 2.0, 3.0]);
        assert_eq!(v.orientation, [0.1, 0.2, 0.3, 0.9]);
        let t = PlantTiming {
            seq: 9,
            lateness_ns: -5,
            round_trip_ns: -1,
            answered_seq: 8,
            missed: true,
            saturated: true,
            state_flags: 3,
            events: 77,
            ..Default::default()
        };
        assert_eq!(decode_plant_timing(&ros::encode(&t).unwrap()).unwrap(), t);
        let c = ControllerTiming {
            seq: 1,
            answers_seq: 2,
            receive_latency_ns: -3,
            compute_ns: 4,
            ..Default::default()
        };
        assert_eq!(
            decode_controller_timing(&ros::encode(&c).unwrap()).unwrap(),
            c
        );
        let s = ControllerStatus {
            answers_seq: 4,
            tracks_orientation: true,
            manipulability: 0.25,
            command_flags: 16,
            ..Default::default()
        };
        assert_eq!(
            decode_controller_status(&ros::encode(&s).unwrap()).unwrap(),
            s
        );
        let w = ros::WrenchStamped {
            header: Header {
                stamp: Time::from_ns(7),
                frame_id: "tcp".into(),
            },
            wrench: ros::Wrench {
                force: ros::Vector3::from_array([1.0, -2.0, 3.0]),
                torque: ros::Vector3::from_array([0.1, 0.2, -0.3]),
            },
        };
        let v = decode_wrench(&ros::encode(&w).unwrap()).unwrap();
        assert_eq!(
            (v.stamp_ns, v.wrench),
            (7, [1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
        );
        let contact = ros::Contact {
            seq: 3,
            count: 2,
            active: 1,
            in_contact: [true, false, false, false],
            penetration: [2e-3, -0.1, 0.0, 0.0],
            normal_force: [20.0, 0.0, 0.0, 0.0],
            force: [
                ros::Vector3::from_array([0.5, 0.0, 20.0]),
                ros::Vector3::default(),
                ros::Vector3::default(),
                ros::Vector3::default(),
            ],
        };
        let b = ros::encode(&contact).unwrap();
        assert_eq!(decode_contact(&b).unwrap(), contact);
        for cut in 0..b.len() {
            assert!(decode_contact(&b[..cut]).is_err());
        }
        assert!(decode_plant_timing(b"\x02\x00\x00\x00").is_err());
        let e = Event {
            tick: 3,
            t_plant: 0.5,
            source: "plant".into(),
            kind: "drop".into(),
            detail: "2 plant records missing".into(),
        };
        assert_eq!(decode_event(&ros::encode(&e).unwrap()).unwrap(), e);
        let mut hist = crate::rt::hist::empty_histogram();
        hist.record(1234).unwrap();
        let h = Histogram {
            source: "plant".into(),
            metric: "round_trip".into(),
            count: 1,
            p50_us: 1.234,
            hdr_v2: crate::rt::hist::encode_v2(&hist),
            ..Default::default()
        };
        let back = decode_histogram(&ros::encode(&h).unwrap()).unwrap();
        assert_eq!(back, h);
        assert!(hdr_v2_is_safe(&back.hdr_v2));
        let mut huge = back.hdr_v2.clone();
        huge[4..8].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(!hdr_v2_is_safe(&huge) && !hdr_v2_is_safe(b"junk"));
        // A string claiming 4 GiB is an error, not an allocation.
        let mut bad = ros::encode(&e).unwrap();
        bad[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_event(&bad).is_err());
    }

    #[test]
    fn garbage_is_not_mcap_and_random_bytes_never_panic() {
        struct Count(u64);
        impl LogVisitor for Count {
            fn message(&mut self, _: &MessageRef<'_>) {
                self.0 += 1;
            }
        }
        let opts = ReadOptions::default();
        for bad in [&b""[..], b"\x89MCAP", b"hello world, not an mcap"] {
            let e = read_bytes(bad, &mut Count(0), &opts).unwrap_err();
            assert!(matches!(e, ReadError::NotMcap(_)), "{e}");
        }
        let mut seed = 1u64;
        for len in [9usize, 20, 64, 300, 4096] {
            let mut v = b"\x89MCAP0\r\n".to_vec();
            for _ in 0..len {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                v.push((seed >> 33) as u8);
            }
            let r = read_bytes(&v, &mut Count(0), &opts).unwrap();
            assert!(r.note.is_some());
            fuzz_one(&v);
        }
    }
}
