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
    }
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
    let mut child = Command::new(exe)
        .args(["server", "--listen", "127.0.0.1:0", "--max-connections"])
        .arg(max_connections.to_string())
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
