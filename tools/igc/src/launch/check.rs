//! The launch's arguments, checked once before anything starts (each error names its flag, so
//! that five processes do not each print their own), and the default run id.

use super::{LaunchArgs, PlantKind, Split};
use igc_runtime::args::{check_duration, check_input_timeout, check_run_id};
use igc_runtime::ipc::Res;
use igc_runtime::part::Part;
use std::net::ToSocketAddrs;
use std::path::Path;

/// Every flag the processes or the launcher would otherwise refuse later (the telemetry
/// address after the flight, a bad duration in each process).
pub fn arguments(a: &LaunchArgs) -> Res<()> {
    if a.link.is_some() && a.plant != PlantKind::Hil {
        return Err("--link needs --plant hil".into());
    }
    if let Some(d) = a.duration {
        check_duration(d)?;
    }
    check_input_timeout(a.input_timeout)?;
    if let Some(id) = &a.run_id {
        check_run_id(id).map_err(|why| format!("--run-id {id:?}: {why}"))?;
    }
    if let Some(to) = &a.telemetry {
        link(to).map_err(|why| format!("--telemetry {to}: {why}"))?;
    }
    if let Some(addr) = &a.foxglove {
        live_view(addr).map_err(|why| format!("--foxglove {addr}: {why}"))?;
    }
    if let Some(l) = &a.link {
        link(l).map_err(|why| format!("--link {l}: {why}"))?;
    }
    if let Some(s) = &a.split {
        split(a, s)?;
    }
    Ok(())
}

/// One part of a split set: the flags that belong to the other part refused by name, the run
/// id both parts share, and an endpoint Zenoh can take (`tcp/HOST:PORT`).
fn split(a: &LaunchArgs, s: &Split) -> Res<()> {
    let part = s.part;
    if a.run_id.is_none() {
        return Err(format!(
            "--part {part}: the two parts of a split set share one run id: give the same \
             --run-id ID to both"
        )
        .into());
    }
    let on_ground = |flag: &str| -> Res<()> {
        match part {
            Part::Ground => Ok(()),
            Part::Vehicle => Err(format!(
                "{flag} belongs to the ground part (the recorder and telemetry run there), not \
                 --part vehicle"
            )
            .into()),
        }
    };
    if a.telemetry.is_some() {
        on_ground("--telemetry")?;
    }
    if a.foxglove.is_some() {
        on_ground("--foxglove")?;
    }
    if a.plant == PlantKind::Hil && part != Part::Vehicle {
        return Err("--plant hil belongs to the vehicle part, not --part ground".into());
    }
    for (name, _) in &a.pins {
        if !part.processes().contains(&name.as_str()) {
            return Err(format!(
                "--pin {name}=...: {name} runs in the other part, not --part {part}"
            )
            .into());
        }
    }
    if s.join && part != Part::Ground {
        return Err("--join rejoins a ground part to a running vehicle part: it needs --part ground (the vehicle part is the flight: a new one would start another)".into());
    }
    if let Some(dir) = &s.tls {
        for f in ["ca.pem", "cert.pem", "key.pem"] {
            let path = dir.join(f);
            if !path.is_file() {
                return Err(format!(
                    "--tls {}: no {f} there (the CA, this part's certificate and its key)",
                    dir.display()
                )
                .into());
            }
        }
    }
    zenoh_endpoint(&s.endpoint, s.tls.is_some())
        .map_err(|why| format!("--zenoh {}: {why}", s.endpoint).into())
}

/// `tcp/HOST:PORT`, or with TLS `tls/HOST:PORT`, with an address that resolves.
fn zenoh_endpoint(spec: &str, tls: bool) -> Result<(), String> {
    let (scheme, rest) = spec
        .split_once('/')
        .ok_or("expected tcp/HOST:PORT (or tls/HOST:PORT with --tls)")?;
    match (scheme, tls) {
        ("tcp", false) | ("tls", true) => {}
        ("tcp", true) => return Err("with --tls the link speaks tls/HOST:PORT".into()),
        ("tls", false) => return Err("a tls/ endpoint needs --tls DIR (the certificates)".into()),
        _ => return Err("expected tcp/HOST:PORT (or tls/HOST:PORT with --tls)".into()),
    }
    resolve(rest).map(drop)
}

/// `HOST:PORT` resolved to its first address.
fn resolve(addr: &str) -> Result<std::net::SocketAddr, String> {
    addr.to_socket_addrs()
        .map_err(|e| format!("`{addr}` is not a HOST:PORT address: {e}"))?
        .next()
        .ok_or_else(|| format!("`{addr}` resolves to no address"))
}

/// A MAVLink link as `igc_mavlink::link::open` takes it, checked without opening it (that would
/// connect): its kind, an address that resolves, or a serial device and a numeric baud rate.
fn link(spec: &str) -> Result<(), String> {
    let (kind, rest) = spec.split_once(':').ok_or(
        "expected tcpout:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or \
         serial:DEVICE:BAUD",
    )?;
    match kind {
        "tcpout" | "tcpin" | "udpin" | "udpout" => resolve(rest).map(drop),
        "serial" => {
            let (device, baud) = rest.rsplit_once(':').ok_or("expected serial:DEVICE:BAUD")?;
            baud.parse::<u32>()
                .map_err(|_| format!("baud rate `{baud}` is not a number"))?;
            if !Path::new(device).exists() {
                return Err(format!("no device {device}"));
            }
            Ok(())
        }
        other => Err(format!(
            "unknown kind `{other}` (tcpout, tcpin, udpin, udpout, serial)"
        )),
    }
}

/// The live view's address: one that resolves and can be listened on now (bound and released
/// at once; the recorder binds it again at its start). A port in use stops the launch before
/// any process starts, so a user who asked for a live view never gets a flight without one.
fn live_view(spec: &str) -> Result<(), String> {
    let addr = resolve(spec)?;
    std::net::TcpListener::bind(addr)
        .map(drop)
        .map_err(|e| format!("cannot listen on {addr}: {e}"))
}

/// A run id no other launch picks: the pid alone repeats (every container's launcher can be
/// pid 1, and iceoryx2's names are shared by every pid namespace on the machine), so 32 random
/// bits follow it.
pub fn default_run_id() -> String {
    format!("r{}-{:08x}", std::process::id(), random_u32())
}

fn random_u32() -> u32 {
    let mut bytes = [0u8; 4];
    // SAFETY: getrandom(2) writes at most `bytes.len()` bytes into the array we own.
    let n = unsafe { libc::getrandom(bytes.as_mut_ptr().cast(), bytes.len(), 0) };
    if n == bytes.len() as isize {
        return u32::from_ne_bytes(bytes);
    }
    // No getrandom (an old kernel): the clock's nanoseconds differ between launches too.
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() ^ d.as_secs() as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_are_checked_without_being_opened() {
        assert_eq!(link("udpout:127.0.0.1:14550"), Ok(()));
        assert_eq!(link("tcpout:127.0.0.1:4560"), Ok(()));
        assert!(link("bogus").unwrap_err().contains("expected"));
        assert!(link("127.0.0.1:14550")
            .unwrap_err()
            .contains("unknown kind"));
        assert!(link("udp:127.0.0.1:1")
            .unwrap_err()
            .contains("unknown kind"));
        assert!(link("udpout:127.0.0.1").unwrap_err().contains("HOST:PORT"));
        assert!(link("serial:/dev/null:fast")
            .unwrap_err()
            .contains("baud rate"));
        assert!(link("serial:/no/such/tty:57600")
            .unwrap_err()
            .contains("no device"));
    }

    #[test]
    fn a_live_view_address_in_use_or_malformed_is_refused() {
        assert_eq!(live_view("127.0.0.1:0"), Ok(()));
        assert!(live_view("127.0.0.1").unwrap_err().contains("HOST:PORT"));
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = taken.local_addr().unwrap().to_string();
        let err = live_view(&addr).unwrap_err();
        assert!(
            err.contains("cannot listen on") && err.contains(&addr),
            "{err}"
        );
    }

    #[test]
    fn default_run_ids_are_valid_and_differ() {
        let (a, b) = (default_run_id(), default_run_id());
        assert_ne!(a, b);
        assert_eq!(check_run_id(&a), Ok(()));
        assert!(a.starts_with(&format!("r{}-", std::process::id())), "{a}");
    }
}
