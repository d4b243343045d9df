//! Arbitrary bytes as a URDF document (see `entries::urdf`).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../entries.rs"]
mod entries;

fuzz_target!(|data: &[u8]| {
    entries::urdf(data);
});
