//! `[realtime]`: the scheduling of the two loops, checked as `rt::sched`
//! checks them when it applies them (cores in the affinity mask, FIFO
//! priorities), and the controller's wait as one [`WaitStrategy`].

use super::raw::RawRealtime;
use crate::rt::{WaitStrategy, sched};

/// `[realtime]`, validated: scheduling of the two loops.
#[derive(Clone, Debug, PartialEq)]
pub struct RealtimeSection {
    pub plant_core: Option<usize>,
    pub controller_core: Option<usize>,
    /// SCHED_FIFO priority of the plant (1 … 99); the controller runs one
    /// below.
    pub priority: i32,
    /// The controller's wait. A hybrid wait spins `hybrid_margin_us` (when
    /// given, else the margin of `wait`) before the state is due, but at
    /// most half a period (see [`crate::process::loops::controller_wait`]).
    pub wait: WaitStrategy,
    /// `answer_window_us` (default: half a period): the least time the
    /// plant leaves the controller between publishing a state and
    /// integrating the tick that needs its answer. It matters only when the
    /// plant itself is late (it woke late, or catches up after a stall, so
    /// the next tick is due right after the state went out); then the plant
    /// spins up to this long for the answer instead of counting a miss the
    /// controller could not have avoided — a real robot is never late, so
    /// its controller always has its period. At most half a period (see
    /// [`crate::process::loops::answer_window`]); 0 is the strict rule (a
    /// late tick takes whatever answer is there).
    pub answer_window_ns: Option<u64>,
    pub lock_memory: bool,
    pub dma_latency: bool,
}

/// Validates `[realtime]`; errors: (key in `[realtime]`, message).
pub(super) fn validate(raw: RawRealtime) -> Result<RealtimeSection, (&'static str, String)> {
    for (key, core) in [
        ("plant_core", raw.plant_core),
        ("controller_core", raw.controller_core),
    ] {
        if let Some(c) = core {
            sched::check_core(c).map_err(|e| (key, e.to_string()))?;
        }
    }
    sched::check_priority(raw.priority).map_err(|e| ("priority", e.to_string()))?;
    let wait = match (raw.wait, raw.hybrid_margin_us) {
        (_, Some(us)) if !(us.is_finite() && us >= 0.0) => {
            return Err(("hybrid_margin_us", "must be ≥ 0".into()));
        }
        (WaitStrategy::Hybrid { .. }, Some(us)) => WaitStrategy::Hybrid {
            margin_ns: (us * 1e3) as u64,
        },
        (wait, _) => wait,
    };
    let answer_window_ns = match raw.answer_window_us {
        Some(us) if !(us.is_finite() && us >= 0.0) => {
            return Err(("answer_window_us", "must be ≥ 0".into()));
        }
        Some(us) => Some((us * 1e3) as u64),
        None => None,
    };
    Ok(RealtimeSection {
        plant_core: raw.plant_core,
        controller_core: raw.controller_core,
        priority: raw.priority,
        wait,
        answer_window_ns,
        lock_memory: raw.lock_memory,
        dma_latency: raw.dma_latency,
    })
}
