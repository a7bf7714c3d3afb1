//! Show control through the protocol (`chorus cue`): armed, every robot
//! holds the dance's first pose; started, every robot begins the dance's
//! first cycle together at the start the server put on a cycle start; a
//! robot that joins late dances at the group's place; ended, back to the
//! first pose. Real `chorus robot` processes recording their joint
//! commands (`--sink trace`), against an embedded server.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use chorus::live::EmbeddedServer;
use chorus::quorum::ServerConfig;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn robot(server: &EmbeddedServer, name: &str, seconds: f64, commands: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["robot", "--name", name, "--server", &server.addr.to_string()])
        .arg("--choreography")
        .arg(root().join("choreographies/demo.ron"))
        .arg("--sink")
        .arg("trace")
        .arg(commands)
        .args(["--duration", &seconds.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chorus robot")
}

fn cue(server: &EmbeddedServer, args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .arg("cue")
        .args(args)
        .args([
            "--server",
            &server.addr.to_string(),
            "--operator-token",
            "tok",
            "--name",
            "console",
        ])
        .output()
        .expect("chorus cue");
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && text.contains("ok: cue"),
        "chorus cue {args:?}: {text}"
    );
}

/// A command trace: for each command time, the angles by joint.
fn commands(path: &Path) -> BTreeMap<u64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).expect("the command trace");
    let mut out: BTreeMap<u64, BTreeMap<String, f64>> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(t), Some(j), Some(a)) = (f.first(), f.get(1), f.get(2)) else {
            continue;
        };
        let (Ok(t), Ok(a)) = (t.parse::<f64>(), a.parse::<f64>()) else {
            continue;
        };
        out.entry((t * 1e6).round() as u64)
            .or_default()
            .insert((*j).to_string(), a);
    }
    out
}

fn differs(a: &BTreeMap<String, f64>, b: &BTreeMap<String, f64>) -> f64 {
    a.iter()
        .filter_map(|(j, v)| b.get(j).map(|w| (v - w).abs()))
        .fold(0.0, f64::max)
}

/// The angles commanded nearest to `t` (µs).
fn at(trace: &BTreeMap<u64, BTreeMap<String, f64>>, t: u64) -> Option<&BTreeMap<String, f64>> {
    let after = trace.range(t..).next();
    let before = trace.range(..t).next_back();
    match (before, after) {
        (Some(b), Some(a)) => Some(if t - b.0 < a.0 - t { b.1 } else { a.1 }),
        (Some(b), None) => Some(b.1),
        (None, Some(a)) => Some(a.1),
        (None, None) => None,
    }
}

#[test]
fn armed_robots_hold_the_first_pose_and_all_start_the_dance_together() {
    let _machine = crate::procs::one_timing_test();
    let server = EmbeddedServer::start(ServerConfig {
        operator_token: Some("tok".into()),
        ..ServerConfig::default()
    })
    .expect("server");
    let scratch = super::scratch::Scratch::new("show");
    let files: Vec<PathBuf> = (1..=3).map(|i| scratch.join(format!("nao{i}.csv"))).collect();
    let mut robots: Vec<Child> = files
        .iter()
        .enumerate()
        .map(|(i, f)| robot(&server, &format!("nao{}", i + 1), 16.0, f))
        .collect();
    // They gather and synchronize; then armed, then a start 2 s on (put
    // by the server on the group's next cycle start: 2 to 4 s on).
    std::thread::sleep(Duration::from_millis(3_000));
    cue(&server, &["arm"]);
    std::thread::sleep(Duration::from_millis(1_000));
    cue(&server, &["start", "--in", "2"]);
    // A robot that comes after the start, while the others dance.
    std::thread::sleep(Duration::from_millis(2_500));
    let late_file = scratch.join("late.csv");
    let mut late = robot(&server, "late", 5.0, &late_file);
    std::thread::sleep(Duration::from_millis(4_500));
    let ended = chorus::clock::unix_now();
    cue(&server, &["end"]);
    for r in robots.iter_mut().chain(std::iter::once(&mut late)) {
        assert!(r.wait().expect("robot").success());
    }
    let traces: Vec<_> = files.iter().map(|f| commands(f)).collect();
    // The first pose: what an armed robot commands (the last command before
    // the dance moves, which every robot held while armed).
    let first = chorus::robot::motion::Choreographer::new(
        &chorus::choreo::load(&root().join("choreographies/demo.ron")).expect("demo"),
    )
    .hold_first_pose(0.0)
    .0;
    let first: BTreeMap<String, f64> = first
        .joints
        .iter()
        .map(|j| j.name().to_string())
        .zip(first.angles.iter().copied())
        .collect();
    // Each robot's first command off the first pose after a stretch of
    // holding it: when its dance began.
    let mut starts = Vec::new();
    for (i, t) in traces.iter().enumerate() {
        let mut held = 0usize;
        let mut start = None;
        for (&time, angles) in t {
            if differs(angles, &first) < 1e-6 {
                held += 1;
            } else if held > 50 {
                start = Some(time);
                break;
            } else {
                held = 0;
            }
        }
        let start = start.unwrap_or_else(|| panic!("nao{} never held the first pose, then danced", i + 1));
        starts.push(start);
    }
    let spread_ms =
        (starts.iter().max().copied().unwrap_or(0) - starts.iter().min().copied().unwrap_or(0)) as f64 / 1e3;
    eprintln!("the dance began at {starts:?} µs (server time), spread {spread_ms:.1} ms");
    // Robots stepping at 100 Hz: their first moves fall in one or two
    // loops of one another.
    assert!(spread_ms <= 25.0, "the robots began {spread_ms} ms apart");
    // After the start, every robot commands the same pose at the same time
    // (they dance together), and so does the late one once it has joined.
    let s = starts[0];
    for dt in [500_000u64, 1_500_000, 2_500_000] {
        let a = at(&traces[0], s + dt).expect("nao1 commands");
        for (i, t) in traces.iter().enumerate().skip(1) {
            let b = at(t, s + dt).expect("commands");
            assert!(
                differs(a, b) < 0.05,
                "nao{} is {} rad off nao1 at +{dt} µs",
                i + 1,
                differs(a, b)
            );
        }
    }
    let late = commands(&late_file);
    let probe = ((ended - 1.0) * 1e6) as u64;
    let off = differs(at(&late, probe).expect("late"), at(&traces[0], probe).expect("nao1"));
    assert!(off < 0.05, "the late robot is {off} rad off the group");
    // Ended: back to the first pose by the end.
    for (i, t) in traces.iter().enumerate() {
        let (_, last) = t.iter().next_back().expect("commands");
        assert!(
            differs(last, &first) < 1e-6,
            "nao{} did not end on the first pose",
            i + 1
        );
    }
}

/// `chorus leader` away from the studio follows the cues itself: armed,
/// its music goes back to the start and stands; it plays from the start;
/// ended, it stands.
#[test]
fn the_music_leader_follows_the_cues() {
    let _machine = crate::procs::beside_others();
    let server = EmbeddedServer::start(ServerConfig {
        operator_token: Some("tok".into()),
        ..ServerConfig::default()
    })
    .expect("server");
    let mut leader = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["leader", "--music"])
        .arg(root().join("tests/data/tone.wav"))
        .args([
            "--silent",
            "--period",
            "0.5",
            "--duration",
            "20",
            "--server",
            &server.addr.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chorus leader");
    let watcher = chorus::live::Watcher::start(server.addr, "test", None).expect("watcher");
    let moving = |w: &chorus::live::Watcher| {
        w.snapshot()
            .peers
            .iter()
            .find(|p| p.role == chorus::protocol::Role::Leader)
            .map(|p| p.state.dx.hypot(p.state.dy) > 1e-9)
    };
    let wait = |want: bool, what: &str| {
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while moving(&watcher) != Some(want) {
            assert!(std::time::Instant::now() < deadline, "the leader never {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
        chorus::clock::unix_now()
    };
    wait(true, "played");
    cue(&server, &["arm"]);
    wait(false, "stood when armed");
    cue(&server, &["start", "--in", "1.5"]);
    let played = wait(true, "played at the start");
    // The music paused at its start: the start is when asked; the leader
    // plays within a few of its loops after it (the server's clock is this
    // machine's).
    let start = match watcher.snapshot().show {
        Some(chorus::protocol::ShowCue::Start { time, .. }) => time,
        other => panic!("no start seen: {other:?}"),
    };
    let late = played - start;
    eprintln!("the leader played {:.0} ms after the start", late * 1e3);
    assert!(late > -0.02, "it played {:.0} ms before the start", -late * 1e3);
    assert!(late < 0.5, "it played {late:.2} s after the start");
    cue(&server, &["end"]);
    wait(false, "stood when ended");
    let _ = leader.kill();
    let _ = leader.wait();
}
