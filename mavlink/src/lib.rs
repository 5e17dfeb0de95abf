//! The MAVLink boundary of the stack: frame conversions (NED/FRD to ENU/FLU), the decoder that
//! turns a peer's byte stream into checked states, the messages the bridge and telemetry send,
//! and the transports (tcp, udp, serial).

pub mod endpoint;
pub mod frame;
pub mod gate;
pub mod hil;
pub mod inbound;
pub mod link;
pub mod px4;
pub mod signing;
pub mod state_filter;
pub mod text;
