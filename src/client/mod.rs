//! Bring your own controller: a [`Client`] attaches to a running plant
//! (`torqueloop run EXP --external-controller`, or `torqueloop plant
//! --config EXP`) and answers its states with the torques *you* compute,
//! with the same handshake, timing, safety and logging as the built-in laws
//! (docs/PROTOCOL.md is the wire protocol it speaks).
//!
//! ```no_run
//! use torqueloop::client::{Client, ClientOptions};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut client = Client::connect(ClientOptions::config("configs/planar2r_pd_gravity.toml"))?;
//! let mut tau = vec![0.0; client.dof()];
//! while let Some(tick) = client.next_tick()? {
//!     for (t, (q, qd)) in tau.iter_mut().zip(tick.q().iter().zip(tick.qd())) {
//!         *t = -10.0 * q - 1.0 * qd;
//!     }
//!     tick.answer(&tau)?;
//! }
//! let outcome = client.finish()?; // how the run ended (plant lost, refused, …)
//! # let _ = outcome;
//! # Ok(())
//! # }
//! ```
//!
//! What the client does for you: the handshake (protocol version and DOF,
//! and with an experiment file the rate, experiment and plant model; a
//! plant that differs is refused, naming both sides), skipping repeated
//! states, answering with `answers_seq`, `dof` and the protocol version set,
//! the plant's death or departure (iceoryx2 dead-node detection on a helper
//! thread), silence and start-up timeouts, SIGINT/SIGTERM (a STOP request to
//! the plant), the final state, the latency histograms and the command
//! records for the recorder's log.
//!
//! [`Client::next_tick`] and [`Tick::answer`] allocate nothing, lock nothing and
//! make no syscall but the clock and the IPC (`tests/client_alloc.rs`).
//! A second client for an experiment that has one is refused at
//! [`Client::connect`] (the command service has one writer).
//!
//! The client attaches to *the* running run of the experiment (its
//! services are named after the run: `torqueloop/<exp>/<run>/…`); when
//! several runs of it exist, [`Client::connect`] is refused with
//! [`IpcError::SeveralRuns`](crate::ipc::IpcError::SeveralRuns), listing
//! them: pick one with [`ClientOptions::run_id`].

use std::path::{Path, PathBuf};
use std::time::Duration;

use thiserror::Error;

use crate::config::{ClockMode, ConfigError, Experiment, Overrides};
use crate::ipc::telemetry::{DEFAULT_RING_CAPACITY, Overflow, TelemetryOptions};
use crate::ipc::{CommandMsg, DofError, Handshake, RunId, StateMsg, state_flags};
use crate::process::loops::{
    ControllerLink, ControllerOutcome, Expect, Flow, LinkSetup, Next, ProcessError,
    STARTUP_TIMEOUT_NS, controller_wait,
};
use crate::rt::{self, RtError, RtReport, RtSettings, WaitStrategy};

/// What can go wrong for a client.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The experiment file cannot be used.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Attaching, the handshake, or the run (a refused or lost plant).
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// The real-time settings are invalid.
    #[error("real-time settings: {0}")]
    Rt(#[from] RtError),
    /// An answer with the wrong number of joints.
    #[error("answer: {0}")]
    Dof(#[from] DofError),
}

impl ClientError {
    /// The plant runs another configuration or protocol (exit code 2 in
    /// the example).
    pub fn is_refusal(&self) -> bool {
        matches!(self, ClientError::Process(e) if e.is_config_mismatch())
    }

    /// The plant died, left or fell silent.
    pub fn is_peer_lost(&self) -> bool {
        matches!(self, ClientError::Process(e) if e.is_peer_lost())
    }
}

/// Which plant to attach to.
#[derive(Debug, Clone)]
enum Target {
    /// The experiment file the plant runs (with the plant's overrides).
    Config(PathBuf, Overrides),
    /// The experiment's name only: the rest comes from the plant.
    Name(String),
}

/// How a [`Client`] attaches.
#[derive(Debug, Clone)]
pub struct ClientOptions {
    target: Target,
    node_name: String,
    wait: Option<WaitStrategy>,
    realtime: Option<(usize, i32)>,
    attach_timeout: Duration,
    dof: Option<usize>,
    log: bool,
    run: Option<RunId>,
}

impl ClientOptions {
    fn new(target: Target) -> Self {
        Self {
            target,
            node_name: "client".into(),
            wait: None,
            realtime: None,
            attach_timeout: Duration::from_nanos(STARTUP_TIMEOUT_NS),
            dof: None,
            log: true,
            run: None,
        }
    }

    /// Attach to this run of the experiment (what `torqueloop run` and
    /// the plant print). Without it the client attaches to *the* run of
    /// the experiment, and is refused (exit 2) when several run.
    pub fn run_id(mut self, run: RunId) -> Self {
        self.run = Some(run);
        self
    }

    /// Attach to the plant of this experiment file: every state's
    /// handshake must match it exactly (experiment, rate, DOF, plant model,
    /// protocol version).
    pub fn config(path: impl AsRef<Path>) -> Self {
        Self::new(Target::Config(
            path.as_ref().to_path_buf(),
            Overrides::default(),
        ))
    }

    /// The overrides the plant was started with (`--rate`, `--clock`, …),
    /// so that the expected handshake is the plant's.
    pub fn overrides(mut self, overrides: Overrides) -> Self {
        if let Target::Config(_, o) = &mut self.target {
            *o = overrides;
        }
        self
    }

    /// Attach to the plant of the experiment called `name`: protocol
    /// version and (with [`dof`](Self::dof)) DOF are checked, the rest is
    /// learned from its first state and must not change.
    pub fn name(name: &str) -> Self {
        Self::new(Target::Name(name.to_string()))
    }

    /// The controller's number of joints: a plant with another is refused.
    pub fn dof(mut self, dof: usize) -> Self {
        self.dof = Some(dof);
        self
    }

    /// How to wait for states (default: the experiment's `[realtime]
    /// wait` in realtime, events in lockstep; events when attached by name).
    pub fn wait(mut self, strategy: WaitStrategy) -> Self {
        self.wait = Some(strategy);
        self
    }

    /// Pin the calling thread to `core` and run it at SCHED_FIFO
    /// `priority` with locked memory, after attaching (the plant's default
    /// is core 0 at 80: use core 1 at 79). Without the privilege the client
    /// runs on at normal priority and [`Client::realtime`] says why.
    pub fn realtime(mut self, core: usize, priority: i32) -> Self {
        self.realtime = Some((core, priority));
        self
    }

    /// How long to wait for the plant's first state (default 10 s).
    pub fn attach_timeout(mut self, timeout: Duration) -> Self {
        self.attach_timeout = timeout;
        self
    }

    /// The iceoryx2 node name (default `"client"`).
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = name.to_string();
        self
    }

    /// Send the command records to the recorder (default on).
    pub fn log(mut self, on: bool) -> Self {
        self.log = on;
        self
    }
}

/// A controller attached to a plant. See the [module documentation](self).
pub struct Client {
    link: ControllerLink,
    experiment: Option<Experiment>,
    dof: usize,
    rt: Option<RtReport>,
    done: bool,
}

impl core::fmt::Debug for Client {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Client")
            .field("experiment", &self.link.experiment())
            .field("dof", &self.dof)
            .field("ticks", &self.link.ticks())
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl Client {
    /// Attach to the plant's services (they need not exist yet: the first
    /// [`next_tick`](Self::next_tick) waits for the plant, up to the attach timeout).
    /// Refused while another controller is attached
    /// ([`IpcError::WriterExists`](crate::ipc::IpcError::WriterExists)).
    /// Not real-time safe.
    pub fn connect(opts: ClientOptions) -> Result<Self, ClientError> {
        let attach_timeout_ns = opts.attach_timeout.as_nanos() as u64;
        let (setup, experiment, dof) = match &opts.target {
            Target::Config(path, overrides) => {
                let exp = Experiment::load(path, overrides)?;
                let mut setup = LinkSetup::of(&exp, &crate::process::loops::LoopOptions::default());
                setup.node_name = opts.node_name.clone();
                setup.attach_timeout_ns = attach_timeout_ns;
                setup.run = opts.run;
                if let Some(w) = opts.wait {
                    setup.strategy = w;
                } else if exp.clock == ClockMode::Realtime {
                    setup.strategy = controller_wait(&exp);
                }
                if !opts.log {
                    setup.telemetry = None;
                }
                let dof = exp.plant_model.dof();
                if let Some(d) = opts.dof.filter(|d| *d != dof) {
                    return Err(ProcessError::DofMismatch {
                        experiment: exp.name.clone(),
                        plant: dof as u32,
                        controller: d as u32,
                    }
                    .into());
                }
                (setup, Some(exp), Some(dof))
            }
            Target::Name(name) => {
                let telemetry = opts.log.then(|| {
                    let mut t = TelemetryOptions::new(name);
                    // The clock is unknown here: never block the loop.
                    t.overflow = Overflow::Drop;
                    t.ring_capacity = DEFAULT_RING_CAPACITY.max(15_000);
                    t
                });
                let setup = LinkSetup {
                    experiment: name.clone(),
                    run: opts.run,
                    node_name: opts.node_name.clone(),
                    expect: Expect::FirstState {
                        dof: opts.dof.map(|d| d as u32),
                    },
                    period_ns: None,
                    strategy: opts.wait.unwrap_or(WaitStrategy::Event),
                    telemetry,
                    attach_timeout_ns,
                };
                (setup, None, opts.dof)
            }
        };
        let link = ControllerLink::new(setup)?;
        let rt = match opts.realtime {
            Some((core, priority)) => {
                let lock = experiment.as_ref().is_none_or(|e| e.realtime.lock_memory);
                Some(rt::apply(&RtSettings::control_loop(
                    Some(core),
                    priority,
                    lock,
                    false,
                ))?)
            }
            None => None,
        };
        Ok(Self {
            link,
            experiment,
            dof: dof.unwrap_or(0),
            rt,
            done: false,
        })
    }

    /// The experiment, when attached with its file.
    pub fn experiment(&self) -> Option<&Experiment> {
        self.experiment.as_ref()
    }

    /// The plant's handshake, once known (at once with an experiment file,
    /// else after the first state).
    pub fn handshake(&self) -> Option<Handshake> {
        self.link.handshake()
    }

    /// The number of joints (0 until known when attached by name without
    /// [`ClientOptions::dof`]).
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// What the real-time settings came to (with
    /// [`ClientOptions::realtime`]).
    pub fn realtime(&self) -> Option<&RtReport> {
        self.rt.as_ref()
    }

    /// States answered so far.
    pub fn ticks(&self) -> u64 {
        self.link.ticks()
    }

    /// Wait for the next state to answer; `None` when the run is over for
    /// this client (the final state was answered, SIGINT/SIGTERM, or the
    /// plant was refused, died, left or fell silent: [`finish`](Self::finish)
    /// tells which). Real-time safe.
    pub fn next_tick(&mut self) -> Result<Option<Tick<'_>>, ClientError> {
        while !self.done {
            match self.link.wait()? {
                Next::State { state, received_ns } => {
                    if self.dof == 0 {
                        self.dof = state.dof as usize;
                    }
                    return Ok(Some(Tick {
                        client: self,
                        state,
                        received_ns,
                    }));
                }
                Next::Idle => {}
                Next::Stop => self.done = true,
            }
        }
        Ok(None)
    }

    /// Ask the plant to end the run (it marks its next state final, which
    /// [`next_tick`](Self::next_tick) still returns). Real-time safe.
    pub fn stop(&mut self) -> Result<(), ClientError> {
        Ok(self.link.request_stop()?)
    }

    /// How the run ended: the numbers, or why it ended early (a refused,
    /// dead, departed or silent plant). Sends the histograms to the
    /// recorder and flushes the log pipe.
    pub fn finish(self) -> Result<ControllerOutcome, ClientError> {
        Ok(self.link.finish(self.rt)?)
    }
}

/// One state to answer, borrowed from the [`Client`]: read it, compute,
/// then [`answer`](Self::answer) (dropping it unanswered leaves the plant
/// without a command for this tick: it counts as missed).
pub struct Tick<'c> {
    client: &'c mut Client,
    state: StateMsg,
    received_ns: u64,
}

impl core::fmt::Debug for Tick<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Tick").field("state", &self.state).finish()
    }
}

impl Tick<'_> {
    /// The whole state message.
    pub fn state(&self) -> &StateMsg {
        &self.state
    }

    /// Tick index k.
    pub fn seq(&self) -> u64 {
        self.state.seq
    }

    /// Plant time [s].
    pub fn t(&self) -> f64 {
        self.state.t_plant
    }

    /// Joint positions.
    pub fn q(&self) -> &[f64] {
        self.state.q()
    }

    /// Joint velocities.
    pub fn qd(&self) -> &[f64] {
        self.state.qd()
    }

    /// The torque the plant applied during the previous tick.
    pub fn tau_applied(&self) -> &[f64] {
        self.state.tau_applied()
    }

    /// The plant is in safe mode (it applies its reaction, not the answers).
    pub fn in_safe_mode(&self) -> bool {
        self.state.has_flags(state_flags::SAFE_MODE)
    }

    /// The last state of the run.
    pub fn is_final(&self) -> bool {
        self.state.is_final()
    }

    /// Answer with `tau` (one per joint). Real-time safe.
    pub fn answer(self, tau: &[f64]) -> Result<Flow, ClientError> {
        self.answer_with(tau, None)
    }

    /// Answer with `tau` and the reference `q_d`, `qd_d` it tracks (logged,
    /// and the plant's tracking statistics). Real-time safe.
    pub fn answer_with_reference(
        self,
        tau: &[f64],
        q_d: &[f64],
        qd_d: &[f64],
    ) -> Result<Flow, ClientError> {
        self.answer_with(tau, Some((q_d, qd_d)))
    }

    fn answer_with(
        self,
        tau: &[f64],
        reference: Option<(&[f64], &[f64])>,
    ) -> Result<Flow, ClientError> {
        let mut cmd = CommandMsg::answering(&self.state, self.received_ns);
        cmd.set_tau(tau)?;
        if let Some((q_d, qd_d)) = reference {
            cmd.set_q_d(q_d)?;
            cmd.set_qd_d(qd_d)?;
        }
        let flow = self
            .client
            .link
            .send(&self.state, &mut cmd, |r| r.manipulability = f64::NAN)?;
        if flow == Flow::Stop {
            self.client.done = true;
        }
        Ok(flow)
    }
}
