//! The robot agent on a NAO, for real: libqi's Python binding (`pip install
//! qi`) hosts a virtual NAO whose ALMotion records every call
//! (`tests/virtual_nao.py`), and `chorus robot --sink naoqi` dances the demo
//! on it through the agent's bridge.

use std::f64::consts::TAU;
use std::io::{BufRead as _, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use chorus::choreo::nao::{head_pitch_range, Joint};
use chorus::live::EmbeddedServer;
use chorus::quorum::ServerConfig;
use chorus::robot::motion::Choreographer;
use chorus::robot::trace::read_trace;
use serde_json::Value;

/// These tests time a dance on 2 cores: one at a time.
pub(crate) static ONE: Mutex<()> = Mutex::new(());

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The interpreter with libqi's binding: `CHORUS_PYTHON` (what `./test`
/// sets), else the project's virtualenv, else `python3`.
fn python() -> String {
    if let Ok(p) = std::env::var("CHORUS_PYTHON") {
        return p;
    }
    let venv = root().join(".venv/bin/python");
    if venv.exists() {
        return venv.to_string_lossy().into_owned();
    }
    "python3".into()
}

/// A virtual NAO on `port` (0: any); its URL.
pub(crate) fn virtual_nao(calls: &Path, port: u16) -> (Child, String) {
    let mut child = Command::new(python())
        .arg(root().join("tests/virtual_nao.py"))
        .arg(calls)
        .arg(port.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("python3 with the qi package (pip install qi) runs the virtual NAO");
    // libqi logs on stdout too: the URL is the line that is one; the rest
    // is drained so the virtual NAO never blocks on a full pipe.
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut url = None;
    for _ in 0..50 {
        let mut line = String::new();
        if out.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        if line.starts_with("tcp://") {
            url = Some(line.trim().to_string());
            break;
        }
    }
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    (child, url.expect("the virtual NAO printed no URL"))
}

/// Stops a virtual NAO and returns what its ALMotion was asked.
pub(crate) fn calls_of(mut nao: Child, calls: &Path) -> Vec<Value> {
    drop(nao.stdin.take());
    let start = Instant::now();
    while nao.try_wait().expect("wait").is_none() && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = nao.kill();
    let text = std::fs::read_to_string(calls).expect("the calls file");
    serde_json::from_str::<Vec<Value>>(&text).expect("JSON calls")
}

/// `chorus robot` dancing on the NAO at `url`; its log goes to
/// `osc_trace` with `.log` added.
fn dance_on(server: &EmbeddedServer, url: &str, seconds: f64, osc_trace: &Path) -> Child {
    dance_on_at(server.addr, url, seconds, osc_trace)
}

/// As [`dance_on`], against the server at `server`.
pub(crate) fn dance_on_at(server: std::net::SocketAddr, url: &str, seconds: f64, osc_trace: &Path) -> Child {
    let log = std::fs::File::create(osc_trace.with_extension("log")).expect("log file");
    Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["robot", "--name", "nao1", "--no-join", "--server"])
        .arg(server.to_string())
        .arg("--choreography")
        .arg(root().join("choreographies/demo.ron"))
        .args(["--sink", "naoqi", "--nao", url, "--duration"])
        .arg(seconds.to_string())
        .arg("--trace")
        .arg(osc_trace)
        .env("CHORUS_PYTHON", python())
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("chorus robot")
}

pub(crate) fn method(c: &Value) -> &str {
    c[1].as_str().unwrap_or("")
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| a.iter().filter_map(|s| s.as_str().map(String::from)).collect())
        .unwrap_or_default()
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// The 150 ms moves: (time received, names, angles).
pub(crate) fn moves(calls: &[Value]) -> Vec<(f64, Vec<String>, Vec<f64>)> {
    calls
        .iter()
        .filter(|c| method(c) == "angleInterpolation" && (c[4].as_f64().unwrap_or(0.0) - 0.15).abs() < 1e-9)
        .map(|c| (c[0].as_f64().unwrap_or(0.0), strings(&c[2]), numbers(&c[3])))
        .collect()
}

/// Every move is the command the dance gives at the phase 150 ms ahead of a
/// state the oscillator had just before the call: never an old one. "Just
/// before" is 200 ms: a command that queued behind an outage or a slow
/// bridge would be older (the NAO was away 1.5 s), while the path from the
/// loop through the bridge's Python to the NAO takes a few ms on an idle
/// machine and tens beside stress-ng.
fn each_move_is_a_fresh_command(moves: &[(f64, Vec<String>, Vec<f64>)], trace: &Path) {
    let dance = chorus::choreo::load(&root().join("choreographies/demo.ron")).expect("demo");
    let ch = Choreographer::new(&dance);
    let rows = read_trace(trace).expect("oscillator trace");
    // The cycle of each row, counted from the trace's own wraps.
    let mut cycle = 0i64;
    let mut cycles = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        if i > 0 && r.phi.rem_euclid(TAU) < rows[i - 1].phi.rem_euclid(TAU) - std::f64::consts::PI {
            cycle += 1;
        }
        cycles.push(cycle);
    }
    for (t, names, angles) in moves {
        let fresh = rows.iter().zip(&cycles).any(|(r, &k)| {
            let lag = t - r.time;
            (0.0..0.2).contains(&lag) && {
                let (expected, _) = ch.command(r.time, r.phi, k);
                expected.names() == *names && expected.angles.iter().zip(angles).all(|(a, b)| (a - b).abs() < 1e-9)
            }
        });
        assert!(
            fresh,
            "the move received at {t:.3} is no command of the 200 ms before it"
        );
    }
}

#[test]
fn the_agent_dances_the_demo_on_a_virtual_nao() {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let scratch = super::scratch::Scratch::new("nao-demo");
    let calls_file = scratch.join("calls.json");
    let osc = scratch.join("osc.csv");
    let (nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on(&server, &url, 5.0, &osc);
    assert!(robot.wait().expect("robot").success(), "chorus robot failed");
    let calls = calls_of(nao, &calls_file);

    // Stiffness on, then the slow move to the first pose.
    assert_eq!(method(&calls[0]), "setStiffnesses", "{:?}", calls[0]);
    assert_eq!((calls[0][2].as_str(), calls[0][3].as_f64()), (Some("Body"), Some(1.0)));
    assert_eq!(method(&calls[1]), "angleInterpolation");
    assert_eq!(calls[1][4].as_f64(), Some(2.0), "the first move is slow");
    // At the end: the rest, stiffness off.
    let n = calls.len();
    assert_eq!(method(&calls[n - 2]), "rest");
    assert_eq!(method(&calls[n - 1]), "setStiffnesses");
    assert_eq!(calls[n - 1][3].as_f64(), Some(0.0), "stiffness off at the end");

    let moves = moves(&calls);
    // About 3 s of dance after the 2 s slow move, at 100 loops a second.
    assert!(moves.len() > 200, "only {} moves", moves.len());
    // One command per loop: the moves come every loop (10 ms), never two in one.
    let mut gaps: Vec<f64> = moves.windows(2).map(|w| w[1].0 - w[0].0).collect();
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    eprintln!(
        "{} moves, median interval {:.1} ms, shortest {:.1} ms",
        moves.len(),
        median * 1000.0,
        gaps[0] * 1000.0
    );
    assert!((0.008..0.012).contains(&median), "median interval {median} s");
    let dance = chorus::choreo::load(&root().join("choreographies/demo.ron")).expect("demo");
    let animated: Vec<String> = chorus::choreo::Sampler::new(&dance)
        .animated()
        .iter()
        .map(|j| j.name().to_string())
        .collect();
    for (_, names, angles) in &moves {
        assert_eq!(*names, animated, "the joints the dance moves");
        let yaw = names.iter().position(|n| n == "HeadYaw").map(|i| angles[i]);
        for (name, &a) in names.iter().zip(angles) {
            let j = Joint::from_name(name).expect("a NAO joint");
            let (lo, hi) = match (j, yaw) {
                (Joint::HeadPitch, Some(y)) => head_pitch_range(y),
                _ => (j.spec().min, j.spec().max),
            };
            assert!((lo..=hi).contains(&a), "{name} = {a} outside [{lo}, {hi}]");
        }
    }
    each_move_is_a_fresh_command(&moves, &osc);
}

#[test]
fn the_agent_survives_a_nao_that_goes_away() {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let scratch = super::scratch::Scratch::new("nao-away");
    let (first_file, second_file, osc) = (
        scratch.join("first.json"),
        scratch.join("second.json"),
        scratch.join("osc2.csv"),
    );
    let (nao, url) = virtual_nao(&first_file, port);
    let mut robot = dance_on(&server, &url, 9.0, &osc);
    std::thread::sleep(Duration::from_millis(3_500));
    let before = calls_of(nao, &first_file);
    let gone_at = chorus::clock::unix_now();
    std::thread::sleep(Duration::from_millis(1_500));
    let (nao, _) = virtual_nao(&second_file, port);
    let back_at = chorus::clock::unix_now();
    assert!(robot.wait().expect("robot").success(), "chorus robot failed");
    let after = calls_of(nao, &second_file);

    assert!(moves(&before).len() > 50, "the dance had begun");
    // Back: stiffness on and a slow move, then the dance again; the end is a rest.
    assert_eq!(method(&after[0]), "setStiffnesses", "{:?}", after.first());
    assert_eq!(after[0][3].as_f64(), Some(1.0));
    assert_eq!(method(&after[1]), "angleInterpolation");
    assert_eq!(after[1][4].as_f64(), Some(1.0), "a slow move back to the pose");
    let resumed = moves(&after);
    assert!(resumed.len() > 100, "only {} moves after the return", resumed.len());
    assert!(after.iter().any(|c| method(c) == "rest"), "no rest at the end");
    let reconnect_s = resumed[0].0 - back_at;
    eprintln!("back at the NAO {reconnect_s:.2} s after it returned (the slow move is 1 s)");
    // The bridge tries again 0.2, 0.6, 1.4, 3.0 and 5.0 s after the loss
    // (0.2 s doubling to 2 s), so for a 1.5 s absence it is back at the
    // 3.0 s try (or the 5.0 s one, if the NAO is slow to listen), then the
    // 1 s slow move: 2.5 s after the return (4.5 s at worst). Measured 2.46 s.
    assert!(
        (2.0..4.8).contains(&reconnect_s),
        "back at the NAO {reconnect_s:.2} s after it returned"
    );
    // And it tried on that schedule, not at the rate moves come in (it
    // used to try a hundred times a second, a warning each).
    let log = std::fs::read_to_string(osc.with_extension("log")).expect("the robot's log");
    let tries = log.matches("NAO away; reconnecting").count();
    assert!((2..=6).contains(&tries), "{tries} tries while the NAO was away 1.5 s");
    // Nothing queued while it was away: every move is a fresh command.
    each_move_is_a_fresh_command(&resumed, &osc);
    // The oscillator ran on through the outage: an oscillator that waited
    // on the NAO would stall for the 1.5 s it was away, or for the bridge's
    // reconnection. The bound is far from both and far above what a loaded
    // machine's scheduler does to a 100 Hz loop (53 ms seen beside
    // stress-ng): it tells blocking from being descheduled.
    let rows = read_trace(&osc).expect("trace");
    let widest = rows.windows(2).map(|w| w[1].time - w[0].time).fold(0.0, f64::max);
    eprintln!("widest gap between oscillator steps: {:.1} ms", widest * 1e3);
    assert!(widest < 0.5, "the oscillator stalled for {widest:.3} s");
    assert!(rows.iter().any(|r| r.time > gone_at && r.time < back_at));
    // The first file is written; keep the temp dir tidy.
    let _ = std::fs::remove_file(&first_file);
    let _ = std::io::stdout().flush();
}

/// Ctrl-C in the middle of the dance: the agent puts the NAO to rest and
/// turns the stiffness off before it exits.
#[test]
fn ctrl_c_puts_the_nao_to_rest() {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let scratch = super::scratch::Scratch::new("nao-ctrl-c");
    let (calls_file, osc) = (scratch.join("ctrlc.json"), scratch.join("osc3.csv"));
    let (nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on(&server, &url, 60.0, &osc);
    std::thread::sleep(Duration::from_millis(3_000));
    let interrupted = Command::new("kill")
        .args(["-INT", &robot.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(interrupted.success());
    let start = Instant::now();
    let status = loop {
        if let Some(s) = robot.try_wait().expect("wait") {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "the robot did not stop on Ctrl-C"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "chorus robot exited with {status}");
    let calls = calls_of(nao, &calls_file);
    assert!(moves(&calls).len() > 20, "the dance had begun");
    let n = calls.len();
    assert_eq!(method(&calls[n - 2]), "rest", "{:?}", &calls[n.saturating_sub(3)..]);
    assert_eq!(method(&calls[n - 1]), "setStiffnesses");
    assert_eq!(calls[n - 1][3].as_f64(), Some(0.0), "stiffness off after Ctrl-C");
}

/// A NAO that does not confirm its safe rest (gone before the end) fails
/// the run: the agent exits with an error naming the rest, never 0 with a
/// robot that may still be stiff.
#[test]
fn a_rest_the_nao_does_not_confirm_fails_the_run() {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig::default()).expect("server");
    let scratch = super::scratch::Scratch::new("nao-unrested");
    let (calls_file, osc) = (scratch.join("unrested.json"), scratch.join("osc4.csv"));
    let (mut nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on(&server, &url, 3.0, &osc);
    std::thread::sleep(Duration::from_millis(1_500));
    // The NAO goes away for good before the dance ends.
    let _ = nao.kill();
    let _ = nao.wait();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = robot.try_wait().expect("wait") {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "the robot did not stop");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(!status.success(), "exit 0 with no rest confirmed");
    let log = std::fs::read_to_string(osc.with_extension("log")).expect("the robot's log");
    assert!(!log.contains("NAO at rest"), "the log claims a rest:\n{log}");
    assert!(
        log.contains("safe rest"),
        "the log does not say the rest failed:\n{log}"
    );
}

/// `chorus` with `args`, to its end within `limit`: its status and its log
/// (stderr) and output.
fn chorus_within(args: &[&str], limit: Duration) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("chorus");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            break;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("chorus {args:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status, text)
}

/// The operator's emergency stop (`chorus estop`, through the protocol)
/// reaches a NAO in the middle of its dance: its agent ends the dance and
/// puts it to rest at once, says who stopped it, and a robot that joins
/// while the stop holds does not dance; after `chorus release` robots run
/// again.
#[test]
fn an_emergency_stop_rests_the_nao_and_holds_until_released() {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig {
        operator_token: Some("s3cret".into()),
        ..ServerConfig::default()
    })
    .expect("server");
    let addr = server.addr.to_string();
    let scratch = super::scratch::Scratch::new("nao-estop");
    let (calls_file, osc) = (scratch.join("estop.json"), scratch.join("osc5.csv"));
    let (nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on(&server, &url, 60.0, &osc);
    // The slow move to the first pose takes 2 s; then it dances.
    std::thread::sleep(Duration::from_millis(3_000));
    let operator = ["--server", &addr, "--operator-token", "s3cret", "--name", "console"];
    let sent = chorus::clock::unix_now();
    let (status, out) = chorus_within(&[&["estop"][..], &operator].concat(), Duration::from_secs(5));
    assert!(status.success(), "chorus estop: {out}");
    assert!(out.contains("ok: estop"), "{out}");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = robot.try_wait().expect("wait") {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "the robot did not stop");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "chorus robot exited with {status}");
    let log = std::fs::read_to_string(osc.with_extension("log")).expect("robot log");
    assert!(log.contains("emergency stop by console"), "{log}");
    let calls = calls_of(nao, &calls_file);
    assert!(moves(&calls).len() > 20, "the dance had begun");
    let rest = calls.iter().position(|c| method(c) == "rest").expect("a rest");
    let rest_at = calls[rest][0].as_f64().expect("time");
    let latency = rest_at - sent;
    eprintln!("estop sent to ALMotion.rest: {:.0} ms", latency * 1e3);
    // The command's own connection (a hello, the first mean), one
    // broadcast, one loop and the bridge: well under a second. A bound
    // that only a stop that waited for the dance's end could cross.
    assert!(latency < 2.0, "the rest came {latency:.3} s after the stop");
    // Nothing moves after the rest but the stiffness going off.
    assert!(
        calls[rest + 1..].iter().all(|c| method(c) == "setStiffnesses"),
        "{:?}",
        &calls[rest..]
    );
    assert_eq!(calls[calls.len() - 1][3].as_f64(), Some(0.0), "stiffness off");
    // A NAO whose agent starts while the stop holds is stopped at its
    // first broadcast, long before its 30 s, and never stiffened or moved.
    let (late_calls, late_osc) = (scratch.join("estop-late.json"), scratch.join("osc5-late.csv"));
    let (late_nao, late_url) = virtual_nao(&late_calls, 0);
    let mut late = dance_on(&server, &late_url, 30.0, &late_osc);
    let start = Instant::now();
    while late.try_wait().expect("wait").is_none() {
        assert!(start.elapsed() < Duration::from_secs(10), "the late robot did not stop");
        std::thread::sleep(Duration::from_millis(20));
    }
    let log = std::fs::read_to_string(late_osc.with_extension("log")).expect("late robot log");
    assert!(log.contains("emergency stop by console"), "{log}");
    let calls = calls_of(late_nao, &late_calls);
    assert!(
        !calls
            .iter()
            .any(|c| matches!(method(c), "angleInterpolation" | "setAngles")
                || (method(c) == "setStiffnesses" && c[3].as_f64() == Some(1.0))),
        "the late NAO was stiffened or moved during the stop: {calls:?}"
    );
    // Released: a robot runs its whole (short) dance again.
    let (status, out) = chorus_within(&[&["release"][..], &operator].concat(), Duration::from_secs(5));
    assert!(status.success() && out.contains("ok: release"), "{out}");
    let again = [
        "robot",
        "--name",
        "again",
        "--no-join",
        "--server",
        &addr,
        "--duration",
        "1.5",
    ];
    let (status, out) = chorus_within(&again, Duration::from_secs(10));
    assert!(status.success(), "{out}");
    assert!(!out.contains("emergency stop"), "{out}");
}

/// A dancing NAO's agent reports its body (battery, the hottest joint,
/// stiffness, posture, the NAOqi link) through the server to a watcher,
/// and blinks its eyes when the operator asks it to show itself
/// (`chorus identify`).
#[test]
fn a_nao_reports_its_body_and_blinks_when_asked() {
    use chorus::protocol::Posture;
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let server = EmbeddedServer::start(ServerConfig {
        operator_token: Some("s3cret".into()),
        ..ServerConfig::default()
    })
    .expect("server");
    let addr = server.addr.to_string();
    let scratch = super::scratch::Scratch::new("nao-body");
    let (calls_file, osc) = (scratch.join("body.json"), scratch.join("osc6.csv"));
    let (nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on(&server, &url, 30.0, &osc);
    let watcher = chorus::live::Watcher::start(server.addr, "test", None).expect("watcher");
    let start = Instant::now();
    let body = loop {
        let s = watcher.snapshot();
        let id = s.peers.iter().find(|p| p.name == "nao1").map(|p| p.id);
        if let Some(t) = s.telemetry.iter().find(|(i, _)| Some(*i) == id).map(|(_, t)| t.clone()) {
            // Once stiff (its start), every reading is there.
            if t.stiffness.is_some_and(|v| v > 0.5) && t.hottest.is_some() {
                break t;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "no telemetry from nao1: {:?}",
            s.telemetry
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(body.battery, Some(0.64));
    assert_eq!(body.hottest, Some((72.0, "LKneePitch".to_string())));
    assert_eq!(body.stiffness, Some(1.0));
    assert_eq!(body.posture, Posture::Standing);
    assert!(body.link_up);
    let asked = chorus::clock::unix_now();
    let (status, out) = chorus_within(
        &["identify", "nao1", "--server", &addr, "--operator-token", "s3cret"],
        Duration::from_secs(5),
    );
    assert!(status.success() && out.contains("ok: identify"), "{out}");
    std::thread::sleep(Duration::from_millis(1_500));
    let _ = Command::new("kill").args(["-INT", &robot.id().to_string()]).status();
    assert!(robot.wait().expect("robot").success());
    let calls = calls_of(nao, &calls_file);
    let blinks: Vec<&Value> = calls
        .iter()
        .filter(|c| method(c) == "fadeRGB" && c[2].as_str() == Some("FaceLeds"))
        .collect();
    assert!(blinks.len() >= 6, "{} eye fades", blinks.len());
    let first = blinks[0][0].as_f64().expect("time") - asked;
    eprintln!("identify to the first eye fade: {:.0} ms", first * 1e3);
    assert!(first < 2.0, "the eyes blinked {first:.2} s after the request");
    assert!(
        calls.iter().any(|c| method(c) == "resetLeds"),
        "the eyes back to their colour"
    );
}
