//! iceoryx2 services of one experiment and the typed ports on them.
//!
//! Per experiment `<exp>` there are eight services:
//!
//! | service                          | pattern    | content                      |
//! |----------------------------------|------------|------------------------------|
//! | `torqueloop/<exp>/state`         | blackboard | newest [`StateMsg`]          |
//! | `torqueloop/<exp>/command`       | blackboard | newest [`CommandMsg`] per entry ([`COMMAND_SLOTS`]) |
//! | `torqueloop/<exp>/state_event`   | event      | "new state" wake-ups         |
//! | `torqueloop/<exp>/command_event` | event      | "new command" wake-ups       |
//! | `torqueloop/<exp>/log/plant`     | pub-sub    | every plant tick (recorder)  |
//! | `torqueloop/<exp>/log/controller`| pub-sub    | every command (recorder)     |
//! | `torqueloop/<exp>/log/report`    | pub-sub    | end-of-run reports           |
//! | `torqueloop/<exp>/log/ack`       | blackboard | what the recorder has taken  |
//!
//! The four `log/` services are opened by [`super::telemetry`], not by the
//! [`Endpoint`]: the loops reach them through a forwarder thread.
//!
//! # Why a blackboard and not publish-subscribe
//!
//! The per-tick path must not allocate. In iceoryx2 0.10 every publish-
//! subscribe `loan`/`loan_uninit`/`send_copy` heap-allocates a small shared
//! state (`Rc::new` in `SampleMutUninit::new`, 48 bytes; measured with a
//! counting allocator), so a publisher can never be allocation-free. The
//! blackboard pattern stores one value per key in shared memory behind a
//! lock-free single-writer/multi-reader cell (`UnrestrictedAtomic`): a write
//! copies the value in place and bumps a counter, a read copies it out —
//! zero-copy transport in shared memory, no allocation, no lock, no syscall.
//!
//! Latest-value semantics is exactly what the control loop wants (older
//! states are worthless; `try_latest` dropped them anyway). Each slot carries
//! a generation counter written by the publisher, so a reader knows whether
//! the value is new and exactly how many it missed
//! ([`StateSubscriber::last_skipped`]). A late joiner (controller restarted,
//! recorder attached mid-run) sees the newest value at once — no history
//! mechanism is needed. A recorder that is slower than the plant misses
//! values (and can count them) instead of slowing anybody down.
//!
//! The blackboard has exactly one writer: a second plant (or controller) for
//! the same experiment is refused with [`IpcError::WriterExists`] — two
//! clock masters would be a configuration error anyway. The writer of a
//! process that died is removed by dead-node cleanup (every [`Endpoint`]
//! does it on creation, and retries once when it finds the writer taken),
//! so a controller started after a killed one attaches; it writes another
//! entry of the command blackboard (see [`COMMAND_SLOTS`]).
//!
//! Dead peers are found by [`PeerMonitor`], a helper thread that polls
//! iceoryx2's node states off the real-time path.
//!
//! The event services only wake a peer that blocks in
//! [`WaitStrategy::Event`]; notifying costs no syscall while the peer does
//! not drain its listener (spinning peers).
//!
//! All service settings are constants of this module (not configuration),
//! so every process opens the services with identical settings and opening
//! can never fail on a settings mismatch between plant, controller and
//! recorders. Either side may create the services; the other opens them.
//!
//! Ports of `ipc::Service` are single-threaded (`!Send`): create the
//! [`Endpoint`] and its ports in the thread that runs the loop.

use core::cell::Cell;
use core::time::Duration;

use iceoryx2::node::{Node, NodeBuilder, node_name::NodeName};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, EntryHandleMutError, Writer, WriterCreateError};
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::service_name::ServiceName;

use super::messages::{CommandMsg, StateMsg, command_flags};
use super::termination::{StopToken, install_termination_handler};
use super::waiting::{WaitOutcome, wait_for};
use crate::rt::WaitStrategy;
use crate::rt::clock::now_ns;

/// The iceoryx2 service flavour: inter-process, single-threaded ports.
pub type Svc = iceoryx2::service::ipc::Service;

/// First component of every service name.
pub const SERVICE_PREFIX: &str = "torqueloop";
/// Longest accepted experiment name.
pub const MAX_EXPERIMENT_NAME_LEN: usize = 64;

/// Max readers per data service (controller/plant + recorders, monitors).
pub const MAX_READERS: usize = 8;
/// Max nodes (processes/endpoints) per service.
pub const MAX_NODES: usize = 16;
/// Max notifiers and listeners per event service.
pub const MAX_EVENT_PORTS: usize = 8;

/// Event id: new data was published.
pub const EVENT_DATA: usize = 1;
/// Event id: a notifier was dropped (the peer left cleanly).
pub const EVENT_PEER_LEFT: usize = 2;
/// Event id: a notifier's node was found dead (the peer crashed) during
/// dead-node cleanup.
pub const EVENT_PEER_DEAD: usize = 3;
const EVENT_ID_MAX: usize = 7;

/// How long dead-node cleanup waits for another process that is cleaning
/// the same dead node.
pub const CLEANUP_WAIT: Duration = Duration::from_millis(500);

/// Blackboard key of the single entry of each data service.
pub(super) type Key = u32;
pub(super) const ENTRY: Key = 0;

/// Entries (keys `0 .. COMMAND_SLOTS`) of the command blackboard.
///
/// Why more than one: in iceoryx2 0.10 a blackboard entry stays claimed by
/// its writer's entry handle in shared memory, and dead-node cleanup does
/// not release it — a controller killed with SIGKILL leaves its entry
/// unusable for as long as the service exists (the plant keeps it open).
/// So each controller claims the first free entry, and the plant reads the
/// one that changes; a run survives `COMMAND_SLOTS − 1` killed controllers.
/// A cleanly exiting controller releases its entry.
pub const COMMAND_SLOTS: usize = 8;

/// Identifies one published value: the writer's `epoch` (its creation time,
/// `CLOCK_MONOTONIC` ns, so a restarted writer never repeats an old pair)
/// and its publish `count` (1, 2, 3, ...). `(0, 0)` = nothing published.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("torqueloop::Generation")]
struct Generation {
    epoch: u64,
    count: u64,
}

/// The blackboard value: the message plus its [`Generation`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("torqueloop::StateSlot")]
struct StateSlot {
    generation: Generation,
    msg: StateMsg,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("torqueloop::CommandSlot")]
struct CommandSlot {
    generation: Generation,
    msg: CommandMsg,
}

/// Errors of the IPC layer (all of them at setup; the per-tick calls cannot
/// fail).
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The experiment name breaks the naming rules.
    #[error("invalid experiment name {name:?}: {reason}")]
    InvalidExperimentName {
        /// The rejected name.
        name: String,
        /// Which rule it breaks.
        reason: &'static str,
    },
    /// The data service already has its one writer: another plant (state)
    /// or controller (command) is running for this experiment.
    #[error("{service} already has a writer: another process publishes on this experiment")]
    WriterExists {
        /// The service name.
        service: String,
    },
    /// Every entry of the command blackboard is held by a controller that
    /// died while the service stayed open (see [`COMMAND_SLOTS`]).
    #[error(
        "{service}: all {slots} command entries are held by controllers that died while the plant kept the service open; restart the plant"
    )]
    SlotsExhausted {
        /// The service name.
        service: String,
        /// [`COMMAND_SLOTS`].
        slots: usize,
    },
    /// Creating the node, a service or a port failed.
    #[error("iceoryx2: {what} failed: {cause}")]
    Setup {
        /// What was being created.
        what: String,
        /// The iceoryx2 error.
        cause: String,
    },
}

/// A node created with iceoryx2's silent dead-node cleanup switched off:
/// the callers clean up (and report, or count deaths) themselves.
fn node_without_cleanup(name: &NodeName, what: &str) -> Result<Node<Svc>, IpcError> {
    let mut config = iceoryx2::config::Config::global_config().clone();
    config.global.node.cleanup_dead_nodes_on_creation = false;
    NodeBuilder::new()
        .name(name)
        .config(&config)
        .create::<Svc>()
        .map_err(|e| setup_err(what, e))
}

fn setup_err(what: impl Into<String>, cause: impl core::fmt::Debug) -> IpcError {
    IpcError::Setup {
        what: what.into(),
        cause: format!("{cause:?}"),
    }
}

/// Check an experiment name: 1..=64 ASCII letters, digits, `_` or `-`.
///
/// The name becomes a path component of the service names (`/` would nest
/// services, other characters are not portable to every iceoryx2 backend).
pub fn validate_experiment_name(name: &str) -> Result<(), IpcError> {
    let reason = if name.is_empty() {
        Some("it is empty")
    } else if name.len() > MAX_EXPERIMENT_NAME_LEN {
        Some("it is longer than 64 characters")
    } else if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        Some("only ASCII letters, digits, '_' and '-' are allowed")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(IpcError::InvalidExperimentName {
            name: name.to_string(),
            reason,
        }),
        None => Ok(()),
    }
}

/// The four service names of one experiment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// The experiment name.
    pub experiment: String,
    /// `torqueloop/<exp>/state`
    pub state: String,
    /// `torqueloop/<exp>/command`
    pub command: String,
    /// `torqueloop/<exp>/state_event`
    pub state_event: String,
    /// `torqueloop/<exp>/command_event`
    pub command_event: String,
    /// `torqueloop/<exp>/log/plant` (publish-subscribe, every plant tick)
    pub log_plant: String,
    /// `torqueloop/<exp>/log/controller` (publish-subscribe, every command)
    pub log_controller: String,
    /// `torqueloop/<exp>/log/report` (publish-subscribe, end-of-run reports)
    pub log_report: String,
    /// `torqueloop/<exp>/log/ack` (blackboard, what the recorder has taken)
    pub log_ack: String,
}

impl ServiceNames {
    /// Names for `experiment` (validated).
    pub fn for_experiment(experiment: &str) -> Result<Self, IpcError> {
        validate_experiment_name(experiment)?;
        let base = format!("{SERVICE_PREFIX}/{experiment}");
        Ok(Self {
            experiment: experiment.to_string(),
            state: format!("{base}/state"),
            command: format!("{base}/command"),
            state_event: format!("{base}/state_event"),
            command_event: format!("{base}/command_event"),
            log_plant: format!("{base}/log/plant"),
            log_controller: format!("{base}/log/controller"),
            log_report: format!("{base}/log/report"),
            log_ack: format!("{base}/log/ack"),
        })
    }
}

/// Dead-node cleanup result.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned (permissions, in progress).
    pub failed: u64,
}

/// Builds an [`Endpoint`].
#[derive(Debug, Clone)]
pub struct EndpointBuilder {
    experiment: String,
    node_name: String,
    events: bool,
}

fn service_name(n: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(n).map_err(|e| setup_err(format!("service name {n:?}"), e))
}

/// Open the blackboard `name`, or create it with `initial` if it does not
/// exist yet. Both peers call this; whoever comes first creates.
pub(super) fn open_or_create_blackboard<V: ZeroCopySend + Copy + core::fmt::Debug + 'static>(
    node: &Node<Svc>,
    name: &str,
    initial: V,
) -> Result<BlackboardFactory<Svc, Key>, IpcError> {
    open_or_create_blackboard_with(node, name, initial, 1)
}

/// [`open_or_create_blackboard`] with `entries` keys `0 .. entries`, all
/// starting at `initial`.
pub(super) fn open_or_create_blackboard_with<
    V: ZeroCopySend + Copy + core::fmt::Debug + 'static,
>(
    node: &Node<Svc>,
    name: &str,
    initial: V,
    entries: usize,
) -> Result<BlackboardFactory<Svc, Key>, IpcError> {
    let sname = service_name(name)?;
    let mut last_error = String::new();
    // Races (both peers creating at once, the last user closing it while we
    // open) resolve within a few attempts. iceoryx2 0.10 reports a service
    // whose static config another process is still writing (or removing)
    // as "corrupted": seen in CI when plant, controller and monitors
    // started together, so that is retried too.
    for _ in 0..200 {
        match node
            .service_builder(&sname)
            .blackboard_opener::<Key>()
            .max_readers(MAX_READERS)
            .max_nodes(MAX_NODES)
            .open()
        {
            Ok(f) => return Ok(f),
            Err(BlackboardOpenError::DoesNotExist) => {}
            Err(
                e @ (BlackboardOpenError::IsMarkedForDestruction
                | BlackboardOpenError::HangsInCreation
                | BlackboardOpenError::ServiceInCorruptedState
                | BlackboardOpenError::Interrupt),
            ) => {
                last_error = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
            Err(e) => return Err(setup_err(format!("opening service {name}"), e)),
        }
        let mut creator = node
            .service_builder(&sname)
            .blackboard_creator::<Key>()
            .max_readers(MAX_READERS)
            .max_nodes(MAX_NODES);
        for key in 0..entries.max(1) {
            creator = creator.add::<V>(key as Key, initial);
        }
        match creator.create() {
            Ok(f) => return Ok(f),
            Err(
                e @ (BlackboardCreateError::AlreadyExists
                | BlackboardCreateError::IsBeingCreatedByAnotherInstance
                | BlackboardCreateError::ServiceInCorruptedState
                | BlackboardCreateError::Interrupt),
            ) => {
                last_error = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(setup_err(format!("creating service {name}"), e)),
        }
    }
    Err(setup_err(
        format!("opening or creating service {name}"),
        last_error,
    ))
}

impl EndpointBuilder {
    /// Name of the iceoryx2 node (shown by `iox2 node list`), default
    /// `"torqueloop"`; e.g. `"plant"`, `"controller"`, `"recorder"`.
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = name.to_string();
        self
    }

    /// Create the event notifiers/listeners (default `true`). With `false`
    /// nobody is woken: [`WaitStrategy::Event`] then degrades to spinning.
    pub fn events(mut self, on: bool) -> Self {
        self.events = on;
        self
    }

    /// Create the node, clean up dead nodes of crashed runs, open or create
    /// the four services and install the termination handler.
    /// Not real-time safe: call before the loop.
    pub fn create(self) -> Result<Endpoint, IpcError> {
        let names = ServiceNames::for_experiment(&self.experiment)?;
        let node_name = NodeName::new(&self.node_name)
            .map_err(|e| setup_err(format!("node name {:?}", self.node_name), e))?;
        // Nodes of crashed runs keep their ports (e.g. the one writer of a
        // blackboard) registered until someone removes them; do it before
        // opening anything. iceoryx2 would do it silently inside
        // `NodeBuilder::create`; it is switched off there so that the
        // explicit call below can report what it removed.
        let node = node_without_cleanup(&node_name, "node creation")?;
        // Blocking (bounded): when several processes of a run start at once
        // after a crash, one of them cleans a dead node while the others
        // wait for it, instead of skipping it and then finding its writer.
        let state = node.blocking_cleanup_dead_nodes(CLEANUP_WAIT);
        let startup_cleanup = CleanupReport {
            cleaned: state.cleanups,
            failed: state.failed_cleanups,
        };

        let state_service = open_or_create_blackboard(
            &node,
            &names.state,
            StateSlot {
                generation: Generation::default(),
                msg: StateMsg::zeroed(),
            },
        )?;
        let command_service = open_or_create_blackboard_with(
            &node,
            &names.command,
            CommandSlot {
                generation: Generation::default(),
                msg: CommandMsg::zeroed(),
            },
            COMMAND_SLOTS,
        )?;

        let event_service = |name: &str| -> Result<EventFactory<Svc>, IpcError> {
            let sname = service_name(name)?;
            // The same creation races as the blackboards (see
            // `open_or_create_blackboard_with`); a settings mismatch stays
            // and fails after the attempts.
            let mut attempt = 0;
            loop {
                match node
                    .service_builder(&sname)
                    .event()
                    .max_notifiers(MAX_EVENT_PORTS)
                    .max_listeners(MAX_EVENT_PORTS)
                    .max_nodes(MAX_NODES)
                    .event_id_max_value(EVENT_ID_MAX)
                    .disable_deadline()
                    .disable_notifier_created_event()
                    .notifier_dropped_event(EventId::new(EVENT_PEER_LEFT))
                    .notifier_dead_event(EventId::new(EVENT_PEER_DEAD))
                    .open_or_create()
                {
                    Ok(f) => return Ok(f),
                    Err(e) if attempt >= 200 => {
                        return Err(setup_err(format!("service {name}"), e));
                    }
                    Err(_) => {
                        attempt += 1;
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
            }
        };
        let state_event = event_service(&names.state_event)?;
        let command_event = event_service(&names.command_event)?;

        // Node::wait makes iceoryx2 install its SIGINT/SIGTERM handlers (if
        // shared-memory creation has not already); ours goes in front of them.
        let _ = node.wait(Duration::ZERO);
        install_termination_handler()
            .map_err(|e| setup_err("installing the SIGINT/SIGTERM handler", e))?;

        Ok(Endpoint {
            names,
            events: self.events,
            stop: StopToken::new(),
            startup_cleanup,
            state_service,
            command_service,
            state_event,
            command_event,
            node,
        })
    }
}

/// One process's (or thread's) attachment to an experiment: the iceoryx2
/// node plus the four services. Create ports from it; the ports stay valid
/// on their own, but keep the endpoint alive for the run anyway.
pub struct Endpoint {
    names: ServiceNames,
    events: bool,
    stop: StopToken,
    startup_cleanup: CleanupReport,
    state_service: BlackboardFactory<Svc, Key>,
    command_service: BlackboardFactory<Svc, Key>,
    state_event: EventFactory<Svc>,
    command_event: EventFactory<Svc>,
    // Last: dropped after the services it owns.
    node: Node<Svc>,
}

impl core::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Endpoint")
            .field("names", &self.names)
            .field("events", &self.events)
            .field("startup_cleanup", &self.startup_cleanup)
            .finish_non_exhaustive()
    }
}

impl Endpoint {
    /// Start building an endpoint for `experiment`.
    pub fn builder(experiment: &str) -> EndpointBuilder {
        EndpointBuilder {
            experiment: experiment.to_string(),
            node_name: SERVICE_PREFIX.to_string(),
            events: true,
        }
    }

    /// The service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The experiment name.
    pub fn experiment(&self) -> &str {
        &self.names.experiment
    }

    /// Dead nodes removed when this endpoint was created.
    pub fn startup_cleanup(&self) -> CleanupReport {
        self.startup_cleanup
    }

    /// Remove the resources of dead nodes now — e.g. after a wait timed out,
    /// to find out whether the peer crashed: its writer disappears from
    /// [`state_writers`](Self::state_writers) / [`command_writers`](Self::command_writers),
    /// and its notifier's death is signalled to our listeners. Not
    /// real-time safe.
    pub fn cleanup_dead_nodes(&self) -> CleanupReport {
        let s = self.node.try_cleanup_dead_nodes();
        CleanupReport {
            cleaned: s.cleanups,
            failed: s.failed_cleanups,
        }
    }

    /// The stop token shared by all ports created from this endpoint.
    pub fn stop_token(&self) -> StopToken {
        self.stop.clone()
    }

    /// Writers (0 or 1: the plant) currently registered on the state service.
    pub fn state_writers(&self) -> usize {
        self.state_service.dynamic_config().number_of_writers()
    }

    /// Readers currently registered on the state service.
    pub fn state_readers(&self) -> usize {
        self.state_service.dynamic_config().number_of_readers()
    }

    /// Writers (0 or 1: the controller) currently registered on the command
    /// service.
    pub fn command_writers(&self) -> usize {
        self.command_service.dynamic_config().number_of_writers()
    }

    /// Readers currently registered on the command service.
    pub fn command_readers(&self) -> usize {
        self.command_service.dynamic_config().number_of_readers()
    }

    fn notifier(
        &self,
        factory: &EventFactory<Svc>,
        what: &str,
    ) -> Result<Option<Notifier<Svc>>, IpcError> {
        if !self.events {
            return Ok(None);
        }
        factory
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_DATA))
            .create()
            .map(Some)
            .map_err(|e| setup_err(format!("{what} notifier"), e))
    }

    fn listener(
        &self,
        factory: &EventFactory<Svc>,
        what: &str,
    ) -> Result<Option<Listener<Svc>>, IpcError> {
        if !self.events {
            return Ok(None);
        }
        factory
            .listener_builder()
            .create()
            .map(Some)
            .map_err(|e| setup_err(format!("{what} listener"), e))
    }

    fn writer(
        &self,
        factory: &BlackboardFactory<Svc, Key>,
        service: &str,
    ) -> Result<Writer<Svc, Key>, IpcError> {
        let mut cleaned = false;
        loop {
            match factory.writer_builder().create() {
                Ok(w) => return Ok(w),
                // The one writer may belong to a process that died a moment
                // ago (a killed controller being replaced): remove dead
                // nodes once and try again.
                Err(WriterCreateError::ExceedsMaxSupportedWriters) if !cleaned => {
                    cleaned = true;
                    let _ = factory.blocking_cleanup_dead_nodes(CLEANUP_WAIT);
                }
                Err(WriterCreateError::ExceedsMaxSupportedWriters) => {
                    return Err(IpcError::WriterExists {
                        service: service.to_string(),
                    });
                }
                Err(e) => return Err(setup_err(format!("writer on {service}"), e)),
            }
        }
    }

    fn reader(
        &self,
        factory: &BlackboardFactory<Svc, Key>,
        service: &str,
    ) -> Result<Reader<Svc, Key>, IpcError> {
        factory
            .reader_builder()
            .create()
            .map_err(|e| setup_err(format!("reader on {service}"), e))
    }

    /// Publisher of states (the plant). At most one per experiment.
    pub fn state_publisher(&self) -> Result<StatePublisher, IpcError> {
        let writer = self.writer(&self.state_service, &self.names.state)?;
        let entry = writer
            .entry::<StateSlot>(&ENTRY)
            .map_err(|e| setup_err("state entry", e))?;
        Ok(StatePublisher {
            entry,
            _writer: writer,
            epoch: now_ns(),
            count: Cell::new(0),
            notifier: self.notifier(&self.state_event, "state")?,
            notify_failures: Cell::new(0),
        })
    }

    /// Subscriber of states (the controller, recorders).
    pub fn state_subscriber(&self) -> Result<StateSubscriber, IpcError> {
        let reader = self.reader(&self.state_service, &self.names.state)?;
        let entry = reader
            .entry::<StateSlot>(&ENTRY)
            .map_err(|e| setup_err("state entry", e))?;
        // A late joiner takes the value that is already there: the newest
        // state is what a (re)started controller must answer.
        let current = entry.get().generation;
        let baseline = Generation {
            epoch: current.epoch,
            count: current.count.saturating_sub(1),
        };
        Ok(StateSubscriber {
            entry,
            _reader: reader,
            listener: self.listener(&self.state_event, "state")?,
            stop: self.stop.clone(),
            stats: SubscriberStats::starting_after(baseline),
        })
    }

    /// Publisher of commands (the controller). At most one per experiment.
    /// It claims the first free entry of the command blackboard (see
    /// [`COMMAND_SLOTS`]).
    pub fn command_publisher(&self) -> Result<CommandPublisher, IpcError> {
        let writer = self.writer(&self.command_service, &self.names.command)?;
        let mut claimed = None;
        for key in 0..COMMAND_SLOTS as Key {
            match writer.entry::<CommandSlot>(&key) {
                Ok(e) => {
                    claimed = Some(e);
                    break;
                }
                // held by a dead controller's handle
                Err(EntryHandleMutError::HandleAlreadyExists) => {}
                Err(e) => return Err(setup_err("command entry", e)),
            }
        }
        let entry = claimed.ok_or_else(|| IpcError::SlotsExhausted {
            service: self.names.command.clone(),
            slots: COMMAND_SLOTS,
        })?;
        Ok(CommandPublisher {
            entry,
            _writer: writer,
            epoch: now_ns(),
            count: Cell::new(0),
            notifier: self.notifier(&self.command_event, "command")?,
            notify_failures: Cell::new(0),
        })
    }

    /// Subscriber of commands (the plant, recorders): reads every entry of
    /// the command blackboard (see [`COMMAND_SLOTS`]).
    pub fn command_subscriber(&self) -> Result<CommandSubscriber, IpcError> {
        let reader = self.reader(&self.command_service, &self.names.command)?;
        let mut entries = Vec::with_capacity(COMMAND_SLOTS);
        let mut last = Vec::with_capacity(COMMAND_SLOTS);
        for key in 0..COMMAND_SLOTS as Key {
            let e = reader
                .entry::<CommandSlot>(&key)
                .map_err(|e| setup_err("command entry", e))?;
            // A command that is already there answers a state of somebody
            // else's past: never take it as new.
            last.push(Cell::new(e.get().generation));
            entries.push(e);
        }
        Ok(CommandSubscriber {
            entries,
            last,
            active: Cell::new(0),
            _reader: reader,
            listener: self.listener(&self.command_event, "command")?,
            stop: self.stop.clone(),
            stats: SubscriberStats::default(),
        })
    }

    /// The plant's two ports.
    pub fn plant_ports(&self) -> Result<(StatePublisher, CommandSubscriber), IpcError> {
        Ok((self.state_publisher()?, self.command_subscriber()?))
    }

    /// The controller's two ports.
    pub fn controller_ports(&self) -> Result<(StateSubscriber, CommandPublisher), IpcError> {
        Ok((self.state_subscriber()?, self.command_publisher()?))
    }
}

/// Counters of a subscriber (plain `Cell`s: the ports are single-threaded).
#[derive(Debug, Default)]
struct SubscriberStats {
    /// Generation of the last value taken (or the baseline).
    last_generation: Cell<Generation>,
    received: Cell<u64>,
    last_skipped: Cell<u64>,
    skipped: Cell<u64>,
    ignored: Cell<u64>,
    peer_gone: Cell<u64>,
    /// A command with [`command_flags::STOP`] was seen.
    stop: Cell<bool>,
}

fn bump(c: &Cell<u64>, n: u64) {
    c.set(c.get() + n);
}

impl SubscriberStats {
    fn starting_after(baseline: Generation) -> Self {
        let s = Self::default();
        s.last_generation.set(baseline);
        s
    }

    /// Account for taking the value of `generation`; false if it was already
    /// taken (nothing new).
    #[inline]
    fn take(&self, generation: Generation) -> bool {
        let last = self.last_generation.get();
        if generation == last || generation.count == 0 {
            return false;
        }
        // Same writer: the values between were missed. A new writer (a
        // restarted peer): all its values before this one were missed.
        let skipped = if generation.epoch == last.epoch {
            generation.count.saturating_sub(last.count + 1)
        } else {
            generation.count - 1
        };
        self.last_generation.set(generation);
        self.last_skipped.set(skipped);
        bump(&self.skipped, skipped);
        true
    }
}

macro_rules! publisher_impl {
    ($name:ident, $msg:ty, $slot:ident, $stamp:ident, $doc:literal) => {
        #[doc = $doc]
        ///
        /// `publish` copies the message into the blackboard slot in shared
        /// memory (lock-free, single writer) with the next generation number,
        /// then notifies the peer's listener (if events are on). Real-time
        /// safe: no allocation, no lock; the only syscall is the event
        /// notification, and only while the peer blocks in `Event` mode.
        pub struct $name {
            entry: EntryHandleMut<Svc, Key, $slot>,
            _writer: Writer<Svc, Key>,
            epoch: u64,
            count: Cell<u64>,
            notifier: Option<Notifier<Svc>>,
            notify_failures: Cell<u64>,
        }

        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.debug_struct(stringify!($name))
                    .field("published", &self.count.get())
                    .field("events", &self.notifier.is_some())
                    .field("notify_failures", &self.notify_failures.get())
                    .finish()
            }
        }

        impl $name {
            #[inline]
            fn write(&self, msg: $msg) {
                let count = self.count.get() + 1;
                self.count.set(count);
                let generation = Generation {
                    epoch: self.epoch,
                    count,
                };
                self.entry.update_with_copy($slot { generation, msg });
                if let Some(n) = &self.notifier {
                    if n.notify_with_custom_event_id(EventId::new(EVENT_DATA)).is_err() {
                        bump(&self.notify_failures, 1);
                    }
                }
            }

            /// Publish `msg` verbatim. Never fails at present (the `Result`
            /// keeps the signature stable across transports).
            #[inline]
            pub fn publish(&self, msg: &$msg) -> Result<(), IpcError> {
                self.write(*msg);
                Ok(())
            }

            #[doc = concat!("Publish `msg` with `", stringify!($stamp), "` set to `now_ns()` at the moment of publishing; returns that timestamp.")]
            #[inline]
            pub fn publish_now(&self, msg: &$msg) -> Result<u64, IpcError> {
                let mut m = *msg;
                let t = now_ns();
                m.$stamp = t;
                self.write(m);
                Ok(t)
            }

            /// Number of messages published so far.
            pub fn published(&self) -> u64 {
                self.count.get()
            }

            /// Notifications that could not be delivered.
            pub fn notify_failures(&self) -> u64 {
                self.notify_failures.get()
            }
        }
    };
}

publisher_impl!(
    StatePublisher,
    StateMsg,
    StateSlot,
    t_pub_ns,
    "Publishes [`StateMsg`]s (the plant, clock master)."
);
publisher_impl!(
    CommandPublisher,
    CommandMsg,
    CommandSlot,
    t_sent_ns,
    "Publishes [`CommandMsg`]s (the controller)."
);

macro_rules! subscriber_common {
    ($name:ident, $msg:ty, $slot:ident) => {
        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.debug_struct(stringify!($name))
                    .field("events", &self.listener.is_some())
                    .field("stats", &self.stats)
                    .finish()
            }
        }

        impl $name {
            #[inline]
            fn slot(&self) -> $slot {
                *self.entry.get()
            }

            /// The newest message not returned before, if any. Values the
            /// publisher wrote in between are lost and counted (see
            /// [`last_skipped`](Self::last_skipped)). Real-time safe: a
            /// lock-free copy out of shared memory.
            #[inline]
            pub fn try_latest(&self) -> Option<$msg> {
                let slot = self.slot();
                if self.stats.take(slot.generation) {
                    bump(&self.stats.received, 1);
                    Some(slot.msg)
                } else {
                    None
                }
            }

            /// The current value whether new or not (`None` before the first
            /// publish); does not count as received. For free-running use:
            /// "apply the last command".
            #[inline]
            pub fn peek(&self) -> Option<$msg> {
                let slot = self.slot();
                (slot.generation.count != 0).then_some(slot.msg)
            }
        }

        subscriber_stats!($name);
    };
}

/// The counters every subscriber (`stats: SubscriberStats`, `listener`)
/// reports.
macro_rules! subscriber_stats {
    ($name:ident) => {
        impl $name {
            /// Messages returned so far.
            pub fn received(&self) -> u64 {
                self.stats.received.get()
            }

            /// Messages the publisher wrote between the last two values this
            /// subscriber took (0 = it saw every one).
            pub fn last_skipped(&self) -> u64 {
                self.stats.last_skipped.get()
            }

            /// Total messages missed.
            pub fn skipped(&self) -> u64 {
                self.stats.skipped.get()
            }

            /// "Peer left" / "peer died" events seen by this subscriber's
            /// listener (only drained during `Event` waits).
            pub fn peer_gone_events(&self) -> u64 {
                self.stats.peer_gone.get()
            }

            /// True if this subscriber has an event listener.
            pub fn has_events(&self) -> bool {
                self.listener.is_some()
            }
        }
    };
}

/// Receives [`StateMsg`]s (the controller; also recorders).
pub struct StateSubscriber {
    entry: EntryHandle<Svc, Key, StateSlot>,
    _reader: Reader<Svc, Key>,
    listener: Option<Listener<Svc>>,
    stop: StopToken,
    stats: SubscriberStats,
}

subscriber_common!(StateSubscriber, StateMsg, StateSlot);

impl StateSubscriber {
    /// Wait for a new state with `strategy`.
    ///
    /// `expected_ns` is when the state is expected (the plant's next
    /// deadline; only `Hybrid` uses it), `deadline_ns` the absolute time
    /// after which [`WaitOutcome::Timeout`] is returned. Real-time safe.
    #[inline]
    pub fn wait(
        &self,
        strategy: WaitStrategy,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> WaitOutcome<StateMsg> {
        wait_for(
            strategy,
            expected_ns,
            deadline_ns,
            self.listener.as_ref(),
            &self.stop,
            &self.stats.peer_gone,
            || self.try_latest(),
        )
    }

    /// [`wait`](Self::wait) with a relative timeout; the state is expected
    /// now (so `Hybrid` spins at once).
    #[inline]
    pub fn wait_timeout(&self, strategy: WaitStrategy, timeout_ns: u64) -> WaitOutcome<StateMsg> {
        let now = now_ns();
        self.wait(strategy, now, now.saturating_add(timeout_ns))
    }
}

/// Receives [`CommandMsg`]s (the plant; also recorders).
///
/// It reads the entry the current controller writes first and looks at the
/// other [`COMMAND_SLOTS`] entries only when that one has nothing new (a
/// controller that replaced a dead one writes another entry): one
/// lock-free copy out of shared memory per tick in the normal case.
pub struct CommandSubscriber {
    entries: Vec<EntryHandle<Svc, Key, CommandSlot>>,
    /// Generation last taken (or the baseline) per entry.
    last: Vec<Cell<Generation>>,
    /// The entry that yielded the last new command.
    active: Cell<usize>,
    _reader: Reader<Svc, Key>,
    listener: Option<Listener<Svc>>,
    stop: StopToken,
    stats: SubscriberStats,
}

impl core::fmt::Debug for CommandSubscriber {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CommandSubscriber")
            .field("events", &self.listener.is_some())
            .field("active", &self.active.get())
            .field("stats", &self.stats)
            .finish()
    }
}

subscriber_stats!(CommandSubscriber);

impl CommandSubscriber {
    /// The value of entry `i` if it is new (and account for what was
    /// missed in between).
    #[inline]
    fn new_in(&self, i: usize) -> Option<CommandMsg> {
        let slot = *self.entries[i].get();
        let g = slot.generation;
        let last = self.last[i].get();
        if g == last || g.count == 0 {
            return None;
        }
        let skipped = if g.epoch == last.epoch {
            g.count.saturating_sub(last.count + 1)
        } else {
            g.count - 1
        };
        self.last[i].set(g);
        self.stats.last_skipped.set(skipped);
        bump(&self.stats.skipped, skipped);
        Some(slot.msg)
    }

    /// Calls `f` with each new value, the active entry first, until it
    /// returns `Some`. Real-time safe.
    #[inline]
    fn scan<T>(&self, mut f: impl FnMut(CommandMsg) -> Option<T>) -> Option<T> {
        let a = self.active.get();
        if let Some(m) = self.new_in(a)
            && let Some(t) = f(m)
        {
            return Some(t);
        }
        for i in (0..self.entries.len()).filter(|&i| i != a) {
            if let Some(m) = self.new_in(i) {
                self.active.set(i);
                if let Some(t) = f(m) {
                    return Some(t);
                }
            }
        }
        None
    }

    /// The newest message not returned before, if any. Real-time safe.
    #[inline]
    pub fn try_latest(&self) -> Option<CommandMsg> {
        let m = self.scan(Some);
        if m.is_some() {
            bump(&self.stats.received, 1);
        }
        m
    }

    /// The current value of the most recent writer whether new or not
    /// (`None` before the first publish); does not count as received.
    #[inline]
    pub fn peek(&self) -> Option<CommandMsg> {
        self.entries
            .iter()
            .map(|e| *e.get())
            .filter(|s| s.generation.count != 0)
            .max_by_key(|s| (s.generation.epoch, s.generation.count))
            .map(|s| s.msg)
    }

    /// The newest command if it is new and answers state `seq`. A new
    /// command answering any other state is stale: it is consumed and
    /// counted by [`ignored`](Self::ignored). Real-time safe.
    #[inline]
    pub fn try_receive_answer(&self, seq: u64) -> Option<CommandMsg> {
        self.scan(|m| {
            if m.flags & command_flags::STOP != 0 {
                self.stats.stop.set(true);
                None
            } else if m.answers_seq == seq {
                bump(&self.stats.received, 1);
                Some(m)
            } else {
                bump(&self.stats.ignored, 1);
                None
            }
        })
    }

    /// A controller asked to end the run (a command with
    /// [`command_flags::STOP`] arrived through
    /// [`try_receive_answer`](Self::try_receive_answer)). Real-time safe.
    #[inline]
    pub fn stop_requested(&self) -> bool {
        self.stats.stop.get()
    }

    /// The command entry the last new command came from.
    pub fn active_entry(&self) -> usize {
        self.active.get()
    }

    /// New commands dropped by [`try_receive_answer`](Self::try_receive_answer)
    /// because they answered another state.
    pub fn ignored(&self) -> u64 {
        self.stats.ignored.get()
    }

    /// Lockstep: wait for the command answering state `seq`, ignoring stale
    /// ones. `expected_ns`: when the answer is expected (`Hybrid` only);
    /// `deadline_ns`: absolute timeout. Real-time safe.
    #[inline]
    pub fn wait_for_answer(
        &self,
        seq: u64,
        strategy: WaitStrategy,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> WaitOutcome<CommandMsg> {
        wait_for(
            strategy,
            expected_ns,
            deadline_ns,
            self.listener.as_ref(),
            &self.stop,
            &self.stats.peer_gone,
            || self.try_receive_answer(seq),
        )
    }

    /// [`wait_for_answer`](Self::wait_for_answer) with a relative timeout,
    /// the answer expected now.
    #[inline]
    pub fn wait_for_answer_timeout(
        &self,
        seq: u64,
        strategy: WaitStrategy,
        timeout_ns: u64,
    ) -> WaitOutcome<CommandMsg> {
        let now = now_ns();
        self.wait_for_answer(seq, strategy, now, now.saturating_add(timeout_ns))
    }
}

/// The peer a [`PeerMonitor`] watches: the one writer of a data service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// The plant (writer of `state`), watched by the controller.
    Plant,
    /// The controller (writer of `command`), watched by the plant.
    Controller,
}

impl Peer {
    pub fn name(self) -> &'static str {
        match self {
            Peer::Plant => "plant",
            Peer::Controller => "controller",
        }
    }
}

#[derive(Debug, Default)]
struct MonitorShared {
    quit: std::sync::atomic::AtomicBool,
    deaths: std::sync::atomic::AtomicU64,
    departures: std::sync::atomic::AtomicU64,
    writers: std::sync::atomic::AtomicU64,
    polls: std::sync::atomic::AtomicU64,
    last_death_ns: std::sync::atomic::AtomicU64,
}

/// Dead-node detection of the peer, off the real-time path.
///
/// A helper thread (`SCHED_OTHER`, unpinned: spawn it *before* applying the
/// real-time settings) with its own iceoryx2 node polls, every `interval`,
/// the nodes registered on the peer's data service. When the node holding
/// the service's writer is dead (its process is gone — iceoryx2 sees the
/// node's monitoring lock released), it counts a death, requests the
/// optional [`StopToken`] and removes the dead node's resources, so that a
/// restarted peer can create its writer again. A writer that disappears
/// without dying (the peer exited) counts as a departure.
///
/// The loop reads the counters with one relaxed atomic load each: no
/// allocation, no lock, no syscall. Listing nodes and cleaning them up is
/// neither (it reads files and allocates), which is why it lives here.
pub struct PeerMonitor {
    shared: std::sync::Arc<MonitorShared>,
    thread: Option<std::thread::JoinHandle<()>>,
    peer: Peer,
}

impl core::fmt::Debug for PeerMonitor {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PeerMonitor")
            .field("peer", &self.peer)
            .field("deaths", &self.deaths())
            .field("departures", &self.departures())
            .field("writers", &self.writers())
            .finish()
    }
}

impl PeerMonitor {
    /// Start watching `peer` of `experiment`. `on_loss` is stopped when the
    /// peer dies or leaves (the controller uses it to end its wait at once).
    /// Not real-time safe.
    pub fn spawn(
        experiment: &str,
        peer: Peer,
        interval: Duration,
        on_loss: Option<StopToken>,
    ) -> Result<Self, IpcError> {
        use std::sync::atomic::Ordering::Relaxed;
        let names = ServiceNames::for_experiment(experiment)?;
        let shared = std::sync::Arc::new(MonitorShared::default());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), IpcError>>();
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name(format!("{}-monitor", peer.name()))
            .spawn(move || {
                let setup = || -> Result<_, IpcError> {
                    let node_name = NodeName::new(&format!("{}-monitor", peer.name()))
                        .map_err(|e| setup_err("monitor node name", e))?;
                    let node = node_without_cleanup(&node_name, "monitor node creation")?;
                    let factory = match peer {
                        Peer::Plant => open_or_create_blackboard(
                            &node,
                            &names.state,
                            StateSlot {
                                generation: Generation::default(),
                                msg: StateMsg::zeroed(),
                            },
                        )?,
                        Peer::Controller => open_or_create_blackboard_with(
                            &node,
                            &names.command,
                            CommandSlot {
                                generation: Generation::default(),
                                msg: CommandMsg::zeroed(),
                            },
                            COMMAND_SLOTS,
                        )?,
                    };
                    Ok((node, factory))
                };
                let (_node, factory) = match setup() {
                    Ok(v) => v,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                // Ready after the first poll, so a caller's baseline of
                // `deaths()` already includes writers that were dead before
                // it started.
                let mut ready = Some(ready_tx);
                let mut writer_nodes = Vec::with_capacity(4);
                let mut prev_nodes = Vec::with_capacity(4);
                // The writer node whose death was counted last.
                let mut counted: Option<iceoryx2::identifiers::UniqueNodeId> = None;
                let mut last_full: Option<std::time::Instant> = None;
                while !sh.quit.load(Relaxed) {
                    writer_nodes.clear();
                    factory.dynamic_config().list_writers(|w| {
                        writer_nodes.push(w.node_id);
                        iceoryx2::prelude::CallbackProgression::Continue
                    });
                    let mut death = |id: iceoryx2::identifiers::UniqueNodeId| {
                        if counted != Some(id) {
                            counted = Some(id);
                            sh.last_death_ns.store(now_ns(), Relaxed);
                            sh.deaths.fetch_add(1, Relaxed);
                            if let Some(t) = &on_loss {
                                t.request_stop();
                            }
                        }
                    };
                    // Cheap and early: the writer's process is exiting (the
                    // kernel tears down a large mlock'ed process for tens of
                    // ms before its iceoryx2 node looks dead), a zombie or
                    // gone — with its writer still registered, so it did not
                    // exit cleanly.
                    let exiting = writer_nodes.iter().copied().find(|id| {
                        id.pid::<Svc>()
                            .is_ok_and(|p| !process_running(p.value() as libc::pid_t))
                    });
                    if let Some(id) = exiting {
                        death(id);
                    }
                    // iceoryx2's dead-node detection: confirms, and its
                    // cleanup frees the writer for a restarted peer (and
                    // tells the listeners, EVENT_PEER_DEAD). At once for an
                    // exiting process, else at a low rate as a backstop.
                    let full_due =
                        last_full.is_none_or(|t| t.elapsed() >= MONITOR_FULL_CHECK_EVERY);
                    if exiting.is_some() || full_due {
                        last_full = Some(std::time::Instant::now());
                        let mut dead = None;
                        let _ = factory.nodes(|state| {
                            if let iceoryx2::node::NodeState::Dead(view) = &state {
                                use iceoryx2::node::NodeView as _;
                                if writer_nodes.contains(view.id()) {
                                    dead = Some(*view.id());
                                }
                            }
                            iceoryx2::prelude::CallbackProgression::Continue
                        });
                        if let Some(id) = dead {
                            death(id);
                            let _ = factory.try_cleanup_dead_nodes();
                        }
                    }
                    let writers = factory.dynamic_config().number_of_writers() as u64;
                    if writers == 0
                        && !prev_nodes.is_empty()
                        && !counted.is_some_and(|c| prev_nodes.contains(&c))
                    {
                        sh.departures.fetch_add(1, Relaxed);
                        if let Some(t) = &on_loss {
                            t.request_stop();
                        }
                    }
                    prev_nodes.clear();
                    prev_nodes.extend(writer_nodes.iter().copied());
                    sh.writers.store(writers, Relaxed);
                    sh.polls.fetch_add(1, Relaxed);
                    if let Some(tx) = ready.take() {
                        let _ = tx.send(Ok(()));
                    }
                    std::thread::sleep(interval);
                }
            })
            .map_err(|e| setup_err("spawning the monitor thread", e))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
                peer,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(e) => {
                let _ = thread.join();
                Err(setup_err("monitor thread start", e))
            }
        }
    }

    /// The watched peer.
    pub fn peer(&self) -> Peer {
        self.peer
    }

    /// Deaths of the peer seen so far. Real-time safe (one atomic load).
    #[inline]
    pub fn deaths(&self) -> u64 {
        self.shared
            .deaths
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Times the peer's writer went away without a death (it exited).
    /// Real-time safe.
    #[inline]
    pub fn departures(&self) -> u64 {
        self.shared
            .departures
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Writers on the peer's service at the last poll. Real-time safe.
    #[inline]
    pub fn writers(&self) -> u64 {
        self.shared
            .writers
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Polls done so far.
    pub fn polls(&self) -> u64 {
        self.shared.polls.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// `CLOCK_MONOTONIC` ns of the last death seen (0 = none).
    pub fn last_death_ns(&self) -> u64 {
        self.shared
            .last_death_ns
            .load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Drop for PeerMonitor {
    fn drop(&mut self) {
        self.shared
            .quit
            .store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A [`PeerMonitor`] asks iceoryx2 about the peer's node this often even
/// when its process looks alive.
pub const MONITOR_FULL_CHECK_EVERY: Duration = Duration::from_millis(100);

/// The process `pid` exists and is neither exiting nor a zombie
/// (`/proc/<pid>/stat`: state not `Z`/`X`, flags without `PF_EXITING`).
fn process_running(pid: libc::pid_t) -> bool {
    const PF_EXITING: u64 = 0x4;
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    if r != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
        return false;
    }
    let Ok(stat) = std::fs::read(format!("/proc/{pid}/stat")) else {
        return r == 0;
    };
    // `pid (comm) S ppid pgrp session tty_nr tpgid flags ...`: the fields
    // after the last ')'.
    let Some(close) = stat.iter().rposition(|&b| b == b')') else {
        return true;
    };
    let rest = String::from_utf8_lossy(&stat[close + 1..]);
    let mut fields = rest.split_ascii_whitespace();
    let state = fields.next().unwrap_or("R");
    let flags = fields
        .nth(5)
        .and_then(|f| f.parse::<u64>().ok())
        .unwrap_or(0);
    !(state == "Z" || state == "X" || flags & PF_EXITING != 0)
}

/// The iceoryx2 services of `experiment` that exist on this machine
/// (`torqueloop/<experiment>/…`), e.g. to check that a run left nothing
/// behind. A service exists while any node — alive, or dead and not yet
/// cleaned up — is attached to it. Not real-time safe.
pub fn existing_services(experiment: &str) -> Result<Vec<String>, IpcError> {
    use iceoryx2::service::Service as _;
    validate_experiment_name(experiment)?;
    let prefix = format!("{SERVICE_PREFIX}/{experiment}/");
    let mut out = Vec::new();
    Svc::list(iceoryx2::config::Config::global_config(), |details| {
        let name = details.static_details.name().as_str();
        if name.starts_with(&prefix) {
            out.push(name.to_string());
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| setup_err("listing services", e))?;
    out.sort();
    Ok(out)
}
