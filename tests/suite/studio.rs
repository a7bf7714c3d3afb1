//! The studio on the real app, rendered offscreen by egui_kittest with
//! wgpu (software renderer here), and `chorus render`.

use std::time::{Duration, Instant};

use chorus::choreo;
use chorus::live::Snapshot;
use chorus::music::playback::PlaybackOptions;
use chorus::protocol::{Drives, MeanMsg, PeerMsg, Role, StateMsg};
use chorus::studio::{Music, Studio, StudioConfig, DEMO_DANCE};
use egui_kittest::kittest::Queryable as _;
use egui_kittest::{Harness, SnapshotOptions};

use super::scratch::Scratch;

/// The one place snapshot tolerances are set: software renderers differ in
/// the last bit of antialiasing, never in what is drawn.
fn snapshot_options() -> SnapshotOptions {
    SnapshotOptions::new().threshold(2.0).max_failed_pixels(400)
}

const T0: f64 = 1_765_670_400.0;

fn dance() -> choreo::Choreography {
    choreo::parse(DEMO_DANCE, "demo").expect("demo dance")
}

fn peer(id: u64, name: &str, role: Role, drives: Drives, phase: f64, age_s: f64) -> PeerMsg {
    let omega = std::f64::consts::PI; // T = 2 s
    PeerMsg {
        id,
        name: name.into(),
        role,
        drives,
        age_s,
        state: StateMsg {
            time: T0,
            x: phase.cos(),
            dx: -omega * phase.sin(),
            y: phase.sin(),
            dy: omega * phase.cos(),
        },
        clock: None,
    }
}

/// Eight robots at fixed phases (one real, one stale) and the leader.
fn fixed_snapshot() -> Snapshot {
    let mut peers = vec![peer(1, "music", Role::Leader, Drives::None, 1.0, 0.01)];
    for i in 0..8u64 {
        let phase = 1.0 - 0.05 * i as f64;
        let drives = if i == 2 { Drives::Nao } else { Drives::Sim };
        let age = if i == 7 { 3.0 } else { 0.01 };
        peers.push(peer(i + 2, &format!("r{}", i + 1), Role::Robot, drives, phase, age));
    }
    // The NAO's clock is 1.5 s behind the server's; it measured so.
    peers[3].clock = Some(chorus::protocol::ClockReport {
        offset_s: 1.5023,
        uncertainty_s: 0.00021,
        round_trip_s: 0.0004,
        drift_ppm: 12.0,
    });
    Snapshot {
        peers,
        mean: Some(MeanMsg {
            time: T0 + 0.03,
            mx: 0.5,
            dmx: 0.0,
            my: 0.8,
            dmy: 0.0,
            n: 9,
            kappa: 1.5,
        }),
        received_at: T0,
        interval_s: Some(0.02),
        connected: true,
        ..Snapshot::default()
    }
}

fn silent() -> PlaybackOptions {
    PlaybackOptions {
        silent: true,
        ..PlaybackOptions::default()
    }
}

/// A live studio with its embedded server, no robots, no leader, no music,
/// no sound device: each test adds what it needs.
fn live_config() -> StudioConfig {
    StudioConfig {
        server: None,
        listen: None,
        robots: 0,
        kappa: 1.0,
        token: "t".into(),
        dance: dance(),
        dance_path: None,
        leader: false,
        music: None,
        audio: silent(),
        show_key: None,
        leader_key: None,
    }
}

/// The demo music, paused at 5 s: the transport panel reads the same every run.
fn paused_music() -> Music {
    let pcm = chorus::studio::demo_music().expect("demo music");
    let music = Music::open(pcm, "demo music".into(), dance().music.as_ref(), &silent());
    music.transport().seek(5.0);
    music
}

fn fixed_studio(rs: &egui_wgpu::RenderState) -> Studio {
    Studio::fixed(fixed_snapshot(), dance(), Box::new(|| T0))
        .with_music(paused_music())
        .with_gpu(Some(rs))
}

/// The studio on a harness of `size`, drawn by wgpu as its window draws it:
/// `make` gets the render state to set the 3D view up on, as the window
/// gives it to the app at start. (egui_kittest's eframe harness would do
/// the same but needs eframe's AccessKit, whose D-Bus stack the studio's
/// build leaves out: the tests would build a second eframe.)
fn studio_harness(size: [f32; 2], make: impl FnOnce(&egui_wgpu::RenderState) -> Studio) -> Harness<'static, Studio> {
    let rs = egui_kittest::wgpu::create_render_state(
        egui_kittest::wgpu::default_wgpu_setup(),
        egui_wgpu::RendererOptions::PREDICTABLE,
    );
    let studio = make(&rs);
    Harness::builder()
        .with_size(size)
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, s: &mut Studio| s.show(ui), studio)
}

#[test]
fn main_window_snapshot() {
    let mut h = studio_harness([1280.0, 720.0], fixed_studio);
    h.run();
    // The phase list shows every participant, the leader as the reference.
    h.get_by_label("r3");
    h.get_by_label("NAO");
    h.get_by_label("music");
    // Errors against the leader: r2 is 0.05 rad (15.9 ms) behind.
    h.get_by_label("-15.9 ms");
    // The show's state from those figures: apart by 95 ms, just seen.
    h.get_by_label("CONVERGING");
    h.get_by_label("furthest from the music 95.5 ms");
    // The NAO's clock against the server's, as it reported it.
    h.get_by_label("+1502.3 ms");
    h.get_by_label("N = 9 in the quorum");
    // The transport: paused at 5 s, cycle 2 of T = 2 s, the beats from the
    // dance's 120 BPM, and no sound device here.
    h.get_by_label("Play");
    h.get_by_label("  5.00 / 32.00 s   cycle 2   φ 0.50 turn");
    h.get_by_label("beats: 120.0 BPM from the dance");
    h.get_by_label("no audio device");
    assert_eq!(
        h.get_all_by_label("20 ms").count(),
        8,
        "measured latency of every fresh participant"
    );
    h.snapshot_options("studio_main", &snapshot_options());
}

/// A connection whose states the server refuses is named in the operator
/// panel with its count, as the server relays it.
#[test]
fn refused_states_are_shown_to_the_operator() {
    let mut snap = fixed_snapshot();
    snap.refused.push(chorus::protocol::RefusedMsg {
        id: 12,
        name: "liar".into(),
        count: 340,
    });
    let mut h = studio_harness([1280.0, 720.0], |rs| {
        Studio::fixed(snap, dance(), Box::new(|| T0))
            .with_music(paused_music())
            .with_gpu(Some(rs))
    });
    h.run();
    h.get_by_label("States refused by the server:");
    h.get_by_label("  liar (#12): 340 refused");
}

#[test]
fn phase_panel_snapshot_with_eight_robots() {
    let snap = fixed_snapshot();
    let omega = std::f64::consts::PI;
    let sightings: Vec<chorus::studio::phase::Sighting> = snap
        .peers
        .iter()
        .map(|p| chorus::studio::phase::Sighting {
            peer: p.clone(),
            received_at: T0,
            broadcast_time: snap.mean.map(|m| m.time),
        })
        .collect();
    let (list, reference, mean) = chorus::studio::phase::participants(&sightings, T0, T0, omega);
    // Latency: broadcast at T0 + 30 ms, states of T0 received 10 ms before it.
    let r1 = list.iter().find(|p| p.name == "r1").expect("r1");
    assert!(
        (r1.latency_s.expect("known") - 0.020).abs() < 1e-6,
        "{:?}",
        r1.latency_s
    );
    assert_eq!(reference, Some(1.0), "the leader is the reference");
    // r2 is 0.05 rad behind the leader: 15.9 ms at T = 2 s.
    let r2 = list.iter().find(|p| p.name == "r2").expect("r2");
    assert!((r2.error_ms + 0.05 / omega * 1000.0).abs() < 1e-6, "{}", r2.error_ms);
    assert!(list.iter().find(|p| p.name == "r8").expect("r8").stale);
    let mut h = Harness::builder().with_size([360.0, 560.0]).wgpu().build_ui(move |ui| {
        chorus::studio::phase::circle(ui, &list, mean, 220.0);
        chorus::studio::phase::table(ui, &list);
    });
    h.run();
    h.snapshot_options("phase_panel", &snapshot_options());
}

#[test]
fn moving_the_kappa_slider_reaches_the_server() {
    let config = StudioConfig {
        robots: 2,
        token: "test-token".into(),
        ..live_config()
    };
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    h.run_steps(2);
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "κ coupling")
        .set_value_accesskit(2.5);
    h.run_steps(2);
    // The server's own broadcast now carries κ = 2.5 (bounded wait).
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        h.run_steps(1);
        let k = h.state().snapshot().mean.map(|m| m.kappa);
        if k == Some(2.5) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the server never broadcast κ = 2.5 (last {k:?})"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // The frame after the watcher saw it shows it (the loop read the
    // snapshot after its frame was drawn), and the reply comes on its own.
    step_until(&mut h, Duration::from_secs(5), "the reply", |s| {
        logged(s, "κ = 2.50 sent")
    });
    h.run_steps(1);
    h.get_by_label("server κ = 2.5");
    h.get_by_label("κ = 2.50 sent");
    // The log says who set it, as the server tells it; another console
    // (a terminal) too.
    step_until(&mut h, Duration::from_secs(5), "the studio's κ in the log", |s| {
        logged(s, "studio-operator set κ = 2.5")
    });
    let addr = h.state().server().expect("server").to_string();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args([
            "kappa",
            "3",
            "--server",
            &addr,
            "--operator-token",
            "test-token",
            "--name",
            "console",
        ])
        .output()
        .expect("chorus kappa");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    step_until(&mut h, Duration::from_secs(5), "the terminal's κ in the log", |s| {
        logged(s, "console set κ = 3")
    });
}

#[test]
fn viewport_snapshot() {
    // The 3D view through the real app's paint callback, in a window just
    // wide enough that the side panels leave it the middle third.
    let mut h = studio_harness([1000.0, 480.0], fixed_studio);
    h.run();
    let img = h.render().expect("render");
    // The central viewport is not blank: the figures are drawn in it.
    let (w, hgt) = img.dimensions();
    let mut bright = 0;
    for y in hgt / 4..hgt * 3 / 4 {
        for x in w / 3..w * 2 / 3 {
            let p = img.get_pixel(x, y);
            if p[0] > 150 && p[1] > 150 && p[2] > 150 {
                bright += 1;
            }
        }
    }
    assert!(bright > 50, "white robot parts in the viewport: {bright} pixels");
    h.snapshot_options("studio_viewport", &snapshot_options());
}

/// A real `chorus robot` started against the studio's server appears in
/// the phase list within a second, and greys out (stale) when it stops.
#[test]
fn a_real_robot_appears_and_greys_out_when_it_stops() {
    let mut studio = Studio::live(live_config(), Box::new(chorus::clock::unix_now)).expect("live studio");
    let addr = studio.server().expect("embedded server");
    let scratch = Scratch::new("studio-robot");
    let mut robot = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["robot", "--name", "nao-test", "--trace"])
        .arg(scratch.join("trace.csv"))
        .args(["--server", &addr.to_string(), "--no-join"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start chorus robot");
    let started = Instant::now();
    let seen = loop {
        let (list, ..) = studio.participants(chorus::clock::unix_now());
        if let Some(p) = list.into_iter().find(|p| p.name == "nao-test") {
            break p;
        }
        assert!(started.elapsed() < Duration::from_secs(3), "the robot never appeared");
        std::thread::sleep(Duration::from_millis(20));
    };
    let appeared = started.elapsed();
    assert!(!seen.stale);
    assert_eq!(seen.drives, Drives::Trace, "marked as a real (recording) robot");
    assert!(
        appeared < Duration::from_secs(1),
        "appeared after {appeared:?} (includes process start)"
    );
    let _ = robot.kill();
    let _ = robot.wait();
    let stopped = Instant::now();
    loop {
        let (list, ..) = studio.participants(chorus::clock::unix_now());
        let p = list
            .iter()
            .find(|p| p.name == "nao-test")
            .expect("still listed while it greys");
        if p.stale {
            break;
        }
        assert!(stopped.elapsed() < Duration::from_secs(3), "never greyed out");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `chorus render` writes a PNG that is not blank, with the robots where
/// the camera puts them and background between them.
#[test]
fn render_command_draws_the_formation() {
    use chorus::render::{formation_position, OrbitCamera};
    let dir = Scratch::new("render");
    let out = dir.join("frame.png");
    let (w, h) = (480u32, 270u32);
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["render", "--robots", "2", "--time", "0", "--size", "480x270", "-o"])
        .arg(&out)
        .output()
        .expect("run chorus render");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).expect("png")));
    let mut reader = decoder.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("png frame");
    assert_eq!((info.width, info.height), (w, h));
    let px = |x: f32, y: f32| {
        let (x, y) = (
            x.round().clamp(0.0, w as f32 - 1.0) as usize,
            y.round().clamp(0.0, h as f32 - 1.0) as usize,
        );
        let i = (y * w as usize + x) * 4;
        [buf[i], buf[i + 1], buf[i + 2]]
    };
    let cam = OrbitCamera::framing(2);
    let project = |p: glam::Vec3| {
        let c = cam.view_proj(w as f32 / h as f32) * p.extend(1.0);
        let n = c.truncate() / c.w;
        ((n.x + 1.0) / 2.0 * w as f32, (1.0 - n.y) / 2.0 * h as f32)
    };
    for i in 0..2 {
        // The head (white) of each robot, about 0.5 m up.
        let (x, y) = project(formation_position(i, 2) + glam::Vec3::new(0.0, 0.0, 0.52));
        let c = px(x, y);
        assert!(
            c.iter().all(|v| *v > 140),
            "robot {i}'s head at ({x:.0}, {y:.0}) is {c:?}"
        );
    }
    // Above the heads, halfway between the robots: background.
    let mid = (formation_position(0, 2) + formation_position(1, 2)) / 2.0 + glam::Vec3::new(0.0, 0.0, 0.75);
    let (x, y) = project(mid);
    let c = px(x, y);
    assert!(c.iter().all(|v| *v < 90), "background at ({x:.0}, {y:.0}) is {c:?}");
}

/// `chorus render --phase-circle` draws the phase panel: the circle and a
/// dot of each robot's colour at the dance's phase.
#[test]
fn render_phase_circle_draws_the_panel() {
    let dir = Scratch::new("phase");
    let out = dir.join("phase.png");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args([
            "render",
            "--phase-circle",
            "--robots",
            "1",
            "--time",
            "0.5",
            "--size",
            "400x500",
            "-o",
        ])
        .arg(&out)
        .output()
        .expect("run chorus render");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("participants: 1"));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).expect("png")));
    let mut reader = decoder.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    reader.next_frame(&mut buf).expect("png frame");
    // At t = 0.5 s of a 2 s cycle the robot is at φ = π/2: the top of the
    // circle. Its colour (the first place's) is drawn there and nowhere at
    // the bottom.
    let want = chorus::render::robot_color(0, false).map(|c| (c * 255.0) as i32);
    let its_colour = |px: &[u8]| (0..3).all(|k| (i32::from(px[k]) - want[k]).abs() < 30);
    let rows = |from: usize, to: usize| {
        (from..to)
            .flat_map(|y| (0..400usize).map(move |x| (y * 400 + x) * 4))
            .filter(|&i| its_colour(&buf[i..i + 4]))
            .count()
    };
    let (top, bottom) = (rows(20, 120), rows(200, 295));
    assert!(
        top > 10 && bottom == 0,
        "pixels of the robot's colour: {top} at the top, {bottom} at the bottom"
    );
}

/// The live studio plays the music as the leader: the leader joins the
/// quorum, the transport's Pause button stops the music, and seeking moves
/// the leader's phase. The show has a key and no leader key is given: the
/// studio makes its own for its embedded server and its leader.
#[test]
fn the_transport_drives_the_music_leader() {
    let config = StudioConfig {
        leader: true,
        music: Some((chorus::studio::demo_music().expect("demo music"), "demo".into())),
        show_key: chorus::protocol::auth::ShowKey::new(b"the studio test's show key"),
        ..live_config()
    };
    let mut studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let transport = studio.music().expect("music").transport().clone();
    assert!(transport.is_playing(), "the studio opens playing");
    // The leader appears in the server's stream.
    let start = Instant::now();
    let leader_phase = |s: &Studio| {
        let snap = s.snapshot();
        let t = snap.mean?.time;
        snap.peers
            .iter()
            .find(|p| p.role == Role::Leader)
            .map(|p| p.phase_at(t))
    };
    while leader_phase(&studio).is_none() && start.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(leader_phase(&studio).is_some(), "no leader in the quorum");

    let mut h = studio_harness([1280.0, 720.0], |_| studio);
    h.run_steps(2);
    h.get_by_label("no audio device");
    h.get_by_label("Pause").click();
    h.run_steps(2);
    assert!(!transport.is_playing(), "Pause did not pause");
    h.get_by_label("Play");
    // Paused and sought to 0.5 s: the leader stands at a quarter turn.
    transport.seek(0.5);
    let start = Instant::now();
    let quarter = |s: &Studio| leader_phase(s).is_some_and(|p| (p - std::f64::consts::FRAC_PI_2).abs() < 0.01);
    while !quarter(h.state()) && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(quarter(h.state()), "leader at {:?}, not π/2", leader_phase(h.state()));
}

/// The studio in Author mode on `doc` (with `music`, if any), 1280×900.
fn author_harness(doc: chorus::choreo::edit::Document, music: Option<Music>) -> Harness<'static, Studio> {
    studio_harness([1280.0, 900.0], move |rs| {
        let mut s = Studio::fixed(fixed_snapshot(), dance(), Box::new(|| T0));
        if let Some(m) = music {
            s = s.with_music(m);
        }
        let mut s = s.with_document(doc).with_gpu(Some(rs));
        s.mode = chorus::studio::Mode::Author;
        s
    })
}

/// Authoring on the real app: store a pose, drag a key, undo, redo, save,
/// and read the file back.
#[test]
fn author_stores_moves_undoes_redoes_and_saves() {
    use chorus::choreo::edit::Document;
    use chorus::studio::timeline::{HEADER_H, NAME_W, ROW_H, TRACKS_TOP};
    let dir = Scratch::new("author-edit");
    let path = dir.join("dance.ron");
    Document::empty("new dance", 8.0, 4).save_as(&path).expect("save");
    let doc = Document::open(&path).expect("open");
    let mut h = author_harness(doc, None);
    h.run();
    h.get_by_label("Store all").click();
    h.run();
    h.get_by_label("26 keys stored at 0.00 s");
    h.get_by_label("dance.ron •");
    assert_eq!(h.state_mut().author().doc.dance().tracks.len(), 26);

    // Drag HeadYaw's key (the first row under the Head header) 60 points
    // right: one second at the default zoom.
    let sheet = h.get_by_label("dope sheet").rect();
    let y = sheet.top() + TRACKS_TOP + HEADER_H + ROW_H / 2.0;
    let x0 = sheet.left() + NAME_W;
    let from = egui::pos2(x0, y);
    // The stored keys are all selected: a click selects HeadYaw's alone.
    h.drag_at(from);
    h.run();
    h.drop_at(from);
    h.run();
    assert_eq!(
        h.state_mut().author().doc.selection().len(),
        1,
        "a click selects one key"
    );
    h.drag_at(from);
    h.run();
    for dx in [10.0, 30.0, 60.0] {
        h.hover_at(egui::pos2(x0 + dx, y));
        h.run();
    }
    h.drop_at(egui::pos2(x0 + 60.0, y));
    h.run();
    let head_yaw = |s: &mut Studio| {
        let doc = &s.author().doc;
        let t = doc.track_of(chorus::choreo::Joint::HeadYaw).expect("HeadYaw track");
        doc.dance().tracks[t].keys.iter().map(|k| k.t).collect::<Vec<f64>>()
    };
    let moved = head_yaw(h.state_mut());
    assert_eq!(moved.len(), 1, "{moved:?}");
    assert!((moved[0] - 1.0).abs() < 0.02, "HeadYaw's key at {moved:?}, not 1 s");
    h.get_by_label("1 keys moved");

    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.run();
    assert_eq!(head_yaw(h.state_mut()), vec![0.0], "undo");
    h.key_press_modifiers(egui::Modifiers::COMMAND | egui::Modifiers::SHIFT, egui::Key::Z);
    h.run();
    assert!((head_yaw(h.state_mut())[0] - 1.0).abs() < 0.02, "redo");
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.run();
    h.get_by_label(&format!("saved {}", path.display()));
    h.get_by_label("dance.ron");
    assert!(!h.state_mut().author().doc.is_dirty());

    let back = choreo::load(&path).expect("the saved file");
    assert_eq!(back.tracks.len(), 26);
    let t = back.tracks.iter().find(|t| t.joint == "HeadYaw").expect("HeadYaw");
    assert_eq!(t.keys.len(), 1);
    assert!((t.keys[0].t - 1.0).abs() < 0.02);
    assert!(back
        .tracks
        .iter()
        .filter(|t| t.joint != "HeadYaw")
        .all(|t| t.keys[0].t == 0.0));
}

/// The Vangelis dance (1 721 keys) in the dope sheet and the curve view, with
/// the right arm's keys of its first 20 s selected.
#[test]
fn timeline_and_curve_view_snapshot() {
    use chorus::choreo::edit::Document;
    use chorus::studio::timeline::{curve_view, dope_sheet, Backdrop, TimelineState};
    let fixtures = std::env::var_os("CHORUS_FIXTURES")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/choregraphe"));
    let fixtures = if fixtures.exists() {
        fixtures
    } else {
        std::path::PathBuf::from("/work/shared/fixtures/choregraphe")
    };
    let imported = choreo::choregraphe::import_file(&fixtures.join("vangelis_dance.behavior.xar"), None)
        .expect("the Vangelis fixture: set CHORUS_FIXTURES to shared/fixtures/choregraphe");
    let mut doc = Document::new(imported.choreography, None);
    let tracks: Vec<usize> = ["RShoulderPitch", "RElbowRoll"]
        .iter()
        .filter_map(|n| chorus::choreo::Joint::from_name(n).and_then(|j| doc.track_of(j)))
        .collect();
    doc.select(doc.keys_in(&tracks, 0.0, 20.0));
    let sampler = choreo::Sampler::new(doc.dance());
    let mut state = TimelineState::default();
    state.zoom = 40.0;
    state.folded = [false, true, false, true, true];
    let mut playhead = 6.5;
    let beats: Vec<f64> = (0..300).map(|i| i as f64 * 0.5).collect();
    let downbeats: Vec<f64> = beats.iter().copied().step_by(4).collect();
    let marks = chorus::music::tempo::marks(&beats, &downbeats);
    let mut h = Harness::builder()
        .with_size([1100.0, 620.0])
        .wgpu()
        .build_ui(move |ui| {
            let backdrop = Backdrop {
                marks: &marks,
                period_s: 4.0,
                music: None,
            };
            dope_sheet(ui, &mut doc, &mut state, &mut playhead, &backdrop);
            curve_view(ui, &mut doc, &mut state, &sampler, playhead, 220.0);
        });
    h.run();
    h.snapshot_options("timeline_vangelis", &snapshot_options());
}

/// A show has roles: robot 1 dances the main dance mirrored, and the show
/// saved from the Roles panel says so, beside the dance it names.
#[test]
fn roles_are_chosen_in_the_panel_and_saved_with_the_show() {
    use chorus::choreo::edit::Document;
    use chorus::choreo::show::Show;
    let dir = Scratch::new("author-roles");
    let dance_path = dir.join("dance.ron");
    choreo::save(&dance(), &dance_path).expect("save the dance");
    let doc = Document::open(&dance_path).expect("open");
    let mut h = author_harness(doc, None);
    h.run();
    h.get_by_label("Roles").click();
    h.run();
    h.get_by_label("1: r1").click();
    h.run();
    h.get_by_label("main, mirrored").click();
    h.run();
    let show_path = dir.join("show.ron");
    let fields: Vec<_> = h.get_all_by_role(egui::accesskit::Role::TextInput).collect();
    assert_eq!(fields.len(), 2, "the dance and show path fields");
    fields[1].focus();
    drop(fields);
    h.run();
    let fields: Vec<_> = h.get_all_by_role(egui::accesskit::Role::TextInput).collect();
    fields[1].type_text(&show_path.display().to_string());
    drop(fields);
    h.run();
    h.get_by_label("Save show").click_accesskit();
    h.run();
    h.get_by_label(&format!("show saved: {}", show_path.display()));
    let show = Show::load(&show_path).expect("the show file");
    assert_eq!(show.dance, "dance.ron");
    assert!(
        show.roles[0].mirror && show.roles[0].dance.is_none(),
        "{:?}",
        show.roles
    );
    assert!(show.roles.iter().skip(1).all(|r| !r.mirror));
}

/// The Author mode's window: toolbar, pose sliders, validation, the 3D
/// view posed at the playhead, the dope sheet and the curves of the
/// selected keys.
#[test]
fn author_window_snapshot() {
    use chorus::choreo::edit::Document;
    let mut doc = Document::new(dance(), None);
    let t = doc.track_of(chorus::choreo::Joint::LShoulderPitch).expect("track");
    doc.select(doc.keys_in(&[t], 0.0, 8.0));
    let mut h = author_harness(doc, Some(paused_music()));
    h.state_mut().author().playhead = 1.25;
    h.run();
    h.get_by_label("Store all");
    h.get_by_label("untitled");
    h.snapshot_options("studio_author", &snapshot_options());
}

/// Drag-to-pose: Ctrl-dragging robot 1's left elbow down in the 3D view
/// turns its left shoulder's pitch, and Store keeps it as a key.
#[test]
fn ctrl_drag_in_the_3d_view_poses_the_robot() {
    use chorus::choreo::edit::Document;
    use chorus::choreo::Joint;
    use chorus::render::{formation_position, pose_drag};
    let mut h = author_harness(Document::new(dance(), None), None);
    h.run();
    let view = h.get_by_label("3D view").rect();
    let before = h.state_mut().author().pose();
    // Where the studio draws robot 1's left elbow: the same camera and formation.
    let camera = h.state().camera();
    let vp = camera.view_proj(view.width() / view.height());
    let grips = pose_drag::grips(&before, formation_position(0, 8));
    let elbow = grips.iter().find(|g| g.name == "left elbow").expect("elbow");
    let (x, y) = pose_drag::project(vp, elbow.world, (view.width(), view.height())).expect("on screen");
    let at = egui::pos2(view.left() + x, view.top() + y);
    h.event(egui::Event::ModifiersChanged(egui::Modifiers::COMMAND));
    h.drag_at(at);
    h.run();
    for dy in [10.0, 20.0, 30.0] {
        h.hover_at(at + egui::vec2(0.0, dy));
        h.run();
    }
    h.drop_at(at + egui::vec2(0.0, 30.0));
    h.run();
    h.event(egui::Event::ModifiersChanged(egui::Modifiers::NONE));
    let after = h.state_mut().author().pose();
    let i = Joint::LShoulderPitch.index();
    assert!(
        (after[i] - (before[i] + 0.3).min(Joint::LShoulderPitch.spec().max)).abs() < 0.02,
        "LShoulderPitch {} → {}",
        before[i],
        after[i]
    );
    h.get_by_label("posing the left elbow (Store to keep it)");
    h.get_by_label("LArm").click();
    h.run();
    let doc = &h.state_mut().author().doc;
    let t = doc.track_of(Joint::LShoulderPitch).expect("track");
    let key = doc.dance().tracks[t]
        .keys
        .iter()
        .find(|k| k.t == 0.0)
        .expect("a key at 0 s");
    assert!((key.v - after[i]).abs() < 1e-9, "stored {} against {}", key.v, after[i]);
}

/// The studio reads every state on the server's clock, as its watcher
/// measures it: with the studio's clock 0.5 s behind the server's (a
/// quarter of a 2 s cycle), each robot is shown a quarter turn further on
/// than a studio that assumed the clocks agree would show it, and the
/// errors between robots are the same.
#[test]
fn phases_are_read_on_the_servers_clock() {
    let assumed = fixed_snapshot();
    let mut measured = fixed_snapshot();
    measured.clock = Some(chorus::sync::clock_offset::OffsetEstimate {
        at: T0,
        offset_s: 0.5,
        uncertainty_s: 0.0002,
        drift_ppm: 0.0,
        round_trip_s: 0.0004,
        last_round_trip_s: 0.0004,
        typical_round_trip_s: 0.0004,
    });
    let mut a = Studio::fixed(assumed, dance(), Box::new(|| T0));
    let mut b = Studio::fixed(measured, dance(), Box::new(|| T0));
    let (la, ..) = a.participants(T0);
    let (lb, ..) = b.participants(T0);
    assert_eq!(la.len(), lb.len());
    for (pa, pb) in la.iter().zip(&lb) {
        let turned = chorus::sync::wrap_angle(pb.phase - pa.phase);
        assert!(
            (turned - std::f64::consts::FRAC_PI_2).abs() < 1e-6,
            "{}: turned {turned} rad",
            pa.name
        );
        assert!((pa.error_ms - pb.error_ms).abs() < 1e-6, "{}", pa.name);
    }
}

/// The author's panel on a new dance saved in a temporary folder (`name`),
/// with the paused demo music: the harness, the folder and the dance's
/// file.
fn grid_harness(name: &str) -> (Harness<'static, Studio>, Scratch, std::path::PathBuf) {
    use chorus::choreo::edit::Document;
    let dir = Scratch::new(&format!("author-{name}"));
    let path = dir.join("dance.ron");
    Document::empty("new dance", 8.0, 4).save_as(&path).expect("save");
    let doc = Document::open(&path).expect("open");
    let mut h = author_harness(doc, Some(paused_music()));
    h.run();
    (h, dir, path)
}

/// The beat grid the dance holds (a correction by hand).
fn dance_grid(h: &mut Harness<'static, Studio>) -> chorus::choreo::BeatGrid {
    h.state_mut()
        .author()
        .doc
        .dance()
        .music
        .as_ref()
        .and_then(|m| m.grid.clone())
        .expect("a grid in the dance")
}

/// The beat grid corrected by hand (issue 17, item 4): "Bar 1 here" at the
/// playhead (5.5 s) makes the beat there a downbeat, every fourth beat either
/// side too; the correction is an edit of the dance, saved in its music
/// section, shown on the strip, and undone like any other.
#[test]
fn the_beat_grid_is_corrected_by_hand_and_saved_with_the_dance() {
    let (mut h, _dir, path) = grid_harness("grid");
    h.get_by_label("beats: 120.0 BPM from the dance");
    // The demo grid: 120 BPM from 0 s, bars from 0 s. Bar 1 a beat later.
    h.state_mut().music().expect("music").transport().seek(5.5);
    h.run();
    h.get_by_label("Bar 1 here").click();
    h.run();
    h.get_by_label("bar 1 at 5.50 s");
    let grid = dance_grid(&mut h);
    assert!(
        grid.downbeats.contains(&5.5) && grid.downbeats.contains(&1.5),
        "{:?}",
        &grid.downbeats[..4]
    );
    assert!(!grid.downbeats.contains(&5.0));
    h.get_by_label("beats: corrected by hand, bars of 4");
    // Saved with the dance.
    h.state_mut().author().doc.save().expect("save");
    let saved = chorus::choreo::load(&path).expect("load");
    assert_eq!(saved.music.and_then(|m| m.grid), Some(grid));
    // And undone like any edit: the dance's own grid again.
    h.state_mut().author().doc.undo();
    h.run();
    h.run();
    h.get_by_label("beats: 120.0 BPM from the dance");
}

/// The tempo halved and doubled by hand, for a grid at the wrong level
/// (the analysis misses it on one held-out song in six, docs/results.md
/// i): "½ tempo" with the playhead on beat 11 keeps the odd beats of the
/// dance's 120 BPM grid, each where it was, in bars of 4 from the kept
/// beat nearest bar 1; "2× tempo" puts a beat between each two again.
/// Both are edits saved with the dance and undone like any other.
#[test]
fn the_tempo_is_halved_and_doubled_by_hand() {
    let (mut h, _dir, path) = grid_harness("halve");
    h.get_by_label("beats: 120.0 BPM from the dance");
    h.state_mut().music().expect("music").transport().seek(5.5);
    h.run();
    h.get_by_label("½ tempo").click();
    h.run();
    h.get_by_label("tempo halved: 60.0 BPM");
    let halved = dance_grid(&mut h);
    assert_eq!(halved.beats[..3], [0.5, 1.5, 2.5]);
    assert!(halved.beats.contains(&5.5) && !halved.beats.contains(&5.0));
    assert_eq!(halved.downbeats[..3], [0.5, 4.5, 8.5]);
    h.get_by_label("2× tempo").click();
    h.run();
    h.get_by_label("tempo doubled: 120.0 BPM");
    let doubled = dance_grid(&mut h);
    assert_eq!(doubled.beats[..3], [0.5, 1.0, 1.5]);
    assert_eq!(doubled.downbeats[..3], [0.5, 2.5, 4.5]);
    h.state_mut().author().doc.save().expect("save");
    let saved = chorus::choreo::load(&path).expect("load");
    assert_eq!(saved.music.and_then(|m| m.grid), Some(doubled));
    h.state_mut().author().doc.undo();
    h.run();
    assert_eq!(dance_grid(&mut h), halved);
    h.state_mut().author().doc.undo();
    h.run();
    h.run();
    h.get_by_label("beats: 120.0 BPM from the dance");
}

/// The tap and the shift-drag on the strip, as a choreographer does them
/// (issue 17, item 4): four taps 0.6 s apart make a grid of 100 BPM with
/// bar 1 on the first tap; a beat shift-dragged along the strip lands where
/// it is dropped, its neighbours where they were; both are edits saved with
/// the dance.
#[test]
fn the_grid_is_tapped_and_a_beat_dragged_along_the_strip() {
    use chorus::music::grid::nearest;
    let (mut h, _dir, path) = grid_harness("tap");
    for t in [2.0, 2.6, 3.2, 3.8] {
        h.state_mut().music().expect("music").transport().seek(t);
        h.run();
        h.get_by_label("Tap").click();
        h.run();
    }
    let tapped = dance_grid(&mut h);
    let at = |g: &chorus::choreo::BeatGrid, t: f64| nearest(&g.beats, t).expect("a beat");
    let i = at(&tapped, 3.2);
    for (k, want) in [(i - 2, 2.0), (i - 1, 2.6), (i, 3.2), (i + 1, 3.8), (i + 2, 4.4)] {
        assert!(
            (tapped.beats[k] - want).abs() < 1e-6,
            "beat {k} at {} s",
            tapped.beats[k]
        );
    }
    assert!(
        tapped.downbeats.iter().any(|d| (d - 2.0).abs() < 1e-6),
        "bar 1 is not on the first tap: {:?}",
        &tapped.downbeats[..4]
    );
    h.get_by_label("beats: corrected by hand, bars of 4");
    // Beat i (3.2 s) shift-dragged to 3.35 s.
    let strip = h.get_by_label("beat strip").rect();
    let duration = h.state_mut().music().expect("music").transport().duration_s();
    let x = |t: f64| strip.left() + (t / duration) as f32 * strip.width();
    let y = strip.center().y;
    h.event(egui::Event::ModifiersChanged(egui::Modifiers::SHIFT));
    h.drag_at(egui::pos2(x(3.2), y));
    h.run();
    for t in [3.21, 3.25, 3.3, 3.35] {
        h.hover_at(egui::pos2(x(t), y));
        h.run();
    }
    h.drop_at(egui::pos2(x(3.35), y));
    h.run();
    h.event(egui::Event::ModifiersChanged(egui::Modifiers::NONE));
    h.run();
    let moved = dance_grid(&mut h);
    let pixel_s = duration / f64::from(strip.width());
    assert!(
        (moved.beats[i] - 3.35).abs() <= pixel_s,
        "the beat went to {} s, not 3.35 s (a pixel is {pixel_s} s)",
        moved.beats[i]
    );
    assert_eq!(
        (moved.beats[i - 1], moved.beats[i + 1]),
        (tapped.beats[i - 1], tapped.beats[i + 1])
    );
    assert_eq!(moved.beats.len(), tapped.beats.len());
    // The drag did not seek: the playhead is where the last tap left it.
    let position = h
        .state_mut()
        .music()
        .expect("music")
        .transport()
        .reading_at(std::time::Instant::now())
        .position_s;
    assert!((position - 3.8).abs() < 0.05, "the playhead moved to {position} s");
    h.state_mut().author().doc.save().expect("save");
    let saved = chorus::choreo::load(&path).expect("load");
    assert_eq!(saved.music.and_then(|m| m.grid), Some(moved));
}

/// Two groups half a cycle apart (issue 18, item 1): the console says
/// SPLIT and names each group's robots.
#[test]
fn a_split_is_detected_and_its_groups_named() {
    let mut snap = fixed_snapshot();
    let omega = std::f64::consts::PI;
    // r1-r4 where they are (near the leader), r5-r7 half a cycle on.
    for p in snap.peers.iter_mut() {
        if ["r5", "r6", "r7"].contains(&p.name.as_str()) {
            let (x, y) = (p.state.x, p.state.y);
            p.state.x = -x;
            p.state.y = -y;
            p.state.dx = y * omega;
            p.state.dy = -x * omega;
        }
    }
    let mut h = studio_harness([1280.0, 720.0], |rs| {
        Studio::fixed(snap, dance(), Box::new(|| T0))
            .with_music(paused_music())
            .with_gpu(Some(rs))
    });
    h.run();
    h.get_by_label("SPLIT");
    h.get_by_label("group 1: r1, r2, r3, r4");
    h.get_by_label("group 2: r5, r6, r7");
}

/// `chorus studio --listen ADDR` (issue 18, item 6): the embedded server
/// listens where it is told, the top bar keeps the address (a status line
/// does not replace it) with the command to start a robot against it, and
/// an address in use is an error that names it.
#[test]
fn the_embedded_server_listens_where_it_is_told_and_says_where() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let listen: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let config = StudioConfig {
        robots: 0,
        listen: Some(listen),
        ..live_config()
    };
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    assert_eq!(studio.server(), Some(listen));
    // The port is taken now: a second studio on it says so.
    let taken = StudioConfig {
        robots: 0,
        listen: Some(listen),
        ..live_config()
    };
    let e = Studio::live(taken, Box::new(chorus::clock::unix_now))
        .err()
        .expect("a second server on the same port");
    assert!(e.to_string().contains(&listen.to_string()), "{e}");
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    h.run_steps(2);
    h.get_by_label(&format!("server {listen}"));
    h.get_by_label("copy robot command").click();
    h.run_steps(2);
    h.get_by_label(&format!("copied: chorus robot --server {listen}"));
    // Still there after a status line.
    h.get_by_label(&format!("server {listen}"));
}

/// Steps the harness (a frame every 50 ms) until `done` holds, for at most
/// `limit`; says `what` did not happen.
fn step_until(
    h: &mut Harness<'static, Studio>,
    limit: Duration,
    what: &str,
    mut done: impl FnMut(&mut Studio) -> bool,
) {
    let deadline = Instant::now() + limit;
    loop {
        h.run_steps(1);
        if done(h.state_mut()) {
            return;
        }
        assert!(Instant::now() < deadline, "{what} within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn logged(s: &Studio, text: &str) -> bool {
    s.events.entries().any(|e| e.text.contains(text))
}

/// Whether the log has `text` as an event of `kind` (its word: `ALARM`,
/// `cleared`, `joined`).
fn logged_as(s: &Studio, kind: &str, text: &str) -> bool {
    s.events.entries().any(|e| e.kind.word() == kind && e.text == text)
}

/// The network of the simulated robots cut (loss 100 %) raises "lost"
/// alarms, in the panel and in the event log and its file; the network
/// back clears them.
#[test]
fn a_network_cut_raises_an_alarm_and_its_return_clears_it() {
    let scratch = Scratch::new("alarm");
    let log = scratch.join("events.log");
    let config = StudioConfig {
        robots: 2,
        ..live_config()
    };
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now))
        .expect("live studio")
        .with_event_log(log.clone());
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    step_until(&mut h, Duration::from_secs(10), "both robots joined", |s| {
        logged(s, "sim1 joined") && logged(s, "sim2 joined")
    });
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "loss %")
        .set_value_accesskit(100.0);
    step_until(&mut h, Duration::from_secs(10), "the lost alarm", |s| {
        logged_as(s, "ALARM", "sim1 lost") && logged_as(s, "ALARM", "sim2 lost")
    });
    h.run_steps(1);
    h.get_by_label("ALARM sim1 lost");
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "loss %")
        .set_value_accesskit(0.0);
    step_until(&mut h, Duration::from_secs(10), "the alarms cleared", |s| {
        logged_as(s, "cleared", "sim1 lost") && logged_as(s, "cleared", "sim2 lost")
    });
    let text = std::fs::read_to_string(&log).expect("the event log file");
    for want in ["\tjoined\tsim1 joined", "\tALARM\tsim1 lost", "\tcleared\tsim1 lost"] {
        assert!(text.contains(want), "{want:?} not in the log file:\n{text}");
    }
}

/// The operator panel's emergency stop halts the show through the server:
/// the state reads HALTED with who stopped it, the simulated robots' agents
/// stop (no "lost" alarm for them), the log says so; the release starts
/// them again.
#[test]
fn the_emergency_stop_button_halts_the_show_and_the_release_resumes_it() {
    let config = StudioConfig {
        robots: 2,
        token: "op-token".into(),
        ..live_config()
    };
    let scratch = Scratch::new("estop");
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now))
        .expect("live studio")
        .with_event_log(scratch.join("events.log"));
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    step_until(&mut h, Duration::from_secs(10), "both robots joined", |s| {
        logged(s, "sim1 joined") && logged(s, "sim2 joined")
    });
    h.get_by_label("EMERGENCY STOP").click();
    step_until(&mut h, Duration::from_secs(10), "the halt on the server", |s| {
        s.snapshot().halt.is_some()
    });
    h.run_steps(1);
    h.get_by_label("HALTED");
    h.get_by_label("Stopped by studio-operator");
    step_until(&mut h, Duration::from_secs(10), "the robots stopped", |s| {
        let (list, ..) = s.participants(chorus::clock::unix_now());
        list.iter().filter(|p| p.role == Role::Robot).all(|p| p.stale)
    });
    assert!(logged(h.state(), "EMERGENCY STOP by studio-operator"));
    assert!(!logged(h.state(), "lost"), "a halted robot is not lost");
    h.get_by_label("Release the emergency stop").click();
    step_until(&mut h, Duration::from_secs(15), "the robots dancing again", |s| {
        let (list, ..) = s.participants(chorus::clock::unix_now());
        s.snapshot().halt.is_none() && list.iter().filter(|p| p.role == Role::Robot && !p.stale).count() == 2
    });
    assert!(logged(h.state(), "emergency stop released"));
}

/// Every robot keeps its formation place by name: a robot that joins takes
/// the next place (though its name sorts first) and nobody moves; one that
/// leaves keeps its place, greyed; the places are saved with the show.
#[test]
fn a_joining_robot_never_moves_the_others_and_places_are_saved_with_the_show() {
    let config = StudioConfig {
        robots: 2,
        ..live_config()
    };
    let mut studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let addr = studio.server().expect("embedded server");
    let place = |s: &mut Studio, name: &str| {
        let (list, ..) = s.participants(chorus::clock::unix_now());
        list.into_iter().find(|p| p.name == name).map(|p| (p.place, p.stale))
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    while place(&mut studio, "sim1").is_none() || place(&mut studio, "sim2").is_none() {
        assert!(Instant::now() < deadline, "the simulated robots never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Two places, whichever came first.
    let (p1, p2) = (place(&mut studio, "sim1"), place(&mut studio, "sim2"));
    let mut first_two = [p1.and_then(|p| p.0), p2.and_then(|p| p.0)];
    first_two.sort();
    assert_eq!(first_two, [Some(0), Some(1)], "{p1:?} {p2:?}");
    // "aaa" sorts before "sim1" and still stands behind them.
    let mut robot = std::process::Command::new(env!("CARGO_BIN_EXE_chorus"))
        .args(["robot", "--name", "aaa", "--no-join", "--server", &addr.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start chorus robot");
    let deadline = Instant::now() + Duration::from_secs(10);
    while place(&mut studio, "aaa").is_none() {
        assert!(Instant::now() < deadline, "the robot never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(place(&mut studio, "aaa"), Some((Some(2), false)));
    assert_eq!(
        place(&mut studio, "sim1").and_then(|p| p.0),
        p1.and_then(|p| p.0),
        "sim1 moved"
    );
    let _ = robot.kill();
    let _ = robot.wait();
    let deadline = Instant::now() + Duration::from_secs(10);
    while place(&mut studio, "aaa") != Some((Some(2), true)) {
        assert!(
            Instant::now() < deadline,
            "the robot that left lost its place or never greyed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let show = studio.show_file(
        std::path::Path::new("/tmp/s.show.ron"),
        std::path::Path::new("/tmp/d.ron"),
    );
    assert_eq!(show.places.len(), 3);
    assert_eq!(show.places[2], "aaa");
}

/// The operator panel cues the show through the server: Arm (the music
/// back to its start, paused), Start after the countdown (the music plays
/// when the server's clock reaches the start, the show clock runs), End.
#[test]
fn the_show_is_armed_counted_down_started_and_ended_from_the_panel() {
    let config = StudioConfig {
        robots: 2,
        leader: true,
        music: Some((chorus::studio::demo_music().expect("demo music"), "demo".into())),
        ..live_config()
    };
    let mut studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let transport = studio.music().expect("music").transport().clone();
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    h.run_steps(2);
    h.get_by_label("show: free (no cue)");
    h.get_by_label("Arm").click();
    step_until(&mut h, Duration::from_secs(10), "armed", |s| {
        matches!(s.snapshot().show, Some(chorus::protocol::ShowCue::Armed(_)))
    });
    h.run_steps(1);
    h.get_by_label("show: ARMED, first pose");
    assert!(!transport.is_playing(), "armed, the music waits at its start");
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "countdown s")
        .set_value_accesskit(2.0);
    h.run_steps(1);
    h.get_by_label("Start").click();
    step_until(&mut h, Duration::from_secs(10), "the start cued", |s| {
        matches!(s.snapshot().show, Some(chorus::protocol::ShowCue::Start { .. }))
    });
    h.run_steps(1);
    assert!(
        h.query_by_label_contains("show starts in").is_some(),
        "the countdown is shown"
    );
    assert!(!transport.is_playing(), "the music waits for the start");
    step_until(
        &mut h,
        Duration::from_secs(10),
        "the music started with the show",
        |s| s.music().is_some_and(|m| m.transport().is_playing()),
    );
    h.run_steps(1);
    assert!(
        h.query_by_label_contains("show clock 0:0").is_some(),
        "the show clock runs"
    );
    h.get_by_label("End").click();
    step_until(&mut h, Duration::from_secs(10), "ended", |s| {
        matches!(s.snapshot().show, Some(chorus::protocol::ShowCue::Ended(_)))
    });
    // Logged by the frame after the watcher saw it.
    step_until(&mut h, Duration::from_secs(5), "the cues in the log", |s| {
        logged(s, "show armed at") && logged(s, "show starts at") && logged(s, "show ended at")
    });
}

/// Identify through the server: the button asks for the chosen robot, the
/// server tells everyone to blink it (a NAO's eyes; the view flashes it).
#[test]
fn identify_asks_the_server_to_blink_the_chosen_robot() {
    let config = StudioConfig {
        robots: 2,
        ..live_config()
    };
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    step_until(&mut h, Duration::from_secs(10), "both robots joined", |s| {
        logged(s, "sim1 joined") && logged(s, "sim2 joined")
    });
    h.run_steps(1);
    h.get_by_label("Identify").click();
    step_until(&mut h, Duration::from_secs(10), "the server's blink", |s| {
        s.snapshot()
            .blink
            .is_some_and(|(n, until)| n == "sim1" && until > chorus::clock::unix_now())
    });
    step_until(&mut h, Duration::from_secs(5), "the reply", |s| {
        logged(s, "identify sim1 sent")
    });
}

/// A NAO that says it fell, is hot and low on battery raises those alarms,
/// and its row says so.
#[test]
fn a_fallen_hot_nao_raises_its_alarms() {
    let mut snap = fixed_snapshot();
    let id = snap.peers.iter().find(|p| p.name == "r3").map(|p| p.id).expect("r3");
    snap.telemetry = vec![(
        id,
        chorus::protocol::Telemetry {
            battery: Some(0.15),
            hottest: Some((76.0, "LKneePitch".into())),
            stiffness: Some(1.0),
            posture: chorus::protocol::Posture::Fallen,
            link_up: true,
        },
    )];
    let mut h = studio_harness([1280.0, 720.0], move |rs| {
        Studio::fixed(snap, dance(), Box::new(|| T0)).with_gpu(Some(rs))
    });
    h.run_steps(2);
    h.get_by_label("ALARM r3 fell");
    h.get_by_label("ALARM r3 is hot (LKneePitch 76 °C)");
    h.get_by_label("ALARM r3's battery is low");
    h.get_by_label("15% 76°C FALLEN");
    assert!(logged(h.state(), "r3 fell"));
}

/// The Show camera frames the whole formation at the start and on F, and a
/// wheel notch zooms gently.
#[test]
fn the_camera_frames_every_robot_and_zooms_gently() {
    use chorus::render::formation_position;
    // A narrow view: the side panels leave it less than half the window.
    let mut h = studio_harness([900.0, 640.0], fixed_studio);
    h.run();
    let view = h.get_by_label("3D view").rect();
    let inside = |cam: chorus::render::OrbitCamera| {
        let vp = cam.view_proj(view.width() / view.height());
        (0..8).all(|i| {
            [0.0f32, 0.58].iter().all(|&z| {
                let p = formation_position(i, 8) + glam::Vec3::new(0.0, 0.0, z);
                chorus::render::pose_drag::project(vp, p, (view.width(), view.height()))
                    .is_some_and(|(x, y)| (0.0..=view.width()).contains(&x) && (0.0..=view.height()).contains(&y))
            })
        })
    };
    assert!(inside(h.state().camera()), "a robot is cut off at the start");
    let d0 = h.state().camera().distance;
    h.hover_at(view.center());
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 40.0),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Wheel,
        modifiers: egui::Modifiers::NONE,
    });
    for _ in 0..20 {
        h.run();
    }
    let d1 = h.state().camera().distance;
    let step = d0 / d1;
    assert!((1.02..1.12).contains(&step), "one notch zoomed ×{step:.3}");
    // Far in, then F: every robot in view again.
    for _ in 0..10 {
        h.event(egui::Event::MouseWheel {
            unit: egui::MouseWheelUnit::Point,
            delta: egui::vec2(0.0, 400.0),
            phase: egui::TouchPhase::Move,
            source: egui::MouseWheelSource::Wheel,
            modifiers: egui::Modifiers::NONE,
        });
        h.run();
    }
    assert!(!inside(h.state().camera()), "zoomed in, some robot is out of view");
    h.key_press(egui::Key::F);
    h.run();
    assert!(inside(h.state().camera()), "F did not frame every robot");
}

/// Knocked down, a simulated robot falls in the 3D view, lies, and gets up.
#[test]
fn a_knocked_down_robot_falls_and_gets_up_in_the_view() {
    let config = StudioConfig {
        robots: 2,
        ..live_config()
    };
    let studio = Studio::live(config, Box::new(chorus::clock::unix_now)).expect("live studio");
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    step_until(&mut h, Duration::from_secs(10), "both robots joined", |s| {
        logged(s, "sim1 joined") && logged(s, "sim2 joined")
    });
    assert_eq!(h.state_mut().fall("sim1", chorus::clock::unix_now()), Some(0.0));
    h.get_by_label("Knock down").click();
    h.run_steps(1);
    // Read at times after the knock (the studio's clock at the click), so
    // that a slow frame changes nothing.
    let knocked = h.state().knocked_at("sim1").expect("sim1 knocked down");
    let fall = |h: &mut Harness<'static, Studio>, dt: f64| h.state_mut().fall("sim1", knocked + dt);
    let falling = fall(&mut h, 0.2).expect("sim1");
    assert!((falling - 0.5).abs() < 1e-3, "halfway down at 0.2 s: {falling}");
    assert_eq!(fall(&mut h, 0.8), Some(1.0), "lying at 0.8 s");
    let rising = fall(&mut h, 2.1).expect("sim1");
    assert!((rising - 0.5).abs() < 1e-3, "halfway up at 2.1 s: {rising}");
    assert_eq!(fall(&mut h, 2.7), Some(0.0), "up at 2.7 s");
    assert_eq!(h.state_mut().fall("sim2", knocked + 0.8), Some(0.0), "only sim1 fell");
}

/// The operator's window on a healthy show (eight robots within a
/// millisecond of the music, a NAO reporting a good body) or on a degraded
/// one (split in two, a NAO fallen, hot and low): the README's screenshots.
fn operator_screenshot(degraded: bool) {
    let omega = std::f64::consts::PI;
    let mut snap = Snapshot {
        peers: vec![peer(1, "music", Role::Leader, Drives::None, 1.0, 0.01)],
        ..fixed_snapshot()
    };
    for i in 0..8u64 {
        let drives = if i == 2 { Drives::Nao } else { Drives::Sim };
        let name = format!("nao{}", i + 1);
        snap.peers
            .push(peer(i + 2, &name, Role::Robot, drives, 1.0 - 0.0002 * i as f64, 0.01));
    }
    if degraded {
        for p in snap
            .peers
            .iter_mut()
            .filter(|p| ["nao5", "nao6", "nao7", "nao8"].contains(&p.name.as_str()))
        {
            let (x, y) = (p.state.x, p.state.y);
            p.state.x = -x;
            p.state.y = -y;
            p.state.dx = y * omega;
            p.state.dy = -x * omega;
        }
    }
    snap.telemetry = vec![(
        4,
        chorus::protocol::Telemetry {
            battery: Some(if degraded { 0.18 } else { 0.86 }),
            hottest: Some((if degraded { 74.0 } else { 48.0 }, "LKneePitch".into())),
            stiffness: Some(1.0),
            posture: if degraded {
                chorus::protocol::Posture::Fallen
            } else {
                chorus::protocol::Posture::Standing
            },
            link_up: true,
        },
    )];
    let mut h = studio_harness([1280.0, 720.0], move |rs| {
        Studio::fixed(snap, dance(), Box::new(|| T0))
            .with_music(paused_music())
            .with_gpu(Some(rs))
    });
    h.run();
    if degraded {
        h.get_by_label("SPLIT");
        h.get_by_label("ALARM nao3 fell");
        h.snapshot_options("operator_degraded", &snapshot_options());
    } else {
        h.get_by_label("IN SYNC");
        h.snapshot_options("operator_healthy", &snapshot_options());
    }
}

#[test]
fn operator_screenshot_of_a_healthy_show() {
    operator_screenshot(false);
}

#[test]
fn operator_screenshot_of_a_degraded_show() {
    operator_screenshot(true);
}

/// The studio's emergency stop reaches a real agent dancing on a virtual
/// NAO: the NAO is put to rest, stiffness off.
#[test]
fn the_studio_s_emergency_stop_rests_a_virtual_nao() {
    use crate::nao::{calls_of, dance_on_at, method, moves, virtual_nao, ONE};
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let studio = Studio::live(live_config(), Box::new(chorus::clock::unix_now)).expect("live studio");
    let addr = studio.server().expect("embedded server");
    let scratch = Scratch::new("studio-nao-estop");
    let (calls_file, osc) = (scratch.join("calls.json"), scratch.join("osc.csv"));
    let (nao, url) = virtual_nao(&calls_file, 0);
    let mut robot = dance_on_at(addr, &url, 60.0, &osc);
    let mut h = studio_harness([1280.0, 720.0], move |rs| studio.with_gpu(Some(rs)));
    // Dancing: the slow move to the first pose is 2 s.
    step_until(&mut h, Duration::from_secs(10), "nao1 dancing", |s| {
        logged(s, "nao1 joined")
    });
    std::thread::sleep(Duration::from_millis(2_500));
    h.get_by_label("EMERGENCY STOP").click();
    let clicked = chorus::clock::unix_now();
    step_until(&mut h, Duration::from_secs(10), "the agent stopped", |_| {
        robot.try_wait().ok().flatten().is_some()
    });
    let calls = calls_of(nao, &calls_file);
    assert!(moves(&calls).len() > 20, "it had danced");
    let rest = calls.iter().position(|c| method(c) == "rest").expect("the rest");
    let after = calls[rest][0].as_f64().expect("time") - clicked;
    eprintln!("studio button to ALMotion.rest: {:.0} ms", after * 1e3);
    assert!(after < 2.0, "the rest came {after:.2} s after the click");
    assert_eq!(calls[calls.len() - 1][3].as_f64(), Some(0.0), "stiffness off");
}

/// No surprise values (issue 19): a slider moved to its end and Store all
/// on a new dance give a dance with no error; a click on the ruler lands on
/// the frame grid from 0; Home and End go to the ends.
#[test]
fn the_editor_stores_only_valid_values_and_the_playhead_keeps_to_frames() {
    use chorus::choreo::edit::Document;
    use chorus::studio::timeline::{NAME_W, RULER_H};
    let mut h = author_harness(Document::empty("new dance", 8.0, 4), None);
    h.run();
    // LElbowRoll's slider pushed past its upper end (-0.0349 rad, -2.0°),
    // as a drag would: the value kept is the limit, never -0.03 rad.
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "LElbowRoll")
        .set_value_accesskit(-0.03_f64.to_degrees());
    h.run();
    h.get_by_label("Store all").click();
    h.run();
    let doc = &h.state_mut().author().doc;
    let errors: Vec<String> = chorus::choreo::validate(doc.dance())
        .iter()
        .filter(|f| f.severity == chorus::choreo::Severity::Error)
        .map(ToString::to_string)
        .collect();
    assert!(errors.is_empty(), "Store all on a new dance: {errors:?}");
    let t = doc.track_of(chorus::choreo::Joint::LElbowRoll).expect("track");
    assert!(doc.dance().tracks[t].keys[0].v <= chorus::choreo::Joint::LElbowRoll.spec().max);
    // A click on the ruler just right of the names: 0, not 0.0167 s.
    let sheet = h.get_by_label("dope sheet").rect();
    let near_zero = egui::pos2(sheet.left() + NAME_W + 1.0, sheet.top() + RULER_H / 2.0);
    h.drag_at(near_zero);
    h.run();
    h.drop_at(near_zero);
    h.run();
    assert_eq!(h.state_mut().author().playhead, 0.0);
    // Further on: a whole frame (1/25 s).
    let further = egui::pos2(sheet.left() + NAME_W + 137.0, sheet.top() + RULER_H / 2.0);
    h.drag_at(further);
    h.run();
    h.drop_at(further);
    h.run();
    let p = h.state_mut().author().playhead;
    let frames = p / chorus::studio::author::FRAME_S;
    assert!(
        p > 0.0 && (frames - frames.round()).abs() < 1e-9,
        "playhead {p} is not on a frame"
    );
    h.key_press(egui::Key::End);
    h.run();
    assert_eq!(h.state_mut().author().playhead, 8.0);
    h.key_press(egui::Key::Home);
    h.run();
    assert_eq!(h.state_mut().author().playhead, 0.0);
}

/// A dance with errors is not saved without a word (issue 19): Ctrl+S asks,
/// Cancel leaves the file as it was, Save anyway writes it.
#[test]
fn saving_a_dance_with_errors_asks_first() {
    use chorus::choreo::edit::Document;
    let dir = Scratch::new("author-broken");
    let path = dir.join("dance.ron");
    Document::empty("d", 8.0, 4).save_as(&path).expect("save");
    let before = std::fs::read_to_string(&path).expect("file");
    let mut doc = Document::open(&path).expect("open");
    let mut broken = doc.dance().clone();
    broken.tracks.push(chorus::choreo::Track {
        joint: "LShoulderPitch".into(),
        mute: false,
        keys: vec![chorus::choreo::Key::auto(0.0, 9.0)],
    });
    doc.replace_dance(broken);
    let mut h = author_harness(doc, None);
    h.run();
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.run();
    h.get_by_label("The dance has errors");
    h.get_by_label("Cancel").click();
    h.run();
    assert_eq!(
        std::fs::read_to_string(&path).expect("file"),
        before,
        "cancelled, yet written"
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.run();
    h.get_by_label("Save anyway").click();
    h.run();
    let after = chorus::choreo::load(&path);
    assert!(
        std::fs::read_to_string(&path).expect("file").contains("LShoulderPitch"),
        "not written: {after:?}"
    );
}

// ----- the editor's second pass (issue 19) -----

/// The Choregraphe fixtures (`$CHORUS_FIXTURES`, else the shared folder).
fn fixtures() -> std::path::PathBuf {
    let dir = std::env::var_os("CHORUS_FIXTURES")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/choregraphe"));
    if dir.exists() {
        dir
    } else {
        std::path::PathBuf::from("/work/shared/fixtures/choregraphe")
    }
}

/// An author harness on a clock the test moves (s, unix).
fn author_harness_on(
    doc: chorus::choreo::edit::Document,
    music: Option<Music>,
    clock: std::sync::Arc<std::sync::atomic::AtomicU64>,
) -> Harness<'static, Studio> {
    studio_harness([1280.0, 900.0], move |rs| {
        let c = clock.clone();
        let mut s = Studio::fixed(
            fixed_snapshot(),
            dance(),
            Box::new(move || f64::from_bits(c.load(std::sync::atomic::Ordering::SeqCst))),
        );
        if let Some(m) = music {
            s = s.with_music(m);
        }
        let mut s = s.with_document(doc).with_gpu(Some(rs));
        s.mode = chorus::studio::Mode::Author;
        s
    })
}

fn set_clock(clock: &std::sync::atomic::AtomicU64, t: f64) {
    clock.store(t.to_bits(), std::sync::atomic::Ordering::SeqCst);
}

/// A 60 s dance with a key on HeadYaw at 1 s and one at 40 s.
fn long_doc() -> chorus::choreo::edit::Document {
    let mut doc = chorus::choreo::edit::Document::empty("long", 60.0, 30);
    doc.add_key(chorus::choreo::Joint::HeadYaw, 1.0, 0.1);
    doc.add_key(chorus::choreo::Joint::HeadYaw, 40.0, -0.2);
    doc
}

/// Ctrl+wheel zooms about the pointer (egui makes it a zoom, not a
/// scroll: it did nothing before); + and - zoom; Z shows the whole dance,
/// Shift+Z the selected keys.
#[test]
fn the_time_line_zooms_by_ctrl_wheel_and_keys_and_fits() {
    use chorus::studio::timeline::NAME_W;
    let mut h = author_harness(long_doc(), None);
    h.run();
    let zoom = |h: &mut Harness<'static, Studio>| h.state_mut().author().timeline.zoom;
    let before = zoom(&mut h);
    let sheet = h.get_by_label("dope sheet").rect();
    let at = egui::pos2(sheet.left() + NAME_W + 300.0, sheet.top() + 120.0);
    let (scroll, z) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let t_under = scroll + f64::from(300.0 / z);
    h.hover_at(at);
    h.run();
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Line,
        delta: egui::vec2(0.0, 3.0),
        modifiers: egui::Modifiers::COMMAND,
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Unknown,
    });
    h.run();
    let after = zoom(&mut h);
    assert!(after > before * 1.2, "Ctrl+wheel: zoom {before} → {after}");
    let (scroll, z) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let t_now = scroll + f64::from(300.0 / z);
    assert!(
        (t_now - t_under).abs() < 0.05,
        "the time under the pointer stays: {t_under} → {t_now}"
    );

    h.key_press(egui::Key::Minus);
    h.run();
    assert!((zoom(&mut h) - after / 1.5).abs() < 1e-3, "- zooms out by 1.5");
    h.key_press(egui::Key::Plus);
    h.run();
    assert!((zoom(&mut h) - after).abs() < 1e-3, "+ zooms in by 1.5");

    h.key_press(egui::Key::Z);
    h.run();
    let width = h.get_by_label("dope sheet").rect().width() - NAME_W;
    let (scroll, z) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let end = scroll + f64::from(width / z);
    assert!(
        scroll <= 0.0 && end >= 60.0,
        "Z: the whole dance, {scroll:.2}..{end:.2} s"
    );
    assert!(end - scroll < 65.0, "and not much more: {scroll:.2}..{end:.2} s");

    // Shift+Z: the selected key at 40 s, framed (half a second around it).
    {
        let doc = &mut h.state_mut().author().doc;
        let t = doc.track_of(chorus::choreo::Joint::HeadYaw).expect("track");
        let keys = doc.keys_in(&[t], 39.0, 41.0);
        doc.select(keys);
    }
    h.key_press_modifiers(egui::Modifiers::SHIFT, egui::Key::Z);
    h.run();
    let (scroll, z) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let end = scroll + f64::from(width / z);
    assert!(
        scroll < 40.0 && end > 40.0 && end - scroll < 1.0,
        "Shift+Z: {scroll:.2}..{end:.2} s"
    );
}

/// The preview by time keeps the studio's clock, however long a frame
/// takes (it ran at 0.35× on software rendering: each frame's step was cut
/// to 0.1 s), and the time line follows the playhead.
#[test]
fn the_preview_keeps_real_time_and_the_time_line_follows_it() {
    use std::sync::{atomic::AtomicU64, Arc};
    let clock = Arc::new(AtomicU64::new(T0.to_bits()));
    let mut h = author_harness_on(long_doc(), None, clock.clone());
    h.run();
    h.get_by_label("Preview").click();
    // It repaints while it plays: frames one by one.
    h.run_steps(2);
    // One frame that took 0.7 s, then one of 25 s.
    set_clock(&clock, T0 + 0.7);
    h.step();
    let p = h.state_mut().author().playhead;
    // (To the clock's resolution at today's unix time, a fraction of a µs.)
    assert!((p - 0.7).abs() < 1e-6, "after a 0.7 s frame the playhead is at {p}");
    set_clock(&clock, T0 + 25.7);
    h.step();
    h.step();
    let p = h.state_mut().author().playhead;
    assert!((p - 25.7).abs() < 1e-6, "after 25.7 s: {p}");
    let (scroll, zoom) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let width = h.get_by_label("dope sheet").rect().width() - chorus::studio::timeline::NAME_W;
    assert!(
        scroll <= p && p <= scroll + f64::from(width / zoom),
        "the playhead {p} in view {scroll:.1}..{:.1}",
        scroll + f64::from(width / zoom)
    );
    // Past the end: the dance loops, on the same clock.
    set_clock(&clock, T0 + 61.0);
    h.step();
    let p = h.state_mut().author().playhead;
    assert!((p - 1.0).abs() < 1e-6, "looped to {p}");
    // A click on Stop holds it there.
    h.get_by_label("Stop").click();
    h.run();
    set_clock(&clock, T0 + 70.0);
    h.run();
    assert!((h.state_mut().author().playhead - 1.0).abs() < 1e-6);
}

/// The preview by time plays the music from the playhead, and the
/// playhead is where the music is (read before and after the frame: no
/// timing assumed); Stop pauses it.
#[test]
fn the_preview_by_time_plays_the_music_with_it() {
    use chorus::music::playback::MusicClock as _;
    use std::sync::{atomic::AtomicU64, Arc};
    let pcm = chorus::music::playback::Pcm::silence(90.0);
    let music = Music::open(pcm, "silence".into(), None, &silent());
    let clock = Arc::new(AtomicU64::new(T0.to_bits()));
    let mut h = author_harness_on(long_doc(), Some(music), clock);
    h.run();
    h.state_mut().author().playhead = 12.0;
    h.get_by_label("Preview").click();
    // It repaints while it plays: frames one by one.
    h.run_steps(2);
    let transport = h.state_mut().music().expect("music").transport().clone();
    assert!(transport.is_playing(), "the music plays with the preview");
    let before = transport.reading().position_s;
    h.step();
    let p = h.state_mut().author().playhead;
    let after = transport.reading().position_s;
    assert!(before >= 12.0 - 1e-6, "from the playhead: the music at {before}");
    // The silent output's clock steps by its pulls: a reading can lag the
    // one before by a pull's gap, never by a tenth of a second.
    assert!(
        before - 0.1 <= p && p <= after + 0.1,
        "playhead {p} between {before} and {after}"
    );
    h.get_by_label("Stop").click();
    h.run();
    assert!(!transport.is_playing(), "Stop pauses the music");
}

/// The inspector: the selected key's time and value typed exactly (in
/// degrees, then radians, remembered for the next run), its interpolation
/// set in its own list; the time line's key mark follows.
#[test]
fn the_inspector_sets_a_key_exactly() {
    use chorus::choreo::{Joint, Tangent};
    use chorus::studio::files::Remembered;
    use chorus::studio::timeline::Units;
    let dir = Scratch::new("author-inspector");
    let kept = dir.join("studio.ron");
    let mut doc = long_doc();
    let t = doc.track_of(Joint::HeadYaw).expect("track");
    let first = doc.keys_in(&[t], 0.5, 1.5);
    doc.select(first);
    let mut h = author_harness(doc, None);
    h.state_mut().author().remember_in(Remembered::load(kept.clone()));
    h.run();
    let key = |h: &mut Harness<'static, Studio>| {
        let doc = &h.state_mut().author().doc;
        doc.dance().tracks[t].keys[0]
    };
    h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "time")
        .set_value_accesskit(1.52);
    h.run();
    assert_eq!(key(&mut h).t, 1.52);
    h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "value")
        .set_value_accesskit(20.0);
    h.run();
    assert!(
        (key(&mut h).v - 20f64.to_radians()).abs() < 1e-12,
        "20° typed: {}",
        key(&mut h).v
    );
    h.get_by_label("radians").click();
    h.run();
    h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "value")
        .set_value_accesskit(-0.5);
    h.run();
    assert_eq!(key(&mut h).v, -0.5);
    assert_eq!(Remembered::load(kept.clone()).units(), Units::Radians, "remembered");
    // Interpolation: the key's own list.
    h.get_by_role_and_label(egui::accesskit::Role::ComboBox, "interpolation")
        .click();
    h.run();
    let lowest = h
        .get_all_by_label("Constant")
        .max_by(|a, b| a.rect().top().total_cmp(&b.rect().top()))
        .expect("Constant in the list");
    lowest.click();
    h.run();
    let k = key(&mut h);
    assert_eq!((k.left, k.right), (Tangent::Constant, Tangent::Constant));
    // Four edits, four undos.
    let doc = &mut h.state_mut().author().doc;
    for _ in 0..3 {
        doc.undo();
    }
    let k = doc.dance().tracks[t].keys[0];
    assert_eq!((k.t, k.v), (1.52, 0.1), "one undo step per typed value");
}

/// A click and drag on a Linear key in the curve view moves its value; it
/// never grabs the key's zero-length handle (it did), nor makes it Bézier.
#[test]
fn a_drag_on_a_linear_key_moves_its_value_not_a_handle() {
    use chorus::choreo::{Joint, Tangent};
    let mut doc = long_doc();
    let t = doc.track_of(Joint::HeadYaw).expect("track");
    doc.select(doc.keys_in(&[t], 0.0, 60.0));
    doc.set_interpolation(Tangent::Linear);
    doc.select(doc.keys_in(&[t], 0.5, 1.5));
    let mut h = author_harness(doc, None);
    h.run();
    let (scroll, zoom) = {
        let a = &mut h.state_mut().author().timeline;
        (a.scroll_s, a.zoom)
    };
    let view = h.get_by_label("curve view").rect();
    let x = view.left() + chorus::studio::timeline::NAME_W + ((1.0 - scroll) as f32) * zoom;
    // HeadYaw's range fills the view (with 8 % margins and a 12 point time lane).
    let (lo, hi) = (Joint::HeadYaw.spec().min, Joint::HeadYaw.spec().max);
    let m = (hi - lo) * 0.08;
    let (top, bottom) = (view.top() + 6.0, view.bottom() - 12.0);
    let y = bottom - (((0.1 - (lo - m)) / (hi - lo + 2.0 * m)) as f32) * (bottom - top);
    let from = egui::pos2(x, y);
    h.drag_at(from);
    h.run();
    for dy in [-5.0, -15.0, -30.0] {
        h.hover_at(egui::pos2(x, y + dy));
        h.run();
    }
    h.drop_at(egui::pos2(x, y - 30.0));
    h.run();
    let k = h.state_mut().author().doc.dance().tracks[t].keys[0];
    assert!(k.v > 0.2, "the value went up: {}", k.v);
    assert_eq!(
        (k.left, k.right),
        (Tangent::Linear, Tangent::Linear),
        "no handle grabbed"
    );
}

/// Save as through the browser: the folder's dance listed, picked with a
/// click; the window's title follows the file, and it is a recent file.
#[test]
fn save_as_browses_and_the_title_follows_the_file() {
    use chorus::choreo::edit::Document;
    let dir = Scratch::new("author-browse");
    let path = dir.join("dance.ron");
    let other = dir.join("other.ron");
    Document::empty("new dance", 8.0, 4).save_as(&path).expect("save");
    Document::empty("other", 8.0, 4).save_as(&other).expect("save");
    let mut h = author_harness(Document::open(&path).expect("open"), None);
    h.run();
    assert_eq!(h.state_mut().window_title(), "dance.ron — Chorus studio");
    h.get_by_label("Save as…").click();
    h.run();
    h.get_by_label("other.ron").click();
    h.run();
    h.get_by_label("OK").click();
    h.run();
    // It is another dance's file: asked first.
    assert_eq!(h.state_mut().author().doc.path(), Some(path.as_path()));
    h.get_by_label("Write over it").click();
    h.run();
    assert_eq!(h.state_mut().author().doc.path(), Some(other.as_path()));
    h.run();
    assert_eq!(h.state_mut().window_title(), "other.ron — Chorus studio");
    assert_eq!(h.state_mut().author().recent().first(), Some(&other));
}

/// Import offers a XAR's timelines (the importer's list) and imports the
/// one picked, not only the one with the most keys.
#[test]
fn import_picks_a_timeline_of_a_xar() {
    use chorus::studio::author::PathPurpose;
    let xar = fixtures().join("nao_christmas_song.behavior.xar");
    let mut h = author_harness(chorus::choreo::edit::Document::empty("new", 8.0, 4), None);
    h.run();
    h.state_mut()
        .author()
        .ask_path(PathPurpose::Import, &xar.display().to_string());
    h.run();
    h.get_by_role_and_label(egui::accesskit::Role::ComboBox, "Timeline:")
        .click();
    h.run();
    h.get_by_label("#0 root/Hello (4.6 s, 75 keys)").click();
    h.run();
    h.get_by_label("OK").click();
    h.run();
    let d = h.state_mut().author().doc.dance().clone();
    assert_eq!((d.tracks.len(), d.key_count()), (14, 75), "Hello, not Wipe Forehead");
}

/// The pose sliders fold by body part, every joint reachable.
#[test]
fn the_pose_sliders_are_grouped_by_body_part() {
    let mut h = author_harness(long_doc(), None);
    h.run();
    // ("Head" is also the toolbar's button that stores the head.)
    for part in ["Left arm", "Right arm", "Left leg", "Right leg"] {
        h.get_by_label(part);
    }
    h.get_by_role_and_label(egui::accesskit::Role::Slider, "RElbowYaw");
    let ankle = |h: &Harness<'static, Studio>| {
        h.query_by_role_and_label(egui::accesskit::Role::Slider, "LAnkleRoll")
            .is_some()
    };
    assert!(!ankle(&h), "the legs start folded");
    // The arms folded make room for the leg in the panel's view.
    h.get_by_label("Left arm").click();
    h.get_by_label("Right arm").click();
    h.run();
    h.get_by_label("Left leg").click();
    h.run();
    assert!(ankle(&h), "unfolded");
    h.get_by_label("Left leg").click();
    h.run();
    assert!(!ankle(&h), "folded again");
}

/// The dance dialog: the open dance's length and cycles set exactly (a
/// key past the new end goes, one undo brings it back); New asks for the
/// name and frame of the new dance; a music file set there is opened: the
/// editor plays it and draws it.
#[test]
fn the_dance_dialog_sets_the_frame_and_the_music() {
    use chorus::choreo::edit::Document;
    let dir = Scratch::new("author-dance-dialog");
    let path = dir.join("dance.ron");
    long_doc().save_as(&path).expect("save");
    // Four seconds of a click track beside it.
    let rate = 22_050;
    let clicks: Vec<f32> = (0..rate * 4)
        .map(|i| if i % (rate / 2) < 40 { 0.8 } else { 0.0 })
        .collect();
    std::fs::write(dir.join("clicks.wav"), chorus::music::wav::encode(&clicks, rate as u32)).expect("wav");
    let mut h = author_harness(Document::open(&path).expect("open"), None);
    h.run();
    h.get_by_label("Dance…").click();
    h.run();
    h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "Length")
        .set_value_accesskit(30.0);
    h.run();
    h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "Cycles")
        .set_value_accesskit(15.0);
    h.run();
    h.get_by_label("1 key lies past the new end: it goes (undo brings it back)");
    let music = h.get_by_role_and_label(egui::accesskit::Role::TextInput, "Music file");
    music.focus();
    music.type_text("clicks.wav");
    h.run();
    h.get_by_label("OK").click();
    h.run();
    {
        let d = h.state_mut().author().doc.dance().clone();
        assert_eq!((d.duration_s, d.cycles, d.key_count()), (30.0, 15, 1));
        assert_eq!(d.music.map(|m| m.file), Some("clicks.wav".to_string()));
    }
    let seconds = h.state_mut().music().expect("the music").transport().duration_s();
    assert!((seconds - 4.0).abs() < 0.01, "clicks.wav opened: {seconds} s");
    h.state_mut().author().doc.undo();
    assert_eq!(h.state_mut().author().doc.dance().key_count(), 2, "undo");

    // New: a dance of its own name and frame (the changes are discarded).
    h.get_by_label("New…").click();
    h.run();
    let name = h.get_by_role_and_label(egui::accesskit::Role::TextInput, "Name");
    name.focus();
    name.type_text(" two");
    h.run();
    h.get_by_label("OK").click();
    h.run();
    h.get_by_label("Discard").click();
    h.run();
    let d = h.state_mut().author().doc.dance().clone();
    assert_eq!((d.name.as_str(), d.key_count()), ("untitled two", 0));
    assert_eq!(h.state_mut().author().doc.path(), None);
}

/// The formation editor: a place dragged in the top view stands there
/// (on the 5 cm grid), in the show saved and in the 3D view's framing.
#[test]
fn a_place_dragged_in_the_formation_stands_there() {
    let mut h = author_harness(long_doc(), None);
    h.run();
    h.get_by_label("Formation").click();
    h.run();
    let places = 8;
    let canvas = h.get_by_label("formation").rect();
    // The studio's grid of eight: two rows of four, 0.6 m apart.
    let grid = chorus::render::Formation::grid(places);
    let (lo, hi) = grid.bounds();
    let half = ((hi.x - lo.x).max(hi.y - lo.y) / 2.0 + 1.0).max(2.0);
    let scale = (canvas.height() - 24.0).min(canvas.width() - 8.0) / (2.0 * half);
    let centre = [(lo.x + hi.x) / 2.0, (lo.y + hi.y) / 2.0];
    let mid = canvas.center() - egui::vec2(0.0, 8.0);
    let screen = |x: f32, y: f32| egui::pos2(mid.x + (y - centre[1]) * scale, mid.y + (x - centre[0]) * scale);
    let p0 = grid.position(0);
    let from = screen(p0.x, p0.y);
    let to = screen(1.2, 0.0);
    h.drag_at(from);
    h.run();
    for k in 1..=4 {
        h.hover_at(from + (to - from) * (k as f32 / 4.0));
        h.run();
    }
    h.drop_at(to);
    h.run();
    let show = h.state_mut().show_file(
        std::path::Path::new("/tmp/show.ron"),
        std::path::Path::new("/tmp/dance.ron"),
    );
    assert_eq!(show.floor.len(), 1, "only the place moved is set: {:?}", show.floor);
    let (x, y) = show.floor[0];
    assert!((x - 1.2).abs() < 0.051 && y.abs() < 0.051, "place 1 at ({x}, {y})");
    assert!(((x / 0.05) - (x / 0.05).round()).abs() < 1e-3, "on the 5 cm grid: {x}");
    // The others stand where the grid put them.
    let now = chorus::render::Formation {
        places,
        floor: show.floor.iter().map(|(x, y)| [*x as f32, *y as f32]).collect(),
    };
    for i in 1..places {
        assert_eq!(now.position(i), grid.position(i), "place {}", i + 1);
    }
    // "Back to the grid" puts it back.
    h.get_by_label("Back to the grid").click();
    h.run();
    let show = h.state_mut().show_file(
        std::path::Path::new("/tmp/show.ron"),
        std::path::Path::new("/tmp/dance.ron"),
    );
    assert!(show.floor.is_empty());
}

/// "One robot" frames that robot: the camera comes close (it showed a
/// tiny distant figure), and back out with the formation.
#[test]
fn one_robot_is_framed_close() {
    let mut h = author_harness(long_doc(), None);
    h.run();
    let all = h.state_mut().camera().distance;
    h.get_by_label("One robot").click();
    h.run();
    let one = h.state_mut().camera().distance;
    assert!(one < all * 0.6, "one robot at {one} m, the formation at {all} m");
    h.get_by_label("One robot").click();
    h.run();
    assert!((h.state_mut().camera().distance - all).abs() < 1e-3);
}

/// The editor at 1280×720, the smallest size it is made for: every panel
/// in view (a snapshot to look at).
#[test]
fn author_window_at_1280_by_720() {
    use chorus::choreo::edit::Document;
    let mut doc = Document::new(dance(), None);
    let t = doc.track_of(chorus::choreo::Joint::LShoulderPitch).expect("track");
    doc.select(doc.keys_in(&[t], 1.0, 2.0));
    let mut h = studio_harness([1280.0, 720.0], move |rs| {
        let mut s = Studio::fixed(fixed_snapshot(), dance(), Box::new(|| T0))
            .with_music(paused_music())
            .with_document(doc)
            .with_gpu(Some(rs));
        s.mode = chorus::studio::Mode::Author;
        s
    });
    h.run();
    for visible in [
        "dope sheet",
        "curve view",
        "3D view",
        "Store all",
        "Validation",
        "Selected keys",
    ] {
        let r = h.get_by_label(visible).rect();
        // Its top left in the window (the time line scrolls below it).
        assert!(
            r.width() > 0.0 && r.min.x < 1240.0 && r.min.y < 700.0 && r.max.x <= 1280.0,
            "{visible}: {r:?}"
        );
    }
    h.snapshot_options("studio_author_720", &snapshot_options());
}

/// Typing a time into the inspector (as a choreographer does: click, type,
/// Enter) lands once, on Enter: one undo step, and no key passed on the
/// way is replaced (it was, at every keystroke).
#[test]
fn a_time_typed_in_the_inspector_is_one_edit() {
    use chorus::choreo::Joint;
    let mut doc = chorus::choreo::edit::Document::empty("typed", 8.0, 4);
    for t in [1.0, 2.0, 3.0] {
        doc.add_key(Joint::HeadYaw, t, 0.1 * t);
    }
    let tr = doc.track_of(Joint::HeadYaw).expect("track");
    doc.select(doc.keys_in(&[tr], 2.9, 3.1));
    let mut h = author_harness(doc, None);
    h.run();
    let field = h.get_by_role_and_label(egui::accesskit::Role::SpinButton, "time");
    field.click();
    h.run();
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    h.run();
    // Keystroke by keystroke, into the field being edited.
    for c in ["2", ".", "5"] {
        h.event(egui::Event::Text(c.into()));
        h.run();
    }
    let times = |h: &mut Harness<'static, Studio>| {
        h.state_mut().author().doc.dance().tracks[tr]
            .keys
            .iter()
            .map(|k| k.t)
            .collect::<Vec<f64>>()
    };
    assert_eq!(times(&mut h), vec![1.0, 2.0, 3.0], "nothing lands while typing");
    h.key_press(egui::Key::Enter);
    h.run();
    assert_eq!(times(&mut h), vec![1.0, 2.0, 2.5], "on Enter");
    h.state_mut().author().doc.undo();
    assert_eq!(times(&mut h), vec![1.0, 2.0, 3.0], "one undo step");
}

/// New on an untitled dance with changes: "Save" asks where, and once it
/// is saved there the new dance comes (it was dropped: the dance was saved
/// and New forgotten).
#[test]
fn new_goes_on_after_the_save_it_asked_for() {
    let dir = Scratch::new("author-after-save");
    let path = dir.join("kept.ron");
    let mut h = author_harness(long_doc(), None);
    h.run();
    h.get_by_label("New…").click();
    h.run();
    h.get_by_label("OK").click();
    h.run();
    // The Unsaved question's Save (the toolbar has one too, above it).
    h.get_all_by_label("Save")
        .max_by(|a, b| a.rect().top().total_cmp(&b.rect().top()))
        .expect("Save")
        .click();
    h.run();
    let field = h.get_by_role_and_label(egui::accesskit::Role::TextInput, "Path:");
    field.focus();
    h.run();
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    h.event(egui::Event::Text(path.display().to_string()));
    h.run();
    h.get_by_label("OK").click();
    h.run();
    let saved = choreo::load(&path).expect("the dance saved where asked");
    assert_eq!(saved.key_count(), 2, "the old dance, saved");
    let d = h.state_mut().author().doc.dance().clone();
    assert_eq!((d.name.as_str(), d.key_count()), ("untitled", 0), "then the new dance");
    assert_eq!(h.state_mut().author().doc.path(), None);
}
