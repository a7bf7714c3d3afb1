//! `chorus` (the studio), `chorus render` and `chorus adapters`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::Args;

use chorus::choreo::{self, Choreography, Sampler};
use chorus::music::playback::{decode_file, Pcm, PlaybackOptions};
use chorus::render::{self, OrbitCamera, RobotView, SceneRenderer, Target};
use chorus::studio::{Studio, StudioConfig, DEMO_DANCE};

#[derive(Args, Debug)]
pub struct StudioArgs {
    /// Connect to this quorum server instead of starting one.
    #[arg(long, conflicts_with = "listen")]
    server: Option<SocketAddr>,
    /// Where the embedded server listens (default: loopback, a port the
    /// system chooses). Fix it so that robots can be started against a
    /// known address: `--listen 0.0.0.0:7400` for robots on the network.
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// Simulated robots to start.
    #[arg(long, default_value_t = 8)]
    robots: usize,
    /// The dance (default: the demo dance).
    #[arg(long)]
    choreography: Option<PathBuf>,
    /// Initial κ of the embedded server.
    #[arg(long, default_value_t = 1.0)]
    kappa: f64,
    /// The operator token (the embedded server is started with it).
    #[arg(long, env = "CHORUS_OPERATOR_TOKEN", default_value = "studio")]
    operator_token: String,
    /// No music leader.
    #[arg(long)]
    no_leader: bool,
    /// The music: WAV, OGG Vorbis, MP3 or FLAC (default: the dance's music
    /// file, relative to the dance; the demo music with the demo dance).
    #[arg(long)]
    music: Option<PathBuf>,
    /// Never open a sound device: the music keeps time on a silent clock.
    #[arg(long)]
    silent: bool,
    /// Output latency to take away from the music's position, ms.
    #[arg(long, default_value_t = 0.0)]
    latency_ms: f64,
    /// The show key file: the embedded server requires it, and the studio's
    /// robots, leader, watcher and operator prove it.
    #[arg(long, env = "CHORUS_SHOW_KEY", value_name = "FILE")]
    show_key: Option<PathBuf>,
    /// The leader key file, which the studio's music leader proves. With an
    /// embedded server and --show-key, a fresh one is made when none is given.
    #[arg(long, env = "CHORUS_LEADER_KEY", value_name = "FILE")]
    leader_key: Option<PathBuf>,
}

impl StudioArgs {
    /// `chorus` with no subcommand: the embedded server, 8 simulated
    /// robots, the leader and the demo dance.
    pub fn default_for_quick_start() -> Self {
        Self {
            server: None,
            listen: None,
            robots: 8,
            choreography: None,
            kappa: 1.0,
            operator_token: std::env::var("CHORUS_OPERATOR_TOKEN").unwrap_or_else(|_| "studio".into()),
            no_leader: false,
            music: None,
            silent: false,
            latency_ms: 0.0,
            show_key: std::env::var_os("CHORUS_SHOW_KEY").map(PathBuf::from),
            leader_key: std::env::var_os("CHORUS_LEADER_KEY").map(PathBuf::from),
        }
    }
}

/// The studio's music: `--music`, else the dance's own file (relative to the
/// dance), else the compiled-in demo music for the demo dance. A file that
/// will not decode is a warning, not a failure: the studio opens on a
/// silent clock and says so.
fn studio_music(a: &StudioArgs, dance: &Choreography) -> Option<(Pcm, String)> {
    let path = match (&a.music, &a.choreography) {
        (Some(m), _) => Some(m.clone()),
        (None, Some(c)) => dance
            .music
            .as_ref()
            .filter(|m| !m.file.is_empty())
            .map(|m| c.parent().unwrap_or_else(|| Path::new(".")).join(&m.file)),
        (None, None) => {
            return match chorus::studio::demo_music() {
                Ok(pcm) => Some((pcm, "demo music (assets/demo.wav)".into())),
                Err(e) => {
                    tracing::warn!("the compiled-in demo music does not decode: {e}");
                    None
                }
            }
        }
    };
    let path = path?;
    match decode_file(&path) {
        Ok(pcm) => Some((pcm, path.display().to_string())),
        Err(e) => {
            tracing::warn!("{e}: the studio keeps time on a silent clock");
            None
        }
    }
}

fn dance(path: Option<&PathBuf>) -> anyhow::Result<Choreography> {
    Ok(match path {
        Some(p) => choreo::load(p)?,
        None => choreo::parse(DEMO_DANCE, "choreographies/demo.ron")?,
    })
}

pub fn studio(a: StudioArgs) -> anyhow::Result<()> {
    use chorus::bounds;
    bounds::check("--latency-ms", a.latency_ms, bounds::AUDIO_LATENCY_MS, " ms")?;
    bounds::check("--robots", a.robots as f64, bounds::LIVE_ROBOTS, "")?;
    bounds::check("--kappa", a.kappa, bounds::KAPPA, "")?;
    let dance = dance(a.choreography.as_ref())?;
    let music = studio_music(&a, &dance);
    let config = StudioConfig {
        music,
        audio: PlaybackOptions {
            latency_s: a.latency_ms / 1000.0,
            looping: true,
            silent: a.silent,
        },
        server: a.server,
        listen: a.listen,
        robots: a.robots,
        kappa: a.kappa,
        token: a.operator_token,
        dance,
        dance_path: a.choreography.clone(),
        leader: !a.no_leader,
        show_key: super::load_show_key(a.show_key.as_deref())?,
        leader_key: super::load_show_key(a.leader_key.as_deref())?,
    };
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1280.0, 760.0])
            .with_title("Chorus studio"),
        renderer: eframe::Renderer::Wgpu,
        depth_buffer: 0,
        multisampling: 0,
        ..Default::default()
    };
    let mut studio = Studio::live(config, Box::new(chorus::clock::unix_now)).context("starting the quorum")?;
    studio.author().offer_untitled_recovery();
    // The recent files and the units chosen, from the last run.
    studio.author().remember_in(chorus::studio::files::Remembered::user());
    eframe::run_native(
        "Chorus studio",
        options,
        Box::new(move |cc| Ok(Box::new(studio.with_gpu(cc.wgpu_render_state.as_ref())))),
    )
    .map_err(|e| anyhow::anyhow!("the studio window could not open ({e}); on a machine without a display, use `chorus demo` or `chorus render`"))
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The dance (default: the demo dance).
    #[arg(long)]
    choreography: Option<PathBuf>,
    /// Dance time, s.
    #[arg(long, default_value_t = 0.0)]
    time: f64,
    /// Robots in the formation (all at that time).
    #[arg(long, default_value_t = 8)]
    robots: usize,
    /// WIDTHxHEIGHT in pixels.
    #[arg(long, default_value = "1280x720")]
    size: String,
    /// Output PNG.
    #[arg(short, long)]
    output: PathBuf,
    /// Render the phase panel instead: the robots at the dance's phase at
    /// --time, or a running quorum's participants with --server.
    #[arg(long)]
    phase_circle: bool,
    /// With --phase-circle: watch this server for a second and render what it shows.
    #[arg(long, requires = "phase_circle")]
    server: Option<SocketAddr>,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size {s}: expected WIDTHxHEIGHT"))?;
    let (w, h): (u32, u32) = (
        w.trim().parse().with_context(|| format!("--size {s}: width"))?,
        h.trim().parse().with_context(|| format!("--size {s}: height"))?,
    );
    if !(1..=8192).contains(&w) || !(1..=8192).contains(&h) {
        bail!("--size {s}: each side must be 1 to 8192 pixels");
    }
    Ok((w, h))
}

pub fn render(a: RenderArgs) -> anyhow::Result<()> {
    let (w, h) = parse_size(&a.size)?;
    if !a.time.is_finite() {
        bail!("--time must be a number of seconds");
    }
    if a.robots == 0 || a.robots > 100_000 {
        bail!("--robots must be 1 to 100000");
    }
    let dance = dance(a.choreography.as_ref())?;
    if a.phase_circle {
        return render_phase_circle(&a, &dance, (w, h));
    }
    let sampler = Sampler::new(&dance);
    let mut pose = sampler.pose(a.time);
    for v in pose.iter_mut() {
        if !v.is_finite() {
            *v = 0.0;
        }
    }
    let robots: Vec<RobotView> = (0..a.robots)
        .map(|place| RobotView {
            pose,
            place,
            dim: false,
            fall: 0.0,
        })
        .collect();
    let gpu = render::Headless::new()?;
    tracing::info!(adapter = %gpu.adapter, "rendering");
    let mut renderer = SceneRenderer::new(&gpu.device);
    let target = Target::new(&gpu.device, w, h);
    let pixels = render::render_rgba(&gpu, &mut renderer, &target, &OrbitCamera::framing(a.robots), &robots)?;
    let png = chorus::plot::encode_png(&pixels, w, h, 4).context("encoding the PNG")?;
    chorus::fsutil::write_atomic(&a.output, &png).with_context(|| format!("writing {}", a.output.display()))?;
    outln!(
        "wrote {} ({w}x{h}, {} robots, t = {} s) on {}",
        a.output.display(),
        a.robots,
        a.time,
        gpu.adapter
    );
    Ok(())
}

fn render_phase_circle(a: &RenderArgs, dance: &Choreography, (w, h): (u32, u32)) -> anyhow::Result<()> {
    use chorus::protocol::{Drives, PeerMsg, Role, StateMsg};
    use chorus::studio::phase;
    let omega = std::f64::consts::TAU / dance.period_s();
    let now = chorus::clock::unix_now();
    let sightings: Vec<phase::Sighting> = match a.server {
        Some(addr) => {
            let watcher = chorus::live::Watcher::start(addr, "render", None)?;
            std::thread::sleep(std::time::Duration::from_millis(1000));
            let snap = watcher.snapshot();
            if !snap.connected && snap.peers.is_empty() {
                bail!("could not watch the server at {addr}");
            }
            let broadcast_time = snap.mean.map(|m| m.time);
            snap.peers
                .into_iter()
                .map(|peer| phase::Sighting {
                    peer,
                    received_at: snap.received_at,
                    broadcast_time,
                })
                .collect()
        }
        None => {
            // Every robot at the dance's phase at --time, as if in sync.
            let phi = std::f64::consts::TAU * (a.time / dance.period_s()).fract();
            (0..a.robots)
                .map(|i| {
                    let state = StateMsg {
                        time: now,
                        x: phi.cos(),
                        dx: -omega * phi.sin(),
                        y: phi.sin(),
                        dy: omega * phi.cos(),
                    };
                    let peer = PeerMsg {
                        id: i as u64 + 1,
                        name: format!("sim{}", i + 1),
                        role: Role::Robot,
                        drives: Drives::Sim,
                        age_s: 0.0,
                        state,
                        clock: None,
                    };
                    phase::Sighting {
                        peer,
                        received_at: now,
                        broadcast_time: None,
                    }
                })
                .collect()
        }
    };
    let (list, _, mean) = phase::participants(&sightings, now, now, omega);
    let gpu = render::Headless::new()?;
    let size = (w.min(h) as f32 * 0.8).max(40.0);
    let pixels = chorus::studio::offscreen::render_ui(&gpu, w, h, |ui| {
        ui.heading("Phases");
        phase::circle(ui, &list, mean, size.min(h as f32 * 0.5));
        phase::table(ui, &list);
    })?;
    let png = chorus::plot::encode_png(&pixels, w, h, 4).context("encoding the PNG")?;
    chorus::fsutil::write_atomic(&a.output, &png).with_context(|| format!("writing {}", a.output.display()))?;
    outln!(
        "wrote {} (phase panel; participants: {}) on {}",
        a.output.display(),
        list.len(),
        gpu.adapter
    );
    Ok(())
}

pub fn adapters() -> anyhow::Result<()> {
    let list = render::adapters();
    if list.is_empty() {
        bail!("wgpu finds no adapter: install Mesa's software drivers (mesa-vulkan-drivers) or a GPU driver");
    }
    for a in list {
        outln!("{a}");
    }
    Ok(())
}
