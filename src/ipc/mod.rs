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
//! ```no_run
//! use torqueloop::ipc::{Endpoint, WaitOutcome, CommandMsg};
//! use torqueloop::rt::{WaitStrategy, now_ns};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // controller process
//! let ep = Endpoint::builder("demo").node_name("controller").create()?;
//! let (states, commands) = ep.controller_ports()?;
//! loop {
//!     match states.wait_timeout(WaitStrategy::Event, 1_000_000_000) {
//!         WaitOutcome::Received(s) => {
//!             let mut cmd = CommandMsg::answering(&s, now_ns());
//!             // ... compute cmd.tau ...
//!             commands.publish_now(&cmd)?;
//!             if s.is_final() { break; }
//!         }
//!         WaitOutcome::Timeout => continue,
//!         WaitOutcome::Terminated => break,
//!     }
//! }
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
pub mod telemetry;
pub mod termination;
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
pub use telemetry::{
    ControllerRecord, Overflow, PlantRecord, ReportMsg, TelemetryOptions, TelemetryPipe,
    TelemetrySubscriber,
};
pub use termination::{
    StopToken, install_termination_handler, request_termination, termination_requested,
};
pub use waiting::WaitOutcome;
