//! The plant and controller processes: [`PlantCore`] / [`ControllerCore`]
//! wrapped with iceoryx2 transport, the periodic clock (realtime) or the
//! answer-wait (lockstep), and real-time scheduling.
//!
//! Start-up handshake: the plant publishes state 0 and waits (up to
//! [`STARTUP_TIMEOUT_NS`]) for a command answering it; only then does its
//! clock start, so neither process needs to be started first.

use std::time::Duration;

use thiserror::Error;

use super::core::{ControllerCore, PlantCore, Summary};
use crate::config::{BuildError, ClockMode, Experiment, WaitKind};
use crate::ipc::telemetry::{
    ControllerRecord, DEFAULT_RING_CAPACITY, ForwarderStats, NO_COMMAND, Overflow, PlantRecord,
    ReportMsg, TelemetryOptions, TelemetryPipe, report_kind,
};
use crate::ipc::{CommandMsg, Endpoint, IpcError, StateMsg, WaitOutcome};
use crate::rt::hist::{self, LatencyHistogram, LatencyStats};
use crate::rt::{self, RtError, RtReport, RtSettings, WaitStrategy, now_ns};

/// How long either side waits for its peer to appear.
pub const STARTUP_TIMEOUT_NS: u64 = 10_000_000_000;
/// Lockstep: how long the plant waits for one answer before giving up.
pub const LOCKSTEP_ANSWER_TIMEOUT_NS: u64 = 2_000_000_000;
/// How many periods without a state make the controller give up on the
/// plant (at least [`PLANT_SILENCE_MIN_NS`]).
pub const PLANT_SILENCE_PERIODS: u64 = 200;
pub const PLANT_SILENCE_MIN_NS: u64 = 500_000_000;

/// Failures of a loop process.
#[derive(Debug, Error)]
pub enum ProcessError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("real-time settings: {0}")]
    Rt(#[from] RtError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("no controller answered within {} s (is `torqueloop controller` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoController { experiment: String },
    #[error("no plant published within {} s (is `torqueloop plant` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoPlant { experiment: String },
    #[error("the controller stopped answering at tick {tick} (lockstep waits at most {} ms)", LOCKSTEP_ANSWER_TIMEOUT_NS / 1_000_000)]
    ControllerLost { tick: u64 },
    #[error("the plant went silent after state {last_seq}: no state for {silent_ms} ms")]
    PlantLost { last_seq: u64, silent_ms: u64 },
}

/// What a loop process did, for its summary.
#[derive(Debug)]
pub struct PlantOutcome {
    pub summary: Summary,
    /// The run was cut short by SIGINT/SIGTERM.
    pub interrupted: bool,
    pub rt: Option<RtReport>,
    /// The loop's histograms (name, statistics), in table order.
    pub histograms: Vec<(&'static str, LatencyStats)>,
    /// Realtime: ticks whose wake-up came after the next deadline.
    pub overruns: u64,
    pub telemetry: ForwarderStats,
}

#[derive(Debug)]
pub struct ControllerOutcome {
    pub ticks: u64,
    pub interrupted: bool,
    pub rt: Option<RtReport>,
    pub histograms: Vec<(&'static str, LatencyStats)>,
    pub telemetry: ForwarderStats,
}

/// Options of the loop processes beyond the experiment.
#[derive(Debug, Clone, Default)]
pub struct LoopOptions {
    /// Wait (this long at most) for the recorder to subscribe before the
    /// first tick, so the log misses nothing.
    pub wait_for_recorder: Option<Duration>,
}

/// The plant's per-tick measurements: preallocated histograms and the
/// telemetry pipe. [`PlantInstruments::tick`] is what the loop calls once
/// per tick; it allocates nothing.
pub struct PlantInstruments {
    pub wakeup_lateness: LatencyHistogram,
    pub period: LatencyHistogram,
    pub compute: LatencyHistogram,
    pub round_trip: LatencyHistogram,
    prev_woke: Option<u64>,
    pipe: Option<TelemetryPipe<PlantRecord>>,
}

/// One plant tick as measured.
#[derive(Debug, Clone, Copy)]
pub struct PlantTick<'a> {
    /// The state published at the end of the tick, with its `t_pub_ns`.
    pub state: &'a StateMsg,
    pub scheduled_ns: u64,
    pub woke_ns: u64,
    pub done_ns: u64,
    /// The command applied in this tick, if one answered the state.
    pub applied: Option<&'a CommandMsg>,
    /// Publish time of the state that command answered.
    pub answered_pub_ns: u64,
    /// Realtime (wake-up lateness and period are meaningful).
    pub realtime: bool,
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
    pub fn initial(&mut self, state: &StateMsg) {
        if let Some(p) = &mut self.pipe {
            p.push(PlantRecord {
                state: *state,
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
                events: 0,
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
    pipe: Option<TelemetryPipe<ControllerRecord>>,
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
    pub fn tick(&mut self, state: &StateMsg, cmd: &CommandMsg, done_ns: u64, manipulability: f64) {
        let rx = cmd.t_state_received_ns;
        self.receive_latency
            .record(rx.saturating_sub(state.t_pub_ns));
        self.compute.record(cmd.t_sent_ns.saturating_sub(rx));
        if let Some(prev) = self.prev_rx {
            self.period.record(rx.saturating_sub(prev));
        }
        self.prev_rx = Some(rx);
        if let Some(p) = &mut self.pipe {
            p.push(ControllerRecord {
                log_seq: self.log_seq,
                cmd: *cmd,
                t_state_pub_ns: state.t_pub_ns,
                t_done_ns: done_ns,
                manipulability,
                state_flags: state.flags,
                reserved: 0,
            });
        }
        self.log_seq += 1;
    }

    pub fn histograms(&self) -> [&LatencyHistogram; 3] {
        [&self.receive_latency, &self.compute, &self.period]
    }
}

fn stats_of<'a>(
    hs: impl IntoIterator<Item = &'a LatencyHistogram>,
) -> Vec<(&'static str, LatencyStats)> {
    hs.into_iter()
        .filter(|h| !h.is_empty())
        .map(|h| (h.name(), h.stats()))
        .collect()
}

/// After the loop: send the RT settings, histograms and summary to the
/// recorder, then flush and stop the forwarder.
fn finish_pipe<'a, R: crate::ipc::telemetry::LogRecord>(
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

fn telemetry<R: crate::ipc::telemetry::LogRecord>(
    exp: &Experiment,
    opts: &LoopOptions,
) -> Result<TelemetryPipe<R>, ProcessError> {
    let mut t = TelemetryOptions::new(&exp.name);
    t.wait_for_subscriber = opts.wait_for_recorder;
    // Lockstep has no deadline: wait for the recorder rather than drop.
    t.overflow = match exp.clock {
        ClockMode::Lockstep => Overflow::Block {
            max_wait_ns: 2_000_000_000,
        },
        ClockMode::Realtime => Overflow::Drop,
    };
    // At least 1.5 s of records, whatever the rate.
    t.ring_capacity = ((exp.rate_hz * 1.5) as usize).max(DEFAULT_RING_CAPACITY);
    Ok(TelemetryPipe::spawn(&t)?)
}

fn rt_settings(exp: &Experiment, core: Option<usize>, priority: i32) -> RtSettings {
    let r = &exp.realtime;
    RtSettings::control_loop(core, priority, r.lock_memory, r.dma_latency)
}

/// The wait strategy of the controller in this experiment.
pub fn controller_wait(exp: &Experiment) -> WaitStrategy {
    match exp.realtime.wait {
        WaitKind::Event => WaitStrategy::Event,
        WaitKind::Spin => WaitStrategy::Spin,
        WaitKind::Hybrid => WaitStrategy::Hybrid {
            margin_ns: (exp.realtime.hybrid_margin_us * 1e3) as u64,
        },
    }
}

/// Runs the plant side of `exp` until its last tick (or SIGINT/SIGTERM).
pub fn run_plant(exp: &Experiment, opts: &LoopOptions) -> Result<PlantOutcome, ProcessError> {
    let realtime = exp.clock == ClockMode::Realtime;
    let ep = Endpoint::builder(&exp.name)
        .node_name("plant")
        .events(true)
        .create()?;
    let (states, commands) = ep.plant_ports()?;
    let mut core = PlantCore::new(exp, 0.0);
    // The forwarder thread must exist before the RT settings, so it
    // inherits neither SCHED_FIFO nor the pinning.
    let pipe = telemetry::<PlantRecord>(exp, opts)?;
    let mut ins = PlantInstruments::new(Some(pipe));
    let rt = if realtime {
        Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.plant_core,
            exp.realtime.priority,
        ))?)
    } else {
        None
    };
    let finish = |core: &PlantCore,
                  mut ins: PlantInstruments,
                  rt: Option<RtReport>,
                  interrupted,
                  overruns| {
        let summary = core.summary();
        let histograms = stats_of(ins.histograms());
        let json = serde_json::json!({
            "ticks": summary.ticks,
            "missed_commands": summary.missed_commands,
            "saturated_ticks": summary.saturated_ticks,
            "non_finite_commands": summary.non_finite_commands,
            "overruns": overruns,
            "interrupted": interrupted,
            "telemetry_ring_dropped": ins.dropped(),
        });
        let pipe = ins.pipe.take();
        let telemetry = finish_pipe(pipe, &rt, ins.histograms(), json);
        PlantOutcome {
            summary,
            interrupted,
            rt,
            histograms,
            overruns,
            telemetry,
        }
    };
    // Handshake: offer state 0 until a controller answers it.
    let start = now_ns();
    let mut t_pub0;
    let first = loop {
        t_pub0 = states.publish_now(core.state())?;
        match commands.wait_for_answer_timeout(0, WaitStrategy::Event, 20_000_000) {
            WaitOutcome::Received(c) => break c,
            WaitOutcome::Terminated => return Ok(finish(&core, ins, rt, true, 0)),
            WaitOutcome::Timeout if now_ns() - start > STARTUP_TIMEOUT_NS => {
                return Err(ProcessError::NoController {
                    experiment: exp.name.clone(),
                });
            }
            WaitOutcome::Timeout => {}
        }
    };
    let mut s0 = *core.state();
    s0.t_pub_ns = t_pub0;
    ins.initial(&s0);
    let mut prev_pub = t_pub0;
    let mut interrupted = false;
    let mut overruns = 0;
    let mut pending = Some(first);
    if realtime {
        let mut clock = rt::PeriodicClock::new(exp.period_ns);
        for k in 0..exp.ticks {
            let w = clock.wait_next();
            let seq = core.state().seq;
            let cmd = pending.take().or_else(|| commands.try_receive_answer(seq));
            core.tick(cmd.as_ref(), 0);
            let last = k + 1 == exp.ticks || crate::ipc::termination_requested();
            if last {
                interrupted = k + 1 != exp.ticks;
                core.mark_final();
            }
            let mut s = *core.state();
            s.t_pub_ns = states.publish_now(&s)?;
            let applied = cmd.as_ref().filter(|_| !core.last_missed());
            ins.tick(PlantTick {
                state: &s,
                scheduled_ns: w.scheduled_ns,
                woke_ns: w.woke_ns,
                done_ns: now_ns(),
                applied,
                answered_pub_ns: prev_pub,
                realtime: true,
            });
            prev_pub = s.t_pub_ns;
            if last {
                break;
            }
        }
        overruns = clock.overruns();
    } else {
        for k in 0..exp.ticks {
            let seq = core.state().seq;
            let waited = now_ns();
            let cmd = match pending.take() {
                Some(c) => c,
                None => match commands.wait_for_answer_timeout(
                    seq,
                    WaitStrategy::Event,
                    LOCKSTEP_ANSWER_TIMEOUT_NS,
                ) {
                    WaitOutcome::Received(c) => c,
                    WaitOutcome::Timeout => return Err(ProcessError::ControllerLost { tick: seq }),
                    WaitOutcome::Terminated => {
                        interrupted = true;
                        // Re-publish state `seq` marked final so the
                        // controller stops; the recorder already has it and
                        // ignores the repeat (the log stays incomplete).
                        states.publish_now(core.mark_final())?;
                        break;
                    }
                },
            };
            let woke = now_ns();
            core.tick(Some(&cmd), 0);
            if k + 1 == exp.ticks {
                core.mark_final();
            }
            let mut s = *core.state();
            s.t_pub_ns = states.publish_now(&s)?;
            ins.tick(PlantTick {
                state: &s,
                scheduled_ns: waited,
                woke_ns: woke,
                done_ns: now_ns(),
                applied: Some(&cmd),
                answered_pub_ns: prev_pub,
                realtime: false,
            });
            prev_pub = s.t_pub_ns;
        }
    }
    // Give the controller a moment to read the final state before the
    // services go away with this process.
    std::thread::sleep(Duration::from_millis(20));
    Ok(finish(&core, ins, rt, interrupted, overruns))
}

/// Runs the controller side of `exp` until the plant's final state (or
/// SIGINT/SIGTERM, or the plant falls silent).
pub fn run_controller(
    exp: &Experiment,
    opts: &LoopOptions,
) -> Result<ControllerOutcome, ProcessError> {
    let realtime = exp.clock == ClockMode::Realtime;
    let strategy = if realtime {
        controller_wait(exp)
    } else {
        WaitStrategy::Event
    };
    let ep = Endpoint::builder(&exp.name)
        .node_name("controller")
        .events(true)
        .create()?;
    let (states, commands) = ep.controller_ports()?;
    let mut core = ControllerCore::new(exp.build_controller()?);
    let pipe = telemetry::<ControllerRecord>(exp, opts)?;
    let mut ins = ControllerInstruments::new(Some(pipe));
    let rt = if realtime {
        Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.controller_core,
            exp.realtime.priority - 1,
        ))?)
    } else {
        None
    };
    let silence = (exp.period_ns * PLANT_SILENCE_PERIODS).max(PLANT_SILENCE_MIN_NS);
    let mut last_seq = None::<u64>;
    let mut last_rx = now_ns();
    let mut expected = now_ns();
    let mut ticks = 0;
    let mut interrupted = false;
    let mut failure = None;
    loop {
        let limit = if last_seq.is_some() {
            silence
        } else {
            STARTUP_TIMEOUT_NS
        };
        match states.wait(strategy, expected, last_rx.saturating_add(limit)) {
            WaitOutcome::Received(s) => {
                let t_rx = now_ns();
                if last_seq.is_some_and(|l| s.seq <= l) {
                    // A repeat of an answered state (the handshake or the
                    // final re-publish): answer nothing new.
                    if s.is_final() {
                        break;
                    }
                    continue;
                }
                let cmd = core.answer(&s, t_rx);
                cmd.t_sent_ns = commands.publish_now(cmd)?;
                let cmd = *cmd;
                let done = now_ns();
                ins.tick(&s, &cmd, done, core.output().manipulability);
                ticks += 1;
                last_seq = Some(s.seq);
                last_rx = t_rx;
                expected = s.t_pub_ns + exp.period_ns;
                if s.is_final() {
                    break;
                }
            }
            WaitOutcome::Timeout => {
                failure = Some(match last_seq {
                    None => ProcessError::NoPlant {
                        experiment: exp.name.clone(),
                    },
                    Some(l) => ProcessError::PlantLost {
                        last_seq: l,
                        silent_ms: (now_ns() - last_rx) / 1_000_000,
                    },
                });
                break;
            }
            WaitOutcome::Terminated => {
                interrupted = true;
                break;
            }
        }
    }
    let histograms = stats_of(ins.histograms());
    let pipe = ins.pipe.take();
    let telemetry = finish_pipe(
        pipe,
        &rt,
        ins.histograms(),
        serde_json::json!({ "ticks": ticks, "interrupted": interrupted }),
    );
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(ControllerOutcome {
        ticks,
        interrupted,
        rt,
        histograms,
        telemetry,
    })
}
