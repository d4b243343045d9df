//! Noticing SIGINT/SIGTERM from a loop that never blocks.
//!
//! iceoryx2 installs its own handler for SIGINT/SIGTERM (and the other
//! non-fatal signals) the first time its `SignalHandler` singleton is used —
//! when a service's shared memory is created, or by `Node::wait`. From then
//! on those signals no longer kill the process; they only record "last
//! signal" in a variable that `Node::wait` / `WaitSet` read *and reset*
//! behind a mutex. That is neither visible to a spinning loop nor allowed per
//! tick (lock).
//!
//! So [`install_termination_handler`] puts a tiny handler in front of it:
//! it sets a process-wide `AtomicBool` and then calls the previous handler
//! (iceoryx2's), so `Node::wait` keeps working. [`termination_requested`] is
//! one relaxed atomic load: no allocation, no lock, no syscall. The handler is
//! installed without `SA_RESTART`, so a thread blocked in a sleep or an
//! event wait returns with EINTR and sees the flag at once.
//!
//! A *second* SIGINT/SIGTERM restores the default action and re-raises the
//! signal, so a loop that hangs can still be killed with a second Ctrl-C.
//! A supervisor (`torqueloop run`) registers its children with
//! [`kill_on_second_signal`]: the second signal SIGKILLs them first, so a
//! second Ctrl-C ends a hung run with everything in it.
//!
//! A supervisor may start a process with SIGINT/SIGTERM blocked (`torqueloop
//! run` does), so that a stop request that comes while the process starts
//! waits for the handler instead of killing it: once installed,
//! [`install_termination_handler`] unblocks both in the calling thread (the
//! main thread in every torqueloop process), and a pending one is handled.
//!
//! [`crate::ipc::Endpoint`] calls `Node::wait(0)` (which makes iceoryx2
//! install its handlers) and then [`install_termination_handler`], in that
//! order; a program that does not use an `Endpoint` can call it directly
//! (re-calling it later is cheap and re-asserts the handler if something
//! replaced it).

use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};

static TERMINATION: AtomicBool = AtomicBool::new(false);
static SIGNALS_RECEIVED: AtomicUsize = AtomicUsize::new(0);

/// How many processes [`kill_on_second_signal`] holds.
pub const KILL_ON_SECOND_SIGNAL_SLOTS: usize = 4;

/// PIDs SIGKILLed by the second SIGINT/SIGTERM (0: a free slot).
static KILL_ON_SECOND: [AtomicI32; KILL_ON_SECOND_SIGNAL_SLOTS] =
    [const { AtomicI32::new(0) }; KILL_ON_SECOND_SIGNAL_SLOTS];

/// The previous disposition of one signal, for chaining.
struct Previous {
    handler: AtomicUsize,
    siginfo: AtomicBool,
}

static PREV_INT: Previous = Previous {
    handler: AtomicUsize::new(0),
    siginfo: AtomicBool::new(false),
};
static PREV_TERM: Previous = Previous {
    handler: AtomicUsize::new(0),
    siginfo: AtomicBool::new(false),
};
static INSTALL_LOCK: Mutex<()> = Mutex::new(());

/// True once SIGINT or SIGTERM was received (or [`request_termination`] was
/// called). Sticky: it is never reset.
///
/// Real-time safe: a single relaxed atomic load.
#[inline]
pub fn termination_requested() -> bool {
    TERMINATION.load(Ordering::Relaxed)
}

/// Ask every loop of this process to terminate, as if SIGTERM was received.
pub fn request_termination() {
    TERMINATION.store(true, Ordering::SeqCst);
}

extern "C" fn on_termination_signal(
    sig: libc::c_int,
    info: *mut libc::siginfo_t,
    ctx: *mut libc::c_void,
) {
    // Only async-signal-safe operations in here: atomics, sigaction, raise.
    TERMINATION.store(true, Ordering::SeqCst);
    let prev = match sig {
        libc::SIGINT => &PREV_INT,
        libc::SIGTERM => &PREV_TERM,
        _ => return,
    };
    if SIGNALS_RECEIVED.fetch_add(1, Ordering::SeqCst) >= 1 {
        // Second request: the loop did not exit; kill the registered
        // children, then fall back to the default action (terminate the
        // process).
        for slot in &KILL_ON_SECOND {
            let pid = slot.load(Ordering::SeqCst);
            if pid > 0 {
                // SAFETY: kill(2) is async-signal-safe.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
        // SAFETY: sigaction/raise are async-signal-safe; `dfl` is valid.
        unsafe {
            let mut dfl: libc::sigaction = core::mem::zeroed();
            dfl.sa_sigaction = libc::SIG_DFL;
            libc::sigemptyset(&mut dfl.sa_mask);
            libc::sigaction(sig, &dfl, core::ptr::null_mut());
            libc::raise(sig);
        }
        return;
    }
    let handler = prev.handler.load(Ordering::SeqCst);
    if handler == libc::SIG_DFL || handler == libc::SIG_IGN || handler == libc::SIG_ERR {
        return;
    }
    // SAFETY: `handler` was read from sigaction() for this signal and is a
    // real handler function of the matching kind (SA_SIGINFO or not).
    unsafe {
        if prev.siginfo.load(Ordering::SeqCst) {
            let f: extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void) =
                core::mem::transmute(handler);
            f(sig, info, ctx);
        } else {
            let f: extern "C" fn(libc::c_int) = core::mem::transmute(handler);
            f(sig);
        }
    }
}

fn our_handler() -> usize {
    on_termination_signal as extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void)
        as usize
}

/// Install (or re-assert) the SIGINT/SIGTERM handler that feeds
/// [`termination_requested`], chaining to whatever handler was there before,
/// then unblock SIGINT/SIGTERM in the calling thread (see the module
/// documentation). Idempotent. Not real-time safe: call it during setup.
pub fn install_termination_handler() -> std::io::Result<()> {
    let _guard = INSTALL_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    for (sig, prev) in [(libc::SIGINT, &PREV_INT), (libc::SIGTERM, &PREV_TERM)] {
        // SAFETY: plain sigaction queries/updates with valid structs.
        unsafe {
            let mut current: libc::sigaction = core::mem::zeroed();
            if libc::sigaction(sig, core::ptr::null(), &mut current) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if current.sa_sigaction == our_handler() {
                continue;
            }
            // Record the previous handler before ours can run.
            prev.siginfo
                .store(current.sa_flags & libc::SA_SIGINFO != 0, Ordering::SeqCst);
            prev.handler.store(current.sa_sigaction, Ordering::SeqCst);

            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = our_handler();
            action.sa_flags = libc::SA_SIGINFO; // no SA_RESTART: wake blocked waits
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(sig, &action, core::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    // SAFETY: a local signal set; pthread_sigmask changes only this
    // thread's mask.
    unsafe {
        let mut stop: libc::sigset_t = core::mem::zeroed();
        libc::sigemptyset(&mut stop);
        libc::sigaddset(&mut stop, libc::SIGINT);
        libc::sigaddset(&mut stop, libc::SIGTERM);
        let e = libc::pthread_sigmask(libc::SIG_UNBLOCK, &stop, core::ptr::null_mut());
        if e != 0 {
            return Err(std::io::Error::from_raw_os_error(e));
        }
    }
    Ok(())
}

/// Have the second SIGINT/SIGTERM of this process SIGKILL `pid` (a child
/// of a supervisor) before the process itself dies of the signal. `false`:
/// all [`KILL_ON_SECOND_SIGNAL_SLOTS`] slots are taken (nothing changed).
/// Call [`forget_on_second_signal`] once the child is reaped, so that a
/// reused PID is never killed.
pub fn kill_on_second_signal(pid: u32) -> bool {
    let Ok(pid) = i32::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    KILL_ON_SECOND.iter().any(|slot| {
        slot.compare_exchange(0, pid, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
    })
}

/// Undo [`kill_on_second_signal`] for `pid` (no-op if it is not held).
pub fn forget_on_second_signal(pid: u32) {
    let Ok(pid) = i32::try_from(pid) else {
        return;
    };
    for slot in &KILL_ON_SECOND {
        let _ = slot.compare_exchange(pid, 0, Ordering::SeqCst, Ordering::SeqCst);
    }
}

/// True if our handler is the current SIGINT and SIGTERM disposition.
pub fn termination_handler_installed() -> bool {
    [libc::SIGINT, libc::SIGTERM].iter().all(|&sig| {
        // SAFETY: query only.
        unsafe {
            let mut current: libc::sigaction = core::mem::zeroed();
            libc::sigaction(sig, core::ptr::null(), &mut current) == 0
                && current.sa_sigaction == our_handler()
        }
    })
}

/// A per-endpoint stop request, for stopping loops from inside the process
/// (a supervisor thread, a test) without touching the process-wide signal
/// flag. Cloneable and `Send`; every wait of the ports created from the same
/// [`crate::ipc::Endpoint`] returns `Terminated` once it is set (within one
/// event-wait slice, ≤ 10 ms, for a blocked event wait).
#[derive(Debug, Clone, Default)]
pub struct StopToken(Arc<AtomicBool>);

impl StopToken {
    /// A fresh, unset token.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask the loops using this token to stop.
    pub fn request_stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// True once [`request_stop`](Self::request_stop) was called.
    #[inline]
    pub fn is_stop_requested(&self) -> bool {
        // Acquire: pairs with the SeqCst store, so what the stopper wrote
        // before (a monitor's death count) is visible after.
        self.0.load(Ordering::Acquire)
    }

    /// This token was stopped or the process received SIGINT/SIGTERM.
    /// Real-time safe (two atomic loads).
    #[inline]
    pub fn should_stop(&self) -> bool {
        self.is_stop_requested() || termination_requested()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn install_is_idempotent_and_chains() {
        install_termination_handler().unwrap();
        assert!(termination_handler_installed());
        install_termination_handler().unwrap();
        assert!(termination_handler_installed());
        // The saved previous handler is never our own (no self-recursion).
        assert_ne!(PREV_INT.handler.load(Ordering::SeqCst), our_handler());
        assert_ne!(PREV_TERM.handler.load(Ordering::SeqCst), our_handler());
    }

    #[test]
    fn install_unblocks_sigint_and_sigterm_in_the_calling_thread() {
        // A thread of its own: the mask is per thread.
        std::thread::spawn(|| {
            // SAFETY: local signal sets; this thread's mask only.
            let blocked = |sig| unsafe {
                let mut now: libc::sigset_t = core::mem::zeroed();
                libc::pthread_sigmask(libc::SIG_BLOCK, core::ptr::null(), &mut now);
                libc::sigismember(&now, sig) == 1
            };
            unsafe {
                let mut stop: libc::sigset_t = core::mem::zeroed();
                libc::sigemptyset(&mut stop);
                libc::sigaddset(&mut stop, libc::SIGINT);
                libc::sigaddset(&mut stop, libc::SIGTERM);
                libc::pthread_sigmask(libc::SIG_BLOCK, &stop, core::ptr::null_mut());
            }
            assert!(blocked(libc::SIGINT) && blocked(libc::SIGTERM));
            install_termination_handler().unwrap();
            assert!(!blocked(libc::SIGINT) && !blocked(libc::SIGTERM));
        })
        .join()
        .unwrap();
    }

    #[test]
    fn kill_on_second_signal_holds_a_few_pids_and_forgets_them() {
        // PIDs far above any pid_max (2^22), so that no real process can
        // be hit if a signal arrived during the test.
        let pids: Vec<u32> = (0..KILL_ON_SECOND_SIGNAL_SLOTS as u32)
            .map(|k| 2_000_000_000 + k)
            .collect();
        assert!(!kill_on_second_signal(0), "0 is not a process");
        assert!(!kill_on_second_signal(u32::MAX), "not an i32 pid");
        for &p in &pids {
            assert!(kill_on_second_signal(p), "slot for {p}");
        }
        assert!(!kill_on_second_signal(2_100_000_000), "all slots taken");
        let held = |p: u32| {
            KILL_ON_SECOND
                .iter()
                .any(|s| s.load(Ordering::SeqCst) == p as i32)
        };
        forget_on_second_signal(pids[1]);
        assert!(!held(pids[1]) && held(pids[0]));
        assert!(
            kill_on_second_signal(2_100_000_000),
            "a freed slot is reused"
        );
        for &p in pids.iter().chain([&2_100_000_000]) {
            forget_on_second_signal(p);
        }
        assert!(KILL_ON_SECOND.iter().all(|s| s.load(Ordering::SeqCst) == 0));
    }

    #[test]
    fn stop_token_is_shared_between_clones() {
        let a = StopToken::new();
        let b = a.clone();
        assert!(!b.is_stop_requested());
        a.request_stop();
        assert!(b.is_stop_requested() && b.should_stop());
    }
}
