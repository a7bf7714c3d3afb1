//! The quorum server over TCP (tokio).
//!
//! One task per connection reads and frames messages and applies them to
//! the shared [`QuorumTable`]; one broadcaster computes the mean at a fixed
//! rate (not one answer per incoming state, which would be O(N²)) and
//! publishes it through a `watch` channel, which holds only the newest value:
//! a slow reader skips to the newest answer and never builds a queue.

use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch, Notify, Semaphore};

use super::table::{Action, Admission, QuorumTable};
use crate::clock::unix_now;
use crate::protocol::auth::{fresh_nonce, ShowKey};
use crate::protocol::{Frame, Framer, Message};
use crate::sync::Prediction;

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Initial coupling strength κ.
    pub kappa: f64,
    /// Broadcasts per second.
    pub rate_hz: f64,
    /// A state older than this (seconds, shared clock) leaves the mean.
    pub stale_s: f64,
    /// A robot not heard from for this long (seconds, server clock) leaves
    /// the mean.
    pub silence_s: f64,
    /// The token operator commands must carry; `None` refuses them all.
    pub operator_token: Option<String>,
    /// How states are carried to the broadcast time (default rotation; the
    /// paper: linear).
    pub prediction: Prediction,
    /// Connections held at most; more are answered with an error and closed.
    pub max_connections: usize,
    /// The show key: with one, only participants that prove they hold it
    /// take part (`protocol::auth`); without, the server runs open.
    pub show_key: Option<ShowKey>,
    /// The leader key: with one, the leader proves it (no robot holds it);
    /// with a show key and none, nobody may lead.
    pub leader_key: Option<ShowKey>,
    /// With a key, connections without it may still watch.
    pub allow_observers: bool,
    /// How the mean is made (outliers left out, or the paper's).
    pub mean_rule: crate::sync::MeanRule,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            kappa: 1.0,
            rate_hz: 50.0,
            stale_s: 1.0,
            silence_s: super::table::DEFAULT_SILENCE_S,
            operator_token: None,
            prediction: Prediction::Rotation,
            max_connections: 16_384,
            show_key: None,
            leader_key: None,
            allow_observers: false,
            mean_rule: crate::sync::MeanRule::default(),
        }
    }
}

impl ServerConfig {
    /// Every rate and limit within [`crate::bounds`].
    pub fn validate(&self) -> Result<(), crate::bounds::OutOfRange> {
        use crate::bounds;
        bounds::check("--kappa", self.kappa, bounds::KAPPA, "")?;
        bounds::rate("--rate", self.rate_hz)?;
        bounds::limit("--stale", self.stale_s)?;
        bounds::limit("--silence", self.silence_s)?;
        Ok(())
    }
}

/// What one broadcast sends: the mean to everyone, and the peer lines (and
/// the refusals) before it to those who watch.
#[derive(Debug, Default)]
struct Broadcast {
    mean: String,
    peers: String,
    /// The group's cycle and a latched emergency stop, for connections
    /// that said hello.
    cycle: String,
    /// The connections sent the mean and the cycle by datagram instead
    /// (their states come so), in id order.
    by_datagram: Vec<u64>,
    /// When the table said so (monotonic).
    made: Option<std::time::Instant>,
}

struct Shared {
    table: Mutex<QuorumTable>,
    stop: Notify,
    /// Each connection's reply queue, for the answers to what it sent by
    /// datagram (an error says so on the connection).
    replies: Mutex<std::collections::HashMap<u64, mpsc::Sender<Message>>>,
}

impl Shared {
    fn table(&self) -> MutexGuard<'_, QuorumTable> {
        // A panic while holding the lock cannot leave the table half-written
        // in a way that matters more than losing the server: keep serving.
        self.table.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The server's ports: TCP for the protocol, and UDP of the same number
/// for clock pings as datagrams (`protocol::datagram`), where it can be had.
#[derive(Debug)]
pub struct Listeners {
    /// The protocol's port.
    pub tcp: TcpListener,
    /// The datagram pings' port (`None`: participants ping over their
    /// connections).
    pub udp: Option<tokio::net::UdpSocket>,
}

/// Tries at a free pair of ports, where any port will do.
const PORT_PAIR_TRIES: usize = 32;

impl Listeners {
    /// Listens on `addr` (`HOST:PORT`), TCP and UDP alike. With port 0, a
    /// number free for both is found; with a fixed port whose UDP side is
    /// taken, the server runs without datagram pings (logged).
    pub async fn bind(addr: impl tokio::net::ToSocketAddrs) -> std::io::Result<Self> {
        let addrs: Vec<std::net::SocketAddr> = tokio::net::lookup_host(addr).await?.collect();
        let any_port = addrs.first().is_some_and(|a| a.port() == 0);
        let mut tries = 0;
        loop {
            tries += 1;
            let tcp = TcpListener::bind(&addrs[..]).await?;
            let local = tcp.local_addr()?;
            match tokio::net::UdpSocket::bind(local).await {
                Ok(udp) => return Ok(Self { tcp, udp: Some(udp) }),
                Err(_) if any_port && tries < PORT_PAIR_TRIES => continue,
                Err(e) => {
                    tracing::warn!(%local, "no UDP port for clock pings ({e}): participants ping over their connections");
                    return Ok(Self { tcp, udp: None });
                }
            }
        }
    }

    /// The address the protocol's port listens on.
    pub fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.tcp.local_addr()
    }
}

/// Serves the quorum on `listeners` until `shutdown` completes or an
/// operator sends a valid stop.
pub async fn run(
    listeners: Listeners,
    config: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> std::io::Result<()> {
    config
        .validate()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    let shared = Arc::new(Shared {
        table: Mutex::new({
            let mut t = QuorumTable::new(
                config.kappa,
                config.stale_s,
                config.prediction,
                config.operator_token.clone(),
            );
            t.silence_s = config.silence_s;
            t.mean_rule = config.mean_rule;
            t.serves_datagrams = listeners.udp.is_some();
            if config.show_key.is_some() || config.leader_key.is_some() {
                t.admission = Some(Admission {
                    show_key: config.show_key.clone(),
                    leader_key: config.leader_key.clone(),
                    allow_observers: config.allow_observers,
                });
            }
            t
        }),
        stop: Notify::new(),
        replies: Mutex::default(),
    });
    let (tx, rx) = watch::channel(Arc::new(Broadcast::default()));
    let Listeners { tcp: listener, udp } = listeners;
    let udp = udp.map(|socket| {
        // Room for a burst of every robot's state, and for a tick's means
        // to thousands of them.
        let sock = socket2::SockRef::from(&socket);
        let _ = sock.set_recv_buffer_size(DATAGRAM_BUFFER_BYTES);
        let _ = sock.set_send_buffer_size(DATAGRAM_BUFFER_BYTES);
        Arc::new(socket)
    });
    let broadcaster = tokio::spawn(broadcast_loop(shared.clone(), tx, config.rate_hz, udp.clone()));
    let datagrams = udp.map(|socket| tokio::spawn(serve_datagrams(socket, shared.clone())));
    let slots = Arc::new(Semaphore::new(config.max_connections));
    let next_id = AtomicU64::new(1);
    tokio::pin!(shutdown);
    let result = loop {
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            _ = shared.stop.notified() => {
                tracing::info!("stopped by the operator");
                break Ok(());
            }
            accepted = listener.accept() => {
                let (stream, peer) = match accepted {
                    Ok(a) => a,
                    Err(e) => {
                        // Out of file descriptors and the like: wait, do not spin.
                        tracing::warn!("accept failed: {e}");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                let Ok(permit) = slots.clone().try_acquire_owned() else {
                    tracing::warn!(%peer, "connection refused: server full");
                    tokio::spawn(refuse_full(stream));
                    continue;
                };
                let id = next_id.fetch_add(1, Ordering::Relaxed);
                let shared = shared.clone();
                let rx = rx.clone();
                tokio::spawn(async move {
                    shared.table().connect(id);
                    tracing::debug!(id, %peer, "connected");
                    let challenge = match fresh_nonce() {
                        Ok(nonce) => shared.table().challenge(id, nonce),
                        Err(e) => {
                            // No nonce, no admission: the connection stays
                            // unadmitted (it can only be refused).
                            tracing::error!(id, "no random nonce for the challenge: {e}");
                            None
                        }
                    };
                    serve_connection(id, stream, &shared, rx, challenge).await;
                    shared.replies.lock().unwrap_or_else(|e| e.into_inner()).remove(&id);
                    shared.table().disconnect(id);
                    tracing::debug!(id, %peer, "disconnected");
                    drop(permit);
                });
            }
        }
    };
    broadcaster.abort();
    if let Some(task) = datagrams {
        task.abort();
    }
    result
}

/// The kernel's buffers of the datagram socket, each way (Linux doubles
/// them): a tick's means to 5 000 robots take about 1 MB.
const DATAGRAM_BUFFER_BYTES: usize = 4 << 20;

/// Datagrams read before the table is locked once for all of them.
const DATAGRAM_BATCH: usize = 64;

/// The server's UDP port (`protocol::datagram`): every `uping` answered at
/// once with the server's clock; every envelope's states and cycles applied
/// as if they came on the connection that holds its token, read in batches
/// of [`DATAGRAM_BATCH`] under one lock of the table. Anything else, and
/// anything from an address past its budget, is dropped unanswered.
async fn serve_datagrams(socket: Arc<tokio::net::UdpSocket>, shared: Arc<Shared>) {
    use crate::protocol::datagram;
    let mut buf = vec![0u8; datagram::MAX_ENVELOPE_LEN + 1];
    let mut limit = datagram::SourceLimit::default();
    // The messages of a batch: (token, from, message), and the tokens' text.
    let mut batch: Vec<(std::ops::Range<usize>, std::net::SocketAddr, Message)> = Vec::new();
    let mut tokens = String::new();
    let mut replies: Vec<(u64, Message)> = Vec::new();
    loop {
        if let Err(e) = socket.readable().await {
            tracing::debug!("datagram socket: {e}");
            tokio::time::sleep(Duration::from_millis(1)).await;
            continue;
        }
        batch.clear();
        tokens.clear();
        for _ in 0..DATAGRAM_BATCH {
            let (n, from) = match socket.try_recv_from(&mut buf) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => {
                    // An ICMP "unreachable" from an earlier answer, and the
                    // like; a pause, so that an error that persists cannot
                    // spin.
                    tracing::debug!("datagram receive: {e}");
                    tokio::time::sleep(Duration::from_millis(1)).await;
                    break;
                }
            };
            let now = unix_now();
            if !limit.allow(from.ip(), now) {
                if limit.refused.is_power_of_two() {
                    tracing::warn!(%from, refused = limit.refused, "datagrams past an address's budget: dropped");
                }
                continue;
            }
            let bytes = &buf[..n];
            if let Some((token, body)) = datagram::open(bytes) {
                let at = tokens.len();
                tokens.push_str(token);
                let range = at..tokens.len();
                datagram::each_message(body, crate::protocol::MAX_MESSAGE_LEN, |m| match m {
                    Ok(m) => batch.push((range.clone(), from, m)),
                    Err(e) => tracing::debug!(%from, "dropped a bad message in a datagram: {e}"),
                });
            } else if let Some(reply) = datagram::answer(bytes, now) {
                if let Err(e) = socket.try_send_to(&reply, from) {
                    tracing::debug!(%from, "datagram answer: {e}");
                }
            }
        }
        if batch.is_empty() {
            continue;
        }
        let now = unix_now();
        {
            let mut table = shared.table();
            for (token, from, m) in batch.drain(..) {
                if let Some((id, Action::Reply(r) | Action::Stop(r))) =
                    table.handle_datagram(&tokens[token], from, m, now)
                {
                    replies.push((id, r));
                }
            }
        }
        if !replies.is_empty() {
            let queues = shared.replies.lock().unwrap_or_else(|e| e.into_inner());
            for (id, r) in replies.drain(..) {
                // Never waited on: a full queue loses the answer, not time.
                if let Some(q) = queues.get(&id) {
                    let _ = q.try_send(r);
                }
            }
        }
    }
}

async fn refuse_full(mut stream: TcpStream) {
    let reply = Message::Error {
        code: crate::protocol::ErrorCode::Refused,
        text: "server full".into(),
    };
    let _ = stream.write_all(reply.to_wire().as_bytes()).await;
}

async fn broadcast_loop(
    shared: Arc<Shared>,
    tx: watch::Sender<Arc<Broadcast>>,
    rate_hz: f64,
    udp: Option<Arc<tokio::net::UdpSocket>>,
) {
    let mut envelope = Vec::with_capacity(crate::protocol::datagram::MAX_ENVELOPE_LEN);
    let mut body = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        let now = unix_now();
        let (mean, peers, refusals, cycle, halt, show, blink, telemetry, command, receivers) = {
            let mut table = shared.table();
            let receivers = if udp.is_some() {
                table.datagram_receivers()
            } else {
                Vec::new()
            };
            let made = std::time::Instant::now();
            let (peers, refusals, telemetry, command) = if table.has_watchers() {
                // Who last steered the show, for the watchers' logs.
                (
                    table.peers(now),
                    table.refusals(),
                    table.take_telemetry(),
                    table.last_command(),
                )
            } else {
                (Vec::new(), Vec::new(), String::new(), None)
            };
            (
                table.mean(now),
                peers,
                refusals,
                table.group_cycle(now),
                table.halt(),
                table.show(),
                table.blink(now),
                telemetry,
                command,
                (receivers, made),
            )
        };
        let (receivers, made) = receivers;
        let mut b = Broadcast::default();
        Message::Mean(mean).write_to(&mut b.mean);
        if let Some(c) = cycle {
            Message::Cycle(c).write_to(&mut b.cycle);
        }
        // The emergency stop rides with the cycle, to everyone who said
        // hello, every broadcast while it holds.
        if let Some(h) = halt {
            h.write_to(&mut b.cycle);
        }
        if let Some(s) = show {
            s.write_to(&mut b.cycle);
        }
        if let Some(s) = blink {
            s.write_to(&mut b.cycle);
        }
        for p in peers {
            Message::Peer(Box::new(p)).write_to(&mut b.peers);
        }
        for r in refusals {
            Message::Refused(r).write_to(&mut b.peers);
        }
        b.peers.push_str(&telemetry);
        if let Some(c) = command {
            c.write_to(&mut b.peers);
        }
        b.by_datagram = receivers.iter().map(|r| r.0).collect();
        b.made = Some(made);
        body.clear();
        body.extend_from_slice(b.mean.as_bytes());
        body.extend_from_slice(b.cycle.as_bytes());
        tx.send_replace(Arc::new(b));
        // The mean (and what rides with it) to those whose states come by
        // datagram: one datagram each, the same but for the token, none
        // waited on (a full buffer loses that robot this tick's mean, as a
        // slow connection skips to the newest).
        if let Some(socket) = &udp {
            for (k, (_, to, token)) in receivers.iter().enumerate() {
                crate::protocol::datagram::seal(token, &body, &mut envelope);
                if let Err(e) = socket.try_send_to(&envelope, *to) {
                    tracing::trace!(%to, "datagram mean: {e}");
                }
                if k % 512 == 511 {
                    tokio::task::yield_now().await;
                }
            }
        }
    }
}

/// Replies queued for one connection. When it is full the connection's
/// reader waits: a client that floods messages without reading its replies
/// only slows itself down, and nothing grows without bound.
const REPLY_QUEUE: usize = 64;

/// A connection must take part this soon after it opens (a well-formed
/// message and, on a keyed show, its admission; or watching where observers
/// are allowed), else it is closed: a slowloris that trickles a byte a
/// second, or a connection that never speaks, does not hold a slot.
pub const ENGAGE_WITHIN_S: f64 = 5.0;

/// A write to a connection that takes longer than this closes it: a client
/// that never reads (its socket buffer full) is dropped, not waited on.
pub const WRITE_STALL_S: f64 = 2.0;

/// Messages read from one connection per second at most, sustained (and in
/// one burst). An honest robot sends about 120 (states and cycles at 50 Hz,
/// pings at 20 Hz); past the budget the server reads that connection more
/// slowly, so a flood costs the others nothing but the bytes (TCP pushes
/// back on the sender).
pub const MESSAGE_BUDGET_PER_S: f64 = 2000.0;

/// The kernel's send buffer for each connection (Linux doubles it): what a
/// client that does not read can make the server hold, and enough for a
/// watcher of a thousand robots (130 kB a broadcast) on a Wi-Fi round trip
/// of tens of milliseconds. Past it, writes stall and [`WRITE_STALL_S`]
/// closes the connection.
pub const SEND_BUFFER_BYTES: usize = 128 * 1024;

async fn serve_connection(
    id: u64,
    stream: TcpStream,
    shared: &Shared,
    mut rx: watch::Receiver<Arc<Broadcast>>,
    challenge: Option<Message>,
) {
    let _ = stream.set_nodelay(true);
    let _ = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES);
    let (mut reader, mut writer) = stream.into_split();
    let (reply_tx, mut reply_rx) = mpsc::channel::<Message>(REPLY_QUEUE);
    shared
        .replies
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(id, reply_tx.clone());
    if let Some(c) = challenge {
        let _ = reply_tx.try_send(c);
    }
    let watching = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer_watching = watching.clone();
    // The broadcasts go only to those the table lets receive them (all, on
    // an open server).
    let receives = Arc::new(std::sync::atomic::AtomicBool::new(shared.table().receives(id)));
    let writer_receives = receives.clone();
    // The cycle goes only to those who said hello: a version-1 robot gets
    // exactly the paper's messages.
    let greeted = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer_greeted = greeted.clone();
    // A connection whose means go by datagram has nothing to write at a
    // broadcast: its writer stops waking for them (thousands of wakes a
    // tick otherwise) until a state comes on the connection again.
    let stream_state = Arc::new(Notify::new());
    let writer_stream_state = stream_state.clone();
    let write_task = async move {
        let mut out = String::new();
        let mut by_datagram = false;
        // Since when its states come on the connection again: a broadcast
        // the table made before then may still list it.
        let mut on_stream_since = std::time::Instant::now();
        loop {
            out.clear();
            tokio::select! {
                changed = rx.changed(), if !by_datagram => {
                    if changed.is_err() {
                        return;
                    }
                    let b = rx.borrow_and_update().clone();
                    if !writer_receives.load(Ordering::Relaxed) {
                        continue;
                    }
                    let watching = writer_watching.load(Ordering::Relaxed);
                    if watching {
                        out.push_str(&b.peers);
                    }
                    let listed = b.by_datagram.binary_search(&id).is_ok();
                    if listed && !watching && b.made.is_some_and(|m| m > on_stream_since) {
                        by_datagram = true;
                    } else if !listed || b.made.is_none_or(|m| m <= on_stream_since) {
                        out.push_str(&b.mean);
                        if writer_greeted.load(Ordering::Relaxed) {
                            out.push_str(&b.cycle);
                        }
                    }
                }
                () = writer_stream_state.notified(), if by_datagram => {
                    by_datagram = false;
                    on_stream_since = std::time::Instant::now();
                    continue;
                }
                reply = reply_rx.recv() => match reply {
                    Some(m) => m.write_to(&mut out),
                    None => return,
                },
            }
            if out.is_empty() {
                continue;
            }
            match tokio::time::timeout(Duration::from_secs_f64(WRITE_STALL_S), writer.write_all(out.as_bytes())).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return,
                Err(_) => {
                    tracing::warn!(id, "closed: it has not read for {WRITE_STALL_S} s");
                    return;
                }
            }
        }
    };
    let read_task = async {
        let mut framer = Framer::new();
        let mut buf = vec![0u8; 4096];
        let mut stop = false;
        let mut logged_refusal = false;
        // A token bucket of messages (MESSAGE_BUDGET_PER_S).
        let mut budget = MESSAGE_BUDGET_PER_S;
        let mut refilled = tokio::time::Instant::now();
        loop {
            let n = match reader.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            let now = unix_now();
            let mut replies = Vec::new();
            let mut frames = 0usize;
            let mut states = false;
            framer.push(&buf[..n], |frame| match frame {
                Frame::Message(m) => {
                    frames += 1;
                    states |= matches!(m, Message::State(_));
                    if matches!(m, Message::Hello { .. }) {
                        greeted.store(true, Ordering::Relaxed);
                    }
                    if let Message::Error { code, text } = &m {
                        tracing::debug!(id, "client reports {}: {text}", code.as_str());
                    }
                    let mut table = shared.table();
                    let action = table.handle(id, m, now);
                    if let Some(p) = table.participant(id) {
                        watching.store(p.watching, Ordering::Relaxed);
                    }
                    receives.store(table.receives(id), Ordering::Relaxed);
                    drop(table);
                    match action {
                        Action::None => {}
                        Action::Reply(r) => replies.push(r),
                        Action::Stop(r) => {
                            replies.push(r);
                            stop = true;
                        }
                    }
                }
                Frame::Invalid(e) => {
                    frames += 1;
                    tracing::debug!(id, "dropped a bad message: {e}");
                    replies.push(e.reply());
                }
            });
            if states {
                // Its means come back on the connection from the next
                // broadcast (the table says so now).
                stream_state.notify_one();
            }
            for r in replies {
                if let Message::Error { code, text } = &r {
                    // Once per connection: a client that keeps sending what
                    // is refused must not flood the log. No error text holds
                    // a key or a token.
                    if !std::mem::replace(&mut logged_refusal, true) {
                        tracing::warn!(id, "refused ({}): {text}", code.as_str());
                    }
                }
                if reply_tx.send(r).await.is_err() {
                    return;
                }
            }
            if stop {
                // Let the acknowledgement go out before the server goes.
                tokio::time::sleep(Duration::from_millis(20)).await;
                shared.stop.notify_one();
            }
            let at = tokio::time::Instant::now();
            budget = (budget + at.duration_since(refilled).as_secs_f64() * MESSAGE_BUDGET_PER_S)
                .min(MESSAGE_BUDGET_PER_S)
                - frames as f64;
            refilled = at;
            if budget < 0.0 {
                // Over the budget: read this connection again only once it
                // has earned back what it spent.
                tokio::time::sleep(Duration::from_secs_f64(-budget / MESSAGE_BUDGET_PER_S)).await;
            }
        }
        if framer.pending() > 0 {
            tracing::debug!(id, bytes = framer.pending(), "hang-up inside a message");
        }
    };
    // A connection that has not begun to take part by the deadline goes.
    let deadline = async {
        tokio::time::sleep(Duration::from_secs_f64(ENGAGE_WITHIN_S)).await;
        if shared.table().engaged(id) {
            std::future::pending::<()>().await;
        }
    };
    // Either half ending ends the connection.
    tokio::select! {
        _ = write_task => {}
        _ = read_task => {}
        _ = deadline => tracing::debug!(id, "closed: not taking part {ENGAGE_WITHIN_S} s after it opened"),
    }
}
