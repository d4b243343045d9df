//! The live view: the recorder's messages served over the Foxglove
//! WebSocket protocol while the run goes on (`torqueloop run --live`,
//! `record --live`), with the official `foxglove` SDK.
//!
//! ```text
//! recorder thread ── McapLog::put ──▶ Tap (subscribed? copy, try_send;
//!                                        │      full → counted drop)
//!                                        │ bounded queue (LIVE_QUEUE messages)
//!                                        ▼
//!                              viewer thread ── RawChannel::log ──▶ foxglove server
//!                                                (tokio, per-client lossy backlog)
//! ```
//!
//! * Every channel of the log is served under its own topic with its ROS 2
//!   schema and the same CDR bytes, generically: whatever the recorder
//!   writes (channels added to the log later included) is forwarded.
//! * High-rate channels also get a twin under [`DECIMATED_PREFIX`] with at
//!   most [`HUMAN_RATE_HZ`] messages per second of plant time, for plots
//!   and panels people watch; `/tf` is already decimated by the log.
//! * The robot description is written once at the start of the log; a
//!   viewer that subscribes later gets it sent to it alone.
//! * Nothing here can slow the loop or cost a logged record: the loops do
//!   not know about the viewer (it lives in the recorder process), the
//!   recorder never waits for it (a full queue drops the message for the
//!   viewer only and counts it in [`LiveStats::queue_dropped`]), and the
//!   SDK's per-client queues drop a stalled client's oldest messages.
//! * Only what a client subscribes to is copied: the tap asks the SDK
//!   whether a channel (or, on its decimation stride, its twin) has a
//!   subscriber before it copies a message, so a viewer watching the
//!   decimated topics (the shipped live layout) costs the recorder a few
//!   hundred copies per second, not one per message of a 10 kHz log.
//!   Without a connected client nothing is copied.
//!
//! **What the live-view drop count counts.** [`LiveStats::queue_dropped`]
//! (`live-view drops` in the run's summary) is every message the recorder
//! could not hand to the viewer thread because [`LIVE_QUEUE`] was full. It
//! does **not** count what the SDK drops after that: the `foxglove` crate
//! (0.30) queues up to [`CLIENT_BACKLOG`] messages per client and, when a
//! client's queue is full, discards its oldest messages (`send_lossy` in
//! `websocket/connected_client`), reporting that only as a rate-limited
//! `tracing` log line ("outbox for client … full", at most once per 30 s,
//! without a count); `Sink::log` drops the result, and neither
//! [`ServerListener`] nor `WebSocketServerHandle` has a callback or a
//! counter for it. So per-client drops are invisible to us; a client can
//! detect them itself (the message's log time jumps: every full-rate
//! channel has one message per plant tick). A client whose *control* queue
//! (advertisements, status) fills up is disconnected by the SDK: that shows
//! as [`LiveStats::disconnections`]. Messages written while no client is
//! connected are not copied at all ([`LiveStats::no_client`]; not drops).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, SinkId};
use serde::Serialize;

use crate::log::ros::{MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::log::scene::{TOPIC_ROBOT_DESCRIPTION, TOPIC_TF};
use crate::log::writer::{ChannelInfo, Tap};

/// Where `--live` listens without an address.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";
/// Messages between the recorder and the viewer thread (≈ 0.4 s of a
/// 1 kHz run's ~9 messages per tick).
pub const LIVE_QUEUE: usize = 4096;
/// Messages the SDK queues per client before it drops the oldest.
pub const CLIENT_BACKLOG: usize = 4096;
/// Rate of the decimated channels [Hz of plant time].
pub const HUMAN_RATE_HZ: f64 = 60.0;
/// Topic prefix of the decimated twins: `/decimated/joint_states`.
pub const DECIMATED_PREFIX: &str = "/decimated";

/// Channels that are sparse or decimated already: no twin.
fn has_twin(topic: &str) -> bool {
    ![
        TOPIC_TF,
        TOPIC_ROBOT_DESCRIPTION,
        crate::log::ros::TOPIC_EVENTS,
        crate::log::ros::TOPIC_HISTOGRAMS,
        crate::log::markers::TOPIC_SCENE_MARKERS,
        crate::log::tracking::TOPIC_EFFORT_LIMITS,
    ]
    .contains(&topic)
}

/// The decimated twin of `topic`, if it has one.
fn twin_topic(topic: &str) -> Option<String> {
    has_twin(topic).then(|| format!("{DECIMATED_PREFIX}{topic}"))
}

/// Every topic the live view serves for a log with `channels`: each
/// channel's own and its decimated twin.
pub fn served_topics(channels: &[ChannelInfo]) -> Vec<String> {
    channels
        .iter()
        .flat_map(|c| std::iter::once(c.topic.clone()).chain(twin_topic(&c.topic)))
        .collect()
}

/// The live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view address {addr:?}: expected HOST:PORT, e.g. {DEFAULT_LIVE_ADDR}")]
    Address { addr: String },
    #[error("live view: starting the Foxglove WebSocket server on {addr}")]
    Server {
        addr: String,
        #[source]
        source: foxglove::FoxgloveError,
    },
    #[error("live view: channel {topic}")]
    Channel {
        topic: String,
        #[source]
        source: foxglove::FoxgloveError,
    },
    #[error("live view: starting its thread")]
    Thread(#[source] std::io::Error),
    #[error("live view address {addr} cannot be served")]
    Unavailable {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// What the live view did; its drops are the viewer's only, never the
/// log's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LiveStats {
    /// Messages handed to the server (full-rate channels).
    pub forwarded: u64,
    /// Messages of the decimated twins handed to the server.
    pub decimated: u64,
    /// Messages dropped because the viewer thread was behind (the queue
    /// from the recorder was full).
    pub queue_dropped: u64,
    /// Messages not copied because no client was connected.
    pub no_client: u64,
    /// Messages not copied because no connected client subscribed to their
    /// channel (nor, on its decimation stride, to its twin).
    pub unsubscribed: u64,
    /// Clients that connected.
    pub connections: u64,
    /// Clients that went away (closed, or dropped by the SDK because its
    /// control queue was full).
    pub disconnections: u64,
}

#[derive(Debug, Default)]
struct Counters {
    forwarded: AtomicU64,
    decimated: AtomicU64,
    queue_dropped: AtomicU64,
    no_client: AtomicU64,
    unsubscribed: AtomicU64,
    connections: AtomicU64,
    disconnections: AtomicU64,
    clients: AtomicUsize,
}

enum Item {
    /// A message for the channel (`raw`) and/or its decimated twin (`twin`).
    Message {
        channel: u16,
        log_time: u64,
        data: Vec<u8>,
        raw: bool,
        twin: bool,
    },
    /// Send the latched messages to a client that subscribed late.
    Latched { topic: String, sink: Option<SinkId> },
    /// Everything before it is served: stop.
    Stop,
}

/// What the tap knows of a channel: whether its channel and twin have
/// subscribers (the SDK's lock-free `has_sinks`), and the twin's stride.
#[derive(Clone)]
struct TapChannel {
    raw: Arc<RawChannel>,
    /// The twin and the log time of its last message.
    twin: Option<(Arc<RawChannel>, Option<u64>)>,
    /// Always forwarded: the viewer thread keeps its last message for
    /// clients that subscribe later.
    latched: bool,
}

impl TapChannel {
    /// Whether the message at `log_time` is due on the twin (≥ 1/60 s of
    /// log time after the last one, or time went backwards); advances the
    /// stride whether or not anybody subscribes, so a client that
    /// subscribes to the twin gets the same instants as everyone.
    fn twin_due(&mut self, log_time: u64) -> bool {
        let min_gap = (1e9 / HUMAN_RATE_HZ) as u64;
        match &mut self.twin {
            Some((_, last)) if last.is_none_or(|t| log_time >= t + min_gap || log_time < t) => {
                *last = Some(log_time);
                true
            }
            _ => false,
        }
    }
}

/// The recorder's end: copies each message a client subscribes to into the
/// viewer's queue.
struct LiveTap {
    tx: SyncSender<Item>,
    counters: Arc<Counters>,
    channels: BTreeMap<u16, TapChannel>,
}

impl Tap for LiveTap {
    fn message(&mut self, channel: u16, log_time: u64, cdr: &[u8]) {
        let c = &self.counters;
        let Some(ch) = self.channels.get_mut(&channel) else {
            return;
        };
        let due = ch.twin_due(log_time);
        if c.clients.load(Ordering::Relaxed) == 0 {
            c.no_client.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let raw = ch.latched || ch.raw.has_sinks();
        let twin = due && ch.twin.as_ref().is_some_and(|(t, _)| t.has_sinks());
        if !raw && !twin {
            c.unsubscribed.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let item = Item::Message {
            channel,
            log_time,
            data: cdr.to_vec(),
            raw,
            twin,
        };
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                c.queue_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

struct Listener {
    tx: SyncSender<Item>,
    counters: Arc<Counters>,
}

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.topic() == TOPIC_ROBOT_DESCRIPTION {
            let _ = self.tx.try_send(Item::Latched {
                topic: channel.topic().to_string(),
                sink: client.sink_id(),
            });
        }
    }
    fn on_client_connect(&self) {
        self.counters.connections.fetch_add(1, Ordering::Relaxed);
        self.counters.clients.fetch_add(1, Ordering::Relaxed);
    }
    fn on_client_disconnect(&self) {
        self.counters.disconnections.fetch_add(1, Ordering::Relaxed);
        self.counters.clients.fetch_sub(1, Ordering::Relaxed);
    }
}

/// One served channel and its decimated twin.
struct Served {
    raw: Arc<RawChannel>,
    twin: Option<Arc<RawChannel>>,
}

/// A running live view.
pub struct LiveView {
    addr: SocketAddr,
    tx: Option<SyncSender<Item>>,
    counters: Arc<Counters>,
    /// The channels as the tap sees them (cloned into each tap).
    tap_channels: BTreeMap<u16, TapChannel>,
    thread: Option<JoinHandle<()>>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// The SDK's sinks and channels refer to their context weakly: it must
    /// live as long as the server.
    _ctx: Arc<Context>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

/// Nice value of the live view's threads (the viewer thread and the SDK's
/// runtime): below the recorder's thread, which must keep up with the log.
pub const LIVE_NICE: i32 = 10;

/// Give the calling thread (and the threads it creates) [`LIVE_NICE`].
fn lower_priority() {
    // SAFETY: setpriority on the calling thread's id changes only its
    // nice value (Linux: per thread); failure leaves it as it was.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, LIVE_NICE);
    }
}

/// `HOST:PORT` of `--live`.
pub fn parse_addr(s: &str) -> Result<SocketAddr, LiveError> {
    s.parse().map_err(|_| LiveError::Address { addr: s.into() })
}

/// Checks that `addr` can be listened on (binds it and lets it go at
/// once): a port in use is found before anything of a run starts. Port 0
/// (any free port) always can.
pub fn check_available(addr: SocketAddr) -> Result<(), LiveError> {
    std::net::TcpListener::bind(addr)
        .map(drop)
        .map_err(|source| LiveError::Unavailable { addr, source })
}

/// The warning for a live view on `addr` that is not a loopback address,
/// `None` on loopback: the Foxglove WebSocket protocol has no
/// authentication, so everyone who reaches the address sees the whole run
/// (docs/SECURITY.md).
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "WARNING: the live view on {addr} is not a loopback address: anyone who can reach it \
             over the network can connect without a password (the Foxglove WebSocket protocol \
             has no authentication) and sees every channel of the run live: joint states, \
             commands, torques, contact forces, events and the robot description (URDF). \
             Use 127.0.0.1 and an SSH tunnel, or a firewall (docs/SECURITY.md)"
        )
    })
}

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    info: &ChannelInfo,
) -> Result<Arc<RawChannel>, LiveError> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(
            info.schema_name.clone(),
            SCHEMA_ENCODING,
            info.schema.clone().into_bytes(),
        ))
        .build_raw()
        .map_err(|source| LiveError::Channel {
            topic: topic.into(),
            source,
        })
}

impl LiveView {
    /// Serve `channels` (the log's) on `addr`; `latched` are messages
    /// already written (topic, CDR bytes) that every subscriber gets, e.g.
    /// the robot description.
    pub fn start(
        addr: SocketAddr,
        channels: &[ChannelInfo],
        latched: Vec<(String, Vec<u8>)>,
    ) -> Result<Self, LiveError> {
        let ctx = Context::new();
        let mut served = BTreeMap::new();
        let mut tap_channels = BTreeMap::new();
        for info in channels {
            let raw = channel(&ctx, &info.topic, info)?;
            let twin = match twin_topic(&info.topic) {
                Some(topic) => Some(channel(&ctx, &topic, info)?),
                None => None,
            };
            let tap = TapChannel {
                raw: raw.clone(),
                twin: twin.clone().map(|t| (t, None)),
                latched: latched.iter().any(|(t, _)| *t == info.topic),
            };
            tap_channels.insert(info.id, tap);
            served.insert(info.id, Served { raw, twin });
        }
        let by_topic: BTreeMap<String, u16> =
            channels.iter().map(|c| (c.topic.clone(), c.id)).collect();
        let counters = Arc::new(Counters::default());
        let (tx, rx) = sync_channel(LIVE_QUEUE);
        let listener = Arc::new(Listener {
            tx: tx.clone(),
            counters: counters.clone(),
        });
        // The SDK's runtime threads are created by the thread that starts
        // the server and inherit its nice value: started from a thread at
        // LIVE_NICE, they yield the CPU to the recorder's own thread.
        let server = std::thread::scope(|s| {
            s.spawn(|| {
                lower_priority();
                foxglove::WebSocketServer::new()
                    .name(concat!("torqueloop ", env!("CARGO_PKG_VERSION")))
                    .bind(addr.ip().to_string(), addr.port())
                    .context(&ctx)
                    .listener(listener)
                    .message_backlog_size(CLIENT_BACKLOG)
                    .start_blocking()
            })
            .join()
        })
        .map_err(|_| LiveError::Thread(std::io::Error::other("the server's start panicked")))?
        .map_err(|source| LiveError::Server {
            addr: addr.to_string(),
            source,
        })?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let c = counters.clone();
        let thread = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                lower_priority();
                serve(rx, served, by_topic, latched, c)
            })
            .map_err(LiveError::Thread)?;
        Ok(Self {
            addr: bound,
            tx: Some(tx),
            counters,
            tap_channels,
            thread: Some(thread),
            server: Some(server),
            _ctx: ctx,
        })
    }

    /// The address it listens on (the real port when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The hook for [`crate::log::writer::McapLog::set_tap`].
    pub fn tap(&self) -> Box<dyn Tap> {
        let tx = self.tx.clone().expect("running");
        Box::new(LiveTap {
            tx,
            counters: self.counters.clone(),
            channels: self.tap_channels.clone(),
        })
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.counters.clients.load(Ordering::Relaxed)
    }

    pub fn stats(&self) -> LiveStats {
        let c = &self.counters;
        LiveStats {
            forwarded: c.forwarded.load(Ordering::Relaxed),
            decimated: c.decimated.load(Ordering::Relaxed),
            queue_dropped: c.queue_dropped.load(Ordering::Relaxed),
            no_client: c.no_client.load(Ordering::Relaxed),
            unsubscribed: c.unsubscribed.load(Ordering::Relaxed),
            connections: c.connections.load(Ordering::Relaxed),
            disconnections: c.disconnections.load(Ordering::Relaxed),
        }
    }

    /// Serve what is queued, stop the server; the final counts.
    pub fn stop(mut self) -> LiveStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        if let Some(tx) = self.tx.take() {
            // Behind what is queued (waits for room: not a real-time path).
            let _ = tx.send(Item::Stop);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn serve(
    rx: Receiver<Item>,
    served: BTreeMap<u16, Served>,
    by_topic: BTreeMap<String, u16>,
    latched: Vec<(String, Vec<u8>)>,
    counters: Arc<Counters>,
) {
    // Foxglove wants Unix-epoch times: plant time from the first message
    // on, shifted to the wall clock of the moment it was served.
    let mut offset: Option<u64> = None;
    let wall = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    };
    let mut last_latched: BTreeMap<String, Vec<u8>> = latched.into_iter().collect();
    while let Ok(item) = rx.recv() {
        match item {
            Item::Message {
                channel,
                log_time,
                data,
                raw,
                twin,
            } => {
                let Some(s) = served.get(&channel) else {
                    continue;
                };
                let off = *offset.get_or_insert_with(|| wall().saturating_sub(log_time));
                let meta = PartialMetadata {
                    log_time: Some(off + log_time),
                };
                if raw {
                    s.raw.log_with_meta(&data, meta);
                    counters.forwarded.fetch_add(1, Ordering::Relaxed);
                }
                if let (true, Some(t)) = (twin, &s.twin) {
                    t.log_with_meta(&data, meta);
                    counters.decimated.fetch_add(1, Ordering::Relaxed);
                }
                let topic = s.raw.topic();
                if last_latched.contains_key(topic) {
                    last_latched.insert(topic.to_string(), data);
                }
            }
            Item::Stop => break,
            Item::Latched { topic, sink } => {
                if let (Some(data), Some(id)) = (last_latched.get(&topic), by_topic.get(&topic))
                    && let Some(s) = served.get(id)
                {
                    s.raw.log_to_sink(data, sink);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_in_use_is_found_and_named() {
        let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = held.local_addr().unwrap();
        let e = check_available(addr).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("live view address {addr} cannot be served")
        );
        let cause = std::error::Error::source(&e).expect("the bind error");
        assert_eq!(
            cause.downcast_ref::<std::io::Error>().map(|e| e.kind()),
            Some(std::io::ErrorKind::AddrInUse),
            "{cause}"
        );
        drop(held);
        check_available(addr).expect("free again");
        check_available("127.0.0.1:0".parse().unwrap()).expect("any free port");
    }

    #[test]
    fn addresses_are_host_and_port() {
        assert_eq!(
            parse_addr(DEFAULT_LIVE_ADDR).unwrap().to_string(),
            "127.0.0.1:8765"
        );
        let e = parse_addr("localhost").unwrap_err().to_string();
        assert!(e.contains("HOST:PORT"), "{e}");
    }

    #[test]
    fn only_a_non_loopback_live_view_is_warned_about() {
        for quiet in ["127.0.0.1:8765", "[::1]:8765", "127.0.0.2:1"] {
            assert_eq!(
                exposure_warning(&parse_addr(quiet).unwrap()),
                None,
                "{quiet}"
            );
        }
        for open in ["0.0.0.0:8765", "[::]:8765", "192.168.1.5:9000"] {
            let w = exposure_warning(&parse_addr(open).unwrap()).expect(open);
            assert!(
                w.contains("no authentication") && w.contains("SECURITY.md"),
                "{w}"
            );
        }
    }

    #[test]
    fn the_twin_is_due_every_sixtieth_of_a_second_of_log_time() {
        let ctx = Context::new();
        let info = ChannelInfo {
            id: 1,
            topic: "/joint_states".into(),
            schema_name: "std_msgs/msg/String".into(),
            schema: "string data".into(),
        };
        let raw = channel(&ctx, &info.topic, &info).unwrap();
        let twin = channel(&ctx, "/decimated/joint_states", &info).unwrap();
        let mut ch = TapChannel {
            raw: raw.clone(),
            twin: Some((twin, None)),
            latched: false,
        };
        let gap = (1e9 / HUMAN_RATE_HZ) as u64;
        // A 10 kHz log: the first message, then one per ≥ 1/60 s.
        let due: Vec<u64> = (0..10_000u64)
            .map(|k| k * 100_000)
            .filter(|&t| ch.twin_due(t))
            .collect();
        assert_eq!(due[0], 0);
        assert!(due.windows(2).all(|w| w[1] - w[0] >= gap), "{due:?}");
        assert!(
            due.windows(2).all(|w| w[1] - w[0] < gap + 100_000),
            "{due:?}"
        );
        assert_eq!(due.len(), 60, "{due:?}");
        // Time going backwards (a new run's clock) restarts the stride.
        assert!(ch.twin_due(5));
        // Without a client nobody subscribes: nothing has sinks.
        assert!(!raw.has_sinks());
        let mut none = TapChannel {
            raw,
            twin: None,
            latched: false,
        };
        assert!(!none.twin_due(0));
    }

    #[test]
    fn sparse_and_decimated_channels_have_no_twin() {
        assert!(has_twin("/joint_states"));
        assert!(has_twin("/timing/plant"));
        assert!(!has_twin(TOPIC_TF));
        assert!(!has_twin(TOPIC_ROBOT_DESCRIPTION));
        assert!(!has_twin("/events"));
        assert!(!has_twin(crate::log::markers::TOPIC_SCENE_MARKERS));
        assert!(!has_twin(crate::log::tracking::TOPIC_EFFORT_LIMITS));
        assert!(has_twin(crate::log::tracking::TOPIC_TRACKING_ERROR));
        assert_eq!(
            twin_topic("/controller/tracking_error").as_deref(),
            Some("/decimated/controller/tracking_error")
        );
    }
}
