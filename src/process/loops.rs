//! The plant and controller processes: [`PlantCore`] / [`ControllerCore`]
//! wrapped with iceoryx2 transport, the periodic clock (realtime) or the
//! answer-wait (lockstep), and real-time scheduling.
//!
//! Start-up handshake: the plant publishes state 0 and waits (up to
//! [`STARTUP_TIMEOUT_NS`]) for a command answering it; only then does its
//! clock start, so neither process needs to be started first.

use std::time::Duration;

use thiserror::Error;

use super::core::{ControllerCore, PlantCore, Summary};
use crate::config::{BuildError, ClockMode, Experiment, WaitKind};
use crate::ipc::{Endpoint, IpcError, WaitOutcome};
use crate::rt::{self, RtError, RtReport, RtSettings, SchedPolicy, WaitStrategy, now_ns};

/// How long either side waits for its peer to appear.
pub const STARTUP_TIMEOUT_NS: u64 = 10_000_000_000;
/// Lockstep: how long the plant waits for one answer before giving up.
pub const LOCKSTEP_ANSWER_TIMEOUT_NS: u64 = 2_000_000_000;
/// How many periods without a state make the controller give up on the
/// plant (at least [`PLANT_SILENCE_MIN_NS`]).
pub const PLANT_SILENCE_PERIODS: u64 = 200;
pub const PLANT_SILENCE_MIN_NS: u64 = 500_000_000;

/// Failures of a loop process.
#[derive(Debug, Error)]
pub enum ProcessError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("real-time settings: {0}")]
    Rt(#[from] RtError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("no controller answered within {} s (is `torqueloop controller` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoController { experiment: String },
    #[error("no plant published within {} s (is `torqueloop plant` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoPlant { experiment: String },
    #[error("the controller stopped answering at tick {tick} (lockstep waits at most {} ms)", LOCKSTEP_ANSWER_TIMEOUT_NS / 1_000_000)]
    ControllerLost { tick: u64 },
    #[error("the plant went silent after state {last_seq}: no state for {silent_ms} ms")]
    PlantLost { last_seq: u64, silent_ms: u64 },
}

/// What a loop process did, for its summary.
#[derive(Debug)]
pub struct PlantOutcome {
    pub summary: Summary,
    /// The run was cut short by SIGINT/SIGTERM.
    pub interrupted: bool,
    pub rt: Option<RtReport>,
    /// Realtime mode: wake-up lateness percentiles [ns] (p50, p99, max).
    pub lateness_ns: Option<[u64; 3]>,
    pub overruns: u64,
}

#[derive(Debug)]
pub struct ControllerOutcome {
    pub ticks: u64,
    pub interrupted: bool,
    pub rt: Option<RtReport>,
    /// State publish → receive latency percentiles [ns] (p50, p99, max).
    pub receive_latency_ns: [u64; 3],
    /// Compute time per tick percentiles [ns] (p50, p99, max).
    pub compute_ns: [u64; 3],
}

fn rt_settings(exp: &Experiment, core: Option<usize>, priority: i32) -> RtSettings {
    let r = &exp.realtime;
    RtSettings {
        policy: SchedPolicy::Fifo,
        priority: priority.clamp(1, 99) as u8,
        cpu: core,
        lock_memory: r.lock_memory,
        timer_slack_ns: Some(1),
        dma_latency_zero: r.dma_latency,
    }
}

/// The wait strategy of the controller in this experiment.
pub fn controller_wait(exp: &Experiment) -> WaitStrategy {
    match exp.realtime.wait {
        WaitKind::Event => WaitStrategy::Event,
        WaitKind::Spin => WaitStrategy::Spin,
        WaitKind::Hybrid => WaitStrategy::Hybrid {
            margin_ns: (exp.realtime.hybrid_margin_us * 1e3) as u64,
        },
    }
}

/// Preallocated latency histogram, 1 ns … 10 s at 3 significant digits
/// (recording never allocates).
fn histogram() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid histogram bounds")
}

fn percentiles(h: &hdrhistogram::Histogram<u64>) -> [u64; 3] {
    [h.value_at_quantile(0.5), h.value_at_quantile(0.99), h.max()]
}

/// Runs the plant side of `exp` until its last tick (or SIGINT/SIGTERM).
pub fn run_plant(exp: &Experiment) -> Result<PlantOutcome, ProcessError> {
    let realtime = exp.clock == ClockMode::Realtime;
    let ep = Endpoint::builder(&exp.name)
        .node_name("plant")
        .events(true)
        .create()?;
    let (states, commands) = ep.plant_ports()?;
    let mut core = PlantCore::new(exp, 0.0);
    let rt = if realtime {
        Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.plant_core,
            exp.realtime.priority,
        ))?)
    } else {
        None
    };
    // Handshake: offer state 0 until a controller answers it.
    let start = now_ns();
    let first = loop {
        states.publish_now(core.state())?;
        match commands.wait_for_answer_timeout(0, WaitStrategy::Event, 20_000_000) {
            WaitOutcome::Received(c) => break c,
            WaitOutcome::Terminated => {
                return Ok(PlantOutcome {
                    summary: core.summary(),
                    interrupted: true,
                    rt,
                    lateness_ns: None,
                    overruns: 0,
                });
            }
            WaitOutcome::Timeout if now_ns() - start > STARTUP_TIMEOUT_NS => {
                return Err(ProcessError::NoController {
                    experiment: exp.name.clone(),
                });
            }
            WaitOutcome::Timeout => {}
        }
    };
    let mut lateness = histogram();
    let mut interrupted = false;
    let mut overruns = 0;
    let mut pending = Some(first);
    if realtime {
        let mut clock = rt::PeriodicClock::new(exp.period_ns);
        for k in 0..exp.ticks {
            let w = clock.wait_next();
            let _ = lateness.record(w.lateness_ns.max(1));
            let seq = core.state().seq;
            let cmd = pending.take().or_else(|| commands.try_receive_answer(seq));
            core.tick(cmd.as_ref(), 0);
            if k + 1 == exp.ticks || crate::ipc::termination_requested() {
                interrupted = k + 1 != exp.ticks;
                core.mark_final();
                states.publish_now(core.state())?;
                break;
            }
            states.publish_now(core.state())?;
        }
        overruns = clock.overruns();
    } else {
        for k in 0..exp.ticks {
            let seq = core.state().seq;
            let cmd = match pending.take() {
                Some(c) => c,
                None => match commands.wait_for_answer_timeout(
                    seq,
                    WaitStrategy::Event,
                    LOCKSTEP_ANSWER_TIMEOUT_NS,
                ) {
                    WaitOutcome::Received(c) => c,
                    WaitOutcome::Timeout => return Err(ProcessError::ControllerLost { tick: seq }),
                    WaitOutcome::Terminated => {
                        interrupted = true;
                        core.mark_final();
                        states.publish_now(core.state())?;
                        break;
                    }
                },
            };
            core.tick(Some(&cmd), 0);
            if k + 1 == exp.ticks {
                core.mark_final();
            }
            states.publish_now(core.state())?;
        }
    }
    // Give the controller a moment to read the final state before the
    // services go away with this process.
    std::thread::sleep(Duration::from_millis(20));
    Ok(PlantOutcome {
        summary: core.summary(),
        interrupted,
        rt,
        lateness_ns: realtime.then(|| percentiles(&lateness)),
        overruns,
    })
}

/// Runs the controller side of `exp` until the plant's final state (or
/// SIGINT/SIGTERM, or the plant falls silent).
pub fn run_controller(exp: &Experiment) -> Result<ControllerOutcome, ProcessError> {
    let realtime = exp.clock == ClockMode::Realtime;
    let strategy = if realtime {
        controller_wait(exp)
    } else {
        WaitStrategy::Event
    };
    let ep = Endpoint::builder(&exp.name)
        .node_name("controller")
        .events(true)
        .create()?;
    let (states, commands) = ep.controller_ports()?;
    let mut core = ControllerCore::new(exp.build_controller()?);
    let rt = if realtime {
        Some(rt::apply(&rt_settings(
            exp,
            exp.realtime.controller_core,
            exp.realtime.priority - 1,
        ))?)
    } else {
        None
    };
    let mut recv_latency = histogram();
    let mut compute = histogram();
    let silence = (exp.period_ns * PLANT_SILENCE_PERIODS).max(PLANT_SILENCE_MIN_NS);
    let mut last_seq = None::<u64>;
    let mut last_rx = now_ns();
    let mut expected = now_ns();
    let mut ticks = 0;
    let mut interrupted = false;
    loop {
        let limit = if last_seq.is_some() {
            silence
        } else {
            STARTUP_TIMEOUT_NS
        };
        match states.wait(strategy, expected, last_rx.saturating_add(limit)) {
            WaitOutcome::Received(s) => {
                let t_rx = now_ns();
                if last_seq.is_some_and(|l| s.seq <= l) && !s.is_final() {
                    continue;
                }
                let cmd = core.answer(&s, t_rx);
                commands.publish_now(cmd)?;
                let t_done = now_ns();
                if last_seq.is_some() {
                    let _ = recv_latency.record(t_rx.saturating_sub(s.t_pub_ns).max(1));
                    let _ = compute.record((t_done - t_rx).max(1));
                }
                ticks += 1;
                last_seq = Some(s.seq);
                last_rx = t_rx;
                expected = s.t_pub_ns + exp.period_ns;
                if s.is_final() {
                    break;
                }
            }
            WaitOutcome::Timeout => {
                return Err(match last_seq {
                    None => ProcessError::NoPlant {
                        experiment: exp.name.clone(),
                    },
                    Some(l) => ProcessError::PlantLost {
                        last_seq: l,
                        silent_ms: (now_ns() - last_rx) / 1_000_000,
                    },
                });
            }
            WaitOutcome::Terminated => {
                interrupted = true;
                break;
            }
        }
    }
    Ok(ControllerOutcome {
        ticks,
        interrupted,
        rt,
        receive_latency_ns: percentiles(&recv_latency),
        compute_ns: percentiles(&compute),
    })
}
