//! The entry points of the fuzz targets, shared (through `#[path]`) by
//! `fuzz/fuzz_targets/*.rs` and `tests/fuzz_regressions.rs`, so a kept
//! crash input is replayed exactly as the fuzzer ran it. Every entry must
//! return for every input: `Ok` or `Err` are both fine, a panic, an abort
//! or a hang is a bug.

#![allow(dead_code)]

use std::path::Path;

use torqueloop::analysis::{self, AnalyzeOptions};
use torqueloop::config::{Experiment, Overrides};
use torqueloop::dynamics::{self, Data};
use torqueloop::model::Model;
use torqueloop::model::robot_file::load_robot_toml_str;
use torqueloop::model::urdf::load_urdf_str;

/// Largest model the entries run dynamics on (a fuzzed URDF may have
/// thousands of joints; the loaders must cope, the smoke test need not).
const MAX_SMOKE_DOF: usize = 64;

/// `experiment_config`: the bytes as an experiment file at
/// `<configs>/fuzz_experiment.toml` (so `robot = "robots/panda.toml"`
/// resolves to a shipped robot), through the same parse and validation as
/// `Experiment::load`; on success, the reference and the controller are
/// built as the plant and controller processes do.
pub fn experiment_config(data: &[u8], configs: &Path) {
    let Ok(text) = std::str::from_utf8(data) else {
        return; // `Experiment::load` rejects non-UTF-8 files when reading
    };
    let path = configs.join("fuzz_experiment.toml");
    if let Ok(exp) = Experiment::from_str(text, &path, &Overrides::default()) {
        let _ = exp.reference();
        let _ = exp.build_controller();
    }
}

/// `robot_file`: the bytes as a robot TOML (DH table, or `urdf = …`
/// relative to `robots`), through `load_robot_toml_str` as `load_model`
/// calls it; a loaded model gets a dynamics smoke test.
pub fn robot_file(data: &[u8], robots: &Path) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = load_robot_toml_str(text, "fuzz.toml", robots, "fuzz") {
        smoke(&model);
    }
}

/// `urdf`: the bytes as URDF text through `load_urdf_str` and
/// `ModelBuilder::build`, as `load_model` does for a `.urdf`; a loaded
/// model gets a dynamics smoke test.
pub fn urdf(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = load_urdf_str(text, "fuzz.urdf").and_then(|b| b.build()) {
        smoke(&model);
    }
}

/// `mcap_reader`: the bytes as a run log, through the reader and every CDR
/// view of the torqueloop topics (`reader::fuzz_one`), then through the
/// whole analysis `torqueloop analyze` runs, plot series included. (Effort
/// limits are off: they write the attached robot files to a temporary
/// directory, and their loaders have their own targets.)
pub fn mcap_reader(data: &[u8]) {
    let _ = torqueloop::log::reader::fuzz_one(data);
    let opts = AnalyzeOptions {
        collect_plots: true,
        effort_limits: false,
        ..AnalyzeOptions::default()
    };
    let _ = analysis::analyze_bytes("fuzz.mcap", data, &opts);
}

/// What every command does first with a loaded model: kinematics, mass
/// matrix, gravity and forward dynamics at rest (values may be anything,
/// the calls must not panic).
fn smoke(model: &Model) {
    let n = model.dof();
    if n > MAX_SMOKE_DOF {
        return;
    }
    let mut data = Data::new(model);
    let q = vec![0.0; n];
    dynamics::forward_kinematics(model, &mut data, &q);
    let _ = dynamics::frame_pose(&data, model.ee_frame);
    dynamics::crba(model, &mut data, &q);
    dynamics::gravity(model, &mut data, &q);
    dynamics::aba(model, &mut data, &q, &q, &q);
}
