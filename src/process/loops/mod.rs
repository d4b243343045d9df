//! The plant and controller processes: [`PlantCore`] / [`ControllerCore`]
//! wrapped with iceoryx2 transport, the periodic clock (realtime) or the
//! answer-wait (lockstep), and real-time scheduling.
//!
//! [`PlantLoop`] and [`ControllerLoop`] own a process's ports, core, peer
//! monitor and instruments; their `step` is one tick of the real loop
//! (what `tests/alloc_loop.rs` checks for allocations). [`run_plant`] and
//! [`run_controller`] set up, apply the real-time settings, call `step`
//! until the run is over, and finish. Realtime and lockstep plants differ
//! only in how a tick's command is awaited ([`CommandWait`]).
//!
//! Start-up handshake: the plant publishes state 0 and waits (up to
//! [`STARTUP_TIMEOUT_NS`]) for a command answering it; only then does its
//! clock start, so neither process needs to be started first. Every state
//! carries the plant's [`Handshake`] (experiment, rate, DOF, model
//! fingerprint), which the controller checks before answering.
//!
//! Faults: the plant's watchdog and safe mode live in
//! [`Supervisor`](crate::safety::Supervisor), run by [`PlantCore`]; each
//! loop has a [`PeerMonitor`] thread for iceoryx2 dead-node detection of its
//! peer (off the real-time path; the loop reads one atomic per tick).
//!
//! One file per part: [`policy`] (timeouts, the answer window, wait
//! strategies, monitor intervals, [`LoopOptions`]), [`error`]
//! ([`ProcessError`]), [`instruments`] (per-tick measurements), [`plant`],
//! [`link`] ([`ControllerLink`], the public client's API) and
//! [`controller`].

pub mod controller;
pub mod error;
pub mod instruments;
pub mod link;
pub mod plant;
pub mod policy;

pub use controller::{ControllerLoop, run_controller};
pub use error::ProcessError;
pub use instruments::{ControllerInstruments, PlantInstruments, PlantTick};
pub use link::{ControllerLink, ControllerOutcome, Expect, LinkSetup, Next};
pub use plant::{CommandWait, Offer, PlantLoop, PlantOutcome, run_plant};
pub use policy::{
    Flow, LOCKSTEP_ANSWER_TIMEOUT_NS, LOCKSTEP_SLICE_NS, LoopOptions, NanInjection,
    PLANT_SILENCE_MIN_NS, PLANT_SILENCE_PERIODS, STARTUP_TIMEOUT_NS, answer_window,
    controller_monitor_interval, controller_wait, plant_monitor_interval,
};
