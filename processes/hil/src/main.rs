//! `igc-hil`: the MAVLink hardware-in-the-loop bridge. It takes the plant's slot in the set (same
//! node and wake-up names, same topics) on the plant's executor: it receives the vehicle state
//! from a simulator or a vehicle over a MAVLink 2 link and publishes it as `state` (or, with
//! `hil.state_filter = "estimator"`, the peer's sensors as `sensors`, for `igc-estimator`), and
//! sends the guarded actuator command back (`HIL_ACTUATOR_CONTROLS` in torque mode,
//! `SET_ATTITUDE_TARGET` in rate mode). Conversions and the input filter are `igc_mavlink::hil`;
//! the protocol is in docs/src/hil.md.
//!
//! - `bridge`: the executor's source (states from the peer, commands to it).
//! - `sensors`: the peer's sensor messages gathered into one sample a `HIL_SENSOR`.
//! - `link`: the transport, the input filter's reader thread, heartbeats to the peer.
//! - `commander`: commands as MAVLink messages.
//! - `lost`: the fail-safe when the link goes silent: no state for `hil.link_timeout_ms` (wall)
//!   is reported (`hil: link lost: ...`), no command derived from the stale state goes out, the
//!   last state is republished at the plant rate with `failsafe::LINK_LOST` for
//!   `hil.give_up_ms`, then the bridge stops the set and exits non-zero.
//! - `report`: the link's counters, on stderr and in `OUT/hil.json`.

mod bridge;
mod commander;
mod link;
mod lost;
mod report;
mod sensors;

use clap::Parser;
use igc_runtime::args::ProcessArgs;
use igc_runtime::executor;
use igc_runtime::ipc::process::PLANT;

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// The MAVLink link: tcpout:HOST:PORT (PX4 simulators listen on 4560), tcpin:HOST:PORT,
    /// udpin:HOST:PORT, udpout:HOST:PORT, serial:DEVICE:BAUD.
    #[arg(long, default_value = "tcpout:127.0.0.1:4560")]
    link: String,
}

fn main() -> std::process::ExitCode {
    let Args { common, link } = Args::parse();
    executor::main_with(PLANT, common, |cx| {
        let bridge = bridge::Bridge::new(cx, &link)?;
        executor::run_plant(cx, bridge)
    })
}
