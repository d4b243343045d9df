//! Replays every kept fuzz input (`tests/data/fuzz/<target>/*`, see
//! docs/FUZZING.md) through the same entry point the fuzz target uses
//! (`fuzz/entries.rs`, shared with `fuzz/fuzz_targets/`): each must return,
//! `Ok` or `Err`, without a panic and within a time limit.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

#[path = "../fuzz/entries.rs"]
mod entries;

/// Longest time one input may take (a debug build; the fuzzer's limit on
/// an optimised build is 10 s).
const LIMIT: Duration = Duration::from_secs(60);

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The kept inputs of `target` (every file but READMEs), sorted.
fn inputs(target: &str) -> Vec<PathBuf> {
    let dir = repo("tests/data/fuzz").join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            !p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("README"))
        })
        .collect();
    files.sort();
    files
}

/// Runs `entry` on every kept input of `target` on its own thread; returns
/// the number of inputs, and fails naming every input that panicked or
/// did not return within [`LIMIT`].
fn replay(target: &str, entry: fn(&[u8])) -> usize {
    let files = inputs(target);
    let mut failures = Vec::new();
    for path in &files {
        let data = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (tx, rx) = mpsc::channel();
        let worker = std::thread::Builder::new()
            .name(format!("{target}:{}", path.display()))
            // the stack of a main thread, where the fuzzer and the binary run
            .stack_size(8 << 20)
            .spawn(move || {
                entry(&data);
                let _ = tx.send(());
            })
            .expect("spawn a replay thread");
        match rx.recv_timeout(LIMIT) {
            Ok(()) => {
                let _ = worker.join();
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                // the sender was dropped without sending: the entry panicked
                let _ = worker.join();
                failures.push(format!("{}: panicked", path.display()));
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                // leave the thread; the test fails anyway
                failures.push(format!("{}: no answer within {LIMIT:?}", path.display()));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{target}: {} of {} kept inputs fail:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
    files.len()
}

fn experiment_config(data: &[u8]) {
    entries::experiment_config(data, &repo("configs"));
}

fn robot_file(data: &[u8]) {
    entries::robot_file(data, &repo("configs/robots"));
}

#[test]
fn experiment_config_inputs_return() {
    let n = replay("experiment_config", experiment_config);
    assert!(n > 0, "tests/data/fuzz/experiment_config/ is empty");
}

#[test]
fn robot_file_inputs_return() {
    let n = replay("robot_file", robot_file);
    assert!(n > 0, "tests/data/fuzz/robot_file/ is empty");
}

#[test]
fn urdf_inputs_return() {
    let n = replay("urdf", entries::urdf);
    assert!(n > 0, "tests/data/fuzz/urdf/ is empty");
}

#[test]
fn mcap_reader_inputs_return() {
    let n = replay("mcap_reader", entries::mcap_reader);
    assert!(n > 0, "tests/data/fuzz/mcap_reader/ is empty");
}

#[test]
fn the_shipped_files_load_through_the_fuzz_entries() {
    // The seeds of the corpora must take the success path of each entry,
    // or the fuzzer starts from errors only.
    let configs = repo("configs");
    for entry in std::fs::read_dir(&configs).expect("configs/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).expect("readable");
            let as_fuzzed = configs.join("fuzz_experiment.toml");
            torqueloop::config::Experiment::from_str(
                &text,
                &as_fuzzed,
                &torqueloop::config::Overrides::default(),
            )
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        }
    }
    let robots = repo("configs/robots");
    for entry in std::fs::read_dir(&robots).expect("configs/robots/") {
        let path = entry.expect("entry").path();
        let text = std::fs::read_to_string(&path).expect("readable");
        let ok = match path.extension().and_then(|e| e.to_str()) {
            Some("toml") => torqueloop::model::robot_file::load_robot_toml_str(
                &text,
                "fuzz.toml",
                &robots,
                "fuzz",
            )
            .map(|_| ()),
            Some("urdf") => torqueloop::model::urdf::load_urdf_str(&text, "fuzz.urdf")
                .and_then(|b| b.build())
                .map(|_| ()),
            _ => continue,
        };
        ok.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}
