//! The loops that wire the rooms together: plant, controller, the recorder
//! and the [`launcher`] that runs the three as processes; [`live`], the
//! recorder's Foxglove live view.

pub mod core;
pub mod estimates;
pub mod launcher;
pub mod live;
pub mod loops;
pub mod reality;
pub mod recorder;

pub use core::{
    ControllerCore, PlantCore, PlantSetup, Summary, TrackingStats, run_lockstep_in_process,
};
