//! Byte transports of a MAVLink link, named with the `mavlink` crate's connection strings:
//!
//! - `tcpout:HOST:PORT`: TCP client (PX4's simulator interface: the simulator listens on 4560);
//!   retried until the connect timeout, Nagle off.
//! - `tcpin:HOST:PORT`: TCP server, accepts one connection.
//! - `udpin:HOST:PORT`: binds; replies go to the last sender.
//! - `udpout:HOST:PORT`: sends there from an ephemeral port; replies are read from it.
//! - `serial:DEVICE:BAUD`: a serial port, raw 8N1 (e.g. `serial:/dev/ttyUSB0:921600`).
//!
//! The bridge reads bytes itself (rather than through the crate's connections) so that its
//! filter ([`crate::hil::LinkDecoder`]) sees, and counts, every broken frame.

use crate::frame::Framing;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a read blocks before it returns `Ok(None)`, so a reader thread can check its stop
/// flag.
pub const READ_SLICE: Duration = Duration::from_millis(100);

/// The receiving half.
pub trait LinkRead: Send {
    /// `Ok(Some(n))` bytes read, `Ok(None)` nothing within [`READ_SLICE`], `Ok(Some(0))` the peer
    /// closed the link (TCP).
    fn read(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>>;

    /// [`LinkRead::read`], with the sender's address where the link has senders (UDP); a TCP
    /// or serial link has one peer and says `None`.
    fn read_from(&mut self, buf: &mut [u8]) -> io::Result<Option<(usize, Option<SocketAddr>)>> {
        Ok(self.read(buf)?.map(|n| (n, None)))
    }
}

/// The sending half.
pub trait LinkWrite: Send {
    /// Sends `bytes` (one datagram on UDP).
    fn write(&mut self, bytes: &[u8]) -> io::Result<()>;
}

/// An open link: its two halves, its name and how it delivers bytes.
pub struct Link {
    /// The receiving half (a thread of its own reads it).
    pub reader: Box<dyn LinkRead>,
    /// The sending half.
    pub writer: Box<dyn LinkWrite>,
    /// The connection string it was opened with.
    pub name: String,
    /// Datagrams (UDP: each read is one, parsed on its own) or a byte stream.
    pub framing: Framing,
}

fn timed_out(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}

struct TcpRead(TcpStream);
struct TcpWrite(TcpStream);

impl LinkRead for TcpRead {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        match self.0.read(buf) {
            Ok(n) => Ok(Some(n)),
            Err(e) if timed_out(&e) => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl LinkWrite for TcpWrite {
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.0.write_all(bytes)
    }
}

struct UdpRead {
    socket: UdpSocket,
    /// Where replies go (`udpin`: the last sender).
    peer: Option<Arc<Mutex<Option<SocketAddr>>>>,
}
struct UdpWrite {
    socket: UdpSocket,
    peer: Arc<Mutex<Option<SocketAddr>>>,
}

impl LinkRead for UdpRead {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        Ok(self.read_from(buf)?.map(|(n, _)| n))
    }

    fn read_from(&mut self, buf: &mut [u8]) -> io::Result<Option<(usize, Option<SocketAddr>)>> {
        match self.socket.recv_from(buf) {
            Ok((n, from)) => {
                if let Some(p) = &self.peer {
                    *p.lock().unwrap_or_else(|e| e.into_inner()) = Some(from);
                }
                // An empty datagram is not a closed link.
                Ok(if n == 0 { None } else { Some((n, Some(from))) })
            }
            Err(e) if timed_out(&e) => Ok(None),
            // A previous send hit a closed port (ICMP): UDP has no connection to lose.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl LinkWrite for UdpWrite {
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        let to = *self.peer.lock().unwrap_or_else(|e| e.into_inner());
        let Some(to) = to else {
            return Ok(()); // nobody to send to yet
        };
        match self.socket.send_to(bytes, to) {
            Ok(_) => Ok(()),
            // Nobody listening (yet): a ground station may come and go.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e),
        }
    }
}

struct SerialRead(std::fs::File);
struct SerialWrite(std::fs::File);

impl LinkRead for SerialRead {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        match self.0.read(buf) {
            // VMIN = 0, VTIME = 1: zero bytes is the read timeout, not an end.
            Ok(0) => Ok(None),
            Ok(n) => Ok(Some(n)),
            Err(e) if timed_out(&e) => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl LinkWrite for SerialWrite {
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.0.write_all(bytes)
    }
}

fn resolve(addr: &str) -> io::Result<SocketAddr> {
    addr.to_socket_addrs()?
        .next()
        .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "no address"))
}

fn baud_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        3000000 => libc::B3000000,
        _ => return None,
    })
}

fn open_serial(path: &str, baud: u32) -> io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    let speed = baud_constant(baud).ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("unsupported baud rate {baud}"),
        )
    })?;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)?;
    let fd = file.as_raw_fd();
    // SAFETY: termios calls on a descriptor we own; the struct is zeroed then filled by tcgetattr.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 1;
        libc::cfsetispeed(&mut t, speed);
        libc::cfsetospeed(&mut t, speed);
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(file)
}

/// Opens a link; `connect_timeout` bounds how long `tcpout` retries and `tcpin` waits.
pub fn open(spec: &str, connect_timeout: Duration) -> Result<Link, String> {
    open_unless(spec, connect_timeout, || false)
}

/// [`open`], giving up early when `stop()` turns true (checked between connection attempts):
/// a bridge stopped while it waits for its peer ends at once, not after the connect timeout.
/// A link that never connected says so, with the last reason the peer gave.
pub fn open_unless(
    spec: &str,
    connect_timeout: Duration,
    stop: impl Fn() -> bool,
) -> Result<Link, String> {
    let (kind, rest) = spec.split_once(':').ok_or_else(|| {
        format!("link `{spec}`: expected tcpout:, tcpin:, udpin:, udpout: or serial:")
    })?;
    let at = Opening {
        spec,
        connect_timeout,
    };
    let (reader, writer) = match kind {
        "tcpout" => at.tcp_out(rest, stop)?,
        "tcpin" => at.tcp_in(rest, stop)?,
        "udpin" | "udpout" => at.udp(rest, kind == "udpin")?,
        "serial" => at.serial(rest)?,
        other => {
            return Err(format!(
                "link `{spec}`: unknown kind `{other}` (tcpout, tcpin, udpin, udpout, serial)"
            ))
        }
    };
    Ok(Link {
        reader,
        writer,
        name: spec.to_string(),
        framing: if kind.starts_with("udp") {
            Framing::Datagrams
        } else {
            Framing::Stream
        },
    })
}

/// A link being opened: its connection string (what every error names) and connect timeout.
struct Opening<'a> {
    spec: &'a str,
    connect_timeout: Duration,
}

impl Opening<'_> {
    fn err(&self, what: &str, e: io::Error) -> String {
        format!("link `{}`: {what}: {e}", self.spec)
    }

    fn never(&self, why: String, start: Instant) -> String {
        format!(
            "link `{}` never connected: {why} in {:.1} s (connect timeout {:.1} s)",
            self.spec,
            start.elapsed().as_secs_f64(),
            self.connect_timeout.as_secs_f64()
        )
    }

    /// `tcpout:HOST:PORT`: connects, retrying until the connect timeout or `stop()`.
    fn tcp_out(&self, rest: &str, stop: impl Fn() -> bool) -> Result<Halves, String> {
        let addr = resolve(rest).map_err(|e| self.err("bad address", e))?;
        let start = Instant::now();
        let stream = loop {
            match TcpStream::connect_timeout(&addr, Duration::from_millis(500)) {
                Ok(s) => break s,
                Err(e) if start.elapsed() >= self.connect_timeout || stop() => {
                    return Err(self.never(
                        format!("nothing accepted a connection to {addr} (last attempt: {e})"),
                        start,
                    ))
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        };
        tcp_halves(stream).map_err(|e| self.err("socket", e))
    }

    /// `tcpin:ADDR:PORT`: listens and takes the first connection, until the connect timeout
    /// or `stop()`.
    fn tcp_in(&self, rest: &str, stop: impl Fn() -> bool) -> Result<Halves, String> {
        let listener = TcpListener::bind(rest).map_err(|e| self.err("cannot listen", e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| self.err("socket", e))?;
        let start = Instant::now();
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if timed_out(&e) && start.elapsed() < self.connect_timeout && !stop() => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) if timed_out(&e) => {
                    return Err(self.never(format!("nobody connected to {rest}"), start))
                }
                Err(e) => return Err(self.err("no connection", e)),
            }
        };
        stream
            .set_nonblocking(false)
            .map_err(|e| self.err("socket", e))?;
        tcp_halves(stream).map_err(|e| self.err("socket", e))
    }

    /// `udpin:ADDR:PORT` (bound there; answers go to the last sender) or `udpout:HOST:PORT`
    /// (sends there from any port).
    fn udp(&self, rest: &str, inbound: bool) -> Result<Halves, String> {
        let addr = resolve(rest).map_err(|e| self.err("bad address", e))?;
        let socket = if inbound {
            UdpSocket::bind(addr).map_err(|e| self.err("cannot bind", e))?
        } else {
            let any = if addr.is_ipv4() {
                "0.0.0.0:0"
            } else {
                "[::]:0"
            };
            UdpSocket::bind(any).map_err(|e| self.err("cannot bind", e))?
        };
        socket
            .set_read_timeout(Some(READ_SLICE))
            .map_err(|e| self.err("socket", e))?;
        let peer = Arc::new(Mutex::new((!inbound).then_some(addr)));
        let writer = UdpWrite {
            socket: socket.try_clone().map_err(|e| self.err("socket", e))?,
            peer: peer.clone(),
        };
        let reader = UdpRead {
            socket,
            peer: inbound.then_some(peer),
        };
        Ok((Box::new(reader), Box::new(writer)))
    }

    /// `serial:DEVICE:BAUD`.
    fn serial(&self, rest: &str) -> Result<Halves, String> {
        let spec = self.spec;
        let (path, baud) = rest
            .rsplit_once(':')
            .ok_or_else(|| format!("link `{spec}`: expected serial:DEVICE:BAUD"))?;
        let baud: u32 = baud
            .parse()
            .map_err(|_| format!("link `{spec}`: baud rate `{baud}` is not a number"))?;
        let file = open_serial(path, baud).map_err(|e| self.err("cannot open", e))?;
        let w = file.try_clone().map_err(|e| self.err("serial", e))?;
        Ok((Box::new(SerialRead(file)), Box::new(SerialWrite(w))))
    }
}

type Halves = (Box<dyn LinkRead>, Box<dyn LinkWrite>);

fn tcp_halves(stream: TcpStream) -> io::Result<Halves> {
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(READ_SLICE))?;
    let w = stream.try_clone()?;
    Ok((Box::new(TcpRead(stream)), Box::new(TcpWrite(w))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_connection_strings_are_clear_errors() {
        let e = open("carrier-pigeon", Duration::ZERO).err().unwrap();
        assert!(e.contains("expected tcpout:"), "{e}");
        let e = open("tcp:1.2.3.4:5", Duration::ZERO).err().unwrap();
        assert!(e.contains("unknown kind `tcp`"), "{e}");
        let e = open("serial:/dev/null:12", Duration::ZERO).err().unwrap();
        assert!(e.contains("unsupported baud rate 12"), "{e}");
    }

    #[test]
    fn a_peer_that_never_answers_is_a_link_that_never_connected() {
        // A port nothing listens on: bound, then closed.
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let spec = format!("tcpout:127.0.0.1:{port}");
        let e = open(&spec, Duration::from_millis(300)).err().unwrap();
        assert!(e.contains("never connected"), "{e}");
        assert!(
            e.contains(&spec) && e.contains("connect timeout 0.3 s"),
            "{e}"
        );
        let e = open("tcpin:127.0.0.1:0", Duration::from_millis(100))
            .err()
            .unwrap();
        assert!(
            e.contains("never connected") && e.contains("nobody connected"),
            "{e}"
        );
        // Asked to stop, it gives up at once, not at the end of the timeout.
        let started = Instant::now();
        let e = open_unless(&spec, Duration::from_secs(3600), || true)
            .err()
            .unwrap();
        assert!(e.contains("never connected"), "{e}");
        assert!(started.elapsed() < Duration::from_secs(5));
    }

    #[test]
    fn tcp_and_udp_carry_bytes_both_ways() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let server = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut b = [0u8; 3];
            s.read_exact(&mut b).unwrap();
            s.write_all(&b).unwrap();
        });
        let mut link = open(&format!("tcpout:127.0.0.1:{port}"), Duration::from_secs(2)).unwrap();
        link.writer.write(b"abc").unwrap();
        let mut got: Vec<u8> = Vec::new();
        let mut buf = [0u8; 8];
        while got.len() < 3 {
            if let Some(n) = link.reader.read(&mut buf).unwrap() {
                assert!(n > 0);
                got.extend(&buf[..n]);
            }
        }
        assert_eq!(got, b"abc".to_vec());
        server.join().unwrap();

        let echo = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = echo.local_addr().unwrap();
        let mut out = open(&format!("udpout:{addr}"), Duration::ZERO).unwrap();
        out.writer.write(b"xyz").unwrap();
        let mut b = [0u8; 8];
        let (n, from) = echo.recv_from(&mut b).unwrap();
        assert_eq!(&b[..n], b"xyz");
        echo.send_to(b"ok", from).unwrap();
        let mut n = None;
        while n.is_none() {
            n = out.reader.read_from(&mut b).unwrap();
        }
        let (n, sender) = n.unwrap();
        assert_eq!(&b[..n], b"ok");
        assert_eq!(sender, Some(addr), "the sender's address");
    }
}
