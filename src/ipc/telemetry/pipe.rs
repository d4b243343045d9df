//! [`TelemetryPipe`]: the loop's end, a preallocated ring drained by a
//! forwarder thread that publishes batches (see [the module](super)).

use core::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::{BackpressureStrategy, ZeroCopySend};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::records::*;
use super::report::*;
use super::service::*;
use crate::ipc::endpoint::open_or_create_blackboard;
use crate::ipc::error::IpcError;
use crate::ipc::names::{ENTRY, ServiceNames, Svc};
use crate::ipc::run::{Nonce, RunIdentity};
use crate::rt::clock::now_ns;

/// A partly filled batch is published once its first record is this old.
pub const FLUSH_AFTER: Duration = Duration::from_millis(5);
/// A batch the recorder does not accept within this time is dropped (and
/// counted): the recorder is dead or stuck.
pub const BACKPRESSURE_GIVE_UP: Duration = Duration::from_millis(500);
/// Default ring capacity in records (1.6 s at 10 kHz).
pub const DEFAULT_RING_CAPACITY: usize = 16_384;

/// What to do with a record when the ring is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overflow {
    /// Drop it and count it (real-time loops: never wait).
    Drop,
    /// Wait up to `max_wait_ns` for room, then drop it and count it
    /// (lockstep: lossless unless the recorder is dead).
    Block { max_wait_ns: u64 },
}

/// Settings of a [`TelemetryPipe`].
#[derive(Debug, Clone)]
pub struct TelemetryOptions {
    pub experiment: String,
    /// The run whose log services the pipe publishes on, and whose nonce
    /// it carries; `None` until whoever attaches knows it
    /// ([`ControllerLink`](crate::process::loops::ControllerLink) fills it
    /// in). [`TelemetryPipe::spawn`] needs it.
    pub run: Option<RunIdentity>,
    /// Ring capacity in records.
    pub ring_capacity: usize,
    pub overflow: Overflow,
    /// Wait (up to this long) for a subscriber on the log service before
    /// returning from [`TelemetryPipe::spawn`], so no record is published
    /// before the recorder listens.
    pub wait_for_subscriber: Option<Duration>,
}

impl TelemetryOptions {
    pub fn new(experiment: &str) -> Self {
        Self {
            experiment: experiment.to_string(),
            run: None,
            ring_capacity: DEFAULT_RING_CAPACITY,
            overflow: Overflow::Drop,
            wait_for_subscriber: None,
        }
    }
}

/// What the forwarder did, at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ForwarderStats {
    /// Records handed to iceoryx2.
    pub records_sent: u64,
    pub batches_sent: u64,
    /// Records in batches the recorder did not accept in time.
    pub records_undelivered: u64,
    /// Records dropped at the ring (the forwarder fell behind).
    pub ring_dropped: u64,
    pub reports_sent: u64,
    /// Publish calls that failed outright.
    pub send_errors: u64,
    /// Whether a subscriber was attached when the pipe started.
    pub had_subscriber: bool,
    /// The recorder confirmed it took every record and report sent.
    pub acknowledged: bool,
}

/// The RT-side end of the telemetry path plus the forwarder thread.
pub struct TelemetryPipe<R: LogRecord> {
    producer: rtrb::Producer<R>,
    overflow: Overflow,
    dropped: u64,
    reports: mpsc::Sender<ReportMsg>,
    thread: Option<JoinHandle<ForwarderStats>>,
    undelivered: Arc<AtomicU64>,
}

impl<R: LogRecord> Debug for TelemetryPipe<R> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TelemetryPipe")
            .field("source", &R::SOURCE)
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

impl<R: LogRecord> TelemetryPipe<R> {
    /// Start the forwarder thread (its own iceoryx2 node and publisher).
    /// Call this *before* applying real-time settings to the calling thread,
    /// so the forwarder inherits neither SCHED_FIFO nor the pinning.
    /// Not real-time safe.
    pub fn spawn(opts: &TelemetryOptions) -> Result<Self, IpcError> {
        let run = opts.run.ok_or_else(|| {
            IpcError::setup(
                "the telemetry pipe",
                "TelemetryOptions::run is not set (the run's identity is needed)",
            )
        })?;
        let names = ServiceNames::for_run(&opts.experiment, run.id)?;
        let (producer, consumer) = rtrb::RingBuffer::<R>::new(opts.ring_capacity.max(BATCH));
        let (report_tx, report_rx) = mpsc::channel::<ReportMsg>();
        let (ready_tx, ready_rx) = mpsc::channel::<Result<bool, IpcError>>();
        let undelivered = Arc::new(AtomicU64::new(0));
        let wait_for_subscriber = opts.wait_for_subscriber;
        let und = undelivered.clone();
        let thread = std::thread::Builder::new()
            .name(format!("{}-telemetry", R::SOURCE.name()))
            .spawn(move || {
                forward::<R>(
                    names,
                    run.nonce,
                    consumer,
                    report_rx,
                    ready_tx,
                    wait_for_subscriber,
                    und,
                )
            })
            .map_err(|e| IpcError::setup("spawning the telemetry thread", e))?;
        match ready_rx.recv() {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(e) => {
                let _ = thread.join();
                return Err(IpcError::setup("telemetry thread start", e));
            }
        }
        Ok(Self {
            producer,
            overflow: opts.overflow,
            dropped: 0,
            reports: report_tx,
            thread: Some(thread),
            undelivered,
        })
    }

    /// Hand one record to the forwarder. Real-time safe with
    /// [`Overflow::Drop`]: a copy into the preallocated ring, no
    /// allocation, no lock, no syscall. Returns false if it was dropped.
    #[inline]
    pub fn push(&mut self, rec: R) -> bool {
        match self.producer.push(rec) {
            Ok(()) => true,
            Err(rtrb::PushError::Full(rec)) => match self.overflow {
                Overflow::Drop => {
                    self.dropped += 1;
                    false
                }
                Overflow::Block { max_wait_ns } => {
                    let until = now_ns().saturating_add(max_wait_ns);
                    let mut rec = rec;
                    loop {
                        std::thread::yield_now();
                        match self.producer.push(rec) {
                            Ok(()) => return true,
                            Err(rtrb::PushError::Full(r)) => rec = r,
                        }
                        if now_ns() > until || self.producer.is_abandoned() {
                            self.dropped += 1;
                            return false;
                        }
                    }
                }
            },
        }
    }

    /// Records dropped at the ring so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Records the recorder did not accept in time so far.
    pub fn undelivered(&self) -> u64 {
        self.undelivered.load(Ordering::Relaxed)
    }

    /// Queue a report; it is published after all records pushed so far.
    /// Not real-time safe (allocates a channel node).
    pub fn report(&self, msg: ReportMsg) {
        let _ = self.reports.send(msg);
    }

    /// Flush everything, stop the forwarder and return its statistics.
    pub fn finish(mut self) -> ForwarderStats {
        self.shutdown()
    }

    fn shutdown(&mut self) -> ForwarderStats {
        let dropped = self.dropped;
        // Dropping the producer and the report sender tells the forwarder
        // to drain and stop.
        let (dead_tx, _) = mpsc::channel();
        drop(std::mem::replace(&mut self.reports, dead_tx));
        let (p, _c) = rtrb::RingBuffer::<R>::new(1);
        drop(std::mem::replace(&mut self.producer, p));
        let mut stats = match self.thread.take() {
            Some(t) => t.join().unwrap_or_default(),
            None => ForwarderStats::default(),
        };
        stats.ring_dropped = dropped;
        stats
    }
}

impl<R: LogRecord> Drop for TelemetryPipe<R> {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.shutdown();
        }
    }
}

fn forward<R: LogRecord>(
    names: ServiceNames,
    nonce: Nonce,
    mut consumer: rtrb::Consumer<R>,
    reports: mpsc::Receiver<ReportMsg>,
    ready: mpsc::Sender<Result<bool, IpcError>>,
    wait_for_subscriber: Option<Duration>,
    undelivered: Arc<AtomicU64>,
) -> ForwarderStats {
    let setup = || -> Result<_, IpcError> {
        let node = log_node(&format!("{}-telemetry", R::SOURCE.name()))?;
        let service = open_log_service::<R::Batch>(&node, R::service(&names), SUBSCRIBER_BUFFER)?;
        let report_service =
            open_log_service::<ReportMsg>(&node, &names.log_report, REPORT_BUFFER)?;
        let publisher = log_publisher(&service, R::service(&names), 2)?;
        let report_publisher = log_publisher(&report_service, &names.log_report, 1)?;
        let ack_service = open_or_create_blackboard(&node, &names.log_ack, LogAck::default())?;
        let ack_reader = ack_service
            .reader_builder()
            .create()
            .map_err(|e| IpcError::setup(format!("reader on {}", names.log_ack), e))?;
        let ack = ack_reader
            .entry::<LogAck>(&ENTRY)
            .map_err(|e| IpcError::setup(format!("entry of {}", names.log_ack), e))?;
        let mut had_subscriber = service.dynamic_config().number_of_subscribers() > 0;
        if let Some(limit) = wait_for_subscriber {
            let t0 = Instant::now();
            while !had_subscriber && t0.elapsed() < limit && !crate::ipc::termination_requested() {
                std::thread::sleep(Duration::from_millis(2));
                had_subscriber = service.dynamic_config().number_of_subscribers() > 0;
            }
            // A stop request ends the wait and is no failure: the loop
            // sees it and ends the run before its first tick.
            if !had_subscriber && !crate::ipc::termination_requested() {
                return Err(IpcError::NoSubscriber {
                    service: R::service(&names).to_string(),
                    waited: limit,
                });
            }
        }
        let ports = (publisher, report_publisher, (ack, ack_reader, ack_service));
        Ok((node, service, report_service, ports, had_subscriber))
    };
    let (node, service, _report_service, (publisher, report_publisher, ack), had_subscriber) =
        match setup() {
            Ok(v) => {
                let _ = ready.send(Ok(v.4));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return ForwarderStats::default();
            }
        };
    let epoch = now_ns();
    let mut stats = ForwarderStats {
        had_subscriber,
        ..ForwarderStats::default()
    };
    let mut batch = Box::<R::Batch>::default();
    R::set_nonce(&mut batch, nonce);
    let mut first_at: Option<Instant> = None;
    let mut last_cleanup = Instant::now();
    loop {
        let mut popped = 0;
        while let Ok(rec) = consumer.pop() {
            if first_at.is_none() {
                first_at = Some(Instant::now());
            }
            if !R::push(&mut batch, rec) {
                // Cannot happen (a full batch is sent right away), but never
                // lose the record if it did.
                send_batch::<R>(&publisher, &mut batch, epoch, &mut stats, &undelivered);
                R::push(&mut batch, rec);
            }
            popped += 1;
            if R::records(&batch).len() == BATCH {
                send_batch::<R>(&publisher, &mut batch, epoch, &mut stats, &undelivered);
                first_at = None;
                if last_cleanup.elapsed() > Duration::from_secs(1) && stats.records_undelivered > 0
                {
                    // A recorder that died keeps its full buffer until its
                    // node is cleaned up.
                    let _ = node.try_cleanup_dead_nodes();
                    last_cleanup = Instant::now();
                }
            }
        }
        let abandoned = consumer.is_abandoned() && consumer.is_empty();
        let pending = !R::records(&batch).is_empty();
        if pending && (abandoned || first_at.is_some_and(|t| t.elapsed() >= FLUSH_AFTER)) {
            send_batch::<R>(&publisher, &mut batch, epoch, &mut stats, &undelivered);
            first_at = None;
        }
        if abandoned {
            break;
        }
        if popped == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    // All records are out; the reports follow (the sender is gone once the
    // pipe finished, so this ends).
    while let Ok(mut msg) = reports.recv() {
        msg.epoch = epoch;
        msg.nonce = nonce.0;
        match report_publisher.send_copy(msg) {
            Ok(_) => stats.reports_sent += 1,
            Err(_) => stats.send_errors += 1,
        }
    }
    // iceoryx2 discards what a subscriber has not taken yet once the
    // publisher is gone: wait until the recorder says it has everything.
    if service.dynamic_config().number_of_subscribers() > 0 {
        let t0 = Instant::now();
        // A recorder that leaves (stopped by a signal) will not acknowledge.
        while t0.elapsed() < ACK_TIMEOUT && service.dynamic_config().number_of_subscribers() > 0 {
            let a = *ack.0.get();
            // Only the acknowledgement of this run's recorder counts.
            if a.nonce == nonce.0
                && a.covers_stream::<R>(epoch, stats.records_sent, stats.reports_sent)
            {
                stats.acknowledged = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    stats
}

/// A publisher on the log service `name` that waits (see [`backpressure`])
/// while the recorder's buffer is full, with `max_loaned` samples.
fn log_publisher<T: ZeroCopySend + Debug + 'static>(
    service: &PubSubFactory<Svc, T, ()>,
    name: &str,
    max_loaned: usize,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    service
        .publisher_builder()
        .max_loaned_samples(max_loaned)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(backpressure)
        .create()
        .map_err(|e| IpcError::setup(format!("publisher on {name}"), e))
}

fn backpressure(info: &BackpressureInfo) -> BackpressureAction {
    if info.elapsed_time >= BACKPRESSURE_GIVE_UP {
        BackpressureAction::DiscardDataAndFail
    } else {
        std::thread::sleep(Duration::from_micros(200));
        BackpressureAction::Retry
    }
}

fn send_batch<R: LogRecord>(
    publisher: &Publisher<Svc, R::Batch, ()>,
    batch: &mut Box<R::Batch>,
    epoch: u64,
    stats: &mut ForwarderStats,
    undelivered: &AtomicU64,
) {
    let n = R::records(batch).len() as u64;
    R::set_epoch(batch, epoch);
    let sent = publisher
        .loan_uninit()
        .is_ok_and(|s| s.write_payload(**batch).send().is_ok());
    if sent {
        stats.records_sent += n;
        stats.batches_sent += 1;
    } else {
        stats.send_errors += 1;
        stats.records_undelivered += n;
        undelivered.fetch_add(n, Ordering::Relaxed);
    }
    R::clear(batch);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn name(tag: &str) -> String {
        format!("telemetry_{tag}_{}", std::process::id())
    }

    #[test]
    fn a_full_ring_drops_and_counts_in_drop_mode() {
        let exp = name("drop");
        let mut opts = TelemetryOptions::new(&exp);
        opts.run = Some(RunIdentity::random());
        opts.ring_capacity = BATCH;
        let mut pipe = TelemetryPipe::<ControllerRecord>::spawn(&opts).unwrap();
        let mut dropped = 0;
        for _ in 0..100_000 {
            if !pipe.push(ControllerRecord::zeroed()) {
                dropped += 1;
            }
        }
        assert_eq!(pipe.dropped(), dropped);
        let stats = pipe.finish();
        assert_eq!(stats.ring_dropped, dropped);
        assert_eq!(stats.records_sent + dropped, 100_000);
    }
}
