//! The plant process's loop: [`PlantLoop`] (one tick per
//! [`step`](PlantLoop::step)) and [`run_plant`].

use std::time::Duration;

use super::error::ProcessError;
use super::instruments::{PlantInstruments, PlantTick, finish_pipe, stats_of, telemetry};
use super::policy::*;
use crate::config::{ClockMode, Experiment};
use crate::ipc::telemetry::{ForwarderStats, PlantRecord};
use crate::ipc::{
    CommandMsg, CommandSubscriber, Endpoint, Peer, PeerMonitor, Refusal, RunIdentity,
    StatePublisher, WaitOutcome,
};
use crate::process::core::{PlantCore, PlantSetup, Summary};
use crate::rt::hist::LatencyStats;
use crate::rt::{self, RtReport, WaitStrategy, now_ns};
use crate::safety::events as plant_events;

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
    /// Refusals the port had counted at the last tick (a new one is a
    /// [`plant_events::REFUSED_COMMAND`] event of the tick).
    refused_seen: u64,
    /// How long [`handshake`](Self::handshake) waits for a controller.
    attach_timeout_ns: u64,
    /// A lockstep plant: a refused controller ends the run.
    lockstep: bool,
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
        // The run file first: whoever sees the run's services can read it.
        let run_file = crate::ipc::run::RunFile::create(&exp.name, &run)?;
        let endpoint = Endpoint::builder(&exp.name)
            .run(run.id)
            .node_name("plant")
            .events(true)
            .create()?;
        let (states, commands) = endpoint.plant_ports()?;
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
            refused_seen: 0,
            attach_timeout_ns: opts
                .attach_timeout
                .map_or(STARTUP_TIMEOUT_NS, |d| d.as_nanos() as u64),
            lockstep: exp.clock == ClockMode::Lockstep,
            run,
            _run_file: run_file,
            _endpoint: endpoint,
        })
    }

    /// The run this plant is the clock master of.
    pub fn run(&self) -> RunIdentity {
        self.run
    }

    /// Commands refused so far (the command port decides, with
    /// [`CommandCheck`](crate::ipc::CommandCheck): a refused command is
    /// inert, its STOP flag included).
    pub fn refused(&self) -> u64 {
        self.commands.refused()
    }

    /// [`plant_events::REFUSED_COMMAND`] if the port refused a command since
    /// the last call. Real-time safe.
    #[inline]
    fn refusal_event(&mut self) -> u32 {
        let n = self.commands.refused();
        let new = n != self.refused_seen;
        self.refused_seen = n;
        if new {
            plant_events::REFUSED_COMMAND
        } else {
            0
        }
    }

    /// One round of the start-up handshake: publishes state 0 and waits up
    /// to `wait_ns` for a command answering it.
    pub fn offer(&mut self, wait_ns: u64) -> Result<Offer, ProcessError> {
        let t_pub0 = self.states.publish_now(self.core.state())?;
        let refused = self.commands.refused();
        Ok(
            match self
                .commands
                .wait_for_answer_timeout(0, self.dof, WaitStrategy::Event, wait_ns)
            {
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
                WaitOutcome::Timeout
                    if self.commands.refused() != refused
                        && let Some(r) = self.commands.last_refusal() =>
                {
                    Offer::Refused(r)
                }
                WaitOutcome::Timeout => Offer::Waiting,
            },
        )
    }

    /// The start-up handshake: offers state 0 (every 20 ms) until a
    /// controller answers it, at most [`LoopOptions::attach_timeout`]
    /// (default [`STARTUP_TIMEOUT_NS`]). A controller the plant refuses
    /// (another protocol version or DOF) is told so on stderr, naming both
    /// sides, and a realtime plant waits on for another; a lockstep plant
    /// ends at once ([`ProcessError::ControllerRefused`] at tick 0, a
    /// configuration mismatch: exit 2). `false`: the run was stopped before
    /// it began (SIGINT/SIGTERM, a stop request).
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
                Offer::Refused(refusal) if self.lockstep => {
                    return Err(ProcessError::ControllerRefused { tick: 0, refusal });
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
                        let mut c = self.commands.try_receive_answer(seq, self.dof);
                        if c.is_none()
                            && let Some(until) =
                                late_answer_deadline(self.prev_pub, self.answer_window_ns, now_ns())
                            && let WaitOutcome::Received(m) = self.commands.wait_for_answer(
                                seq,
                                self.dof,
                                WaitStrategy::Spin,
                                until,
                                until,
                            )
                        {
                            c = Some(m);
                        }
                        c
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
                    // Refused commands are inert: the wait goes on for
                    // an answer the plant accepts.
                    None => self.wait_for_answer(seq),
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
        let refused_event = self.refusal_event();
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
            events: self.core.last_events() | refused_event,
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
            match self.commands.wait_for_answer_timeout(
                seq,
                self.dof,
                WaitStrategy::Event,
                LOCKSTEP_SLICE_NS,
            ) {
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
            commands,
            monitor,
            mut ins,
            started,
            interrupted,
            lost,
            ..
        } = self;
        let (refused, last_refusal) = (commands.refused(), commands.last_refusal());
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
