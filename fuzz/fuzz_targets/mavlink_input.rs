//! The MAVLink bridge's input: raw link bytes, or a recipe of valid frames with mutations, pushed
//! through `igc_mavlink::hil::LinkDecoder` in chunks. Never panics; what it accepts is finite and in
//! order (see `igc_fuzz::mavlink_input`).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    igc_fuzz::mavlink_input(data);
});
