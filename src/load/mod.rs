//! Load on a quorum, for `chorus bench server`: N robots on real sockets,
//! each sending its state R times a second and timing every mean it gets
//! back, against a `chorus server` (the paper's protocol over TCP) or
//! against an MQTT broker with an aggregator client beside it (what one
//! would build instead: states published to `chorus/state/<i>`, the mean
//! made from them and published to `chorus/mean` at the server's rate).
//!
//! The generator keeps its own cost low so that what is measured is the
//! quorum: one task writes for a batch of robots, never waiting on a
//! socket (a robot whose last state has not left yet skips a state, as an
//! agent keeps only its latest), and one task per robot reads. Ages go
//! into a histogram of a thousand bins a decade, shared by every robot.
//! Every robot runs at one phase, on the cycle, so that every state is one
//! a quorum takes and every mean is honest.

pub mod mqtt;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::TcpStream;

use crate::clock::unix_now;
use crate::protocol::{Frame, Framer, MeanMsg, Message, StateMsg};
use crate::sync::mean::{group_mean, Contribution, MeanRule, TimedState};
use crate::sync::Prediction;

/// Bins a decade in [`AgeHistogram`].
const BINS_PER_DECADE: f64 = 1000.0;
/// The shortest age binned (shorter ones fall in the first bin), s.
const AGE_FLOOR_S: f64 = 1e-6;
/// Decades binned above the floor (to 100 s).
const DECADES: usize = 8;

/// Ages, binned on a log scale (0.23 % wide), shared by every reader.
pub struct AgeHistogram {
    bins: Vec<AtomicU64>,
}

impl Default for AgeHistogram {
    fn default() -> Self {
        Self {
            bins: (0..DECADES * BINS_PER_DECADE as usize + 1)
                .map(|_| AtomicU64::new(0))
                .collect(),
        }
    }
}

impl AgeHistogram {
    /// Counts an age of `age_s` seconds (a negative or a non-finite one in
    /// the first bin, one past 100 s in the last).
    pub fn record(&self, age_s: f64) {
        let k = if age_s > AGE_FLOOR_S {
            ((age_s / AGE_FLOOR_S).log10() * BINS_PER_DECADE) as usize
        } else {
            0
        };
        let k = k.min(self.bins.len() - 1);
        self.bins[k].fetch_add(1, Ordering::Relaxed);
    }

    /// How many ages were counted.
    pub fn count(&self) -> u64 {
        self.bins.iter().map(|b| b.load(Ordering::Relaxed)).sum()
    }

    /// The `q`-quantile (0..=1), as its bin's upper edge, s; `None` when
    /// empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let total = self.count();
        if total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, b) in self.bins.iter().enumerate() {
            seen += b.load(Ordering::Relaxed);
            if seen >= rank {
                return Some(AGE_FLOOR_S * 10f64.powf((k + 1) as f64 / BINS_PER_DECADE));
            }
        }
        None
    }

    /// Empties it.
    pub fn clear(&self) {
        for b in &self.bins {
            b.store(0, Ordering::Relaxed);
        }
    }
}

/// What the robots talk to.
#[derive(Debug, Clone, Copy)]
pub enum Target {
    /// A quorum server, in the paper's protocol.
    Chorus(SocketAddr),
    /// A quorum server, each robot's states and means by datagram
    /// (`protocol::datagram`) beside its connection, as agents send them
    /// where the server's UDP port answers.
    ChorusDatagrams(SocketAddr),
    /// A quorum server, each robot's states by datagram and its means by
    /// the server's multicast group (the server started with
    /// `--multicast` on this group): every socket joins it, and one
    /// datagram a tick counts for each robot of the socket it reaches.
    ChorusMulticast(SocketAddr, std::net::SocketAddrV4),
    /// An MQTT broker; the generator runs the aggregator client beside it,
    /// on a thread of its own.
    Mqtt(SocketAddr),
}

/// How the load runs.
#[derive(Debug, Clone, Copy)]
pub struct LoadConfig {
    /// Robots, one connection each.
    pub robots: usize,
    /// States each robot sends a second.
    pub rate_hz: f64,
    /// Means a second each robot is due (the server's broadcast rate; the
    /// aggregator's for MQTT).
    pub mean_rate_hz: f64,
    /// Seconds between connecting and measuring.
    pub warmup_s: f64,
    /// Seconds measured.
    pub measure_s: f64,
    /// Robots that share one UDP socket when their states go by datagram
    /// (1: each its own, as robots on a network are). The server sends
    /// each robot its own datagram either way; sharing spares the
    /// generator, on the server's cores, a socket's wake-up per datagram.
    pub robots_per_socket: usize,
}

/// What one load measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoadFigures {
    /// Robots asked for.
    pub robots: usize,
    /// Robots connected when the measurement began.
    pub connected: usize,
    /// Seconds measured.
    pub seconds: f64,
    /// Means received over them.
    pub answers: u64,
    /// Of those, the means that came by datagram (to the robot's socket or
    /// by the multicast group).
    pub answers_by_datagram: u64,
    /// Of those, the means that came by the multicast group.
    pub answers_by_group: u64,
    /// Means due over them (robots × mean rate × seconds).
    pub answers_due: f64,
    /// The fewest and the most means a second one robot received.
    pub per_robot_hz: (f64, f64),
    /// Age of a mean when it arrived (its receipt against the time it was
    /// made for), ms: median, 99th percentile, most.
    pub age_ms: (f64, f64, f64),
    /// States sent, and skipped because the robot's last had not left.
    pub states: (u64, u64),
}

struct Shared {
    ages: AgeHistogram,
    answers: Vec<AtomicU64>,
    answers_by_datagram: AtomicU64,
    answers_by_group: AtomicU64,
    measuring: AtomicBool,
    stop: AtomicBool,
    sent: AtomicU64,
    skipped: AtomicU64,
}

impl Shared {
    fn answered(&self, robot: usize, age_s: f64) {
        if self.measuring.load(Ordering::Relaxed) {
            self.ages.record(age_s);
            self.answers[robot].fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Robots written by one task.
const BATCH: usize = 64;
/// Connections opened at once.
const CONNECTING_AT_ONCE: usize = 128;
/// The robots' period, s (their states must be what a quorum at it takes).
const PERIOD_S: f64 = 2.0;

/// The state on the unit cycle at phase ω·t.
fn state_at(t: f64) -> StateMsg {
    let omega = std::f64::consts::TAU / PERIOD_S;
    let (s, c) = (omega * t).sin_cos();
    StateMsg {
        time: t,
        x: c,
        dx: -omega * s,
        y: s,
        dy: omega * c,
    }
}

/// Runs the load on `target` (on a runtime of its own, two workers) and
/// measures it; `on_measure` is called as the measurement begins and ends
/// (for the caller's CPU readings).
pub fn run(target: Target, config: LoadConfig, mut on_measure: impl FnMut(bool)) -> std::io::Result<LoadFigures> {
    let shared = Arc::new(Shared {
        ages: AgeHistogram::default(),
        answers: (0..config.robots).map(|_| AtomicU64::new(0)).collect(),
        answers_by_datagram: AtomicU64::new(0),
        answers_by_group: AtomicU64::new(0),
        measuring: AtomicBool::new(false),
        stop: AtomicBool::new(false),
        sent: AtomicU64::new(0),
        skipped: AtomicU64::new(0),
    });
    // However `run` ends, every task and the aggregator's thread stop.
    let _stop = StopOnDrop(shared.clone());
    let aggregator = match target {
        Target::Mqtt(broker) => Some(start_aggregator(broker, config.mean_rate_hz, shared.clone())?),
        Target::Chorus(_) | Target::ChorusDatagrams(_) | Target::ChorusMulticast(..) => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let connected = rt.block_on(connect_all(target, config, &shared))?;
    std::thread::sleep(Duration::from_secs_f64(config.warmup_s));
    on_measure(true);
    shared.measuring.store(true, Ordering::Relaxed);
    let (sent0, skipped0) = (
        shared.sent.load(Ordering::Relaxed),
        shared.skipped.load(Ordering::Relaxed),
    );
    let started = std::time::Instant::now();
    std::thread::sleep(Duration::from_secs_f64(config.measure_s));
    shared.measuring.store(false, Ordering::Relaxed);
    let seconds = started.elapsed().as_secs_f64();
    let states = (
        shared.sent.load(Ordering::Relaxed) - sent0,
        shared.skipped.load(Ordering::Relaxed) - skipped0,
    );
    on_measure(false);
    shared.stop.store(true, Ordering::Relaxed);
    rt.shutdown_timeout(Duration::from_secs(2));
    if let Some(a) = aggregator {
        let _ = a.join();
    }
    let per_robot: Vec<f64> = connected
        .iter()
        .map(|&i| shared.answers[i].load(Ordering::Relaxed) as f64 / seconds)
        .collect();
    let connected = connected.len();
    let ms = |q: f64| shared.ages.quantile(q).map_or(f64::NAN, |s| s * 1e3);
    Ok(LoadFigures {
        robots: config.robots,
        connected,
        seconds,
        answers: shared.ages.count(),
        answers_by_datagram: shared.answers_by_datagram.load(Ordering::Relaxed),
        answers_by_group: shared.answers_by_group.load(Ordering::Relaxed),
        answers_due: connected as f64 * config.mean_rate_hz * seconds,
        per_robot_hz: (
            per_robot.iter().copied().fold(f64::INFINITY, f64::min),
            per_robot.iter().copied().fold(0.0, f64::max),
        ),
        age_ms: (ms(0.5), ms(0.99), ms(1.0)),
        states,
    })
}

/// Sets `stop` when dropped.
struct StopOnDrop(Arc<Shared>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.stop.store(true, Ordering::Relaxed);
    }
}

/// Connects every robot (a few at a time, each tried thrice), starts its
/// reader, and the writers in batches spread over a send period; returns
/// the robots that connected.
async fn connect_all(target: Target, config: LoadConfig, shared: &Arc<Shared>) -> std::io::Result<Vec<usize>> {
    let addr = match target {
        Target::Chorus(a) | Target::ChorusDatagrams(a) | Target::ChorusMulticast(a, _) | Target::Mqtt(a) => a,
    };
    let mut writers: Vec<(usize, StateWriter)> = Vec::with_capacity(config.robots);
    // The datagram sockets, one to each group of robots_per_socket robots.
    let per_socket = config.robots_per_socket.max(1);
    let mut sockets: HashMap<usize, (Arc<tokio::net::UdpSocket>, Members)> = HashMap::new();
    for chunk_start in (0..config.robots).step_by(CONNECTING_AT_ONCE) {
        let chunk_end = (chunk_start + CONNECTING_AT_ONCE).min(config.robots);
        let tries = (chunk_start..chunk_end).map(|i| async move {
            for _ in 0..3 {
                if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(addr)).await {
                    return Some((i, s));
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            None
        });
        for (i, stream) in futures_join_all(tries).await.into_iter().flatten() {
            let _ = stream.set_nodelay(true);
            let (rd, mut wr) = stream.into_split();
            // A token of 16 bytes, like an agent's, that says which robot.
            let token = format!("{i:032x}");
            let opening = match target {
                Target::Chorus(_) => format!("hello:b{i}:robot:sim;").into_bytes(),
                Target::ChorusDatagrams(_) => format!("hello:b{i}:robot:sim;udp:{token};").into_bytes(),
                Target::ChorusMulticast(..) => format!("hello:b{i}:robot:sim;udp:{token};multicast;").into_bytes(),
                Target::Mqtt(_) => {
                    let mut b = mqtt::connect(&format!("b{i}"));
                    b.extend(mqtt::subscribe(1, "chorus/mean"));
                    b
                }
            };
            if wr.write_all(&opening).await.is_err() {
                continue;
            }
            let s = shared.clone();
            let writer = match target {
                Target::Chorus(_) => {
                    tokio::spawn(read_means(rd, s, i));
                    StateWriter::Stream(wr)
                }
                Target::ChorusDatagrams(_) | Target::ChorusMulticast(..) => {
                    let socket = match sockets.get(&(i / per_socket)) {
                        Some((socket, members)) => {
                            lock(members).push(i);
                            socket.clone()
                        }
                        None => {
                            let group = match target {
                                Target::ChorusMulticast(_, group) => Some(group),
                                _ => None,
                            };
                            let Ok(udp) = robots_socket(addr, group) else {
                                continue;
                            };
                            let udp = Arc::new(udp);
                            let members: Members = Arc::new(Mutex::new(vec![i]));
                            tokio::spawn(read_datagram_means(udp.clone(), members.clone(), s.clone()));
                            sockets.insert(i / per_socket, (udp.clone(), members));
                            udp
                        }
                    };
                    // The connection stays open (its means count until the
                    // server sends them by datagram).
                    tokio::spawn(read_means(rd, s, i));
                    StateWriter::Datagram {
                        socket,
                        token,
                        _connection: wr,
                    }
                }
                Target::Mqtt(_) => {
                    tokio::spawn(read_mqtt_means(rd, s, i));
                    StateWriter::Stream(wr)
                }
            };
            writers.push((i, writer));
        }
    }
    let connected: Vec<usize> = writers.iter().map(|(i, _)| *i).collect();
    let batches = connected.len().div_ceil(BATCH).max(1);
    let period = 1.0 / config.rate_hz;
    let mut k = 0;
    while !writers.is_empty() {
        let batch: Vec<(usize, StateWriter)> = writers.drain(..BATCH.min(writers.len())).collect();
        let offset = Duration::from_secs_f64(period * k as f64 / batches as f64);
        tokio::spawn(write_states(batch, target, period, offset, shared.clone()));
        k += 1;
    }
    Ok(connected)
}

/// Awaits every future of `futures` together.
async fn futures_join_all<T: Send + 'static>(
    futures: impl Iterator<Item = impl std::future::Future<Output = T> + Send + 'static>,
) -> Vec<T> {
    let handles: Vec<_> = futures.map(tokio::spawn).collect();
    let mut out = Vec::with_capacity(handles.len());
    for h in handles {
        if let Ok(v) = h.await {
            out.push(v);
        }
    }
    out
}

/// The robots of one datagram socket.
type Members = Arc<Mutex<Vec<usize>>>;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A socket for robots' datagrams to `server`: on loopback, any port; with
/// a multicast `group`, on the group's port (shared by every such socket)
/// and joined to it on loopback.
fn robots_socket(server: SocketAddr, group: Option<std::net::SocketAddrV4>) -> std::io::Result<tokio::net::UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let socket = Socket::new(Domain::for_address(server), Type::DGRAM, Some(Protocol::UDP))?;
    match group {
        Some(group) => {
            socket.set_reuse_address(true)?;
            #[cfg(unix)]
            socket.set_reuse_port(true)?;
            socket.bind(&std::net::SocketAddrV4::new(std::net::Ipv4Addr::UNSPECIFIED, group.port()).into())?;
            socket.join_multicast_v4(group.ip(), &std::net::Ipv4Addr::LOCALHOST)?;
        }
        None => socket.bind(&SocketAddr::new(server.ip(), 0).into())?,
    }
    socket.set_nonblocking(true)?;
    tokio::net::UdpSocket::from_std(socket.into())
}

/// Where one robot's states go.
enum StateWriter {
    /// On its connection.
    Stream(OwnedWriteHalf),
    /// By datagram to the server's port, in envelopes with its token, on a
    /// socket it may share; its connection held open.
    Datagram {
        socket: Arc<tokio::net::UdpSocket>,
        token: String,
        _connection: OwnedWriteHalf,
    },
}

/// One batch's writer: every period, each robot's state, where its last
/// one has left (by datagram, always: a full buffer loses it).
async fn write_states(
    mut batch: Vec<(usize, StateWriter)>,
    target: Target,
    period_s: f64,
    offset: Duration,
    shared: Arc<Shared>,
) {
    tokio::time::sleep(offset).await;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(period_s));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut pending: Vec<Vec<u8>> = vec![Vec::new(); batch.len()];
    let mut written: Vec<usize> = vec![0; batch.len()];
    let server = match target {
        Target::Chorus(a) | Target::ChorusDatagrams(a) | Target::ChorusMulticast(a, _) | Target::Mqtt(a) => a,
    };
    // The datagrams of robots that share a socket, sent in one call.
    let mut outbox = crate::udp_batch::Outbox::default();
    let mut outbox_socket: Option<Arc<tokio::net::UdpSocket>> = None;
    while !shared.stop.load(Ordering::Relaxed) {
        tick.tick().await;
        let wire = Message::State(state_at(unix_now())).to_wire();
        for (j, (i, writer)) in batch.iter_mut().enumerate() {
            let wr = match writer {
                StateWriter::Stream(wr) => wr,
                StateWriter::Datagram { socket, token, .. } => {
                    if !outbox_socket.as_ref().is_some_and(|s| Arc::ptr_eq(s, socket)) {
                        if let Some(s) = outbox_socket.replace(socket.clone()) {
                            send_states(&s, &mut outbox, &shared).await;
                        }
                    }
                    outbox.push(server, |b| crate::protocol::datagram::seal(token, wire.as_bytes(), b));
                    continue;
                }
            };
            if written[j] < pending[j].len() {
                shared.skipped.fetch_add(1, Ordering::Relaxed);
            } else {
                pending[j].clear();
                written[j] = 0;
                match target {
                    Target::Chorus(_) | Target::ChorusDatagrams(_) | Target::ChorusMulticast(..) => {
                        pending[j].extend_from_slice(wire.as_bytes())
                    }
                    Target::Mqtt(_) => pending[j].extend(mqtt::publish(&format!("chorus/state/{i}"), wire.as_bytes())),
                }
                shared.sent.fetch_add(1, Ordering::Relaxed);
            }
            while written[j] < pending[j].len() {
                match wr.try_write(&pending[j][written[j]..]) {
                    Ok(n) => written[j] += n,
                    Err(_) => break,
                }
            }
        }
        if let Some(s) = &outbox_socket {
            send_states(s, &mut outbox, &shared).await;
        }
    }
}

/// Sends the states held in `outbox` on `socket`, counted as sent or (the
/// kernel refused them) skipped, and empties it.
async fn send_states(socket: &tokio::net::UdpSocket, outbox: &mut crate::udp_batch::Outbox, shared: &Shared) {
    let sent = outbox.send(socket).await;
    shared.sent.fetch_add(sent.sent as u64, Ordering::Relaxed);
    shared.skipped.fetch_add(sent.lost as u64, Ordering::Relaxed);
    outbox.clear();
}

/// One robot's reader of the server's means.
async fn read_means(mut rd: OwnedReadHalf, shared: Arc<Shared>, robot: usize) {
    let mut framer = Framer::from_server();
    let mut buf = vec![0u8; 4096];
    loop {
        let n = match rd.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        let now = unix_now();
        framer.push(&buf[..n], |f| {
            if let Frame::Message(Message::Mean(m)) = f {
                shared.answered(robot, now - m.time);
            }
        });
    }
}

/// The reader of the means that come by datagram to the robots of one
/// socket, each told by its envelope's token (a robot's number in hex); a
/// datagram to the multicast group (its id no robot's number) counts for
/// each of them.
async fn read_datagram_means(socket: Arc<tokio::net::UdpSocket>, members: Members, shared: Arc<Shared>) {
    let mut inbox = crate::udp_batch::Inbox::new(32, crate::protocol::datagram::MAX_ENVELOPE_LEN + 1);
    while !shared.stop.load(Ordering::Relaxed) {
        let read = match socket.readable().await {
            Ok(()) => inbox.recv(&socket),
            Err(e) => Err(e),
        };
        match read {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
            Err(_) => {
                // Refused (the server gone): a pause, not a spin.
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        }
        let now = unix_now();
        for (bytes, _) in inbox.datagrams() {
            let Some((token, body)) = crate::protocol::datagram::open(bytes) else {
                continue;
            };
            let robot = usize::from_str_radix(token, 16)
                .ok()
                .filter(|&r| r < shared.answers.len());
            crate::protocol::datagram::each_message(body, crate::protocol::MAX_SERVER_LINE_LEN, |m| {
                if let Ok(Message::Mean(m)) = m {
                    let robots = match robot {
                        Some(r) => vec![r],
                        None => lock(&members).clone(),
                    };
                    for r in robots {
                        if shared.measuring.load(Ordering::Relaxed) {
                            shared.answers_by_datagram.fetch_add(1, Ordering::Relaxed);
                            if robot.is_none() {
                                shared.answers_by_group.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        shared.answered(r, now - m.time);
                    }
                }
            });
        }
    }
}

/// One robot's reader of the broker's means.
async fn read_mqtt_means(mut rd: OwnedReadHalf, shared: Arc<Shared>, robot: usize) {
    let mut packets = mqtt::PacketReader::default();
    let mut buf = vec![0u8; 4096];
    loop {
        let n = match rd.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        let now = unix_now();
        let read = packets.push(&buf[..n], |p| {
            if let mqtt::Incoming::Publish { payload, .. } = p {
                if let Some(Message::Mean(m)) = parse_one(&payload) {
                    shared.answered(robot, now - m.time);
                }
            }
        });
        if read.is_err() {
            return;
        }
    }
}

/// One message with its `;`.
fn parse_one(bytes: &[u8]) -> Option<Message> {
    Message::parse(bytes.strip_suffix(b";")?).ok()
}

/// The aggregator client, on a thread and a runtime of its own: every
/// robot's latest state from `chorus/state/+`, the mean of the fresh ones
/// carried along the rotation (as the server makes it), published to
/// `chorus/mean` at `rate_hz`.
fn start_aggregator(
    broker: SocketAddr,
    rate_hz: f64,
    shared: Arc<Shared>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let stream = std::net::TcpStream::connect_timeout(&broker, Duration::from_secs(2))?;
    stream.set_nonblocking(true)?;
    std::thread::Builder::new()
        .name("chorus-aggregator".into())
        .spawn(move || {
            rt.block_on(async move {
                let Ok(stream) = TcpStream::from_std(stream) else {
                    return;
                };
                let _ = stream.set_nodelay(true);
                let (mut rd, mut wr) = stream.into_split();
                let mut opening = mqtt::connect("chorus-aggregator");
                opening.extend(mqtt::subscribe(1, "chorus/state/+"));
                if wr.write_all(&opening).await.is_err() {
                    return;
                }
                let states: Arc<Mutex<HashMap<String, TimedState>>> = Arc::default();
                let reader_states = states.clone();
                let reader = tokio::spawn(async move {
                    let mut packets = mqtt::PacketReader::default();
                    let mut buf = vec![0u8; 64 * 1024];
                    loop {
                        let n = match rd.read(&mut buf).await {
                            Ok(0) | Err(_) => return,
                            Ok(n) => n,
                        };
                        let mut latest = reader_states.lock().unwrap_or_else(|e| e.into_inner());
                        let read = packets.push(&buf[..n], |p| {
                            if let mqtt::Incoming::Publish { topic, payload } = p {
                                if let Some(Message::State(s)) = parse_one(&payload) {
                                    latest.insert(topic, s.timed());
                                }
                            }
                        });
                        if read.is_err() {
                            return;
                        }
                    }
                });
                let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                while !shared.stop.load(Ordering::Relaxed) {
                    tick.tick().await;
                    let now = unix_now();
                    let mean = {
                        let latest = states.lock().unwrap_or_else(|e| e.into_inner());
                        group_mean(
                            latest.values().map(|s| Contribution {
                                state: s,
                                stale_s: 1.0,
                                trusted: false,
                            }),
                            now,
                            Prediction::Rotation,
                            MeanRule::default(),
                        )
                    };
                    let msg = MeanMsg {
                        time: now,
                        mx: mean.pos.x,
                        dmx: mean.vel.x,
                        my: mean.pos.y,
                        dmy: mean.vel.y,
                        n: mean.n,
                        kappa: 1.0,
                    };
                    let packet = mqtt::publish("chorus/mean", Message::Mean(msg).to_wire().as_bytes());
                    // A broker that stops reading ends the aggregator.
                    match tokio::time::timeout(Duration::from_secs(2), wr.write_all(&packet)).await {
                        Ok(Ok(())) => {}
                        _ => break,
                    }
                }
                reader.abort();
            });
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sync::Vec2;

    #[test]
    fn the_histogram_s_quantiles_are_within_a_bin() {
        let h = AgeHistogram::default();
        assert_eq!(h.quantile(0.5), None);
        for k in 1..=1000 {
            h.record(f64::from(k) * 1e-3); // 1 … 1000 ms
        }
        h.record(-1.0);
        h.record(f64::NAN);
        h.record(1e9);
        assert_eq!(h.count(), 1003);
        let near = |got: Option<f64>, want: f64| {
            let g = got.expect("a quantile");
            assert!((g / want - 1.0).abs() < 0.005, "{g} against {want}");
        };
        near(h.quantile(0.5), 0.501);
        near(h.quantile(0.99), 0.992);
        near(h.quantile(0.0), AGE_FLOOR_S * 10f64.powf(1.0 / BINS_PER_DECADE));
        near(h.quantile(1.0), 100.0);
        h.clear();
        assert_eq!(h.count(), 0);
    }

    #[test]
    fn every_robot_s_state_is_on_the_cycle_at_the_period() {
        let s = state_at(1_765_670_400.25);
        assert!(crate::sync::plausible::check_state(Vec2::new(s.x, s.y), Vec2::new(s.dx, s.dy)).is_ok());
        assert!(((s.x * s.x + s.y * s.y).sqrt() - 1.0).abs() < 1e-12);
        let omega = (s.x * s.dy - s.y * s.dx) / (s.x * s.x + s.y * s.y);
        assert!((omega - std::f64::consts::TAU / PERIOD_S).abs() < 1e-12);
    }
}
