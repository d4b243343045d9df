//! The mechanics behind [`WaitStrategy`]: one generic waiting loop used by
//! both directions (controller waiting for a state, plant waiting for the
//! answer to its state).
//!
//! Nothing here allocates, locks or makes a syscall other than the clock,
//! the absolute sleep (`Hybrid`) and the iceoryx2 event wait (`Event`).

use core::cell::Cell;
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::EventActivation;

use super::names::{EVENT_PEER_DEAD, EVENT_PEER_LEFT, Svc};
use super::termination::StopToken;
use crate::rt::WaitStrategy;
use crate::rt::clock::{Sleep, now_ns, sleep_until_ns_interruptible};

/// A blocked event wait wakes at least this often to look at the stop token
/// and the process-wide termination flag (a signal delivered to another
/// thread does not interrupt this one's wait).
pub const EVENT_WAIT_SLICE_NS: u64 = 10_000_000;

/// The shortest event wait: iceoryx2's `timed_wait` turns anything shorter
/// into an unbounded wait (its socket timeout has microsecond resolution,
/// and 0 means "none").
pub const MIN_EVENT_WAIT_NS: u64 = 1_000;

/// Result of a wait.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WaitOutcome<T> {
    /// The awaited message (a copy out of shared memory).
    Received(T),
    /// The deadline passed without a matching message.
    Timeout,
    /// SIGINT/SIGTERM arrived, or the endpoint's [`StopToken`] was set.
    Terminated,
}

impl<T> WaitOutcome<T> {
    /// The message, if one was received.
    pub fn received(self) -> Option<T> {
        match self {
            WaitOutcome::Received(m) => Some(m),
            _ => None,
        }
    }

    /// True for [`WaitOutcome::Timeout`].
    pub fn is_timeout(&self) -> bool {
        matches!(self, WaitOutcome::Timeout)
    }

    /// True for [`WaitOutcome::Terminated`].
    pub fn is_terminated(&self) -> bool {
        matches!(self, WaitOutcome::Terminated)
    }
}

/// Wait for `poll()` to produce a message.
///
/// * `expected_ns`: when the message is expected (used by `Hybrid` only);
/// * `deadline_ns`: absolute `CLOCK_MONOTONIC` time after which the wait
///   returns [`WaitOutcome::Timeout`].
///
/// A message that is already there is returned at once with every strategy,
/// even after a stop request (the caller checks for termination each tick).
#[inline]
pub(crate) fn wait_for<T>(
    strategy: WaitStrategy,
    expected_ns: u64,
    deadline_ns: u64,
    listener: Option<&Listener<Svc>>,
    stop: &StopToken,
    peer_gone: &Cell<u64>,
    mut poll: impl FnMut() -> Option<T>,
) -> WaitOutcome<T> {
    if let Some(m) = poll() {
        return WaitOutcome::Received(m);
    }
    match strategy {
        WaitStrategy::Event => match listener {
            Some(listener) => loop {
                if stop.should_stop() {
                    return last_poll(&mut poll);
                }
                let now = now_ns();
                if now >= deadline_ns {
                    return WaitOutcome::Timeout;
                }
                // At least 1 µs: iceoryx2 0.10 waits with SO_RCVTIMEO, in
                // which a timeout below 1 µs becomes 0, i.e. *no* timeout —
                // a wait woken early (a peer's "left" event) with less than
                // 1 µs to go blocked forever (seen in tests/external_client.rs).
                let slice = (deadline_ns - now).clamp(MIN_EVENT_WAIT_NS, EVENT_WAIT_SLICE_NS);
                // Errors (EINTR from a signal, a transient socket error) just
                // end this slice; the loop re-checks stop and deadline.
                let _ = listener.timed_wait(
                    |ev: EventActivation| {
                        let id = ev.id.as_value();
                        if id == EVENT_PEER_DEAD || id == EVENT_PEER_LEFT {
                            peer_gone.set(peer_gone.get() + ev.count);
                        }
                    },
                    Duration::from_nanos(slice),
                );
                if let Some(m) = poll() {
                    return WaitOutcome::Received(m);
                }
            },
            // Endpoint built without events: degrade to busy polling.
            None => spin(deadline_ns, stop, poll),
        },
        WaitStrategy::Spin => spin(deadline_ns, stop, poll),
        WaitStrategy::Hybrid { margin_ns } => {
            let wake = expected_ns.saturating_sub(margin_ns).min(deadline_ns);
            loop {
                if stop.should_stop() {
                    return last_poll(&mut poll);
                }
                if now_ns() >= wake || sleep_until_ns_interruptible(wake) == Sleep::Completed {
                    break;
                }
            }
            spin(deadline_ns, stop, poll)
        }
    }
}

/// On a stop request: a message that arrived meanwhile still wins (a final
/// state published just before its plant left must not read as "the plant
/// left without its final state").
#[inline]
fn last_poll<T>(poll: &mut impl FnMut() -> Option<T>) -> WaitOutcome<T> {
    poll().map_or(WaitOutcome::Terminated, WaitOutcome::Received)
}

#[inline]
fn spin<T>(
    deadline_ns: u64,
    stop: &StopToken,
    mut poll: impl FnMut() -> Option<T>,
) -> WaitOutcome<T> {
    loop {
        if let Some(m) = poll() {
            return WaitOutcome::Received(m);
        }
        if stop.should_stop() {
            return WaitOutcome::Terminated;
        }
        if now_ns() >= deadline_ns {
            return WaitOutcome::Timeout;
        }
        core::hint::spin_loop();
    }
}
