//! [`TelemetrySubscriber`]: the recorder's end, a [`LogSubscriber`] per
//! record stream plus the reports, and the acknowledgement it writes.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::records::*;
use super::report::*;
use super::service::*;
use crate::ipc::endpoint::{cleanup_dead_nodes, open_or_create_blackboard};
use crate::ipc::error::IpcError;
use crate::ipc::estimate::{EstimateBatch, EstimateRecord};
use crate::ipc::names::{ENTRY, Key, ServiceNames, Svc};
use crate::ipc::run::{Nonce, RunIdentity};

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
    plant: LogSubscriber<PlantRecord>,
    controller: LogSubscriber<ControllerRecord>,
    reports: Subscriber<Svc, ReportMsg, ()>,
    estimates: LogSubscriber<EstimateRecord>,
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

/// A subscriber on the log service of the record type `R`, with its
/// service: the recorder's end of one stream (plant, controller, the
/// parameter estimates of [`crate::ipc::estimate`]).
pub struct LogSubscriber<R: LogRecord> {
    service: PubSubFactory<Svc, R::Batch, ()>,
    sub: Subscriber<Svc, R::Batch, ()>,
}

impl<R: LogRecord> Debug for LogSubscriber<R> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LogSubscriber")
            .field("source", &R::SOURCE)
            .finish_non_exhaustive()
    }
}

impl<R: LogRecord> LogSubscriber<R> {
    /// Subscribe to `R`'s log service of the experiment named by `names`
    /// (creating the service if no loop has yet).
    pub fn create(node: &Node<Svc>, names: &ServiceNames) -> Result<Self, IpcError> {
        let name = R::service(names);
        let service = open_log_service::<R::Batch>(node, name, SUBSCRIBER_BUFFER)?;
        let sub = service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| IpcError::setup(format!("subscriber on {name}"), e))?;
        Ok(Self { service, sub })
    }

    /// Publishers currently attached to the service.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Hand every waiting batch that carries `nonce` and a plausible
    /// record count to `f` and count its records in `ack`; count the
    /// others in `foreign`. Returns how many batches there were (both
    /// kinds).
    pub fn drain(
        &self,
        nonce: Nonce,
        foreign: &core::cell::Cell<ForeignTelemetry>,
        ack: &mut LogAck,
        mut f: impl FnMut(&R::Batch),
    ) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(s) = self
            .sub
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
}

impl TelemetrySubscriber {
    /// Subscribe to the log services of run `run` of `experiment`
    /// (creating them if the loops have not yet); only batches and reports
    /// with the run's nonce are taken. Cleans up dead nodes of earlier
    /// runs first.
    pub fn create(experiment: &str, run: &RunIdentity, node_name: &str) -> Result<Self, IpcError> {
        let names = ServiceNames::for_run(experiment, run.id)?;
        let node = log_node(node_name)?;
        let _ = node.try_cleanup_dead_nodes();
        let plant = LogSubscriber::create(&node, &names)?;
        let controller = LogSubscriber::create(&node, &names)?;
        let report_service =
            open_log_service::<ReportMsg>(&node, &names.log_report, REPORT_BUFFER)?;
        let reports = report_service
            .subscriber_builder()
            .buffer_size(REPORT_BUFFER)
            .create()
            .map_err(|e| IpcError::setup(format!("subscriber on {}", names.log_report), e))?;
        // The first subscriber (the recorder) acknowledges; a second one (a
        // live monitor) only reads.
        let estimates = LogSubscriber::create(&node, &names)?;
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
            plant,
            controller,
            reports,
            estimates,
        })
    }

    /// Remove the resources of dead nodes (e.g. a killed plant's log
    /// publisher, which would otherwise stay registered). Not real-time
    /// safe.
    pub fn cleanup_dead_nodes(&self) -> crate::ipc::CleanupReport {
        cleanup_dead_nodes(&self._node)
    }

    /// What was refused so far (see [`ForeignTelemetry`]).
    pub fn foreign(&self) -> ForeignTelemetry {
        self.foreign.get()
    }

    /// Publishers currently attached (plant log, controller log).
    pub fn publishers(&self) -> (usize, usize) {
        (self.plant.publishers(), self.controller.publishers())
    }

    /// Hand every waiting item to `f`, plant batches first; returns how
    /// many there were.
    /// The acknowledgement is published after `f` has seen the items.
    pub fn drain(&self, mut f: impl FnMut(Received<'_>)) -> Result<usize, IpcError> {
        let mut ack = self.ack.get();
        let (nonce, foreign) = (self.nonce, &self.foreign);
        let mut n = self
            .plant
            .drain(nonce, foreign, &mut ack, |b| f(Received::Plant(b)))?;
        n += self
            .controller
            .drain(nonce, foreign, &mut ack, |b| f(Received::Controller(b)))?;
        while let Some(s) = self
            .reports
            .receive()
            .map_err(|e| IpcError::setup("receiving reports", e))?
        {
            let m = s.payload();
            // Only this run's loops report; anything else is counted,
            // never taken (a forged summary must not end the log).
            match m.source() {
                Some(src) if Nonce(m.nonce) == nonce => {
                    f(Received::Report(m));
                    ack.add(src, m.epoch, 0, 1);
                }
                _ => {
                    let mut x = foreign.get();
                    x.reports += 1;
                    foreign.set(x);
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
    pub fn drain_estimates(&self, f: impl FnMut(&EstimateBatch)) -> Result<usize, IpcError> {
        let mut ack = self.ack.get();
        let n = self
            .estimates
            .drain(self.nonce, &self.foreign, &mut ack, f)?;
        if n > 0 {
            self.ack.set(ack);
            if let Some((e, _, _)) = &self.ack_entry {
                e.update_with_copy(ack);
            }
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::time::{Duration, Instant};

    use super::super::pipe::{TelemetryOptions, TelemetryPipe};
    use super::*;
    use crate::ipc::messages::Peer;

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
}
