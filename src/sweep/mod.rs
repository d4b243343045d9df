//! Studies: many cases of one experiment (`torqueloop sweep`).
//!
//! The pure logic, tested without processes: the sweep file ([`file`]),
//! its seeds ([`rng`]), the cases, their ids and their resolved
//! configurations ([`plan`], [`overrides`]), the run identity of a case
//! ([`identity`]). The process wrapper — running cases as `torqueloop run`
//! children — is [`runner`]; `cli/sweep.rs` parses and prints.
//! The user's guide: `docs/SWEEP.md`.

pub mod casedir;
pub mod error;
pub mod figures;
pub mod file;
pub mod identity;
pub mod manifest;
pub mod overrides;
pub mod plan;
pub mod plots;
pub mod report;
pub mod rng;
pub mod runner;
pub mod shard;
pub mod slurm;
pub mod table;

pub use error::SweepError;
pub use file::{Axis, AxisKind, Distribution, Keep, Study};
pub use plan::{Case, Plan};
