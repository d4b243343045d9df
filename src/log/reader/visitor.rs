//! What a read hands on and returns: [`LogVisitor`], [`ChannelInfo`],
//! [`MessageRef`], [`ReadOptions`], [`ReadReport`], [`ReadError`].

use std::collections::BTreeMap;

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
