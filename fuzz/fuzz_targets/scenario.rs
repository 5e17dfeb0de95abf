//! Arbitrary bytes as a scenario file: if UTF-8, parse and validate; a scenario that passes is
//! built into a simulation and stepped. Never panics; errors name the file.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    igc_fuzz::scenario_bytes(data);
});
