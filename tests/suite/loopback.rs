//! The runtime over real loopback TCP: the built `chorus` binary as the
//! server and as several robot processes, read back through their traces.
//! Every process is killed when its guard drops; every wait is bounded.

use std::f64::consts::TAU;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use chorus::analysis::{self, phase_at, tempo_error_percent};
use chorus::robot::trace::{read_trace, TraceRow};
use chorus::sync::wrap_angle;

const PERIOD_S: f64 = 2.0;
const OMEGA: f64 = TAU / PERIOD_S;
const TOKEN: &str = "test-token";

use super::procs::{bin, Proc};
use super::scratch::Scratch;

/// A server with the operator token on `listen`, and its address.
fn server(listen: &str, extra: &[&str]) -> (Proc, String) {
    let mut args = vec!["--operator-token", TOKEN];
    args.extend_from_slice(extra);
    super::procs::server(listen, &args)
}

fn robot(addr: &str, name: &str, trace: &Path, extra: &[&str]) -> Proc {
    let child = bin()
        .args(["robot", "--server", addr, "--name", name, "--period", "2"])
        .arg("--trace")
        .arg(trace)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn a robot");
    Proc(child)
}

fn traces(paths: &[PathBuf]) -> Vec<Vec<TraceRow>> {
    paths
        .iter()
        .map(|p| read_trace(p).unwrap_or_else(|e| panic!("{e}")))
        .collect()
}

fn spread_over(traces: &[Vec<TraceRow>], from: f64, to: f64) -> Vec<analysis::Sample> {
    let refs: Vec<&[TraceRow]> = traces.iter().map(|t| t.as_slice()).collect();
    analysis::timeline(&refs, from, to, 0.01, OMEGA, refs.len())
}

fn max_spread_ms(samples: &[analysis::Sample]) -> f64 {
    samples.iter().map(|s| s.spread.max_ms).fold(0.0, f64::max)
}

/// Time from which every robot is running and coupled.
fn all_coupled_from(traces: &[Vec<TraceRow>]) -> f64 {
    traces
        .iter()
        .map(|t| t.iter().find(|r| r.coupled).map(|r| r.time).expect("a coupled row"))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Four robots started with `--no-join` at scattered phases converge to a
/// spread under 10 ms within the contraction bound plus a margin for the
/// loop and network delays, stay there, and keep the nominal tempo.
#[test]
fn four_robots_converge_within_the_contraction_bound() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("converge");
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let phases = [0.0, 1.2, 2.4, 3.6];
    let paths: Vec<PathBuf> = (0..4).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let robots: Vec<Proc> = phases
        .iter()
        .enumerate()
        .map(|(i, p)| {
            robot(
                &addr,
                &format!("r{i}"),
                &paths[i],
                &["--no-join", "--initial-phase", &p.to_string(), "--duration", "8"],
            )
        })
        .collect();
    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(20));
    }
    let t = traces(&paths);
    let from = all_coupled_from(&t);
    let to = t.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
    let samples = spread_over(&t, from, to);
    let initial = samples.first().expect("samples").spread;
    let converged_at =
        analysis::convergence_time(&samples, 10.0, analysis::DEFAULT_HOLD_S).expect("converged under 10 ms") - from;

    // Theory: the distance between two robots decays at least like
    // e^{−ω(Nκ−1)t}, from the widest initial chord to a 10 ms chord.
    let d0 = 2.0 * (initial.max_rad / 2.0).sin();
    let d_eps = 2.0 * (0.010 * OMEGA / 2.0).sin();
    let bound = (d0 / d_eps).ln() / (OMEGA * (4.0 - 1.0));
    // The network loop (a state's age and a broadcast's, ~30 ms) and the
    // 10 ms sampling, with room for a loaded machine; measured 0.430 s
    // against a bound of 0.439 s.
    let margin = 0.25;
    let half = from + (to - from) / 2.0;
    let steady: Vec<_> = samples.iter().copied().filter(|s| s.t >= half).collect();
    let (rms, max) = analysis::steady_spread_ms(&steady).expect("steady samples");
    let tempo: Vec<f64> = t
        .iter()
        .filter_map(|r| tempo_error_percent(r, half, to, OMEGA))
        .collect();
    let tempo_mean = tempo.iter().sum::<f64>() / tempo.len() as f64;
    eprintln!(
        "FIGURE converge: initial widest gap {:.0} ms; converged (< 10 ms) after {converged_at:.3} s; theory bound {bound:.3} s; \
         steady spread rms {rms:.3} ms max {max:.3} ms; tempo error {tempo_mean:+.4} %",
        initial.max_ms
    );
    assert!(
        initial.max_ms > 500.0,
        "the robots started scattered ({} ms)",
        initial.max_ms
    );
    assert!(
        converged_at <= bound + margin,
        "converged after {converged_at:.3} s, bound {bound:.3} s + {margin} s"
    );
    assert!(max < 10.0, "steady widest gap {max} ms");
    assert!(tempo_mean.abs() < 0.5, "tempo error {tempo_mean} %");
}

fn wait_exit(p: &mut Proc, limit: Duration) {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Ok(Some(_)) = p.0.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("a process did not exit within {limit:?}");
}

/// A robot killed and started again rejoins through the paper's
/// initialization: its first step is already at the group's phase.
#[test]
fn a_killed_robot_rejoins_through_the_initialization() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("rejoin");
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let paths: Vec<PathBuf> = (0..3).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let stayers: Vec<Proc> = (0..3)
        .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "9"]))
        .collect();
    let first = dir.join("late-1.csv");
    let late = robot(&addr, "late", &first, &["--initial-phase", "2.5"]);
    std::thread::sleep(Duration::from_secs(3));
    drop(late); // killed
    std::thread::sleep(Duration::from_millis(1500));
    let second = dir.join("late-2.csv");
    // Its own initial phase is far from the group's; the join must override it.
    let mut again = robot(&addr, "late", &second, &["--initial-phase", "2.5", "--duration", "3.5"]);
    wait_exit(&mut again, Duration::from_secs(15));
    for mut s in stayers {
        wait_exit(&mut s, Duration::from_secs(15));
    }
    let group = traces(&paths);
    let rejoined = read_trace(&second).expect("trace");
    let t0 = rejoined[0].time;
    let group_phases: Vec<f64> = group.iter().filter_map(|g| phase_at(g, t0)).collect();
    assert_eq!(group_phases.len(), 3);
    let group_phase = chorus::sync::phase_spread(&group_phases, OMEGA).mean_phase;
    let first_error_ms = wrap_angle(rejoined[0].phi - group_phase).abs() / OMEGA * 1000.0;
    let mut all = group.clone();
    all.push(rejoined.clone());
    let end = rejoined[rejoined.len() - 1].time;
    let after = spread_over(&all, t0 + 1.0, end);
    eprintln!(
        "FIGURE rejoin: first step {first_error_ms:.2} ms from the group; widest gap from 1 s after: {:.3} ms",
        max_spread_ms(&after)
    );
    assert!(
        first_error_ms < 25.0,
        "rejoined {first_error_ms} ms away from the group"
    );
    assert!(max_spread_ms(&after) < 10.0);
}

/// The server killed for three seconds: the robots keep advancing at ω,
/// reconnect when it is back on the same port, and are synchronized again.
#[test]
fn robots_survive_a_server_outage() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("outage");
    let (server1, addr) = server("127.0.0.1:0", &[]);
    let paths: Vec<PathBuf> = (0..4).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let robots: Vec<Proc> = (0..4)
        .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "11"]))
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    drop(server1);
    std::thread::sleep(Duration::from_secs(3));
    let (_server2, addr2) = server(&addr, &[]);
    assert_eq!(addr, addr2);
    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(20));
    }
    let t = traces(&paths);
    for (i, rows) in t.iter().enumerate() {
        let first_coupled = rows.iter().position(|r| r.coupled).expect("coupled before");
        let gap_start = rows[first_coupled..]
            .iter()
            .position(|r| !r.coupled)
            .expect("uncoupled during the outage")
            + first_coupled;
        let gap_len = rows[gap_start..]
            .iter()
            .position(|r| r.coupled)
            .expect("coupled again after the restart");
        let (a, b) = (rows[gap_start].time, rows[gap_start + gap_len - 1].time);
        assert!(b - a > 2.5, "robot {i}: uncoupled only {:.2} s", b - a);
        let tempo = tempo_error_percent(rows, a + 0.1, b, OMEGA).expect("rows in the outage");
        eprintln!(
            "FIGURE outage: robot {i} uncoupled {:.2} s, tempo during it {tempo:+.4} %",
            b - a
        );
        assert!(tempo.abs() < 0.5, "robot {i} ran at {tempo} % off ω during the outage");
    }
    let end = t.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
    let last = spread_over(&t, end - 1.5, end);
    assert!(
        max_spread_ms(&last) < 10.0,
        "after the restart: {} ms",
        max_spread_ms(&last)
    );
}

/// Reads from `stream` until `want` appears or the time is up.
fn read_until(stream: &mut TcpStream, want: &str, limit: Duration) -> String {
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .expect("timeout");
    let start = Instant::now();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while start.elapsed() < limit {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(_) => {}
        }
        if String::from_utf8_lossy(&got).contains(want) {
            break;
        }
    }
    String::from_utf8_lossy(&got).into_owned()
}

/// A fifth client sends binary noise, a 100 kB line, NaN and infinity, wrong
/// field counts and a half message before hanging up: it gets error replies,
/// the four robots stay synchronized with N = 4, the server keeps answering.
#[test]
fn garbage_from_one_client_harms_no_one() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("garbage");
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let paths: Vec<PathBuf> = (0..4).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let robots: Vec<Proc> = (0..4)
        .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "9"]))
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    let attack_from = chorus::clock::unix_now();

    let mut bad = TcpStream::connect(&addr).expect("connect");
    let mut noise = vec![0u8; 64 * 1024];
    let mut seed = 7u32;
    for b in noise.iter_mut() {
        seed ^= seed << 13;
        seed ^= seed >> 17;
        seed ^= seed << 5;
        *b = seed as u8;
    }
    bad.write_all(&noise).expect("noise");
    bad.write_all(b";").expect("end");
    bad.write_all(&vec![b'1'; 100_000]).expect("long line");
    bad.write_all(b";1:nan:3:4:5;1:inf:3:4:5;1:2:3;1:2:3:4:5:6:7:8;hello:x:king:sim;ping:42;")
        .expect("bad fields");
    let replies = read_until(&mut bad, "pong:42:", Duration::from_secs(3));
    for code in [
        "error:too-long:",
        "error:non-finite:",
        "error:field-count:",
        "error:malformed:",
        "pong:42:",
    ] {
        assert!(
            replies.contains(code),
            "no `{code}` in the replies: {}",
            &replies[..replies.len().min(2000)]
        );
    }
    // Still a working connection after all that: it gets the mean.
    assert!(replies.contains(":4:1;"), "the broadcast still reaches the bad client");
    drop(bad);
    let mut half = TcpStream::connect(&addr).expect("connect");
    half.write_all(b"1765670400.125:0.8:-1.").expect("half");
    drop(half);

    let mut fresh = TcpStream::connect(&addr).expect("the server still accepts");
    let answer = read_until(&mut fresh, ";", Duration::from_secs(2));
    assert!(
        answer.ends_with(":4:1;") || answer.contains(":4:1;"),
        "a new client gets the mean of 4: `{answer}`"
    );
    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(20));
    }
    let t = traces(&paths);
    for rows in &t {
        let after: Vec<&TraceRow> = rows.iter().filter(|r| r.time > attack_from).collect();
        assert!(after.len() > 300);
        assert!(
            after.iter().all(|r| r.coupled && r.n == 4),
            "a robot lost its coupling or saw N ≠ 4"
        );
    }
    let end = t.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
    let samples = spread_over(&t, attack_from, end);
    eprintln!(
        "FIGURE garbage: widest gap during and after the attack {:.3} ms",
        max_spread_ms(&samples)
    );
    assert!(max_spread_ms(&samples) < 10.0);
}

/// The server's UDP port of its TCP port's number answers a `uping` with
/// its token and the server's clock; noise, a pong, a TCP message, two
/// pings in one datagram, a short token and an oversized one get nothing, and the port
/// still answers after them.
#[test]
fn datagram_pings_are_answered_at_the_protocol_port_and_nothing_else_is() {
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    udp.connect(&addr).expect("address the server's UDP port");
    // An answer is waited for up to 5 s; what must go unanswered, 300 ms (a
    // late answer to one of those would be read by the last question).
    let ask_within = |what: &[u8], wait_ms: u64| -> Option<String> {
        udp.set_read_timeout(Some(Duration::from_millis(wait_ms)))
            .expect("timeout");
        udp.send(what).expect("send");
        let mut buf = [0u8; 512];
        udp.recv(&mut buf)
            .ok()
            .map(|n| String::from_utf8_lossy(&buf[..n]).into_owned())
    };
    let sent = chorus::clock::unix_now();
    let reply = ask_within(
        format!("uping:c0ffee00c0ffee00c0ffee00c0ffee00:{sent};").as_bytes(),
        5000,
    )
    .expect("a pong");
    let fields: Vec<&str> = reply.trim_end_matches(';').split(':').collect();
    assert_eq!(
        &fields[..3],
        &["upong", "c0ffee00c0ffee00c0ffee00c0ffee00", &sent.to_string()[..]],
        "{reply}"
    );
    let server_t: f64 = fields[3].parse().expect("the server's time");
    assert!((server_t - sent).abs() < 1.0, "{reply}");
    let long = format!("uping:{}:1;", "ab".repeat(200));
    for bad in [
        &b"\x00\xff\x13garbage"[..],
        b"upong:c0ffee00c0ffee00c0ffee00c0ffee00:1:2;",
        b"ping:1;",
        b"uping:c0ffee00c0ffee00c0ffee00c0ffee00:1;uping:c0ffee00c0ffee00c0ffee00c0ffee00:2;",
        b"uping:c0ffee00c0ffee00c0ffee00c0ffee00:inf;",
        b"uping:c0ffee:1;",
        long.as_bytes(),
    ] {
        assert_eq!(ask_within(bad, 300), None, "{}", String::from_utf8_lossy(bad));
    }
    assert!(ask_within(b"uping:c0ffee00c0ffee00c0ffee00c0ffee00:5;", 5000)
        .is_some_and(|r| r.starts_with("upong:c0ffee00c0ffee00c0ffee00c0ffee00:5:")));
}

/// A state on the cycle at time `t`, as the wire has it.
fn state_wire(t: f64) -> String {
    let (sin, cos) = (OMEGA * t).sin_cos();
    format!("{t}:{cos}:{}:{sin}:{};", -OMEGA * sin, OMEGA * cos)
}

/// The means (their N) in what a connection or a datagram's body brought.
fn means_in(bytes: &[u8]) -> Vec<u32> {
    let mut n = Vec::new();
    chorus::protocol::Framer::from_server().push(bytes, |f| {
        if let chorus::protocol::Frame::Message(chorus::protocol::Message::Mean(m)) = f {
            n.push(m.n);
        }
    });
    n
}

/// `chorus bench server`'s generator, robots sharing datagram sockets:
/// each robot gets its own means (the server sends one datagram a robot, to
/// the socket its states came from, and the generator tells them apart by
/// the envelope's token), all of them by datagram once measuring begins.
#[test]
fn the_load_generator_tells_apart_the_means_of_robots_that_share_a_socket() {
    use chorus::load::{LoadConfig, Target};
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let addr: std::net::SocketAddr = addr.parse().expect("the server's address");
    let config = LoadConfig {
        robots: 12,
        rate_hz: 50.0,
        mean_rate_hz: 50.0,
        warmup_s: 1.5,
        measure_s: 1.5,
        robots_per_socket: 5,
    };
    let f = chorus::load::run(Target::ChorusDatagrams(addr), config, |_| {}).expect("the load ran");
    assert_eq!(f.connected, 12);
    // Read wrong, one robot of each socket would get the means of all five
    // (250 a second), or none of them would be counted.
    let (fewest, most) = f.per_robot_hz;
    assert!(
        fewest > 10.0 && most < 75.0,
        "means a second per robot: {fewest}-{most}"
    );
    assert_eq!(f.answers_by_datagram, f.answers, "every mean came by datagram");
    assert!(f.states.0 > 0);
}

/// States sent by datagram bring the means back by datagram, in an envelope
/// with the connection's token, and none on the connection; a state on the
/// connection brings them back there. A token no connection said, another
/// connection's token, and anything but a state or a cycle by datagram,
/// count for nothing (the last is told on the connection).
#[test]
fn means_go_back_the_way_the_states_come() {
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let token = "d1a6".repeat(8);
    let mut tcp = TcpStream::connect(&addr).expect("connect");
    tcp.write_all(format!("hello:dg:robot:sim;udp:{token};").as_bytes())
        .expect("hello");
    let said = read_until(&mut tcp, "ok:udp;", Duration::from_secs(5));
    assert!(said.contains("ok:udp;"), "{said}");
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    udp.connect(&addr).expect("address the server's UDP port");
    udp.set_nonblocking(true).expect("nonblocking");
    // For `seconds`: a state every 20 ms by datagram (or none), and what
    // came back each way: (means by datagram, means on the connection).
    let mut buf = vec![0u8; 2048];
    let mut exchange = |seconds: f64, by_datagram: bool, tcp: &mut TcpStream| -> (Vec<u32>, Vec<u32>) {
        let (mut dgram, mut stream) = (Vec::new(), Vec::new());
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            if by_datagram {
                let envelope = format!("dgram:{token};{}", state_wire(chorus::clock::unix_now()));
                udp.send(envelope.as_bytes()).expect("send");
            }
            std::thread::sleep(Duration::from_millis(20));
            // Everything that came meanwhile, each way.
            while let Ok(n) = udp.recv(&mut buf) {
                let (got, body) = chorus::protocol::datagram::open(&buf[..n]).expect("an envelope");
                assert_eq!(got, token, "the envelope names this connection");
                dgram.extend(means_in(body));
            }
            tcp.set_nonblocking(true).expect("nonblocking");
            while let Ok(n) = tcp.read(&mut buf) {
                if n == 0 {
                    break;
                }
                stream.extend(means_in(&buf[..n]));
            }
            tcp.set_nonblocking(false).expect("blocking");
        }
        (dgram, stream)
    };
    // Before any state, the means come on the connection (N = 0).
    let (dgram, stream) = exchange(0.3, false, &mut tcp);
    assert!(dgram.is_empty() && !stream.is_empty(), "{dgram:?} {stream:?}");
    // States by datagram: the means follow them there (after the broadcast
    // or two already on their way).
    exchange(0.2, true, &mut tcp);
    let (dgram, stream) = exchange(1.0, true, &mut tcp);
    assert!(dgram.len() >= 30 && dgram.iter().all(|&n| n == 1), "{dgram:?}");
    assert!(stream.is_empty(), "means still on the connection: {stream:?}");
    // A stranger's envelope, with a token nobody said: no answer, no member.
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    stranger.connect(&addr).expect("address");
    stranger
        .set_read_timeout(Some(Duration::from_millis(300)))
        .expect("timeout");
    for _ in 0..20 {
        let lie = format!("dgram:{};{}", "0bad".repeat(8), state_wire(chorus::clock::unix_now()));
        stranger.send(lie.as_bytes()).expect("send");
    }
    let (dgram, _) = exchange(0.5, true, &mut tcp);
    assert!(stranger.recv(&mut [0u8; 512]).is_err(), "the stranger was answered");
    assert!(!dgram.is_empty() && dgram.iter().all(|&n| n == 1), "{dgram:?}");
    // Another connection cannot take this token.
    let mut thief = TcpStream::connect(&addr).expect("connect");
    thief
        .write_all(format!("hello:thief:robot:sim;udp:{token};").as_bytes())
        .expect("hello");
    let said = read_until(&mut thief, "error:", Duration::from_secs(5));
    assert!(said.contains("another connection's"), "{said}");
    // An envelope of more than four messages is not even read: its hello
    // is not answered.
    udp.send(format!("dgram:{token};hello:other:leader:sim;1:1:0:0:3;1:1:0:0:3;1:1:0:0:3;1:1:0:0:3;").as_bytes())
        .expect("send");
    let said = read_until(&mut tcp, "error:", Duration::from_millis(500));
    assert!(!said.contains("error:"), "an envelope of five was read: {said}");
    // A hello by datagram is refused, and said so on the connection.
    udp.send(format!("dgram:{token};hello:other:leader:sim;").as_bytes())
        .expect("send");
    let said = read_until(&mut tcp, "error:", Duration::from_secs(5));
    assert!(said.contains("only states and cycles travel by datagram"), "{said}");
    // A state on the connection: the means come back there.
    tcp.write_all(state_wire(chorus::clock::unix_now()).as_bytes())
        .expect("state");
    exchange(0.2, false, &mut tcp);
    let (dgram, stream) = exchange(0.5, false, &mut tcp);
    assert!(dgram.is_empty(), "means still by datagram: {dgram:?}");
    assert!(stream.len() >= 15, "{stream:?}");
}

/// Well-formed lies: a client that sends, every 20 ms, a state at the
/// current time with x = 1e300 (which froze a quorum at φ = 0 before), then
/// states on the circle whose derivative turns backwards. Each is refused
/// as implausible, the client is told (once, then every hundredth) and the
/// two robots go on with N = 2, at their tempo, together.
#[test]
fn well_formed_lies_are_refused_and_move_no_one() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("lies");
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let paths: Vec<PathBuf> = (0..2).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let robots: Vec<Proc> = (0..2)
        .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "8"]))
        .collect();
    std::thread::sleep(Duration::from_secs(2));
    let attack_from = chorus::clock::unix_now();
    let mut liar = TcpStream::connect(&addr).expect("connect");
    liar.write_all(b"hello:liar:robot:sim;").expect("hello");
    let mut sent = 0;
    while chorus::clock::unix_now() < attack_from + 4.0 {
        let t = chorus::clock::unix_now();
        let lie = if sent % 2 == 0 {
            format!("{t}:1e300:0:0:0;")
        } else {
            // On the circle at φ = 0, turning backwards.
            format!("{t}:1:0:0:-3.14159;")
        };
        liar.write_all(lie.as_bytes()).expect("lie");
        sent += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    // The studio's watcher is told who is refused, and how often.
    let watcher = chorus::live::Watcher::start(addr.parse().expect("addr"), "studio", None).expect("watcher");
    let start = std::time::Instant::now();
    let told = loop {
        let refused = watcher.snapshot().refused;
        if let Some(r) = refused.iter().find(|r| r.name == "liar") {
            break r.count;
        }
        assert!(
            start.elapsed() < Duration::from_secs(3),
            "the watcher was never told of the liar"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(told >= sent / 2, "told of {told} refusals, {sent} sent");
    liar.write_all(b"ping:7;").expect("ping");
    let replies = read_until(&mut liar, "pong:7:", Duration::from_secs(3));
    assert!(
        replies.contains("error:implausible:state refused (1 so far), its point is 1.0000e300 from the centre"),
        "no refusal in {}",
        &replies[..replies.len().min(2000)]
    );
    assert!(
        replies.contains("error:implausible:state refused (101 so far)"),
        "the hundred-and-first refusal is not told ({sent} lies sent)"
    );
    assert!(!replies.contains("(2 so far)"), "every refusal was answered");
    drop(liar);
    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(20));
    }
    let t = traces(&paths);
    let end = t.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
    for rows in &t {
        let during: Vec<&TraceRow> = rows
            .iter()
            .filter(|r| r.time > attack_from + 0.1 && r.time < end)
            .collect();
        assert!(during.len() > 200);
        assert!(
            during.iter().all(|r| r.coupled && r.n == 2),
            "a robot lost its coupling or counted the liar"
        );
        let tempo = tempo_error_percent(rows, attack_from, end, OMEGA).expect("rows");
        assert!(tempo.abs() < 1.0, "tempo {tempo:+.3} % under the lies");
    }
    let samples = spread_over(&t, attack_from, end);
    eprintln!(
        "FIGURE lies: {sent} refused; widest gap during and after {:.3} ms",
        max_spread_ms(&samples)
    );
    assert!(max_spread_ms(&samples) < 10.0);
}

/// A show with a key: two robots that hold it dance together with their
/// leader, who holds the leader key (N = 3); a robot with the show key that
/// says hello as the leader is refused, and so is a third robot without any
/// key (it runs free, never sent the mean); a raw client that sends a state
/// is told it needs the key.
#[test]
fn only_those_who_hold_the_show_key_take_part() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("show-key");
    let key = dir.join("show.key");
    std::fs::write(&key, "a key for the spring tour, 32 b\n").expect("key");
    let leader_key = dir.join("leader.key");
    std::fs::write(&leader_key, "the spring tour's leader, its key\n").expect("key");
    let key_arg = key.to_string_lossy().into_owned();
    let leader_arg = leader_key.to_string_lossy().into_owned();
    let (_server, addr) = server("127.0.0.1:0", &["--show-key", &key_arg, "--leader-key", &leader_arg]);
    let paths: Vec<PathBuf> = (0..5).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let mut robots: Vec<Proc> = (0..2)
        .map(|i| {
            robot(
                &addr,
                &format!("r{i}"),
                &paths[i],
                &["--duration", "5", "--show-key", &key_arg],
            )
        })
        .collect();
    robots.push(robot(&addr, "stranger", &paths[2], &["--duration", "5"]));
    robots.push(robot(
        &addr,
        "music",
        &paths[3],
        &["--duration", "5", "--leader", "--no-join", "--leader-key", &leader_arg],
    ));
    // Holds the show key, and proves it for the leader's role.
    robots.push(robot(
        &addr,
        "impostor",
        &paths[4],
        &[
            "--duration",
            "5",
            "--leader",
            "--no-join",
            "--initial-phase",
            "3",
            "--leader-key",
            &key_arg,
        ],
    ));

    let mut raw = TcpStream::connect(&addr).expect("connect");
    let t = chorus::clock::unix_now();
    raw.write_all(format!("hello:x:robot:sim;{t}:1:0:0:3.14159;ping:3;").as_bytes())
        .expect("write");
    let replies = read_until(&mut raw, "pong:3:", Duration::from_secs(3));
    assert!(replies.starts_with("challenge:"), "no challenge first: {replies}");
    assert!(
        replies.contains("error:unauthorized:this show needs its key"),
        "{replies}"
    );
    assert!(
        !replies.contains(":2:1;") && !replies.contains(":3:1;"),
        "an unadmitted client got the mean: {replies}"
    );
    drop(raw);

    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(20));
    }
    let t = traces(&paths);
    for rows in &t[..2] {
        let late: Vec<&TraceRow> = rows.iter().filter(|r| r.time > rows[0].time + 2.5).collect();
        assert!(late.len() > 100);
        assert!(late.iter().all(|r| r.coupled && r.n == 3), "a keyed robot saw N ≠ 3");
    }
    assert!(t[2].iter().all(|r| !r.coupled), "the stranger was coupled");
    let end = t[..2]
        .iter()
        .chain(&t[3..4])
        .map(|r| r[r.len() - 1].time)
        .fold(f64::INFINITY, f64::min);
    let group = [t[0].clone(), t[1].clone(), t[3].clone()];
    let samples = spread_over(&group, t[0][0].time + 3.0, end);
    let impostor = spread_over(&[t[0].clone(), t[4].clone()], t[0][0].time + 3.0, end);
    eprintln!(
        "FIGURE show key: widest gap of the two keyed robots and their leader {:.3} ms; the impostor stays {:.0} ms away",
        max_spread_ms(&samples),
        max_spread_ms(&impostor)
    );
    assert!(max_spread_ms(&samples) < 10.0);
    // The impostor started half a cycle off and no one followed it.
    assert!(max_spread_ms(&impostor) > 100.0);
    // The operator's command line proves the key too.
    let kappa = |extra: &[&str]| {
        bin()
            .args(["kappa", "2", "--server", &addr, "--operator-token", TOKEN])
            .args(extra)
            .env_remove("CHORUS_SHOW_KEY")
            .output()
            .expect("chorus kappa")
    };
    let refused = kappa(&[]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("show key"));
    let ok = kappa(&["--show-key", &key_arg]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert_eq!(String::from_utf8_lossy(&ok.stdout).trim(), "ok: kappa");
}

/// How an admitted participant lies ([`an_admitted_liar_moves_no_one`]).
#[derive(Debug, Clone, Copy)]
enum Lie {
    /// Always at φ = 1, as if it stood there turning.
    ConstantPhase,
    /// Half a cycle from the group's mean, which it reads off the broadcast.
    AntiPhase,
    /// A phase of its own that wanders (±0.2 rad a step).
    RandomWalk,
    /// An honest-looking oscillator this much fast (1.1: 10 %) that never
    /// couples.
    Fast(f64),
}

/// Sends plausible lies (on the unit circle, with the free flow's
/// derivative, stamped now) at 500 Hz until `until`.
fn lie(addr: &str, how: Lie, until: f64) -> std::thread::JoinHandle<u64> {
    let addr = addr.to_string();
    std::thread::spawn(move || {
        let Ok(mut s) = TcpStream::connect(&addr) else { return 0 };
        let _ = s.set_nonblocking(true);
        let _ = s.write_all(b"hello:liar:robot:sim;");
        let mut framer = chorus::protocol::Framer::from_server();
        let mut buf = [0u8; 8192];
        let (mut mean_phase, mut walk, mut seed, mut sent) = (0.0f64, 0.0f64, 12345u64, 0u64);
        while chorus::clock::unix_now() < until {
            while let Ok(n) = s.read(&mut buf) {
                if n == 0 {
                    break;
                }
                framer.push(&buf[..n], |f| {
                    if let chorus::protocol::Frame::Message(chorus::protocol::Message::Mean(m)) = f {
                        let t = chorus::clock::unix_now();
                        mean_phase = m.my.atan2(m.mx) + OMEGA * (t - m.time);
                    }
                });
            }
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            walk += ((seed >> 33) as f64 / f64::from(1u32 << 31) - 0.5) * 0.4;
            let t = chorus::clock::unix_now();
            let phi = match how {
                Lie::ConstantPhase => 1.0,
                Lie::AntiPhase => mean_phase + std::f64::consts::PI,
                Lie::RandomWalk => walk,
                Lie::Fast(rate) => rate * OMEGA * t,
            };
            let (c, sn) = (phi.cos(), phi.sin());
            let line = format!("{t}:{c}:{}:{sn}:{};", -OMEGA * sn, OMEGA * c);
            if s.write_all(line.as_bytes()).is_err() {
                break;
            }
            sent += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
        sent
    })
}

/// Eight honest robots and one participant the server admits (an open
/// server: as a key holder would be) that sends plausible lies at 500 Hz.
/// Each lie stays out of the mean while it is away from the group, so the
/// robots stay together and on tempo; with the paper's plain mean the
/// fixed phase alone holds the group back.
#[test]
fn an_admitted_liar_moves_no_one() {
    let _machine = super::procs::beside_others();
    let run = |how: Lie, paper: bool| {
        let dir = Scratch::new(&format!(
            "liar-{}-{paper}",
            format!("{how:?}").replace(['(', ')', '.'], "")
        ));
        let extra: &[&str] = if paper { &["--paper-mean"] } else { &[] };
        let (_server, addr) = server("127.0.0.1:0", extra);
        let paths: Vec<PathBuf> = (0..8).map(|i| dir.join(format!("r{i}.csv"))).collect();
        let robots: Vec<Proc> = (0..8)
            .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "8"]))
            .collect();
        let t0 = chorus::clock::unix_now();
        let liar = lie(&addr, how, t0 + 9.0);
        for mut r in robots {
            wait_exit(&mut r, Duration::from_secs(20));
        }
        let sent = liar.join().unwrap_or(0);
        assert!(sent > 1_000, "{how:?}: only {sent} lies sent");
        let t = traces(&paths);
        let end = t.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
        let from = t0 + 4.0;
        let widest = max_spread_ms(&spread_over(&t, from, end));
        let tempo = t
            .iter()
            .filter_map(|r| tempo_error_percent(r, from, end, OMEGA))
            .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
        (widest, tempo)
    };
    for how in [
        Lie::ConstantPhase,
        Lie::AntiPhase,
        Lie::RandomWalk,
        Lie::Fast(1.1),
        Lie::Fast(1.02),
    ] {
        let (widest, tempo) = run(how, false);
        eprintln!("FIGURE liar {how:?}: widest gap {widest:.3} ms, worst tempo {tempo:+.3} %");
        assert!(widest < 10.0, "{how:?}: the honest robots {widest:.3} ms apart");
        assert!(tempo.abs() < 1.0, "{how:?}: tempo {tempo:+.3} %");
    }
    let (widest, tempo) = run(Lie::ConstantPhase, true);
    eprintln!("FIGURE liar ConstantPhase, the paper's mean: widest gap {widest:.3} ms, worst tempo {tempo:+.3} %");
    assert!(tempo.abs() > 1.0, "the paper's mean resisted the lie: {tempo:+.3} %");
}

/// A κ change with the operator token reaches every robot's answers; one
/// with a wrong token is refused and changes nothing.
#[test]
fn kappa_changes_need_the_token_and_reach_every_robot() {
    let _machine = super::procs::beside_others();
    let dir = Scratch::new("kappa");
    let (_server, addr) = server("127.0.0.1:0", &[]);
    let paths: Vec<PathBuf> = (0..3).map(|i| dir.join(format!("r{i}.csv"))).collect();
    let robots: Vec<Proc> = (0..3)
        .map(|i| robot(&addr, &format!("r{i}"), &paths[i], &["--duration", "6"]))
        .collect();
    std::thread::sleep(Duration::from_secs(2));
    let refused = bin()
        .args(["kappa", "9", "--server", &addr, "--operator-token", "wrong"])
        .output()
        .expect("run");
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("unauthorized"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let changed_at = chorus::clock::unix_now();
    let ok = bin()
        .args(["kappa", "2.5", "--server", &addr, "--operator-token", TOKEN])
        .output()
        .expect("run");
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    for mut r in robots {
        wait_exit(&mut r, Duration::from_secs(15));
    }
    for rows in traces(&paths) {
        assert!(rows.iter().all(|r| r.kappa != 9.0), "the refused κ reached a robot");
        assert!(rows.iter().any(|r| r.coupled && r.kappa == 1.0 && r.time < changed_at));
        let later: Vec<&TraceRow> = rows.iter().filter(|r| r.coupled && r.time > changed_at + 0.2).collect();
        assert!(
            !later.is_empty() && later.iter().all(|r| r.kappa == 2.5),
            "κ = 2.5 did not reach a robot"
        );
    }
}

/// The server holds thousands of connections at once and counts every one
/// of their states in the mean it sends to each of them.
#[test]
fn the_server_holds_thousands_of_connections() {
    let _machine = super::procs::beside_others();
    const CLIENTS: usize = 2000;
    // States stay fresh, and their senders count as heard from, for the
    // whole test, however long connecting takes.
    let (_server, addr) = server("127.0.0.1:0", &["--stale", "60", "--silence", "60"]);
    let mut clients = Vec::with_capacity(CLIENTS);
    for i in 0..CLIENTS {
        let mut c = TcpStream::connect(&addr).unwrap_or_else(|e| panic!("connection {i}: {e}"));
        let phi = i as f64 * 0.001;
        // A fresh state each, all on the limit cycle near phase 0.
        let now = chorus::clock::unix_now();
        c.write_all(format!("{now}:{}:0:{}:0;", phi.cos(), phi.sin()).as_bytes())
            .expect("send a state");
        clients.push(c);
    }
    std::thread::sleep(Duration::from_millis(300));
    let want = format!(":{CLIENTS}:1;");
    for (i, c) in clients.iter_mut().enumerate() {
        // Stop at the first client that does not see everyone, rather
        // than wait on each of the others in turn.
        assert!(
            read_until(c, &want, Duration::from_millis(500)).contains(&want),
            "client {i} never saw N = {CLIENTS}"
        );
    }
}

/// Rates and limits a user can type are checked at the edge: a broadcast
/// rate of 1e-300 per second once panicked the broadcast task and left a
/// server that took connections and never answered; a robot's send rate
/// likewise. Each now exits at once with an error naming the option.
#[test]
fn rates_a_timer_cannot_hold_are_refused_by_name() {
    for (args, option) in [
        (&["server", "--listen", "127.0.0.1:0", "--rate", "1e-300"][..], "--rate"),
        (&["server", "--listen", "127.0.0.1:0", "--rate", "1e300"][..], "--rate"),
        (&["server", "--listen", "127.0.0.1:0", "--stale", "0"][..], "--stale"),
        (
            &["robot", "--server", "127.0.0.1:9", "--send-rate", "1e-300"][..],
            "--send-rate",
        ),
        (
            &["robot", "--server", "127.0.0.1:9", "--loop-rate", "1e9"][..],
            "--loop-rate",
        ),
        // The lab: a send rate that would never let virtual time advance,
        // and options in milliseconds named in milliseconds.
        (&["swarm", "--send-rate", "1e300"][..], "--send-rate"),
        (&["swarm", "--latency", "1e12"][..], "--latency"),
        (&["swarm", "--robots", "10000000"][..], "--robots"),
        (&["sweep", "--jitter-ratio", "inf"][..], "--jitter-ratio"),
        (&["demo", "--robots", "100000"][..], "--robots"),
        (&["demo", "--period", "1e-300"][..], "--period"),
        // κ past what robots believe, refused before it reaches a server.
        (&["kappa", "1e30", "--operator-token", "t"][..], "κ"),
    ] {
        let mut p = super::procs::Proc(
            super::procs::bin()
                .args(args)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("run chorus"),
        );
        // Refused at once, or (the defect) left running: bounded either way.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let status = loop {
            if let Some(s) = p.0.try_wait().expect("wait") {
                break s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{args:?} is still running after 10 s"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let mut stderr = String::new();
        if let Some(mut e) = p.0.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut stderr);
        }
        assert!(!status.success(), "{args:?} ran");
        assert!(
            stderr.contains(&format!("{option} must be a number from")),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// Hostile load (docs/security.md): connections past the cap are refused;
/// then slowloris clients, observers that never read, a flood of junk and
/// a client that steals an honest robot's name all at once. The honest
/// robots are answered throughout with N = 4 (the thief never counts), the
/// slowloris clients and the non-readers are closed, and the server's
/// memory stays small. The
/// answer ages are `chorus bench hostile`'s to measure, not a test's.
#[test]
fn hostile_clients_move_no_honest_robot() {
    use chorus::hostile::{resident_kib, Attack, AttackKind, HonestProbe};
    use std::sync::atomic::Ordering::Relaxed;
    let _one = super::procs::one_timing_test();
    let (server, addr) = server("127.0.0.1:0", &["--max-connections", "24"]);
    let sock: std::net::SocketAddr = addr.parse().expect("addr");
    let probes: Vec<HonestProbe> = (1..=4)
        .map(|i| HonestProbe::start(sock, &format!("r{i}"), 2.0).expect("probe"))
        .collect();
    std::thread::sleep(Duration::from_secs(1));
    let settle = || {
        for p in &probes {
            p.take();
        }
    };
    settle();
    let check = |phase: &str, seconds: f64| {
        for (i, p) in probes.iter().enumerate() {
            let log = p.take();
            assert!(
                log.n.len() as f64 > 0.5 * 50.0 * seconds,
                "{phase}: r{} got {} means in {seconds} s",
                i + 1,
                log.n.len()
            );
            assert!(log.n.iter().all(|&n| n == 4), "{phase}: N ≠ 4 at r{}", i + 1);
            assert!(log.errors.is_empty(), "{phase}: r{} was told {:?}", i + 1, log.errors);
        }
    };

    let past_cap = Attack::start(sock, AttackKind::PastCap, 24, "r1").expect("attack");
    std::thread::sleep(Duration::from_secs(3));
    let refused = past_cap.counts.refused_full.load(Relaxed);
    drop(past_cap);
    check("past the cap", 3.0);
    assert!(refused > 0, "no connection was refused past the cap");
    std::thread::sleep(Duration::from_millis(500));
    settle();

    let slowloris = Attack::start(sock, AttackKind::Slowloris, 6, "r1").expect("attack");
    let attacks = [
        Attack::start(sock, AttackKind::NonReader, 3, "r1").expect("attack"),
        Attack::start(sock, AttackKind::JunkFlood, 1, "r1").expect("attack"),
        Attack::start(sock, AttackKind::NameInUse, 1, "r1").expect("attack"),
        Attack::start(sock, AttackKind::DatagramFlood, 1, "r1").expect("attack"),
    ];
    std::thread::sleep(Duration::from_secs(10));
    let rss_kib = resident_kib(server.0.id()).expect("the server's memory");
    check("under the attacks", 10.0);
    let closed = slowloris.counts.closed.load(Relaxed);
    let non_readers_closed = attacks[0].counts.closed.load(Relaxed);
    let thefts = attacks[2].counts.name_in_use.load(Relaxed);
    eprintln!(
        "FIGURE hostile: {refused} refused past the cap, {closed} slowloris and {non_readers_closed} non-readers \
         closed, {thefts} name thefts refused, {:.1} MiB of junk sent, server RSS {:.1} MiB",
        attacks[1].counts.bytes.load(Relaxed) as f64 / 1048576.0,
        rss_kib as f64 / 1024.0
    );
    let flooded = attacks[3].counts.bytes.load(Relaxed);
    eprintln!(
        "FIGURE hostile: {:.1} MiB of datagrams sent",
        flooded as f64 / 1048576.0
    );
    assert!(flooded > 1 << 20, "the datagram flood sent only {flooded} bytes");
    assert!(closed >= 6, "only {closed} of 6 slowloris clients were closed in 10 s");
    assert!(
        non_readers_closed >= 3,
        "only {non_readers_closed} of 3 non-readers were closed in 10 s"
    );
    assert!(thefts >= 1, "the name thief was never told");
    assert!(rss_kib < 64 * 1024, "server RSS {rss_kib} KiB");
}

/// `chorus bench server` loads a real server (states on the connections,
/// and by datagram) and mosquitto with its aggregator by the same
/// generator: every robot connects and gets its means from each, at about
/// the rate due, with ages that are numbers.
#[test]
fn the_server_load_bench_measures_both_quorums() {
    let _machine = super::procs::beside_others();
    let out = bin()
        .args([
            "bench",
            "server",
            "--robots",
            "30",
            "--seconds",
            "1.5",
            "--warmup",
            "1",
            "--transports",
            "stream,datagram,multicast",
            "--robots-per-socket",
            "4",
            "--mosquitto",
            "--json",
        ])
        .output()
        .expect("run chorus bench server");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "bench server failed: {}{}",
        text,
        String::from_utf8_lossy(&out.stderr)
    );
    let json = &text[text.find("\n[").expect("the JSON after the table") + 1..];
    let runs: serde_json::Value = serde_json::from_str(json).expect("JSON");
    let runs = runs.as_array().expect("a list");
    assert_eq!(runs.len(), 4, "{json}");
    for (run, quorum) in runs.iter().zip([
        "chorus server",
        "chorus server, datagrams",
        "chorus server, multicast",
        "mosquitto + aggregator",
    ]) {
        assert_eq!(run["quorum"], quorum);
        assert_eq!(run["connected"], 30, "{run}");
        let (answers, due) = (
            run["answers"].as_f64().expect("answers"),
            run["answers_due"].as_f64().expect("due"),
        );
        assert!(
            answers > 0.5 * due && answers < 1.1 * due,
            "{quorum}: {answers} of {due} due"
        );
        assert!(
            run["per_robot_hz"][0].as_f64().expect("rate") > 10.0,
            "{quorum}: a robot starved: {run}"
        );
        let p99 = run["age_ms"][1].as_f64().expect("p99");
        assert!(p99 > 0.0 && p99 < 1000.0, "{quorum}: p99 {p99} ms");
        assert!(run["quorum_rss_kib"][1].as_u64().expect("rss") > 0, "{run}");
        // Each way its means were to come: by datagram, and by the group.
        let share = |field: &str| run[field].as_f64().expect("a count") / answers;
        match quorum {
            "chorus server, datagrams" => {
                assert!(share("answers_by_datagram") > 0.9 && share("answers_by_group") == 0.0)
            }
            "chorus server, multicast" => assert!(share("answers_by_group") > 0.9, "{run}"),
            _ => assert_eq!(share("answers_by_datagram"), 0.0),
        }
    }
}
