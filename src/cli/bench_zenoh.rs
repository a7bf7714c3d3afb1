//! `chorus bench zenoh`: a show on Zenoh, every participant a process on
//! loopback (issue 20): two routers linked through a relay that can cut
//! the link, three quorum nodes (two on the first router, one on the
//! second), robots split between the routers. The link is cut and healed,
//! then the nodes are killed one by one; the robots' traces, on the one
//! clock of this machine, say the widest gap between any two of them
//! through it all.

use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context as _};
use clap::Args;

use chorus::clock::unix_now;
use chorus::swarm::bridge::{closing_rate_theory, fit_closing, period_of, BridgeConfig, GROUP_PHASES, PERIOD_S};

#[derive(Args, Debug)]
pub struct ZenohBenchArgs {
    /// Robots, half on each router.
    #[arg(long, default_value_t = 24)]
    robots: usize,
    /// Print the figures as JSON too.
    #[arg(long)]
    json: bool,
    /// Instead: two groups on two routers with no link between them, one
    /// robot joining both 6 s in; how fast the groups' gap closes, against
    /// the theory for that coupling graph.
    #[arg(long)]
    bridge: bool,
}

/// When each thing happens, s from the robots' start.
const CUT_AT_S: f64 = 8.0;
const HEAL_AT_S: f64 = 11.0;
const KILLS_AT_S: [f64; 2] = [17.0, 22.0];
const RUN_S: f64 = 27.0;
/// The gap the issue asks to stay under, ms.
const GOAL_MS: f64 = 10.0;

/// Children killed when dropped.
struct Children(Vec<(String, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Children {
    fn spawn(&mut self, name: &str, exe: &Path, args: &[String]) -> anyhow::Result<()> {
        let child = Command::new(exe)
            .args(args)
            .env("RUST_LOG", "error")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {name}"))?;
        self.0.push((name.to_string(), child));
        Ok(())
    }

    /// Kills the child called `name` (as a crash would: no goodbye).
    fn kill(&mut self, name: &str) {
        if let Some((_, c)) = self.0.iter_mut().find(|(n, _)| n == name) {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A TCP relay on loopback in front of `upstream` whose link can be cut:
/// cut, every connection through it is shut and new ones are closed at
/// once; healed, they are relayed again.
struct CuttableLink {
    port: u16,
    cut: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    open: Arc<Mutex<Vec<TcpStream>>>,
}

impl CuttableLink {
    fn start(upstream: u16) -> anyhow::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0").context("the link's port")?;
        listener.set_nonblocking(true)?;
        let port = listener.local_addr()?.port();
        let (cut, stop) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let open: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let (c, s, o) = (cut.clone(), stop.clone(), open.clone());
        std::thread::Builder::new().name("chorus-link".into()).spawn(move || {
            while !s.load(Ordering::Relaxed) {
                let Ok((inbound, _)) = listener.accept() else {
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                };
                if c.load(Ordering::Relaxed) {
                    continue; // dropped: closed at once
                }
                let Ok(outbound) = TcpStream::connect(("127.0.0.1", upstream)) else {
                    continue;
                };
                let _ = inbound.set_nonblocking(false);
                let _ = (inbound.set_nodelay(true), outbound.set_nodelay(true));
                for (from, to) in [(&inbound, &outbound), (&outbound, &inbound)] {
                    if let (Ok(mut from), Ok(mut to)) = (from.try_clone(), to.try_clone()) {
                        std::thread::spawn(move || {
                            let _ = std::io::copy(&mut from, &mut to);
                            let _ = to.shutdown(Shutdown::Both);
                        });
                    }
                }
                let mut open = o.lock().unwrap_or_else(|e| e.into_inner());
                open.push(inbound);
                open.push(outbound);
            }
        })?;
        Ok(Self { port, cut, stop, open })
    }

    fn set_cut(&self, cut: bool) {
        self.cut.store(cut, Ordering::Relaxed);
        if cut {
            for s in self.open.lock().unwrap_or_else(|e| e.into_inner()).drain(..) {
                let _ = s.shutdown(Shutdown::Both);
            }
        }
    }
}

impl Drop for CuttableLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.set_cut(true);
    }
}

fn free_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

fn sleep_until(t: f64) {
    let wait = t - unix_now();
    if wait > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(wait));
    }
}

/// What one window of the run measured.
#[derive(Debug, serde::Serialize)]
struct Window {
    what: String,
    from_s: f64,
    to_s: f64,
    /// The widest gap between any two robots over the window, ms.
    widest_ms: f64,
}

#[derive(Debug, serde::Serialize)]
struct ZenohFigures {
    robots: usize,
    windows: Vec<Window>,
    /// After the heal: how long until the widest gap was under the goal
    /// and stayed so, s.
    back_under_goal_after_heal_s: Option<f64>,
}

/// `--zenoh*` arguments for the show `show` through `routers`.
fn zenoh_args(show: &str, routers: &[u16], mode: &str) -> Vec<String> {
    let mut args: Vec<String> = vec!["--zenoh".into(), "--zenoh-show".into(), show.into()];
    for r in routers {
        args.push("--zenoh-connect".into());
        args.push(endpoint(*r));
    }
    args.push("--zenoh-mode".into());
    args.push(mode.into());
    args
}

/// `chorus robot` arguments: robot `name` of `period` from `phase`,
/// uncoupled until its first mean, for `seconds`, its trace to `trace`.
fn robot_args(name: &str, period: f64, phase: f64, seconds: f64, trace: &Path) -> Vec<String> {
    let mut args: Vec<String> = [
        "robot",
        "--name",
        name,
        "--period",
        &format!("{period}"),
        "--initial-phase",
        &format!("{phase}"),
        "--no-join",
        "--duration",
        &format!("{seconds}"),
        "--trace",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.push(trace.display().to_string());
    args
}

pub fn zenoh_show(a: ZenohBenchArgs) -> anyhow::Result<()> {
    if !cfg!(feature = "zenoh") {
        bail!("this chorus was built without Zenoh: build it with `--features zenoh`");
    }
    if a.robots < 2 {
        bail!("--robots must be at least 2");
    }
    if a.bridge {
        // The nodes' robust mean weighs out a lone state far from the rest,
        // which a bridge between groups apart is: measured with it and
        // with the paper's mean.
        let mut all = Vec::new();
        for paper_mean in [false, true] {
            all.push(bridged_groups(a.robots, paper_mean)?);
        }
        if a.json {
            println!("{}", serde_json::to_string_pretty(&all)?);
        }
        return Ok(());
    }
    let exe = std::env::current_exe().context("finding this chorus binary")?;
    let dir: PathBuf = std::env::temp_dir().join(format!("chorus-bench-zenoh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let show = format!("bench-{}", std::process::id());
    let (ra, rb) = (free_port()?, free_port()?);
    let link = CuttableLink::start(ra)?;
    let mut children = Children(Vec::new());
    children.spawn("router a", &exe, &["router".into(), "--listen".into(), endpoint(ra)])?;
    children.spawn(
        "router b",
        &exe,
        &[
            "router".into(),
            "--listen".into(),
            endpoint(rb),
            "--connect".into(),
            endpoint(link.port),
        ],
    )?;
    std::thread::sleep(Duration::from_secs(1));
    // Two nodes on the first router, one on the second.
    let nodes = [("node 1", ra), ("node 2", rb), ("node 3", ra)];
    for (name, router) in nodes {
        let mut args = vec!["server".to_string(), "--listen".into(), "127.0.0.1:0".into()];
        args.extend(zenoh_args(&show, &[router], "client"));
        children.spawn(name, &exe, &args)?;
    }
    std::thread::sleep(Duration::from_secs(1));
    let n = a.robots;
    let t0 = unix_now();
    for k in 0..n {
        let router = if k < n / 2 { ra } else { rb };
        // Spread round the cycle (the golden angle apart).
        let phase = (k as f64 * 2.399_963).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let mut args = robot_args(
            &format!("z{k}"),
            period_of(k, n),
            phase,
            RUN_S,
            &dir.join(format!("z{k}.csv")),
        );
        args.extend(zenoh_args(&show, &[router], "client"));
        children.spawn(&format!("robot {k}"), &exe, &args)?;
    }
    sleep_until(t0 + CUT_AT_S);
    link.set_cut(true);
    sleep_until(t0 + HEAL_AT_S);
    link.set_cut(false);
    for (at, name) in KILLS_AT_S.iter().zip(["node 1", "node 3"]) {
        sleep_until(t0 + at);
        children.kill(name);
    }
    sleep_until(t0 + RUN_S + 1.5);
    drop(children);
    drop(link);
    // The traces, on this machine's one clock.
    let mut traces = Vec::new();
    for k in 0..n {
        let path = dir.join(format!("z{k}.csv"));
        traces.push(chorus::robot::trace::read_trace(&path).with_context(|| format!("reading {}", path.display()))?);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let refs: Vec<&[chorus::robot::trace::TraceRow]> = traces.iter().map(Vec::as_slice).collect();
    let omega = std::f64::consts::TAU / PERIOD_S;
    let samples = chorus::analysis::timeline(&refs, t0 + 1.0, t0 + RUN_S - 0.2, 0.02, omega, n);
    let widest = |from: f64, to: f64| {
        samples
            .iter()
            .filter(|s| s.t >= t0 + from && s.t < t0 + to)
            .map(|s| s.spread.max_ms)
            .fold(f64::NAN, f64::max)
    };
    let mut windows = vec![Window {
        what: "settled, every node up".into(),
        from_s: 5.0,
        to_s: CUT_AT_S,
        widest_ms: widest(5.0, CUT_AT_S),
    }];
    windows.push(Window {
        what: "the routers' link cut".into(),
        from_s: CUT_AT_S,
        to_s: HEAL_AT_S,
        widest_ms: widest(CUT_AT_S, HEAL_AT_S),
    });
    windows.push(Window {
        what: "from 2 s after the heal".into(),
        from_s: HEAL_AT_S + 2.0,
        to_s: KILLS_AT_S[0],
        widest_ms: widest(HEAL_AT_S + 2.0, KILLS_AT_S[0]),
    });
    for (k, (at, name)) in KILLS_AT_S
        .iter()
        .zip(["node 1 killed", "node 3 killed (node 2 alone)"])
        .enumerate()
    {
        let to = KILLS_AT_S.get(k + 1).copied().unwrap_or(RUN_S);
        windows.push(Window {
            what: name.into(),
            from_s: *at,
            to_s: to,
            widest_ms: widest(*at, to),
        });
    }
    let after_heal = chorus::analysis::settled_at(
        samples
            .iter()
            .filter(|s| s.t >= t0 + HEAL_AT_S && s.t < t0 + KILLS_AT_S[0])
            .map(|s| (s.t, s.spread.max_ms < GOAL_MS)),
        1.0,
    )
    .map(|t| t - (t0 + HEAL_AT_S));
    let figures = ZenohFigures {
        robots: n,
        windows,
        back_under_goal_after_heal_s: after_heal,
    };
    println!(
        "{n} robots on Zenoh, two routers, three quorum nodes ({} samples of all {n} robots every 20 ms):",
        samples.len()
    );
    println!("{:<34} {:>10} {:>12}", "window", "s", "widest ms");
    for w in &figures.windows {
        println!("{:<34} {:>4.0}–{:<5.0} {:>12.2}", w.what, w.from_s, w.to_s, w.widest_ms);
    }
    match after_heal {
        Some(s) => println!("under {GOAL_MS} ms again {s:.2} s after the link healed"),
        None => println!("not under {GOAL_MS} ms for good before the first kill"),
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&figures)?);
    }
    Ok(())
}

/// When the bridge joins, and how long the bridged run lasts, s.
const BRIDGE_AT_S: f64 = 6.0;
const BRIDGED_RUN_S: f64 = 13.0;

#[derive(Debug, serde::Serialize)]
struct BridgeFigures {
    robots: usize,
    /// Whether the nodes made the paper's mean (else the robust one).
    paper_mean: bool,
    /// The N in each group's means at the end.
    n_seen: (u32, u32),
    /// The gap between the two groups' mean phases when the bridge
    /// joined, rad.
    gap_at_bridge_rad: f64,
    /// Its steady value at the end, rad, and the theory's.
    steady_gap_rad: f64,
    steady_gap_theory_rad: f64,
    /// The rate it closed at (`swarm::bridge::fit_closing`), 1/s, the
    /// theory's with the show's delays (`closing_rate_theory`), and ω κ,
    /// the theory's without delay.
    rate_per_s: f64,
    rate_theory_per_s: f64,
    omega_kappa: f64,
    /// The mean age of a robot's own state in its group's mean that the
    /// theory takes: half the hold between states, half the hold between
    /// means (50 Hz each), s; Zenoh's own latency is not counted.
    state_age_s: f64,
    /// The widest gap within each group before the bridge, ms.
    within_groups_ms: f64,
}

/// Two groups, each a router and a quorum node with half the robots, and
/// no link between the routers; at BRIDGE_AT_S one robot joins both
/// routers (a peer with both endpoints). The theory is
/// `swarm::bridge`'s (docs/results.md section j): the gap closes at
/// ω κ / (1 + n ω κ τ), n robots a group, τ the mean age of a robot's own
/// state in its group's mean; the same module runs the same graph in one
/// process to check that law.
fn bridged_groups(n: usize, paper_mean: bool) -> anyhow::Result<BridgeFigures> {
    let exe = std::env::current_exe().context("finding this chorus binary")?;
    let dir: PathBuf = std::env::temp_dir().join(format!("chorus-bench-bridge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let show = format!("bridge-{}", std::process::id());
    let routers = [free_port()?, free_port()?];
    let mut children = Children(Vec::new());
    for (k, r) in routers.iter().enumerate() {
        children.spawn(
            &format!("router {k}"),
            &exe,
            &["router".into(), "--listen".into(), endpoint(*r)],
        )?;
    }
    std::thread::sleep(Duration::from_secs(1));
    for (k, r) in routers.iter().enumerate() {
        let mut args = vec!["server".to_string(), "--listen".into(), "127.0.0.1:0".into()];
        if paper_mean {
            args.push("--paper-mean".into());
        }
        args.extend(zenoh_args(&show, &[*r], "client"));
        children.spawn(&format!("node {k}"), &exe, &args)?;
    }
    std::thread::sleep(Duration::from_secs(1));
    let group = |k: usize| usize::from(k >= n / 2);
    let t0 = unix_now();
    for k in 0..n {
        let phase = GROUP_PHASES[group(k)] + 0.3 * ((k as f64 * 2.399_963).sin());
        let mut args = robot_args(
            &format!("z{k}"),
            period_of(k, n),
            phase,
            BRIDGED_RUN_S,
            &dir.join(format!("z{k}.csv")),
        );
        args.extend(zenoh_args(&show, &[routers[group(k)]], "client"));
        children.spawn(&format!("robot {k}"), &exe, &args)?;
    }
    sleep_until(t0 + BRIDGE_AT_S);
    let mut args = robot_args(
        "bridge",
        PERIOD_S,
        0.5 * (GROUP_PHASES[0] + GROUP_PHASES[1]),
        BRIDGED_RUN_S - BRIDGE_AT_S,
        &dir.join("bridge.csv"),
    );
    args.extend(zenoh_args(&show, &routers, "peer"));
    children.spawn("bridge", &exe, &args)?;
    sleep_until(t0 + BRIDGED_RUN_S + 1.5);
    drop(children);
    let mut traces = Vec::new();
    for k in 0..n {
        let path = dir.join(format!("z{k}.csv"));
        traces.push(chorus::robot::trace::read_trace(&path).with_context(|| format!("reading {}", path.display()))?);
    }
    let bridge = chorus::robot::trace::read_trace(&dir.join("bridge.csv")).context("reading the bridge's trace")?;
    let _ = std::fs::remove_dir_all(&dir);
    let omega = std::f64::consts::TAU / PERIOD_S;
    // Each group's mean phase every 10 ms, and their gap.
    let (a_refs, b_refs): (
        Vec<&[chorus::robot::trace::TraceRow]>,
        Vec<&[chorus::robot::trace::TraceRow]>,
    ) = {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (k, t) in traces.iter().enumerate() {
            if group(k) == 0 {
                a.push(t.as_slice());
            } else {
                b.push(t.as_slice());
            }
        }
        (a, b)
    };
    let dt = 0.01;
    let sa = chorus::analysis::timeline(&a_refs, t0 + 1.0, t0 + BRIDGED_RUN_S - 0.2, dt, omega, a_refs.len());
    let sb = chorus::analysis::timeline(&b_refs, t0 + 1.0, t0 + BRIDGED_RUN_S - 0.2, dt, omega, b_refs.len());
    let gaps: Vec<(f64, f64)> = sa
        .iter()
        .filter_map(|x| {
            let y = sb.iter().find(|y| (y.t - x.t).abs() < dt / 2.0)?;
            Some((
                x.t - t0,
                chorus::sync::wrap_angle(x.spread.mean_phase - y.spread.mean_phase),
            ))
        })
        .collect();
    // Where the bridge sits between the groups: (r − b)/(a − b), its median
    // while the gap is wide enough to tell.
    let mut places: Vec<f64> = sa
        .iter()
        .filter_map(|x| {
            let y = sb.iter().find(|y| (y.t - x.t).abs() < dt / 2.0)?;
            let r = chorus::analysis::phase_at(&bridge, x.t)?;
            let d = chorus::sync::wrap_angle(x.spread.mean_phase - y.spread.mean_phase);
            (d.abs() > 0.1).then(|| chorus::sync::wrap_angle(r - y.spread.mean_phase) / d)
        })
        .collect();
    places.sort_by(f64::total_cmp);
    let bridge_place = places.get(places.len() / 2).copied().unwrap_or(f64::NAN);
    let within_groups_ms = sa
        .iter()
        .chain(&sb)
        .filter(|s| s.t >= t0 + BRIDGE_AT_S - 2.0 && s.t < t0 + BRIDGE_AT_S)
        .map(|s| s.spread.max_ms)
        .fold(f64::NAN, f64::max);
    let at = |t: f64| {
        gaps.iter()
            .min_by(|x, y| (x.0 - t).abs().total_cmp(&(y.0 - t).abs()))
            .map_or(f64::NAN, |g| g.1)
    };
    let gap_at_bridge = at(BRIDGE_AT_S);
    let (steady, rate, fitted) = fit_closing(&gaps, BRIDGE_AT_S, 3.0);
    let kappa = 1.0;
    let state_age_s = BridgeConfig::default().state_age_s();
    let rate_theory = closing_rate_theory(n / 2, omega, kappa, state_age_s);
    // The groups' own speeds: the mean of their robots' natural speeds.
    let speed = |g: usize| {
        let ks: Vec<usize> = (0..n).filter(|&k| group(k) == g).collect();
        ks.iter().map(|&k| std::f64::consts::TAU / period_of(k, n)).sum::<f64>() / ks.len() as f64
    };
    // The N each group's node counts after the bridge: its robots and the
    // bridge, where it hears it.
    let n_seen = |g: usize| {
        let mut ns: Vec<u32> = traces
            .iter()
            .enumerate()
            .filter(|(k, _)| group(*k) == g)
            .flat_map(|(_, t)| t.iter().filter(|r| r.time >= t0 + BRIDGED_RUN_S - 3.0).map(|r| r.n))
            .collect();
        ns.sort_unstable();
        ns.get(ns.len() / 2).copied().unwrap_or(0)
    };
    let figures = BridgeFigures {
        robots: n,
        paper_mean,
        n_seen: (n_seen(0), n_seen(1)),
        gap_at_bridge_rad: gap_at_bridge,
        steady_gap_rad: steady,
        steady_gap_theory_rad: (speed(0) - speed(1)) / rate_theory,
        rate_per_s: rate,
        rate_theory_per_s: rate_theory,
        omega_kappa: omega * kappa,
        state_age_s,
        within_groups_ms,
    };
    println!(
        "two groups of {} robots on Zenoh, bridged by one robot {BRIDGE_AT_S} s in, the {} mean:",
        n / 2,
        if paper_mean { "paper's" } else { "robust" }
    );
    println!(
        "  N in each group's means at the end: {} and {}",
        figures.n_seen.0, figures.n_seen.1
    );
    println!("  the bridge sits {bridge_place:.2} of the way from group B to group A");
    println!("  within each group before the bridge: widest gap {within_groups_ms:.2} ms");
    println!(
        "  the groups' gap: {gap_at_bridge:.3} rad at the bridge, {steady:.4} rad steady (theory {:.4})",
        figures.steady_gap_theory_rad
    );
    println!(
        "  closing rate {rate:.2} /s over {fitted} samples (theory ω κ/(1 + n ω κ τ) = {:.2} /s at τ = {:.0} ms; ω κ = {:.2} /s without delay)",
        figures.rate_theory_per_s,
        1e3 * state_age_s,
        figures.omega_kappa
    );
    Ok(figures)
}
