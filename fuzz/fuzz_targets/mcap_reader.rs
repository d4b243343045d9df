//! Arbitrary bytes as an MCAP run log (see `entries::mcap_reader`).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../entries.rs"]
mod entries;

fuzz_target!(|data: &[u8]| {
    entries::mcap_reader(data);
});
