//! The MAVLink boundary of the stack, by concern:
//!
//! - [`frame`]: the one byte path: frames scanned, checked, decoded and written;
//! - [`hil`]: the hardware-in-the-loop bridge's side: frame conversions (NED/FRD to ENU/FLU),
//!   the state and command messages, and the decoder that turns a peer's bytes into checked
//!   states; [`px4`] (PX4's motor order and thrust curve) and [`state_filter`] serve it;
//! - [`endpoint`]: the ground-station endpoint of `igc-gcs` (modes, telemetry, parameters, FTP),
//!   behind [`inbound`] (budgets) and [`gate`] (who may change the vehicle, with [`signing`]);
//!   [`text`] fits its `STATUSTEXT`s;
//! - [`link`]: the transports (tcp, udp, serial).

#![warn(missing_docs)]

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
