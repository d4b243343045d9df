//! Zero-copy IPC between plant and controller over iceoryx2.
//!
//! * [`messages`]: the POD messages [`StateMsg`] (plant → controller) and
//!   [`CommandMsg`] (controller → plant) and their flags.
//! * [`services`]: per-experiment service names, the [`Endpoint`] that opens
//!   them, and the typed publishers/subscribers.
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

pub mod messages;
pub mod services;
pub mod telemetry;
pub mod termination;
pub mod waiting;

#[cfg(test)]
mod tests;

pub use messages::{
    CommandMsg, DofError, Handshake, MAX_DOF, StateMsg, command_flags, copy_into, copy_out,
    experiment_hash, state_flags,
};
pub use services::{
    CleanupReport, CommandPublisher, CommandSubscriber, Endpoint, EndpointBuilder, IpcError, Peer,
    PeerMonitor, ServiceNames, StatePublisher, StateSubscriber, existing_services,
    validate_experiment_name,
};
pub use telemetry::{
    ControllerRecord, Overflow, PlantRecord, ReportMsg, Source, TelemetryOptions, TelemetryPipe,
    TelemetrySubscriber,
};
pub use termination::{
    StopToken, install_termination_handler, request_termination, termination_requested,
};
pub use waiting::WaitOutcome;
