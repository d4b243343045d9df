//! Zero-copy IPC between plant and controller over iceoryx2.
//!
//! * [`messages`]: the POD messages [`StateMsg`] (plant → controller) and
//!   [`CommandMsg`] (controller → plant), their flags, and the [`Peer`]
//!   at either end.
//! * [`names`]: the per-experiment service names and the settings every
//!   process opens the services with.
//! * [`endpoint`]: the [`Endpoint`] that opens the services (after cleaning
//!   up dead nodes) and creates the ports.
//! * [`ports`]: the typed [`Publisher`]s and [`Subscriber`]s (why the data
//!   services are blackboards).
//! * [`monitor`]: the [`PeerMonitor`], dead-node detection of the peer.
//! * [`telemetry`]: every tick to the recorder, off the real-time path.
//! * [`estimate`]: the adaptive laws' parameter estimates, on their own
//!   log service.
//! * [`IpcError`]: what can fail (at setup only).
//! * [`waiting`]: [`WaitOutcome`] and the mechanics of the three
//!   [`WaitStrategy`](crate::rt::WaitStrategy)s.
//! * [`termination`]: [`termination_requested`] for loops that never block.
//!
//! The plant is the clock master: it publishes state `k` at its tick `k`;
//! the controller answers with a command whose `answers_seq = k`.
//!
//! ```
//! use torqueloop::ipc::{CommandMsg, Endpoint, StateMsg, WaitOutcome, state_flags};
//! use torqueloop::rt::{WaitStrategy, now_ns};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // One experiment name per run, so two runs never meet in shared memory.
//! let exp = format!("ipc_doc_{}", std::process::id());
//! // The plant draws the run's id; a controller names it (or, without
//! // `.run(id)`, attaches to the one running run of the experiment).
//! let run = torqueloop::ipc::RunId::random();
//! // The plant (another process in real life): states 0, 1, 2, the last FINAL,
//! // each published after the answer to the one before.
//! let plant = std::thread::spawn({
//!     let exp = exp.clone();
//!     move || -> Result<Vec<f64>, torqueloop::ipc::IpcError> {
//!         let ep = Endpoint::builder(&exp).run(run).node_name("plant").create()?;
//!         let (states, commands) = ep.plant_ports()?;
//!         let mut applied = Vec::new();
//!         for k in 0..3u64 {
//!             let mut s = StateMsg::with_dof(2).expect("2 ≤ MAX_DOF");
//!             s.seq = k;
//!             if k == 2 {
//!                 s.set_flags(state_flags::FINAL);
//!             }
//!             states.publish_now(&s)?;
//!             if let WaitOutcome::Received(c) =
//!                 commands.wait_for_answer_timeout(k, WaitStrategy::Event, 5_000_000_000)
//!             {
//!                 applied.push(c.tau()[0]);
//!             }
//!         }
//!         Ok(applied)
//!     }
//! });
//!
//! // The controller process: answer every state until the final one.
//! let ep = Endpoint::builder(&exp).run(run).node_name("controller").create()?;
//! let (states, commands) = ep.controller_ports()?;
//! loop {
//!     match states.wait_timeout(WaitStrategy::Event, 5_000_000_000) {
//!         WaitOutcome::Received(s) => {
//!             let mut cmd = CommandMsg::answering(&s, now_ns());
//!             cmd.set_tau(&[-(s.seq as f64), 0.0])?; // ... compute the torques ...
//!             commands.publish_now(&cmd)?;
//!             if s.is_final() { break; }
//!         }
//!         WaitOutcome::Timeout => panic!("no state within 5 s"),
//!         WaitOutcome::Terminated => break,
//!     }
//! }
//! assert_eq!(plant.join().unwrap()?, [0.0, -1.0, -2.0]);
//! # Ok(())
//! # }
//! ```

pub mod endpoint;
mod error;
pub mod estimate;
pub mod messages;
pub mod monitor;
pub mod names;
pub mod ports;
pub mod run;
pub mod telemetry;
pub mod termination;
pub mod user;
pub mod waiting;

#[cfg(test)]
mod protocol_doc;
#[cfg(test)]
mod tests;

pub use endpoint::{CleanupReport, Endpoint, EndpointBuilder};
pub use error::{IpcError, SetupCause};
pub use messages::{
    CommandCheck, CommandMsg, DofError, Handshake, MAX_DOF, PROTOCOL_VERSION, Peer, Refusal,
    StateMsg, command_flags, copy_into, copy_out, experiment_hash, state_flags,
};
pub use monitor::PeerMonitor;
pub use names::{ServiceNames, Svc, existing_services, validate_experiment_name};
pub use ports::{
    CommandPublisher, CommandSubscriber, Message, Publisher, StatePublisher, StateSubscriber,
    Subscriber,
};
pub use run::{Nonce, RunId, RunIdentity};
pub use telemetry::{
    ControllerRecord, Overflow, PlantRecord, ReportMsg, TelemetryOptions, TelemetryPipe,
    TelemetrySubscriber,
};
pub use termination::{
    StopToken, install_termination_handler, request_termination, termination_requested,
};
pub use waiting::WaitOutcome;
