//! The process layer: what turns a core node into a process. iceoryx2 ports named for the run
//! ([`ipc`]), the arguments every process takes ([`args`]), real-time scheduling and latency
//! histograms ([`timing`]).

#![warn(missing_docs)]

pub mod args;
pub mod error;
pub mod executor;
pub mod heartbeat;
pub mod ipc;
pub mod part;
pub mod run_id;
pub mod signals;
pub mod timing;
