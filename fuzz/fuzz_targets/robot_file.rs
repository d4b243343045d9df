//! Arbitrary bytes as a robot TOML file (see `entries::robot_file`).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../entries.rs"]
mod entries;

fuzz_target!(|data: &[u8]| {
    let robots = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/robots"));
    entries::robot_file(data, robots);
});
