//! Command-line parsing and the commands' glue.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context as _};
use clap::{Args, Parser, Subcommand};

/// `println!` for what a command prints as its output: a reader that closed
/// the pipe (`chorus check … | head`) ends the process as it would any Unix
/// tool (exit status 141, as SIGPIPE gives), not with a panic; any other
/// error writing is said on stderr.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_out(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!`, as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_out(format_args!($($arg)*))
    };
}

/// Writes a command's output to stdout; see [`outln!`].
pub(crate) fn write_out(args: std::fmt::Arguments<'_>) {
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout.write_fmt(args).and_then(|()| stdout.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(141);
        }
        eprintln!("chorus: writing the output: {e}");
    }
}

mod bench;
mod bench_zenoh;
mod choreo;
mod music;
#[cfg(feature = "studio")]
mod studio;
mod swarm;

use chorus::analysis;
use chorus::protocol::{Drives, Message};
use chorus::quorum::{self, ServerConfig};
use chorus::robot::naoqi::NaoqiSink;
use chorus::robot::sink::{CommandSink, TraceSink};
use chorus::robot::{self, trace::read_trace, Dancer, RobotConfig};
use chorus::sync::{Integrator, Prediction};

/// Synchronization runtime and choreography studio for a swarm of NAO robots.
#[derive(Parser, Debug)]
#[command(name = "chorus", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The quorum server: broadcasts the group mean to every robot.
    Server(ServerArgs),
    /// One robot agent: an oscillator coupled through the quorum server.
    Robot(RobotArgs),
    /// A Zenoh router for a show on Zenoh (the build needs `--features
    /// zenoh`): it routes the show's states and means between the robots,
    /// quorum nodes and routers that connect to it.
    Router(RouterArgs),
    /// A headless demo: an embedded server, simulated robots at scattered
    /// phases, and the group's phase spread printed as it converges.
    Demo(DemoArgs),
    /// Set the coupling strength κ on a running server (operator).
    Kappa(KappaArgs),
    /// Stop a running server (operator).
    Stop(OperatorArgs),
    /// Emergency stop (operator): every robot of the show goes to its safe
    /// rest at once, and so does any that joins, until `chorus release`.
    Estop(OperatorArgs),
    /// Release an emergency stop (operator): robots may join and dance again.
    Release(OperatorArgs),
    /// Ask a robot to show itself (operator): a NAO blinks its eyes for 3 s.
    Identify(IdentifyArgs),
    /// Cue the show (operator): `arm` (every robot to the dance's first
    /// pose), `start` (the dance for everyone, `--in` seconds from now on
    /// the server's clock, at the group's next cycle start), `end`.
    Cue(CueArgs),
    /// How synchronized a set of robot traces was.
    Analyze(AnalyzeArgs),
    /// Simulate the whole swarm in virtual time over a simulated network.
    Swarm(swarm::SwarmArgs),
    /// Run the swarm lab over a range of latencies, once per prediction.
    Sweep(swarm::SweepArgs),
    /// Measure the running system (hostile load on a server).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// The studio (what `chorus` alone opens): an embedded server, simulated
    /// robots, the demo dance, the 3D view, the phases and the operator.
    #[cfg(feature = "studio")]
    Studio(studio::StudioArgs),
    /// Render the 3D view offscreen to a PNG (no window).
    #[cfg(feature = "studio")]
    Render(studio::RenderArgs),
    /// List the GPU adapters wgpu finds (software ones included).
    #[cfg(feature = "studio")]
    Adapters,
    /// Validate a choreography: errors and warnings, exit status 1 on errors.
    Check(choreo::CheckArgs),
    /// Print a choreography's pose at times or at an oscillator phase (JSON).
    Sample(choreo::SampleArgs),
    /// Import a Choregraphe behavior.xar, .crg or Python export.
    Import(choreo::ImportArgs),
    /// Export a choreography as Choregraphe's Python bezier form.
    Export(choreo::ExportArgs),
    /// The tempo (BPM) and the beat times of a WAV file.
    Tempo(music::TempoArgs),
    /// The music as the leader: plays a file (or keeps its time silently)
    /// and leads the quorum with its phase, 2π·position/T.
    Leader(music::LeaderArgs),
    /// Write the demo music (assets/demo.wav is made by this).
    #[command(hide = true)]
    MakeDemoMusic {
        /// Output WAV file.
        output: PathBuf,
    },
    /// Write the demo dance (choreographies/demo.ron is made by this).
    #[command(hide = true)]
    MakeDemoDance {
        /// Output file.
        output: PathBuf,
    },
}

#[derive(Args, Debug)]
struct ServerArgs {
    /// Address to listen on (port 0 picks a free one; the address is printed).
    #[arg(long, default_value = "127.0.0.1:7400")]
    listen: String,
    /// Initial coupling strength κ.
    #[arg(long, default_value_t = 1.0)]
    kappa: f64,
    /// Broadcasts per second.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// A state older than this many seconds stops counting, plus twice the
    /// shortest round trip its robot reports (none: a version-1 robot).
    #[arg(long, default_value_t = 1.0)]
    stale: f64,
    /// A robot not heard from for this many seconds leaves the mean, plus
    /// half the shortest round trip it reports.
    #[arg(long, default_value_t = chorus::quorum::DEFAULT_SILENCE_S)]
    silence: f64,
    /// Token that operator commands (κ, stop) must carry; without one they are refused.
    #[arg(long, env = "CHORUS_OPERATOR_TOKEN", hide_env_values = true)]
    operator_token: Option<String>,
    /// How states are carried to the broadcast time: rotation (along the
    /// limit cycle, exact on it, at any delay), linear (the paper's) or none.
    #[arg(long, default_value = "rotation")]
    prediction: Prediction,
    /// Connections held at most.
    #[arg(long, default_value_t = 16_384)]
    max_connections: usize,
    /// The show key (a file of at least 16 bytes): only participants that
    /// prove they hold it take part. Without one the server runs open.
    #[arg(long, env = "CHORUS_SHOW_KEY", value_name = "FILE")]
    show_key: Option<PathBuf>,
    /// With --show-key, let connections without the key watch (never send).
    #[arg(long, requires = "show_key")]
    allow_observers: bool,
    /// The leader key (a file of at least 16 bytes, not the show key): the
    /// leader proves it. With --show-key and no leader key, nobody may lead.
    #[arg(long, env = "CHORUS_LEADER_KEY", value_name = "FILE")]
    leader_key: Option<PathBuf>,
    /// Average every fresh state alike, as the paper does, instead of
    /// leaving out those far from the rest (one participant's lie then
    /// moves the whole group).
    #[arg(long)]
    paper_mean: bool,
    /// An IPv4 multicast group, GROUP:PORT (e.g. 239.255.70.1:47001), that
    /// each broadcast also goes to, once a tick, for the robots that ask
    /// for their means so: a venue's network then carries one mean for
    /// all of them instead of one each (docs/protocol.md, multicast).
    #[arg(long, value_name = "GROUP:PORT", value_parser = multicast_group)]
    multicast: Option<std::net::SocketAddrV4>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Args, Debug)]
struct RouterArgs {
    /// An endpoint to listen on (tcp/HOST:PORT), repeatable.
    #[arg(long, value_name = "ENDPOINT", required = true)]
    listen: Vec<String>,
    /// Another router to connect to (tcp/HOST:PORT), repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Seconds to run (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
}

/// `chorus router`: a Zenoh session in router mode until Ctrl-C or its
/// duration.
fn router(a: RouterArgs, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let config = chorus::quorum::zenoh::ZenohConfig {
        show: "router".into(),
        connect: a.connect,
        listen: a.listen,
        scouting: false,
        mode: chorus::quorum::zenoh::ZenohMode::Router,
    };
    let until = a
        .duration
        .map(|d| positive("--duration", d))
        .transpose()?
        .map(|d| std::time::Instant::now() + Duration::from_secs_f64(d));
    chorus::quorum::zenoh::run_router(&config, || {
        stop.load(Ordering::Relaxed) || until.is_some_and(|u| std::time::Instant::now() >= u)
    })?;
    Ok(())
}

/// A show on Zenoh (`quorum::zenoh`; the build needs `--features zenoh`).
#[derive(Args, Debug, Clone)]
struct ZenohArgs {
    /// On Zenoh: a server is also a quorum node of the show (it hears the
    /// states there and puts its means there, and its own connections'
    /// states too); a robot puts its states there and takes the freshest
    /// node's mean, instead of --server.
    #[arg(long)]
    zenoh: bool,
    /// The show's name on Zenoh: its keys are chorus/SHOW/state/NAME and
    /// chorus/SHOW/mean/NODE.
    #[arg(long, value_name = "SHOW", default_value = "show")]
    zenoh_show: String,
    /// A Zenoh endpoint to connect to (a router or a peer:
    /// tcp/HOST:PORT), repeatable; with none, peers are found by Zenoh's
    /// multicast scouting on the local network.
    #[arg(long, value_name = "ENDPOINT")]
    zenoh_connect: Vec<String>,
    /// A Zenoh endpoint to listen on for peers (tcp/HOST:PORT), repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    zenoh_listen: Vec<String>,
    /// How it joins the Zenoh network: `peer` (to routers and, directly,
    /// to the peers it learns of) or `client` (through the one router it
    /// connects to).
    #[arg(long, value_enum, default_value = "peer")]
    zenoh_mode: chorus::quorum::zenoh::ZenohMode,
    /// A robot on Zenoh is also a quorum node of its show (it hears the
    /// states and puts means, as a `chorus server --zenoh` does): with one
    /// in every robot, the show needs no server at all.
    #[arg(long, requires = "zenoh")]
    zenoh_node: bool,
}

impl ZenohArgs {
    fn config(&self) -> Option<chorus::quorum::zenoh::ZenohConfig> {
        self.zenoh.then(|| chorus::quorum::zenoh::ZenohConfig {
            show: self.zenoh_show.clone(),
            connect: self.zenoh_connect.clone(),
            listen: self.zenoh_listen.clone(),
            scouting: self.zenoh_connect.is_empty(),
            mode: self.zenoh_mode,
        })
    }
}

#[derive(Args, Debug)]
struct RobotArgs {
    /// The quorum server.
    #[arg(long, default_value = "127.0.0.1:7400")]
    server: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Oscillator period T in seconds (default: the choreography's, else 2).
    #[arg(long)]
    period: Option<f64>,
    /// Dance this choreography: every loop, the pose 150 ms ahead goes to the sink.
    #[arg(long)]
    choreography: Option<PathBuf>,
    /// Where the joint commands go: `trace FILE` (CSV: time, joint, angle,
    /// duration) or `naoqi` (a NAO, with --nao). Default with a
    /// choreography: none (the oscillator only).
    #[arg(long, num_args = 1..=2, value_names = ["KIND", "FILE"])]
    sink: Vec<String>,
    /// The NAO for `--sink naoqi`: tcp://HOST:9559.
    #[arg(long)]
    nao: Option<String>,
    /// The Python 3 with libqi's `qi` package, for `--sink naoqi`.
    #[arg(long, env = "CHORUS_PYTHON", default_value = "python3")]
    python: String,
    /// Name announced to the server (1 to 32 of A-Z a-z 0-9 _ . -).
    #[arg(long, default_value = "robot")]
    name: String,
    /// Run as the leader: share the state, never be pulled.
    #[arg(long)]
    leader: bool,
    /// Phase to start at (radians) when there is no group to join, or at once with --no-join.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    initial_phase: f64,
    /// Start at --initial-phase at once instead of joining through the paper's initialization.
    #[arg(long)]
    no_join: bool,
    /// States sent per second.
    #[arg(long, default_value_t = 50.0)]
    send_rate: f64,
    /// Oscillator loop iterations per second.
    #[arg(long, default_value_t = 100.0)]
    loop_rate: f64,
    /// With no answer for this many seconds, plus half the shortest round
    /// trip its pings measure, the robot runs free.
    #[arg(long, default_value_t = chorus::quorum::DEFAULT_SILENCE_S)]
    silence: f64,
    /// A mean older than this many seconds, plus twice the shortest round
    /// trip its pings measure, is ignored.
    #[arg(long, default_value_t = 1.0)]
    stale: f64,
    /// Write a CSV row per oscillator step to this file.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Integrator: euler (the paper) or stable.
    #[arg(long, default_value = "stable")]
    integrator: Integrator,
    /// How the mean is carried to the state's time: rotation (along the
    /// limit cycle, exact on it, at any delay), linear (the paper's) or none.
    #[arg(long, default_value = "rotation")]
    prediction: Prediction,
    /// Stamp states with this machine's clock instead of the server's as
    /// measured with ping/pong: for a venue whose clocks NTP already keeps
    /// together (the estimate's own error costs spread on a jittery Wi-Fi).
    /// The offset is still measured and logged.
    #[arg(long)]
    no_clock_sync: bool,
    /// The show key file, to be admitted as a robot by a server that has one.
    #[arg(long, env = "CHORUS_SHOW_KEY", value_name = "FILE")]
    show_key: Option<PathBuf>,
    /// With --leader, the leader key file, to be admitted as the leader.
    #[arg(long, env = "CHORUS_LEADER_KEY", value_name = "FILE")]
    leader_key: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct DemoArgs {
    /// Number of simulated robots.
    #[arg(long, default_value_t = 8)]
    robots: usize,
    /// Oscillator period T in seconds.
    #[arg(long, default_value_t = 2.0)]
    period: f64,
    /// Coupling strength κ.
    #[arg(long, default_value_t = 1.0)]
    kappa: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
}

#[derive(Args, Debug)]
struct OperatorArgs {
    /// The quorum server.
    #[arg(long, default_value = "127.0.0.1:7400")]
    server: String,
    /// The server's operator token.
    #[arg(long, env = "CHORUS_OPERATOR_TOKEN", hide_env_values = true)]
    operator_token: String,
    /// The show key file, for a server that has one.
    #[arg(long, env = "CHORUS_SHOW_KEY", value_name = "FILE")]
    show_key: Option<PathBuf>,
    /// The name this operator says hello with (the server logs it, and
    /// tells every robot who stopped the show).
    #[arg(long, default_value = "operator")]
    name: String,
}

#[derive(Args, Debug)]
struct IdentifyArgs {
    /// The robot's name (its hello's).
    robot: String,
    #[command(flatten)]
    operator: OperatorArgs,
}

#[derive(Args, Debug)]
struct CueArgs {
    /// arm, start or end.
    #[arg(value_enum)]
    cue: CueWord,
    /// For start: seconds from now (the server's clock, as its broadcast
    /// tells it), the countdown.
    #[arg(long = "in", default_value_t = 5.0)]
    in_s: f64,
    #[command(flatten)]
    operator: OperatorArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum CueWord {
    Arm,
    Start,
    End,
}

#[derive(Args, Debug)]
struct KappaArgs {
    /// New coupling strength (0 to 1000).
    kappa: f64,
    #[command(flatten)]
    operator: OperatorArgs,
}

#[derive(Args, Debug)]
struct AnalyzeArgs {
    /// Oscillator period T in seconds (for milliseconds and tempo).
    #[arg(long, default_value_t = 2.0)]
    period: f64,
    /// Converged when the widest phase gap stays under this many milliseconds…
    #[arg(long, default_value_t = 10.0)]
    epsilon_ms: f64,
    /// …for at least this many seconds, to the end of the traces.
    #[arg(long, default_value_t = chorus::analysis::DEFAULT_HOLD_S)]
    hold: f64,
    /// Robot trace files (CSV from `chorus robot --trace`).
    #[arg(required = true)]
    traces: Vec<PathBuf>,
}

/// What a normal run logs (`RUST_LOG` replaces it): our own information,
/// and from the libraries below only what a user can act on. winit warns
/// about a virtual display's settings (Xvfb has no XSETTINGS and a 0 mm
/// screen), egui-wgpu lists the adapters and warns of a software renderer
/// (the only one there is here), the audio decoders note every tag they
/// skip.
/// The studio's own window says what its simulated robots do, so its
/// terminal keeps to warnings, and to the studio's and the music's news.
fn default_log_filter(command: &Option<Command>) -> String {
    const LIBRARIES: &str = "winit=error,egui_wgpu=error,wgpu_hal=warn,symphonia=warn,symphonia_format_ogg=warn";
    #[cfg(feature = "studio")]
    if matches!(command, None | Some(Command::Studio(_))) {
        return format!("warn,chorus::studio=info,chorus::music=info,{LIBRARIES}");
    }
    #[cfg(not(feature = "studio"))]
    let _ = command;
    format!("info,{LIBRARIES}")
}

/// Mesa's Vulkan device-select layer, loaded into every Vulkan program,
/// asks Wayland which GPU drives the display; with no `XDG_RUNTIME_DIR`
/// (no desktop session: a server, CI, Xvfb) libwayland prints "error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment." on each
/// adapter enumeration. There is no Wayland display to ask then, so the
/// layer is switched off by its own environment switch. Runs first in
/// `main`, before any thread exists, as changing the environment must.
fn quiet_vulkan_layer() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
}

/// Parses the command line and runs the command.
pub fn main() -> ExitCode {
    quiet_vulkan_layer();
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_log_filter(&cli.command))),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = match cli.command {
        Some(Command::Server(a)) => server(a),
        Some(Command::Robot(a)) => robot_cmd(a),
        Some(Command::Demo(a)) => demo(a),
        #[cfg(feature = "studio")]
        None => studio::studio(studio::StudioArgs::default_for_quick_start()),
        #[cfg(not(feature = "studio"))]
        None => demo(DemoArgs {
            robots: 8,
            period: 2.0,
            kappa: 1.0,
            duration: None,
        }),
        #[cfg(feature = "studio")]
        Some(Command::Studio(a)) => studio::studio(a),
        #[cfg(feature = "studio")]
        Some(Command::Render(a)) => studio::render(a),
        #[cfg(feature = "studio")]
        Some(Command::Adapters) => studio::adapters(),
        Some(Command::Kappa(a)) => chorus::bounds::check("κ", a.kappa, chorus::bounds::KAPPA, "")
            .map_err(Into::into)
            .and_then(|kappa| {
                operator(
                    &a.operator,
                    Message::SetKappa {
                        token: a.operator.operator_token.clone(),
                        kappa,
                    },
                )
            }),
        Some(Command::Stop(a)) => operator(
            &a,
            Message::Stop {
                token: a.operator_token.clone(),
            },
        ),
        Some(Command::Estop(a)) => operator(
            &a,
            Message::EStop {
                token: a.operator_token.clone(),
            },
        ),
        Some(Command::Release(a)) => operator(
            &a,
            Message::Release {
                token: a.operator_token.clone(),
            },
        ),
        Some(Command::Cue(a)) => cue(&a),
        Some(Command::Identify(a)) => operator(
            &a.operator,
            Message::Identify {
                token: a.operator.operator_token.clone(),
                name: a.robot.clone(),
            },
        ),
        Some(Command::Analyze(a)) => analyze(a),
        Some(Command::Swarm(a)) => swarm::swarm(a),
        Some(Command::Sweep(a)) => swarm::sweep(a),
        Some(Command::Bench(c)) => bench::bench(c),
        Some(Command::Router(a)) => router(a, stop_on_ctrl_c()),
        Some(Command::Check(a)) => match choreo::check(a) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::FAILURE,
            Err(e) => Err(e),
        },
        Some(Command::Sample(a)) => choreo::sample(a),
        Some(Command::Import(a)) => choreo::import(a),
        Some(Command::Export(a)) => choreo::export(a),
        Some(Command::MakeDemoDance { output }) => choreo::make_demo_dance(output),
        Some(Command::Tempo(a)) => music::tempo(a),
        Some(Command::Leader(a)) => music::leader(a, stop_on_ctrl_c()),
        Some(Command::MakeDemoMusic { output }) => music::make_demo_music(output),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("chorus: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, `: `-separated, each cause left out where the
/// message before already says it (our errors name their source's text, as
/// in `demo.ron: No such file or directory (os error 2)`).
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let said = cause.to_string();
        if text.contains(&said) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&said);
    }
    text
}

pub(crate) fn positive(name: &str, v: f64) -> anyhow::Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        bail!("{name} must be a positive number, got {v}")
    }
}

/// `--multicast`'s GROUP:PORT: an IPv4 multicast address and a port.
fn multicast_group(text: &str) -> Result<std::net::SocketAddrV4, String> {
    let group: std::net::SocketAddrV4 = text
        .parse()
        .map_err(|_| format!("`{text}` is not GROUP:PORT (an IPv4 address and a port)"))?;
    if !group.ip().is_multicast() {
        return Err(format!("{} is not a multicast group (224.0.0.0/4)", group.ip()));
    }
    if group.port() == 0 {
        return Err("the group's port must be 1 to 65535".into());
    }
    Ok(group)
}

fn server_config(a: &ServerArgs) -> anyhow::Result<ServerConfig> {
    if let Some(t) = &a.operator_token {
        if Message::parse(format!("stop:{t}").as_bytes()).is_err() {
            bail!("the operator token must be 1 to 64 printable characters without ':' or ';'");
        }
    }
    let config = ServerConfig {
        kappa: a.kappa,
        rate_hz: a.rate,
        stale_s: a.stale,
        silence_s: a.silence,
        operator_token: a.operator_token.clone(),
        prediction: a.prediction,
        max_connections: a.max_connections.max(1),
        show_key: load_show_key(a.show_key.as_deref())?,
        leader_key: load_show_key(a.leader_key.as_deref())?,
        allow_observers: a.allow_observers,
        mean_rule: if a.paper_mean {
            chorus::sync::MeanRule::Paper
        } else {
            chorus::sync::MeanRule::Robust
        },
        multicast: a.multicast,
        zenoh: a.zenoh.config(),
    };
    if let (Some(s), Some(l)) = (&config.show_key, &config.leader_key) {
        if s == l {
            bail!("--leader-key is the show key: every robot could lead; give the leader a key of its own");
        }
    }
    config.validate()?;
    config.check_zenoh()?;
    Ok(config)
}

fn server(a: ServerArgs) -> anyhow::Result<()> {
    let config = server_config(&a)?;
    let rt = tokio::runtime::Runtime::new().context("starting the runtime")?;
    rt.block_on(async {
        let listener = quorum::Listeners::bind(&a.listen)
            .await
            .with_context(|| format!("listening on {}", a.listen))?;
        let addr = listener.local_addr()?;
        outln!("listening on {addr}");
        std::io::stdout().flush()?;
        tracing::info!(%addr, kappa = config.kappa, rate_hz = config.rate_hz, "quorum server up");
        match (&config.show_key, config.allow_observers) {
            (None, _) => tracing::warn!(
                "running open (no --show-key): anyone who reaches this port can join, steer the mean and set its cycle"
            ),
            (Some(_), true) => tracing::info!("admission by show key; observers without it may watch"),
            (Some(_), false) => tracing::info!("admission by show key; nobody without it may even watch"),
        }
        match (&config.show_key, &config.leader_key) {
            (_, Some(_)) => tracing::info!("the leader must prove the leader key"),
            (Some(_), None) => tracing::info!("no --leader-key: nobody may lead this show"),
            (None, None) => tracing::warn!("no --leader-key: anyone may say hello as the leader and be followed"),
        }
        let ctrl_c = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        quorum::run(listener, config, ctrl_c).await?;
        Ok(())
    })
}

/// The show key in `path`, if one is given.
pub(crate) fn load_show_key(path: Option<&std::path::Path>) -> anyhow::Result<Option<chorus::protocol::auth::ShowKey>> {
    path.map(chorus::protocol::auth::ShowKey::from_file)
        .transpose()
        .map_err(Into::into)
}

/// A stop flag that Ctrl-C sets.
fn stop_on_ctrl_c() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let spawned = std::thread::Builder::new().name("chorus-signal".into()).spawn(move || {
        if let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() {
            rt.block_on(async {
                let _ = tokio::signal::ctrl_c().await;
            });
            flag.store(true, Ordering::Relaxed);
        }
    });
    if let Err(e) = spawned {
        tracing::warn!("Ctrl-C will not stop cleanly: {e}");
    }
    stop
}

fn robot_cmd(a: RobotArgs) -> anyhow::Result<()> {
    if Message::parse(format!("hello:{}:robot:none", a.name).as_bytes()).is_err() {
        bail!("--name must be 1 to 32 of A-Z a-z 0-9 _ . -, got `{}`", a.name);
    }
    if !a.initial_phase.is_finite() {
        bail!("--initial-phase must be a finite number of radians");
    }
    let dance = a.choreography.as_ref().map(|p| chorus::choreo::load(p)).transpose()?;
    if let (Some(d), Some(path)) = (&dance, &a.choreography) {
        refuse_a_broken_dance(d, path)?;
    }
    let period = match (a.period, &dance) {
        (Some(p), _) => p,
        (None, Some(d)) => d.period_s(),
        (None, None) => 2.0,
    };
    let sink: Option<(Drives, Box<dyn CommandSink>)> = match a.sink.first().map(String::as_str) {
        None => None,
        Some("trace") => {
            let file = a
                .sink
                .get(1)
                .context("--sink trace needs a FILE: --sink trace commands.csv")?;
            Some((Drives::Trace, Box::new(TraceSink::create(Path::new(file))?)))
        }
        Some("naoqi") => {
            if a.sink.len() > 1 {
                bail!("--sink naoqi takes no file; give the robot with --nao tcp://HOST:9559");
            }
            let url = a.nao.as_deref().context("--sink naoqi needs --nao tcp://HOST:9559")?;
            Some((Drives::Nao, Box::new(NaoqiSink::start(url, &a.python)?)))
        }
        Some(other) => bail!("--sink {other}: expected `trace FILE` or `naoqi`"),
    };
    if sink.is_some() && dance.is_none() {
        bail!("--sink needs --choreography: the dance is what it commands");
    }
    let drives = match &sink {
        Some((d, _)) => *d,
        None if a.trace.is_some() => Drives::Trace,
        None => Drives::None,
    };
    let config = RobotConfig {
        server: a.server,
        name: a.name,
        period_s: period,
        leader: a.leader,
        initial_phase: a.initial_phase,
        join: !a.no_join,
        send_rate_hz: a.send_rate,
        loop_rate_hz: a.loop_rate,
        stale_s: a.stale,
        silence_s: a.silence,
        drives,
        trace: a.trace,
        duration_s: a.duration.map(|d| positive("--duration", d)).transpose()?,
        integrator: a.integrator,
        prediction: a.prediction,
        join_wait_s: 2.0,
        clock_sync: !a.no_clock_sync,
        show_key: load_show_key(a.show_key.as_deref())?,
        leader_key: load_show_key(a.leader_key.as_deref())?,
        zenoh: a.zenoh.config(),
    };
    config.validate()?;
    config.check_zenoh()?;
    // The quorum node inside this robot: a server of the show's keys only
    // (its TCP port on loopback, unused), stopped with the robot.
    let _node = match (&config.zenoh, a.zenoh.zenoh_node) {
        (Some(z), true) => Some(
            chorus::live::EmbeddedServer::start(chorus::quorum::ServerConfig {
                zenoh: Some(z.clone()),
                ..chorus::quorum::ServerConfig::default()
            })
            .context("starting the quorum node")?,
        ),
        _ => None,
    };
    let summary = match (dance, sink) {
        (Some(dance), Some((_, sink))) => {
            // Validated already, with the file's name (refuse_a_broken_dance).
            let dancer = Dancer::new(&dance, sink)?;
            robot::run_dancing(config, stop_on_ctrl_c(), dancer)?
        }
        (Some(dance), None) => {
            tracing::info!("no --sink: the oscillator runs, no joint is commanded");
            let _ = dance;
            robot::run(config, stop_on_ctrl_c())?
        }
        _ => robot::run(config, stop_on_ctrl_c())?,
    };
    tracing::info!(?summary, "robot stopped");
    Ok(())
}

fn operator(a: &OperatorArgs, message: Message) -> anyhow::Result<()> {
    operator_with(a, &|_| message.clone())
}

/// Sends the operator command made from the server's time (as its first
/// broadcast tells it) and prints the server's `ok`, or fails with its error.
fn operator_with(a: &OperatorArgs, make: &dyn Fn(f64) -> Message) -> anyhow::Result<()> {
    use std::net::ToSocketAddrs as _;
    let server = a
        .server
        .to_socket_addrs()
        .with_context(|| format!("resolving {}", a.server))?
        .next()
        .with_context(|| format!("{} names no address", a.server))?;
    let key = load_show_key(a.show_key.as_deref())?;
    match chorus::live::operator_command_with(server, &a.name, make, key.as_ref()) {
        Ok(what) => {
            outln!("ok: {what}");
            Ok(())
        }
        Err(why) => bail!("{}: {why}", a.server),
    }
}

fn cue(a: &CueArgs) -> anyhow::Result<()> {
    use chorus::protocol::Cue;
    let in_s = chorus::bounds::check("--in", a.in_s, 0.0..=3600.0, "s")?;
    let (word, token) = (a.cue, a.operator.operator_token.clone());
    operator_with(&a.operator, &move |server_now| Message::Cue {
        token: token.clone(),
        cue: match word {
            CueWord::Arm => Cue::Arm,
            CueWord::Start => Cue::Start(server_now + in_s),
            CueWord::End => Cue::End,
        },
    })
}

/// A robot dances only what validates: a key that is not finite, a curve
/// past a joint's limits or any other error stops it before it moves, with
/// the errors (the first five; `chorus check` lists them all). Warnings (a
/// curve faster than a joint's motor) are logged: the NAO will lag there.
fn refuse_a_broken_dance(dance: &chorus::choreo::Choreography, path: &Path) -> anyhow::Result<()> {
    use chorus::choreo::Severity;
    let findings = chorus::choreo::validate(dance);
    let errors: Vec<String> = findings
        .iter()
        .filter(|f| f.severity == Severity::Error)
        .map(|f| format!("  {f}"))
        .collect();
    if !errors.is_empty() {
        bail!(
            "{}: {} errors, the robot does not dance it (`chorus check {}` lists them all):\n{}",
            path.display(),
            errors.len(),
            path.display(),
            errors[..errors.len().min(5)].join("\n")
        );
    }
    for f in findings.iter().filter(|f| f.severity == Severity::Warning) {
        tracing::warn!("{}: {f}", path.display());
    }
    Ok(())
}

fn analyze(a: AnalyzeArgs) -> anyhow::Result<()> {
    let omega = std::f64::consts::TAU / positive("--period", a.period)?;
    let mut traces = Vec::new();
    for p in &a.traces {
        let rows = read_trace(p)?;
        if rows.len() < 2 {
            bail!("{}: fewer than two rows", p.display());
        }
        traces.push(rows);
    }
    let from = traces.iter().map(|r| r[0].time).fold(f64::NEG_INFINITY, f64::max);
    let to = traces.iter().map(|r| r[r.len() - 1].time).fold(f64::INFINITY, f64::min);
    if to.is_nan() || from.is_nan() || to <= from {
        bail!("the traces do not overlap in time");
    }
    let refs: Vec<&[_]> = traces.iter().map(|t| t.as_slice()).collect();
    let samples = analysis::timeline(&refs, from, to, 0.01, omega, refs.len());
    outln!("robots: {}   common span: {:.2} s", refs.len(), to - from);
    chorus::bounds::check("--hold", a.hold, 0.0..=1e6, " s")?;
    match analysis::convergence_time(&samples, a.epsilon_ms, a.hold) {
        Some(t) => outln!(
            "converged (widest gap < {} ms, held ≥ {} s) after {:.3} s",
            a.epsilon_ms,
            a.hold,
            t - from
        ),
        None => outln!("not converged (widest gap < {} ms, held ≥ {} s)", a.epsilon_ms, a.hold),
    }
    let half = from + (to - from) / 2.0;
    let last_half: Vec<_> = samples.iter().copied().filter(|s| s.t >= half).collect();
    if let Some((rms, max)) = analysis::steady_spread_ms(&last_half) {
        outln!("steady spread over the last half: rms {rms:.3} ms, max {max:.3} ms");
    }
    let tempo: Vec<f64> = refs
        .iter()
        .filter_map(|r| analysis::tempo_error_percent(r, half, to, omega))
        .collect();
    if !tempo.is_empty() {
        outln!(
            "tempo error over the last half: {:+.4} %",
            tempo.iter().sum::<f64>() / tempo.len() as f64
        );
    }
    Ok(())
}

fn demo(a: DemoArgs) -> anyhow::Result<()> {
    use chorus::bounds;
    use chorus::live::{EmbeddedServer, SimRobot, Watcher};
    let period = bounds::check("--period", a.period, bounds::PERIOD_S, " s")?;
    bounds::check("--kappa", a.kappa, bounds::KAPPA, "")?;
    bounds::check("--robots", a.robots as f64, 1.0..=*bounds::LIVE_ROBOTS.end(), "")?;
    let stop = stop_on_ctrl_c();
    let server = EmbeddedServer::start(ServerConfig {
        kappa: a.kappa,
        ..ServerConfig::default()
    })
    .context("starting the embedded server")?;
    let addr = server.addr;
    outln!(
        "embedded quorum server on {addr}; {} simulated robots, T = {period} s, κ = {}",
        a.robots,
        a.kappa
    );
    let robots = (0..a.robots)
        .map(|i| {
            SimRobot::start(
                addr,
                &format!("sim{}", i + 1),
                period,
                false,
                Some(0.8 * i as f64),
                None,
            )
        })
        .collect::<std::io::Result<Vec<_>>>()?;
    // Watch the quorum as the studio does: peer lines, then the mean.
    let watcher = Watcher::start(addr, "demo", None)?;
    let omega = std::f64::consts::TAU / period;
    let started = std::time::Instant::now();
    while !stop.load(Ordering::Relaxed) && a.duration.is_none_or(|d| started.elapsed().as_secs_f64() < d) {
        std::thread::sleep(Duration::from_millis(500));
        let snap = watcher.snapshot();
        let Some(m) = snap.mean else { continue };
        let phases: Vec<f64> = snap.peers.iter().map(|p| p.phase_at(m.time)).collect();
        if phases.is_empty() {
            continue;
        }
        let s = chorus::sync::phase_spread(&phases, omega);
        outln!(
            "t = {:5.1} s   N = {}   κ = {}   spread rms {:8.2} ms   max {:8.2} ms   r = {:.4}",
            started.elapsed().as_secs_f64(),
            m.n,
            m.kappa,
            s.rms_ms,
            s.max_ms,
            s.order
        );
    }
    // Robots stop before the server (drop order).
    drop(watcher);
    drop(robots);
    drop(server);
    Ok(())
}
