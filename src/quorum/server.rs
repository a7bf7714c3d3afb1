//! The quorum server (tokio): where the transports end and the quorum
//! begins.
//!
//! The quorum is the shared [`QuorumTable`] and one broadcaster, which
//! computes the mean at a fixed rate (not one answer per incoming state,
//! which would be O(N²)) and publishes each [`Broadcast`] through a `watch`
//! channel, holding only the newest value: a slow reader skips to the
//! newest answer and never builds a queue. A transport does two things:
//! it hands each message it receives to the table (`handle` for a
//! connection's, `handle_datagram` for an envelope's), and it delivers each
//! broadcast to the participants it carries. [`super::stream`] is the
//! paper's TCP connections, one task each; [`super::udp`] the datagrams
//! beside them, whose means the broadcaster sends to the addresses the
//! table lists. A third transport would be one more file of that shape.

use std::future::Future;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch, Notify};

use super::table::{Admission, QuorumTable};
use crate::clock::unix_now;
use crate::protocol::auth::ShowKey;
use crate::protocol::Message;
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
    /// An IPv4 multicast group (and port) each broadcast also goes to,
    /// once, for the participants that ask for their means so
    /// (`multicast;`): one datagram a tick for all of them instead of one
    /// each. `None`: no group.
    pub multicast: Option<std::net::SocketAddrV4>,
    /// The show's key space on Zenoh, where this server is also a quorum
    /// node (`quorum::zenoh`; the build needs the feature `zenoh`).
    pub zenoh: Option<super::zenoh::ZenohConfig>,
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
            multicast: None,
            zenoh: None,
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

    /// Whether its Zenoh key space can be served: this build has Zenoh,
    /// the show's name is one, and no key guards the show (Zenoh's samples
    /// carry no proof of it).
    pub fn check_zenoh(&self) -> Result<(), super::zenoh::ZenohError> {
        let Some(z) = &self.zenoh else {
            return Ok(());
        };
        if !cfg!(feature = "zenoh") {
            return Err(super::zenoh::ZenohError::NotBuilt);
        }
        if self.show_key.is_some() || self.leader_key.is_some() {
            return Err(super::zenoh::ZenohError::Config(
                "a show with a key runs on the server's sockets: Zenoh's samples carry no proof of the key".into(),
            ));
        }
        z.validate()
    }
}

/// What one broadcast sends: the mean to everyone, and the peer lines (and
/// the refusals) before it to those who watch.
#[derive(Debug, Default)]
pub(super) struct Broadcast {
    pub(super) mean: String,
    /// How many states the mean is made of (the Zenoh transport puts no
    /// mean of nobody).
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    pub(super) n: u32,
    pub(super) peers: String,
    /// The group's cycle and a latched emergency stop, for connections
    /// that said hello.
    pub(super) cycle: String,
    /// The connections sent the mean and the cycle by datagram instead
    /// (their states come so), in id order.
    pub(super) by_datagram: Vec<u64>,
    /// When the table said so (monotonic).
    pub(super) made: Option<std::time::Instant>,
}

pub(super) struct Shared {
    pub(super) table: Mutex<QuorumTable>,
    pub(super) stop: Notify,
    /// Each connection's reply queue, for the answers to what it sent by
    /// datagram (an error says so on the connection).
    pub(super) replies: Mutex<std::collections::HashMap<u64, mpsc::Sender<Message>>>,
}

impl Shared {
    pub(super) fn table(&self) -> MutexGuard<'_, QuorumTable> {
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
    config
        .check_zenoh()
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
        let _ = sock.set_recv_buffer_size(super::udp::BUFFER_BYTES);
        let _ = sock.set_send_buffer_size(super::udp::BUFFER_BYTES);
        Arc::new(socket)
    });
    if let (Some(group), Some(socket)) = (config.multicast, &udp) {
        match super::udp::open_group(socket) {
            Ok(id) => {
                tracing::info!(%group, "the means also go to a multicast group, for those who ask");
                shared.table().multicast = Some((group, id));
            }
            Err(e) => tracing::warn!(%group, "no multicast group ({e}): every mean goes to its own robot"),
        }
    } else if let Some(group) = config.multicast {
        tracing::warn!(%group, "no UDP port, so no multicast group: every mean goes on its connection");
    }
    let broadcaster = tokio::spawn(broadcast_loop(shared.clone(), tx, config.rate_hz, udp.clone()));
    let datagrams = udp.map(|socket| tokio::spawn(super::udp::serve(socket, shared.clone())));
    #[cfg(feature = "zenoh")]
    let zenoh = config
        .zenoh
        .clone()
        .map(|z| tokio::spawn(super::zenoh::serve(shared.clone(), rx.clone(), z)));
    // The connections are served until the server stops (the accept loop
    // never ends by itself).
    tokio::select! {
        () = shutdown => {}
        () = shared.stop.notified() => tracing::info!("stopped by the operator"),
        () = super::stream::accept(&listener, &shared, &rx, config.max_connections) => {}
    }
    broadcaster.abort();
    if let Some(task) = datagrams {
        task.abort();
    }
    #[cfg(feature = "zenoh")]
    if let Some(task) = zenoh {
        task.abort();
    }
    Ok(())
}

async fn broadcast_loop(
    shared: Arc<Shared>,
    tx: watch::Sender<Arc<Broadcast>>,
    rate_hz: f64,
    udp: Option<Arc<tokio::net::UdpSocket>>,
) {
    let mut outbox = crate::udp_batch::Outbox::default();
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
            let group = table.multicast.clone();
            let by_group = table.group_receivers();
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
                (receivers, made, group, by_group),
            )
        };
        let (receivers, made, group, by_group) = receivers;
        let mut b = Broadcast {
            n: mean.n,
            ..Broadcast::default()
        };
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
        b.by_datagram = receivers.iter().map(|r| r.0).chain(by_group).collect();
        b.by_datagram.sort_unstable();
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
            super::udp::send_means(socket, &receivers, group.as_ref(), &body, &mut outbox).await;
        }
    }
}
