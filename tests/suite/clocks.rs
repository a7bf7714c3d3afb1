//! Robots whose clocks disagree by seconds, with no NTP: each `chorus
//! robot` process runs under libfaketime (Debian's `faketime`) with its
//! clock shifted, some also running fast or slow, against `chorus server`
//! on the true clock. The robots measure their offset to the server's clock
//! with ping/pong and stamp everything in server time.
//!
//! The measurement is physical: an observer on the true clock sits between
//! each robot and the server (a loopback proxy) and notes, for every state
//! a robot sends, the robot's phase and the true time it arrived. The
//! timestamps the robots write are what is under test, so they are not
//! used. A robot's place in the group is the mean over the steady window of
//! its phase against ω·(true arrival time); a state's age when it is sent
//! (under a loop period) is the same for every robot and cancels in the
//! differences. Server and robots carry states along the rotation, which
//! costs no tempo (the paper's straight line brakes the group by a few
//! hundredths of a percent even here, which is not what is measured).
//!
//! The observer relays the clock pings that go as datagrams too (the
//! server's UDP port of its TCP port's number), and counts their pongs: the
//! robots must have read their clocks off them.

use std::f64::consts::{PI, TAU};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::Path;
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use chorus::clock::unix_now;
use chorus::live::{Conditions, ImpairedLink};
use chorus::protocol::{Frame, Framer, Message};

use super::procs::{self, bin, Proc};

const PERIOD_S: f64 = 2.0;
const OMEGA: f64 = TAU / PERIOD_S;
const LIBFAKETIME: &str = "/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1";

fn server() -> (Proc, String) {
    procs::server("127.0.0.1:0", &["--prediction", "rotation"])
}

/// (true arrival time, phase) of every state one robot sent.
type Sightings = Arc<Mutex<Vec<(f64, f64)>>>;

/// A proxy on the true clock between one robot and the server; returns its
/// address, what it saw (its states on the connection and by datagram),
/// and how many datagram pongs it relayed. It serves one connection and
/// ends with it.
fn observer(server: &str) -> (String, Sightings, Arc<AtomicU64>) {
    let (listener, front) = port_pair();
    let addr = listener.local_addr().expect("addr").to_string();
    let seen: Sightings = Arc::new(Mutex::new(Vec::new()));
    let pongs = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    relay_datagrams(front, server, pongs.clone(), done.clone(), seen.clone());
    let (server, log) = (server.to_string(), seen.clone());
    std::thread::spawn(move || {
        let _done = SetOnDrop(done);
        let Ok((mut robot, _)) = listener.accept() else { return };
        let Ok(mut upstream) = TcpStream::connect(&server) else {
            return;
        };
        let _ = (robot.set_nodelay(true), upstream.set_nodelay(true));
        let (Ok(mut robot_rx), Ok(mut upstream_tx)) = (robot.try_clone(), upstream.try_clone()) else {
            return;
        };
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = upstream.read(&mut buf) {
                if n == 0 || robot.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        });
        let mut framer = Framer::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = robot_rx.read(&mut buf) {
            if n == 0 {
                break;
            }
            let now = unix_now();
            framer.push(&buf[..n], |frame| {
                if let Frame::Message(Message::State(s)) = frame {
                    log.lock().expect("log").push((now, s.y.atan2(s.x)));
                }
            });
            if upstream_tx.write_all(&buf[..n]).is_err() {
                break;
            }
        }
    });
    (addr, seen, pongs)
}

/// Sets its flag when dropped (the observer's connection has ended).
struct SetOnDrop(Arc<AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// A TCP and a UDP port of one number on loopback.
fn port_pair() -> (TcpListener, UdpSocket) {
    for _ in 0..32 {
        let udp = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let port = udp.local_addr().expect("addr").port();
        if let Ok(tcp) = TcpListener::bind(("127.0.0.1", port)) {
            return (tcp, udp);
        }
    }
    panic!("no free pair of ports on loopback");
}

/// Relays datagrams between the robot, at `front` (the UDP port of the
/// observer's number), and the server's UDP port, until `done`; counts the
/// pongs that come back, and logs the states that go in envelopes.
fn relay_datagrams(front: UdpSocket, server: &str, pongs: Arc<AtomicU64>, done: Arc<AtomicBool>, log: Sightings) {
    let back = UdpSocket::bind("127.0.0.1:0").expect("bind");
    back.connect(server).expect("address the server's UDP port");
    let robot: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
    for s in [&front, &back] {
        s.set_read_timeout(Some(Duration::from_millis(100))).expect("timeout");
    }
    let (front2, back2, robot2, done2) = (
        front.try_clone().expect("clone"),
        back.try_clone().expect("clone"),
        robot.clone(),
        done.clone(),
    );
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        while !done2.load(Ordering::Relaxed) {
            if let Ok((n, from)) = front2.recv_from(&mut buf) {
                let now = unix_now();
                if let Some((_, body)) = chorus::protocol::datagram::open(&buf[..n]) {
                    Framer::new().push(body, |frame| {
                        if let Frame::Message(Message::State(s)) = frame {
                            log.lock().expect("log").push((now, s.y.atan2(s.x)));
                        }
                    });
                }
                *robot2.lock().expect("robot") = Some(from);
                let _ = back2.send(&buf[..n]);
            }
        }
    });
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        while !done.load(Ordering::Relaxed) {
            if let Ok(n) = back.recv(&mut buf) {
                let to = *robot.lock().expect("robot");
                if let Some(to) = to {
                    let pong = buf.starts_with(b"upong:");
                    if front.send_to(&buf[..n], to).is_ok() && pong {
                        pongs.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    });
}

/// A robot's clock: shifted by `offset_s`, running `ppm` fast.
#[derive(Clone, Copy)]
struct FakeClock {
    offset_s: f64,
    ppm: f64,
}

const fn fake(offset_s: f64, ppm: f64) -> Option<FakeClock> {
    Some(FakeClock { offset_s, ppm })
}

/// The eight robots' clocks of the acceptance runs: six shifted over
/// −2 … +2 s, two of them also 100 ppm fast or slow.
const SHIFTED_CLOCKS: [Option<FakeClock>; 8] = [
    None,
    fake(-2.0, 0.0),
    fake(-1.2, 100.0),
    fake(-0.5, 0.0),
    None,
    fake(0.7, -100.0),
    fake(1.4, 0.0),
    fake(2.0, 0.0),
];

fn robot(addr: &str, name: &str, phase: f64, clock: Option<FakeClock>, duration_s: f64) -> Proc {
    let mut c = bin();
    c.args(["robot", "--server", addr, "--name", name, "--period", "2", "--no-join"])
        .args([
            "--initial-phase",
            &phase.to_string(),
            "--duration",
            &duration_s.to_string(),
        ])
        .args(["--loop-rate", "500", "--prediction", "rotation"])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    if let Some(f) = clock {
        c.env("LD_PRELOAD", LIBFAKETIME)
            .env("FAKETIME_NO_CACHE", "1")
            .env("FAKETIME", format!("{:+}s x{}", f.offset_s, 1.0 + f.ppm * 1e-6));
    }
    Proc(c.spawn().expect("spawn a robot"))
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// Waits for every process to end by itself, at most `limit_s`.
fn wait_all(procs: Vec<Proc>, limit_s: f64) {
    let deadline = Instant::now() + Duration::from_secs_f64(limit_s);
    for mut p in procs {
        while p.0.try_wait().ok().flatten().is_none() {
            assert!(Instant::now() < deadline, "a process did not stop");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// The sightings within `from..to` (true time); there must be a hundred.
fn steady_window(log: &Sightings, from: f64, to: f64, who: &str) -> Vec<(f64, f64)> {
    let log = log.lock().expect("log");
    let window: Vec<(f64, f64)> = log.iter().copied().filter(|(t, _)| (from..to).contains(t)).collect();
    assert!(
        window.len() > 100,
        "{who}: {} states in the steady window",
        window.len()
    );
    window
}

/// A participant's place: the circular mean of phase − ω·(t − t0).
fn place(window: &[(f64, f64)], t0: f64) -> f64 {
    let (mut c, mut s) = (0.0, 0.0);
    for (t, phi) in window {
        let d = phi - OMEGA * (t - t0);
        c += d.cos();
        s += d.sin();
    }
    s.atan2(c)
}

struct Steady {
    /// Widest gap between two robots' places, ms.
    spread_ms: f64,
    /// The group's mean tempo against ω, %.
    tempo_percent: f64,
    /// The fewest datagram pongs any robot had.
    fewest_pongs: u64,
    /// The widest gap second by second ([`gaps_by_second_ms`]), ms: its
    /// median and its most.
    by_second_ms: (f64, f64),
}

/// The widest gap between robots in each second of `from..to`, ms, sorted.
/// A state reaches the observer some time after the phase it carries (up
/// to a loop, and however long the machine took to schedule the robot and
/// the observer, milliseconds on two busy cores), which only ever makes it
/// look late: each robot's place in a second is read off its least late
/// state there (the most of phase − ω·(t − t0)), as the clocks' floors are.
fn gaps_by_second_ms(windows: &[Vec<(f64, f64)>], places: &[f64], t0: f64, from: f64, to: f64) -> Vec<f64> {
    let mut gaps = Vec::new();
    let mut at = from;
    while at + 1.0 <= to {
        let ahead: Option<Vec<f64>> = windows
            .iter()
            .zip(places)
            .map(|(w, place)| {
                w.iter()
                    .filter(|(t, _)| (at..at + 1.0).contains(t))
                    .map(|(t, phi)| place + wrap(phi - OMEGA * (t - t0) - place))
                    .reduce(f64::max)
            })
            .collect();
        if let Some(a) = ahead {
            let rel: Vec<f64> = a.iter().map(|x| wrap(x - a[0])).collect();
            let widest = rel.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - rel.iter().copied().fold(f64::INFINITY, f64::min);
            gaps.push(widest / OMEGA * 1000.0);
        }
        at += 1.0;
    }
    gaps.sort_by(f64::total_cmp);
    gaps
}

/// Eight robots, with `clocks[i]` for robot i, run for `duration_s`; the
/// steady state from `from_s` after the start.
fn run(clocks: &[Option<FakeClock>; 8], duration_s: f64, from_s: f64) -> Steady {
    run_over(clocks, None, duration_s, from_s)
}

/// As [`run`], every robot's link to the server under `network` (the
/// studio's impaired link, behind the observer).
fn run_over(clocks: &[Option<FakeClock>; 8], network: Option<Conditions>, duration_s: f64, from_s: f64) -> Steady {
    let (_server, server_addr) = server();
    let link = network.map(|c| {
        let link = ImpairedLink::start(server_addr.parse().expect("the server's address")).expect("link");
        link.set(c);
        link
    });
    let addr = link.as_ref().map_or(server_addr.clone(), |l| l.addr.to_string());
    let t0 = unix_now();
    let mut seen = Vec::new();
    let mut robots = Vec::new();
    let mut pongs = Vec::new();
    for (i, clock) in clocks.iter().enumerate() {
        let (proxy, log, pong_count) = observer(&addr);
        robots.push(robot(&proxy, &format!("r{i}"), 0.7 * i as f64, *clock, duration_s));
        seen.push(log);
        pongs.push(pong_count);
    }
    wait_all(robots, duration_s + 10.0);
    let (from, to) = (t0 + from_s, t0 + duration_s - 0.5);
    let mut places = Vec::new();
    let mut tempi = Vec::new();
    let mut windows = Vec::new();
    for (i, log) in seen.iter().enumerate() {
        let window = steady_window(log, from, to, &format!("robot {i}"));
        places.push(place(&window, t0));
        // The tempo: the unwrapped phase's slope against the true time.
        let (first, last) = (window[0], window[window.len() - 1]);
        let mut turned = 0.0;
        for w in window.windows(2) {
            turned += wrap(w[1].1 - w[0].1);
        }
        tempi.push((turned / (last.0 - first.0) / OMEGA - 1.0) * 100.0);
        windows.push(window);
    }
    let gaps = gaps_by_second_ms(&windows, &places, t0, from, to);
    let by_second_ms = (
        gaps.get(gaps.len() / 2).copied().unwrap_or(f64::NAN),
        gaps.last().copied().unwrap_or(f64::NAN),
    );
    let reference = places[0];
    let rel: Vec<f64> = places.iter().map(|p| wrap(p - reference)).collect();
    let widest =
        rel.iter().copied().fold(f64::NEG_INFINITY, f64::max) - rel.iter().copied().fold(f64::INFINITY, f64::min);
    Steady {
        spread_ms: widest / OMEGA * 1000.0,
        tempo_percent: tempi.iter().sum::<f64>() / tempi.len() as f64,
        fewest_pongs: pongs.iter().map(|p| p.load(Ordering::Relaxed)).min().unwrap_or(0),
        by_second_ms,
    }
}

/// Clocks seconds apart and drifting hold the group as true clocks do: the
/// steady spread within 1 ms of the true-clock run's, the tempo within
/// 0.1 % of ω, every robot measured on the observer's clock. (The tempo is
/// read over 6 s, where a few ms of scheduling at either end is 0.05 %:
/// a CI run on this 2-core machine once read +0.058 %.)
#[test]
fn robots_with_clocks_seconds_apart_dance_as_one() {
    assert!(
        Path::new(LIBFAKETIME).exists(),
        "{LIBFAKETIME} is missing: install Debian's faketime (./test does)"
    );
    let _one = procs::one_timing_test();
    let (duration, from) = (12.0, 6.0);
    let truth = run(&[None; 8], duration, from);
    let shifted = run(&SHIFTED_CLOCKS, duration, from);
    eprintln!(
        "FIGURE clocks: true clocks spread {:.3} ms tempo {:+.4} %; clocks −2…+2 s, ±100 ppm: spread {:.3} ms tempo {:+.4} % (datagram pongs ≥ {})",
        truth.spread_ms, truth.tempo_percent, shifted.spread_ms, shifted.tempo_percent, shifted.fewest_pongs
    );
    // Fifty a second, from the first: every robot read its clock off
    // datagrams.
    for r in [&truth, &shifted] {
        assert!(
            r.fewest_pongs as f64 >= 0.5 * 50.0 * duration,
            "a robot had {} datagram pongs in {duration} s",
            r.fewest_pongs
        );
    }
    assert!(
        (shifted.spread_ms - truth.spread_ms).abs() <= 1.0,
        "spread {:.3} ms against {:.3} ms with true clocks",
        shifted.spread_ms,
        truth.spread_ms
    );
    assert!(
        shifted.tempo_percent.abs() <= 0.1,
        "tempo {:+.4} %",
        shifted.tempo_percent
    );
    assert!(
        truth.tempo_percent.abs() <= 0.05,
        "tempo {:+.4} % with true clocks",
        truth.tempo_percent
    );
}

/// Over a slow and jittery network, the robots' links behind the studio's
/// impaired link (each message late by 300 ± 150 ms on its own and kept
/// in order on a connection, each datagram on its own, 5 % of either lost)
/// with clocks seconds apart: the group holds within 10 ms, measured on the
/// observer's clock, on the whole and second by second. `CHORUS_LINK_MS` (the one-way delay; jitter half of
/// it) and `CHORUS_LINK_RUN_S` change the run for a measurement.
#[test]
fn robots_hold_together_over_a_slow_jittery_link() {
    assert!(Path::new(LIBFAKETIME).exists(), "{LIBFAKETIME} is missing");
    let _one = procs::one_timing_test();
    let env = |name: &str, default: f64| std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default);
    let delay_s = env("CHORUS_LINK_MS", 300.0) / 1000.0;
    let duration = env("CHORUS_LINK_RUN_S", 30.0);
    let network = Conditions {
        latency_s: delay_s,
        jitter_s: delay_s / 2.0,
        loss: 0.05,
        udp_blocked: false,
    };
    let r = run_over(&SHIFTED_CLOCKS, Some(network), duration, duration / 2.0);
    eprintln!(
        "FIGURE slow link {:.0} ± {:.0} ms, 5 % loss, clocks −2…+2 s: spread {:.3} ms tempo {:+.4} % over the last {:.0} s; second by second median {:.3} ms, widest {:.3} ms (datagram pongs ≥ {})",
        delay_s * 1e3,
        delay_s * 5e2,
        r.spread_ms,
        r.tempo_percent,
        duration / 2.0 - 0.5,
        r.by_second_ms.0,
        r.by_second_ms.1,
        r.fewest_pongs
    );
    // Fifty a second, 5 % lost each way: every robot read its clock off
    // datagrams all along.
    assert!(
        r.fewest_pongs as f64 >= 0.4 * 50.0 * duration,
        "a robot had {} datagram pongs in {duration} s",
        r.fewest_pongs
    );
    assert!(r.spread_ms < 10.0, "spread {:.3} ms", r.spread_ms);
    assert!(
        r.by_second_ms.1 < 10.0,
        "widest gap in a second {:.3} ms",
        r.by_second_ms.1
    );
    assert!(r.tempo_percent.abs() <= 0.05, "tempo {:+.4} %", r.tempo_percent);
}

/// A robot whose clock is 2 s ahead stamps the server's time; with
/// `--no-clock-sync` (for clocks NTP keeps together) it stamps its own. Read
/// off its trace against the test's clock as it stops.
#[test]
fn a_robot_stamps_the_server_s_time_unless_told_not_to() {
    assert!(Path::new(LIBFAKETIME).exists(), "{LIBFAKETIME} is missing");
    let _one = procs::one_timing_test();
    let (_server, addr) = server();
    let dir = super::scratch::Scratch::new("clocks");
    for (extra, expected_s) in [(None, 0.0), (Some("--no-clock-sync"), 2.0)] {
        let trace = dir.join("r.csv");
        let mut c = bin();
        c.args(["robot", "--server", &addr, "--duration", "1.5", "--trace"])
            .arg(&trace)
            .args(extra)
            .env("LD_PRELOAD", LIBFAKETIME)
            .env("FAKETIME_NO_CACHE", "1")
            .env("FAKETIME", "+2s x1")
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        let status = c.status().expect("run a robot");
        let stopped = unix_now();
        assert!(status.success(), "chorus robot {extra:?} failed");
        let rows = chorus::robot::trace::read_trace(&trace).expect("trace");
        let last = rows.last().expect("rows").time;
        // The last row is a loop (10 ms) or so before the process ended.
        let ahead = last - stopped;
        assert!(
            (ahead - expected_s).abs() < 0.3,
            "{extra:?}: its trace is {ahead:+.3} s off the true clock, expected {expected_s:+.1} s"
        );
    }
}

/// The music's leader on a machine whose clock is 1.5 s ahead of the
/// server's, four robots on the true clock following it: each robot's
/// place, against ω·(true arrival time), within 2 ms of the leader's. The
/// leader's states are read off its (silent) audio clock the moment before
/// they are sent, so their phases at arrival are the audio's. A state is
/// up to one loop old when it is sent, a lag fixed by how the process's
/// loop and send timers happen to fall (at the default 100 Hz, up to
/// 10 ms of the measurement's own): every process loops at 1 000 Hz here.
#[test]
fn robots_follow_a_music_leader_whose_clock_is_seconds_off() {
    assert!(Path::new(LIBFAKETIME).exists(), "{LIBFAKETIME} is missing");
    let _one = procs::one_timing_test();
    let (_server, addr) = server();
    let (duration, from) = (12.0, 7.0);
    let t0 = unix_now();
    let music = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo.wav");
    let (proxy, leader_log, _) = observer(&addr);
    let mut leader = bin();
    leader
        .args([
            "leader",
            "--silent",
            "--server",
            &proxy,
            "--period",
            "2",
            "--loop-rate",
            "1000",
        ])
        .arg("--music")
        .arg(&music)
        .args(["--duration", &duration.to_string()])
        .env("LD_PRELOAD", LIBFAKETIME)
        .env("FAKETIME_NO_CACHE", "1")
        .env("FAKETIME", "+1.5s x1")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut procs = vec![Proc(leader.spawn().expect("spawn the leader"))];
    std::thread::sleep(Duration::from_millis(500));
    let mut logs = Vec::new();
    for i in 0..4 {
        let (proxy, log, _) = observer(&addr);
        let mut c = bin();
        c.args(["robot", "--server", &proxy, "--name", &format!("r{i}"), "--period", "2"])
            .args(["--duration", &(duration - 0.5).to_string(), "--loop-rate", "1000"])
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        procs.push(Proc(c.spawn().expect("spawn a robot")));
        logs.push(log);
    }
    wait_all(procs, duration + 10.0);
    let (from, to) = (t0 + from, t0 + duration - 1.0);
    let music_place = place(&steady_window(&leader_log, from, to, "the leader"), t0);
    let gaps_ms: Vec<f64> = logs
        .iter()
        .enumerate()
        .map(|(i, l)| wrap(place(&steady_window(l, from, to, &format!("r{i}")), t0) - music_place) / OMEGA * 1000.0)
        .collect();
    eprintln!("FIGURE leader 1.5 s ahead: followers against the music {gaps_ms:.3?} ms");
    for g in &gaps_ms {
        assert!(g.abs() <= 2.0, "a robot is {g:+.3} ms off the music: {gaps_ms:.3?}");
    }
}

/// A band heard live (`chorus leader --live-file`: clicks at 120 BPM fed
/// at the pace of the clock, as a line-in would give them), two robots
/// following: once the beat is found, the leader turns at the clicks'
/// tempo (a cycle every four clicks, 2 s) and steadily, measured on the
/// true clock at the states' arrival, and the robots dance with it.
#[test]
fn robots_follow_a_band_heard_live() {
    let _one = procs::one_timing_test();
    let dir = super::scratch::Scratch::new("live");
    let rate = 22_050u32;
    let seconds = 16.0;
    let mut clicks = vec![0.0f32; (seconds * f64::from(rate)) as usize];
    let mut t = 0.25;
    while t < seconds {
        let at = (t * f64::from(rate)) as usize;
        for i in 0..300.min(clicks.len() - at) {
            clicks[at + i] += (0.8 * (-(i as f64) / 60.0).exp() * (i as f64 * 0.7).sin()) as f32;
        }
        t += 0.5;
    }
    let wav = dir.join("clicks.wav");
    std::fs::write(&wav, chorus::music::wav::encode(&clicks, rate)).expect("wav");
    let (_server, addr) = server();
    let t0 = unix_now();
    let duration = 14.0;
    let (proxy, leader_log, _) = observer(&addr);
    let mut leader = bin();
    leader
        .args(["leader", "--server", &proxy, "--loop-rate", "1000", "--live-file"])
        .arg(&wav)
        .args(["--duration", &duration.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut procs = vec![Proc(leader.spawn().expect("spawn the leader"))];
    let mut logs = Vec::new();
    for i in 0..2 {
        let (proxy, log, _) = observer(&addr);
        let mut c = bin();
        c.args(["robot", "--server", &proxy, "--name", &format!("r{i}"), "--period", "2"])
            .args(["--duration", &(duration - 0.5).to_string(), "--loop-rate", "1000"])
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        procs.push(Proc(c.spawn().expect("spawn a robot")));
        logs.push(log);
    }
    wait_all(procs, duration + 10.0);
    let (from, to) = (t0 + 9.0, t0 + duration - 1.0);
    let window = steady_window(&leader_log, from, to, "the leader");
    let music_place = place(&window, t0);
    // At the clicks' tempo: against ω = 2π/2 s the leader's place holds.
    let mut wobble: Vec<f64> = window
        .iter()
        .map(|(t, phi)| wrap(phi - OMEGA * (t - t0) - music_place).abs() / OMEGA * 1000.0)
        .collect();
    wobble.sort_by(f64::total_cmp);
    // The 95th percentile: a moment's scheduling on a loaded machine is
    // not the tracker's.
    let wobble_ms = wobble[wobble.len() * 95 / 100];
    let gaps_ms: Vec<f64> = logs
        .iter()
        .enumerate()
        .map(|(i, l)| wrap(place(&steady_window(l, from, to, &format!("r{i}")), t0) - music_place) / OMEGA * 1000.0)
        .collect();
    eprintln!(
        "FIGURE live band: the leader within {wobble_ms:.1} ms (95 %) of a steady 120 BPM; robots {gaps_ms:.2?} ms off it"
    );
    // An octave or a beat missed is hundreds of ms; the tracker's own
    // jitter is a frame or two a beat.
    assert!(
        wobble_ms < 15.0,
        "the live leader wanders {wobble_ms:.1} ms off a steady tempo"
    );
    for g in &gaps_ms {
        assert!(
            g.abs() <= 5.0,
            "a robot is {g:+.2} ms off the live leader: {gaps_ms:.2?}"
        );
    }
}
