//! The Zenoh session of a gateway (and of the benchmark that measures Zenoh alone with the
//! same settings): peer mode, no multicast or gossip scouting, only the given endpoints,
//! the lease of the link (a blocked link closed after it), and mutual TLS when asked for.

use crate::in_words;
use crate::tls::{self, Tls};
use igc_runtime::ipc::Res;

/// What a session is made of.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Endpoints to listen on (`--listen`).
    pub listen: Vec<String>,
    /// Endpoints to connect to (`--connect`).
    pub connect: Vec<String>,
    /// The link counts as lost after this long without a word from the other side, ms.
    pub lease_ms: u64,
    /// Mutual TLS on `tls/` endpoints.
    pub tls: Option<Tls>,
}

/// The Zenoh configuration of `s`; a bad endpoint or certificate is named with its flag.
pub fn config(s: &Settings) -> Res<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: &str, flag: &str| -> Res<()> {
        c.insert_json5(key, value)
            .map_err(|e| format!("{flag} {value}: {}", in_words(&e)).into())
    };
    set(&mut c, "mode", "\"peer\"", "mode")?;
    set(&mut c, "scouting/multicast/enabled", "false", "scouting")?;
    set(&mut c, "scouting/gossip/enabled", "false", "scouting")?;
    // Zenoh's default transport, not its low-latency one: that one writes a put to the socket
    // from the putting thread with no time limit, under the link's lock, so a cable down long
    // enough to fill the socket's buffer holds the lock until TCP gives up, and Zenoh can
    // neither close the link nor tell its loss meanwhile (a vehicle's gateway named an 8 s
    // outage only once the cable was back). The default queues the put for Zenoh's transmit
    // task (about 20 us more at the median over the test's veth pair) and closes a blocked
    // link after `wait_before_close`, below.
    let lease = s.lease_ms.to_string();
    set(&mut c, "transport/link/tx/lease", &lease, "--lease-ms")?;
    // A link that takes nothing for a lease is closed from this side too (Zenoh's default
    // would hold a blocked sender 5 s before it gives the link up and lets it be made again).
    let close_us = (s.lease_ms * 1000).to_string();
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        &close_us,
        "--lease-ms",
    )?;
    // A lost link is tried again soon, and then at least every lease.
    let retry = format!(
        "{{period_init_ms: 100, period_max_ms: {}, period_increase_factor: 2}}",
        s.lease_ms
    );
    set(&mut c, "connect/retry", &retry, "--lease-ms")?;
    tls::check_endpoints(&s.listen, s.tls.is_some(), "--listen")?;
    tls::check_endpoints(&s.connect, s.tls.is_some(), "--connect")?;
    if let Some(tls) = &s.tls {
        tls.check()?;
        for (key, value) in tls.settings() {
            set(&mut c, key, &value, "--tls-ca/--tls-cert/--tls-key")?;
        }
    }
    let listen = serde_json::to_string(&s.listen)?;
    set(&mut c, "listen/endpoints", &listen, "--listen")?;
    let connect = serde_json::to_string(&s.connect)?;
    set(&mut c, "connect/endpoints", &connect, "--connect")?;
    Ok(c)
}
