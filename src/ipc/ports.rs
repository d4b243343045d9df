//! The typed ports on the two data services: one [`Publisher`] and one
//! [`Subscriber`] type, generic over the [`Message`] ([`StateMsg`] or
//! [`CommandMsg`]); [`StatePublisher`], [`CommandSubscriber`], ... name
//! the four combinations. The [`Endpoint`](super::Endpoint) creates them.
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
//! ([`Subscriber::last_skipped`]). A late joiner (controller restarted,
//! recorder attached mid-run) sees the newest value at once — no history
//! mechanism is needed. A recorder that is slower than the plant misses
//! values (and can count them) instead of slowing anybody down.
//!
//! The blackboard has exactly one writer: a second plant (or controller) for
//! the same experiment is refused with [`IpcError::WriterExists`] — two
//! clock masters would be a configuration error anyway. The writer of a
//! process that died is removed by dead-node cleanup (every
//! [`Endpoint`](super::Endpoint) does it on creation, and retries once when
//! it finds the writer taken), so a controller started after a killed one
//! attaches; it writes another entry of the command blackboard (see
//! [`COMMAND_SLOTS`]). Dead peers are found by
//! [`PeerMonitor`](super::PeerMonitor), off the real-time path.
//!
//! The event services only wake a peer that blocks in
//! [`WaitStrategy::Event`]; notifying costs no syscall while the peer does
//! not drain its listener (spinning peers).
//!
//! Ports of `ipc::Service` are single-threaded (`!Send`): create the
//! endpoint and its ports in the thread that runs the loop.

use core::cell::Cell;
use core::fmt;

use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};

use super::error::IpcError;
use super::messages::{CommandCheck, CommandMsg, Refusal, StateMsg, command_flags};
use super::names::{COMMAND_SLOTS, EVENT_DATA, Key, ServiceNames, Svc};
use super::termination::StopToken;
use super::waiting::{WaitOutcome, wait_for};
use crate::rt::WaitStrategy;
use crate::rt::clock::now_ns;
use slot::Generation;

/// Publishes [`StateMsg`]s (the plant, clock master).
pub type StatePublisher = Publisher<StateMsg>;
/// Publishes [`CommandMsg`]s (the controller).
pub type CommandPublisher = Publisher<CommandMsg>;
/// Receives [`StateMsg`]s (the controller; also recorders).
pub type StateSubscriber = Subscriber<StateMsg>;
/// Receives [`CommandMsg`]s (the plant; also recorders).
pub type CommandSubscriber = Subscriber<CommandMsg>;

/// The shared-memory layout of the data services: each blackboard value is
/// a message with the [`Generation`] its publisher gave it (docs/PROTOCOL.md).
pub(super) mod slot {
    use iceoryx2::prelude::ZeroCopySend;

    use crate::ipc::messages::{CommandMsg, StateMsg};

    /// Identifies one published value: the writer's `epoch` (its creation
    /// time, `CLOCK_MONOTONIC` ns, so a restarted writer never repeats an
    /// old pair) and its publish `count` (1, 2, 3, ...). `(0, 0)` = nothing
    /// published.
    #[repr(C)]
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
    #[type_name("torqueloop::Generation")]
    pub struct Generation {
        pub epoch: u64,
        pub count: u64,
    }

    impl Generation {
        /// How many values the writer published between `last` (taken
        /// before) and `self`, or `None` if `self` is nothing new. Values of
        /// a new writer (a restarted peer) before `self` were all missed.
        #[inline]
        pub fn missed_since(self, last: Generation) -> Option<u64> {
            if self == last || self.count == 0 {
                None
            } else if self.epoch == last.epoch {
                Some(self.count.saturating_sub(last.count + 1))
            } else {
                Some(self.count - 1)
            }
        }
    }

    #[repr(C)]
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[type_name("torqueloop::StateSlot")]
    pub struct StateSlot {
        pub(in crate::ipc) generation: Generation,
        pub(in crate::ipc) msg: StateMsg,
    }

    #[repr(C)]
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[type_name("torqueloop::CommandSlot")]
    pub struct CommandSlot {
        pub(in crate::ipc) generation: Generation,
        pub(in crate::ipc) msg: CommandMsg,
    }

    /// How a [`Message`](super::Message) sits in its blackboard (not
    /// implementable outside this module).
    pub trait Sealed: Copy + Sized {
        /// The blackboard value: the message and its generation.
        type Slot: ZeroCopySend + Copy + core::fmt::Debug + 'static;
        fn slot(generation: Generation, msg: Self) -> Self::Slot;
        fn generation(slot: &Self::Slot) -> Generation;
        fn msg(slot: &Self::Slot) -> Self;
        /// The value a blackboard entry is created with.
        fn empty_slot() -> Self::Slot;
        /// Set the publish time.
        fn stamp(&mut self, t_ns: u64);
    }

    macro_rules! sealed {
        ($msg:ty, $slot:ident, $stamp:ident) => {
            impl Sealed for $msg {
                type Slot = $slot;
                #[inline]
                fn slot(generation: Generation, msg: Self) -> $slot {
                    $slot { generation, msg }
                }
                #[inline]
                fn generation(slot: &$slot) -> Generation {
                    slot.generation
                }
                #[inline]
                fn msg(slot: &$slot) -> Self {
                    slot.msg
                }
                fn empty_slot() -> $slot {
                    Self::slot(Generation::default(), <$msg>::zeroed())
                }
                #[inline]
                fn stamp(&mut self, t_ns: u64) {
                    self.$stamp = t_ns;
                }
            }
        };
    }
    sealed!(StateMsg, StateSlot, t_pub_ns);
    sealed!(CommandMsg, CommandSlot, t_sent_ns);
}

/// A message with its own data service: [`StateMsg`] (written by the
/// plant) or [`CommandMsg`] (written by the controller).
pub trait Message: slot::Sealed + fmt::Debug + 'static {
    /// `"state"` or `"command"` (in error messages).
    const KIND: &'static str;
    /// Entries of its blackboard (keys `0 .. ENTRIES`): 1 for states,
    /// [`COMMAND_SLOTS`] for commands.
    const ENTRIES: usize;
    /// Whether a subscriber created after the last publish takes the value
    /// already there as new: yes for states (the newest state is what a
    /// (re)started controller must answer), no for commands (a command that
    /// is already there answers a state of somebody else's past).
    const LATE_JOINER_TAKES_CURRENT: bool;
    /// Its blackboard among the experiment's services.
    fn service(names: &ServiceNames) -> &str;
}

impl Message for StateMsg {
    const KIND: &'static str = "state";
    const ENTRIES: usize = 1;
    const LATE_JOINER_TAKES_CURRENT: bool = true;
    fn service(names: &ServiceNames) -> &str {
        &names.state
    }
}

impl Message for CommandMsg {
    const KIND: &'static str = "command";
    const ENTRIES: usize = COMMAND_SLOTS;
    const LATE_JOINER_TAKES_CURRENT: bool = false;
    fn service(names: &ServiceNames) -> &str {
        &names.command
    }
}

/// Publishes messages of type `M` ([`StatePublisher`]: the plant, clock
/// master; [`CommandPublisher`]: the controller).
///
/// `publish` copies the message into the blackboard slot in shared memory
/// (lock-free, single writer) with the next generation number, then
/// notifies the peer's listener (if events are on). Real-time safe: no
/// allocation, no lock; the only syscall is the event notification, and
/// only while the peer blocks in `Event` mode.
pub struct Publisher<M: Message> {
    entry: EntryHandleMut<Svc, Key, M::Slot>,
    _writer: Writer<Svc, Key>,
    epoch: u64,
    count: Cell<u64>,
    notifier: Option<Notifier<Svc>>,
    notify_failures: Cell<u64>,
}

impl<M: Message> fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Publisher")
            .field("kind", &M::KIND)
            .field("published", &self.count.get())
            .field("events", &self.notifier.is_some())
            .field("notify_failures", &self.notify_failures.get())
            .finish()
    }
}

impl<M: Message> Publisher<M> {
    /// A publisher writing `entry` of `writer`'s blackboard, its epoch now.
    pub(super) fn new(
        entry: EntryHandleMut<Svc, Key, M::Slot>,
        writer: Writer<Svc, Key>,
        notifier: Option<Notifier<Svc>>,
    ) -> Self {
        Self {
            entry,
            _writer: writer,
            epoch: now_ns(),
            count: Cell::new(0),
            notifier,
            notify_failures: Cell::new(0),
        }
    }

    #[inline]
    fn write(&self, msg: M) {
        let count = self.count.get() + 1;
        self.count.set(count);
        let generation = Generation {
            epoch: self.epoch,
            count,
        };
        self.entry.update_with_copy(M::slot(generation, msg));
        if let Some(n) = &self.notifier
            && n.notify_with_custom_event_id(EventId::new(EVENT_DATA))
                .is_err()
        {
            bump(&self.notify_failures, 1);
        }
    }

    /// Publish `msg` verbatim. Never fails at present (the `Result` keeps
    /// the signature stable across transports).
    #[inline]
    pub fn publish(&self, msg: &M) -> Result<(), IpcError> {
        self.write(*msg);
        Ok(())
    }

    /// Publish `msg` with its publish time ([`StateMsg::t_pub_ns`],
    /// [`CommandMsg::t_sent_ns`]) set to `now_ns()` at the moment of
    /// publishing; returns that timestamp.
    #[inline]
    pub fn publish_now(&self, msg: &M) -> Result<u64, IpcError> {
        let mut m = *msg;
        let t = now_ns();
        m.stamp(t);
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

/// Counters of a subscriber (plain `Cell`s: the ports are single-threaded).
#[derive(Debug, Default)]
struct SubscriberStats {
    received: Cell<u64>,
    last_skipped: Cell<u64>,
    skipped: Cell<u64>,
    ignored: Cell<u64>,
    peer_gone: Cell<u64>,
    /// A command with [`command_flags::STOP`] was seen.
    stop: Cell<bool>,
    /// Commands refused ([`CommandCheck::Refused`]), and the last refusal.
    refused: Cell<u64>,
    last_refusal: Cell<Option<Refusal>>,
}

#[inline]
fn bump(c: &Cell<u64>, n: u64) {
    c.set(c.get() + n);
}

/// Receives messages of type `M` ([`StateSubscriber`]: the controller;
/// [`CommandSubscriber`]: the plant; both also recorders).
///
/// It reads the blackboard entry the current writer writes first and looks
/// at the other entries only when that one has nothing new (a controller
/// that replaced a dead one writes another entry of the command blackboard,
/// see [`COMMAND_SLOTS`]; the state blackboard has one entry): one lock-free
/// copy out of shared memory per call in the normal case.
pub struct Subscriber<M: Message> {
    entries: Vec<Entry<M>>,
    /// The entry that yielded the last new message.
    active: Cell<usize>,
    _reader: Reader<Svc, Key>,
    listener: Option<Listener<Svc>>,
    stop: StopToken,
    stats: SubscriberStats,
}

/// One blackboard entry a [`Subscriber`] reads.
struct Entry<M: Message> {
    handle: EntryHandle<Svc, Key, M::Slot>,
    /// Generation last taken (or the baseline).
    last: Cell<Generation>,
}

impl<M: Message> fmt::Debug for Subscriber<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("kind", &M::KIND)
            .field("events", &self.listener.is_some())
            .field("active", &self.active.get())
            .field("stats", &self.stats)
            .finish()
    }
}

impl<M: Message> Subscriber<M> {
    /// A subscriber reading every entry of `reader`'s blackboard; what is
    /// there now counts as taken unless [`Message::LATE_JOINER_TAKES_CURRENT`].
    pub(super) fn new(
        reader: Reader<Svc, Key>,
        listener: Option<Listener<Svc>>,
        stop: StopToken,
    ) -> Result<Self, IpcError> {
        let mut entries = Vec::with_capacity(M::ENTRIES);
        for key in 0..M::ENTRIES as Key {
            let handle = reader
                .entry::<M::Slot>(&key)
                .map_err(|e| IpcError::setup(format!("{} entry", M::KIND), e))?;
            let mut current = M::generation(&handle.get());
            if M::LATE_JOINER_TAKES_CURRENT {
                current.count = current.count.saturating_sub(1);
            }
            entries.push(Entry {
                handle,
                last: Cell::new(current),
            });
        }
        Ok(Self {
            entries,
            active: Cell::new(0),
            _reader: reader,
            listener,
            stop,
            stats: SubscriberStats::default(),
        })
    }

    /// The value of entry `i` if it is new (and account for what was
    /// missed in between).
    #[inline]
    fn new_in(&self, i: usize) -> Option<M> {
        let e = &self.entries[i];
        let slot = *e.handle.get();
        let g = M::generation(&slot);
        let skipped = g.missed_since(e.last.get())?;
        e.last.set(g);
        self.stats.last_skipped.set(skipped);
        bump(&self.stats.skipped, skipped);
        Some(M::msg(&slot))
    }

    /// Calls `f` with each new value, the active entry first, until it
    /// returns `Some`. Real-time safe.
    #[inline]
    fn scan<T>(&self, mut f: impl FnMut(M) -> Option<T>) -> Option<T> {
        let a = self.active.get();
        if let Some(m) = self.new_in(a)
            && let Some(t) = f(m)
        {
            return Some(t);
        }
        if M::ENTRIES == 1 {
            return None;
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

    /// The newest message not returned before, if any. Values the
    /// publisher wrote in between are lost and counted (see
    /// [`last_skipped`](Self::last_skipped)). Real-time safe: a lock-free
    /// copy out of shared memory.
    #[inline]
    pub fn try_latest(&self) -> Option<M> {
        let m = self.scan(Some);
        if m.is_some() {
            bump(&self.stats.received, 1);
        }
        m
    }

    /// The current value of the most recent writer whether new or not
    /// (`None` before the first publish); does not count as received. For
    /// free-running use: "apply the last command".
    #[inline]
    pub fn peek(&self) -> Option<M> {
        self.entries
            .iter()
            .map(|e| *e.handle.get())
            .filter(|s| M::generation(s).count != 0)
            .max_by_key(|s| {
                let g = M::generation(s);
                (g.epoch, g.count)
            })
            .map(|s| M::msg(&s))
    }

    /// Wait for a new message with `strategy`.
    ///
    /// `expected_ns` is when the message is expected (the plant's next
    /// deadline; only `Hybrid` uses it), `deadline_ns` the absolute time
    /// after which [`WaitOutcome::Timeout`] is returned. Real-time safe.
    #[inline]
    pub fn wait(
        &self,
        strategy: WaitStrategy,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> WaitOutcome<M> {
        self.wait_until(strategy, expected_ns, deadline_ns, || self.try_latest())
    }

    /// [`wait`](Self::wait) with a relative timeout; the message is
    /// expected now (so `Hybrid` spins at once).
    #[inline]
    pub fn wait_timeout(&self, strategy: WaitStrategy, timeout_ns: u64) -> WaitOutcome<M> {
        let now = now_ns();
        self.wait(strategy, now, now.saturating_add(timeout_ns))
    }

    #[inline]
    fn wait_until(
        &self,
        strategy: WaitStrategy,
        expected_ns: u64,
        deadline_ns: u64,
        poll: impl FnMut() -> Option<M>,
    ) -> WaitOutcome<M> {
        wait_for(
            strategy,
            expected_ns,
            deadline_ns,
            self.listener.as_ref(),
            &self.stop,
            &self.stats.peer_gone,
            poll,
        )
    }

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

    /// The blackboard entry the last new message came from.
    pub fn active_entry(&self) -> usize {
        self.active.get()
    }
}

impl Subscriber<CommandMsg> {
    /// The newest command if it is new and answers state `seq` of a plant
    /// with `plant_dof` joints ([`CommandCheck`]). A new command that fails
    /// the handshake is inert: it is consumed and counted by
    /// [`refused`](Self::refused), and none of its fields is obeyed — not
    /// even [`command_flags::STOP`]. A new command answering any other state
    /// is stale: it is consumed and counted by [`ignored`](Self::ignored).
    /// Real-time safe.
    #[inline]
    pub fn try_receive_answer(&self, seq: u64, plant_dof: u32) -> Option<CommandMsg> {
        self.scan(|m| match CommandCheck::of(&m, seq, plant_dof) {
            CommandCheck::Refused(r) => {
                bump(&self.stats.refused, 1);
                self.stats.last_refusal.set(Some(r));
                None
            }
            _ if m.flags & command_flags::STOP != 0 => {
                self.stats.stop.set(true);
                None
            }
            CommandCheck::Fresh => {
                bump(&self.stats.received, 1);
                Some(m)
            }
            CommandCheck::Stale => {
                bump(&self.stats.ignored, 1);
                None
            }
        })
    }

    /// New commands refused by
    /// [`try_receive_answer`](Self::try_receive_answer) (another protocol
    /// version or DOF).
    pub fn refused(&self) -> u64 {
        self.stats.refused.get()
    }

    /// The last refusal, if any.
    pub fn last_refusal(&self) -> Option<Refusal> {
        self.stats.last_refusal.get()
    }

    /// A controller asked to end the run (a command with
    /// [`command_flags::STOP`] arrived through
    /// [`try_receive_answer`](Self::try_receive_answer)). Real-time safe.
    #[inline]
    pub fn stop_requested(&self) -> bool {
        self.stats.stop.get()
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
        plant_dof: u32,
        strategy: WaitStrategy,
        expected_ns: u64,
        deadline_ns: u64,
    ) -> WaitOutcome<CommandMsg> {
        self.wait_until(strategy, expected_ns, deadline_ns, || {
            self.try_receive_answer(seq, plant_dof)
        })
    }

    /// [`wait_for_answer`](Self::wait_for_answer) with a relative timeout,
    /// the answer expected now.
    #[inline]
    pub fn wait_for_answer_timeout(
        &self,
        seq: u64,
        plant_dof: u32,
        strategy: WaitStrategy,
        timeout_ns: u64,
    ) -> WaitOutcome<CommandMsg> {
        let now = now_ns();
        self.wait_for_answer(
            seq,
            plant_dof,
            strategy,
            now,
            now.saturating_add(timeout_ns),
        )
    }
}
