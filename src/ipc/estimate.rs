//! The controller's parameter estimates on their own log service,
//! `torqueloop/<exp>/<run>/log/estimate`.
//!
//! A control law that estimates inertial parameters online (`law =
//! "adaptive"`) publishes one [`EstimateRecord`] per answered state: the
//! estimate its torque used, its error signal and the state's `q`. The
//! record travels like the other telemetry ([`super::telemetry`]: a
//! preallocated ring in the real-time thread, batches of
//! [`BATCH`](super::telemetry::BATCH) from the forwarder thread,
//! acknowledged by the recorder), on a service of its own so that the
//! controller's [`ControllerRecord`](super::ControllerRecord) keeps its
//! size for the laws without an estimate. Only a controller whose law has
//! an estimate opens the service for publishing; the recorder always
//! subscribes (a [`LogSubscriber`](super::telemetry::LogSubscriber) of
//! [`EstimateRecord`]s).

use iceoryx2::prelude::ZeroCopySend;

use super::messages::{MAX_DOF, Peer};
use super::names::ServiceNames;
use super::run::Nonce;
use super::telemetry::records::{BATCH, LogAck, LogRecord};

/// Estimated parameters a record holds: 10 inertial parameters for each of
/// up to [`MAX_DOF`] bodies.
pub const MAX_ESTIMATED_PARAMETERS: usize = 10 * MAX_DOF;

/// One controller answer of a law with a parameter estimate. Plain old
/// data without padding (1 184 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("torqueloop::EstimateRecord")]
pub struct EstimateRecord {
    /// 0, 1, 2, ... per controller process (gaps = lost records).
    pub log_seq: u64,
    /// `seq` of the state the answer belongs to.
    pub answers_seq: u64,
    /// When the controller published the command [ns, `CLOCK_MONOTONIC`].
    pub t_sent_ns: u64,
    /// Entries of `estimate` in use.
    pub count: u32,
    /// Entries of `sliding` and `q` in use.
    pub dof: u32,
    /// The estimate the answer's torque used (`â_k`).
    pub estimate: [f64; MAX_ESTIMATED_PARAMETERS],
    /// The law's error signal at the state (Slotine–Li: `s = q̃̇ + Λ q̃`).
    pub sliding: [f64; MAX_DOF],
    /// The measured `q` of the state.
    pub q: [f64; MAX_DOF],
}

impl EstimateRecord {
    pub const fn zeroed() -> Self {
        Self {
            log_seq: 0,
            answers_seq: 0,
            t_sent_ns: 0,
            count: 0,
            dof: 0,
            estimate: [0.0; MAX_ESTIMATED_PARAMETERS],
            sliding: [0.0; MAX_DOF],
            q: [0.0; MAX_DOF],
        }
    }

    /// The estimate in use.
    pub fn estimate(&self) -> &[f64] {
        &self.estimate[..(self.count as usize).min(MAX_ESTIMATED_PARAMETERS)]
    }

    /// The error signal in use.
    pub fn sliding(&self) -> &[f64] {
        &self.sliding[..(self.dof as usize).min(MAX_DOF)]
    }

    /// The joint positions in use.
    pub fn q(&self) -> &[f64] {
        &self.q[..(self.dof as usize).min(MAX_DOF)]
    }
}

impl Default for EstimateRecord {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// A batch of up to [`BATCH`] estimate records, as published.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("torqueloop::EstimateBatch")]
pub struct EstimateBatch {
    /// Creation time of the sending pipe (`CLOCK_MONOTONIC` ns).
    pub epoch: u64,
    pub count: u32,
    pub reserved: u32,
    /// The run's [`Nonce`] (see [`super::run`]).
    pub nonce: [u64; 2],
    pub records: [EstimateRecord; BATCH],
}

impl Default for EstimateBatch {
    fn default() -> Self {
        Self {
            epoch: 0,
            count: 0,
            reserved: 0,
            nonce: [0; 2],
            records: [EstimateRecord::zeroed(); BATCH],
        }
    }
}

impl LogRecord for EstimateRecord {
    type Batch = EstimateBatch;
    const SOURCE: Peer = Peer::Controller;

    fn service(names: &ServiceNames) -> &str {
        &names.log_estimate
    }

    #[inline]
    fn push(batch: &mut EstimateBatch, rec: Self) -> bool {
        let n = batch.count as usize;
        if n >= BATCH {
            return false;
        }
        batch.records[n] = rec;
        batch.count += 1;
        true
    }

    fn records(batch: &EstimateBatch) -> &[Self] {
        &batch.records[..(batch.count as usize).min(BATCH)]
    }

    fn clear(batch: &mut EstimateBatch) {
        batch.count = 0;
    }

    fn set_epoch(batch: &mut EstimateBatch, epoch: u64) {
        batch.epoch = epoch;
    }

    fn epoch(batch: &EstimateBatch) -> u64 {
        batch.epoch
    }

    fn set_nonce(batch: &mut EstimateBatch, nonce: Nonce) {
        batch.nonce = nonce.0;
    }

    fn nonce(batch: &EstimateBatch) -> Nonce {
        Nonce(batch.nonce)
    }

    fn claimed_count(batch: &EstimateBatch) -> usize {
        batch.count as usize
    }

    fn ack_slot(ack: &mut LogAck) -> (&mut u64, &mut u64, &mut u64) {
        (
            &mut ack.estimate_epoch,
            &mut ack.estimate_records,
            &mut ack.estimate_reports,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_record_has_no_padding() {
        let fields = 3 * 8 + 2 * 4 + 8 * (MAX_ESTIMATED_PARAMETERS + 2 * MAX_DOF);
        assert_eq!(core::mem::size_of::<EstimateRecord>(), fields);
        assert_eq!(fields, 1184);
    }

    #[test]
    fn the_estimate_stream_is_acknowledged_apart_from_the_controller_records() {
        let mut a = LogAck::default();
        LogAck::count(EstimateRecord::ack_slot(&mut a), 7, 5, 0);
        assert!(a.covers_stream::<EstimateRecord>(7, 5, 0));
        assert!(!a.covers_stream::<super::super::ControllerRecord>(7, 5, 0));
        assert!(!a.covers(Peer::Controller, 7, 5, 0));
    }
}
