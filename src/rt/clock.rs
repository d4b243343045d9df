//! Monotonic time, absolute sleeps and a drift-free periodic clock.
//!
//! All times are `u64` nanoseconds of `CLOCK_MONOTONIC` (the same clock in
//! every process on the machine, so timestamps written into IPC messages by
//! the plant can be compared with the controller's). `CLOCK_MONOTONIC` is
//! read through the vDSO: no real syscall, no allocation, safe to call per
//! tick.
//!
//! The periodic clock uses *absolute* deadlines `t_k = t0 + k·T`: sleeping
//! with `TIMER_ABSTIME` until `t_k` means that the wake-up latency and the
//! work done in one tick never shift the following deadlines (a relative
//! `sleep(T)` accumulates both and drifts).

/// Nanoseconds per second.
pub const NS_PER_S: u64 = 1_000_000_000;

/// Current `CLOCK_MONOTONIC` time in nanoseconds.
///
/// Real-time safe: vDSO read, no allocation, no lock.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always
    // exists on Linux, so the call cannot fail.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * NS_PER_S + ts.tv_nsec as u64
}

fn to_timespec(t_ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (t_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (t_ns % NS_PER_S) as libc::c_long,
    }
}

/// Outcome of [`sleep_until_ns_interruptible`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sleep {
    /// The absolute time was reached.
    Completed,
    /// A signal handler ran (EINTR) before the time was reached; the caller
    /// should check for a termination request and sleep again.
    Interrupted,
}

/// Sleep until the absolute `CLOCK_MONOTONIC` time `t_ns`, retrying on EINTR.
///
/// Uses `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`: since the target is
/// absolute, a retry after a signal sleeps exactly to the same instant. Returns
/// immediately if `t_ns` is in the past. Real-time safe (the sleep syscall
/// only).
#[inline]
pub fn sleep_until_ns(t_ns: u64) {
    while sleep_until_ns_interruptible(t_ns) == Sleep::Interrupted {}
}

/// Like [`sleep_until_ns`] but returns [`Sleep::Interrupted`] on EINTR instead
/// of retrying, so that a waiting loop can notice SIGINT/SIGTERM promptly.
#[inline]
pub fn sleep_until_ns_interruptible(t_ns: u64) -> Sleep {
    let ts = to_timespec(t_ns);
    // SAFETY: `ts` is a valid timespec; the remainder pointer may be null for
    // absolute sleeps.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        )
    };
    // clock_nanosleep returns the error number (it does not set errno).
    // Any error other than EINTR (EINVAL for an out-of-range time) cannot
    // be fixed by retrying, so it is treated as "time reached".
    if rc == libc::EINTR {
        Sleep::Interrupted
    } else {
        Sleep::Completed
    }
}

/// One release of a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wakeup {
    /// Index of the tick that was released (0, 1, 2, ...).
    pub k: u64,
    /// Its absolute deadline `t0 + k·T` (ns, `CLOCK_MONOTONIC`).
    pub scheduled_ns: u64,
    /// When [`PeriodicClock::wait_next`] returned.
    pub woke_ns: u64,
    /// `woke_ns - scheduled_ns` (always ≥ 0: the clock never releases a tick
    /// early).
    pub lateness_ns: u64,
    /// True if the caller arrived at this deadline already late (the previous
    /// tick overran into this one), so no sleep happened.
    pub overrun: bool,
}

/// A drift-free periodic release clock: tick `k` is released at
/// `t_k = t0 + k·period_ns`.
///
/// Ticks are never skipped: if the previous tick overran past the next
/// deadline, [`wait_next`](Self::wait_next) returns at once, counts an
/// overrun and reports the lateness, and the following deadlines stay where
/// they were (so the loop catches up; plant time `seq·T` stays consistent).
/// Call [`resync`](Self::resync) to drop the missed ticks instead.
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    t0: u64,
    period_ns: u64,
    k: u64,
    overruns: u64,
}

impl PeriodicClock {
    /// A clock whose first tick (k = 0) is one period from now.
    ///
    /// # Panics
    /// If `period_ns == 0`.
    pub fn new(period_ns: u64) -> Self {
        Self::starting_at(now_ns().saturating_add(period_ns), period_ns)
    }

    /// A clock whose tick 0 is at the absolute time `t0_ns`.
    ///
    /// # Panics
    /// If `period_ns == 0`.
    pub fn starting_at(t0_ns: u64, period_ns: u64) -> Self {
        assert!(period_ns > 0, "PeriodicClock period must be > 0");
        Self {
            t0: t0_ns,
            period_ns,
            k: 0,
            overruns: 0,
        }
    }

    /// Absolute time of tick 0.
    pub fn t0(&self) -> u64 {
        self.t0
    }

    /// The period T in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Index of the next tick [`wait_next`](Self::wait_next) will release.
    pub fn next_k(&self) -> u64 {
        self.k
    }

    /// Number of ticks released late because the previous one overran.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Absolute deadline of tick `k`: `t0 + k·T` (saturating at
    /// `u64::MAX`, the end of time: a clock that runs that long never
    /// releases another tick rather than wrapping to the past).
    #[inline]
    pub fn deadline(&self, k: u64) -> u64 {
        self.t0.saturating_add(k.saturating_mul(self.period_ns))
    }

    /// Sleep until the next tick's deadline and release it.
    ///
    /// Real-time safe: one clock read, at most one absolute sleep (retried on
    /// EINTR), one more clock read.
    #[inline]
    pub fn wait_next(&mut self) -> Wakeup {
        let k = self.k;
        let scheduled_ns = self.deadline(k);
        let overrun = now_ns() >= scheduled_ns && k > 0;
        if overrun {
            self.overruns += 1;
        } else {
            sleep_until_ns(scheduled_ns);
        }
        // clock_nanosleep(TIMER_ABSTIME) returns no earlier than the target on
        // the same monotonic clock; the max() guards against a spurious early
        // return (e.g. EINVAL) ever producing a negative lateness.
        let woke_ns = now_ns().max(scheduled_ns);
        self.k = k + 1;
        Wakeup {
            k,
            scheduled_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(scheduled_ns),
            overrun,
        }
    }

    /// Skip every tick whose deadline has already passed, so the next
    /// [`wait_next`](Self::wait_next) sleeps again. Returns how many ticks were
    /// skipped. Deadlines stay on the original grid `t0 + k·T`.
    pub fn resync(&mut self) -> u64 {
        let now = now_ns();
        if now < self.deadline(self.k) {
            return 0;
        }
        let next_k = ((now - self.t0) / self.period_ns).saturating_add(1);
        let skipped = next_k.saturating_sub(self.k);
        self.k = next_k;
        skipped
    }
}

/// The first time on the grid `base_ns + k·period_ns` (k ≥ 0) after
/// `now_ns`: the catch-up after a gap, by division (one step whatever the
/// gap, not one per period — a 1 ns period from a peer over an hour's gap
/// would otherwise loop 3.6·10¹² times on the real-time thread). Saturates
/// at `u64::MAX`; a period of 0 counts as 1 ns. Real-time safe.
#[inline]
pub fn next_on_grid(base_ns: u64, period_ns: u64, now_ns: u64) -> u64 {
    if base_ns > now_ns {
        return base_ns;
    }
    let p = period_ns.max(1);
    let k = ((now_ns - base_ns) / p).saturating_add(1);
    base_ns.saturating_add(k.saturating_mul(p))
}

/// CPU time (user + system) this process has used so far [s]
/// (`getrusage(RUSAGE_SELF)`; 0 if the call fails). Not for the hot path.
pub fn process_cpu_s() -> f64 {
    let mut ru = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct we own.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, ru.as_mut_ptr()) } != 0 {
        return 0.0;
    }
    // SAFETY: initialised by the successful call above.
    let ru = unsafe { ru.assume_init() };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn now_is_monotonic() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a);
        assert!(a > 0);
    }

    #[test]
    fn sleep_until_past_returns_immediately() {
        let t = now_ns();
        sleep_until_ns(t.saturating_sub(1_000_000));
        sleep_until_ns(0);
        assert!(now_ns() >= t);
    }

    #[test]
    fn sleep_until_reaches_target() {
        let target = now_ns() + 200_000;
        sleep_until_ns(target);
        assert!(now_ns() >= target);
    }

    #[test]
    fn periodic_clock_exact_deadlines_and_nonnegative_lateness() {
        let period = 500_000; // 0.5 ms, 10 ticks = 5 ms
        let mut clock = PeriodicClock::new(period);
        let t0 = clock.t0();
        let mut last = 0;
        for i in 0..10u64 {
            let w = clock.wait_next();
            assert_eq!(w.k, i);
            assert_eq!(w.scheduled_ns, t0 + i * period);
            assert_eq!(w.scheduled_ns, clock.deadline(i));
            assert_eq!((w.scheduled_ns - t0) % period, 0);
            assert!(w.woke_ns >= w.scheduled_ns);
            assert_eq!(w.lateness_ns, w.woke_ns - w.scheduled_ns);
            assert!(w.scheduled_ns > last || i == 0);
            last = w.scheduled_ns;
        }
        assert_eq!(clock.next_k(), 10);
    }

    #[test]
    fn next_on_grid_catches_up_by_division_and_saturates() {
        // ahead of now: unchanged
        assert_eq!(next_on_grid(100, 10, 50), 100);
        // on and past the grid: the next point strictly after now
        assert_eq!(next_on_grid(100, 10, 100), 110);
        assert_eq!(next_on_grid(100, 10, 135), 140);
        // a 1 ns period over the whole range: one division, no loop
        assert_eq!(next_on_grid(0, 1, u64::MAX - 1), u64::MAX);
        assert_eq!(next_on_grid(0, 1, u64::MAX), u64::MAX);
        // period 0 counts as 1; huge periods saturate
        assert_eq!(next_on_grid(5, 0, 7), 8);
        assert_eq!(next_on_grid(5, u64::MAX, 10), u64::MAX);
        assert_eq!(next_on_grid(u64::MAX, u64::MAX, u64::MAX), u64::MAX);
    }

    #[test]
    fn deadlines_saturate_at_the_end_of_time() {
        let mut c = PeriodicClock::starting_at(u64::MAX - 10, u64::MAX / 2);
        assert_eq!(c.deadline(0), u64::MAX - 10);
        assert_eq!(c.deadline(3), u64::MAX);
        assert_eq!(c.deadline(u64::MAX), u64::MAX);
        // far in the future: nothing to skip
        assert_eq!(c.resync(), 0);
        let mut past = PeriodicClock::starting_at(0, 1);
        assert!(past.resync() > 1_000);
    }

    #[test]
    fn overrun_is_counted_not_slept() {
        let period = 200_000;
        let mut clock = PeriodicClock::new(period);
        let _ = clock.wait_next();
        // Overrun by several periods.
        sleep_until_ns(now_ns() + 3 * period);
        let w = clock.wait_next();
        assert!(w.overrun);
        assert_eq!(w.k, 1);
        assert_eq!(w.scheduled_ns, clock.deadline(1));
        assert!(clock.overruns() >= 1);
        let skipped = clock.resync();
        assert!(skipped >= 1);
        let w = clock.wait_next();
        assert!(w.woke_ns >= w.scheduled_ns);
        assert_eq!((w.scheduled_ns - clock.t0()) % period, 0);
    }
}
