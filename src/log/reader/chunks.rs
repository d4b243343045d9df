//! Producer: bytes → complete records, chunks decompressed, with the
//! workaround for `mcap`'s framing of uncompressed chunks
//! ([`check_uncompressed_framing`]).

use std::io::Read;

use mcap::McapError;
use mcap::records::op;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::visitor::*;

/// Receives the records of the file in order (chunk contents inline).
pub(super) trait RecordSink {
    fn record(&mut self, opcode: u8, data: &[u8]);
    fn progress(&mut self, bytes: u64);
    fn stop(&self) -> bool;
}

pub(super) const OPCODE_LEN_SIZE: usize = 9;
pub(super) const MAGIC_LEN: u64 = 8;

pub(super) fn eof_note(messages: u64, what: String) -> Option<String> {
    Some(format!("truncated after {messages} messages: {what}"))
}

pub(super) fn produce<R: Read, S: RecordSink>(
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
pub(super) fn inner_chunk<S: RecordSink>(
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
pub(super) fn check_uncompressed_framing(body: &[u8]) -> Result<(), String> {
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
pub(super) fn chunk_uncompressed_size(body: &[u8]) -> Option<u64> {
    let b = body.get(16..24)?;
    Some(u64::from_le_bytes(b.try_into().ok()?))
}
