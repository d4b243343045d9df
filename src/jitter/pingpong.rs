//! `torqueloop jitter --ipc`: an iceoryx2 round trip between two cores over
//! the project's own blackboard ports.
//!
//! Thread A on the first core takes the plant's role (state publisher,
//! command subscriber) and pings at the measurement rate with its periodic
//! clock; thread B on the second core takes the controller's role and
//! answers every ping. A measures publish → answer received, first with
//! spin waits, then with event waits ([`PHASES`]). Both threads are set up
//! like the loops ([`Plan::settings`], [`Plan::pong_settings`]) and start
//! together through a [`StartGate`].

use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use serde::Serialize;
use serde_json::{Value, json};

use super::Plan;
use crate::ipc::{CommandMsg, Endpoint, IpcError, StateMsg, WaitOutcome, existing_services};
use crate::rt::gate::{Cancelled, StartGate};
use crate::rt::hist::{LatencyHistogram, format_table};
use crate::rt::jitter::{Percentiles, SettingsInEffect};
use crate::rt::{PeriodicClock, RtError, RtReport, RtSettings, WaitStrategy, apply, now_ns};

/// The wait strategies measured, in order.
pub const PHASES: [(&str, WaitStrategy); 2] =
    [("spin", WaitStrategy::Spin), ("event", WaitStrategy::Event)];
/// `phase` value that tells the pong thread to leave.
const DONE: usize = PHASES.len();
/// A ping without an answer within this time counts as lost.
pub const ANSWER_TIMEOUT_NS: u64 = 100_000_000;
/// How long either side waits for the other to appear or to answer at all.
pub const PEER_TIMEOUT_NS: u64 = 10_000_000_000;
/// The pong thread re-checks `phase` and `abort` at least this often.
const POLL_SLICE_NS: u64 = 20_000_000;

/// One of the two threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The plant's role: publishes the pings, measures.
    Ping,
    /// The controller's role: answers.
    Pong,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Ping => "ping",
            Side::Pong => "pong",
        })
    }
}

/// Why the ping-pong failed.
#[derive(Debug, thiserror::Error)]
pub enum PingPongError {
    /// The OS refused the thread.
    #[error("starting the {0} thread")]
    Spawn(Side, #[source] std::io::Error),
    /// A thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(Side),
    /// The other thread could not be started.
    #[error("{0} side")]
    Cancelled(Side, #[source] Cancelled),
    /// The iceoryx2 node or ports could not be created.
    #[error("{0} side: iceoryx2 set-up")]
    Setup(Side, #[source] IpcError),
    /// The real-time settings are wrong for this machine.
    #[error("{0} side: real-time settings")]
    Rt(Side, #[source] RtError),
    /// A message could not be published.
    #[error("{0} side: publishing")]
    Publish(Side, #[source] IpcError),
    /// The pong thread never answered.
    #[error(
        "ping side: no answer from the pong thread within {} s",
        PEER_TIMEOUT_NS / 1_000_000_000
    )]
    NoAnswer,
    /// The pong thread answered, then stopped.
    #[error("ping side: the pong thread stopped answering ({0} pings in a row lost)")]
    StoppedAnswering(u64),
    /// The ping thread fell silent.
    #[error("pong side: no ping for {} s", PEER_TIMEOUT_NS / 1_000_000_000)]
    NoPing,
    /// The pong thread failed (its own error is the one reported).
    #[error("ping side: the pong thread failed")]
    PongFailed,
}

/// One wait strategy's round trips.
#[derive(Debug)]
struct IpcPhase {
    /// `spin` or `event`.
    wait: &'static str,
    rtt: LatencyHistogram,
    /// Pings without an answer within [`ANSWER_TIMEOUT_NS`].
    lost: u64,
}

/// The result of a ping-pong: [`report`](Self::report) and
/// [`json`](Self::json) show it.
#[derive(Debug)]
pub struct IpcOutcome {
    /// The real-time settings in effect on both threads (with the
    /// warnings of what the OS refused).
    pub settings: SettingsInEffect,
    /// Stopped early by SIGINT/SIGTERM.
    pub interrupted: bool,
    experiment: String,
    ping_core: usize,
    pong_core: usize,
    /// Pings per wait strategy.
    pings: u64,
    phases: Vec<IpcPhase>,
    ping_priority: Option<u8>,
    pong_priority: Option<u8>,
    /// None of the experiment's iceoryx2 services is left.
    services_removed: bool,
}

#[derive(Serialize)]
struct IpcPhaseJson {
    #[serde(flatten)]
    stats: Percentiles,
    lost: u64,
}

impl IpcOutcome {
    /// The table printed by `jitter --ipc`.
    pub fn report(&self) -> String {
        let rows = self.phases.iter().map(|p| (p.wait, p.rtt.stats()));
        let mut s = format_table(
            &format!(
                "iceoryx2 round trip core {} → core {} → core {} ({} pings per wait; blackboard ports of experiment {:?})",
                self.ping_core, self.pong_core, self.ping_core, self.pings, self.experiment
            ),
            rows,
        );
        let lost: Vec<String> = self
            .phases
            .iter()
            .map(|p| format!("{} {}", p.wait, p.lost))
            .collect();
        s.push_str(&format!(
            "lost (no answer within {} ms): {}; real-time: {}; iceoryx2 services {}\n",
            ANSWER_TIMEOUT_NS / 1_000_000,
            lost.join(", "),
            self.settings.describe(),
            if self.services_removed {
                "removed"
            } else {
                "STILL PRESENT"
            }
        ));
        s
    }

    /// The `ipc` object of `jitter --json`.
    pub fn json(&self) -> Value {
        let mut v = json!({
            "experiment": self.experiment,
            "ping_core": self.ping_core,
            "pong_core": self.pong_core,
            "ping_priority": self.ping_priority,
            "pong_priority": self.pong_priority,
            "pings_per_wait": self.pings,
            "answer_timeout_ms": ANSWER_TIMEOUT_NS / 1_000_000,
            "settings": self.settings,
            "services_removed": self.services_removed,
        });
        for p in &self.phases {
            v[p.wait] = serde_json::to_value(IpcPhaseJson {
                stats: Percentiles::from(p.rtt.stats()),
                lost: p.lost,
            })
            .unwrap_or(Value::Null);
        }
        v
    }
}

/// Shared between the ping and the pong thread.
struct PingPongShared {
    /// Index into [`PHASES`] the pong thread waits with; [`DONE`]: leave.
    phase: AtomicUsize,
    /// One side failed: the other stops too.
    abort: AtomicBool,
    ready: StartGate,
}

/// The ping side's result.
struct PingResult {
    phases: Vec<IpcPhase>,
    rt: RtReport,
    interrupted: bool,
}

/// Ping from `plan.cores[0]`, answer on `plan.cores[1]`, `plan.ticks` pings
/// per wait strategy at `plan.period_ns`, over the ports of the experiment
/// `jitter-<pid>`. Polls [`crate::ipc::termination_requested`] (through the
/// waits): SIGINT/SIGTERM ends it early with `interrupted`.
pub fn ping_pong(plan: &Plan) -> Result<IpcOutcome, PingPongError> {
    let experiment = format!("jitter-{}", std::process::id());
    let (ping_core, pong_core) = (plan.cores[0], plan.cores[1]);
    let ping_settings = plan.settings(ping_core);
    let pong_settings = plan.pong_settings(pong_core);
    let shared = PingPongShared {
        phase: AtomicUsize::new(0),
        abort: AtomicBool::new(false),
        ready: StartGate::new(2),
    };
    let (ping, pong) = std::thread::scope(|scope| {
        let pong = shared
            .ready
            .spawn(scope, "jitter-pong".into(), || {
                let r = pong_side(&experiment, &pong_settings, &shared);
                if r.is_err() {
                    shared.abort.store(true, Ordering::SeqCst);
                }
                r
            })
            .map_err(|e| PingPongError::Spawn(Side::Pong, e))?;
        let ping = shared.ready.spawn(scope, "jitter-ping".into(), || {
            let r = ping_side(&experiment, &ping_settings, &shared, plan);
            // Whatever happened, release the pong thread.
            if r.is_err() {
                shared.abort.store(true, Ordering::SeqCst);
            }
            shared.phase.store(DONE, Ordering::SeqCst);
            r
        });
        let ping = match ping {
            Ok(h) => h.join().unwrap_or(Err(PingPongError::Panicked(Side::Ping))),
            // The gate is cancelled: the pong thread leaves without waiting.
            Err(e) => Err(PingPongError::Spawn(Side::Ping, e)),
        };
        let pong = pong
            .join()
            .unwrap_or(Err(PingPongError::Panicked(Side::Pong)));
        Ok((ping, pong))
    })?;
    // Both endpoints (nodes) are dropped here; the services go with the
    // last node that used them.
    let (ping, pong_rt) = match (ping, pong) {
        (Ok(p), Ok(r)) => (p, r),
        (Err(e), _) | (_, Err(e)) => return Err(e),
    };
    let requested = ping_settings;
    let settings = SettingsInEffect::from_reports([&ping.rt, &pong_rt], &requested);
    Ok(IpcOutcome {
        services_removed: existing_services(&experiment).is_ok_and(|s| s.is_empty()),
        experiment,
        ping_core,
        pong_core,
        pings: plan.ticks,
        phases: ping.phases,
        ping_priority: ping.rt.fifo.then_some(ping.rt.priority).flatten(),
        pong_priority: pong_rt.fifo.then_some(pong_rt.priority).flatten(),
        settings,
        interrupted: ping.interrupted,
    })
}

/// One side's set-up: its iceoryx2 node and ports, then its real-time
/// settings, then the start line (reached even after an error, so that the
/// other side is not left waiting; the error is returned after it).
fn set_up<P>(
    side: Side,
    experiment: &str,
    settings: &RtSettings,
    gate: &StartGate,
    ports: impl FnOnce(&Endpoint) -> Result<P, IpcError>,
) -> Result<(Endpoint, P, RtReport), PingPongError> {
    // Both sides in this process: one run, named after the experiment.
    let endpoint = Endpoint::builder(experiment)
        .run(crate::ipc::RunId(crate::ipc::experiment_hash(experiment)))
        .node_name(&format!("jitter-{side}"))
        .events(true)
        .create()
        .and_then(|ep| {
            let ports = ports(&ep)?;
            Ok((ep, ports))
        });
    let rt = apply(settings);
    gate.arrive()
        .map_err(|c| PingPongError::Cancelled(side, c))?;
    let (ep, ports) = endpoint.map_err(|e| PingPongError::Setup(side, e))?;
    let rt = rt.map_err(|e| PingPongError::Rt(side, e))?;
    Ok((ep, ports, rt))
}

fn ping_side(
    experiment: &str,
    settings: &RtSettings,
    shared: &PingPongShared,
    plan: &Plan,
) -> Result<PingResult, PingPongError> {
    let publish_err = |e| PingPongError::Publish(Side::Ping, e);
    // Allocated before the loop.
    let mut phases: Vec<IpcPhase> = PHASES
        .iter()
        .map(|(wait, _)| IpcPhase {
            wait,
            rtt: LatencyHistogram::new("ipc_round_trip"),
            lost: 0,
        })
        .collect();
    let (_ep, (states, commands), mut rt) = set_up(
        Side::Ping,
        experiment,
        settings,
        &shared.ready,
        Endpoint::plant_ports,
    )?;
    let aborted = || shared.abort.load(Ordering::Relaxed);
    let mut state = StateMsg::zeroed();
    let mut interrupted = false;
    'phases: for (i, (_, strategy)) in PHASES.iter().enumerate() {
        shared.phase.store(i, Ordering::SeqCst);
        // Handshake: ping until the pong thread answers (it then waits with
        // this phase's strategy: it reads `phase` after each ping).
        state.seq += 1;
        let start = now_ns();
        loop {
            if aborted() {
                return Err(PingPongError::PongFailed);
            }
            states.publish_now(&state).map_err(publish_err)?;
            match commands.wait_for_answer_timeout(state.seq, state.dof, *strategy, 20_000_000) {
                WaitOutcome::Received(_) => break,
                WaitOutcome::Terminated => {
                    interrupted = true;
                    break 'phases;
                }
                WaitOutcome::Timeout if now_ns() - start > PEER_TIMEOUT_NS => {
                    return Err(PingPongError::NoAnswer);
                }
                WaitOutcome::Timeout => {}
            }
        }
        let phase = &mut phases[i];
        let mut clock = PeriodicClock::new(plan.period_ns);
        let mut lost_in_a_row = 0u64;
        for _ in 0..plan.ticks {
            let _ = clock.wait_next();
            state.seq += 1;
            let t_pub = states.publish_now(&state).map_err(publish_err)?;
            match commands.wait_for_answer(
                state.seq,
                state.dof,
                *strategy,
                t_pub,
                t_pub + ANSWER_TIMEOUT_NS,
            ) {
                WaitOutcome::Received(_) => {
                    phase.rtt.record(now_ns() - t_pub);
                    lost_in_a_row = 0;
                }
                WaitOutcome::Timeout => {
                    phase.lost += 1;
                    lost_in_a_row += 1;
                    if lost_in_a_row * ANSWER_TIMEOUT_NS > PEER_TIMEOUT_NS {
                        return Err(PingPongError::StoppedAnswering(lost_in_a_row));
                    }
                }
                WaitOutcome::Terminated => {
                    interrupted = true;
                    break 'phases;
                }
            }
            if aborted() {
                return Err(PingPongError::PongFailed);
            }
        }
    }
    // Tell the pong thread to leave, and wake it if it blocks in an event
    // wait.
    shared.phase.store(DONE, Ordering::SeqCst);
    state.seq += 1;
    states.publish_now(&state).map_err(publish_err)?;
    drop(rt.take_dma_latency_guard());
    Ok(PingResult {
        phases,
        rt,
        interrupted,
    })
}

fn pong_side(
    experiment: &str,
    settings: &RtSettings,
    shared: &PingPongShared,
) -> Result<RtReport, PingPongError> {
    let (_ep, (states, commands), mut rt) = set_up(
        Side::Pong,
        experiment,
        settings,
        &shared.ready,
        Endpoint::controller_ports,
    )?;
    let mut last_rx = now_ns();
    loop {
        let phase = shared.phase.load(Ordering::SeqCst);
        if phase >= DONE || shared.abort.load(Ordering::Relaxed) {
            break;
        }
        let strategy = PHASES[phase].1;
        let now = now_ns();
        match states.wait(strategy, now, now + POLL_SLICE_NS) {
            WaitOutcome::Received(s) => {
                let t_rx = now_ns();
                commands
                    .publish_now(&CommandMsg::answering(&s, t_rx))
                    .map_err(|e| PingPongError::Publish(Side::Pong, e))?;
                last_rx = t_rx;
            }
            WaitOutcome::Timeout => {
                if now_ns() - last_rx > PEER_TIMEOUT_NS {
                    return Err(PingPongError::NoPing);
                }
            }
            WaitOutcome::Terminated => break,
        }
    }
    drop(rt.take_dma_latency_guard());
    Ok(rt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::SchedPolicy;
    use crate::rt::gate::tests::{refuse_spawns_after, within};
    use crate::rt::jitter::LoopToggles;

    fn plan() -> Plan {
        Plan {
            cores: vec![0, 0],
            rate_hz: 1000.0,
            duration_s: 100.0,
            period_ns: 1_000_000,
            ticks: 100_000,
            policy: SchedPolicy::Other,
            priority: 80,
            toggles: LoopToggles {
                lock_memory: false,
                dma_latency: false,
                timer_slack: false,
            },
            ipc: true,
        }
    }

    /// The pong thread has started and waits for its peer when the ping
    /// thread cannot be started: the call fails at once (it would measure
    /// for 2 × 100 s otherwise) and leaves no iceoryx2 service behind.
    #[test]
    fn a_ping_thread_that_cannot_start_fails_the_call_promptly() {
        let r = within(30, || {
            refuse_spawns_after(1);
            ping_pong(&plan()).map(|_| ()).map_err(|e| e.to_string())
        });
        assert_eq!(
            r,
            Some(Err("starting the ping thread".to_string())),
            "None: the call hung"
        );
        let experiment = format!("jitter-{}", std::process::id());
        assert_eq!(
            existing_services(&experiment).unwrap(),
            Vec::<String>::new()
        );
    }

    #[test]
    fn a_pong_thread_that_cannot_start_fails_the_call() {
        let r = within(30, || {
            refuse_spawns_after(0);
            ping_pong(&plan()).map(|_| ()).map_err(|e| e.to_string())
        });
        assert_eq!(r, Some(Err("starting the pong thread".to_string())));
    }
}
