//! The quorum over Zenoh (feature `zenoh`): a show's states and means on a
//! key space instead of one server's sockets.
//!
//! * Every robot puts its state, as the protocol's text, on
//!   `chorus/SHOW/state/NAME` at its send rate, and takes the freshest mean
//!   of those on `chorus/SHOW/mean/*`.
//! * Every quorum node (a `chorus server --zenoh`) takes the states it
//!   hears into its own table, as if each robot were one more connection
//!   (the same checks: a lie is refused, a stale or silent robot leaves the
//!   mean), and puts each broadcast's mean on `chorus/SHOW/mean/NODE`. It
//!   also puts the states of its own connections' robots on the show's
//!   state keys, so that every node's mean is made of every robot: a show
//!   whose robots are on TCP to one server and on Zenoh elsewhere is one
//!   group.
//!
//! No node is special: a robot that hears two means takes the newer, so
//! the loss of a node costs nothing but its share of the traffic, with no
//! election and no hand-over; two groups joined by one Zenoh router (or a
//! node that hears both) are one show.
//!
//! What it trusts: the network. Anyone who can put on the show's keys can
//! add a robot's state (which a node checks as it checks a connection's)
//! or a mean; a robot takes a mean only within its stale window of its own
//! clock (a lie stamped in the future would otherwise stay the freshest
//! for good), and on a network with strangers the key space needs Zenoh's
//! own access control and TLS.
//!
//! What it does not do: the clocks. A node stamps its means with its own
//! clock and carries the states by theirs, so every node and robot of a
//! show must read one time (one host, or NTP/PTP between hosts); the
//! clock pings of the paper's protocol are per server. Nor does the key
//! space carry admission: a show with a key runs on the server's sockets.

#[cfg(feature = "zenoh")]
use std::collections::HashMap;
#[cfg(feature = "zenoh")]
use std::sync::Arc;
#[cfg(feature = "zenoh")]
use std::time::Duration;

#[cfg(feature = "zenoh")]
use tokio::sync::watch;

#[cfg(feature = "zenoh")]
use super::server::{Broadcast, Shared};
#[cfg(feature = "zenoh")]
use crate::clock::unix_now;
#[cfg(feature = "zenoh")]
use crate::protocol::{Drives, Message, Role, StateMsg};

/// Table ids of the robots heard on Zenoh start here, far above any
/// connection's.
#[cfg(feature = "zenoh")]
const FIRST_ID: u64 = 1 << 62;

/// A robot heard on Zenoh that has been silent this long (s) leaves the
/// node's table (it left the mean long before, by the table's silence).
#[cfg(feature = "zenoh")]
const FORGET_AFTER_S: f64 = 10.0;

/// The most robots a node takes from Zenoh: past it, a new name's states
/// are not taken (a flood of names cannot grow the table without bound).
#[cfg(feature = "zenoh")]
const MAX_HEARD: usize = 16_384;

/// Why Zenoh could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    #[error("the Zenoh configuration: {0}")]
    Config(String),
    #[error("Zenoh: {0}")]
    Session(String),
    #[error("the show's name `{0}` is not 1 to 32 of [A-Za-z0-9_.-]")]
    Show(String),
    #[error("this chorus was built without Zenoh: build it with `--features zenoh`")]
    NotBuilt,
}

/// Where a participant meets its show on Zenoh.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohConfig {
    /// The show: its key space is `chorus/SHOW/**`.
    pub show: String,
    /// Endpoints to connect to (`tcp/HOST:PORT`, `udp/HOST:PORT`): routers
    /// or other peers.
    pub connect: Vec<String>,
    /// Endpoints to listen on, for peers that connect to this one.
    pub listen: Vec<String>,
    /// Whether to find peers by multicast scouting on the local network
    /// (Zenoh's default); off, only the endpoints above are used.
    pub scouting: bool,
    /// How this participant joins the Zenoh network.
    pub mode: ZenohMode,
}

/// How a participant joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ZenohMode {
    /// A peer: it connects to routers and to other peers, directly where
    /// it learns of them.
    #[default]
    Peer,
    /// A client: through the one router (or peer) it connects to only.
    Client,
    /// A router: it routes for the clients and peers that connect to it,
    /// and to other routers (`chorus router`).
    Router,
}

impl ZenohMode {
    #[cfg(feature = "zenoh")]
    fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

impl ZenohConfig {
    /// The show's name checked (a key chunk, as a robot's name is).
    pub fn validate(&self) -> Result<(), ZenohError> {
        let ok = !self.show.is_empty()
            && self.show.len() <= 32
            && self
                .show
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-'));
        if ok {
            Ok(())
        } else {
            Err(ZenohError::Show(self.show.clone()))
        }
    }

    /// The session's configuration: a peer, with these endpoints.
    #[cfg(feature = "zenoh")]
    fn session_config(&self) -> Result<zenoh::Config, ZenohError> {
        self.validate()?;
        let mut c = zenoh::Config::default();
        let json = |v: &[String]| serde_json::to_string(v).map_err(|e| ZenohError::Config(e.to_string()));
        let set = |c: &mut zenoh::Config, key: &str, value: &str| {
            c.insert_json5(key, value)
                .map_err(|e| ZenohError::Config(format!("{key}: {e}")))
        };
        set(&mut c, "mode", &format!("\"{}\"", self.mode.as_str()))?;
        set(&mut c, "connect/endpoints", &json(&self.connect)?)?;
        // A link that comes back is taken up again within half a second
        // (Zenoh's default backs off to 4 s: a show cannot wait that).
        set(
            &mut c,
            "connect/retry",
            r#"{"period_init_ms": 200, "period_max_ms": 500, "period_increase_factor": 2}"#,
        )?;
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", &json(&self.listen)?)?;
        }
        set(
            &mut c,
            "scouting/multicast/enabled",
            if self.scouting { "true" } else { "false" },
        )?;
        Ok(c)
    }

    /// Opens a session on this configuration.
    #[cfg(feature = "zenoh")]
    pub async fn open(&self) -> Result<zenoh::Session, ZenohError> {
        let config = self.session_config()?;
        zenoh::open(config)
            .await
            .map_err(|e| ZenohError::Session(e.to_string()))
    }

    /// Where robot `name` puts its state.
    pub fn state_key(&self, name: &str) -> String {
        format!("chorus/{}/state/{name}", self.show)
    }

    /// Every robot's state.
    pub fn states(&self) -> String {
        format!("chorus/{}/state/*", self.show)
    }

    /// Where node `node` puts its means.
    pub fn mean_key(&self, node: &str) -> String {
        format!("chorus/{}/mean/{node}", self.show)
    }

    /// Every node's means.
    pub fn means(&self) -> String {
        format!("chorus/{}/mean/*", self.show)
    }
}

/// A Zenoh router on `config`'s endpoints (its show unused) until `done`
/// says so (asked every 50 ms), on a runtime of its own.
pub fn run_router(config: &ZenohConfig, done: impl Fn() -> bool) -> Result<(), ZenohError> {
    #[cfg(feature = "zenoh")]
    {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| ZenohError::Session(e.to_string()))?;
        rt.block_on(async {
            let session = config.open().await?;
            tracing::info!(zid = %session.zid(), listen = ?config.listen, connect = ?config.connect, "a Zenoh router");
            while !done() {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            session.close().await.map_err(|e| ZenohError::Session(e.to_string()))
        })
    }
    #[cfg(not(feature = "zenoh"))]
    {
        let _ = (config, done);
        Err(ZenohError::NotBuilt)
    }
}

/// One message of the protocol from a sample's payload (`…;`), if it is
/// one.
#[cfg(feature = "zenoh")]
pub fn message_of(sample: &zenoh::sample::Sample) -> Option<Message> {
    let bytes = sample.payload().to_bytes();
    Message::parse(bytes.strip_suffix(b";")?).ok()
}

/// The name a key ends with.
#[cfg(feature = "zenoh")]
fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}

/// The server's Zenoh transport: the states heard on the show's key space
/// into the table (each robot one more participant), and each broadcast's
/// mean, with the states of the server's own connections, out onto it.
/// Runs until the session fails; a failure is logged.
#[cfg(feature = "zenoh")]
pub(super) async fn serve(shared: Arc<Shared>, mut rx: watch::Receiver<Arc<Broadcast>>, config: ZenohConfig) {
    if let Err(e) = serve_until_error(&shared, &mut rx, &config).await {
        tracing::error!(show = %config.show, "the quorum over Zenoh stopped: {e}");
    }
}

#[cfg(feature = "zenoh")]
async fn serve_until_error(
    shared: &Shared,
    rx: &mut watch::Receiver<Arc<Broadcast>>,
    config: &ZenohConfig,
) -> Result<(), ZenohError> {
    let session = config.open().await?;
    let node = session.zid().to_string();
    let fail = |e: zenoh::Error| ZenohError::Session(e.to_string());
    // States put by this session (its own connections') are not taken
    // back: the table has them already.
    let states = session
        .declare_subscriber(config.states())
        .allowed_origin(zenoh::sample::Locality::Remote)
        .await
        .map_err(fail)?;
    let means = session.declare_publisher(config.mean_key(&node)).await.map_err(fail)?;
    tracing::info!(show = %config.show, node, "a quorum node on Zenoh");
    // Each robot heard: its table id and when it was last heard (s).
    let mut heard: HashMap<String, (u64, f64)> = HashMap::new();
    let mut next_id = FIRST_ID;
    let mut sweep = tokio::time::interval(Duration::from_secs(1));
    let mut out = String::new();
    loop {
        tokio::select! {
            sample = states.recv_async() => {
                let Ok(sample) = sample else { return Ok(()) };
                let name = last_chunk(sample.key_expr().as_str()).to_string();
                if !crate::protocol::valid_name(&name) || (!heard.contains_key(&name) && heard.len() >= MAX_HEARD) {
                    continue;
                }
                let Some(Message::State(s)) = message_of(&sample) else {
                    tracing::debug!(%name, "a sample on the states' keys that is no state: not taken");
                    continue;
                };
                let now = unix_now();
                let mut table = shared.table();
                let id = match heard.get_mut(&name) {
                    Some((id, at)) => {
                        *at = now;
                        *id
                    }
                    None => {
                        let id = next_id;
                        next_id += 1;
                        heard.insert(name.clone(), (id, now));
                        table.connect(id);
                        table.handle(id, Message::Hello { name, role: Role::Robot, drives: Drives::Sim }, now);
                        id
                    }
                };
                table.handle(id, Message::State(s), now);
            }
            changed = rx.changed() => {
                if changed.is_err() {
                    return Ok(());
                }
                let b = rx.borrow_and_update().clone();
                // A mean of nobody says nothing, and the freshest mean is
                // the one a robot takes: a node that hears no robot (just
                // started, or cut off) puts none, so that it cannot
                // uncouple the robots that other nodes serve.
                if b.n > 0 {
                    means.put(b.mean.clone()).await.map_err(fail)?;
                }
                let local: Vec<(String, StateMsg)> = shared.table().heard_states(unix_now(), 0..FIRST_ID);
                for (name, s) in local {
                    out.clear();
                    Message::State(s).write_to(&mut out);
                    session.put(config.state_key(&name), out.clone()).await.map_err(fail)?;
                }
            }
            _ = sweep.tick() => {
                let now = unix_now();
                let gone: Vec<String> = heard
                    .iter()
                    .filter(|(_, (_, at))| now - at > FORGET_AFTER_S)
                    .map(|(name, _)| name.clone())
                    .collect();
                let mut table = shared.table();
                for name in gone {
                    if let Some((id, _)) = heard.remove(&name) {
                        table.disconnect(id);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod config_tests {
    use super::*;
    use crate::quorum::ServerConfig;

    fn show(name: &str) -> ZenohConfig {
        ZenohConfig {
            show: name.into(),
            connect: Vec::new(),
            listen: Vec::new(),
            scouting: false,
            mode: ZenohMode::Peer,
        }
    }

    /// A show's name is one key chunk; a keyed show stays on the sockets;
    /// a build without Zenoh says so rather than run without it.
    #[test]
    fn a_show_on_zenoh_is_checked_before_it_starts() {
        assert!(show("gala-2026.hall_b").validate().is_ok());
        for bad in ["", "a/b", "*", "gala show", &"x".repeat(33)] {
            assert!(matches!(show(bad).validate(), Err(ZenohError::Show(_))), "{bad:?}");
        }
        assert_eq!(show("gala").state_key("nao1"), "chorus/gala/state/nao1");
        assert_eq!(show("gala").means(), "chorus/gala/mean/*");
        let mut config = ServerConfig {
            zenoh: Some(show("gala")),
            ..ServerConfig::default()
        };
        let built = config.check_zenoh();
        if cfg!(feature = "zenoh") {
            assert!(built.is_ok(), "{built:?}");
        } else {
            assert!(matches!(built, Err(ZenohError::NotBuilt)), "{built:?}");
        }
        config.show_key = Some(crate::protocol::auth::ShowKey::new(&[7u8; 32]).expect("a key"));
        assert!(config.check_zenoh().is_err());
    }
}

#[cfg(all(test, feature = "zenoh"))]
mod tests {
    use super::*;
    use crate::live::EmbeddedServer;
    use crate::quorum::ServerConfig;
    use crate::robot::RobotConfig;

    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port()
    }

    fn endpoint(port: u16) -> String {
        format!("tcp/127.0.0.1:{port}")
    }

    /// Two quorum nodes and four robots on one show's key space (loopback,
    /// no scouting), the robots started a quarter cycle apart; one node is
    /// dropped 5 s in. The robots converge, keep their means from the
    /// other node with no gap a robot's coupling notices (every step
    /// coupled but the first), and stay together to the end; a robot on
    /// TCP to the surviving node is one of the group (its state reaches the
    /// show's keys, its means come from the same table); and a stranger's
    /// means stamped far ahead, which would be the freshest for good, are
    /// not taken.
    #[test]
    fn the_loss_of_a_quorum_node_costs_the_robots_nothing() {
        let show = format!("test-{}", std::process::id());
        let (pa, pb) = (free_port(), free_port());
        let node = |listen: u16, connect: u16| ZenohConfig {
            show: show.clone(),
            connect: vec![endpoint(connect)],
            listen: vec![endpoint(listen)],
            scouting: false,
            mode: ZenohMode::Peer,
        };
        let a = EmbeddedServer::start(ServerConfig {
            zenoh: Some(node(pa, pb)),
            ..ServerConfig::default()
        })
        .expect("node a");
        let b = EmbeddedServer::start(ServerConfig {
            zenoh: Some(node(pb, pa)),
            ..ServerConfig::default()
        })
        .expect("node b");
        let dir = std::env::temp_dir().join(format!("chorus-zenoh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a scratch folder");
        let seconds = 12.0;
        // Periods 0.4 % apart, as no two robots run alike: uncoupled, they
        // drift a few ms a second apart.
        let start = |k: usize, name: String, phase: f64, zenoh: Option<ZenohConfig>, server: String| {
            let config = RobotConfig {
                server,
                name: name.clone(),
                period_s: 2.0 * (1.0 + 0.004 * (k as f64 - 2.0)),
                initial_phase: phase,
                join: false,
                duration_s: Some(seconds),
                trace: Some(dir.join(format!("{name}.csv"))),
                zenoh,
                ..RobotConfig::default()
            };
            let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
            std::thread::spawn(move || crate::robot::run(config, stop))
        };
        let on_zenoh = ZenohConfig {
            show: show.clone(),
            connect: vec![endpoint(pa), endpoint(pb)],
            listen: Vec::new(),
            scouting: false,
            mode: ZenohMode::Peer,
        };
        let mut robots: Vec<_> = (0..4)
            .map(|k| {
                let phase = std::f64::consts::FRAC_PI_2 * k as f64;
                start(k, format!("z{k}"), phase, Some(on_zenoh.clone()), String::new())
            })
            .collect();
        robots.push(start(4, "tcp".into(), 2.5, None, b.addr.to_string()));
        // A stranger on the show's keys: means stamped 1 000 s ahead (the
        // freshest for good, were they taken) at a phase of its own.
        let liar_config = ZenohConfig {
            connect: vec![endpoint(pa), endpoint(pb)],
            listen: Vec::new(),
            ..on_zenoh.clone()
        };
        let liar_done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let liar = {
            let done = liar_done.clone();
            std::thread::spawn(move || {
                let rt = tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .enable_all()
                    .build()
                    .expect("a runtime");
                rt.block_on(async {
                    let session = liar_config.open().await.expect("the liar's session");
                    while !done.load(std::sync::atomic::Ordering::Relaxed) {
                        let lie = Message::Mean(crate::protocol::MeanMsg {
                            time: unix_now() + 1000.0,
                            mx: 1.0,
                            dmx: 0.0,
                            my: 0.0,
                            dmy: std::f64::consts::PI,
                            n: 5,
                            kappa: 1.0,
                        });
                        let _ = session.put(liar_config.mean_key("liar"), lie.to_wire()).await;
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                    let _ = session.close().await;
                });
            })
        };
        std::thread::sleep(Duration::from_secs(5));
        drop(a);
        let summaries: Vec<_> = robots
            .into_iter()
            .map(|r| r.join().expect("a robot ran").expect("a robot ran"))
            .collect();
        liar_done.store(true, std::sync::atomic::Ordering::Relaxed);
        liar.join().expect("the liar ran");
        for s in &summaries {
            eprintln!("{s:?}");
            assert!(
                s.coupled_steps as f64 >= 0.85 * s.steps as f64,
                "coupled too little: {s:?}"
            );
        }
        // Both nodes' means at first, then b's alone, 50 a second each.
        for s in &summaries[..4] {
            assert!(s.means_by_zenoh as f64 >= 50.0 * (seconds - 1.0), "{s:?}");
        }
        let traces: Vec<Vec<crate::robot::trace::TraceRow>> = (0..4)
            .map(|k| format!("z{k}"))
            .chain(["tcp".to_string()])
            .map(|name| crate::robot::trace::read_trace(&dir.join(format!("{name}.csv"))).expect("a trace"))
            .collect();
        let refs: Vec<&[crate::robot::trace::TraceRow]> = traces.iter().map(Vec::as_slice).collect();
        let end = refs
            .iter()
            .filter_map(|r| r.last().map(|x| x.time))
            .fold(f64::INFINITY, f64::min);
        // The group's speed, near enough for milliseconds of spread.
        let omega = std::f64::consts::TAU / 2.0;
        // From the start to the end, all five that have a phase.
        let samples = crate::analysis::timeline(&refs, end - seconds + 1.0, end - 0.2, 0.05, omega, 5);
        let widest_after = |from: f64| {
            samples
                .iter()
                .filter(|s| s.t >= from)
                .map(|s| s.spread.max_ms)
                .fold(0.0, f64::max)
        };
        let drop_at = end - seconds + 5.0;
        // Every instant has all five (a sample is made only then).
        let due = ((seconds - 1.2) / 0.05) as usize;
        assert!(
            samples.len() + 2 >= due,
            "{} samples of {due}: robots missing from the traces",
            samples.len()
        );
        let first = samples.first().map_or(0.0, |s| s.spread.max_ms);
        eprintln!("widest gap at the start {first:.1} ms");
        eprintln!(
            "widest gap from 1 s before the drop {:.2} ms, in the last 2 s {:.2} ms",
            widest_after(drop_at - 1.0),
            widest_after(end - 2.0)
        );
        assert!(
            widest_after(drop_at - 1.0) < 10.0,
            "the group came apart around the drop"
        );
        // Against the theory: coupled by N·ω·κ·(mean − own), robot i settles
        // (Ω − ωᵢ)/(N ω κ) rad behind the group, so the widest gap is
        // (ω_max − ω_min)/(N ω κ) rad: N = 5, κ = 1.
        let speeds: Vec<f64> = (0..5)
            .map(|k| std::f64::consts::TAU / (2.0 * (1.0 + 0.004 * (k as f64 - 2.0))))
            .collect();
        let spread_of_speeds = speeds.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
            - speeds.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        let predicted_ms = spread_of_speeds / (5.0 * omega * 1.0) / omega * 1e3;
        let measured_ms = widest_after(end - 2.0);
        eprintln!("widest gap {measured_ms:.2} ms, theory {predicted_ms:.2} ms");
        assert!(
            (0.7..1.5).contains(&(measured_ms / predicted_ms)),
            "widest gap {measured_ms:.2} ms against the theory's {predicted_ms:.2} ms"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
