//! Choreographies: the shipped demo, files, validation, and Choregraphe
//! import on every fixture in ../shared/fixtures/choregraphe/, checked
//! against values computed by hand (key values, and midpoints between flat
//! keys, which any correct Bézier gives as the mean).

use std::path::{Path, PathBuf};
use std::process::Command;

use chorus::choreo::{self, choregraphe, Joint, Key, Sampler, Severity, Tangent};

/// The shared fixtures, read where they are: `$CHORUS_FIXTURES`, else
/// `../shared/fixtures/choregraphe` beside the checkout, else the
/// workplace's `/work/shared/fixtures/choregraphe`.
fn fixture(name: &str) -> PathBuf {
    let candidates = [
        std::env::var_os("CHORUS_FIXTURES").map(PathBuf::from),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/choregraphe")),
        Some(PathBuf::from("/work/shared/fixtures/choregraphe")),
    ];
    let dir = candidates
        .into_iter()
        .flatten()
        .find(|d| d.join("README.md").is_file())
        .expect("the Choregraphe fixtures: set CHORUS_FIXTURES to shared/fixtures/choregraphe");
    dir.join(name)
}

fn import(name: &str, timeline: Option<&str>) -> choregraphe::Imported {
    choregraphe::import_file(&fixture(name), timeline).unwrap_or_else(|e| panic!("{e}"))
}

fn value(c: &choreo::Choreography, joint: &str, t: f64) -> f64 {
    let j = Joint::from_name(joint).expect("a NAO joint");
    Sampler::new(c).value(j, t).expect("animated")
}

fn close(got: f64, want: f64, what: &str) {
    assert!((got - want).abs() < 2e-5, "{what}: {got} against {want}");
}

const DEG: f64 = std::f64::consts::PI / 180.0;

#[test]
fn vangelis_xar() {
    let i = import("vangelis_dance.behavior.xar", None);
    let c = &i.choreography;
    assert_eq!(i.timeline.as_deref(), Some("root/Dance_Vangelis"));
    assert_eq!((c.tracks.len(), c.key_count()), (26, 1721));
    close(c.duration_s, 149.24, "duration 3731/25: frame f plays at f/fps");
    // At a key (frame 2094), at the last key, between flat extrema (mean)
    // and on a sloped auto segment (auto tangents with anti-overshoot).
    close(
        value(c, "LElbowRoll", 83.76),
        -43.3282 * DEG,
        "LElbowRoll at frame 2094",
    );
    close(value(c, "HeadYaw", 149.24), 18.9822 * DEG, "HeadYaw last key");
    close(value(c, "HeadYaw", 9.20), 27.63955 * DEG, "HeadYaw between extrema");
    close(value(c, "HeadYaw", 35.04), -21.814775 * DEG, "HeadYaw sloped");
    // Hands are dimensionless (unit 1).
    let hand = c.track("LHand").expect("LHand");
    assert!(hand.keys.iter().all(|k| (0.0..=1.0).contains(&k.v)));
}

#[test]
fn christmas_xar_has_two_timelines() {
    // The default is the timeline with the most keys of its own.
    let default = import("nao_christmas_song.behavior.xar", None);
    assert_eq!(default.timeline.as_deref(), Some("root/Wipe Forehead"));
    let hello = import("nao_christmas_song.behavior.xar", Some("Hello"));
    assert_eq!(hello.timelines, vec!["Hello".to_string(), "Wipe Forehead".to_string()]);
    assert_eq!(
        import("nao_christmas_song.behavior.xar", Some("#0")).choreography,
        hello.choreography
    );
    let c = &hello.choreography;
    assert_eq!((c.tracks.len(), c.key_count()), (14, 75));
    close(c.duration_s, 4.60, "end_frame -1: the last key");
    close(value(c, "HeadYaw", 0.80), -7.73688 * DEG, "first key");
    close(value(c, "RElbowRoll", 2.64), 11.0 * DEG, "extremum");
    close(value(c, "HeadYaw", 4.04), -25.6668 * DEG, "mean between flat keys");
    close(value(c, "HeadYaw", 2.52), -23.90895 * DEG, "sloped");
    // unit -1: a hand stays dimensionless.
    close(value(c, "RHand", 1.40), 0.853478, "RHand, legacy unit");

    let wipe = import("nao_christmas_song.behavior.xar", Some("Wipe Forehead"));
    let c = &wipe.choreography;
    assert_eq!(c.key_count(), 76);
    assert_eq!(
        c.tracks.iter().filter(|t| t.mute).count(),
        11,
        "muted empty leg curves kept"
    );
    close(c.duration_s, 5.08, "muted curves do not count for the end");
    close(value(c, "RShoulderPitch", 3.92), -1.70986 * DEG, "sloped with clamp");
    let missing = choregraphe::import_file(&fixture("nao_christmas_song.behavior.xar"), Some("Nope"));
    assert!(missing
        .expect_err("no such timeline")
        .to_string()
        .contains("Wipe Forehead"));
}

#[test]
fn pepper_xar_reports_the_joints_a_nao_lacks() {
    let i = import("pepper_dance_sample.behavior.xar", None);
    let skipped: Vec<&str> = i.skipped.iter().map(|(j, _)| j.as_str()).collect();
    assert_eq!(skipped, vec!["HipPitch", "HipRoll", "KneePitch"]);
    assert_eq!(i.skipped.iter().map(|(_, n)| n).sum::<usize>(), 1002);
    let c = &i.choreography;
    assert_eq!((c.tracks.len(), c.key_count()), (14, 3394));
    close(c.duration_s, 112.92, "end_frame 2823");
    close(value(c, "HeadPitch", 61.20), -7.5 * DEG, "at a key");
    // An explicit Bézier handle: the cubic x(s) = t solved.
    close(value(c, "HeadPitch", 5.28), 8.230171 * DEG, "explicit tangent");
    close(
        value(c, "RShoulderPitch", 109.40),
        89.595403 * DEG,
        "explicit, last segment",
    );
    close(value(c, "LHand", 0.20), 0.68, "held before the first key");
    // Pepper's hand goes below a NAO's range: the validator says so.
    let errors = choreo::validate(c);
    assert!(errors
        .iter()
        .any(|f| f.severity == Severity::Error && f.track == "RHand"));
}

#[test]
fn crg_and_its_python_export_agree() {
    let crg = import("dancebot_macarena.crg", None);
    let c = &crg.choreography;
    assert_eq!(crg.timeline.as_deref(), Some("root/Macarena"));
    assert_eq!((c.tracks.len(), c.key_count()), (26, 508));
    close(c.duration_s, 17.28, "start_frame 0");
    close(value(c, "LElbowRoll", 8.36), -44.8224 * DEG, "at a key");
    close(value(c, "HeadPitch", 8.00), -8.44002 * DEG, "mean");
    close(value(c, "HeadPitch", 11.04), 4.781134 * DEG, "sloped");
    // The simplified Python export of the same timeline plays the same.
    let py = import("dancebot_i_macarena.py", None);
    let p = &py.choreography;
    assert_eq!(p.key_count(), 508);
    for t in [1.0, 5.5, 8.36, 11.04, 16.0] {
        for j in ["HeadPitch", "LElbowRoll", "RShoulderPitch", "LKneePitch"] {
            close(
                value(p, j, t),
                value(c, j, t),
                &format!("{j} at {t} s, .py against .crg"),
            );
        }
    }
    close(value(p, "HeadPitch", 6.22), 0.108872, "mean");
}

#[test]
fn python_exports_both_forms() {
    let clap = import("dancebot_i_clap.py", None);
    let c = &clap.choreography;
    assert_eq!((c.tracks.len(), c.key_count()), (26, 175));
    close(value(c, "LElbowRoll", 1.24), -1.24617, "at a key");
    close(value(c, "LShoulderRoll", 0.42), -0.278086, "mean");
    close(value(c, "LElbowYaw", 0.70), -1.487005, "sloped auto");
    close(value(c, "HeadPitch", 0.05), 0.150731, "held before the first key");

    let rozpaz = import("socialrobotenv_rozpaz_ruky.bezier.py", None);
    let c = &rozpaz.choreography;
    assert_eq!(c.key_count(), 38);
    assert!(
        matches!(c.tracks[0].keys[0].right, Tangent::Bezier(..)),
        "the bezier form keeps its handles"
    );
    close(value(c, "LElbowRoll", 2.16), -0.654498, "at a key");
    close(value(c, "LElbowRoll", 1.10), -1.007464, "mean");
    close(value(c, "HeadPitch", 1.0), -0.17, "single key");
}

/// Export then import is the identity: the demo dance and every fixture,
/// exported as Choregraphe's Python and imported again, keep every key's
/// time and play the same poses, sampled every 10 ms (only a key at 0 s is
/// written 1 ms later, since ALMotion's times are positive). Before, every
/// key came back one 25 fps frame (40 ms) late.
#[test]
fn export_then_import_is_the_identity() {
    let mut dances = vec![("demo".to_string(), choreo::demo::demo_dance())];
    for (name, timeline) in [
        ("vangelis_dance.behavior.xar", None),
        ("nao_christmas_song.behavior.xar", None),
        ("nao_christmas_song.behavior.xar", Some("Wipe Forehead")),
        ("pepper_dance_sample.behavior.xar", None),
        ("dancebot_macarena.crg", None),
        ("dancebot_i_clap.py", None),
        ("dancebot_i_macarena.py", None),
        ("socialrobotenv_rozpaz_ruky.bezier.py", None),
    ] {
        dances.push((format!("{name} {timeline:?}"), import(name, timeline).choreography));
    }
    for (name, c) in &dances {
        let (text, warnings) = choregraphe::export_python(c);
        let back = choregraphe::import_python(&text, "export", "back")
            .unwrap_or_else(|e| panic!("{name}: our own export does not import: {e}"))
            .choreography;
        let played: Vec<&choreo::Track> = c
            .tracks
            .iter()
            .filter(|t| !t.mute && Joint::from_name(&t.joint).is_some() && !t.keys.is_empty())
            .collect();
        assert_eq!(back.tracks.len(), played.len(), "{name}");
        for (a, b) in played.iter().zip(&back.tracks) {
            assert_eq!(a.joint, b.joint, "{name}");
            let times = |t: &choreo::Track| {
                t.keys
                    .iter()
                    .map(|k| k.t.max(choregraphe::FIRST_TIME_S))
                    .collect::<Vec<_>>()
            };
            assert_eq!(times(a), times(b), "{name} {}: key times", a.joint);
        }
        // Constant segments are written as smooth steps (and said): those
        // tracks are compared at their keys only.
        let stepped: Vec<&str> = warnings
            .iter()
            .filter(|w| w.contains("constant"))
            .map(|w| w.split(' ').next().unwrap_or(""))
            .collect();
        let (sa, sb) = (Sampler::new(c), Sampler::new(&back));
        let mut worst = (0.0f64, String::new());
        for t in played.iter().filter(|t| !stepped.contains(&t.joint.as_str())) {
            let j = Joint::from_name(&t.joint).expect("a NAO joint");
            let end = t.keys.last().map_or(0.0, |k| k.t);
            // A first key moved to 1 ms bends its first segment a little
            // (0.7 mrad in the demo): compared from the second key on.
            let moved = t.keys[0].t < choregraphe::FIRST_TIME_S;
            let mut time = if moved {
                t.keys.get(1).map_or(end, |k| k.t)
            } else {
                t.keys[0].t
            };
            while time <= end {
                let (va, vb) = (sa.value(j, time), sb.value(j, time));
                let d = match (va, vb) {
                    (Some(x), Some(y)) => (x - y).abs(),
                    _ => f64::INFINITY,
                };
                if d > worst.0 {
                    worst = (d, format!("{} at {time:.2} s", t.joint));
                }
                time += 0.01;
            }
        }
        assert!(worst.0 < 1e-9, "{name}: {} rad apart at {}", worst.0, worst.1);
    }
}

#[test]
fn the_demo_dance_is_shipped_valid_and_in_sync_with_its_source() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("choreographies/demo.ron");
    let shipped = choreo::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        shipped,
        choreo::demo::demo_dance(),
        "regenerate: chorus make-demo-dance choreographies/demo.ron"
    );
    assert!(shipped.duration_s >= 32.0);
    assert_eq!(shipped.music.as_ref().and_then(|m| m.bpm), Some(120.0));
    assert_eq!(shipped.period_s(), 2.0, "one bar of 4 beats at 120 BPM per cycle");
    let findings = choreo::validate(&shipped);
    assert!(findings.is_empty(), "{findings:?}");
    // It loops cleanly: the pose at the end is the pose at the start.
    let s = Sampler::new(&shipped);
    let (start, end) = (s.pose(0.0), s.pose(shipped.duration_s));
    for j in s.animated() {
        assert_eq!(start[j.index()], end[j.index()], "{} at the loop", j.name());
    }
    assert!(s.animated().len() >= 20, "head, both arms and the legs");
    // It keeps the robot standing: through the whole dance both soles stay
    // flat (within 2°) and level with each other (within 2 mm).
    for i in 0..=3200 {
        let t = i as f64 * 0.01;
        let mut pose = [0.0; choreo::JOINT_COUNT];
        s.pose_into(t, &mut pose);
        let f = choreo::forward_kinematics(&pose);
        for (side, axes) in f.foot_axes.iter().enumerate() {
            assert!(
                axes[2][2] > 2f64.to_radians().cos(),
                "sole {side} tilted at {t} s: {axes:?}"
            );
        }
        let dz = (f.feet[0][2] - f.feet[1][2]).abs();
        assert!(dz < 0.002, "soles {:.1} mm apart in height at {t} s", dz * 1000.0);
    }
}

#[test]
fn files_round_trip_exactly_and_saves_are_atomic() {
    let mut c = import("pepper_dance_sample.behavior.xar", None).choreography;
    c.tracks[0].mute = true;
    c.music = Some(choreo::Music {
        file: "song.ogg".into(),
        bpm: Some(117.5),
        offset_s: 0.25,
        grid: None,
    });
    let text = choreo::to_ron(&c).expect("ron");
    let back = choreo::parse(&text, "t").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back, c, "every value, tangent and flag survives");
    assert_eq!(choreo::to_ron(&back).expect("ron"), text, "and writes the same text");

    let dir = super::scratch::Scratch::new("choreo");
    let file = dir.join("dance.ron");
    choreo::save(&c, &file).expect("save");
    assert_eq!(choreo::load(&file).expect("load"), c);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .expect("dir")
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
}

#[test]
fn malformed_files_say_where_and_what() {
    let e = choreo::parse(
        "(\n  name: \"x\",\n  duration_s: 4.0,\n  cycles: -2,\n  tracks: [],\n)",
        "bad.ron",
    )
    .expect_err("negative cycles");
    let s = e.to_string();
    assert!(s.starts_with("bad.ron:4:"), "{s}");
    let e = choreo::parse(
        "(name: \"x\", duration_s: 4.0, cycles: 1, tracks: [(joint: \"HeadYaw\", keys: [(t: 0.0)])])",
        "bad.ron",
    )
    .expect_err("a key without a value");
    // It names the missing field, not just any `v`.
    assert!(
        e.to_string().contains("`v`") && e.to_string().starts_with("bad.ron:1:"),
        "{e}"
    );
    let e = choreo::parse("(name: \"x\", duraton_s: 4.0)", "bad.ron").expect_err("typo");
    assert!(e.to_string().contains("duraton_s"), "{e}");
    let e = choregraphe::import_xar("<Timeline fps=\"25\"><ActuatorList>", "bad.xar", None).expect_err("broken XML");
    assert!(e.to_string().starts_with("bad.xar: not valid XML"), "{e}");
    let e = choregraphe::crg_behavior(b"PK\x03\x04", "bad.crg").expect_err("not ar");
    assert!(e.to_string().contains("ar archive"), "{e}");
}

#[test]
fn validation_names_the_track_and_time() {
    let mut c = choreo::demo::demo_dance();
    let yaw = c.tracks.iter_mut().find(|t| t.joint == "HeadYaw").expect("HeadYaw");
    yaw.keys[3].v = 2.5; // beyond ±2.0857
    c.tracks.push(choreo::Track {
        joint: "Tail".into(),
        mute: false,
        keys: vec![Key::auto(0.0, 0.0)],
    });
    let pitch = c.tracks.iter_mut().find(|t| t.joint == "HeadPitch").expect("HeadPitch");
    pitch.keys.swap(4, 5);
    let lsp = c
        .tracks
        .iter_mut()
        .find(|t| t.joint == "LShoulderPitch")
        .expect("LShoulderPitch");
    lsp.keys[10].v = -lsp.keys[10].v - 0.6; // a fast swing
    let lsr = c
        .tracks
        .iter_mut()
        .find(|t| t.joint == "LShoulderRoll")
        .expect("LShoulderRoll");
    lsr.keys.push(Key::auto(40.0, 0.2));
    let f = choreo::validate(&c);
    let has = |sev: Severity, track: &str, text: &str| {
        f.iter().any(|x| {
            x.severity == sev && x.track == track && x.message.contains(text) && (track == "Tail" || x.time_s.is_some())
        })
    };
    assert!(has(Severity::Error, "HeadYaw", "outside the joint's limits"), "{f:#?}");
    assert!(has(Severity::Error, "Tail", "unknown joint"), "{f:#?}");
    assert!(has(Severity::Error, "HeadPitch", "out of order"), "{f:#?}");
    assert!(has(Severity::Error, "LShoulderRoll", "outside the dance"), "{f:#?}");
    assert!(
        has(Severity::Warning, "LShoulderPitch", "above the motor's maximum"),
        "{f:#?}"
    );
    // HeadPitch at its plain limit but where HeadYaw forbids it.
    let mut c = choreo::demo::demo_dance();
    c.tracks.retain(|t| t.joint.starts_with("Head"));
    for t in c.tracks.iter_mut() {
        let v = if t.joint == "HeadYaw" { 1.5 } else { 0.45 };
        t.keys = vec![Key::auto(0.0, v), Key::auto(32.0, v)];
    }
    let f = choreo::validate(&c);
    assert!(
        f.iter()
            .any(|x| x.track == "HeadPitch" && x.message.contains("HeadYaw")),
        "{f:#?}"
    );
}

fn chorus() -> Command {
    Command::new(env!("CARGO_BIN_EXE_chorus"))
}

#[test]
fn check_sample_import_and_export_commands() {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("choreographies/demo.ron");
    let ok = chorus().arg("check").arg(&demo).output().expect("run");
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stdout));
    let dir = super::scratch::Scratch::new("cli");
    let out = dir.join("vangelis.ron");
    let imp = chorus()
        .arg("import")
        .arg(fixture("vangelis_dance.behavior.xar"))
        .arg("-o")
        .arg(&out)
        .output()
        .expect("run");
    assert!(imp.status.success(), "{}", String::from_utf8_lossy(&imp.stderr));
    // Vangelis was made for older arm ranges: check reports errors, exits 1.
    let bad = chorus().arg("check").arg(&out).output().expect("run");
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stdout).contains("error: RShoulderRoll at"));

    let s = chorus()
        .args(["sample"])
        .arg(&demo)
        .args(["--at", "0.5,1"])
        .output()
        .expect("run");
    let v: serde_json::Value = serde_json::from_slice(&s.stdout).expect("JSON");
    let c = choreo::load(&demo).expect("demo");
    let want = Sampler::new(&c).pose(0.5)[Joint::HeadPitch.index()];
    assert_eq!(v[0]["joints"]["HeadPitch"].as_f64(), Some(want));
    assert_eq!(v[1]["t"].as_f64(), Some(1.0));
    let p = chorus()
        .args(["sample"])
        .arg(&demo)
        .args(["--phase", "3:3.141592653589793"])
        .output()
        .expect("run");
    let v: serde_json::Value = serde_json::from_slice(&p.stdout).expect("JSON");
    assert!(
        (v["t"].as_f64().expect("t") - 7.0).abs() < 1e-9,
        "cycle 3, half way: 7 s"
    );

    let py = dir.join("demo.py");
    let e = chorus()
        .arg("export")
        .arg(&demo)
        .arg("--python")
        .arg(&py)
        .output()
        .expect("run");
    assert!(e.status.success());
    assert!(std::fs::read_to_string(&py)
        .expect("py")
        .contains("names.append(\"HeadYaw\")"));
}

/// Input decides how deep the Python importer's lists nest: 200 000 `[`
/// on one line is an error that names the line, not a stack overflow.
#[test]
fn a_python_export_nested_without_end_is_refused_with_its_line() {
    let text = format!(
        "names = list()\ntimes = list()\nkeys = list()\n\nnames.append(\"HeadYaw\")\ntimes.append([0.5])\nkeys.append({}0{})\n",
        "[".repeat(200_000),
        "]".repeat(200_000)
    );
    let e = match choregraphe::import_python(&text, "deep.py", "deep") {
        Ok(_) => panic!("an export nested 200 000 deep imported"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.starts_with("deep.py:7:") && e.contains("nested deeper than 16"),
        "{e}"
    );
}

/// A reader that closes the pipe early (`chorus check … | head`) ends the
/// command quietly, as SIGPIPE ends a Unix tool, not with a panic; an OS
/// error is said once.
#[test]
fn a_closed_pipe_and_an_os_error_are_said_plainly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["check", concat!(env!("CARGO_MANIFEST_DIR"), "/choreographies/demo.ron")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("chorus check");
    // Closed before the command has read the dance, let alone printed.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    let out = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["check", "/nonexistent/dance.ron"])
        .output()
        .expect("chorus check");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(stderr.matches("No such file or directory").count(), 1, "{stderr}");
    assert!(stderr.contains("/nonexistent/dance.ron"), "{stderr}");
}

/// The robot agent dances only what validates: a key that is not a number
/// (which the motion layer would otherwise send as mid-range) or past a
/// joint's limits stops it before it connects or moves, naming the errors.
#[test]
fn the_agent_refuses_a_dance_that_does_not_validate() {
    let dir = super::scratch::Scratch::new("broken-dance");
    let path = dir.join("broken.ron");
    std::fs::write(
        &path,
        r#"(format: 1, name: "broken", robot: "NAO H25", duration_s: 4.0, cycles: 2,
           tracks: [(joint: "HeadYaw", keys: [(t: 0.0, v: 0.0), (t: 1.0, v: NaN)])])"#,
    )
    .expect("write");
    let trace = dir.join("commands.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["robot", "--server", "127.0.0.1:9", "--duration", "1", "--choreography"])
        .arg(&path)
        .arg("--sink")
        .arg("trace")
        .arg(&trace)
        .output()
        .expect("chorus robot");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "it danced: {stderr}");
    assert!(stderr.contains("the robot does not dance it"), "{stderr}");
    assert!(stderr.contains("HeadYaw"), "{stderr}");
    assert!(!trace.exists(), "a command was written");
    // The library refuses it too: no Dancer is made of it, whoever calls.
    let dance = chorus::choreo::load(&path).expect("it parses");
    let sink = chorus::robot::sink::TraceSink::create(&dir.join("library.csv")).expect("sink");
    let e = chorus::robot::Dancer::new(&dance, Box::new(sink))
        .err()
        .expect("a broken dance made a Dancer");
    assert!(e.to_string().contains("HeadYaw"), "{e}");
}

/// A value that is not a finite number (XAR `value="nan"`, Python `1e999`,
/// which Python reads as infinity) is refused with its line, never written
/// into the dance.
#[test]
fn non_finite_values_are_refused_on_import_with_their_line() {
    let xar = r#"<Timeline fps="25"><ActuatorList>
<ActuatorCurve actuator="HeadYaw" unit="0">
<Key frame="1" value="0"/>
<Key frame="25" value="nan"/>
</ActuatorCurve></ActuatorList></Timeline>"#;
    let e = match choregraphe::import_xar(xar, "nan.xar", None) {
        Ok(_) => panic!("value=\"nan\" imported"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("nan.xar") && e.contains("line 4") && e.contains("not a finite number"),
        "{e}"
    );
    let py = "names = list()\ntimes = list()\nkeys = list()\n\nnames.append(\"HeadYaw\")\ntimes.append([0.5, 1e999])\nkeys.append([[0, [3, -0.1, 0], [3, 0.1, 0]], [0.2, [3, -0.1, 0], [3, 0.1, 0]]])\n";
    let e = match choregraphe::import_python(py, "inf.py", "inf") {
        Ok(_) => panic!("1e999 imported"),
        Err(e) => e.to_string(),
    };
    assert!(e.starts_with("inf.py:6:20:") && e.contains("1e999"), "{e}");
}

/// Keys exactly at Choregraphe's own limits (kept in tenths of a degree:
/// LElbowRoll −88.5°, RWristYaw 104.5°) validate; a tenth of a degree past
/// is an error that prints enough digits to show the difference.
#[test]
fn keys_at_choregraphe_s_limits_validate() {
    let dance = |joint: &str, deg: f64| choreo::Choreography {
        format: 1,
        name: "limits".into(),
        robot: choreo::NAO_H25.into(),
        duration_s: 2.0,
        cycles: 1,
        music: None,
        tracks: vec![choreo::Track {
            joint: joint.into(),
            mute: false,
            keys: vec![Key::auto(0.0, deg.to_radians()), Key::auto(1.0, deg.to_radians())],
        }],
    };
    for (joint, deg) in [("LElbowRoll", -88.5), ("RWristYaw", 104.5), ("RWristYaw", -104.5)] {
        let f = choreo::validate(&dance(joint, deg));
        assert!(
            f.iter().all(|x| x.severity != Severity::Error),
            "{joint} at {deg}°: {f:#?}"
        );
    }
    let f = choreo::validate(&dance("LElbowRoll", -88.6));
    let e = f
        .iter()
        .find(|x| x.severity == Severity::Error && x.message.contains("outside the joint's limits"))
        .expect("-88.6° is past the limit");
    assert!(
        e.message.contains("-1.546362") && e.message.contains("-1.544600"),
        "{}",
        e.message
    );
}

/// Nested timelines, as public Choregraphe projects have them: a root
/// timeline at 10 fps with an empty actuator list holds boxes with
/// timelines of their own; one of them (at 25 fps) holds a child ("End
/// pose", at 10 fps); two boxes are both named "Timeline". Each timeline is
/// a dance of its own with its own curves, timed with its own fps; the
/// container is never the default; names that repeat are told apart by
/// path or index.
#[test]
fn nested_timelines_are_dances_of_their_own() {
    let curve = |joint: &str, frames: &[(u32, f64)]| {
        let keys: String = frames
            .iter()
            .map(|(f, v)| format!(r#"<Key frame="{f}" value="{v}"/>"#))
            .collect();
        format!(r#"<ActuatorCurve actuator="{joint}" unit="0">{keys}</ActuatorCurve>"#)
    };
    let boxed = |name: &str, fps: u32, curves: &str, inner: &str| {
        format!(
            r#"<Box name="{name}"><Timeline fps="{fps}" start_frame="1" end_frame="-1"><ActuatorList>{curves}</ActuatorList><BehaviorLayer><BehaviorKeyframe><Diagram>{inner}</Diagram></BehaviorKeyframe></BehaviorLayer></Timeline></Box>"#
        )
    };
    let end_pose = boxed("End pose", 10, &curve("HeadYaw", &[(1, 0.0), (20, 10.0)]), "");
    let kisses = boxed(
        "Pos: Blow Kisses",
        25,
        &(curve("HeadPitch", &[(1, 0.0), (25, 5.0), (50, 0.0)]) + &curve("LElbowRoll", &[(1, -30.0), (50, -60.0)])),
        &end_pose,
    );
    let first = boxed("Timeline", 25, &curve("HeadYaw", &[(1, 0.0), (10, 20.0)]), "");
    let second = boxed("Timeline", 25, &curve("HeadYaw", &[(1, 0.0), (30, -20.0)]), "");
    let xar = format!(
        r#"<?xml version="1.0"?><ChoregrapheProject>{}</ChoregrapheProject>"#,
        boxed("root", 10, "", &(kisses + &first + &second))
    );
    let list = choregraphe::list_xar(&xar, "nested.xar").expect("lists");
    let paths: Vec<(&str, usize, usize)> = list.iter().map(|t| (t.path.as_str(), t.curves, t.keys)).collect();
    assert_eq!(
        paths,
        [
            ("root", 0, 0),
            ("root/Pos: Blow Kisses", 2, 5),
            ("root/Pos: Blow Kisses/End pose", 1, 2),
            ("root/Timeline", 1, 2),
            ("root/Timeline", 1, 2),
        ]
    );
    // Each with its own fps and duration (its last key at frame/fps), and
    // its depth.
    let timing: Vec<(f64, f64, usize)> = list.iter().map(|t| (t.fps, t.duration_s, t.depth)).collect();
    let expected = [
        (10.0, 0.0, 0),
        (25.0, 2.0, 1),
        (10.0, 2.0, 2),
        (25.0, 0.4, 1),
        (25.0, 1.2, 1),
    ];
    assert_eq!(timing.len(), expected.len());
    for (got, want) in timing.iter().zip(&expected) {
        assert!(
            got.0 == want.0 && (got.1 - want.1).abs() < 1e-9 && got.2 == want.2,
            "{timing:?}"
        );
    }
    // The default: the most keys of its own, never the empty container,
    // and only its own curves (End pose's HeadYaw stays out).
    let d = choregraphe::import_xar(&xar, "nested.xar", None).expect("imports");
    assert_eq!(d.timeline.as_deref(), Some("root/Pos: Blow Kisses"));
    let joints: Vec<&str> = d.choreography.tracks.iter().map(|t| t.joint.as_str()).collect();
    assert_eq!(joints, ["HeadPitch", "LElbowRoll"]);
    assert!((d.choreography.duration_s - 2.0).abs() < 1e-9, "50 frames at 25 fps");
    // The child, named, is timed with its own 10 fps: frame 20 at 2.0 s.
    let e = choregraphe::import_xar(&xar, "nested.xar", Some("End pose")).expect("imports");
    let keys = &e.choreography.tracks[0].keys;
    assert_eq!(e.choreography.tracks.len(), 1);
    assert!(
        (keys[1].t - 2.0).abs() < 1e-9,
        "frame 20 at 10 fps, got {} s",
        keys[1].t
    );
    // Two boxes named "Timeline": the name is refused with the choices;
    // the index picks one.
    let e = choregraphe::import_xar(&xar, "nested.xar", Some("Timeline")).expect_err("ambiguous");
    assert!(
        e.to_string().contains("#3 root/Timeline") && e.to_string().contains("#4"),
        "{e}"
    );
    let fourth = choregraphe::import_xar(&xar, "nested.xar", Some("#4")).expect("by index");
    assert!((fourth.choreography.duration_s - 30.0 / 25.0).abs() < 1e-9);
    // A path with a slash picks by path.
    let by_path = choregraphe::import_xar(&xar, "nested.xar", Some("root/Pos: Blow Kisses/End pose")).expect("by path");
    assert_eq!(
        by_path.choreography,
        choregraphe::import_xar(&xar, "nested.xar", Some("End pose"))
            .expect("by name")
            .choreography
    );
}

/// The Python importer takes the subset of Python Choregraphe writes and
/// refuses, with file:line:column, what Python would refuse (and anything
/// that is no part of an export), where it used to import such files
/// silently.
#[test]
fn the_python_importer_refuses_what_python_would() {
    let export = |times: &str, extra: &str| {
        format!(
            "# Choregraphe simplified export in Python.\nnames = list()\ntimes = list()\nkeys = list()\n\nnames.append(\"HeadYaw\")\ntimes.append({times})\nkeys.append([0.1, 0.2])\n{extra}"
        )
    };
    // Sound: imports (a trailing comma is Python too).
    for good in [
        export("[1, 1.96]", ""),
        export("[1, 1.96,]", ""),
        export("[1.0, 2e0]", "\n# the end\n"),
    ] {
        choregraphe::import_python(&good, "good.py", "good").unwrap_or_else(|e| panic!("{good}: {e}"));
    }
    for (text, at, what) in [
        (export("[1,, 1.96]", ""), "bad.py:7:17:", "comma"),
        (export("[1 1.96]", ""), "bad.py:7:17:", "expected `,` or `]`"),
        (export("[1, 1.96", ""), "bad.py:7:", "not closed"),
        (export("[01, 1.96]", ""), "bad.py:7:15:", "start with 0"),
        (export("[1, 1.96] + x", ""), "bad.py:7:", "unexpected text"),
        (
            export("[1, 1.96]", "names.append(\"LHand)\n"),
            "bad.py:9:",
            "not closed",
        ),
        (
            export("[1, 1.96]", "import os\n"),
            "bad.py:9:1:",
            "not part of a Choregraphe export",
        ),
        (
            export("[1, 1.96]", "  keys.append([1])\n"),
            "bad.py:9:3:",
            "unexpected indent",
        ),
    ] {
        let e = match choregraphe::import_python(&text, "bad.py", "bad") {
            Ok(_) => panic!("imported:\n{text}"),
            Err(e) => e.to_string(),
        };
        assert!(e.starts_with(at) && e.contains(what), "{e}\nfor\n{text}");
    }
}

/// XML nested 100 000 deep: the XAR importer answers (an error: no
/// timeline) and does not overflow its stack, so no depth limit of ours is
/// needed there.
#[test]
fn a_xar_nested_deep_does_not_overflow() {
    let xml = format!("<a>{}{}</a>", "<b>".repeat(100_000), "</b>".repeat(100_000));
    let r = choregraphe::import_xar(&xml, "deep.xar", None);
    assert!(r.is_err(), "a file without a timeline imported");
    assert!(choregraphe::list_xar(&xml, "deep.xar").is_ok_and(|l| l.is_empty()));
}

/// A dance faster than a motor (HeadYaw across its range in 0.1 s, about
/// 40 rad/s against the motor's 8.27) is danced, with a warning, but every
/// command the robot is sent stays within the motor's speed.
#[test]
fn the_agent_holds_each_command_to_the_motor_s_speed() {
    let dir = super::scratch::Scratch::new("fast-dance");
    let path = dir.join("fast.ron");
    std::fs::write(
        &path,
        r#"(format: 1, name: "fast", robot: "NAO H25", duration_s: 2.0, cycles: 1,
           tracks: [(joint: "HeadYaw", keys: [(t: 0.0, v: -2.0), (t: 0.9, v: -2.0), (t: 1.0, v: 2.0), (t: 1.9, v: 2.0), (t: 2.0, v: -2.0)])])"#,
    )
    .expect("write");
    let trace = dir.join("commands.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args([
            "robot",
            "--server",
            "127.0.0.1:9",
            "--no-join",
            "--duration",
            "4",
            "--choreography",
        ])
        .arg(&path)
        .arg("--sink")
        .arg("trace")
        .arg(&trace)
        .output()
        .expect("chorus robot");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("faster than the joint's motor"), "{stderr}");
    let text = std::fs::read_to_string(&trace).expect("the commands");
    let rows: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .filter(|l| l.contains("HeadYaw"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().expect("time"), f[2].parse().expect("angle"))
        })
        .collect();
    assert!(rows.len() > 200, "{} commands", rows.len());
    let max_speed = Joint::HeadYaw.spec().max_speed;
    // Each step within the motor's speed, up to the trace's own rounding
    // (times to the µs, angles to the µrad, each side of a step). A loop
    // that overran sends its next command after a short gap, where the
    // rounding of the times alone is most of a percent of the step (a
    // 0.4 % excess was seen under the whole suite's load).
    let over = rows
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).abs() - (max_speed * ((w[1].0 - w[0].0).abs() + 2e-6) + 2e-6))
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(over <= 0.0, "a step {over} rad past the motor's {max_speed} rad/s");
    // And the fast part is danced at the motor's speed, not slower.
    let fastest = rows
        .windows(2)
        .filter(|w| w[1].0 - w[0].0 > 5e-3)
        .map(|w| (w[1].1 - w[0].1).abs() / (w[1].0 - w[0].0))
        .fold(0.0, f64::max);
    assert!(fastest > 0.9 * max_speed, "{fastest} rad/s against {max_speed}");
    // And it did cross the range: the limit slows the move, it does not stop it.
    let (lo, hi) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| (a.min(r.1), b.max(r.1)));
    assert!(lo < -1.9 && hi > 1.9, "{lo}..{hi}");
}
