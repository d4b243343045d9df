//! Arbitrary bytes as an experiment file (see `entries::experiment_config`).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../entries.rs"]
mod entries;

fuzz_target!(|data: &[u8]| {
    let configs = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs"));
    entries::experiment_config(data, configs);
});
