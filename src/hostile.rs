//! Hostile load on a quorum server, and honest robots that measure what it
//! costs them: the pieces of `chorus bench hostile` and of the tests that
//! check the server's limits (docs/security.md).
//!
//! Each attack runs on its own thread until dropped. An [`HonestProbe`] is a
//! robot reduced to what the server sees of one: a hello, a state on the
//! limit cycle at 50 Hz; it records the age of every mean it receives (the
//! receive time less the mean's time stamp, both on this machine's clock,
//! so the server must run on the same machine).

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::clock::unix_now;
use crate::protocol::{ErrorCode, Frame, Framer, Message, StateMsg};
use crate::threads::Stopped;

/// What one probe saw between two [`HonestProbe::take`] calls.
#[derive(Debug, Clone, Default)]
pub struct ProbeLog {
    /// Age of each mean received, s.
    pub ages_s: Vec<f64>,
    /// N of each mean received.
    pub n: Vec<u32>,
    /// Errors the server sent it.
    pub errors: Vec<(ErrorCode, String)>,
}

/// An honest robot on its own thread: says hello as `name`, sends a state
/// on the unit circle at 50 Hz, and logs every mean's age and N.
pub struct HonestProbe {
    log: Arc<Mutex<ProbeLog>>,
    _thread: Stopped,
}

impl HonestProbe {
    /// Connects to `server` as the robot `name`, of period `period_s`.
    pub fn start(server: SocketAddr, name: &str, period_s: f64) -> std::io::Result<Self> {
        let mut stream = TcpStream::connect_timeout(&server, Duration::from_secs(2))?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(Duration::from_millis(5)))?;
        stream.write_all(format!("hello:{name}:robot:sim;").as_bytes())?;
        let log = Arc::new(Mutex::new(ProbeLog::default()));
        let l = log.clone();
        let omega = std::f64::consts::TAU / period_s;
        let thread = Stopped::spawn(format!("probe-{name}"), move |stop| probe_loop(stream, omega, &l, stop))?;
        Ok(Self { log, _thread: thread })
    }

    /// What it saw since the last call.
    pub fn take(&self) -> ProbeLog {
        std::mem::take(&mut *self.log.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

fn probe_loop(mut stream: TcpStream, omega: f64, log: &Mutex<ProbeLog>, stop: &AtomicBool) {
    let mut framer = Framer::from_server();
    let mut buf = [0u8; 8192];
    let mut next_send = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if Instant::now() >= next_send {
            next_send += Duration::from_millis(20);
            let t = unix_now();
            let phi = omega * t;
            let s = StateMsg {
                time: t,
                x: phi.cos(),
                dx: -omega * phi.sin(),
                y: phi.sin(),
                dy: omega * phi.cos(),
            };
            if stream.write_all(Message::State(s).to_wire().as_bytes()).is_err() {
                return;
            }
        }
        match stream.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => {
                let received = unix_now();
                let mut l = log.lock().unwrap_or_else(|e| e.into_inner());
                framer.push(&buf[..n], |f| match f {
                    Frame::Message(Message::Mean(m)) => {
                        l.ages_s.push(received - m.time);
                        l.n.push(m.n);
                    }
                    Frame::Message(Message::Error { code, text }) => l.errors.push((code, text)),
                    _ => {}
                });
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(_) => return,
        }
    }
}

/// The kinds of hostile load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttackKind {
    /// Connections opened until the server refuses them, held open, and
    /// more opened again and again.
    PastCap,
    /// Connections that send one byte a second and never a whole message.
    Slowloris,
    /// Observers that ask for every peer line and for pongs (2 000 pings a
    /// second) and never read, with a 4 KiB receive buffer (a slow-read
    /// attack: the window they offer stays small, so the server's writes
    /// stall soon).
    NonReader,
    /// A hello, then 256-byte lines of junk, 16 kB every millisecond as far
    /// as the socket takes them (and the replies drained, so the flood is
    /// not slowed by its own backlog).
    JunkFlood,
    /// A robot that says hello under an honest robot's name and sends
    /// anti-phase states; when refused, it tries again.
    NameInUse,
    /// A robot that says its datagram token, then floods the server's UDP
    /// port, 16 000 envelopes a second: half with its own token and a lie
    /// in each (a state of x = 1e300), half with tokens nobody said and
    /// a state on the cycle.
    DatagramFlood,
}

impl AttackKind {
    /// Every kind, in the order `chorus bench hostile` runs them.
    pub const ALL: [Self; 6] = [
        Self::PastCap,
        Self::Slowloris,
        Self::NonReader,
        Self::JunkFlood,
        Self::NameInUse,
        Self::DatagramFlood,
    ];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::PastCap => "connections past the cap",
            Self::Slowloris => "slowloris (1 byte/s)",
            Self::NonReader => "observers that never read",
            Self::JunkFlood => "flood of 256-byte junk",
            Self::NameInUse => "a name already in use",
            Self::DatagramFlood => "flood of datagrams: lies, strangers' tokens",
        }
    }
}

/// What an attack achieved, as it saw it.
#[derive(Debug, Default)]
pub struct AttackCounts {
    /// Connections it opened.
    pub opened: AtomicU64,
    /// Connections the server closed (or refused with `server full`).
    pub closed: AtomicU64,
    /// `error:refused:server full` replies.
    pub refused_full: AtomicU64,
    /// `error:name-in-use` replies.
    pub name_in_use: AtomicU64,
    /// Bytes it wrote.
    pub bytes: AtomicU64,
}

/// A hostile client (or many) on its own thread, stopped when dropped.
pub struct Attack {
    /// What it achieved so far.
    pub counts: Arc<AttackCounts>,
    _thread: Stopped,
}

impl Attack {
    /// Starts `kind` against `server`, with `connections` clients where the
    /// kind has many, and `victim` the name it steals for
    /// [`AttackKind::NameInUse`].
    pub fn start(server: SocketAddr, kind: AttackKind, connections: usize, victim: &str) -> std::io::Result<Self> {
        let counts = Arc::new(AttackCounts::default());
        let (c, victim) = (counts.clone(), victim.to_string());
        let thread = Stopped::spawn("attack".into(), move |stop| {
            attack_loop(server, kind, connections, &victim, &c, stop)
        })?;
        Ok(Self {
            counts,
            _thread: thread,
        })
    }
}

/// One hostile connection and what it has read.
struct Hostile {
    stream: TcpStream,
    seen: Vec<u8>,
}

fn connect(server: SocketAddr, counts: &AttackCounts, receive_buffer: Option<usize>) -> Option<Hostile> {
    let stream = match receive_buffer {
        // Set before the connection opens, so that the window it offers
        // stays small.
        Some(bytes) => {
            let socket =
                socket2::Socket::new(socket2::Domain::for_address(server), socket2::Type::STREAM, None).ok()?;
            socket.set_recv_buffer_size(bytes).ok()?;
            socket.connect_timeout(&server.into(), Duration::from_secs(1)).ok()?;
            TcpStream::from(socket)
        }
        None => TcpStream::connect_timeout(&server, Duration::from_secs(1)).ok()?,
    };
    stream.set_nonblocking(true).ok()?;
    counts.opened.fetch_add(1, Ordering::Relaxed);
    Some(Hostile {
        stream,
        seen: Vec::new(),
    })
}

impl Hostile {
    /// Writes what the socket takes now; false once the server has closed it.
    fn send(&mut self, bytes: &[u8], counts: &AttackCounts) -> bool {
        match self.stream.write(bytes) {
            Ok(n) => {
                counts.bytes.fetch_add(n as u64, Ordering::Relaxed);
                true
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => true,
            Err(_) => false,
        }
    }

    /// Reads what has come (keeping the last few kilobytes to look for
    /// replies in); false once the server has closed it.
    fn drain(&mut self) -> bool {
        let mut buf = [0u8; 16384];
        loop {
            match self.stream.read(&mut buf) {
                Ok(0) => return false,
                Ok(n) => {
                    self.seen.extend_from_slice(&buf[..n]);
                    if self.seen.len() > 8192 {
                        self.seen.drain(..self.seen.len() - 4096);
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return true,
                Err(_) => return false,
            }
        }
    }

    fn saw(&mut self, what: &[u8]) -> bool {
        let found = self.seen.windows(what.len()).any(|w| w == what);
        if found {
            self.seen.clear();
        }
        found
    }
}

fn attack_loop(
    server: SocketAddr,
    kind: AttackKind,
    connections: usize,
    victim: &str,
    counts: &AttackCounts,
    stop: &AtomicBool,
) {
    let mut conns: Vec<Hostile> = Vec::new();
    let junk: Vec<u8> = {
        let mut line = vec![b'j'; 255];
        line.push(b';');
        line.repeat(16)
    };
    // The datagram flood's own token, and its socket.
    const FLOOD_TOKEN: &str = "deadbeefdeadbeefdeadbeefdeadbeef";
    let udp = (kind == AttackKind::DatagramFlood)
        .then(|| {
            let any: SocketAddr = if server.is_ipv6() {
                (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
            } else {
                (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
            };
            let socket = std::net::UdpSocket::bind(any).ok()?;
            socket.connect(server).ok()?;
            Some(socket)
        })
        .flatten();
    let mut tick = 0u64;
    while !stop.load(Ordering::Relaxed) {
        tick += 1;
        // Keep the number of clients up: the server closes some.
        let want = match kind {
            AttackKind::JunkFlood | AttackKind::NameInUse | AttackKind::DatagramFlood => 1,
            _ => connections,
        };
        // At most 5 new connections a turn (500 a second).
        let mut tries = 0;
        while conns.len() < want && tries < 5 && !stop.load(Ordering::Relaxed) {
            tries += 1;
            let small = (kind == AttackKind::NonReader).then_some(4096);
            let Some(mut c) = connect(server, counts, small) else {
                break;
            };
            let hello = match kind {
                AttackKind::NonReader => format!("hello:nr{}:observer:none;watch;", conns.len()),
                AttackKind::NameInUse => format!("hello:{victim}:robot:sim;"),
                // A hello first, so that it is not closed as a connection
                // that never takes part: only the message budget holds it.
                AttackKind::JunkFlood => "hello:junk:robot:sim;".into(),
                AttackKind::DatagramFlood => format!("hello:flood:robot:sim;udp:{FLOOD_TOKEN};"),
                _ => String::new(),
            };
            c.send(hello.as_bytes(), counts);
            conns.push(c);
        }
        let mut keep = Vec::with_capacity(conns.len());
        for mut c in conns.drain(..) {
            let alive = match kind {
                AttackKind::PastCap => {
                    let alive = c.drain();
                    if c.saw(b"server full") {
                        counts.refused_full.fetch_add(1, Ordering::Relaxed);
                        false
                    } else {
                        // Held open, saying hello once in a while so that it
                        // is no slowloris.
                        alive && (tick % 50 != 0 || c.send(b"ping:1;", counts))
                    }
                }
                // One byte a second (the loop turns every 10 ms).
                AttackKind::Slowloris => (tick % 100 != 0 || c.send(b"7", counts)) && c.drain(),
                // Pings that ask for pongs, never a read: the write fails
                // once the server has closed it.
                AttackKind::NonReader => c.send(&b"ping:1;".repeat(20), counts),
                AttackKind::JunkFlood => c.send(&junk, counts) && c.drain(),
                AttackKind::DatagramFlood => {
                    if let Some(udp) = &udp {
                        let t = unix_now();
                        let (s, co) = (std::f64::consts::PI * t).sin_cos();
                        let pi = std::f64::consts::PI;
                        for k in 0..16u64 {
                            let envelope = if k % 2 == 0 {
                                format!("dgram:{FLOOD_TOKEN};{t}:1e300:0:0:3.14;")
                            } else {
                                format!("dgram:{:032x};{t}:{co}:{}:{s}:{};", tick * 16 + k, -pi * s, pi * co)
                            };
                            if udp.send(envelope.as_bytes()).is_ok() {
                                counts.bytes.fetch_add(envelope.len() as u64, Ordering::Relaxed);
                            }
                        }
                    }
                    c.drain()
                }
                AttackKind::NameInUse => {
                    let t = unix_now();
                    let phi = std::f64::consts::PI * t + std::f64::consts::PI;
                    let pi = std::f64::consts::PI;
                    let line = format!(
                        "{t}:{}:{}:{}:{};",
                        phi.cos(),
                        -pi * phi.sin(),
                        phi.sin(),
                        pi * phi.cos()
                    );
                    let alive = (tick % 2 != 0 || c.send(line.as_bytes(), counts)) && c.drain();
                    if c.saw(b"error:name-in-use") {
                        counts.name_in_use.fetch_add(1, Ordering::Relaxed);
                        // Try again, as a robot would.
                        c.send(format!("hello:{victim}:robot:sim;").as_bytes(), counts)
                    } else {
                        alive
                    }
                }
            };
            if alive {
                keep.push(c);
            } else {
                counts.closed.fetch_add(1, Ordering::Relaxed);
            }
        }
        conns = keep;
        // The flood offers 16 kB a millisecond (16 MB/s, 64 000 lines a
        // second, 32 times the server's budget) without spinning a core,
        // which on a small machine would starve everyone, attack or not.
        std::thread::sleep(Duration::from_millis(
            if matches!(kind, AttackKind::JunkFlood | AttackKind::DatagramFlood) {
                1
            } else {
                10
            },
        ));
    }
}

/// The server's resident memory, KiB (Linux: /proc/PID/status).
pub fn resident_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The `q`-quantile (0..=1) of `values`, by nearest rank; `None` if empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.99), Some(99.0));
        assert_eq!(quantile(&v, 0.5), Some(50.0));
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.0), Some(1.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
