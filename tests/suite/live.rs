//! The live quorum pieces the studio is built on, over loopback.

use std::io::{Read as _, Write as _};
use std::time::{Duration, Instant};

use chorus::live::{Conditions, EmbeddedServer, ImpairedLink};
use chorus::quorum::ServerConfig;

/// Round trip of a ping through the link, s; `None` if no pong came back
/// within `wait` (the connection itself must open).
fn ping_rtt_within(addr: std::net::SocketAddr, wait: Duration) -> Option<f64> {
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_millis(50))).expect("timeout");
    let start = Instant::now();
    s.write_all(b"hello:probe:observer:none;ping:1;").expect("send");
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while start.elapsed() < wait {
        if let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
            if String::from_utf8_lossy(&got).contains("pong:1:") {
                return Some(start.elapsed().as_secs_f64());
            }
        }
    }
    None
}

/// Round trip of a datagram ping through the link (its UDP port of the
/// same number), s; `None` if no pong came back within `wait`.
fn datagram_rtt_within(addr: std::net::SocketAddr, wait: Duration) -> Option<f64> {
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    udp.connect(addr).expect("address the link");
    udp.set_read_timeout(Some(wait)).expect("timeout");
    let start = Instant::now();
    udp.send(format!("uping:{}:1;", "abcd".repeat(8)).as_bytes())
        .expect("send");
    let mut buf = [0u8; 256];
    let n = udp.recv(&mut buf).ok()?;
    assert!(
        buf[..n].starts_with(format!("upong:{}:1:", "abcd".repeat(8)).as_bytes()),
        "{}",
        String::from_utf8_lossy(&buf[..n])
    );
    Some(start.elapsed().as_secs_f64())
}

fn ping_rtt(addr: std::net::SocketAddr) -> f64 {
    ping_rtt_within(addr, Duration::from_secs(5)).expect("a pong within 5 s")
}

/// The studio's impaired link delays each message by the latency set
/// live, in both directions: a ping's round trip is twice it, on the
/// connection and as a datagram.
#[test]
fn the_impaired_link_delays_by_the_latency_set_live() {
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let link = ImpairedLink::start(server.addr).expect("link");
    let direct = ping_rtt(link.addr);
    assert!(direct < 0.1, "no impairment: {direct} s");
    link.set(Conditions {
        latency_s: 0.15,
        jitter_s: 0.0,
        loss: 0.0,
        udp_blocked: false,
    });
    let slow = ping_rtt(link.addr);
    assert!((0.29..0.45).contains(&slow), "2 × 150 ms expected, got {slow} s");
    let slow = datagram_rtt_within(link.addr, Duration::from_secs(5)).expect("a datagram pong");
    assert!(
        (0.29..0.45).contains(&slow),
        "2 × 150 ms expected of a datagram, got {slow} s"
    );
    link.set(Conditions {
        latency_s: 0.0,
        jitter_s: 0.0,
        loss: 1.0,
        udp_blocked: false,
    });
    // Every message lost: no pong in a second (ten times the round trip
    // the link had).
    assert_eq!(
        ping_rtt_within(link.addr, Duration::from_secs(1)),
        None,
        "a fully lossy link delivered a pong"
    );
    assert_eq!(
        datagram_rtt_within(link.addr, Duration::from_secs(1)),
        None,
        "a fully lossy link delivered a datagram pong"
    );
}

/// The studio's pieces with a show key: its simulated robots, its watcher
/// and its operator prove the key to a keyed server; a watcher and an
/// operator without it get nothing and change nothing.
#[test]
fn the_studio_s_pieces_prove_the_show_key() {
    use chorus::live::{send_kappa, SimRobot, Watcher};
    use chorus::protocol::auth::ShowKey;
    let key = ShowKey::new(b"the studio's own show key").expect("key");
    let server = EmbeddedServer::start(ServerConfig {
        operator_token: Some("op".into()),
        show_key: Some(key.clone()),
        ..ServerConfig::default()
    })
    .expect("server");
    let _robots: Vec<SimRobot> = (0..2)
        .map(|i| {
            SimRobot::start(
                server.addr,
                &format!("s{i}"),
                2.0,
                false,
                Some(i as f64),
                Some(key.clone()),
            )
        })
        .collect::<Result<_, _>>()
        .expect("robots");
    let keyed = Watcher::start(server.addr, "studio", Some(key.clone())).expect("watcher");
    let stranger = Watcher::start(server.addr, "stranger", None).expect("watcher");
    let start = Instant::now();
    while keyed.snapshot().mean.is_none_or(|m| m.n < 2) {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "the keyed watcher never saw both robots"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(keyed.snapshot().peers.len(), 2);
    assert!(
        stranger.snapshot().mean.is_none(),
        "a watcher without the key got the mean"
    );
    let refused = send_kappa(server.addr, "op", 2.0, None).expect_err("κ without the key");
    assert!(refused.contains("show key"), "{refused}");
    send_kappa(server.addr, "op", 2.0, Some(&key)).expect("κ with the key");
    let start = Instant::now();
    while keyed.snapshot().mean.is_none_or(|m| m.kappa != 2.0) {
        assert!(start.elapsed() < Duration::from_secs(3), "κ did not change");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The studio's watcher measures its own clock against the server's, as a
/// robot does (by datagram pings): with its clock 2.5 s behind, it finds the offset within a
/// millisecond, and reads a robot's phase (at one instant of the true
/// clock) as a watcher on the server's own clock does.
#[test]
fn the_watcher_measures_its_clock_and_reads_phases_on_the_servers() {
    use chorus::clock::unix_now;
    use chorus::live::{LocalClock, SimRobot, Watcher};
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let _robot = SimRobot::start(server.addr, "s1", 2.0, false, Some(0.0), None).expect("robot");
    let behind: LocalClock = std::sync::Arc::new(|| unix_now() - 2.5);
    let shifted = Watcher::start_on(server.addr, "studio", None, behind).expect("watcher");
    let straight = Watcher::start(server.addr, "probe", None).expect("watcher");
    let start = Instant::now();
    let ready = |w: &Watcher| {
        let s = w.snapshot();
        s.clock.is_some() && s.peers.iter().any(|p| p.name == "s1")
    };
    while !(ready(&shifted) && ready(&straight)) {
        assert!(start.elapsed() < Duration::from_secs(5), "no estimate or no robot");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Past the burst of six pings.
    std::thread::sleep(Duration::from_millis(500));
    // Read off datagram pings, the server answering them.
    for w in [&shifted, &straight] {
        assert_eq!(w.snapshot().clock_path, chorus::sync::clock_offset::PingPath::Datagram);
    }
    let estimate = shifted.snapshot().clock.expect("estimate");
    assert!(
        (estimate.offset_s - 2.5).abs() < 1e-3,
        "offset {:.6} s for a clock 2.5 s behind",
        estimate.offset_s
    );
    assert!(estimate.uncertainty_s < 1e-3, "± {:.6} s", estimate.uncertainty_s);
    let (a, b) = (shifted.snapshot(), straight.snapshot());
    let truth = unix_now();
    let phase = |s: &chorus::live::Snapshot, local: f64| {
        s.peers
            .iter()
            .find(|p| p.name == "s1")
            .expect("s1")
            .phase_at(s.server_time(local))
    };
    let omega = std::f64::consts::PI;
    let apart_ms = chorus::sync::wrap_angle(phase(&a, truth - 2.5) - phase(&b, truth)).abs() / omega * 1e3;
    eprintln!(
        "watcher 2.5 s behind: offset off by {:.3} ms (± {:.3} ms); s1 read {apart_ms:.3} ms apart",
        (estimate.offset_s - 2.5) * 1e3,
        estimate.uncertainty_s * 1e3
    );
    assert!(apart_ms < 2.0, "the two watchers read s1 {apart_ms:.3} ms apart");
}

/// With a multicast group on the server, an agent that connects to it
/// straight takes its means from the group (one datagram a tick for every
/// robot that listens); one that connects through a relay (the link) sees
/// the group's datagrams come from another address than the server it
/// connected to, takes none of them, and within `MEANS_WAIT_S` says
/// `unicast;` and gets its means to its own address instead. Both stay
/// coupled.
#[test]
fn an_agent_s_means_come_by_the_multicast_group_only_from_its_server() {
    use chorus::robot::{RobotConfig, MEANS_WAIT_S};
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port();
    let group = std::net::SocketAddrV4::new(std::net::Ipv4Addr::new(239, 255, 70, 2), port);
    let server = EmbeddedServer::start(ServerConfig {
        multicast: Some(group),
        ..ServerConfig::default()
    })
    .expect("server");
    let link = ImpairedLink::start(server.addr).expect("link");
    let seconds = 7.0;
    let run = |name: &str, to: std::net::SocketAddr| {
        let config = RobotConfig {
            server: to.to_string(),
            name: name.into(),
            period_s: 2.0,
            duration_s: Some(seconds),
            ..RobotConfig::default()
        };
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        std::thread::spawn(move || chorus::robot::run(config, stop))
    };
    let straight = run("straight", server.addr);
    let relayed = run("relayed", link.addr);
    let straight = straight.join().expect("the agent ran").expect("the agent ran");
    let relayed = relayed.join().expect("the agent ran").expect("the agent ran");
    eprintln!("{straight:?}\n{relayed:?}");
    // Datagram pings need a second or two to come back before the states
    // go by datagram; after that, every mean by the group.
    assert!(
        straight.means_by_multicast as f64 >= 0.5 * 50.0 * (seconds - 3.0),
        "too few means by the group: {straight:?}"
    );
    assert!(straight.means_by_multicast as f64 >= 0.9 * straight.means_by_datagram as f64);
    assert_eq!(
        relayed.means_by_multicast, 0,
        "a group datagram from another address was taken"
    );
    assert!(
        relayed.means_by_datagram as f64 >= 0.5 * 50.0 * (seconds - 3.0 - MEANS_WAIT_S),
        "no means to its own address after giving up on the group: {relayed:?}"
    );
    for s in [&straight, &relayed] {
        assert!(
            s.coupled_steps as f64 >= 0.7 * s.steps as f64,
            "coupled too little: {s:?}"
        );
    }
}

/// An agent sends its states by datagram once the server answers its
/// datagram pings, and its means come back so; when the network then
/// drops every datagram, within `MEANS_WAIT_S` its states and means are
/// back on the connection, and it stays coupled; once datagrams get
/// through again, `DATAGRAM_RETRY_S` after it gave up they are used again.
#[test]
fn an_agent_s_states_go_by_datagram_and_back_on_the_connection_when_udp_is_blocked() {
    use chorus::robot::{RobotConfig, DATAGRAM_RETRY_S, MEANS_WAIT_S};
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let link = ImpairedLink::start(server.addr).expect("link");
    let config = RobotConfig {
        server: link.addr.to_string(),
        name: "dg".into(),
        period_s: 2.0,
        duration_s: Some(14.0),
        ..RobotConfig::default()
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let agent = std::thread::spawn(move || chorus::robot::run(config, stop));
    std::thread::sleep(Duration::from_secs(4));
    link.set(Conditions {
        udp_blocked: true,
        ..Conditions::default()
    });
    std::thread::sleep(Duration::from_secs(3));
    link.set(Conditions::default());
    let summary = agent.join().expect("the agent ran").expect("the agent ran");
    eprintln!("{summary:?}");
    // Four seconds of means by datagram at 50 Hz, then, after the wait,
    // the connection's until the retry (a few came there before the
    // switch), then datagrams again: more than the first four seconds
    // could bring.
    let on_stream_s = DATAGRAM_RETRY_S;
    let again_s = 14.0 - 4.0 - MEANS_WAIT_S - DATAGRAM_RETRY_S;
    assert!(
        summary.means_by_datagram as f64 >= 50.0 * 4.0 + 0.5 * 50.0 * again_s,
        "datagrams not taken up again: {summary:?}"
    );
    assert!(
        summary.means_by_stream as f64 >= 0.5 * 50.0 * on_stream_s,
        "{summary:?}"
    );
    assert!(
        summary.coupled_steps as f64 >= 0.7 * summary.steps as f64,
        "coupled too little: {summary:?}"
    );
}
