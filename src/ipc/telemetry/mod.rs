//! Lossless telemetry from the real-time loops to the recorder.
//!
//! The state/command blackboards carry only the newest value (what the
//! control loop wants); a recorder needs *every* tick. The per-tick path of
//! the loops must not allocate, and in iceoryx2 0.10 every publish-subscribe
//! loan allocates (see [`super::ports`]), so the loop does not publish
//! to the recorder itself:
//!
//! ```text
//!  RT thread ──push──▶ rtrb ring (preallocated, lock-free SPSC)
//!                          │
//!                 forwarder thread (SCHED_OTHER, unpinned, created before
//!                 the RT settings are applied)
//!                          │  batches of BATCH records
//!                          ▼
//!      iceoryx2 publish-subscribe `torqueloop/<exp>/<run>/log/{plant,controller}`
//!                          │
//!                          ▼
//!                      recorder process
//! ```
//!
//! * [`TelemetryPipe::push`] copies a POD record into the ring: no
//!   allocation, no lock, no syscall. When the ring is full the record is
//!   dropped and counted ([`Overflow::Drop`], realtime) or the caller
//!   waits for room ([`Overflow::Block`], lockstep, which has no deadline).
//! * Every record carries a sequence number, so the recorder detects and
//!   counts any gap, wherever it happened.
//! * The forwarder publishes with backpressure: while the recorder's
//!   subscriber buffer is full it retries (so a briefly slow recorder loses
//!   nothing) and gives up on a batch only after
//!   [`BACKPRESSURE_GIVE_UP`] (a dead or stuck recorder), counting it.
//! * Reports (histogram snapshots, RT settings, end-of-run summaries) travel
//!   on `torqueloop/<exp>/<run>/log/report` after the loop, from the same thread,
//!   after all records.
//!
//! Batches are flushed when full or when their oldest record is older than
//! [`FLUSH_AFTER`]; the subscriber buffer ([`SUBSCRIBER_BUFFER`] batches)
//! holds more than 1.5 s of a 10 kHz loop.
//!
//! One file per part: [`records`] (the records, [`LogRecord`] and
//! [`LogAck`]), [`report`] ([`ReportMsg`]), [`service`] (the log
//! services), [`pipe`] (the loops' end) and [`subscriber`] (the
//! recorder's end).

pub mod pipe;
pub mod records;
pub mod report;
pub mod service;
pub mod subscriber;

pub use pipe::{
    BACKPRESSURE_GIVE_UP, DEFAULT_RING_CAPACITY, FLUSH_AFTER, ForwarderStats, Overflow,
    TelemetryOptions, TelemetryPipe,
};
pub use records::{
    BATCH, ContactRecord, ControllerBatch, ControllerRecord, LogAck, LogRecord, MAX_CONTACTS,
    NO_COMMAND, PlantBatch, PlantRecord, record_flags,
};
pub use report::{REPORT_DATA_LEN, REPORT_NAME_LEN, ReportMsg, ReportTooLarge, report_kind};
pub use service::{ACK_TIMEOUT, MAX_LOG_PUBLISHERS, MAX_LOG_SUBSCRIBERS, SUBSCRIBER_BUFFER};
pub use subscriber::{ForeignTelemetry, LogSubscriber, Received, TelemetrySubscriber};
