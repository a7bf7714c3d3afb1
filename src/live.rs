//! A live quorum in this process, for the studio and the demo: an embedded
//! server, simulated robots (the real agent on loopback), a watcher that
//! follows the server's peer stream, and the operator's κ command. All
//! network work runs on threads of their own; callers only read snapshots.

use std::io::{Read as _, Write as _};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::clock::unix_now;
use crate::protocol::auth::ShowKey;
use crate::protocol::datagram::{PingLedger, MAX_DATAGRAM_LEN, PONG_WAIT_S};
use crate::protocol::{Drives, Frame, Framer, MeanMsg, Message, PeerMsg, Role};
use crate::quorum::{self, ServerConfig};
use crate::robot::{self, RobotConfig};
use crate::sync::clock_offset::{
    OffsetEstimate, OffsetEstimator, PingPath, PingSample, BURST_INTERVAL_S, DATAGRAM_PING_INTERVAL_S, PING_BURST,
    PING_INTERVAL_S,
};

/// A quorum server on a free loopback port, stopped when dropped.
pub struct EmbeddedServer {
    /// Where it listens.
    pub addr: SocketAddr,
    _thread: crate::threads::Stopped,
}

impl EmbeddedServer {
    /// Starts the server on 127.0.0.1 (port chosen by the system).
    pub fn start(config: ServerConfig) -> std::io::Result<Self> {
        Self::start_on(config, SocketAddr::from(([127, 0, 0, 1], 0)))
    }

    /// Starts the server listening on `listen` (port 0: chosen by the
    /// system); an address in use is an error that names it.
    pub fn start_on(config: ServerConfig, listen: SocketAddr) -> std::io::Result<Self> {
        config
            .validate()
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let (tx, rx) = std::sync::mpsc::channel::<std::io::Result<SocketAddr>>();
        let thread = crate::threads::Stopped::spawn("chorus-server".into(), move |flag| {
            let rt = match tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = tx.send(Err(e));
                    return;
                }
            };
            rt.block_on(async {
                let listener = match quorum::Listeners::bind(listen).await {
                    Ok(l) => l,
                    Err(e) => {
                        let _ = tx.send(Err(std::io::Error::new(
                            e.kind(),
                            format!("listening on {listen}: {e}"),
                        )));
                        return;
                    }
                };
                let _ = tx.send(listener.local_addr());
                let until_stopped = async {
                    while !flag.load(Ordering::Relaxed) {
                        tokio::time::sleep(Duration::from_millis(50)).await;
                    }
                };
                if let Err(e) = quorum::run(listener, config, until_stopped).await {
                    tracing::error!("embedded server: {e}");
                }
            });
        })?;
        let addr = rx
            .recv()
            .map_err(|_| std::io::Error::other("the embedded server thread ended before it listened"))??;
        Ok(Self { addr, _thread: thread })
    }
}

/// An agent on a thread of its own, told to stop when dropped. Dropping it
/// returns at once: the UI thread that removes a robot never waits for its
/// network thread (which may be in a reconnect backoff); the agent's threads
/// end by themselves.
struct AgentThread {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl AgentThread {
    /// Runs `agent` (given the stop flag) on a thread named `name`.
    fn spawn(name: String, agent: impl FnOnce(Arc<AtomicBool>) + Send + 'static) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new().name(name).spawn(move || agent(flag))?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for AgentThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        drop(self.thread.take());
    }
}

/// One simulated robot: the robot agent itself, on its own threads.
pub struct SimRobot {
    /// Its name.
    pub name: String,
    _agent: AgentThread,
}

impl SimRobot {
    /// Starts an agent named `name` against `server`, joining through the
    /// paper's initialization (or, with `initial_phase`, at that phase).
    /// `key` is what its role proves: the show key, or for a leader the
    /// leader key.
    pub fn start(
        server: SocketAddr,
        name: &str,
        period_s: f64,
        leader: bool,
        initial_phase: Option<f64>,
        key: Option<ShowKey>,
    ) -> std::io::Result<Self> {
        let (show_key, leader_key) = if leader { (None, key) } else { (key, None) };
        let config = RobotConfig {
            server: server.to_string(),
            name: name.to_string(),
            period_s,
            leader,
            initial_phase: initial_phase.unwrap_or(0.0),
            join: initial_phase.is_none() && !leader,
            drives: Drives::Sim,
            show_key,
            leader_key,
            ..RobotConfig::default()
        };
        let label = name.to_string();
        let agent = AgentThread::spawn(format!("chorus-{name}"), move |stop| {
            if let Err(e) = robot::run(config, stop) {
                tracing::warn!(robot = %label, "simulated robot stopped: {e:#}");
            }
        })?;
        Ok(Self {
            name: name.to_string(),
            _agent: agent,
        })
    }
}

/// The music's leader: the robot agent reading its state off a playback
/// clock, on its own threads; stopped (without waiting) when dropped.
pub struct LeaderAgent {
    _agent: AgentThread,
}

impl LeaderAgent {
    /// Starts the leader named `name`, of period `period_s`, against
    /// `server`, proving `leader_key` where the server asks.
    pub fn start(
        server: SocketAddr,
        name: &str,
        period_s: f64,
        clock: Arc<dyn crate::music::playback::MusicClock>,
        leader_key: Option<ShowKey>,
    ) -> std::io::Result<Self> {
        let leader = crate::music::leader::MusicLeader::new(period_s).ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("the leader's period must be positive, not {period_s}"),
            )
        })?;
        Self::start_on(server, name, leader, clock, leader_key)
    }

    /// Starts the leader named `name` reading `clock` through `leader` (a
    /// beat map, whose speed it shares as the tempo moves).
    pub fn start_on(
        server: SocketAddr,
        name: &str,
        leader: crate::music::leader::MusicLeader,
        clock: Arc<dyn crate::music::playback::MusicClock>,
        leader_key: Option<ShowKey>,
    ) -> std::io::Result<Self> {
        let config = RobotConfig {
            server: server.to_string(),
            name: name.to_string(),
            period_s: leader.period_s(),
            drives: Drives::None,
            leader_key,
            ..RobotConfig::default()
        };
        let agent = AgentThread::spawn("chorus-leader".into(), move |stop| {
            if let Err(e) = robot::run_music_leader_on(config, stop, clock, leader) {
                tracing::warn!("the music leader stopped: {e:#}");
            }
        })?;
        Ok(Self { _agent: agent })
    }
}

/// What the watcher saw last: one broadcast's peers and mean.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Snapshot {
    /// Every participant with a state.
    pub peers: Vec<PeerMsg>,
    /// Every connection whose states the server refused, with how many.
    pub refused: Vec<crate::protocol::RefusedMsg>,
    /// The mean that closed the broadcast.
    pub mean: Option<MeanMsg>,
    /// Local clock when it arrived.
    pub received_at: f64,
    /// Seconds between the last two broadcasts.
    pub interval_s: Option<f64>,
    /// Whether the watcher is connected.
    pub connected: bool,
    /// The watcher's own clock against the server's, measured with ping and
    /// pong as a robot measures its own (`None` before the first pong).
    pub clock: Option<OffsetEstimate>,
    /// How its pings travel: as datagrams where the server answers them,
    /// else on the connection.
    pub clock_path: PingPath,
    /// The emergency stop, while the server says it holds: since when
    /// (server clock) and by which operator.
    pub halt: Option<(f64, String)>,
    /// Where the show stands, once the operator has cued it.
    pub show: Option<crate::protocol::ShowCue>,
    /// What each real robot said of its body, by its connection's id (as
    /// in its peer line).
    pub telemetry: Vec<(u64, crate::protocol::Telemetry)>,
    /// The robot asked to show itself, and until when (server time).
    pub blink: Option<(String, f64)>,
    /// The latest operator command the server honoured: when (server
    /// time), by whom, what (`kappa=2.5`, `estop`, `cue-start`, …).
    pub last_command: Option<(f64, String, String)>,
}

impl Snapshot {
    /// Local time `local` on the server's clock, as far as the watcher
    /// knows it (the local time itself before the first pong): the time to
    /// read every state's and mean's timestamp against.
    pub fn server_time(&self, local: f64) -> f64 {
        self.clock.map_or(local, |e| e.server_time(local))
    }
}

/// A local clock, seconds on the Unix time line as this machine reads it.
pub type LocalClock = Arc<dyn Fn() -> f64 + Send + Sync>;

/// Follows a server's peer stream (`hello` as an observer, then `watch`),
/// reconnecting when the server goes away.
pub struct Watcher {
    state: Arc<Mutex<Snapshot>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Watcher {
    /// Starts watching `server` under `name`.
    pub fn start(server: SocketAddr, name: &str, show_key: Option<ShowKey>) -> std::io::Result<Self> {
        Self::start_on(server, name, show_key, Arc::new(unix_now))
    }

    /// Starts watching with `local` as this machine's clock (a test shifts
    /// it; the studio uses the system's).
    pub fn start_on(
        server: SocketAddr,
        name: &str,
        show_key: Option<ShowKey>,
        local: LocalClock,
    ) -> std::io::Result<Self> {
        let state = Arc::new(Mutex::new(Snapshot::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (st, flag, name) = (state.clone(), stop.clone(), name.to_string());
        let thread = std::thread::Builder::new().name("chorus-watch".into()).spawn(move || {
            // The clocks outlive a connection: the estimate carries over.
            let clock = Arc::new(Mutex::new(OffsetEstimator::default()));
            while !flag.load(Ordering::Relaxed) {
                let watch = Watch {
                    server,
                    name: &name,
                    key: show_key.as_ref(),
                    local: &local,
                };
                if let Err(e) = watch.run(&st, &flag, &clock) {
                    tracing::debug!("watcher: {e}");
                }
                lock(&st).connected = false;
                std::thread::sleep(Duration::from_millis(250));
            }
        })?;
        Ok(Self {
            state,
            stop,
            thread: Some(thread),
        })
    }

    /// The latest broadcast seen.
    pub fn snapshot(&self) -> Snapshot {
        lock(&self.state).clone()
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn lock(m: &Mutex<Snapshot>) -> std::sync::MutexGuard<'_, Snapshot> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// One connection of the watcher.
struct Watch<'a> {
    server: SocketAddr,
    name: &'a str,
    key: Option<&'a ShowKey>,
    local: &'a LocalClock,
}

/// A watcher's clock pings as datagrams, on a thread of their own so that
/// each pong is timed the moment it comes (the watcher's loop waits on its
/// connection); stopped and joined when dropped.
struct WatchPings {
    /// Whether a pong has come back (the connection's pings then stop).
    answered: Arc<AtomicBool>,
    _thread: crate::threads::Stopped,
}

impl WatchPings {
    /// Pings the server behind `stream` from its own address, feeding
    /// `clock`; `None` where no socket or token is to be had.
    fn start(stream: &TcpStream, local: LocalClock, clock: Arc<Mutex<OffsetEstimator>>) -> Option<Self> {
        let (mut bind_to, peer) = (stream.local_addr().ok()?, stream.peer_addr().ok()?);
        bind_to.set_port(0);
        let socket = std::net::UdpSocket::bind(bind_to).ok()?;
        socket.connect(peer).ok()?;
        let mut ledger = PingLedger::new(crate::protocol::auth::fresh_nonce().ok()?);
        let answered = Arc::new(AtomicBool::new(false));
        let heard = answered.clone();
        let thread = crate::threads::Stopped::spawn("chorus-watch-pings".into(), move |flag| {
            let beat = Duration::from_secs_f64(DATAGRAM_PING_INTERVAL_S);
            let mut buf = [0u8; MAX_DATAGRAM_LEN + 1];
            let (mut next, mut last_answer) = (std::time::Instant::now(), std::time::Instant::now());
            while !flag.load(Ordering::Relaxed) {
                let at = std::time::Instant::now();
                if at >= next {
                    let _ = socket.send(ledger.ping(local()).as_bytes());
                    next = (next + beat).max(at);
                }
                let wait = next.saturating_duration_since(at).max(Duration::from_millis(1));
                if socket.set_read_timeout(Some(wait)).is_err() {
                    return;
                }
                if let Ok(n) = socket.recv(&mut buf) {
                    let received = local();
                    if let Some(sample) = ledger.accept(&buf[..n], received) {
                        last_answer = std::time::Instant::now();
                        let mut c = clock.lock().unwrap_or_else(|e| e.into_inner());
                        if !heard.swap(true, Ordering::Relaxed) {
                            c.switch_path(PingPath::Datagram);
                        }
                        c.add(sample);
                    }
                }
                if last_answer.elapsed() > Duration::from_secs_f64(PONG_WAIT_S) {
                    tracing::debug!("watcher: no datagram pong in {PONG_WAIT_S} s: pinging on the connection");
                    // Back to the stream whatever the path was (an
                    // earlier connection's datagrams, too).
                    heard.store(false, Ordering::Relaxed);
                    clock
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .switch_path(PingPath::Stream);
                    return;
                }
            }
        })
        .ok()?;
        Some(Self {
            answered,
            _thread: thread,
        })
    }
}

impl Watch<'_> {
    /// Watches until the connection ends or `stop`; pings as a robot does
    /// (fifty a second as datagrams where the server answers them, else a
    /// burst and then [`PING_INTERVAL_S`] on the connection) so that
    /// `clock` follows the server's clock.
    fn run(
        &self,
        state: &Mutex<Snapshot>,
        stop: &AtomicBool,
        clock: &Arc<Mutex<OffsetEstimator>>,
    ) -> std::io::Result<()> {
        let now = || (self.local)();
        let mut stream = TcpStream::connect_timeout(&self.server, Duration::from_secs(1))?;
        let datagrams = WatchPings::start(&stream, self.local.clone(), clock.clone());
        if datagrams.is_none() {
            clock
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .switch_path(PingPath::Stream);
        }
        let on_stream = || !datagrams.as_ref().is_some_and(|d| d.answered.load(Ordering::Relaxed));
        // Woken at the pings' beat at least.
        stream.set_read_timeout(Some(Duration::from_secs_f64(BURST_INTERVAL_S)))?;
        stream.write_all(format!("hello:{}:observer:none;watch;", self.name).as_bytes())?;
        lock(state).connected = true;
        let mut framer = Framer::from_server();
        let mut buf = [0u8; 16 * 1024];
        let mut peers = Vec::new();
        let mut refused = Vec::new();
        let mut bodies = Vec::new();
        let (mut pings, mut last_ping) = (0usize, f64::NEG_INFINITY);
        // The halt rides after the mean of every broadcast while it holds:
        // a broadcast without one (seen at the next mean, so that a read
        // that ends between a mean and its halt counts for nothing) is the
        // release.
        let (mut halt_in_frame, mut means_seen) = (false, 0u64);
        // What each robot last said of its body (sent about once a second),
        // and when it came.
        let mut known_bodies: std::collections::BTreeMap<u64, (crate::protocol::Telemetry, f64)> =
            std::collections::BTreeMap::new();
        while !stop.load(Ordering::Relaxed) {
            let local = now();
            let interval = if pings < PING_BURST {
                BURST_INTERVAL_S
            } else {
                PING_INTERVAL_S
            };
            if on_stream() && local - last_ping >= interval - 0.005 {
                pings += 1;
                last_ping = local;
                stream.write_all(Message::Ping { t: local }.to_wire().as_bytes())?;
            }
            let n = match stream.read(&mut buf) {
                Ok(0) => return Ok(()),
                Ok(n) => n,
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
                Err(e) => return Err(e),
            };
            let received = now();
            let mut means = Vec::new();
            let mut challenge = None;
            let mut halt: Option<Option<(f64, String)>> = None;
            let mut show = None;
            let mut blink = None;
            let mut command = None;
            framer.push(&buf[..n], |f| match f {
                Frame::Message(Message::Halt { time, by }) => {
                    halt_in_frame = true;
                    halt = Some(Some((time, by)));
                }
                Frame::Message(Message::Show(c)) => show = Some(c),
                Frame::Message(Message::Peer(p)) => peers.push(*p),
                Frame::Message(Message::Refused(r)) => refused.push(r),
                Frame::Message(Message::Telemetry { id: Some(id), body }) => bodies.push((id, *body)),
                Frame::Message(Message::Blink { name, until }) => blink = Some((name, until)),
                Frame::Message(Message::Commanded { time, by, what }) => command = Some((time, by, what)),
                Frame::Message(Message::Mean(m)) => {
                    if means_seen > 0 && !halt_in_frame {
                        halt = Some(None);
                    }
                    halt_in_frame = false;
                    means_seen += 1;
                    means.push((
                        m,
                        std::mem::take(&mut peers),
                        std::mem::take(&mut refused),
                        std::mem::take(&mut bodies),
                    ));
                }
                Frame::Message(Message::Challenge { nonce }) => challenge = Some(nonce),
                Frame::Message(Message::Pong { t, server_t }) => {
                    let mut c = clock.lock().unwrap_or_else(|e| e.into_inner());
                    // Until the datagrams' count (and not while a watcher
                    // that had them waits for its first).
                    if c.path == PingPath::Stream {
                        c.add(PingSample {
                            sent: t,
                            server: server_t,
                            received,
                        });
                    }
                }
                _ => {}
            });
            if let (Some(nonce), Some(k)) = (challenge, self.key) {
                // Proven, then watch again: the first watch came before the proof.
                let proof = k.prove(&nonce, self.name, Role::Observer);
                stream.write_all(format!("{}watch;", Message::Auth { proof }).as_bytes())?;
            }
            let (latest, path) = {
                let c = clock.lock().unwrap_or_else(|e| e.into_inner());
                (c.latest(), c.path)
            };
            let mut s = lock(state);
            s.clock = latest;
            s.clock_path = path;
            if show.is_some() {
                s.show = show;
            }
            if blink.is_some() {
                s.blink = blink;
            }
            if command.is_some() {
                s.last_command = command;
            }
            if let Some(h) = halt {
                s.halt = h;
            }
            for (_, _, _, bs) in &means {
                for (id, b) in bs {
                    known_bodies.insert(*id, (b.clone(), received));
                }
            }
            if let Some((mean, ps, rs, _)) = means.pop() {
                s.interval_s = (s.received_at > 0.0).then(|| received - s.received_at);
                // A body said within 3 s, of a robot still listed.
                known_bodies.retain(|id, (_, at)| received - *at <= 3.0 && ps.iter().any(|p| p.id == *id));
                s.telemetry = known_bodies.iter().map(|(id, (b, _))| (*id, b.clone())).collect();
                s.peers = ps;
                s.refused = rs;
                s.mean = Some(mean);
                s.received_at = received;
            }
        }
        Ok(())
    }
}

/// Sends a κ change as the operator and waits (up to 2 s) for the server's
/// answer. Blocking: call it from a thread of its own.
pub fn send_kappa(server: SocketAddr, token: &str, kappa: f64, key: Option<&ShowKey>) -> Result<(), String> {
    let command = Message::SetKappa {
        token: token.to_string(),
        kappa,
    };
    operator_command(server, "studio-operator", &command, key).map(|_| ())
}

/// Says hello to `server` as the operator `name`, proves `key` if the
/// server asks, sends `command` (a κ change or a stop) and waits up to 2 s
/// for the answer: what the server's `ok:` names, or why it refused.
pub fn operator_command(
    server: SocketAddr,
    name: &str,
    command: &Message,
    key: Option<&ShowKey>,
) -> Result<String, String> {
    operator_command_with(server, name, &|_| command.clone(), key)
}

/// As [`operator_command`], with the command made from the server's time
/// as the first mean tells it (on a keyed show, the first after the
/// proof): a start "in 5 s" on the server's clock.
pub fn operator_command_with(
    server: SocketAddr,
    name: &str,
    command: &dyn Fn(f64) -> Message,
    key: Option<&ShowKey>,
) -> Result<String, String> {
    let mut stream = TcpStream::connect_timeout(&server, Duration::from_secs(1)).map_err(|e| e.to_string())?;
    stream
        .set_read_timeout(Some(Duration::from_millis(200)))
        .map_err(|e| e.to_string())?;
    let hello = Message::Hello {
        name: name.to_string(),
        role: Role::Operator,
        drives: crate::protocol::Drives::None,
    };
    stream
        .write_all(hello.to_wire().as_bytes())
        .map_err(|e| e.to_string())?;
    // The command goes once the server has shown whether it has a key: a
    // challenge first (answered with the proof), or a mean (open).
    let mut sent = false;
    let mut framer = Framer::from_server();
    let mut buf = [0u8; 4096];
    let deadline = unix_now() + 2.0;
    while unix_now() < deadline {
        let n = match stream.read(&mut buf) {
            Ok(0) => return Err("the server closed the connection without answering".into()),
            Ok(n) => n,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
            Err(e) => return Err(e.to_string()),
        };
        let mut answer = None;
        let mut out = String::new();
        framer.push(&buf[..n], |f| match f {
            // A keyed show: the proof first; the command goes with the first
            // mean, which an admitted connection is sent.
            Frame::Message(Message::Challenge { nonce }) if !sent => match key {
                Some(k) => Message::Auth {
                    proof: k.prove(&nonce, name, Role::Operator),
                }
                .write_to(&mut out),
                None => answer = Some(Err("the server needs the show key (--show-key)".to_string())),
            },
            Frame::Message(Message::Mean(m)) if !sent => {
                command(m.time).write_to(&mut out);
                sent = true;
            }
            Frame::Message(Message::Ok { what }) if what != "auth" => answer = Some(Ok(what)),
            Frame::Message(Message::Error { code, text }) => answer = Some(Err(format!("{}: {text}", code.as_str()))),
            _ => {}
        });
        if let Some(a) = answer {
            return a;
        }
        if !out.is_empty() {
            stream.write_all(out.as_bytes()).map_err(|e| e.to_string())?;
        }
    }
    Err("no answer from the server in 2 s".into())
}

/// Network conditions the studio imposes on its simulated robots' links.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Conditions {
    /// One-way latency per message, s.
    pub latency_s: f64,
    /// Each message's latency is uniform in latency ± jitter, s.
    pub jitter_s: f64,
    /// Probability that a message is lost.
    pub loss: f64,
    /// Every datagram dropped, the connections untouched: a network whose
    /// firewall lets no UDP through.
    pub udp_blocked: bool,
}

/// A loopback proxy in front of a server that delays, jitters and drops
/// whole messages in both directions, as the swarm lab does, under
/// conditions changed live. Each connection stays in order (a late message
/// holds back those behind it), as TCP does; the clock pings that go as
/// datagrams (the UDP port of the link's number, to the server's) are each
/// delayed and lost on their own, as UDP's are.
pub struct ImpairedLink {
    /// Where robots connect.
    pub addr: SocketAddr,
    /// The conditions, shared with every connection.
    pub conditions: Arc<Mutex<Conditions>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    datagrams: Option<JoinHandle<()>>,
}

/// A TCP listener and a UDP socket of one port number on 127.0.0.1.
fn loopback_port_pair() -> std::io::Result<(std::net::TcpListener, std::net::UdpSocket)> {
    let mut last = None;
    for _ in 0..32 {
        let udp = std::net::UdpSocket::bind("127.0.0.1:0")?;
        match std::net::TcpListener::bind(udp.local_addr()?) {
            Ok(tcp) => return Ok((tcp, udp)),
            Err(e) => last = Some(e),
        }
    }
    Err(last.unwrap_or_else(|| std::io::Error::other("no free pair of ports")))
}

impl ImpairedLink {
    /// Listens on 127.0.0.1 and forwards every connection to `server`.
    pub fn start(server: SocketAddr) -> std::io::Result<Self> {
        let (listener, udp) = loopback_port_pair()?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let conditions = Arc::new(Mutex::new(Conditions::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let datagrams = {
            let (c, flag) = (conditions.clone(), stop.clone());
            std::thread::Builder::new()
                .name("chorus-link-datagrams".into())
                .spawn(move || relay_datagrams(&udp, server, &c, &flag))?
        };
        let (c, flag) = (conditions.clone(), stop.clone());
        let thread = std::thread::Builder::new().name("chorus-link".into()).spawn(move || {
            let mut seed = 0x5eed_u64;
            while !flag.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((down, _)) => {
                        seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
                        if let Err(e) = forward(down, server, c.clone(), flag.clone(), seed) {
                            tracing::warn!("impaired link: {e}");
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        std::thread::sleep(Duration::from_millis(20))
                    }
                    Err(e) => {
                        tracing::warn!("impaired link: {e}");
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            }
        })?;
        Ok(Self {
            addr,
            conditions,
            stop,
            thread: Some(thread),
            datagrams: Some(datagrams),
        })
    }

    /// Sets the conditions (values are clamped to sane ranges).
    pub fn set(&self, c: Conditions) {
        let clean = |v: f64, hi: f64| if v.is_finite() { v.clamp(0.0, hi) } else { 0.0 };
        *self.conditions.lock().unwrap_or_else(|e| e.into_inner()) = Conditions {
            latency_s: clean(c.latency_s, 10.0),
            jitter_s: clean(c.jitter_s, 10.0),
            loss: clean(c.loss, 1.0),
            udp_blocked: c.udp_blocked,
        };
    }
}

impl Drop for ImpairedLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in [self.thread.take(), self.datagrams.take()].into_iter().flatten() {
            let _ = t.join();
        }
    }
}

fn forward(
    down: TcpStream,
    server: SocketAddr,
    conditions: Arc<Mutex<Conditions>>,
    stop: Arc<AtomicBool>,
    seed: u64,
) -> std::io::Result<()> {
    let up = TcpStream::connect_timeout(&server, Duration::from_secs(1))?;
    for (from, to, salt) in [(down.try_clone()?, up.try_clone()?, 1u64), (up, down, 2u64)] {
        let (c, flag) = (conditions.clone(), stop.clone());
        std::thread::Builder::new()
            .name("chorus-link-pump".into())
            .spawn(move || {
                pump(from, to, &c, &flag, seed ^ salt);
            })?;
    }
    Ok(())
}

/// Relays datagrams between the robots, at `front`, and the server's UDP
/// port (one socket towards it for each robot's address, so that answers
/// find their way back; one idle for [`DATAGRAM_PEER_IDLE_S`] is let go),
/// each after its own delay and in no order; drops some. Ends with `stop`.
fn relay_datagrams(front: &std::net::UdpSocket, server: SocketAddr, conditions: &Mutex<Conditions>, stop: &AtomicBool) {
    /// Robots a link relays datagrams for at once at most (a socket each).
    const MAX_PEERS: usize = 1024;
    let mut rng = crate::swarm::Rng::new(0xda7a);
    // Each robot's socket towards the server, and when it was last used.
    let mut backs: std::collections::HashMap<SocketAddr, (std::net::UdpSocket, f64)> = std::collections::HashMap::new();
    // (due, towards the server, the robot, bytes)
    let mut pending: Vec<(f64, bool, SocketAddr, Vec<u8>)> = Vec::new();
    if front.set_nonblocking(true).is_err() {
        return;
    }
    let any_port: SocketAddr = if server.is_ipv6() {
        (std::net::Ipv6Addr::LOCALHOST, 0).into()
    } else {
        (std::net::Ipv4Addr::LOCALHOST, 0).into()
    };
    let mut buf = [0u8; 2048];
    let mut last_sweep = unix_now();
    while !stop.load(Ordering::Relaxed) {
        let c = *conditions.lock().unwrap_or_else(|e| e.into_inner());
        let now = unix_now();
        let mut idle = true;
        let mut schedule = |up: bool, robot: SocketAddr, bytes: &[u8], rng: &mut crate::swarm::Rng| {
            if !c.udp_blocked && rng.unit() >= c.loss {
                let due = now + (c.latency_s + rng.symmetric(c.jitter_s)).max(0.0);
                pending.push((due, up, robot, bytes.to_vec()));
            }
        };
        while let Ok((n, from)) = front.recv_from(&mut buf) {
            idle = false;
            if !backs.contains_key(&from) {
                if backs.len() >= MAX_PEERS {
                    continue;
                }
                let Ok(back) = std::net::UdpSocket::bind(any_port) else {
                    continue;
                };
                if back.connect(server).is_err() || back.set_nonblocking(true).is_err() {
                    continue;
                }
                backs.insert(from, (back, now));
            }
            if let Some(entry) = backs.get_mut(&from) {
                entry.1 = now;
            }
            schedule(true, from, &buf[..n], &mut rng);
        }
        for (robot, (back, _)) in &backs {
            while let Ok(n) = back.recv(&mut buf) {
                idle = false;
                schedule(false, *robot, &buf[..n], &mut rng);
            }
        }
        let mut k = 0;
        while k < pending.len() {
            if pending[k].0 <= now {
                let (_, up, robot, bytes) = pending.swap_remove(k);
                if up {
                    if let Some((back, _)) = backs.get(&robot) {
                        let _ = back.send(&bytes);
                    }
                } else {
                    let _ = front.send_to(&bytes, robot);
                }
            } else {
                k += 1;
            }
        }
        if now - last_sweep > 1.0 {
            last_sweep = now;
            backs.retain(|_, (_, used)| now - *used < DATAGRAM_PEER_IDLE_S);
        }
        if idle {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// A robot's datagram relay is let go after this long without a datagram
/// from it (its connection has ended, or it went over to the stream).
const DATAGRAM_PEER_IDLE_S: f64 = 10.0;

/// Moves whole messages from `from` to `to`, each after its own delay, in
/// order; drops some. Ends when either side closes.
fn pump(mut from: TcpStream, mut to: TcpStream, conditions: &Mutex<Conditions>, stop: &AtomicBool, seed: u64) {
    let mut rng = crate::swarm::Rng::new(seed);
    let _ = from.set_read_timeout(Some(Duration::from_millis(5)));
    let mut pending: std::collections::VecDeque<(f64, Vec<u8>)> = std::collections::VecDeque::new();
    let mut partial = Vec::new();
    let mut last_due = 0.0f64;
    let mut buf = [0u8; 8192];
    while !stop.load(Ordering::Relaxed) {
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                let c = *conditions.lock().unwrap_or_else(|e| e.into_inner());
                let now = unix_now();
                for &b in &buf[..n] {
                    partial.push(b);
                    if b == b';' || partial.len() > 4096 {
                        let message = std::mem::take(&mut partial);
                        if rng.unit() < c.loss {
                            continue;
                        }
                        let due = (now + (c.latency_s + rng.symmetric(c.jitter_s)).max(0.0)).max(last_due);
                        last_due = due;
                        pending.push_back((due, message));
                    }
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
        let now = unix_now();
        while pending.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((_, m)) = pending.pop_front() {
                if to.write_all(&m).is_err() {
                    return;
                }
            }
        }
    }
    let _ = to.shutdown(std::net::Shutdown::Both);
}
