//! The loops' per-tick measurements ([`PlantInstruments`],
//! [`ControllerInstruments`]: preallocated histograms and the telemetry
//! pipe) and what is sent to the recorder after a run.

use super::error::ProcessError;
use super::policy::{LoopOptions, telemetry_options};
use crate::config::Experiment;
use crate::ipc::telemetry::{
    ContactRecord, ControllerRecord, ForwarderStats, NO_COMMAND, PlantRecord, ReportMsg,
    TelemetryPipe, report_kind,
};
use crate::ipc::{CommandMsg, StateMsg};
use crate::rt::RtReport;
use crate::rt::hist::{self, LatencyHistogram, LatencyStats};

/// The plant's per-tick measurements: preallocated histograms and the
/// telemetry pipe. [`PlantInstruments::tick`] is what the loop calls once
/// per tick; it allocates nothing.
pub struct PlantInstruments {
    pub wakeup_lateness: LatencyHistogram,
    pub period: LatencyHistogram,
    pub compute: LatencyHistogram,
    pub round_trip: LatencyHistogram,
    prev_woke: Option<u64>,
    pub(super) pipe: Option<TelemetryPipe<PlantRecord>>,
}

/// One plant tick as measured.
#[derive(Debug, Clone, Copy)]
pub struct PlantTick<'a> {
    /// The state published at the end of the tick, with its `t_pub_ns`.
    pub state: &'a StateMsg,
    pub scheduled_ns: u64,
    pub woke_ns: u64,
    pub done_ns: u64,
    /// The fresh command of this tick (one answering the previous state),
    /// if any. It was applied unless the plant rejected it or is in safe
    /// mode: see `events` (a rejected command is not a missed one).
    pub applied: Option<&'a CommandMsg>,
    /// Publish time of the state that command answered.
    pub answered_pub_ns: u64,
    /// Realtime (wake-up lateness and period are meaningful).
    pub realtime: bool,
    /// [`events`](crate::safety::events) bits of the
    /// tick ([`PlantCore::last_events`]).
    pub events: u32,
    /// The true contact at the published state
    /// ([`PlantCore::contact_record`]).
    pub contact: ContactRecord,
    /// The true `τ_ext` at the published state
    /// ([`PlantCore::tau_ext_record`]).
    pub tau_ext: [f64; crate::ipc::MAX_DOF],
}

impl PlantInstruments {
    pub fn new(pipe: Option<TelemetryPipe<PlantRecord>>) -> Self {
        Self {
            wakeup_lateness: LatencyHistogram::new("wakeup_lateness"),
            period: LatencyHistogram::new("period"),
            compute: LatencyHistogram::new("plant_compute"),
            round_trip: LatencyHistogram::new("round_trip"),
            prev_woke: None,
            pipe,
        }
    }

    /// Hand state 0 (published before the first tick) to the recorder.
    pub fn initial(
        &mut self,
        state: &StateMsg,
        contact: ContactRecord,
        tau_ext: [f64; crate::ipc::MAX_DOF],
    ) {
        if let Some(p) = &mut self.pipe {
            p.push(PlantRecord {
                state: *state,
                contact,
                tau_ext,
                ..PlantRecord::zeroed()
            });
        }
    }

    /// Record one tick. Real-time safe.
    #[inline]
    pub fn tick(&mut self, t: PlantTick<'_>) {
        if t.realtime {
            self.wakeup_lateness
                .record(t.woke_ns.saturating_sub(t.scheduled_ns));
            if let Some(prev) = self.prev_woke {
                self.period.record(t.woke_ns.saturating_sub(prev));
            }
        }
        self.prev_woke = Some(t.woke_ns);
        self.compute.record(t.done_ns.saturating_sub(t.woke_ns));
        let round_trip = t
            .applied
            .map(|c| c.t_sent_ns.saturating_sub(t.answered_pub_ns));
        if let Some(rt) = round_trip {
            self.round_trip.record(rt);
        }
        if let Some(p) = &mut self.pipe {
            p.push(PlantRecord {
                state: *t.state,
                t_scheduled_ns: t.scheduled_ns,
                t_woke_ns: t.woke_ns,
                t_done_ns: t.done_ns,
                round_trip_ns: round_trip.unwrap_or(NO_COMMAND),
                answered_seq: t.applied.map_or(NO_COMMAND, |c| c.answers_seq),
                missed: t.applied.is_none() as u32,
                events: t.events,
                contact: t.contact,
                tau_ext: t.tau_ext,
            });
        }
    }

    /// The histograms in table order (realtime-only ones skipped when
    /// empty).
    pub fn histograms(&self) -> [&LatencyHistogram; 4] {
        [
            &self.wakeup_lateness,
            &self.period,
            &self.compute,
            &self.round_trip,
        ]
    }

    /// Records dropped at the telemetry ring so far.
    pub fn dropped(&self) -> u64 {
        self.pipe.as_ref().map_or(0, |p| p.dropped())
    }
}

/// The controller's per-tick measurements.
pub struct ControllerInstruments {
    pub receive_latency: LatencyHistogram,
    pub compute: LatencyHistogram,
    pub period: LatencyHistogram,
    prev_rx: Option<u64>,
    log_seq: u64,
    pub(super) pipe: Option<TelemetryPipe<ControllerRecord>>,
}

impl ControllerInstruments {
    pub fn new(pipe: Option<TelemetryPipe<ControllerRecord>>) -> Self {
        Self {
            receive_latency: LatencyHistogram::new("receive_latency"),
            compute: LatencyHistogram::new("controller_compute"),
            period: LatencyHistogram::new("controller_period"),
            prev_rx: None,
            log_seq: 0,
            pipe,
        }
    }

    /// Record one answer: `state` as received, `cmd` as published (with
    /// `t_sent_ns`), `done_ns` after publishing. Real-time safe.
    #[inline]
    pub fn tick(
        &mut self,
        state: &StateMsg,
        cmd: &CommandMsg,
        done_ns: u64,
        fill: impl FnOnce(&mut ControllerRecord),
    ) {
        let rx = cmd.t_state_received_ns;
        self.receive_latency
            .record(rx.saturating_sub(state.t_pub_ns));
        self.compute.record(cmd.t_sent_ns.saturating_sub(rx));
        if let Some(prev) = self.prev_rx {
            self.period.record(rx.saturating_sub(prev));
        }
        self.prev_rx = Some(rx);
        if let Some(p) = &mut self.pipe {
            let mut rec = ControllerRecord {
                log_seq: self.log_seq,
                cmd: *cmd,
                t_state_pub_ns: state.t_pub_ns,
                t_done_ns: done_ns,
                state_flags: state.flags,
                ..ControllerRecord::zeroed()
            };
            fill(&mut rec);
            p.push(rec);
        }
        self.log_seq += 1;
    }

    pub fn histograms(&self) -> [&LatencyHistogram; 3] {
        [&self.receive_latency, &self.compute, &self.period]
    }
}

pub(super) fn stats_of<'a>(
    hs: impl IntoIterator<Item = &'a LatencyHistogram>,
) -> Vec<(&'static str, LatencyStats)> {
    hs.into_iter()
        .filter(|h| !h.is_empty())
        .map(|h| (h.name(), h.stats()))
        .collect()
}

/// After the loop: send the RT settings, histograms and summary to the
/// recorder, then flush and stop the forwarder.
pub(super) fn finish_pipe<'a, R: crate::ipc::telemetry::LogRecord>(
    pipe: Option<TelemetryPipe<R>>,
    rt: &Option<RtReport>,
    hists: impl IntoIterator<Item = &'a LatencyHistogram>,
    summary: serde_json::Value,
) -> ForwarderStats {
    let Some(pipe) = pipe else {
        return ForwarderStats::default();
    };
    let src = R::SOURCE;
    let send = |kind, name: &str, data: &[u8]| match ReportMsg::new(src, kind, name, data) {
        Ok(m) => pipe.report(m),
        Err(e) => eprintln!("{}: warning: {e}", src.name()),
    };
    if let Some(r) = rt {
        let v = serde_json::to_vec(r).unwrap_or_default();
        send(report_kind::RT_SETTINGS, "realtime", &v);
    }
    for h in hists {
        if !h.is_empty() {
            send(
                report_kind::HISTOGRAM,
                h.name(),
                &hist::encode_v2(h.histogram()),
            );
        }
    }
    send(
        report_kind::SUMMARY,
        "summary",
        &serde_json::to_vec(&summary).unwrap_or_default(),
    );
    pipe.finish()
}

pub(super) fn telemetry<R: crate::ipc::telemetry::LogRecord>(
    exp: &Experiment,
    opts: &LoopOptions,
) -> Result<TelemetryPipe<R>, ProcessError> {
    Ok(TelemetryPipe::spawn(&telemetry_options(exp, opts))?)
}
