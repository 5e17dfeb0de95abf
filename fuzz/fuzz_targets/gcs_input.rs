//! The ground-station endpoint's input: datagrams from four senders (the ground station, another
//! system, a spoofer of its ids, anyone), raw or a recipe of frames cut, flagged signed without
//! a signature, replayed, bit-flipped, through the admission, frame reader, budgets, gate (with
//! and without signing) and the endpoint's answers (see `igc_fuzz::gcs_input`).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    igc_fuzz::gcs_input(data);
});
