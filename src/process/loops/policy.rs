//! The timing policy shared by both loops: start-up, answer and silence
//! timeouts, the plant's answer window, the controller's wait strategy,
//! the peer monitors' intervals, the telemetry and real-time settings of a
//! loop, and the options and [`Flow`] both loops share.

use std::time::Duration;

use crate::config::{ClockMode, Experiment};
use crate::ipc::telemetry::{DEFAULT_RING_CAPACITY, Overflow, TelemetryOptions};
use crate::rt::{RtSettings, WaitStrategy};

/// How long either side waits for its peer to appear.
pub const STARTUP_TIMEOUT_NS: u64 = 10_000_000_000;
/// Lockstep: how long the plant waits for one answer before giving up.
pub const LOCKSTEP_ANSWER_TIMEOUT_NS: u64 = 2_000_000_000;
/// How many periods without a state make the controller give up on the
/// plant (at least [`PLANT_SILENCE_MIN_NS`]).
pub const PLANT_SILENCE_PERIODS: u64 = 200;
pub const PLANT_SILENCE_MIN_NS: u64 = 500_000_000;

/// Lockstep: the slice in which the plant's wait for an answer looks at the
/// dead-node detection.
pub const LOCKSTEP_SLICE_NS: u64 = 20_000_000;

/// Options of the loop processes beyond the experiment.
#[derive(Debug, Clone, Default)]
pub struct LoopOptions {
    /// Wait (this long at most) for the recorder to subscribe before the
    /// first tick, so the log misses nothing.
    pub wait_for_recorder: Option<Duration>,
    /// Test hook of the controller: NaN torques (see [`NanInjection`]).
    pub inject_nan: Option<NanInjection>,
    /// How long the plant waits for a controller to attach (default
    /// [`STARTUP_TIMEOUT_NS`]).
    pub attach_timeout: Option<Duration>,
    /// The run (`run --run-id` and the nonce it hands down). `None`: the
    /// plant draws a fresh one; a controller attaches to *the* run of the
    /// experiment ([`crate::ipc::run::join_run`]).
    pub run: Option<crate::ipc::RunIdentity>,
}

/// Test hook: make the controller answer states `after .. after + count`
/// with a NaN torque on joint 0 (see `torqueloop controller
/// --inject-nan-after`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NanInjection {
    pub after: u64,
    pub count: u64,
}

impl NanInjection {
    #[inline]
    pub(super) fn applies(&self, seq: u64) -> bool {
        seq >= self.after && seq - self.after < self.count
    }
}

/// Whether a loop goes on after a [`PlantLoop::step`] or
/// [`ControllerLoop::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// The run is over (its last tick, a signal, a stop request, a lost
    /// peer): [`finish`](PlantLoop::finish) tells how it ended.
    Stop,
}

/// The telemetry settings of a loop of `exp`.
pub(super) fn telemetry_options(exp: &Experiment, opts: &LoopOptions) -> TelemetryOptions {
    let mut t = TelemetryOptions::new(&exp.name);
    t.run = opts.run;
    t.wait_for_subscriber = opts.wait_for_recorder;
    // Lockstep has no deadline: wait for the recorder rather than drop.
    t.overflow = match exp.clock {
        ClockMode::Lockstep => Overflow::Block {
            max_wait_ns: 2_000_000_000,
        },
        ClockMode::Realtime => Overflow::Drop,
    };
    // At least 1.5 s of records, whatever the rate.
    t.ring_capacity = ((exp.rate_hz * 1.5) as usize).max(DEFAULT_RING_CAPACITY);
    t
}

pub(super) fn rt_settings(exp: &Experiment, core: Option<usize>, priority: i32) -> RtSettings {
    let r = &exp.realtime;
    RtSettings::control_loop(core, priority, r.lock_memory, r.dma_latency)
}

/// The plant's answer window in this experiment (`[realtime]
/// answer_window_us`, default half a period), at most half a period: a
/// plant that waited longer on late ticks would fall ever further behind
/// its clock. Measured (docs/PERFORMANCE.md): at 20 kHz 78–86 % of the
/// missed commands followed a late plant tick, not a late controller.
pub fn answer_window(exp: &Experiment) -> u64 {
    let half = exp.period_ns / 2;
    exp.realtime.answer_window_ns.map_or(half, |w| w.min(half))
}

/// Until when a plant tick at `now_ns` that found no answer to the state
/// it published at `published_ns` waits for it: `published + window` when
/// that is still ahead (the plant runs late, so the controller has not had
/// its window yet), else `None` (the tick is on time and the command is
/// missed, as without a window).
#[inline]
pub(crate) fn late_answer_deadline(published_ns: u64, window_ns: u64, now_ns: u64) -> Option<u64> {
    let until = published_ns.saturating_add(window_ns);
    (window_ns > 0 && now_ns < until).then_some(until)
}

/// The wait strategy of the controller in this experiment.
///
/// `hybrid` spins for `hybrid_margin_us` before the state is due, but for
/// at most half a period: a SCHED_FIFO thread that spins (nearly) all the
/// time is throttled by the kernel's RT bandwidth limit (measured: 3.5 %
/// of the commands missed in 50 ms bursts, at 10 kHz with the default
/// 100 µs margin). `wait = "spin"` is there for spinning all the time.
pub fn controller_wait(exp: &Experiment) -> WaitStrategy {
    match exp.realtime.wait {
        WaitStrategy::Hybrid { margin_ns } => WaitStrategy::Hybrid {
            margin_ns: margin_ns.min(exp.period_ns / 2),
        },
        other => other,
    }
}

/// How often the plant's helper thread looks for a dead controller: two
/// periods, within 2 … 10 ms, whatever the watchdog. A crashed controller
/// is named by dead-node detection within a few ms, before the watchdog
/// (default 20 ms, [`DEFAULT_WATCHDOG_MS`](crate::safety::settings::DEFAULT_WATCHDOG_MS))
/// fires; the watchdog is for a controller that is alive but late or
/// silent.
pub fn plant_monitor_interval(exp: &Experiment) -> Duration {
    Duration::from_nanos(exp.period_ns.saturating_mul(2).clamp(2_000_000, 10_000_000))
}

/// How often the controller's helper thread looks for a dead plant: two
/// periods, within 1 … 10 ms.
pub fn controller_monitor_interval(exp: &Experiment) -> Duration {
    monitor_interval_of(exp.period_ns)
}

pub(super) fn monitor_interval_of(period_ns: u64) -> Duration {
    Duration::from_nanos(period_ns.saturating_mul(2).clamp(1_000_000, 10_000_000))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Overrides;

    fn panda_at(rate_hz: f64) -> Experiment {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs/panda_opspace_circle.toml");
        let over = Overrides {
            rate_hz: Some(rate_hz),
            ..Overrides::default()
        };
        Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_late_tick_waits_for_the_answer_only_inside_the_window() {
        // state published at 1000 ns, window 10 µs
        assert_eq!(late_answer_deadline(1_000, 10_000, 4_000), Some(11_000));
        assert_eq!(late_answer_deadline(1_000, 10_000, 10_999), Some(11_000));
        // on time: the window has passed, the command is missed at once
        assert_eq!(late_answer_deadline(1_000, 10_000, 11_000), None);
        assert_eq!(late_answer_deadline(1_000, 10_000, 60_000), None);
        // no window: the strict rule
        assert_eq!(late_answer_deadline(1_000, 0, 1_000), None);
        assert_eq!(
            late_answer_deadline(u64::MAX - 5, 10_000, 0),
            Some(u64::MAX)
        );
        // capped at half a period
        let mut exp = panda_at(20_000.0);
        assert_eq!(answer_window(&exp), 25_000);
        exp.realtime.answer_window_ns = Some(40_000);
        assert_eq!(answer_window(&exp), 25_000);
        exp.realtime.answer_window_ns = Some(10_000);
        assert_eq!(answer_window(&exp), 10_000);
        exp.realtime.answer_window_ns = Some(0);
        assert_eq!(answer_window(&exp), 0);
    }

    #[test]
    fn hybrid_spins_at_most_half_a_period() {
        // The default margin (100 µs) is used at 1 kHz …
        assert_eq!(
            controller_wait(&panda_at(1000.0)),
            WaitStrategy::Hybrid { margin_ns: 100_000 }
        );
        // … and cut to half the 100 µs period at 10 kHz.
        assert_eq!(
            controller_wait(&panda_at(10_000.0)),
            WaitStrategy::Hybrid { margin_ns: 50_000 }
        );
    }
}
