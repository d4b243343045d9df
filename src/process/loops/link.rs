//! [`ControllerLink`]: a controller's attachment to a running plant,
//! whatever computes the torques (the built-in [`ControllerLoop`](super::ControllerLoop)
//! and the public client, [`crate::client::Client`]).

use super::error::ProcessError;
use super::instruments::{ControllerInstruments, finish_pipe, stats_of};
use super::policy::*;
use crate::config::{ClockMode, Experiment};
use crate::ipc::telemetry::{ControllerRecord, ForwarderStats, TelemetryOptions, TelemetryPipe};
use crate::ipc::{
    CommandMsg, CommandPublisher, Endpoint, Handshake, IpcError, PROTOCOL_VERSION, Peer,
    PeerMonitor, RunId, RunIdentity, StateMsg, StateSubscriber, WaitOutcome,
};
use crate::process::core::handshake_of;
use crate::rt::clock::next_on_grid;
use crate::rt::hist::{LatencyHistogram, LatencyStats};
use crate::rt::{RtReport, WaitStrategy, now_ns};

#[derive(Debug)]
pub struct ControllerOutcome {
    pub ticks: u64,
    pub interrupted: bool,
    pub rt: Option<RtReport>,
    pub histograms: Vec<(&'static str, LatencyStats)>,
    pub telemetry: ForwarderStats,
}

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

/// How long a silent plant is waited for: [`PLANT_SILENCE_PERIODS`]
/// periods, at least [`PLANT_SILENCE_MIN_NS`]. The period comes from the
/// plant's first state (shared memory): saturating, so an absurd period
/// means "wait until the attach/termination checks end it", never a panic
/// or a wrapped (short) timeout.
fn silence_of(period_ns: u64) -> u64 {
    period_ns
        .saturating_mul(PLANT_SILENCE_PERIODS)
        .max(PLANT_SILENCE_MIN_NS)
}

/// How long ago `since_ns` was, in ms (0 if it lies in the future:
/// `last_rx` may come from a client's `t_state_received_ns`).
fn ms_since(since_ns: u64) -> u64 {
    now_ns().saturating_sub(since_ns) / 1_000_000
}

impl ControllerLink {
    /// Attach: endpoint and ports (refused with
    /// [`IpcError::WriterExists`] while another controller is attached),
    /// the monitor of the plant, the telemetry pipe. Helper threads start
    /// here: apply the real-time settings after this. Not real-time safe.
    pub fn new(setup: LinkSetup) -> Result<Self, ProcessError> {
        // The run: handed down with its nonce (`run`), or found by id or
        // by experiment name ([`crate::ipc::run::join_run`]).
        let handed_down = setup.telemetry.as_ref().and_then(|t| t.run);
        let run = match handed_down {
            Some(r) if setup.run.is_none_or(|id| id == r.id) => r,
            _ => crate::ipc::run::join_run(
                &setup.experiment,
                setup.run,
                std::time::Duration::from_nanos(setup.attach_timeout_ns),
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
                // Catch up by division: the period may be 1 ns (from the
                // plant's state) and the gap long.
                self.next_expected = next_on_grid(self.next_expected, self.period_ns, now_ns());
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
                        silent_ms: ms_since(self.last_rx),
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
                let silent_ms = ms_since(self.last_rx);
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
        // `t_pub_ns` comes from shared memory: saturate (a state from the
        // end of time only makes the next wait end at the silence limit).
        self.next_expected = state.t_pub_ns.saturating_add(self.period_ns);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 23 item 8: the period of the plant's first state (shared
    /// memory) at its extremes neither overflows the silence timeout (a
    /// debug panic before) nor goes below the minimum.
    #[test]
    fn the_silence_timeout_saturates_on_extreme_periods() {
        assert_eq!(silence_of(u64::MAX), u64::MAX);
        assert_eq!(silence_of(u64::MAX / 2), u64::MAX);
        assert_eq!(silence_of(0), PLANT_SILENCE_MIN_NS);
        assert_eq!(silence_of(1), PLANT_SILENCE_MIN_NS);
        assert_eq!(silence_of(10_000_000), 10_000_000 * PLANT_SILENCE_PERIODS);
        // a receive time in the future is 0 ms ago, not a wrap
        assert_eq!(ms_since(u64::MAX), 0);
    }
}
