//! The Zenoh session of a gateway (and of the benchmark that measures Zenoh alone with the
//! same settings): peer mode, no multicast or gossip scouting, only the given endpoints,
//! Zenoh's low-latency transport, the lease of the link, and mutual TLS when asked for.

use crate::in_words;
use crate::tls::{self, Tls};
use igc_runtime::ipc::Res;

/// What a session is made of.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Endpoints to listen on (`--listen`) and to connect to (`--connect`).
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// The link counts as lost after this long without a word from the other side, ms.
    pub lease_ms: u64,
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
    // Zenoh's low-latency transport: a put is written to the link by the thread that puts it
    // (the default queues it for Zenoh's transmit task: one more thread to wake on the way,
    // about 20 us at the median over the test's veth pair). It needs Zenoh's QoS off: the
    // two parts exchange one stream each way, in order, and nothing must overtake.
    set(&mut c, "transport/unicast/lowlatency", "true", "lowlatency")?;
    set(
        &mut c,
        "transport/unicast/qos/enabled",
        "false",
        "lowlatency",
    )?;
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
