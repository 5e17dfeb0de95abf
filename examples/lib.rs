//! The workspace's examples of the library used from Rust (this crate has no API of its own):
//!
//! - `fly`: a scenario loaded, flown in-process and judged, as `igc sim` does without its files:
//!   `cargo run --release -p igc-examples --example fly -- [SCENARIO] [DURATION_S]`;
//! - `step_inner`: the inner loop (steps 3-4) stepped by hand against the plant, from a tilted
//!   hover back to level: `cargo run --release -p igc-examples --example step_inner`.
#![warn(missing_docs)]
