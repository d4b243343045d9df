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
//!      iceoryx2 publish-subscribe `torqueloop/<exp>/log/{plant,controller}`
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
//!   on `torqueloop/<exp>/log/report` after the loop, from the same thread,
//!   after all records.
//!
//! Batches are flushed when full or when their oldest record is older than
//! [`FLUSH_AFTER`]; the subscriber buffer ([`SUBSCRIBER_BUFFER`] batches)
//! holds more than 1.5 s of a 10 kHz loop.

use core::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::node::{Node, node_name::NodeName};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::{BackpressureStrategy, ZeroCopySend};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::endpoint::{cleanup_dead_nodes, open_or_create_blackboard, open_retrying};
use super::error::IpcError;
use super::messages::{CommandMsg, MAX_DOF, Peer, StateMsg};
use super::names::{ENTRY, Key, MAX_NODES, ServiceNames, Svc, service_name};
use super::run::{Nonce, RunIdentity};
use crate::rt::clock::now_ns;

/// Records per published batch.
pub const BATCH: usize = 64;
/// Batches a subscriber can hold (≥ 1.6 s at 10 kHz with full batches,
/// ≥ 1.2 s at any rate with the flush timer).
pub const SUBSCRIBER_BUFFER: usize = 256;
/// Subscribers per log service (the recorder and one live monitor).
pub const MAX_LOG_SUBSCRIBERS: usize = 2;
/// Publishers per log service (a restarted controller re-attaches while
/// the dead one is not yet cleaned up).
pub const MAX_LOG_PUBLISHERS: usize = 4;
/// A partly filled batch is published once its first record is this old.
pub const FLUSH_AFTER: Duration = Duration::from_millis(5);
/// A batch the recorder does not accept within this time is dropped (and
/// counted): the recorder is dead or stuck.
pub const BACKPRESSURE_GIVE_UP: Duration = Duration::from_millis(500);
/// Default ring capacity in records (1.6 s at 10 kHz).
pub const DEFAULT_RING_CAPACITY: usize = 16_384;
/// Bytes of payload in a [`ReportMsg`].
pub const REPORT_DATA_LEN: usize = 16_384;
/// Bytes of name in a [`ReportMsg`].
pub const REPORT_NAME_LEN: usize = 64;
/// Report messages a subscriber can hold.
const REPORT_BUFFER: usize = 32;

/// `answered_seq` / `round_trip_ns` of a tick without an applied command.
pub const NO_COMMAND: u64 = u64::MAX;

/// One plant tick: the state it published and how the tick went.
///
/// `state.seq = k` is the state published at the end of the tick (state 0,
/// published before the first tick, has all timing fields 0). Plain old
/// data without padding (712 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::PlantRecord")]
pub struct PlantRecord {
    /// The published state (with its `t_pub_ns`).
    pub state: StateMsg,
    /// `CLOCK_MONOTONIC` ns the tick was scheduled for (realtime: the
    /// periodic deadline; lockstep: when the plant started waiting for the
    /// answer).
    pub t_scheduled_ns: u64,
    /// When the plant woke up (realtime) or the answer arrived (lockstep).
    pub t_woke_ns: u64,
    /// When the tick was done (state published).
    pub t_done_ns: u64,
    /// Controller publish time of the applied command − publish time of the
    /// state it answers [ns]; [`NO_COMMAND`] if none was applied.
    pub round_trip_ns: u64,
    /// `seq` of the state the applied command answered; [`NO_COMMAND`] if
    /// the tick missed its command.
    pub answered_seq: u64,
    /// 1 if the tick had no fresh command (missed deadline of the
    /// controller), else 0.
    pub missed: u32,
    /// [`events`](crate::safety::events) bits of this tick (safe-mode transitions and
    /// their reason, rejected commands, a dead controller).
    pub events: u32,
    /// The true contact of every plane at the published state.
    pub contact: ContactRecord,
    /// The plant's true external joint torque at the published state,
    /// `τ_ext = Σ_c J_cᵀ F_c` of the contact forces in `contact` (first
    /// `dof`; zero in free space): what the controller's momentum observer
    /// estimates.
    pub tau_ext: [f64; MAX_DOF],
}

/// Contact planes a [`ContactRecord`] has room for.
pub const MAX_CONTACTS: usize = 4;

/// The plant's true contact with each plane of its environment (in the
/// order of `[[environment.plane]]`) at one state: what a simulation
/// knows and a sensor does not. Plain old data without padding
/// (168 bytes); the entries past `count` are zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::ContactRecord")]
pub struct ContactRecord {
    /// Number of planes (≤ [`MAX_CONTACTS`]).
    pub count: u32,
    /// Bit i: plane i is in contact (penetration > 0).
    pub active: u32,
    /// Force of plane i on the robot, world [N].
    pub force: [[f64; 3]; MAX_CONTACTS],
    /// Its normal component `F_n ≥ 0` [N].
    pub normal_force: [f64; MAX_CONTACTS],
    /// Penetration δ [m]; negative: the distance to the surface.
    pub penetration: [f64; MAX_CONTACTS],
}

impl ContactRecord {
    pub const fn zeroed() -> Self {
        Self {
            count: 0,
            active: 0,
            force: [[0.0; 3]; MAX_CONTACTS],
            normal_force: [0.0; MAX_CONTACTS],
            penetration: [0.0; MAX_CONTACTS],
        }
    }

    /// The record of the plant's contact `states` (the first
    /// [`MAX_CONTACTS`]). Allocation-free.
    pub fn of(states: &[crate::sim::ContactState]) -> Self {
        let mut r = Self::zeroed();
        for (i, s) in states.iter().take(MAX_CONTACTS).enumerate() {
            r.count += 1;
            r.active |= (s.active as u32) << i;
            r.force[i] = [s.force.x, s.force.y, s.force.z];
            r.normal_force[i] = s.normal_force;
            r.penetration[i] = s.penetration;
        }
        r
    }

    /// Plane i is in contact.
    pub fn in_contact(&self, i: usize) -> bool {
        i < MAX_CONTACTS && self.active & (1 << i) != 0
    }
}

impl Default for ContactRecord {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl PlantRecord {
    pub const fn zeroed() -> Self {
        Self {
            state: StateMsg::zeroed(),
            t_scheduled_ns: 0,
            t_woke_ns: 0,
            t_done_ns: 0,
            round_trip_ns: NO_COMMAND,
            answered_seq: NO_COMMAND,
            missed: 0,
            events: 0,
            contact: ContactRecord::zeroed(),
            tau_ext: [0.0; MAX_DOF],
        }
    }
}

impl Default for PlantRecord {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// One controller tick: the command it sent and its timing, the
/// observer's estimate and a force law's reference. 624 bytes, no padding.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::ControllerRecord")]
pub struct ControllerRecord {
    /// 0, 1, 2, ... per controller process (gaps = lost records).
    pub log_seq: u64,
    /// The command as published (with `t_state_received_ns`, `t_sent_ns`).
    pub cmd: CommandMsg,
    /// Publish time of the state it answers.
    pub t_state_pub_ns: u64,
    /// When the controller was done (after publishing).
    pub t_done_ns: u64,
    /// Yoshikawa manipulability √det(J Jᵀ) at the state (0 if the law does
    /// not compute a Jacobian).
    pub manipulability: f64,
    /// `flags` of the state it answered.
    pub state_flags: u32,
    pub reserved: u32,
    /// The controller's momentum-observer estimate of the external joint
    /// torque at the state (first `dof`), when [`record_flags::OBSERVER`].
    pub tau_ext_estimate: [f64; MAX_DOF],
    /// Force-controlled laws ([`record_flags::FORCE`]): the wrench
    /// reference `[f; m]` the tool is to exert on the environment, world
    /// axes, about the end-effector frame.
    pub force_ref: [f64; 6],
    /// The wrench the law fed back (measured or estimated), same
    /// convention.
    pub force_feedback: [f64; 6],
    /// [`record_flags`] bits.
    pub contact_flags: u32,
    pub reserved2: u32,
}

/// Bits of [`ControllerRecord::contact_flags`].
pub mod record_flags {
    /// `tau_ext_estimate` holds the observer's estimate.
    pub const OBSERVER: u32 = 1 << 0;
    /// `force_ref` and `force_feedback` are set (a force-controlled law).
    pub const FORCE: u32 = 1 << 1;
    /// The force-controlled law considers the tool in contact.
    pub const IN_CONTACT: u32 = 1 << 2;
}

impl ControllerRecord {
    pub const fn zeroed() -> Self {
        Self {
            log_seq: 0,
            cmd: CommandMsg::zeroed(),
            t_state_pub_ns: 0,
            t_done_ns: 0,
            manipulability: 0.0,
            state_flags: 0,
            reserved: 0,
            tau_ext_estimate: [0.0; MAX_DOF],
            force_ref: [0.0; 6],
            force_feedback: [0.0; 6],
            contact_flags: 0,
            reserved2: 0,
        }
    }
}

impl Default for ControllerRecord {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// A record type that travels in batches on its own log service.
pub trait LogRecord: Copy + Send + Debug + Default + 'static {
    /// The fixed-size batch published on the service.
    type Batch: ZeroCopySend + Debug + Default + Copy + 'static;
    const SOURCE: Peer;
    /// The service name among the experiment's names.
    fn service(names: &ServiceNames) -> &str;
    /// Append `rec`; false if the batch is full.
    fn push(batch: &mut Self::Batch, rec: Self) -> bool;
    /// The records in the batch.
    fn records(batch: &Self::Batch) -> &[Self];
    fn clear(batch: &mut Self::Batch);
    fn set_epoch(batch: &mut Self::Batch, epoch: u64);
    /// The sender's epoch of a received batch.
    fn epoch(batch: &Self::Batch) -> u64;
    /// Stamp the run's nonce into the batch header.
    fn set_nonce(batch: &mut Self::Batch, nonce: Nonce);
    /// The nonce a received batch carries.
    fn nonce(batch: &Self::Batch) -> Nonce;
    /// The record count the header claims (may exceed [`BATCH`] in a
    /// forged batch: [`records`](Self::records) never reads past it).
    fn claimed_count(batch: &Self::Batch) -> usize;
    /// This stream's (epoch, records, reports) counters in the recorder's
    /// acknowledgement; by default those of [`SOURCE`](Self::SOURCE).
    fn ack_slot(ack: &mut LogAck) -> (&mut u64, &mut u64, &mut u64) {
        ack.slot(Self::SOURCE)
    }
}

macro_rules! batch_type {
    ($batch:ident, $rec:ty, $type_name:literal, $source:expr, $field:ident) => {
        /// A batch of up to [`BATCH`] records, as published.
        #[repr(C)]
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[type_name($type_name)]
        pub struct $batch {
            /// Creation time of the sending pipe (`CLOCK_MONOTONIC` ns):
            /// changes when the sender restarts.
            pub epoch: u64,
            pub count: u32,
            pub reserved: u32,
            /// The run's [`Nonce`]: a batch without its own run's nonce
            /// is refused by the recorder.
            pub nonce: [u64; 2],
            pub records: [$rec; BATCH],
        }

        impl Default for $batch {
            fn default() -> Self {
                Self {
                    epoch: 0,
                    count: 0,
                    reserved: 0,
                    nonce: [0; 2],
                    records: [<$rec>::zeroed(); BATCH],
                }
            }
        }

        impl LogRecord for $rec {
            type Batch = $batch;
            const SOURCE: Peer = $source;

            fn service(names: &ServiceNames) -> &str {
                &names.$field
            }

            #[inline]
            fn push(batch: &mut $batch, rec: Self) -> bool {
                let n = batch.count as usize;
                if n >= BATCH {
                    return false;
                }
                batch.records[n] = rec;
                batch.count += 1;
                true
            }

            fn records(batch: &$batch) -> &[Self] {
                &batch.records[..(batch.count as usize).min(BATCH)]
            }

            fn clear(batch: &mut $batch) {
                batch.count = 0;
            }

            fn set_epoch(batch: &mut $batch, epoch: u64) {
                batch.epoch = epoch;
            }

            fn epoch(batch: &$batch) -> u64 {
                batch.epoch
            }

            fn set_nonce(batch: &mut $batch, nonce: Nonce) {
                batch.nonce = nonce.0;
            }

            fn nonce(batch: &$batch) -> Nonce {
                Nonce(batch.nonce)
            }

            fn claimed_count(batch: &$batch) -> usize {
                batch.count as usize
            }
        }
    };
}

batch_type!(
    PlantBatch,
    PlantRecord,
    "torqueloop::PlantBatch",
    Peer::Plant,
    log_plant
);
batch_type!(
    ControllerBatch,
    ControllerRecord,
    "torqueloop::ControllerBatch",
    Peer::Controller,
    log_controller
);

/// Kinds of [`ReportMsg`].
pub mod report_kind {
    /// `name` = metric, `data` = HdrHistogram V2 encoding.
    pub const HISTOGRAM: u32 = 1;
    /// `data` = JSON of the process's real-time settings report.
    pub const RT_SETTINGS: u32 = 2;
    /// `data` = JSON of the end-of-run summary of the process.
    pub const SUMMARY: u32 = 3;
    /// `data` = UTF-8 text of an event (`name` = event kind).
    pub const EVENT: u32 = 4;
}

/// A report of a loop process (sent outside the loop).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("torqueloop::ReportMsg")]
pub struct ReportMsg {
    /// Epoch of the sending pipe (set by the forwarder).
    pub epoch: u64,
    /// The run's [`Nonce`] (set by the forwarder; checked by the recorder).
    pub nonce: [u64; 2],
    /// [`Peer`] as u32.
    pub source: u32,
    /// [`report_kind`].
    pub kind: u32,
    pub name_len: u32,
    pub data_len: u32,
    pub name: [u8; REPORT_NAME_LEN],
    pub data: [u8; REPORT_DATA_LEN],
}

impl Default for ReportMsg {
    fn default() -> Self {
        Self {
            epoch: 0,
            nonce: [0; 2],
            source: 0,
            kind: 0,
            name_len: 0,
            data_len: 0,
            name: [0; REPORT_NAME_LEN],
            data: [0; REPORT_DATA_LEN],
        }
    }
}

/// A report did not fit in a [`ReportMsg`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("report {name:?} has {len} bytes, more than the {max} a report message holds")]
pub struct ReportTooLarge {
    pub name: String,
    pub len: usize,
    pub max: usize,
}

impl ReportMsg {
    /// A report of `kind` from `source`; `name` is cut to
    /// [`REPORT_NAME_LEN`] bytes (on a char boundary), `data` must fit.
    pub fn new(source: Peer, kind: u32, name: &str, data: &[u8]) -> Result<Self, ReportTooLarge> {
        if data.len() > REPORT_DATA_LEN {
            return Err(ReportTooLarge {
                name: name.to_string(),
                len: data.len(),
                max: REPORT_DATA_LEN,
            });
        }
        let mut m = Self {
            source: source as u32,
            kind,
            ..Self::default()
        };
        let mut cut = name.len().min(REPORT_NAME_LEN);
        while !name.is_char_boundary(cut) {
            cut -= 1;
        }
        m.name[..cut].copy_from_slice(&name.as_bytes()[..cut]);
        m.name_len = cut as u32;
        m.data[..data.len()].copy_from_slice(data);
        m.data_len = data.len() as u32;
        Ok(m)
    }

    pub fn source(&self) -> Option<Peer> {
        Peer::from_u32(self.source)
    }

    /// The name (lossy UTF-8).
    pub fn name(&self) -> String {
        let n = (self.name_len as usize).min(REPORT_NAME_LEN);
        String::from_utf8_lossy(&self.name[..n]).into_owned()
    }

    /// The payload bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..(self.data_len as usize).min(REPORT_DATA_LEN)]
    }
}

/// What the recorder has taken so far, per source and sender epoch: a
/// blackboard `torqueloop/<exp>/log/ack` written by the recorder's
/// [`TelemetrySubscriber`]. A forwarder that is finishing waits for it to
/// cover everything it sent, because iceoryx2 discards samples a
/// subscriber has not yet taken when their publisher goes away.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("torqueloop::LogAck")]
pub struct LogAck {
    /// The recorder's run [`Nonce`]: a forwarder believes only an
    /// acknowledgement of its own run.
    pub nonce: [u64; 2],
    pub plant_epoch: u64,
    pub plant_records: u64,
    pub plant_reports: u64,
    pub controller_epoch: u64,
    pub controller_records: u64,
    pub controller_reports: u64,
    /// The controller's parameter-estimate stream
    /// ([`super::estimate::EstimateRecord`]).
    pub estimate_epoch: u64,
    pub estimate_records: u64,
    pub estimate_reports: u64,
}

impl LogAck {
    fn slot(&mut self, source: Peer) -> (&mut u64, &mut u64, &mut u64) {
        match source {
            Peer::Plant => (
                &mut self.plant_epoch,
                &mut self.plant_records,
                &mut self.plant_reports,
            ),
            Peer::Controller => (
                &mut self.controller_epoch,
                &mut self.controller_records,
                &mut self.controller_reports,
            ),
        }
    }

    /// Count `records` records and `reports` reports from `source`'s
    /// sender `epoch` (a new epoch restarts the counts).
    fn add(&mut self, source: Peer, epoch: u64, records: u64, reports: u64) {
        Self::count(self.slot(source), epoch, records, reports);
    }

    /// Count into one stream's counters (a new epoch restarts them).
    pub(super) fn count(
        slot: (&mut u64, &mut u64, &mut u64),
        epoch: u64,
        records: u64,
        reports: u64,
    ) {
        let (e, r, p) = slot;
        if *e != epoch {
            *e = epoch;
            *r = 0;
            *p = 0;
        }
        *r += records;
        *p += reports;
    }

    /// True if the counts of `source`'s `epoch` reach `records`/`reports`.
    pub fn covers(mut self, source: Peer, epoch: u64, records: u64, reports: u64) -> bool {
        let (e, r, p) = self.slot(source);
        *e == epoch && *r >= records && *p >= reports
    }

    /// [`covers`](Self::covers) for the stream of record type `R`.
    pub fn covers_stream<R: LogRecord>(mut self, epoch: u64, records: u64, reports: u64) -> bool {
        let (e, r, p) = R::ack_slot(&mut self);
        *e == epoch && *r >= records && *p >= reports
    }
}

/// How long a finishing forwarder waits for the recorder's acknowledgement.
pub const ACK_TIMEOUT: Duration = Duration::from_secs(2);

pub(super) fn open_log_service<T: ZeroCopySend + Debug + 'static>(
    node: &Node<Svc>,
    name: &str,
    buffer: usize,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    let sname = service_name(name)?;
    open_retrying(name, Duration::from_millis(2), || {
        node.service_builder(&sname)
            .publish_subscribe::<T>()
            .max_publishers(MAX_LOG_PUBLISHERS)
            .max_subscribers(MAX_LOG_SUBSCRIBERS)
            .subscriber_max_buffer_size(buffer)
            .history_size(0)
            .enable_safe_overflow(false)
            .max_nodes(MAX_NODES)
            .open_or_create()
    })
}

fn log_node(name: &str) -> Result<Node<Svc>, IpcError> {
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::setup(format!("node name {name:?}"), e))?;
    super::user::node(&node_name, true, "node creation")
}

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
            while !had_subscriber && t0.elapsed() < limit && !super::termination_requested() {
                std::thread::sleep(Duration::from_millis(2));
                had_subscriber = service.dynamic_config().number_of_subscribers() > 0;
            }
            if !had_subscriber {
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

/// The acknowledgement entry a recorder writes, with the writer and the
/// service that keep it valid.
type AckWriter = (
    iceoryx2::port::writer::EntryHandleMut<Svc, Key, LogAck>,
    iceoryx2::port::writer::Writer<Svc, Key>,
    iceoryx2::service::port_factory::blackboard::PortFactory<Svc, Key>,
);

/// What a recorder refused: batches and reports that do not carry its
/// run's [`Nonce`] (another process publishing on the run's log services)
/// or that are implausible (a record count beyond [`BATCH`], an unknown
/// source). They are not recorded and not acknowledged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ForeignTelemetry {
    pub batches: u64,
    pub reports: u64,
}

impl ForeignTelemetry {
    /// Batches and reports together.
    pub fn total(&self) -> u64 {
        self.batches + self.reports
    }
}

/// The recorder's end: subscribers on the three log services.
pub struct TelemetrySubscriber {
    nonce: Nonce,
    foreign: core::cell::Cell<ForeignTelemetry>,
    ack: core::cell::Cell<LogAck>,
    ack_entry: Option<AckWriter>,
    _node: Node<Svc>,
    plant_service: PubSubFactory<Svc, PlantBatch, ()>,
    controller_service: PubSubFactory<Svc, ControllerBatch, ()>,
    plant: Subscriber<Svc, PlantBatch, ()>,
    controller: Subscriber<Svc, ControllerBatch, ()>,
    reports: Subscriber<Svc, ReportMsg, ()>,
    estimates: super::estimate::EstimateSubscriber,
}

impl Debug for TelemetrySubscriber {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TelemetrySubscriber")
            .finish_non_exhaustive()
    }
}

/// One received item.
#[derive(Debug)]
pub enum Received<'a> {
    Plant(&'a PlantBatch),
    Controller(&'a ControllerBatch),
    Report(&'a ReportMsg),
}

impl TelemetrySubscriber {
    /// Subscribe to the log services of run `run` of `experiment`
    /// (creating them if the loops have not yet). Cleans up dead nodes of
    /// earlier runs first.
    pub fn create(experiment: &str, run: &RunIdentity, node_name: &str) -> Result<Self, IpcError> {
        let names = ServiceNames::for_run(experiment, run.id)?;
        let node = log_node(node_name)?;
        let _ = node.try_cleanup_dead_nodes();
        let plant_service =
            open_log_service::<PlantBatch>(&node, &names.log_plant, SUBSCRIBER_BUFFER)?;
        let controller_service =
            open_log_service::<ControllerBatch>(&node, &names.log_controller, SUBSCRIBER_BUFFER)?;
        let report_service =
            open_log_service::<ReportMsg>(&node, &names.log_report, REPORT_BUFFER)?;
        fn sub(
            what: &str,
        ) -> impl Fn(iceoryx2::port::subscriber::SubscriberCreateError) -> IpcError + '_ {
            move |e| IpcError::setup(format!("subscriber on {what}"), e)
        }
        let plant = plant_service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(sub(&names.log_plant))?;
        let controller = controller_service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(sub(&names.log_controller))?;
        let reports = report_service
            .subscriber_builder()
            .buffer_size(REPORT_BUFFER)
            .create()
            .map_err(sub(&names.log_report))?;
        // The first subscriber (the recorder) acknowledges; a second one (a
        // live monitor) only reads.
        let estimates = super::estimate::EstimateSubscriber::create(&node, &names)?;
        let ack_service = open_or_create_blackboard(&node, &names.log_ack, LogAck::default())?;
        let first_ack = LogAck {
            nonce: run.nonce.0,
            ..LogAck::default()
        };
        let ack_entry = match ack_service.writer_builder().create() {
            Ok(w) => {
                let e = w
                    .entry::<LogAck>(&ENTRY)
                    .map_err(|e| IpcError::setup(format!("entry of {}", names.log_ack), e))?;
                e.update_with_copy(first_ack);
                Some((e, w, ack_service))
            }
            Err(_) => None,
        };
        Ok(Self {
            nonce: run.nonce,
            foreign: core::cell::Cell::new(ForeignTelemetry::default()),
            ack: core::cell::Cell::new(first_ack),
            ack_entry,
            _node: node,
            plant_service,
            controller_service,
            plant,
            controller,
            reports,
            estimates,
        })
    }

    /// Remove the resources of dead nodes (e.g. a killed plant's log
    /// publisher, which would otherwise stay registered). Not real-time
    /// safe.
    pub fn cleanup_dead_nodes(&self) -> super::CleanupReport {
        cleanup_dead_nodes(&self._node)
    }

    /// What was refused so far (see [`ForeignTelemetry`]).
    pub fn foreign(&self) -> ForeignTelemetry {
        self.foreign.get()
    }

    /// Publishers currently attached (plant log, controller log).
    pub fn publishers(&self) -> (usize, usize) {
        (
            self.plant_service.dynamic_config().number_of_publishers(),
            self.controller_service
                .dynamic_config()
                .number_of_publishers(),
        )
    }

    /// Hand every waiting item to `f`, plant batches first; returns how
    /// many there were.
    /// The acknowledgement is published after `f` has seen the items.
    pub fn drain(&self, mut f: impl FnMut(Received<'_>)) -> Result<usize, IpcError> {
        let mut ack = self.ack.get();
        let mut n =
            drain_batches::<PlantRecord>(&self.plant, self.nonce, &self.foreign, &mut ack, |b| {
                f(Received::Plant(b))
            })?;
        n += drain_batches::<ControllerRecord>(
            &self.controller,
            self.nonce,
            &self.foreign,
            &mut ack,
            |b| f(Received::Controller(b)),
        )?;
        while let Some(s) = self
            .reports
            .receive()
            .map_err(|e| IpcError::setup("receiving reports", e))?
        {
            let m = s.payload();
            // Only this run's loops report; anything else is counted,
            // never taken (a forged summary must not end the log).
            match m.source() {
                Some(src) if Nonce(m.nonce) == self.nonce => {
                    f(Received::Report(m));
                    ack.add(src, m.epoch, 0, 1);
                }
                _ => {
                    let mut x = self.foreign.get();
                    x.reports += 1;
                    self.foreign.set(x);
                }
            }
            n += 1;
        }
        if n > 0 {
            self.ack.set(ack);
            if let Some((e, _, _)) = &self.ack_entry {
                e.update_with_copy(ack);
            }
        }
        Ok(n)
    }
}

impl TelemetrySubscriber {
    /// Hand every waiting batch of parameter estimates to `f` (like
    /// [`drain`](Self::drain)); returns how many there were.
    pub fn drain_estimates(
        &self,
        f: impl FnMut(&super::estimate::EstimateBatch),
    ) -> Result<usize, IpcError> {
        let mut ack = self.ack.get();
        let n = drain_batches::<super::estimate::EstimateRecord>(
            &self.estimates.sub,
            self.nonce,
            &self.foreign,
            &mut ack,
            f,
        )?;
        if n > 0 {
            self.ack.set(ack);
            if let Some((e, _, _)) = &self.ack_entry {
                e.update_with_copy(ack);
            }
        }
        Ok(n)
    }
}

/// Hand every waiting batch on `sub` that carries `nonce` and a plausible
/// record count to `f` and count its records in `ack`; count the others
/// in `foreign`. Returns how many batches there were (both kinds).
pub(super) fn drain_batches<R: LogRecord>(
    sub: &Subscriber<Svc, R::Batch, ()>,
    nonce: Nonce,
    foreign: &core::cell::Cell<ForeignTelemetry>,
    ack: &mut LogAck,
    mut f: impl FnMut(&R::Batch),
) -> Result<usize, IpcError> {
    let mut n = 0;
    while let Some(s) = sub
        .receive()
        .map_err(|e| IpcError::setup(format!("receiving {} telemetry", R::SOURCE.name()), e))?
    {
        let b = s.payload();
        n += 1;
        if R::nonce(b) != nonce || R::claimed_count(b) > BATCH {
            let mut x = foreign.get();
            x.batches += 1;
            foreign.set(x);
            continue;
        }
        f(b);
        LogAck::count(R::ack_slot(ack), R::epoch(b), R::records(b).len() as u64, 0);
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contact_record_layout_and_contents() {
        use core::mem::{offset_of, size_of};
        assert_eq!(size_of::<ContactRecord>(), 8 + 5 * 8 * MAX_CONTACTS);
        assert_eq!(size_of::<ContactRecord>(), 168);
        assert_eq!(offset_of!(ContactRecord, force), 8);
        assert_eq!(
            size_of::<PlantRecord>(),
            size_of::<StateMsg>() + 48 + 168 + 8 * MAX_DOF
        );
        assert_eq!(size_of::<PlantRecord>(), 712);
        assert_eq!(offset_of!(PlantRecord, contact), 448);
        assert_eq!(offset_of!(PlantRecord, tau_ext), 616);
        let s = |active, f: f64| crate::sim::ContactState {
            active,
            penetration: if active { 1e-3 } else { -0.1 },
            force: nalgebra::Vector3::new(0.0, 0.0, f),
            normal_force: f,
            point: nalgebra::Vector3::zeros(),
        };
        // more planes than slots: the first MAX_CONTACTS are kept
        let states = [
            s(false, 0.0),
            s(true, 5.0),
            s(true, 2.0),
            s(false, 0.0),
            s(true, 9.0),
        ];
        let r = ContactRecord::of(&states);
        assert_eq!((r.count, r.active), (4, 0b0110));
        assert!(r.in_contact(1) && !r.in_contact(0) && !r.in_contact(9));
        assert_eq!(r.normal_force, [0.0, 5.0, 2.0, 0.0]);
        assert_eq!(r.force[1], [0.0, 0.0, 5.0]);
        assert_eq!(r.penetration[0], -0.1);
        assert_eq!(ContactRecord::of(&[]), ContactRecord::zeroed());
    }

    fn name(tag: &str) -> String {
        format!("telemetry_{tag}_{}", std::process::id())
    }

    #[test]
    fn every_record_and_report_reaches_a_draining_recorder_and_is_acknowledged() {
        let exp = name("finish");
        let run = RunIdentity::random();
        let (tx, rx) = mpsc::channel();
        let e2 = exp.clone();
        // The recorder's side, draining in its own thread (ports are !Send).
        let recorder = std::thread::spawn(move || {
            let sub = TelemetrySubscriber::create(&e2, &run, "recorder").unwrap();
            tx.send(()).unwrap();
            let (mut seqs, mut reports) = (Vec::new(), 0);
            let t0 = Instant::now();
            while (seqs.len() < 150 || reports < 1) && t0.elapsed() < Duration::from_secs(5) {
                sub.drain(|item| match item {
                    Received::Plant(b) => {
                        seqs.extend(PlantRecord::records(b).iter().map(|r| r.state.seq))
                    }
                    Received::Report(m) => {
                        assert_eq!(m.data(), b"hello");
                        reports += 1;
                    }
                    Received::Controller(_) => panic!("no controller records were sent"),
                })
                .unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            // Stay attached until the pipe saw the acknowledgement.
            std::thread::sleep(Duration::from_millis(50));
            (seqs, reports)
        });
        rx.recv().unwrap();
        let mut opts = TelemetryOptions::new(&exp);
        opts.run = Some(run);
        opts.wait_for_subscriber = Some(Duration::from_secs(5));
        let mut pipe = TelemetryPipe::<PlantRecord>::spawn(&opts).unwrap();
        for k in 0..150u64 {
            let mut r = PlantRecord::zeroed();
            r.state.seq = k;
            assert!(pipe.push(r));
        }
        pipe.report(ReportMsg::new(Peer::Plant, report_kind::EVENT, "x", b"hello").unwrap());
        let stats = pipe.finish();
        assert_eq!(stats.records_sent, 150);
        assert_eq!(stats.reports_sent, 1);
        assert!(stats.had_subscriber);
        assert!(stats.acknowledged, "{stats:?}");
        let (seqs, reports) = recorder.join().unwrap();
        assert_eq!(seqs, (0..150).collect::<Vec<_>>());
        assert_eq!(reports, 1);
    }

    #[test]
    fn acknowledgements_count_per_sender_epoch() {
        let mut a = LogAck::default();
        a.add(Peer::Controller, 5, 10, 0);
        a.add(Peer::Controller, 5, 3, 1);
        assert!(a.covers(Peer::Controller, 5, 13, 1));
        assert!(!a.covers(Peer::Controller, 5, 14, 1));
        assert!(!a.covers(Peer::Plant, 5, 0, 0));
        // A restarted sender starts from zero.
        a.add(Peer::Controller, 6, 2, 0);
        assert!(!a.covers(Peer::Controller, 5, 13, 1));
        assert!(a.covers(Peer::Controller, 6, 2, 0));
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

    #[test]
    fn report_names_are_cut_on_char_boundaries_and_data_must_fit() {
        let long = "é".repeat(40); // 80 bytes
        let m = ReportMsg::new(Peer::Controller, report_kind::EVENT, &long, b"").unwrap();
        assert_eq!(m.name(), "é".repeat(32));
        assert!(ReportMsg::new(Peer::Plant, 0, "x", &vec![0; REPORT_DATA_LEN + 1]).is_err());
    }
}
