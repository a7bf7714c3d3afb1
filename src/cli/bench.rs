//! `chorus bench`: measurements of the running system (the criterion
//! benches in benches/ measure the pure cores).

use std::io::{BufRead as _, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use clap::{Args, Subcommand};

use chorus::hostile::{quantile, resident_kib, Attack, AttackKind, HonestProbe};

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Hostile load on a `chorus server` (a child process on loopback):
    /// the honest robots' answer age and the server's memory, with no
    /// attack and under each in turn.
    Hostile(HostileArgs),
    /// Honest load on a `chorus server` (a child process on loopback): N
    /// robots on real sockets at R states a second, the age of every mean
    /// they get back, the throughput, the server's CPU and memory; with
    /// `--mosquitto`, the same generator against mosquitto and an
    /// aggregator client, in the same run.
    Server(ServerLoadArgs),
    /// A show on Zenoh, every participant a process on loopback: two
    /// routers whose link is cut and healed, three quorum nodes killed one
    /// by one, robots split between the routers; the widest gap between
    /// their phases through it (the build needs `--features zenoh`).
    Zenoh(super::bench_zenoh::ZenohBenchArgs),
    /// Two groups bridged by one robot, in one process with the agents'
    /// core and the nodes' table (`swarm::bridge`): the rate their gap
    /// closes at against ω κ / (1 + n ω κ τ), at the show's rates for
    /// several group sizes, then near-instant with a network delay.
    Bridge(BridgeArgs),
}

#[derive(Args, Debug)]
pub struct BridgeArgs {
    /// Robots in each group, one run each (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "3,6,12,24")]
    groups: Vec<usize>,
    /// The rates of the states and of the means for the show's runs, Hz,
    /// one set of runs each (comma-separated); the loops run at 100 Hz or
    /// at this rate where it is higher.
    #[arg(long, value_delimiter = ',', default_value = "50")]
    rates_hz: Vec<f64>,
    /// Network delays for the near-instant runs, ms (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "0,10,20")]
    delays_ms: Vec<f64>,
    /// Print the figures as JSON too.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
pub struct ServerLoadArgs {
    /// Robot counts, one run each (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "100,300,1000")]
    robots: Vec<usize>,
    /// States each robot sends a second.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// Seconds measured at each count.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds between connecting and measuring.
    #[arg(long, default_value_t = 3.0)]
    warmup: f64,
    /// How the robots' states and means travel to and from the server,
    /// each measured (comma-separated): `stream` on their connections (the
    /// paper's protocol), `datagram` by UDP beside them, as agents do where
    /// the server's UDP port answers, `multicast` by UDP with the means by
    /// the server's multicast group (`--multicast`).
    #[arg(long, value_delimiter = ',', default_value = "stream,datagram")]
    transports: Vec<Transport>,
    /// Robots that share one UDP socket on the datagram transport (1: each
    /// its own, as on a network). The server sends each robot its own
    /// datagram either way; sharing spares the generator, on the server's
    /// cores, a socket's wake-up per datagram.
    #[arg(long, default_value_t = 1)]
    robots_per_socket: usize,
    /// Also measure mosquitto (Debian's `mosquitto`, started here) with an
    /// aggregator client, by the same generator.
    #[arg(long)]
    mosquitto: bool,
    /// Also measure the server of another chorus binary (an earlier
    /// build), by the same generator in the same run.
    #[arg(long, value_name = "EXE")]
    also_server: Option<std::path::PathBuf>,
    /// Print the figures as JSON too.
    #[arg(long)]
    json: bool,
}

/// How `bench server`'s robots reach the server.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    /// On their connections.
    Stream,
    /// By datagram beside them, the means by the server's multicast group
    /// (on loopback).
    Multicast,
    /// By datagram beside them.
    Datagram,
}

/// The group `bench server` gives a server for its multicast robots (an
/// administratively scoped address, on loopback only).
const BENCH_GROUP: std::net::Ipv4Addr = std::net::Ipv4Addr::new(239, 255, 70, 1);

impl Transport {
    fn target(self, addr: SocketAddr, group: Option<std::net::SocketAddrV4>) -> chorus::load::Target {
        match (self, group) {
            (Self::Stream, _) => chorus::load::Target::Chorus(addr),
            (Self::Multicast, Some(group)) => chorus::load::Target::ChorusMulticast(addr, group),
            (Self::Datagram | Self::Multicast, _) => chorus::load::Target::ChorusDatagrams(addr),
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::Stream => "",
            Self::Multicast => ", multicast",
            Self::Datagram => ", datagrams",
        }
    }

    /// The group for a multicast run (on a port free now), and the
    /// server's arguments for it.
    fn group(self) -> anyhow::Result<(Option<std::net::SocketAddrV4>, Vec<String>)> {
        if self != Self::Multicast {
            return Ok((None, Vec::new()));
        }
        let free = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free port for the group")?;
        let group = std::net::SocketAddrV4::new(BENCH_GROUP, free.local_addr()?.port());
        Ok((Some(group), vec!["--multicast".into(), group.to_string()]))
    }
}

#[derive(Args, Debug)]
pub struct HostileArgs {
    /// Honest robots.
    #[arg(long, default_value_t = 8)]
    robots: usize,
    /// Seconds each phase is measured.
    #[arg(long, default_value_t = 10.0)]
    phase: f64,
    /// The server's --max-connections.
    #[arg(long, default_value_t = 64)]
    max_connections: usize,
    /// Hostile connections for the attacks that open many (past the cap:
    /// this many more than the server holds).
    #[arg(long, default_value_t = 48)]
    connections: usize,
    /// Print the figures as JSON too.
    #[arg(long)]
    json: bool,
}

pub fn bench(c: BenchCommand) -> anyhow::Result<()> {
    match c {
        BenchCommand::Hostile(a) => hostile(a),
        BenchCommand::Server(a) => server_load(a),
        BenchCommand::Zenoh(a) => super::bench_zenoh::zenoh_show(a),
        BenchCommand::Bridge(a) => bridge(a),
    }
}

fn bridge(a: BridgeArgs) -> anyhow::Result<()> {
    use chorus::swarm::bridge::{run, BridgeConfig, BridgeTakes};
    if a.groups.iter().any(|&n| n == 0 || n > 1000) {
        anyhow::bail!("--groups: each group holds 1 to 1000 robots");
    }
    if a.delays_ms.iter().any(|d| !(0.0..=500.0).contains(d)) {
        anyhow::bail!("--delays-ms: each delay is 0 to 500 ms");
    }
    if a.rates_hz.iter().any(|r| !(1.0..=1000.0).contains(r)) {
        anyhow::bail!("--rates-hz: each rate is 1 to 1000 Hz");
    }
    let show = BridgeConfig::default();
    let mut configs: Vec<(String, BridgeConfig)> = Vec::new();
    for &rate in &a.rates_hz {
        let loop_hz = show.loop_hz.max(rate);
        for &group in &a.groups {
            configs.push((
                format!("loops {loop_hz} Hz, states and means {rate} Hz"),
                BridgeConfig {
                    group,
                    loop_hz,
                    send_hz: rate,
                    broadcast_hz: rate,
                    ..show.clone()
                },
            ));
        }
    }
    for &d in &a.delays_ms {
        for (group, takes) in [
            (3, BridgeTakes::Freshest),
            (12, BridgeTakes::Freshest),
            (12, BridgeTakes::GroupA),
        ] {
            let what = match takes {
                BridgeTakes::Freshest => "freshest",
                BridgeTakes::GroupA => "group A's",
            };
            configs.push((
                format!("1 kHz, delay {d} ms, the bridge takes {what} mean"),
                BridgeConfig {
                    group,
                    loop_hz: 1000.0,
                    send_hz: 1000.0,
                    broadcast_hz: 1000.0,
                    delay_s: d / 1e3,
                    takes,
                    ..show.clone()
                },
            ));
        }
    }
    println!("two groups bridged by one robot, in one process (the paper's mean, κ = 1, T = 2 s):");
    println!("| rates | n | τ | rate | theory ω κ/(1 + n ω κ τ) | ω κ | steady gap | theory |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut all = Vec::new();
    for (what, c) in &configs {
        let r = run(c);
        println!(
            "| {what} | {} | {:.1} ms | {:.2} /s | {:.2} /s | {:.2} /s | {:.4} rad | {:.4} rad |",
            c.group,
            1e3 * c.state_age_s(),
            r.rate_per_s,
            r.rate_theory_per_s,
            r.omega_kappa,
            r.steady_gap_rad,
            r.steady_gap_theory_rad
        );
        all.push(serde_json::json!({"rates": what, "group": c.group, "state_age_s": c.state_age_s(), "run": r}));
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    }
    Ok(())
}

/// A server child, killed when dropped.
struct ServerProcess(Child);

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_server(max_connections: usize) -> anyhow::Result<(ServerProcess, SocketAddr)> {
    let exe = std::env::current_exe().context("finding this chorus binary")?;
    start_server_exe(&exe, max_connections, &[])
}

/// `exe server` (a chorus binary) on a free loopback port, with `extra`
/// arguments.
fn start_server_exe(
    exe: &std::path::Path,
    max_connections: usize,
    extra: &[String],
) -> anyhow::Result<(ServerProcess, SocketAddr)> {
    let mut child = Command::new(exe)
        .args(["server", "--listen", "127.0.0.1:0", "--max-connections"])
        .arg(max_connections.to_string())
        .args(extra)
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("starting chorus server")?;
    let stdout = child.stdout.take().context("the server's output")?;
    let server = ServerProcess(child);
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .context("reading the server's address")?;
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .with_context(|| format!("the server said {line:?}, not its address"))?
        .parse()
        .context("the server's address")?;
    Ok((server, addr))
}

/// CPU seconds (user and system) a process has used, from
/// /proc/PID/stat in its clock ticks (USER_HZ, 100 on Linux).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command may hold spaces: the fields start after its `)`.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = |k: usize| fields.get(k)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

/// mosquitto, on a free loopback port, killed when dropped.
struct Broker {
    child: Child,
    dir: std::path::PathBuf,
    addr: SocketAddr,
}

impl Drop for Broker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn start_broker(connections: usize) -> anyhow::Result<Broker> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .context("finding a free port for mosquitto")?
        .port();
    let dir = std::env::temp_dir().join(format!("chorus-bench-mosquitto-{}-{port}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let conf = dir.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\nmax_connections {}\npersistence false\n",
            connections + 16
        ),
    )
    .with_context(|| format!("writing {}", conf.display()))?;
    let child = Command::new("mosquitto")
        .arg("-c")
        .arg(&conf)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting mosquitto (Debian's `mosquitto`: scripts/setup.sh test installs it)")?;
    let addr: SocketAddr = ([127, 0, 0, 1], port).into();
    let broker = Broker { child, dir, addr };
    let mut broker = broker;
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        // A mosquitto that exited (its port taken meanwhile) must not leave
        // the measurement to whoever holds the port.
        if !matches!(broker.child.try_wait(), Ok(None)) {
            bail!("mosquitto exited at start (is {addr} taken?)");
        }
        if std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return Ok(broker);
        }
        if Instant::now() > deadline {
            bail!("mosquitto did not open {addr} within 5 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One run of `bench server`.
#[derive(Debug, serde::Serialize)]
struct ServerLoadFigures {
    quorum: String,
    #[serde(flatten)]
    load: chorus::load::LoadFigures,
    /// The server's (or broker's) CPU over the measurement, % of one core.
    quorum_cpu_percent: f64,
    /// The generator's own (with the aggregator's, for MQTT).
    generator_cpu_percent: f64,
    /// The server's resident memory as the measurement began and ended.
    quorum_rss_kib: (u64, u64),
}

fn measure_quorum(
    quorum: &str,
    pid: u32,
    target: chorus::load::Target,
    config: chorus::load::LoadConfig,
) -> anyhow::Result<ServerLoadFigures> {
    let me = std::process::id();
    let mut marks = Vec::new();
    let load = chorus::load::run(target, config, |_| {
        marks.push((
            cpu_seconds(pid).unwrap_or(f64::NAN),
            cpu_seconds(me).unwrap_or(f64::NAN),
            resident_kib(pid).unwrap_or(0),
        ));
    })
    .with_context(|| format!("loading {quorum} with {} robots", config.robots))?;
    let (start, end) = match marks[..] {
        [a, b] => (a, b),
        _ => bail!("the load did not report its measurement"),
    };
    let percent = |a: f64, b: f64| (b - a) / load.seconds * 100.0;
    Ok(ServerLoadFigures {
        quorum: quorum.to_string(),
        quorum_cpu_percent: percent(start.0, end.0),
        generator_cpu_percent: percent(start.1, end.1),
        quorum_rss_kib: (start.2, end.2),
        load,
    })
}

fn server_load(a: ServerLoadArgs) -> anyhow::Result<()> {
    chorus::bounds::check("--rate", a.rate, 1.0..=200.0, " Hz")?;
    chorus::bounds::check("--seconds", a.seconds, 0.5..=600.0, " s")?;
    chorus::bounds::check("--warmup", a.warmup, 0.0..=60.0, " s")?;
    if a.robots.is_empty() || a.robots.iter().any(|&n| n == 0 || n > 20_000) {
        bail!("--robots takes counts from 1 to 20 000");
    }
    let mut figures = Vec::new();
    outln!(
        "{:<26} {:>6} {:>9} {:>10} {:>8} {:>8} {:>9} {:>13} {:>7} {:>7} {:>15}",
        "quorum",
        "robots",
        "connected",
        "answers/s",
        "of due",
        "p50 ms",
        "p99 ms",
        "robot Hz",
        "CPU %",
        "gen %",
        "RSS MiB"
    );
    for &n in &a.robots {
        let config = chorus::load::LoadConfig {
            robots: n,
            rate_hz: a.rate,
            mean_rate_hz: 50.0,
            warmup_s: a.warmup,
            measure_s: a.seconds,
            robots_per_socket: a.robots_per_socket,
        };
        let mut runs = Vec::new();
        let this = std::env::current_exe().context("finding this chorus binary")?;
        for &transport in &a.transports {
            let (group, extra) = transport.group()?;
            let (server, addr) = start_server_exe(&this, n + 16, &extra)?;
            runs.push(measure_quorum(
                &format!("chorus server{}", transport.label()),
                server.0.id(),
                transport.target(addr, group),
                config,
            )?);
            drop(server);
            if let Some(exe) = &a.also_server {
                let (server, addr) = start_server_exe(exe, n + 16, &extra)
                    .with_context(|| format!("starting {} server", exe.display()))?;
                runs.push(measure_quorum(
                    &format!("the other server{}", transport.label()),
                    server.0.id(),
                    transport.target(addr, group),
                    config,
                )?);
            }
        }
        if a.mosquitto {
            let broker = start_broker(n)?;
            runs.push(measure_quorum(
                "mosquitto + aggregator",
                broker.child.id(),
                chorus::load::Target::Mqtt(broker.addr),
                config,
            )?);
        }
        for f in runs {
            let l = &f.load;
            if l.connected < l.robots {
                tracing::warn!(
                    "{}: {} of {} robots connected (raise the open-file limit, `ulimit -n`, past the robots)",
                    f.quorum,
                    l.connected,
                    l.robots
                );
            }
            outln!(
                "{:<26} {:>6} {:>9} {:>10.0} {:>7.1}% {:>8.2} {:>9.2} {:>6.1}–{:<6.1} {:>7.0} {:>7.0} {:>7.1}→{:<7.1}",
                f.quorum,
                l.robots,
                l.connected,
                l.answers as f64 / l.seconds,
                l.answers as f64 / l.answers_due.max(1.0) * 100.0,
                l.age_ms.0,
                l.age_ms.1,
                l.per_robot_hz.0,
                l.per_robot_hz.1,
                f.quorum_cpu_percent,
                f.generator_cpu_percent,
                f.quorum_rss_kib.0 as f64 / 1024.0,
                f.quorum_rss_kib.1 as f64 / 1024.0
            );
            figures.push(f);
        }
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&figures)?);
    }
    Ok(())
}

/// One phase's figures.
#[derive(Debug, serde::Serialize)]
struct PhaseFigures {
    load: String,
    means: usize,
    age_p50_ms: f64,
    age_p99_ms: f64,
    age_max_ms: f64,
    n_min: u32,
    n_max: u32,
    rss_max_kib: u64,
    attack_opened: u64,
    attack_closed: u64,
    attack_refused_full: u64,
    attack_name_in_use: u64,
    attack_mib_sent: f64,
}

fn hostile(a: HostileArgs) -> anyhow::Result<()> {
    if a.robots == 0 || a.robots + 2 > a.max_connections {
        bail!("--robots must be 1 to --max-connections − 2");
    }
    chorus::bounds::check("--phase", a.phase, 1.0..=600.0, " s")?;
    let (server, addr) = start_server(a.max_connections)?;
    let pid = server.0.id();
    let probes = (1..=a.robots)
        .map(|i| HonestProbe::start(addr, &format!("r{i}"), 2.0))
        .collect::<std::io::Result<Vec<_>>>()
        .context("connecting the honest robots")?;
    std::thread::sleep(Duration::from_secs(2));
    for p in &probes {
        p.take();
    }
    outln!(
        "{} honest robots on {addr}; server --max-connections {}; {} s a phase",
        a.robots,
        a.max_connections,
        a.phase
    );
    let loads: Vec<Option<AttackKind>> = std::iter::once(None)
        .chain(AttackKind::ALL.iter().copied().map(Some))
        .chain(std::iter::once(None))
        .collect();
    let mut figures = Vec::new();
    for (i, load) in loads.iter().enumerate() {
        let connections = match load {
            Some(AttackKind::PastCap) => a.max_connections - a.robots + a.connections,
            _ => a.connections,
        };
        let attack = load
            .map(|k| Attack::start(addr, k, connections, "r1"))
            .transpose()
            .context("starting the attack")?;
        let start = Instant::now();
        let mut rss_max = 0;
        while start.elapsed().as_secs_f64() < a.phase {
            rss_max = rss_max.max(resident_kib(pid).unwrap_or(0));
            std::thread::sleep(Duration::from_millis(100));
        }
        let (mut ages, mut ns) = (Vec::new(), Vec::new());
        for p in &probes {
            let log = p.take();
            ages.extend(log.ages_s.iter().map(|s| s * 1e3));
            ns.extend(log.n);
        }
        let counts = attack.as_ref().map(|x| &x.counts);
        let count = |f: fn(&chorus::hostile::AttackCounts) -> &std::sync::atomic::AtomicU64| {
            counts.map_or(0, |c| f(c).load(std::sync::atomic::Ordering::Relaxed))
        };
        let label = match load {
            Some(k) => k.name().to_string(),
            None if i == 0 => "none (before)".into(),
            None => "none (after)".into(),
        };
        figures.push(PhaseFigures {
            load: label,
            means: ages.len(),
            age_p50_ms: quantile(&ages, 0.5).unwrap_or(f64::NAN),
            age_p99_ms: quantile(&ages, 0.99).unwrap_or(f64::NAN),
            age_max_ms: quantile(&ages, 1.0).unwrap_or(f64::NAN),
            n_min: ns.iter().copied().min().unwrap_or(0),
            n_max: ns.iter().copied().max().unwrap_or(0),
            rss_max_kib: rss_max,
            attack_opened: count(|c| &c.opened),
            attack_closed: count(|c| &c.closed),
            attack_refused_full: count(|c| &c.refused_full),
            attack_name_in_use: count(|c| &c.name_in_use),
            attack_mib_sent: count(|c| &c.bytes) as f64 / (1024.0 * 1024.0),
        });
        drop(attack);
        // Let the server close what the attack left before the next phase.
        std::thread::sleep(Duration::from_secs(1));
        for p in &probes {
            p.take();
        }
    }
    outln!(
        "{:<28} {:>6} {:>8} {:>8} {:>8} {:>7} {:>9} {:>7} {:>7} {:>7}",
        "load",
        "means",
        "p50 ms",
        "p99 ms",
        "max ms",
        "N",
        "RSS MiB",
        "opened",
        "closed",
        "MiB out"
    );
    for f in &figures {
        outln!(
            "{:<28} {:>6} {:>8.3} {:>8.3} {:>8.3} {:>3}–{:<3} {:>9.1} {:>7} {:>7} {:>7.1}",
            f.load,
            f.means,
            f.age_p50_ms,
            f.age_p99_ms,
            f.age_max_ms,
            f.n_min,
            f.n_max,
            f.rss_max_kib as f64 / 1024.0,
            f.attack_opened,
            f.attack_closed,
            f.attack_mib_sent
        );
    }
    let base = figures.first().map_or(f64::NAN, |f| f.age_p99_ms);
    let worst = figures
        .iter()
        .map(|f| f.age_p99_ms - base)
        .fold(f64::NEG_INFINITY, f64::max);
    outln!("worst change of the answer age p99 against no attack: {worst:+.3} ms");
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&figures)?);
    }
    Ok(())
}
