//! The [`Endpoint`]: one process's attachment to an experiment (its iceoryx2
//! node and the four services of the control loop), which creates the
//! ports; and the dead-node cleanup that frees what crashed runs left.

use core::time::Duration;

use iceoryx2::node::{Node, node_name::NodeName};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::Reader;
use iceoryx2::port::writer::{EntryHandleMutError, Writer, WriterCreateError};
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;

use super::error::{IpcError, SetupCause};
use super::messages::{CommandMsg, PROTOCOL_VERSION, StateMsg, experiment_hash};
use super::names::{
    CLEANUP_WAIT, COMMAND_SLOTS, ENTRY, EVENT_DATA, EVENT_ID_MAX, EVENT_PEER_DEAD, EVENT_PEER_LEFT,
    Key, MAX_EVENT_PORTS, MAX_NODES, MAX_READERS, SERVICE_PREFIX, ServiceNames, Svc,
    legacy_state_name, service_name,
};
use super::ports::{
    CommandPublisher, CommandSubscriber, Message, Publisher, StatePublisher, StateSubscriber,
    Subscriber,
};
use super::run::{self, RunId};
use super::termination::{StopToken, install_termination_handler};

/// Dead-node cleanup result.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned (permissions, in progress).
    pub failed: u64,
}

impl CleanupReport {
    fn of(state: iceoryx2::node::CleanupState) -> Self {
        Self {
            cleaned: state.cleanups,
            failed: state.failed_cleanups,
        }
    }
}

/// Remove the resources of the dead nodes `node` can see now. Not real-time
/// safe.
pub(super) fn cleanup_dead_nodes(node: &Node<Svc>) -> CleanupReport {
    CleanupReport::of(node.try_cleanup_dead_nodes())
}

/// A node created with iceoryx2's silent dead-node cleanup switched off:
/// the callers clean up (and report, or count deaths) themselves.
pub(super) fn node_without_cleanup(name: &NodeName, what: &str) -> Result<Node<Svc>, IpcError> {
    super::user::node(name, false, what)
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

/// The data service of `M` (its [`Message::ENTRIES`] entries empty if this
/// call creates it).
pub(super) fn open_data_service<M: Message>(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<BlackboardFactory<Svc, Key>, IpcError> {
    open_or_create_blackboard_with(node, M::service(names), M::empty_slot(), M::ENTRIES)
}

/// [`open_or_create_blackboard`] with `entries` keys `0 .. entries`, all
/// starting at `initial`.
fn open_or_create_blackboard_with<V: ZeroCopySend + Copy + core::fmt::Debug + 'static>(
    node: &Node<Svc>,
    name: &str,
    initial: V,
    entries: usize,
) -> Result<BlackboardFactory<Svc, Key>, IpcError> {
    let sname = service_name(name)?;
    let open = || {
        node.service_builder(&sname)
            .blackboard_opener::<Key>()
            .max_readers(MAX_READERS)
            .max_nodes(MAX_NODES)
            .open()
    };
    let create = || {
        let mut creator = node
            .service_builder(&sname)
            .blackboard_creator::<Key>()
            .max_readers(MAX_READERS)
            .max_nodes(MAX_NODES);
        for key in 0..entries.max(1) {
            creator = creator.add::<V>(key as Key, initial);
        }
        creator.create()
    };
    // Races (both peers creating at once, the last user closing it while we
    // open) resolve within a few attempts. iceoryx2 0.10 reports a service
    // whose static config another process is still writing (or removing)
    // as "corrupted": seen in CI when plant, controller and monitors
    // started together, so that is retried too.
    let open_race = |e: &BlackboardOpenError| {
        use BlackboardOpenError::*;
        matches!(
            e,
            IsMarkedForDestruction | HangsInCreation | ServiceInCorruptedState | Interrupt
        )
    };
    let create_race = |e: &BlackboardCreateError| {
        use BlackboardCreateError::*;
        matches!(
            e,
            AlreadyExists | IsBeingCreatedByAnotherInstance | ServiceInCorruptedState | Interrupt
        )
    };
    let mut last_error: SetupCause = "no attempt was made".into();
    for _ in 0..OPEN_ATTEMPTS {
        match open() {
            Ok(f) => return Ok(f),
            Err(BlackboardOpenError::DoesNotExist) => match create() {
                Ok(f) => return Ok(f),
                Err(e) if create_race(&e) => last_error = e.into(),
                Err(e) => return Err(IpcError::setup(format!("creating service {name}"), e)),
            },
            Err(e) if open_race(&e) => last_error = e.into(),
            Err(e) => return Err(IpcError::setup(format!("opening service {name}"), e)),
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Err(IpcError::setup(
        format!("opening or creating service {name}"),
        last_error,
    ))
}

/// How often opening a service is tried before its error counts.
const OPEN_ATTEMPTS: usize = 200;

/// `open()` until it succeeds, at most [`OPEN_ATTEMPTS`] times, `pause`
/// apart, for the service `name`. Creation races between processes (both
/// creating at once, the last user removing the service while another
/// opens it) resolve within a few attempts; a settings mismatch does not,
/// and its error is the cause.
pub(super) fn open_retrying<T, E: Into<SetupCause>>(
    name: &str,
    pause: Duration,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut attempt = 1;
    loop {
        match open() {
            Ok(v) => return Ok(v),
            Err(e) if attempt >= OPEN_ATTEMPTS => {
                return Err(IpcError::setup(
                    format!("opening or creating service {name}"),
                    e,
                ));
            }
            Err(_) => {
                attempt += 1;
                std::thread::sleep(pause);
            }
        }
    }
}

/// Open or create the event service `name`.
fn open_or_create_event(node: &Node<Svc>, name: &str) -> Result<EventFactory<Svc>, IpcError> {
    let sname = service_name(name)?;
    open_retrying(name, Duration::from_millis(1), || {
        node.service_builder(&sname)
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
    })
}

/// Builds an [`Endpoint`].
#[derive(Debug, Clone)]
pub struct EndpointBuilder {
    experiment: String,
    run: Option<RunId>,
    node_name: String,
    events: bool,
}

impl EndpointBuilder {
    /// The run to attach to. Without it, [`create`](Self::create) attaches
    /// to *the* run of the experiment ([`run::resolve`]: an error when none
    /// or several run).
    pub fn run(mut self, run: RunId) -> Self {
        self.run = Some(run);
        self
    }

    /// Name of the iceoryx2 node (shown by `iox2 node list`), default
    /// `"torqueloop"`; e.g. `"plant"`, `"controller"`, `"recorder"`.
    pub fn node_name(mut self, name: &str) -> Self {
        self.node_name = name.to_string();
        self
    }

    /// Create the event notifiers/listeners (default `true`). With `false`
    /// nobody is woken: [`WaitStrategy::Event`](crate::rt::WaitStrategy::Event)
    /// then degrades to spinning.
    pub fn events(mut self, on: bool) -> Self {
        self.events = on;
        self
    }

    /// Create the node, clean up dead nodes of crashed runs, open or create
    /// the four services and install the termination handler.
    /// Not real-time safe: call before the loop.
    pub fn create(self) -> Result<Endpoint, IpcError> {
        let run = match self.run {
            Some(r) => r,
            None => run::resolve(&self.experiment)?,
        };
        let names = ServiceNames::for_run(&self.experiment, run)?;
        let node_name = NodeName::new(&self.node_name)
            .map_err(|e| IpcError::setup(format!("node name {:?}", self.node_name), e))?;
        // Nodes of crashed runs keep their ports (e.g. the one writer of a
        // blackboard) registered until someone removes them; do it before
        // opening anything. iceoryx2 would do it silently inside
        // `NodeBuilder::create`; it is switched off there so that the
        // explicit call below can report what it removed.
        let node = node_without_cleanup(&node_name, "node creation")?;
        // Blocking (bounded): when several processes of a run start at once
        // after a crash, one of them cleans a dead node while the others
        // wait for it, instead of skipping it and then finding its writer.
        let startup_cleanup = CleanupReport::of(node.blocking_cleanup_dead_nodes(CLEANUP_WAIT));

        let state_service = open_data_service::<StateMsg>(&node, &names)?;
        let command_service = open_data_service::<CommandMsg>(&node, &names)?;
        let state_event = open_or_create_event(&node, &names.state_event)?;
        let command_event = open_or_create_event(&node, &names.command_event)?;

        // Node::wait makes iceoryx2 install its SIGINT/SIGTERM handlers (if
        // shared-memory creation has not already); ours goes in front of them.
        let _ = node.wait(Duration::ZERO);
        install_termination_handler()
            .map_err(|e| IpcError::setup("installing the SIGINT/SIGTERM handler", e))?;

        Ok(Endpoint {
            names,
            events: self.events,
            stop: StopToken::new(),
            startup_cleanup,
            state_service,
            command_service,
            state_event,
            command_event,
            legacy: core::cell::RefCell::new(None),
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
    /// The legacy announcement (the plant's endpoint, once it publishes).
    legacy: core::cell::RefCell<Option<BlackboardFactory<Svc, Key>>>,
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
            run: None,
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

    /// The run.
    pub fn run(&self) -> RunId {
        self.names.run
    }

    /// Open (or create) the legacy announcement `torqueloop/<exp>/state`
    /// ([`super::names`]): one state of this build's protocol version, so
    /// that a protocol-version-2 client, which looks for the state there,
    /// is refused with "protocol version 3" instead of waiting. Plants of
    /// several runs share it (it never changes: nobody writes it). A
    /// failure is not fatal to the run and is returned for a warning.
    pub fn announce_legacy(&self) -> Result<(), IpcError> {
        if self.legacy.borrow().is_some() {
            return Ok(());
        }
        let name = legacy_state_name(self.experiment())?;
        let mut msg = StateMsg::zeroed();
        msg.protocol_version = PROTOCOL_VERSION;
        msg.experiment_hash = experiment_hash(self.experiment());
        let slot = <StateMsg as super::ports::slot::Sealed>::slot(
            super::ports::slot::Generation { epoch: 1, count: 1 },
            msg,
        );
        let f = open_or_create_blackboard(&self.node, &name, slot)?;
        *self.legacy.borrow_mut() = Some(f);
        Ok(())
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
        cleanup_dead_nodes(&self.node)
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

    /// The event port `create` makes (`what` and `port` name it in an
    /// error), or none with events off.
    fn event_port<P, E: Into<SetupCause>>(
        &self,
        what: &str,
        port: &str,
        create: impl FnOnce() -> Result<P, E>,
    ) -> Result<Option<P>, IpcError> {
        if !self.events {
            return Ok(None);
        }
        create()
            .map(Some)
            .map_err(|e| IpcError::setup(format!("{what} {port}"), e))
    }

    fn notifier(
        &self,
        factory: &EventFactory<Svc>,
        what: &str,
    ) -> Result<Option<Notifier<Svc>>, IpcError> {
        self.event_port(what, "notifier", || {
            let builder = factory.notifier_builder();
            builder.default_event_id(EventId::new(EVENT_DATA)).create()
        })
    }

    fn listener(
        &self,
        factory: &EventFactory<Svc>,
        what: &str,
    ) -> Result<Option<Listener<Svc>>, IpcError> {
        self.event_port(what, "listener", || factory.listener_builder().create())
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
                Err(e) => return Err(IpcError::setup(format!("writer on {service}"), e)),
            }
        }
    }

    fn subscriber<M: Message>(
        &self,
        factory: &BlackboardFactory<Svc, Key>,
        events: &EventFactory<Svc>,
    ) -> Result<Subscriber<M>, IpcError> {
        let service = M::service(&self.names);
        let reader: Reader<Svc, Key> = factory
            .reader_builder()
            .create()
            .map_err(|e| IpcError::setup(format!("reader on {service}"), e))?;
        Subscriber::new(reader, self.listener(events, M::KIND)?, self.stop.clone())
    }

    /// Publisher of states (the plant). At most one per run. Also opens
    /// the legacy announcement ([`announce_legacy`](Self::announce_legacy);
    /// a failure there is only warned about).
    pub fn state_publisher(&self) -> Result<StatePublisher, IpcError> {
        let writer = self.writer(&self.state_service, &self.names.state)?;
        if let Err(e) = self.announce_legacy() {
            eprintln!("warning: no legacy announcement for protocol-2 clients: {e}");
        }
        let entry = writer
            .entry(&ENTRY)
            .map_err(|e| IpcError::setup("state entry", e))?;
        let notifier = self.notifier(&self.state_event, "state")?;
        Ok(Publisher::new(entry, writer, notifier))
    }

    /// Subscriber of states (the controller, recorders). A late joiner
    /// takes the value that is already there: the newest state is what a
    /// (re)started controller must answer.
    pub fn state_subscriber(&self) -> Result<StateSubscriber, IpcError> {
        self.subscriber(&self.state_service, &self.state_event)
    }

    /// Publisher of commands (the controller). At most one per experiment.
    /// It claims the first free entry of the command blackboard (see
    /// [`COMMAND_SLOTS`]).
    pub fn command_publisher(&self) -> Result<CommandPublisher, IpcError> {
        let writer = self.writer(&self.command_service, &self.names.command)?;
        let mut claimed = None;
        for key in 0..COMMAND_SLOTS as Key {
            match writer.entry(&key) {
                Ok(e) => {
                    claimed = Some(e);
                    break;
                }
                // held by a dead controller's handle
                Err(EntryHandleMutError::HandleAlreadyExists) => {}
                Err(e) => return Err(IpcError::setup("command entry", e)),
            }
        }
        let entry = claimed.ok_or_else(|| IpcError::SlotsExhausted {
            service: self.names.command.clone(),
            slots: COMMAND_SLOTS,
        })?;
        let notifier = self.notifier(&self.command_event, "command")?;
        Ok(Publisher::new(entry, writer, notifier))
    }

    /// Subscriber of commands (the plant, recorders): reads every entry of
    /// the command blackboard (see [`COMMAND_SLOTS`]). A command that is
    /// already there answers a state of somebody else's past: it is never
    /// taken as new.
    pub fn command_subscriber(&self) -> Result<CommandSubscriber, IpcError> {
        self.subscriber(&self.command_service, &self.command_event)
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
