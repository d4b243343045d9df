//! The plant and controller processes: [`PlantCore`] / [`ControllerCore`]
//! wrapped with iceoryx2 transport, the periodic clock (realtime) or the
//! answer-wait (lockstep), and real-time scheduling.
//!
//! [`PlantLoop`] and [`ControllerLoop`] own a process's ports, core, peer
//! monitor and instruments; their `step` is one tick of the real loop
//! (what `tests/alloc_loop.rs` checks for allocations). [`run_plant`] and
//! [`run_controller`] set up, apply the real-time settings, call `step`
//! until the run is over, and finish. Realtime and lockstep plants differ
//! only in how a tick's command is awaited ([`CommandWait`]).
//!
//! Start-up handshake: the plant publishes state 0 and waits (up to
//! [`STARTUP_TIMEOUT_NS`]) for a command answering it; only then does its
//! clock start, so neither process needs to be started first. Every state
//! carries the plant's [`Handshake`] (experiment, rate, DOF, model
//! fingerprint), which the controller checks before answering.
//!
//! Faults: the plant's watchdog and safe mode live in
//! [`Supervisor`](crate::safety::Supervisor), run by [`PlantCore`]; each
//! loop has a [`PeerMonitor`] thread for iceoryx2 dead-node detection of its
//! peer (off the real-time path; the loop reads one atomic per tick).

use std::time::Duration;

use thiserror::Error;

use super::core::{ControllerCore, PlantCore, PlantSetup, Summary, handshake_of};
use crate::config::{BuildError, ClockMode, Experiment};
use crate::ipc::telemetry::{
    ContactRecord, ControllerRecord, DEFAULT_RING_CAPACITY, ForwarderStats, NO_COMMAND, Overflow,
    PlantRecord, ReportMsg, TelemetryOptions, TelemetryPipe, report_kind,
};
use crate::ipc::{
    CommandMsg, CommandPublisher, CommandSubscriber, Endpoint, Handshake, IpcError,
    PROTOCOL_VERSION, Peer, PeerMonitor, Refusal, RunId, RunIdentity, StateMsg, StatePublisher,
    StateSubscriber, WaitOutcome,
};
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
    #[error(
        "no controller attached to experiment {experiment:?} within {waited_s} s: start one for it (`torqueloop controller --config EXP.toml`, or your own client: docs/PROTOCOL.md)"
    )]
    NoController { experiment: String, waited_s: f64 },
    #[error("no plant published within {} s (is `torqueloop plant` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoPlant { experiment: String },
    #[error("the controller stopped answering at tick {tick} (lockstep waits at most {} ms)", LOCKSTEP_ANSWER_TIMEOUT_NS / 1_000_000)]
    ControllerLost { tick: u64 },
    #[error(
        "the controller's process died at tick {tick} (iceoryx2 dead-node detection); a lockstep plant cannot go on without it"
    )]
    ControllerDied { tick: u64 },
    #[error("the plant went silent after state {last_seq}: no state for {silent_ms} ms")]
    PlantLost { last_seq: u64, silent_ms: u64 },
    #[error("the plant's process died {}(iceoryx2 dead-node detection, {silent_ms} ms after its last state)", after_state(*last_seq))]
    PlantDied {
        last_seq: Option<u64>,
        silent_ms: u64,
    },
    #[error("the plant exited {}without its final state ({silent_ms} ms after its last state)", after_state(*last_seq))]
    PlantLeft {
        last_seq: Option<u64>,
        silent_ms: u64,
    },
    #[error(
        "refusing the plant of experiment {experiment:?}: it speaks torqueloop protocol version {plant}, this controller version {controller}. Use a controller (client library) built for protocol version {plant}, or a plant built for version {controller}."
    )]
    ProtocolMismatch {
        experiment: String,
        plant: u32,
        controller: u32,
    },
    #[error(
        "refusing the plant of experiment {experiment:?}: it has {plant} DOF, this controller {controller}. Attach a controller for the plant's robot."
    )]
    DofMismatch {
        experiment: String,
        plant: u32,
        controller: u32,
    },
    #[error(
        "the plant refused the controller's command at tick {tick}: {}; a lockstep plant cannot go on without a controller it accepts",
        refusal
    )]
    ControllerRefused { tick: u64, refusal: Refusal },
    #[error("{}", mismatch_message(experiment, file, plant, expected, *declared_mismatch))]
    HandshakeMismatch {
        experiment: String,
        /// The controller's experiment file.
        file: String,
        plant: Handshake,
        expected: Handshake,
        declared_mismatch: bool,
    },
}

impl ProcessError {
    /// The peer process died, left or fell silent (exit code 4 of the loop
    /// commands).
    pub fn is_peer_lost(&self) -> bool {
        matches!(
            self,
            ProcessError::ControllerLost { .. }
                | ProcessError::ControllerDied { .. }
                | ProcessError::PlantLost { .. }
                | ProcessError::PlantDied { .. }
                | ProcessError::PlantLeft { .. }
        )
    }

    /// The two sides run different configurations (exit code 2).
    pub fn is_config_mismatch(&self) -> bool {
        if let ProcessError::Ipc(e) = self
            && e.is_bad_input()
        {
            return true;
        }
        matches!(
            self,
            ProcessError::HandshakeMismatch { .. }
                | ProcessError::ProtocolMismatch { .. }
                | ProcessError::DofMismatch { .. }
                | ProcessError::ControllerRefused { .. }
        )
    }
}

fn after_state(last_seq: Option<u64>) -> String {
    last_seq.map_or_else(
        || "before sending a state ".into(),
        |s| format!("after state {s} "),
    )
}

fn mismatch_message(
    experiment: &str,
    file: &str,
    plant: &Handshake,
    expected: &Handshake,
    declared_mismatch: bool,
) -> String {
    let note = if declared_mismatch {
        "\n  (this experiment gives the controller a deliberately different model; that is \
         allowed, but the plant must still run the plant model the experiment defines)"
    } else {
        ""
    };
    format!(
        "refusing the plant of experiment {experiment:?}: it differs in {}.\n  \
         plant:      {}\n  controller: {} (expected from {file}){note}\n  \
         Start both sides from the same experiment file (or give different experiments \
         different names).",
        expected.differences(plant).join(", "),
        plant.describe(),
        expected.describe(),
    )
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
    /// Commands the plant refused ([`Refusal`]: another protocol version or
    /// DOF), and the last refusal.
    pub refused: u64,
    pub last_refusal: Option<Refusal>,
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
    /// Test hook of the controller: NaN torques (see [`NanInjection`]).
    pub inject_nan: Option<NanInjection>,
    /// How long the plant waits for a controller to attach (default
    /// [`STARTUP_TIMEOUT_NS`]).
    pub attach_timeout: Option<Duration>,
    /// The run (`run --run-id` and the nonce it hands down). `None`: the
    /// plant draws a fresh one; a controller attaches to *the* run of the
    /// experiment ([`crate::ipc::run::join_run`]).
    pub run: Option<RunIdentity>,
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
    Ok(TelemetryPipe::spawn(&telemetry_options(exp, opts))?)
}

/// The telemetry settings of a loop of `exp`.
fn telemetry_options(exp: &Experiment, opts: &LoopOptions) -> TelemetryOptions {
    let mut t = TelemetryOptions::new(&exp.name);
    t.run = opts.run;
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
    t
}

fn rt_settings(exp: &Experiment, core: Option<usize>, priority: i32) -> RtSettings {
    let r = &exp.realtime;
    RtSettings::control_loop(core, priority, r.lock_memory, r.dma_latency)
}

/// The plant's answer window in this experiment (`[realtime]
/// answer_window_us`, default half a period), at most half a period: a
/// plant that waited longer on late ticks would fall ever further behind
/// its clock. Measured (docs/PERFORMANCE.md): at 20 kHz 78–86 % of the
/// missed commands followed a late plant tick, not a late controller.
pub fn answer_window(exp: &Experiment) -> u64 {
    let half = exp.period_ns / 2;
    exp.realtime.answer_window_ns.map_or(half, |w| w.min(half))
}

/// Until when a plant tick at `now_ns` that found no answer to the state
/// it published at `published_ns` waits for it: `published + window` when
/// that is still ahead (the plant runs late, so the controller has not had
/// its window yet), else `None` (the tick is on time and the command is
/// missed, as without a window).
#[inline]
pub(crate) fn late_answer_deadline(published_ns: u64, window_ns: u64, now_ns: u64) -> Option<u64> {
    let until = published_ns.saturating_add(window_ns);
    (window_ns > 0 && now_ns < until).then_some(until)
}

/// The wait strategy of the controller in this experiment.
///
/// `hybrid` spins for `hybrid_margin_us` before the state is due, but for
/// at most half a period: a SCHED_FIFO thread that spins (nearly) all the
/// time is throttled by the kernel's RT bandwidth limit (measured: 3.5 %
/// of the commands missed in 50 ms bursts, at 10 kHz with the default
/// 100 µs margin). `wait = "spin"` is there for spinning all the time.
pub fn controller_wait(exp: &Experiment) -> WaitStrategy {
    match exp.realtime.wait {
        WaitStrategy::Hybrid { margin_ns } => WaitStrategy::Hybrid {
            margin_ns: margin_ns.min(exp.period_ns / 2),
        },
        other => other,
    }
}

/// How often the plant's helper thread looks for a dead controller: two
/// periods, within 2 … 10 ms, whatever the watchdog. A crashed controller
/// is named by dead-node detection within a few ms, before the watchdog
/// (default 20 ms, [`DEFAULT_WATCHDOG_MS`](crate::safety::settings::DEFAULT_WATCHDOG_MS))
/// fires; the watchdog is for a controller that is alive but late or
/// silent.
pub fn plant_monitor_interval(exp: &Experiment) -> Duration {
    Duration::from_nanos(exp.period_ns.saturating_mul(2).clamp(2_000_000, 10_000_000))
}

/// How often the controller's helper thread looks for a dead plant: two
/// periods, within 1 … 10 ms.
pub fn controller_monitor_interval(exp: &Experiment) -> Duration {
    monitor_interval_of(exp.period_ns)
}

fn monitor_interval_of(period_ns: u64) -> Duration {
    Duration::from_nanos(period_ns.saturating_mul(2).clamp(1_000_000, 10_000_000))
}

/// Test hook: make the controller answer states `after .. after + count`
/// with a NaN torque on joint 0 (see `torqueloop controller
/// --inject-nan-after`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NanInjection {
    pub after: u64,
    pub count: u64,
}

impl NanInjection {
    #[inline]
    fn applies(&self, seq: u64) -> bool {
        seq >= self.after && seq - self.after < self.count
    }
}

/// Whether a loop goes on after a [`PlantLoop::step`] or
/// [`ControllerLoop::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// The run is over (its last tick, a signal, a stop request, a lost
    /// peer): [`finish`](PlantLoop::finish) tells how it ended.
    Stop,
}

/// How a plant tick gets its command: the one difference between the
/// realtime and the lockstep loop.
#[derive(Debug, Clone, Copy)]
pub enum CommandWait {
    /// Realtime: the answer that is there at the tick's wake-up (from the
    /// periodic clock), if any; none is a missed command for the watchdog.
    /// A controller death seen by the monitor goes to the safety
    /// supervisor (safe mode), and SIGINT/SIGTERM or the controller's stop
    /// request make the tick the last.
    Poll(rt::Wakeup),
    /// Lockstep: wait for the answer, in [`LOCKSTEP_SLICE_NS`] slices that
    /// look at the dead-node detection. A dead or silent controller, a
    /// stop request or SIGINT/SIGTERM end the run before the tick (the
    /// current state is re-published marked final).
    Answer,
}

/// What one offer of state 0 came to ([`PlantLoop::offer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// A controller answered: the first tick applies that answer.
    Answered,
    /// A controller answered, but the plant refuses it (another protocol
    /// version or DOF): the plant waits for another.
    Refused(Refusal),
    /// SIGINT/SIGTERM or a stop request came first: the run ends before
    /// its first tick.
    Stopped,
    /// Nothing yet.
    Waiting,
}

/// The plant process's loop: its ports, its [`PlantCore`], the monitor of
/// the controller and its instruments. [`step`](Self::step) is one tick
/// (allocation-free); the realtime and the lockstep loop differ only in the
/// [`CommandWait`] they pass.
pub struct PlantLoop {
    core: PlantCore,
    states: StatePublisher,
    commands: CommandSubscriber,
    monitor: PeerMonitor,
    ins: PlantInstruments,
    experiment: String,
    /// Ticks of the run, and done so far.
    ticks: u64,
    done: u64,
    /// Controller deaths already seen (a controller that died before the
    /// handshake and was cleaned up does not count).
    deaths: u64,
    /// Publish time of the last state.
    prev_pub: u64,
    /// [`answer_window`] of the experiment (realtime).
    answer_window_ns: u64,
    /// The handshake's answer, for the first tick.
    pending: Option<CommandMsg>,
    started: bool,
    interrupted: bool,
    /// Lockstep: the controller died or fell silent (the run ends, its log
    /// and reports are still flushed).
    lost: Option<ProcessError>,
    /// The plant's DOF (what a command must answer for).
    dof: u32,
    /// Commands refused so far, and the last refusal.
    refused: u64,
    last_refusal: Option<Refusal>,
    /// How long [`handshake`](Self::handshake) waits for a controller.
    attach_timeout_ns: u64,
    run: RunIdentity,
    /// The run file (PID and nonce, for processes that join by hand).
    _run_file: crate::ipc::run::RunFile,
    _endpoint: Endpoint,
}

impl PlantLoop {
    /// The plant of `exp`: endpoint and ports, the core, the monitor of the
    /// controller and the telemetry pipe. Their helper threads start here,
    /// so apply the real-time settings after this (they inherit neither
    /// SCHED_FIFO nor the pinning). Not real-time safe.
    pub fn new(exp: &Experiment, opts: &LoopOptions) -> Result<Self, ProcessError> {
        let run = opts.run.unwrap_or_else(RunIdentity::random);
        let endpoint = Endpoint::builder(&exp.name)
            .run(run.id)
            .node_name("plant")
            .events(true)
            .create()?;
        let (states, commands) = endpoint.plant_ports()?;
        let run_file = crate::ipc::run::RunFile::create(&exp.name, &run)?;
        let core = PlantCore::new(&PlantSetup::of(exp), 0.0);
        let monitor = PeerMonitor::spawn(
            endpoint.names(),
            Peer::Controller,
            plant_monitor_interval(exp),
            None,
        )?;
        let opts = LoopOptions {
            run: Some(run),
            ..opts.clone()
        };
        let ins = PlantInstruments::new(Some(telemetry::<PlantRecord>(exp, &opts)?));
        let deaths = monitor.deaths();
        Ok(Self {
            core,
            states,
            commands,
            monitor,
            ins,
            experiment: exp.name.clone(),
            ticks: exp.ticks,
            done: 0,
            deaths,
            prev_pub: 0,
            answer_window_ns: answer_window(exp),
            pending: None,
            started: false,
            interrupted: false,
            lost: None,
            dof: exp.plant_model.dof() as u32,
            refused: 0,
            last_refusal: None,
            attach_timeout_ns: opts
                .attach_timeout
                .map_or(STARTUP_TIMEOUT_NS, |d| d.as_nanos() as u64),
            run,
            _run_file: run_file,
            _endpoint: endpoint,
        })
    }

    /// The run this plant is the clock master of.
    pub fn run(&self) -> RunIdentity {
        self.run
    }

    /// `cmd` unless the plant refuses it ([`Refusal`]), which is counted.
    /// Real-time safe.
    #[inline]
    fn accept(&mut self, cmd: Option<CommandMsg>) -> Option<CommandMsg> {
        let c = cmd?;
        match Refusal::of(&c, self.dof) {
            None => Some(c),
            Some(r) => {
                self.refused += 1;
                self.last_refusal = Some(r);
                None
            }
        }
    }

    /// Commands refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// One round of the start-up handshake: publishes state 0 and waits up
    /// to `wait_ns` for a command answering it.
    pub fn offer(&mut self, wait_ns: u64) -> Result<Offer, ProcessError> {
        let t_pub0 = self.states.publish_now(self.core.state())?;
        Ok(
            match self
                .commands
                .wait_for_answer_timeout(0, WaitStrategy::Event, wait_ns)
            {
                WaitOutcome::Received(c) if let Some(r) = Refusal::of(&c, self.dof) => {
                    self.accept(Some(c));
                    Offer::Refused(r)
                }
                WaitOutcome::Received(c) => {
                    self.pending = Some(c);
                    self.started = true;
                    // Deaths from here on are this run's.
                    self.deaths = self.monitor.deaths();
                    let mut s0 = *self.core.state();
                    s0.t_pub_ns = t_pub0;
                    self.ins
                        .initial(&s0, self.core.contact_record(), self.core.tau_ext_record());
                    self.prev_pub = t_pub0;
                    Offer::Answered
                }
                WaitOutcome::Terminated => Offer::Stopped,
                WaitOutcome::Timeout if self.commands.stop_requested() => Offer::Stopped,
                WaitOutcome::Timeout => Offer::Waiting,
            },
        )
    }

    /// The start-up handshake: offers state 0 (every 20 ms) until a
    /// controller answers it, at most [`LoopOptions::attach_timeout`]
    /// (default [`STARTUP_TIMEOUT_NS`]). A controller the plant refuses
    /// (another protocol version or DOF) is told so on stderr, naming both
    /// sides, and the plant waits on for another. `false`: the run was
    /// stopped before it began (SIGINT/SIGTERM, a stop request).
    pub fn handshake(&mut self) -> Result<bool, ProcessError> {
        let start = now_ns();
        let mut told: Option<Refusal> = None;
        loop {
            match self.offer(20_000_000)? {
                Offer::Answered => return Ok(true),
                Offer::Stopped => {
                    self.interrupted = true;
                    return Ok(false);
                }
                Offer::Refused(r) => {
                    if told != Some(r) {
                        eprintln!(
                            "plant: refusing the controller that answered for experiment {:?}: {r}; waiting for another",
                            self.experiment
                        );
                        told = Some(r);
                    }
                }
                Offer::Waiting => {}
            }
            if now_ns() - start > self.attach_timeout_ns {
                return Err(ProcessError::NoController {
                    experiment: self.experiment.clone(),
                    waited_s: self.attach_timeout_ns as f64 / 1e9,
                });
            }
        }
    }

    /// One plant tick: get the command (`wait`), tick the core (classify,
    /// step; see [`PlantCore::tick`]), publish the state, record the tick.
    /// Real-time safe.
    pub fn step(&mut self, wait: CommandWait) -> Result<Flow, ProcessError> {
        if self.done >= self.ticks {
            return Ok(Flow::Stop);
        }
        let seq = self.core.state().seq;
        let (cmd, scheduled_ns, woke_ns, realtime) = match wait {
            CommandWait::Poll(w) => {
                let cmd = match self.pending.take() {
                    Some(c) => Some(c),
                    None => {
                        let mut c = self.commands.try_receive_answer(seq);
                        if c.is_none()
                            && let Some(until) =
                                late_answer_deadline(self.prev_pub, self.answer_window_ns, now_ns())
                            && let WaitOutcome::Received(m) =
                                self.commands
                                    .wait_for_answer(seq, WaitStrategy::Spin, until, until)
                        {
                            c = Some(m);
                        }
                        self.accept(c)
                    }
                };
                let d = self.monitor.deaths();
                if d != self.deaths {
                    self.deaths = d;
                    self.core.controller_died();
                }
                (cmd, w.scheduled_ns, w.woke_ns, true)
            }
            CommandWait::Answer => {
                let waited = now_ns();
                let answer = match self.pending.take() {
                    Some(c) => Some(c),
                    None => {
                        let c = self.wait_for_answer(seq);
                        let accepted = self.accept(c);
                        if c.is_some()
                            && accepted.is_none()
                            && let Some(refusal) = self.last_refusal
                        {
                            self.lost =
                                Some(ProcessError::ControllerRefused { tick: seq, refusal });
                        }
                        accepted
                    }
                };
                let Some(cmd) = answer else {
                    self.interrupted = self.lost.is_none();
                    // Re-publish state `seq` marked final so the controller
                    // stops; the recorder already has it and ignores the
                    // repeat (the log stays incomplete).
                    self.states.publish_now(self.core.mark_final())?;
                    return Ok(Flow::Stop);
                };
                (Some(cmd), waited, now_ns(), false)
            }
        };
        self.core.tick(cmd.as_ref());
        self.done += 1;
        // The run's last tick; realtime also stops on our own SIGINT/SIGTERM
        // or the controller's (its stop request).
        let last = self.done == self.ticks
            || (realtime
                && (crate::ipc::termination_requested() || self.commands.stop_requested()));
        if last {
            self.interrupted = self.done != self.ticks;
            self.core.mark_final();
        }
        let mut s = *self.core.state();
        s.t_pub_ns = self.states.publish_now(&s)?;
        let applied = cmd.as_ref().filter(|_| !self.core.last_missed());
        self.ins.tick(PlantTick {
            state: &s,
            scheduled_ns,
            woke_ns,
            done_ns: now_ns(),
            applied,
            answered_pub_ns: self.prev_pub,
            realtime,
            events: self.core.last_events(),
            contact: self.core.contact_record(),
            tau_ext: self.core.tau_ext_record(),
        });
        self.prev_pub = s.t_pub_ns;
        Ok(if last { Flow::Stop } else { Flow::Continue })
    }

    /// Lockstep: the answer to state `seq`, or `None` when the run ends
    /// first (stop request, signal, or a lost controller in `self.lost`).
    fn wait_for_answer(&mut self, seq: u64) -> Option<CommandMsg> {
        let waited = now_ns();
        loop {
            match self
                .commands
                .wait_for_answer_timeout(seq, WaitStrategy::Event, LOCKSTEP_SLICE_NS)
            {
                WaitOutcome::Received(c) => return Some(c),
                WaitOutcome::Timeout if self.commands.stop_requested() => return None,
                WaitOutcome::Timeout if self.monitor.deaths() != self.deaths => {
                    self.lost = Some(ProcessError::ControllerDied { tick: seq });
                    return None;
                }
                WaitOutcome::Timeout if now_ns() - waited > LOCKSTEP_ANSWER_TIMEOUT_NS => {
                    self.lost = Some(ProcessError::ControllerLost { tick: seq });
                    return None;
                }
                WaitOutcome::Timeout => {}
                WaitOutcome::Terminated => return None,
            }
        }
    }

    /// The core (its state, summary and safety state).
    pub fn core(&self) -> &PlantCore {
        &self.core
    }

    /// The core, to inject what the loop would (tests).
    pub fn core_mut(&mut self) -> &mut PlantCore {
        &mut self.core
    }

    /// After the loop: lets the controller read the final state, stops the
    /// monitor, sends the summary, histograms and RT settings to the
    /// recorder and flushes the log pipe. `overruns`: of the realtime
    /// clock. A lockstep run whose controller was lost is an error (after
    /// flushing).
    pub fn finish(self, rt: Option<RtReport>, overruns: u64) -> Result<PlantOutcome, ProcessError> {
        let Self {
            core,
            monitor,
            mut ins,
            started,
            interrupted,
            lost,
            refused,
            last_refusal,
            ..
        } = self;
        if started {
            // Give the controller a moment to read the final state before
            // the services go away with this process.
            std::thread::sleep(Duration::from_millis(20));
        }
        drop(monitor);
        let summary = core.summary();
        let histograms = stats_of(ins.histograms());
        let json = serde_json::json!({
            "ticks": summary.ticks,
            "missed_commands": summary.missed_commands,
            "saturated_ticks": summary.saturated_ticks,
            "non_finite_commands": summary.non_finite_commands,
            "out_of_range_commands": summary.out_of_range_commands,
            "safe_mode_entries": summary.safe_mode_entries,
            "safe_mode_reasons": summary.safe_mode_reasons,
            "safe_mode_ticks": summary.safe_mode_ticks,
            "first_safe_mode_tick": summary.first_safe_mode_tick,
            "ended_in_safe_mode": summary.ended_in_safe_mode,
            "controller_deaths": summary.controller_deaths,
            "refused_commands": refused,
            "overruns": overruns,
            "interrupted": interrupted,
            "telemetry_ring_dropped": ins.dropped(),
        });
        let pipe = ins.pipe.take();
        let telemetry = finish_pipe(pipe, &rt, ins.histograms(), json);
        let outcome = PlantOutcome {
            summary,
            interrupted,
            rt,
            histograms,
            overruns,
            telemetry,
            refused,
            last_refusal,
        };
        match lost {
            Some(e) => Err(e),
            None => Ok(outcome),
        }
    }
}

/// Runs the plant side of `exp` until its last tick (or SIGINT/SIGTERM).
///
/// Realtime: a missing, late or bad command never stops the plant; the
/// watchdog and safe mode of [`PlantCore`] handle it, and a controller
/// that dies (dead-node detection by a [`PeerMonitor`] thread) or is
/// replaced mid-run is taken in stride. Lockstep waits for every answer,
/// so there a dead controller ends the run ([`ProcessError::ControllerDied`]).
pub fn run_plant(exp: &Experiment, opts: &LoopOptions) -> Result<PlantOutcome, ProcessError> {
    let mut lp = PlantLoop::new(exp, opts)?;
    let rt = match exp.clock {
        ClockMode::Realtime => Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.plant_core,
            exp.realtime.priority,
        ))?),
        ClockMode::Lockstep => None,
    };
    if !lp.handshake()? {
        return lp.finish(rt, 0);
    }
    let mut overruns = 0;
    match exp.clock {
        ClockMode::Realtime => {
            let mut clock = rt::PeriodicClock::new(exp.period_ns);
            while lp.step(CommandWait::Poll(clock.wait_next()))? == Flow::Continue {}
            overruns = clock.overruns();
        }
        ClockMode::Lockstep => while lp.step(CommandWait::Answer)? == Flow::Continue {},
    }
    lp.finish(rt, overruns)
}

/// Lockstep: the slice in which the plant's wait for an answer looks at the
/// dead-node detection.
pub const LOCKSTEP_SLICE_NS: u64 = 20_000_000;

/// What a [`ControllerLink`] expects of the plant's [`Handshake`].
#[derive(Debug, Clone, PartialEq)]
pub enum Expect {
    /// The handshake of the controller's own experiment file: every state
    /// must carry exactly this ([`ProcessError::HandshakeMismatch`]).
    Experiment {
        handshake: Handshake,
        /// The experiment file (named in a mismatch).
        file: String,
        /// The experiment gives the controller a deliberately different model.
        declared_mismatch: bool,
    },
    /// Learn it from the first state (a client attached by experiment
    /// name): that state must speak this build's [`PROTOCOL_VERSION`] and,
    /// if given, have `dof` joints; every later state must carry the same
    /// handshake as the first.
    FirstState { dof: Option<u32> },
}

/// How a [`ControllerLink`] attaches.
#[derive(Debug, Clone)]
pub struct LinkSetup {
    /// The experiment (its services) to attach to.
    pub experiment: String,
    /// Its run; `None`: *the* run of the experiment, waited for up to
    /// `attach_timeout_ns` ([`crate::ipc::run::join_run`]).
    pub run: Option<RunId>,
    /// The iceoryx2 node name (`"controller"` for the built-in one).
    pub node_name: String,
    pub expect: Expect,
    /// The plant's period if known in advance [ns]; else learned from the
    /// first state (1 ms assumed until then).
    pub period_ns: Option<u64>,
    /// How states are awaited.
    pub strategy: WaitStrategy,
    /// Telemetry to the recorder (`None`: no log records).
    pub telemetry: Option<TelemetryOptions>,
    /// How long the first state is waited for [ns].
    pub attach_timeout_ns: u64,
}

impl LinkSetup {
    /// The built-in controller's link for `exp`: the experiment's
    /// handshake, wait strategy ([`controller_wait`] in realtime, events in
    /// lockstep) and telemetry.
    pub fn of(exp: &Experiment, opts: &LoopOptions) -> Self {
        Self {
            experiment: exp.name.clone(),
            run: opts.run.map(|r| r.id),
            node_name: "controller".into(),
            expect: Expect::Experiment {
                handshake: handshake_of(exp),
                file: exp.path.display().to_string(),
                declared_mismatch: exp.declares_model_mismatch(),
            },
            period_ns: Some(exp.period_ns),
            strategy: match exp.clock {
                ClockMode::Realtime => controller_wait(exp),
                ClockMode::Lockstep => WaitStrategy::Event,
            },
            telemetry: Some(telemetry_options(exp, opts)),
            attach_timeout_ns: STARTUP_TIMEOUT_NS,
        }
    }
}

/// What one [`ControllerLink::wait`] came to.
#[derive(Debug, Clone, Copy)]
// The state by value, not boxed: boxing would allocate every tick.
#[allow(clippy::large_enum_variant)]
pub enum Next {
    /// A new state that passed the handshake check: answer it with
    /// [`ControllerLink::send`]. `received_ns`: when it was taken.
    State { state: StateMsg, received_ns: u64 },
    /// Nothing to answer this time (a wait slice ended, or a repeat of an
    /// answered state): wait again.
    Idle,
    /// The run is over for this controller (final state answered, a signal,
    /// the plant refused, lost or gone):
    /// [`finish`](ControllerLink::finish) tells how it ended.
    Stop,
}

/// A controller's attachment to a running plant, whatever computes the
/// torques: its ports, the monitor of the plant, the handshake check, the
/// silence and start-up timeouts, the stop request and the instruments.
/// [`ControllerLoop`] (the built-in laws) and
/// [`crate::client::Client`] (a user's own controller) are this plus
/// their way of computing a command. [`wait`](Self::wait) and
/// [`send`](Self::send) are allocation-free.
///
/// The [`PeerMonitor`] watches the plant: when its process dies (iceoryx2
/// dead-node detection) or its writer goes away without a final state, the
/// wait ends at once ([`ProcessError::PlantDied`],
/// [`ProcessError::PlantLeft`]); a plant that is alive but silent for
/// [`PLANT_SILENCE_PERIODS`] ends it too ([`ProcessError::PlantLost`]).
pub struct ControllerLink {
    states: StateSubscriber,
    commands: CommandPublisher,
    monitor: PeerMonitor,
    ins: ControllerInstruments,
    strategy: WaitStrategy,
    expect: Expect,
    /// The handshake every state must carry (known from the start, or from
    /// the first state).
    expected: Option<Handshake>,
    period_ns: u64,
    /// How long a silent plant is waited for.
    silence: u64,
    attach_timeout_ns: u64,
    experiment: String,
    started: bool,
    last_seq: Option<u64>,
    last_rx: u64,
    next_expected: u64,
    ticks: u64,
    interrupted: bool,
    failure: Option<ProcessError>,
    /// The last command sent (the stop request repeats it with STOP).
    last_cmd: CommandMsg,
    run: RunIdentity,
    _endpoint: Endpoint,
}

fn silence_of(period_ns: u64) -> u64 {
    (period_ns * PLANT_SILENCE_PERIODS).max(PLANT_SILENCE_MIN_NS)
}

impl ControllerLink {
    /// Attach: endpoint and ports (refused with
    /// [`IpcError::WriterExists`] while another controller is attached),
    /// the monitor of the plant, the telemetry pipe. Helper threads start
    /// here: apply the real-time settings after this. Not real-time safe.
    pub fn new(setup: LinkSetup) -> Result<Self, ProcessError> {
        let handed_down = setup.telemetry.as_ref().and_then(|t| t.run);
        let run = match handed_down {
            Some(r) if setup.run.is_none_or(|id| id == r.id) => r,
            _ => crate::ipc::run::join_run(
                &setup.experiment,
                setup.run,
                Duration::from_nanos(setup.attach_timeout_ns),
            )
            .map_err(|e| match e {
                IpcError::NoRun { experiment } => ProcessError::NoPlant { experiment },
                e => e.into(),
            })?,
        };
        let endpoint = Endpoint::builder(&setup.experiment)
            .run(run.id)
            .node_name(&setup.node_name)
            .events(true)
            .create()?;
        let (states, commands) = endpoint.controller_ports()?;
        let period_ns = setup.period_ns.unwrap_or(1_000_000);
        let monitor = PeerMonitor::spawn(
            endpoint.names(),
            Peer::Plant,
            monitor_interval_of(period_ns),
            Some(endpoint.stop_token()),
        )?;
        let pipe = match &setup.telemetry {
            Some(t) => Some(TelemetryPipe::spawn(&TelemetryOptions {
                run: Some(run),
                ..t.clone()
            })?),
            None => None,
        };
        let expected = match &setup.expect {
            Expect::Experiment { handshake, .. } => Some(*handshake),
            Expect::FirstState { .. } => None,
        };
        Ok(Self {
            states,
            commands,
            monitor,
            ins: ControllerInstruments::new(pipe),
            strategy: setup.strategy,
            expect: setup.expect,
            expected,
            period_ns,
            silence: silence_of(period_ns),
            attach_timeout_ns: setup.attach_timeout_ns,
            experiment: setup.experiment,
            started: false,
            last_seq: None,
            last_rx: 0,
            next_expected: 0,
            ticks: 0,
            interrupted: false,
            failure: None,
            last_cmd: CommandMsg {
                protocol_version: PROTOCOL_VERSION,
                ..CommandMsg::zeroed()
            },
            run,
            _endpoint: endpoint,
        })
    }

    /// The run attached to (its id and nonce).
    pub fn run(&self) -> RunIdentity {
        self.run
    }

    /// How this controller waits for states.
    pub fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// Wait for states with `strategy` instead.
    pub fn set_strategy(&mut self, strategy: WaitStrategy) {
        self.strategy = strategy;
    }

    /// States answered so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The plant's handshake, once known (at once for
    /// [`Expect::Experiment`], from the first state for
    /// [`Expect::FirstState`]).
    pub fn handshake(&self) -> Option<Handshake> {
        self.expected
    }

    /// The experiment attached to.
    pub fn experiment(&self) -> &str {
        &self.experiment
    }

    /// One wait for the next state. The start-up and silence timeouts
    /// count from the first call. Real-time safe.
    pub fn wait(&mut self) -> Result<Next, ProcessError> {
        if self.failure.is_some() {
            return Ok(Next::Stop);
        }
        if !self.started {
            self.started = true;
            self.last_rx = now_ns();
            self.next_expected = self.last_rx;
        }
        let limit = if self.last_seq.is_some() {
            self.silence
        } else {
            self.attach_timeout_ns
        };
        let give_up = self.last_rx.saturating_add(limit);
        // Wait for one expected state at a time: a hybrid wait spins from
        // just before `next_expected` to half a period after it, then (no
        // state: the plant is late, or gone) sleeps until just before the
        // next one. Spinning at SCHED_FIFO through the whole silence
        // timeout would starve the helper threads on this core — among
        // them the monitor that would tell that the plant died.
        let slice_end = self.next_expected.saturating_add(self.period_ns / 2);
        match self
            .states
            .wait(self.strategy, self.next_expected, slice_end.min(give_up))
        {
            WaitOutcome::Timeout if now_ns() < give_up => {
                let now = now_ns();
                while self.next_expected <= now {
                    self.next_expected += self.period_ns;
                }
                Ok(Next::Idle)
            }
            WaitOutcome::Received(s) => Ok(self.check(s)),
            WaitOutcome::Timeout => {
                self.failure = Some(match self.last_seq {
                    None => ProcessError::NoPlant {
                        experiment: self.experiment.clone(),
                    },
                    Some(l) => ProcessError::PlantLost {
                        last_seq: l,
                        silent_ms: (now_ns() - self.last_rx) / 1_000_000,
                    },
                });
                Ok(Next::Stop)
            }
            WaitOutcome::Terminated if crate::ipc::termination_requested() => {
                self.interrupted = true;
                // Stopping one process stops the experiment: ask the plant
                // to end the run (it marks its next state final).
                self.request_stop()?;
                Ok(Next::Stop)
            }
            WaitOutcome::Terminated => {
                // The monitor stopped the wait: the plant died or left.
                let silent_ms = (now_ns() - self.last_rx) / 1_000_000;
                let last_seq = self.last_seq;
                self.failure = Some(if self.monitor.deaths() > 0 {
                    ProcessError::PlantDied {
                        last_seq,
                        silent_ms,
                    }
                } else {
                    ProcessError::PlantLeft {
                        last_seq,
                        silent_ms,
                    }
                });
                Ok(Next::Stop)
            }
        }
    }

    /// Ask the plant to end the run: the last command again, with
    /// [`command_flags::STOP`](crate::ipc::command_flags::STOP) (never
    /// applied; the plant marks its next state final). Real-time safe.
    pub fn request_stop(&mut self) -> Result<(), ProcessError> {
        let mut stop = self.last_cmd;
        stop.flags |= crate::ipc::command_flags::STOP;
        self.commands.publish_now(&stop)?;
        Ok(())
    }

    /// A received state: the handshake check, repeats skipped.
    fn check(&mut self, s: StateMsg) -> Next {
        let received_ns = now_ns();
        let plant = s.handshake();
        let refusal = match (&self.expect, self.expected) {
            _ if plant.protocol_version != PROTOCOL_VERSION => {
                Some(ProcessError::ProtocolMismatch {
                    experiment: self.experiment.clone(),
                    plant: plant.protocol_version,
                    controller: PROTOCOL_VERSION,
                })
            }
            (Expect::FirstState { dof: Some(d) }, None) if plant.dof != *d => {
                Some(ProcessError::DofMismatch {
                    experiment: self.experiment.clone(),
                    plant: plant.dof,
                    controller: *d,
                })
            }
            (_, None) => {
                self.expected = Some(plant);
                self.period_ns = plant.period_ns.max(1);
                self.silence = silence_of(self.period_ns);
                None
            }
            (_, Some(e)) if e == plant => None,
            (expect, Some(e)) => {
                let (file, declared_mismatch) = match expect {
                    Expect::Experiment {
                        file,
                        declared_mismatch,
                        ..
                    } => (file.clone(), *declared_mismatch),
                    Expect::FirstState { .. } => ("the plant's first state".into(), false),
                };
                Some(ProcessError::HandshakeMismatch {
                    experiment: self.experiment.clone(),
                    file,
                    plant,
                    expected: e,
                    declared_mismatch,
                })
            }
        };
        if let Some(e) = refusal {
            self.failure = Some(e);
            return Next::Stop;
        }
        if self.last_seq.is_some_and(|l| s.seq <= l) {
            // A repeat of an answered state (the handshake or the final
            // re-publish): answer nothing new.
            return if s.is_final() { Next::Stop } else { Next::Idle };
        }
        Next::State {
            state: s,
            received_ns,
        }
    }

    /// Publish `cmd`, the answer to `state` (as returned by
    /// [`wait`](Self::wait)); its `t_sent_ns` is set. `fill` completes the
    /// log's [`ControllerRecord`] beyond the command and its timing (the
    /// manipulability, an observer's estimate, a force reference); it runs
    /// only when there is a log. [`Flow::Stop`] after the final state.
    /// Real-time safe when `fill` is.
    pub fn send(
        &mut self,
        state: &StateMsg,
        cmd: &mut CommandMsg,
        fill: impl FnOnce(&mut ControllerRecord),
    ) -> Result<Flow, ProcessError> {
        cmd.t_sent_ns = self.commands.publish_now(cmd)?;
        let done = now_ns();
        self.ins.tick(state, cmd, done, fill);
        self.last_cmd = *cmd;
        self.ticks += 1;
        self.last_seq = Some(state.seq);
        self.last_rx = cmd.t_state_received_ns;
        self.next_expected = state.t_pub_ns + self.period_ns;
        Ok(if state.is_final() {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    /// The latency histograms so far (receive latency, compute, period).
    pub fn histograms(&self) -> [&LatencyHistogram; 3] {
        self.ins.histograms()
    }

    /// After the loop: stops the monitor, sends the RT settings, histograms
    /// and summary to the recorder and flushes the log pipe. A lost plant
    /// or a refused one is an error (after flushing).
    pub fn finish(self, rt: Option<RtReport>) -> Result<ControllerOutcome, ProcessError> {
        let Self {
            monitor,
            mut ins,
            ticks,
            interrupted,
            failure,
            ..
        } = self;
        drop(monitor);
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
}

/// The controller process's loop: a [`ControllerLink`] to the plant and
/// the experiment's control law in a [`ControllerCore`].
/// [`step`](Self::step) is one wait for a state and at most one answer
/// (allocation-free). Every state is checked against the experiment's
/// [`Handshake`] before it is answered.
pub struct ControllerLoop {
    core: ControllerCore,
    link: ControllerLink,
    inject: Option<NanInjection>,
    /// The law's parameter estimates to the recorder (laws with one).
    estimates: Option<super::estimates::EstimateSource>,
}

impl ControllerLoop {
    /// The controller of `exp`: the control law, then the link to the
    /// plant (see [`ControllerLink::new`]; apply the real-time settings
    /// after this). Not real-time safe.
    pub fn new(exp: &Experiment, opts: &LoopOptions) -> Result<Self, ProcessError> {
        let core = ControllerCore::of(exp)?;
        let link = ControllerLink::new(LinkSetup::of(exp, opts))?;
        let estimates = match core.parameter_estimate() {
            Some(_) => {
                let opts = LoopOptions {
                    run: Some(link.run()),
                    ..opts.clone()
                };
                Some(super::estimates::EstimateSource::new(telemetry(
                    exp, &opts,
                )?))
            }
            None => None,
        };
        Ok(Self {
            core,
            link,
            inject: opts.inject_nan,
            estimates,
        })
    }

    /// How this controller waits for states.
    pub fn strategy(&self) -> WaitStrategy {
        self.link.strategy()
    }

    /// Wait for states with `strategy` instead of the experiment's.
    pub fn set_strategy(&mut self, strategy: WaitStrategy) {
        self.link.set_strategy(strategy);
    }

    /// States answered so far.
    pub fn ticks(&self) -> u64 {
        self.link.ticks()
    }

    /// One wait for the next state, answered if it is new. The start-up
    /// and silence timeouts count from the first call. Real-time safe.
    pub fn step(&mut self) -> Result<Flow, ProcessError> {
        match self.link.wait()? {
            Next::State { state, received_ns } => {
                let cmd = self.core.answer(&state, received_ns);
                if self.inject.is_some_and(|i| i.applies(state.seq)) {
                    cmd.tau[0] = f64::NAN;
                }
                let mut cmd = *cmd;
                let core = &self.core;
                let flow = self.link.send(&state, &mut cmd, |r| core.fill_record(r))?;
                if let (Some(e), Some(est)) = (&mut self.estimates, self.core.parameter_estimate())
                {
                    e.tick(&state, cmd.t_sent_ns, &est);
                }
                Ok(flow)
            }
            Next::Idle => Ok(Flow::Continue),
            Next::Stop => Ok(Flow::Stop),
        }
    }

    /// After the loop: see [`ControllerLink::finish`].
    pub fn finish(self, rt: Option<RtReport>) -> Result<ControllerOutcome, ProcessError> {
        // Before the link's own pipe, whose publisher tells the recorder
        // that the controller is still there.
        if let Some(e) = self.estimates {
            let s = e.finish();
            if s.ring_dropped + s.records_undelivered > 0 {
                eprintln!(
                    "controller: warning: {} parameter-estimate records dropped at the ring, {} not delivered",
                    s.ring_dropped, s.records_undelivered
                );
            }
        }
        self.link.finish(rt)
    }
}

/// Runs the controller side of `exp` until the plant's final state (or
/// SIGINT/SIGTERM, or the plant dies, leaves or falls silent; see
/// [`ControllerLoop`]).
pub fn run_controller(
    exp: &Experiment,
    opts: &LoopOptions,
) -> Result<ControllerOutcome, ProcessError> {
    let mut lp = ControllerLoop::new(exp, opts)?;
    let mut rt = match exp.clock {
        ClockMode::Realtime => Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.controller_core,
            exp.realtime.priority - 1,
        ))?),
        ClockMode::Lockstep => None,
    };
    if let Some(r) = rt.as_mut().filter(|r| r.fifo) {
        let share = match lp.strategy() {
            WaitStrategy::Spin => 1.0,
            WaitStrategy::Hybrid { margin_ns } => margin_ns as f64 / exp.period_ns as f64,
            WaitStrategy::Event => 0.0,
        };
        if let Some(w) = rt::spin_throttle_warning(share.min(1.0), rt::rt_bandwidth_limit()) {
            r.warnings.push(w);
        }
    }
    while lp.step()? == Flow::Continue {}
    lp.finish(rt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Overrides;

    fn panda_at(rate_hz: f64) -> Experiment {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs/panda_opspace_circle.toml");
        let over = Overrides {
            rate_hz: Some(rate_hz),
            ..Overrides::default()
        };
        Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_late_tick_waits_for_the_answer_only_inside_the_window() {
        // state published at 1000 ns, window 10 µs
        assert_eq!(late_answer_deadline(1_000, 10_000, 4_000), Some(11_000));
        assert_eq!(late_answer_deadline(1_000, 10_000, 10_999), Some(11_000));
        // on time: the window has passed, the command is missed at once
        assert_eq!(late_answer_deadline(1_000, 10_000, 11_000), None);
        assert_eq!(late_answer_deadline(1_000, 10_000, 60_000), None);
        // no window: the strict rule
        assert_eq!(late_answer_deadline(1_000, 0, 1_000), None);
        assert_eq!(
            late_answer_deadline(u64::MAX - 5, 10_000, 0),
            Some(u64::MAX)
        );
        // capped at half a period
        let mut exp = panda_at(20_000.0);
        assert_eq!(answer_window(&exp), 25_000);
        exp.realtime.answer_window_ns = Some(40_000);
        assert_eq!(answer_window(&exp), 25_000);
        exp.realtime.answer_window_ns = Some(10_000);
        assert_eq!(answer_window(&exp), 10_000);
        exp.realtime.answer_window_ns = Some(0);
        assert_eq!(answer_window(&exp), 0);
    }

    #[test]
    fn hybrid_spins_at_most_half_a_period() {
        // The default margin (100 µs) is used at 1 kHz …
        assert_eq!(
            controller_wait(&panda_at(1000.0)),
            WaitStrategy::Hybrid { margin_ns: 100_000 }
        );
        // … and cut to half the 100 µs period at 10 kHz.
        assert_eq!(
            controller_wait(&panda_at(10_000.0)),
            WaitStrategy::Hybrid { margin_ns: 50_000 }
        );
    }
}
