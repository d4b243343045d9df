//! torqueloop: a real-time control-loop daemon for robot manipulators.
//!
//! Rooms, each using only the rooms below it (the map, the three processes
//! and one tick's path through the code: `docs/ARCHITECTURE.md`):
//! math — [`model`] robot description, [`dynamics`] rigid-body algorithms,
//! [`sim`] the simulated plant, [`reality`] what a real arm adds to it
//! (link, sensing, actuators, payload changes), [`trajectory`] references, [`control`]
//! control laws; runtime — [`rt`] clock, waits and scheduling, [`ipc`]
//! iceoryx2 transport, [`safety`] watchdog and safe mode, [`log`] the MCAP
//! log, [`config`] experiment files, [`process`] plant, controller, recorder
//! and launcher, [`client`] your own controller for a plant, [`analysis`]
//! and [`jitter`] offline tooling, [`sweep`] studies of many runs, [`cli`] the commands.

pub mod analysis;
pub mod client;
pub mod config;
pub mod control;
pub mod dynamics;
pub mod ipc;
pub mod jitter;
pub mod log;
pub mod model;
pub mod process;
pub mod reality;
pub mod rt;
pub mod safety;
pub mod sim;
pub mod sweep;
pub mod trajectory;

pub mod cli;
