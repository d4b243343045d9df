//! The records the loops log (one per tick: [`PlantRecord`],
//! [`ControllerRecord`]), the [`LogRecord`] trait of a record type that
//! travels in batches of [`BATCH`] on its own log service, and the
//! recorder's acknowledgement of each stream ([`LogAck`]).

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::ipc::messages::{CommandMsg, MAX_DOF, Peer, StateMsg};
use crate::ipc::names::ServiceNames;
use crate::ipc::run::Nonce;

/// Records per published batch.
pub const BATCH: usize = 64;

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

/// What the recorder has taken so far, per source and sender epoch: a
/// blackboard `torqueloop/<exp>/<run>/log/ack` written by the recorder's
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
    /// ([`crate::ipc::estimate::EstimateRecord`]).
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
    pub(in crate::ipc) fn add(&mut self, source: Peer, epoch: u64, records: u64, reports: u64) {
        Self::count(self.slot(source), epoch, records, reports);
    }

    /// Count into one stream's counters (a new epoch restarts them).
    pub(in crate::ipc) fn count(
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
        // Epochs and counts come from shared memory (batches, reports):
        // saturate rather than wrap or panic.
        *r = r.saturating_add(records);
        *p = p.saturating_add(reports);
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
}
