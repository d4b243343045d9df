//! [`PeerMonitor`]: dead-node detection of the peer process, on a helper
//! thread off the real-time path (`watch_peer`), with the `/proc` check
//! that sees a dying process early (`process_running`).

use core::time::Duration;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::mpsc;
use std::time::Instant;

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeState, NodeView as _, node_name::NodeName};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;

use super::endpoint::{node_without_cleanup, open_data_service};
use super::error::IpcError;
use super::messages::{CommandMsg, Peer, StateMsg};
use super::names::{Key, ServiceNames, Svc};
use super::termination::StopToken;
use crate::rt::clock::now_ns;

/// A [`PeerMonitor`] asks iceoryx2 about the peer's node this often even
/// when its process looks alive.
pub const MONITOR_FULL_CHECK_EVERY: Duration = Duration::from_millis(100);

/// What the monitor thread tells the loop (one relaxed atomic each).
#[derive(Debug, Default)]
struct MonitorShared {
    quit: AtomicBool,
    deaths: AtomicU64,
    departures: AtomicU64,
    writers: AtomicU64,
    polls: AtomicU64,
    last_death_ns: AtomicU64,
}

/// Dead-node detection of the peer, off the real-time path.
///
/// A helper thread (`SCHED_OTHER`, unpinned: spawn it *before* applying the
/// real-time settings) with its own iceoryx2 node polls, every `interval`,
/// the nodes registered on the peer's data service (`watch_peer`). When
/// the node holding the service's writer is dead (its process is gone —
/// iceoryx2 sees the node's monitoring lock released), it counts a death,
/// requests the optional [`StopToken`] and removes the dead node's
/// resources, so that a restarted peer can create its writer again. A
/// writer that disappears without dying (the peer exited) counts as a
/// departure.
///
/// The loop reads the counters with one relaxed atomic load each: no
/// allocation, no lock, no syscall. Listing nodes and cleaning them up is
/// neither (it reads files and allocates), which is why it lives here.
pub struct PeerMonitor {
    shared: Arc<MonitorShared>,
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
    /// Start watching `peer` on the services `names` (one run of an
    /// experiment). `on_loss` is stopped when the
    /// peer dies or leaves (the controller uses it to end its wait at once).
    /// Returns after the first poll, so a caller's baseline of
    /// [`deaths`](Self::deaths) already includes writers that were dead
    /// before it started. Not real-time safe.
    pub fn spawn(
        names: &ServiceNames,
        peer: Peer,
        interval: Duration,
        on_loss: Option<StopToken>,
    ) -> Result<Self, IpcError> {
        let names = names.clone();
        let shared = Arc::new(MonitorShared::default());
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), IpcError>>();
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name(format!("{}-monitor", peer.name()))
            .spawn(move || watch_peer(&names, peer, interval, on_loss, &sh, ready_tx))
            .map_err(|e| IpcError::setup("spawning the monitor thread", e))?;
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
                Err(IpcError::setup("monitor thread start", e))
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
        self.shared.deaths.load(Relaxed)
    }

    /// Times the peer's writer went away without a death (it exited).
    /// Real-time safe.
    #[inline]
    pub fn departures(&self) -> u64 {
        self.shared.departures.load(Relaxed)
    }

    /// Writers on the peer's service at the last poll. Real-time safe.
    #[inline]
    pub fn writers(&self) -> u64 {
        self.shared.writers.load(Relaxed)
    }

    /// Polls done so far.
    pub fn polls(&self) -> u64 {
        self.shared.polls.load(Relaxed)
    }

    /// `CLOCK_MONOTONIC` ns of the last death seen (0 = none).
    pub fn last_death_ns(&self) -> u64 {
        self.shared.last_death_ns.load(Relaxed)
    }
}

impl Drop for PeerMonitor {
    fn drop(&mut self) {
        self.shared.quit.store(true, Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The body of the monitor thread: attach to `peer`'s data service of the
/// experiment `names`, send the setup result on `ready` after the first
/// poll, then poll every `interval` until `shared.quit`.
fn watch_peer(
    names: &ServiceNames,
    peer: Peer,
    interval: Duration,
    on_loss: Option<StopToken>,
    shared: &MonitorShared,
    ready: mpsc::Sender<Result<(), IpcError>>,
) {
    let setup = || -> Result<_, IpcError> {
        let node_name = NodeName::new(&format!("{}-monitor", peer.name()))
            .map_err(|e| IpcError::setup("monitor node name", e))?;
        let node = node_without_cleanup(&node_name, "monitor node creation")?;
        let factory = match peer {
            Peer::Plant => open_data_service::<StateMsg>(&node, names)?,
            Peer::Controller => open_data_service::<CommandMsg>(&node, names)?,
        };
        Ok((node, factory))
    };
    // The node stays alive (and registered) while the thread runs.
    let (_node, factory) = match setup() {
        Ok(v) => v,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let mut watch = Watch {
        factory,
        shared,
        on_loss,
        writer_nodes: Vec::with_capacity(4),
        prev_nodes: Vec::with_capacity(4),
        counted: None,
        last_full: None,
    };
    let mut ready = Some(ready);
    while !shared.quit.load(Relaxed) {
        watch.poll();
        if let Some(tx) = ready.take() {
            let _ = tx.send(Ok(()));
        }
        std::thread::sleep(interval);
    }
}

/// What the monitor thread knows between polls.
struct Watch<'a> {
    factory: BlackboardFactory<Svc, Key>,
    shared: &'a MonitorShared,
    on_loss: Option<StopToken>,
    /// Nodes holding a writer at this poll and the last one.
    writer_nodes: Vec<UniqueNodeId>,
    prev_nodes: Vec<UniqueNodeId>,
    /// The writer node whose death was counted last.
    counted: Option<UniqueNodeId>,
    /// When iceoryx2's dead-node detection last ran.
    last_full: Option<Instant>,
}

impl Watch<'_> {
    /// One look at the peer's writer: count a death or a departure.
    fn poll(&mut self) {
        self.writer_nodes.clear();
        self.factory.dynamic_config().list_writers(|w| {
            self.writer_nodes.push(w.node_id);
            CallbackProgression::Continue
        });
        // Cheap and early: the writer's process is exiting (the kernel
        // tears down a large mlock'ed process for tens of ms before its
        // iceoryx2 node looks dead), a zombie or gone — with its writer
        // still registered, so it did not exit cleanly.
        let exiting = self.writer_nodes.iter().copied().find(|id| {
            id.pid::<Svc>()
                .is_ok_and(|p| !process_running(p.value() as libc::pid_t))
        });
        if let Some(id) = exiting {
            self.death(id);
        }
        // iceoryx2's dead-node detection: confirms, and its cleanup frees
        // the writer for a restarted peer (and tells the listeners,
        // EVENT_PEER_DEAD). At once for an exiting process, else at a low
        // rate as a backstop.
        let full_due = self
            .last_full
            .is_none_or(|t| t.elapsed() >= MONITOR_FULL_CHECK_EVERY);
        if exiting.is_some() || full_due {
            self.last_full = Some(Instant::now());
            if let Some(id) = self.dead_writer() {
                self.death(id);
                let _ = self.factory.try_cleanup_dead_nodes();
            }
        }
        let writers = self.factory.dynamic_config().number_of_writers() as u64;
        if writers == 0
            && !self.prev_nodes.is_empty()
            && !self.counted.is_some_and(|c| self.prev_nodes.contains(&c))
        {
            self.shared.departures.fetch_add(1, Relaxed);
            self.lost();
        }
        self.prev_nodes.clear();
        self.prev_nodes.extend(self.writer_nodes.iter().copied());
        self.shared.writers.store(writers, Relaxed);
        self.shared.polls.fetch_add(1, Relaxed);
    }

    /// A writer node iceoryx2 finds dead.
    fn dead_writer(&self) -> Option<UniqueNodeId> {
        let mut dead = None;
        let _ = self.factory.nodes(|state| {
            if let NodeState::Dead(view) = &state
                && self.writer_nodes.contains(view.id())
            {
                dead = Some(*view.id());
            }
            CallbackProgression::Continue
        });
        dead
    }

    /// The writer node `id` died: count it once.
    fn death(&mut self, id: UniqueNodeId) {
        if self.counted != Some(id) {
            self.counted = Some(id);
            self.shared.last_death_ns.store(now_ns(), Relaxed);
            self.shared.deaths.fetch_add(1, Relaxed);
            self.lost();
        }
    }

    fn lost(&self) {
        if let Some(t) = &self.on_loss {
            t.request_stop();
        }
    }
}

/// The process `pid` exists and is neither exiting nor a zombie
/// (`/proc/<pid>/stat`: state not `Z`/`X`, flags without `PF_EXITING`).
fn process_running(pid: libc::pid_t) -> bool {
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    if r != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
        return false;
    }
    match std::fs::read(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat_says_running(&stat),
        Err(_) => r == 0,
    }
}

/// `/proc/<pid>/stat` (`pid (comm) S ppid pgrp session tty_nr tpgid flags
/// ...`) describes a process that is neither exiting (`PF_EXITING`) nor a
/// zombie or dead (`Z`, `X`). Unparsable text counts as running.
fn stat_says_running(stat: &[u8]) -> bool {
    const PF_EXITING: u64 = 0x4;
    // The fields after the last ')' (`comm` may contain anything).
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_lines_of_running_exiting_and_zombie_processes() {
        // Real layouts: `comm` with a space and a ')' in it.
        let running = b"4242 (tl (x) y) S 1 4242 4242 0 -1 4194560 170 0 0 0";
        assert!(stat_says_running(running));
        let exiting = b"4242 (torqueloop) R 1 4242 4242 0 -1 4194564 170 0 0 0";
        assert!(!stat_says_running(exiting));
        let zombie = b"4242 (torqueloop) Z 1 4242 4242 0 -1 4194560 170 0 0 0";
        assert!(!stat_says_running(zombie));
        assert!(stat_says_running(b"garbage"));
    }

    #[test]
    fn a_killed_child_stops_running_before_it_is_reaped() {
        assert!(process_running(std::process::id() as libc::pid_t));
        let mut child = std::process::Command::new("sleep")
            .arg("10")
            .spawn()
            .unwrap();
        let pid = child.id() as libc::pid_t;
        assert!(process_running(pid));
        child.kill().unwrap();
        // Not reaped yet: exiting, then a zombie.
        let t0 = Instant::now();
        while process_running(pid) && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(!process_running(pid));
        child.wait().unwrap();
        assert!(!process_running(pid));
    }
}
