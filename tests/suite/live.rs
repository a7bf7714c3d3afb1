//! The live quorum pieces the studio is built on, over loopback.

use std::io::{Read as _, Write as _};
use std::time::{Duration, Instant};

use chorus::live::{Conditions, EmbeddedServer, ImpairedLink};
use chorus::quorum::ServerConfig;

/// Round trip of a ping through the link, s.
fn ping_rtt(addr: std::net::SocketAddr) -> f64 {
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_millis(50))).expect("timeout");
    let start = Instant::now();
    s.write_all(b"hello:probe:observer:none;ping:1;").expect("send");
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while start.elapsed() < Duration::from_secs(5) {
        if let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
            if String::from_utf8_lossy(&got).contains("pong:1:") {
                return start.elapsed().as_secs_f64();
            }
        }
    }
    panic!("no pong in 5 s: {}", String::from_utf8_lossy(&got));
}

/// The studio's impaired link delays each message by the latency set
/// live, in both directions: a ping's round trip is twice it.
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
    });
    let slow = ping_rtt(link.addr);
    assert!((0.29..0.45).contains(&slow), "2 × 150 ms expected, got {slow} s");
    // Every message lost: nothing comes back.
    link.set(Conditions {
        latency_s: 0.0,
        jitter_s: 0.0,
        loss: 1.0,
    });
    let r = std::panic::catch_unwind(|| ping_rtt(link.addr));
    assert!(r.is_err(), "a fully lossy link delivered a pong");
}
