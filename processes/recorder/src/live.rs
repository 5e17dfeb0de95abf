//! The live view (`--foxglove HOST:PORT`): the channels of `run.mcap`, served while the set
//! flies over the Foxglove WebSocket protocol (`foxglove.websocket.v1`) by the Foxglove SDK's
//! server. Every message the recorder writes to the MCAP file is handed, as the same bytes with
//! the same `log_time` (plant time), to the SDK channel of the same topic and schema; the SDK
//! sends it to the clients subscribed to that topic, and to no one else (a channel no client
//! subscribed to costs one atomic load).
//!
//! Why the SDK serves but does not write `run.mcap`: its MCAP sink numbers each channel's
//! messages itself (1, 2, ...), while `run.mcap` carries the stack's sequence numbers (the
//! recorder's loss accounting and `tests/read_mcap.py` read them, and a restarted recorder's
//! `run.1.mcap` carries them on); it adds a channel to the file only with its first message
//! (a run without obstacles would lose `/scene/obstacles`); and it writes through its own
//! `mcap` version (0.26 against this crate's 0.24) without the spool that keeps the file whole
//! at a kill or a full disk (`files.rs`). So one writer, this crate's, writes the file, and the
//! SDK is only the server.
//!
//! An observer never holds up the recorder, and so never a control loop: `log` only queues.
//! The SDK keeps a queue of [`BACKLOG`] messages per client, and when a client does not read
//! (a stalled socket, a slow network), the oldest queued messages are dropped to make room for
//! the new ones (the SDK counts them for no one; it says `outbox for client ... full` through
//! `tracing`, at most every 30 s). The recorder counts, per topic, what it handed to the server
//! while a client was subscribed (`recorder.json`, `live`), and the clients it saw.

use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use igc_runtime::error::Res;
use serde::Serialize;
use std::collections::BTreeMap;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Messages queued per client before the oldest are dropped: a few seconds of every channel
/// at 1 kHz (about 2300 messages a second), so a client that reads keeps up over loopback or
/// a LAN.
pub const BACKLOG: usize = 8192;

/// One channel as the MCAP file has it: topic, schema name, JSON schema.
pub struct ChannelSpec {
    pub topic: String,
    pub schema_name: String,
    pub schema: Vec<u8>,
}

/// `HOST:PORT` to one socket address; the error says what is wrong, the caller names the flag.
pub fn parse_addr(spec: &str) -> Result<SocketAddr, String> {
    let mut addrs = spec
        .to_socket_addrs()
        .map_err(|e| format!("`{spec}` is not a HOST:PORT address: {e}"))?;
    addrs
        .next()
        .ok_or_else(|| format!("`{spec}` resolves to no address"))
}

/// What the clients did, counted by the server's callbacks (its own threads).
#[derive(Default)]
struct Clients {
    connected: AtomicU64,
    disconnected: AtomicU64,
    subscriptions: AtomicU64,
}

impl ServerListener for Clients {
    fn on_client_connect(&self) {
        self.connected.fetch_add(1, Ordering::Relaxed);
    }
    fn on_client_disconnect(&self) {
        self.disconnected.fetch_add(1, Ordering::Relaxed);
    }
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.subscriptions.fetch_add(1, Ordering::Relaxed);
    }
}

/// `recorder.json`'s `live`: what went to the live view.
#[derive(Debug, Default, Clone, Serialize, serde::Deserialize)]
pub struct LiveReport {
    /// The address served.
    pub addr: String,
    pub clients_connected: u64,
    pub clients_disconnected: u64,
    pub subscriptions: u64,
    /// Messages handed to the server while at least one client was subscribed to the topic
    /// (each subscribed client gets a copy queued, or loses its oldest queued ones).
    pub offered: BTreeMap<String, u64>,
    pub backlog_per_client: usize,
}

/// The running server and its channels, index for index the caller's channel list.
pub struct Live {
    /// Held: the channels and the server live in it.
    _ctx: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    offered: Vec<u64>,
    clients: Arc<Clients>,
    server: Option<foxglove::WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    addr: SocketAddr,
}

impl Live {
    /// Binds `addr` and serves `channels` (advertised to every client at once). A bind that
    /// fails (the port in use, an address not on this machine) is an error naming `--foxglove`
    /// and the address.
    pub fn start(addr: SocketAddr, channels: &[ChannelSpec]) -> Res<Live> {
        // One worker thread, not one per core: on a 2-core machine the recorder is an observer
        // and the control chain keeps the cores.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove-ws")
            .enable_all()
            .build()
            .map_err(|e| format!("--foxglove {addr}: cannot start the server's runtime: {e}"))?;
        // A context of its own: only this server sees these channels.
        let ctx = Context::new();
        let mut raw = Vec::with_capacity(channels.len());
        for c in channels {
            let ch = ChannelBuilder::new(&c.topic)
                .context(&ctx)
                .message_encoding("json")
                .schema(Schema::new(
                    c.schema_name.clone(),
                    "jsonschema",
                    c.schema.clone(),
                ))
                .build_raw()
                .map_err(|e| format!("--foxglove: channel {}: {e}", c.topic))?;
            raw.push(ch);
        }
        let clients = Arc::new(Clients::default());
        let server = WebSocketServer::new()
            .name("igc-recorder")
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .capabilities([Capability::Time])
            .message_backlog_size(BACKLOG)
            .listener(clients.clone())
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| format!("--foxglove {addr}: cannot serve the live view: {e}"))?;
        let addr = SocketAddr::new(addr.ip(), server.port());
        Ok(Live {
            _ctx: ctx,
            offered: vec![0; raw.len()],
            channels: raw,
            clients,
            server: Some(server),
            runtime: Some(runtime),
            addr,
        })
    }

    /// The address served (the port the system chose for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Hands one message to the clients subscribed to channel `i`: queued, never waited for.
    pub fn log(&mut self, i: usize, bytes: &[u8], log_time_ns: u64) {
        let ch = &self.channels[i];
        if ch.has_sinks() {
            ch.log_with_meta(bytes, PartialMetadata::with_log_time(log_time_ns));
            self.offered[i] += 1;
        }
    }

    /// The server's time (plant time, as every `log_time`): the live timeline follows the flight.
    pub fn time(&self, ns: u64) {
        if let Some(s) = &self.server {
            s.broadcast_time(ns);
        }
    }

    pub fn report(&self) -> LiveReport {
        LiveReport {
            addr: self.addr.to_string(),
            clients_connected: self.clients.connected.load(Ordering::Relaxed),
            clients_disconnected: self.clients.disconnected.load(Ordering::Relaxed),
            subscriptions: self.clients.subscriptions.load(Ordering::Relaxed),
            offered: self
                .channels
                .iter()
                .zip(&self.offered)
                .map(|(c, n)| (c.topic().to_string(), *n))
                .collect(),
            backlog_per_client: BACKLOG,
        }
    }

    /// Closes every connection (a client that reads gets its queued messages and a close;
    /// one that does not read is cut after 1 s) and stops the server's thread.
    pub fn stop(&mut self) {
        let (Some(server), Some(runtime)) = (self.server.take(), self.runtime.take()) else {
            return;
        };
        let done = server.stop();
        runtime.block_on(async {
            let _ = tokio::time::timeout(Duration::from_secs(1), done.wait()).await;
        });
        runtime.shutdown_timeout(Duration::from_millis(200));
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_checked_and_a_port_in_use_is_named() {
        assert!(parse_addr("127.0.0.1:8765").is_ok());
        assert!(parse_addr("127.0.0.1").unwrap_err().contains("HOST:PORT"));
        assert!(parse_addr("nowhere.invalid:1").is_err());
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = taken.local_addr().unwrap();
        let err = Live::start(addr, &[]).err().unwrap().to_string();
        assert!(
            err.contains("--foxglove") && err.contains(&addr.to_string()),
            "{err}"
        );
    }
}
