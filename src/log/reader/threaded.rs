//! The threaded reader: reading and decompressing on a second thread
//! while the visitor runs on the caller's. The producer runs on a scoped
//! thread, batches of records travel over a bounded channel and their
//! buffers come back for reuse.

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use super::chunks::{RecordSink, produce};
use super::dispatch::Dispatcher;
use super::visitor::*;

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

pub(super) fn read_threaded<R: Read + Send, V: LogVisitor>(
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
