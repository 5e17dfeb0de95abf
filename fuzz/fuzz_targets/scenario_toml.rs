//! Structure-aware: the bytes pick a shipped scenario and a list of edits to its TOML tree
//! (set a value to a hostile number, string or table, remove a key, add an unknown one, grow an
//! array), so that almost every input is valid TOML and reaches validation and the simulation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    igc_fuzz::scenario_toml(data);
});
