//! The robot agent's two threads, over TCP.
//!
//! The oscillator thread steps at its own rate, with a step equal to the time
//! since the last loop began, and never waits on the network: it reads the
//! latest answer and publishes the latest state through a mutex held for a
//! copy. The network thread sends the latest state at the send rate, keeps
//! the latest answer, and reconnects with backoff when the server goes away.
//!
//! Time is the server's: the network thread pings the server (fifty a
//! second as datagrams to its UDP port where it answers them, else on the
//! connection: a burst, then twenty a second) and estimates the offset of
//! the local clock to the server's (`sync::clock_offset`); every state the
//! agent stamps, every mean it reads and its trace are on the server's
//! clock, so robots whose clocks are seconds apart, with no NTP, still
//! agree. A server of the paper's version 1, which never answers a ping,
//! leaves the offset at 0: the local clock, as before.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context as _;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::core::{join_target, AgentCore, StepOutcome};
use super::motion::{Choreographer, Clamp, CycleCounter, SpeedLimiter};
use super::sink::CommandSink;
use super::trace::{TraceRow, TraceWriter};
use crate::clock::unix_now;
use crate::music::leader::{LeaderState, MusicLeader};
use crate::music::playback::MusicClock;
use crate::protocol::auth::ShowKey;
use crate::protocol::datagram::{PingLedger, MAX_ENVELOPE_LEN, PONG_WAIT_S};
use crate::protocol::{
    ClockReport, CycleMsg, Drives, ErrorCode, Frame, Framer, MeanMsg, Message, Role, ShowCue, StateMsg,
    MAX_SERVER_LINE_LEN,
};
use crate::sync::clock_offset::{
    silence_limit, stale_limit, OffsetEstimate, OffsetEstimator, PingPath, PingSample, BURST_INTERVAL_S,
    DATAGRAM_PING_INTERVAL_S, PING_BURST, PING_INTERVAL_S,
};
use crate::sync::{Integrator, Prediction};

/// How a robot agent runs.
#[derive(Debug, Clone)]
pub struct RobotConfig {
    /// The quorum server, `HOST:PORT`.
    pub server: String,
    /// Name announced in the hello.
    pub name: String,
    /// Oscillator period T, seconds.
    pub period_s: f64,
    /// Run as the leader: share the state, never be pulled.
    pub leader: bool,
    /// Start at this phase (radians) when there is no group to join, or at
    /// once with `join` off.
    pub initial_phase: f64,
    /// Join through the paper's initialization (off: start at
    /// `initial_phase` at once, for experiments).
    pub join: bool,
    /// States sent per second.
    pub send_rate_hz: f64,
    /// Oscillator loop iterations per second (at least 100 in a show).
    pub loop_rate_hz: f64,
    /// A mean older than this (seconds) is ignored.
    pub stale_s: f64,
    /// With no answer received for this long (seconds), the robot runs free
    /// rather than follow a mean extrapolated ever further.
    pub silence_s: f64,
    /// Write a CSV row per oscillator step here.
    pub trace: Option<PathBuf>,
    /// Stop after this many seconds (None: until stopped).
    pub duration_s: Option<f64>,
    /// How the oscillator is integrated.
    pub integrator: Integrator,
    /// How the mean is carried to the state's time.
    pub prediction: Prediction,
    /// What this agent drives, as announced in the hello.
    pub drives: Drives,
    /// How long to wait for the group's mean before starting alone.
    pub join_wait_s: f64,
    /// Stamp the server's time as measured with ping/pong (else this
    /// machine's own clock, for clocks NTP keeps together).
    pub clock_sync: bool,
    /// The show key, to answer a server's challenge (`protocol::auth`) as
    /// a robot.
    pub show_key: Option<ShowKey>,
    /// The leader key, to answer it as the leader.
    pub leader_key: Option<ShowKey>,
    /// The show's key space on Zenoh instead of `server` (feature
    /// `zenoh`): states put there, the freshest of its quorum nodes' means
    /// taken (`quorum::zenoh`).
    pub zenoh: Option<crate::quorum::zenoh::ZenohConfig>,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            server: "127.0.0.1:7400".into(),
            name: "robot".into(),
            period_s: 2.0,
            leader: false,
            initial_phase: 0.0,
            join: true,
            send_rate_hz: 50.0,
            loop_rate_hz: 100.0,
            stale_s: 1.0,
            silence_s: crate::quorum::DEFAULT_SILENCE_S,
            trace: None,
            duration_s: None,
            integrator: Integrator::Stable,
            prediction: Prediction::Rotation,
            drives: Drives::None,
            join_wait_s: 2.0,
            clock_sync: true,
            show_key: None,
            leader_key: None,
            zenoh: None,
        }
    }
}

impl RobotConfig {
    /// The key this participant proves in its role.
    fn key(&self) -> Option<&ShowKey> {
        if self.leader {
            self.leader_key.as_ref()
        } else {
            self.show_key.as_ref()
        }
    }

    /// Every rate, period and limit within [`crate::bounds`].
    pub fn validate(&self) -> Result<(), crate::bounds::OutOfRange> {
        use crate::bounds;
        bounds::check("--period", self.period_s, bounds::PERIOD_S, " s")?;
        bounds::rate("--send-rate", self.send_rate_hz)?;
        bounds::rate("--loop-rate", self.loop_rate_hz)?;
        bounds::limit("--stale", self.stale_s)?;
        bounds::limit("--silence", self.silence_s)?;
        bounds::limit("the join wait", self.join_wait_s)?;
        Ok(())
    }

    /// Whether its Zenoh key space can be used: this build has Zenoh, and
    /// the show's name is one.
    pub fn check_zenoh(&self) -> Result<(), crate::quorum::zenoh::ZenohError> {
        match &self.zenoh {
            None => Ok(()),
            Some(_) if !cfg!(feature = "zenoh") => Err(crate::quorum::zenoh::ZenohError::NotBuilt),
            Some(z) => z.validate(),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSummary {
    /// Oscillator loop iterations.
    pub steps: u64,
    /// Of which coupled to a fresh mean.
    pub coupled_steps: u64,
    /// Broken states put back on the cycle.
    pub reinitializations: u64,
    /// Connections made to the server (1 without outage).
    pub connections: u64,
    /// Whether it joined a running group through the initialization.
    pub joined_group: bool,
    /// Joint commands handed to the sink.
    pub commands: u64,
    /// The operator who stopped the show with an emergency stop, if one
    /// ended the run.
    pub halted_by: Option<String>,
    /// Means received by datagram (to its own address or by the group).
    pub means_by_datagram: u64,
    /// Of those, the means received by the server's multicast group.
    pub means_by_multicast: u64,
    /// Means received on Zenoh, from any quorum node.
    pub means_by_zenoh: u64,
    /// Means received on the connection.
    pub means_by_stream: u64,
}

/// What the two threads share.
#[derive(Default)]
struct Link {
    /// The latest state, for the network thread to send.
    state: Option<StateMsg>,
    /// The latest answer from the server (cleared when the connection drops).
    answer: Option<MeanMsg>,
    /// The server's clock when it arrived.
    answer_received: f64,
    /// This agent's cycle report, sent with the state.
    cycle: Option<CycleMsg>,
    /// The group's cycle, as the server relays it.
    group_cycle: Option<CycleMsg>,
    /// The server's clock when it arrived.
    group_cycle_received: f64,
    /// Where the show stands, once the operator has cued it (kept through
    /// a lost connection: a robot does not start dancing because the
    /// server went away).
    show: Option<crate::protocol::ShowCue>,
    /// What the robot's body last said (the sink's telemetry), to send.
    telemetry: Option<crate::protocol::Telemetry>,
    /// Until when the operator asked this robot to show itself (server time).
    blink_until: Option<f64>,
}

/// Means (and cycles) come by datagram out of order: one older than the
/// one held is not taken, unless nothing newer has been taken for this
/// long (s, server clock): then it is the server's clock that went back
/// (stepped by NTP, say), and it is taken, so that the robot is uncoupled
/// for this long at most, not until the clock catches up.
pub const REORDER_WINDOW_S: f64 = 0.5;

/// Whether something stamped `time`, arriving at `now`, replaces what is
/// held (stamped `held`, received at `received`): it is newer, or the held
/// one has been kept past [`REORDER_WINDOW_S`].
fn takes_over(time: f64, held: Option<f64>, received: f64, now: f64) -> bool {
    held.is_none_or(|h| time > h || now - received > REORDER_WINDOW_S)
}

impl Link {
    /// The answer, if one arrived within `silence_s` of `now`.
    fn fresh_answer(&self, now: f64, silence_s: f64) -> Option<MeanMsg> {
        self.answer.filter(|_| now - self.answer_received <= silence_s)
    }
}

struct Shared {
    link: Mutex<Link>,
    /// The network thread's: fitting the datagrams' floor lines takes a
    /// millisecond or so, which the oscillator loop must not wait behind.
    clock: Mutex<OffsetEstimator>,
    /// Its latest estimate, for everyone else (held for a copy).
    clock_latest: Mutex<Option<OffsetEstimate>>,
    /// Whether `server_now` applies the estimate.
    clock_sync: bool,
    stop: Arc<AtomicBool>,
    connections: AtomicU64,
    means_by_datagram: AtomicU64,
    means_by_multicast: AtomicU64,
    means_by_zenoh: AtomicU64,
    means_by_stream: AtomicU64,
    /// Who stopped the show (`halt` from the server): the run ends at once,
    /// through the safe rest.
    halted_by: Mutex<Option<String>>,
}

impl Shared {
    fn link(&self) -> MutexGuard<'_, Link> {
        self.link.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn clock(&self) -> MutexGuard<'_, OffsetEstimator> {
        self.clock.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The estimate of the local clock against the server's.
    fn clock_estimate(&self) -> Option<OffsetEstimate> {
        *self.clock_latest.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds ping samples to the estimator (on the network thread), and
    /// publishes its estimate.
    fn clock_add(&self, samples: impl IntoIterator<Item = PingSample>) {
        let latest = {
            let mut clock = self.clock();
            for s in samples {
                clock.add(s);
            }
            clock.latest()
        };
        *self.clock_latest.lock().unwrap_or_else(|e| e.into_inner()) = latest;
    }

    /// Now on the server's clock: the local clock plus the estimated offset
    /// (0 until a pong has come back, and with `clock_sync` off).
    fn server_now(&self) -> f64 {
        let local = unix_now();
        if !self.clock_sync {
            return local;
        }
        self.clock_estimate().map_or(local, |e| e.server_time(local))
    }
}

/// Where a connection stands with the show's admission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Admission {
    /// Nothing heard yet.
    Unknown,
    /// The server opened with a mean: it runs open.
    Open,
    /// The proof is on its way.
    Pending,
    /// The server said `ok:auth`.
    Admitted,
}

impl Admission {
    fn sends(self) -> bool {
        matches!(self, Self::Open | Self::Admitted)
    }
}

/// Runs the agent until `stop` is set or the duration is over.
pub fn run(config: RobotConfig, stop: Arc<AtomicBool>) -> anyhow::Result<RunSummary> {
    run_with(config, stop, None, None, None)
}

/// A dance and where its joint commands go: only a dance that validates
/// ([`Dancer::new`]).
pub struct Dancer {
    choreographer: Choreographer,
    sink: Box<dyn CommandSink>,
}

/// A dance the robot refuses: it does not validate (`choreo::validate`).
#[derive(Debug, thiserror::Error)]
#[error("{} errors, the robot does not dance it:\n  {}", .errors.len(), .errors[..errors.len().min(5)].join("\n  "))]
pub struct BrokenDance {
    /// Every error, as `chorus check` prints it.
    pub errors: Vec<String>,
}

impl Dancer {
    /// The dance `dance` sent to `sink`, if it validates: a NaN angle, a
    /// key past a joint's limits or a move faster than its motor is
    /// refused here, before a joint moves, not clamped into a surprise.
    pub fn new(dance: &crate::choreo::Choreography, sink: Box<dyn CommandSink>) -> Result<Self, BrokenDance> {
        let errors: Vec<String> = crate::choreo::validate(dance)
            .iter()
            .filter(|f| f.severity == crate::choreo::Severity::Error)
            .map(ToString::to_string)
            .collect();
        if !errors.is_empty() {
            return Err(BrokenDance { errors });
        }
        Ok(Self {
            choreographer: Choreographer::new(dance),
            sink,
        })
    }
}

/// Runs the agent dancing: every loop, the pose 150 ms ahead goes to the
/// sink. The sink is started before the first loop (the slow move to the
/// first pose) and finished after the last, whatever ended the run (the
/// duration, Ctrl-C, a fatal error): the robot goes to a safe rest.
pub fn run_dancing(config: RobotConfig, stop: Arc<AtomicBool>, dancer: Dancer) -> anyhow::Result<RunSummary> {
    run_with(config, stop, None, Some(dancer), None)
}

/// Runs the music's leader: the same agent and network thread, but the state
/// is read off the playback clock every loop (phase 2π·position/T) instead of
/// integrated, and it is announced as the leader, so it is never pulled.
pub fn run_music_leader(
    config: RobotConfig,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn MusicClock>,
) -> anyhow::Result<RunSummary> {
    let leader = MusicLeader::new(config.period_s).context("the leader's period must be positive")?;
    run_music_leader_on(config, stop, clock, leader)
}

/// Runs the music's leader with `leader` reading the clock: a fixed period
/// or a beat map ([`MusicLeader::on_beats`]), whose speed it shares with
/// the followers as the tempo moves.
pub fn run_music_leader_on(
    mut config: RobotConfig,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn MusicClock>,
    leader: MusicLeader,
) -> anyhow::Result<RunSummary> {
    config.leader = true;
    config.join = false;
    config.period_s = leader.period_s();
    run_with(config, stop, Some((clock, LeaderTiming::Fixed(leader))), None, None)
}

/// Runs the music's leader on a live band: the beats `live` hears (a
/// cycle every so many of them, the next one predicted), on the input's
/// clock. Until two beats are heard it holds still.
pub fn run_music_leader_live(
    mut config: RobotConfig,
    stop: Arc<AtomicBool>,
    live: Arc<crate::music::live::LiveBeats>,
) -> anyhow::Result<RunSummary> {
    config.leader = true;
    config.join = false;
    let clock: Arc<dyn MusicClock> = live.clone();
    run_with(config, stop, Some((clock, LeaderTiming::Live(live))), None, None)
}

/// Where the music leader's timing comes from.
enum LeaderTiming {
    /// A period or a beat map, known before the show.
    Fixed(MusicLeader),
    /// The beats of a band, as they are heard.
    Live(Arc<crate::music::live::LiveBeats>),
}

impl LeaderTiming {
    /// The leader now (a live one before its first beats: the period
    /// `period_s`, with the clock still).
    fn current(&self, period_s: f64) -> Option<MusicLeader> {
        match self {
            Self::Fixed(l) => Some(l.clone()),
            Self::Live(live) => live.leader().or_else(|| MusicLeader::new(period_s)),
        }
    }
}

/// Runs the music's leader on `transport`, which also follows the
/// operator's cues ([`crate::music::leader::CueFollower`]): armed, the music
/// goes back to its start; at the start it plays; ended, it stops.
pub fn run_music_leader_following_cues(
    mut config: RobotConfig,
    stop: Arc<AtomicBool>,
    transport: Arc<crate::music::playback::Transport>,
    leader: MusicLeader,
) -> anyhow::Result<RunSummary> {
    config.leader = true;
    config.join = false;
    config.period_s = leader.period_s();
    let cues = crate::music::leader::CueFollower::new(transport.clone());
    run_with(
        config,
        stop,
        Some((transport, LeaderTiming::Fixed(leader))),
        None,
        Some(cues),
    )
}

fn run_with(
    config: RobotConfig,
    stop: Arc<AtomicBool>,
    music: Option<(Arc<dyn MusicClock>, LeaderTiming)>,
    mut dancer: Option<Dancer>,
    mut cues: Option<crate::music::leader::CueFollower>,
) -> anyhow::Result<RunSummary> {
    config.validate()?;
    config.check_zenoh()?;
    let mut trace = match &config.trace {
        Some(p) => Some(TraceWriter::create(p).with_context(|| format!("creating the trace {}", p.display()))?),
        None => None,
    };
    let shared = Arc::new(Shared {
        link: Mutex::new(Link::default()),
        clock: Mutex::new(OffsetEstimator::default()),
        clock_latest: Mutex::new(None),
        clock_sync: config.clock_sync,
        stop: stop.clone(),
        connections: AtomicU64::new(0),
        means_by_datagram: AtomicU64::new(0),
        means_by_multicast: AtomicU64::new(0),
        means_by_zenoh: AtomicU64::new(0),
        means_by_stream: AtomicU64::new(0),
        halted_by: Mutex::new(None),
    });
    let net = {
        let shared = shared.clone();
        let config = config.clone();
        std::thread::Builder::new()
            .name("chorus-net".into())
            .spawn(move || network_thread(&config, &shared))?
    };
    let result = oscillator_loop(
        &config,
        &shared,
        trace.as_mut(),
        music.as_ref().map(|(c, l)| (c.as_ref(), l)),
        dancer.as_mut(),
        cues.as_mut(),
    );
    // The safe rest, whatever ended the loop; a rest the robot did not
    // confirm fails the run (after the rest of the clean-up), so that no
    // one takes a stiff NAO for one at rest.
    let rest = match dancer.as_mut() {
        Some(d) => d.sink.finish().map_err(|e| {
            tracing::error!("the safe rest failed: {e}");
            e
        }),
        None => Ok(()),
    };
    stop.store(true, Ordering::Relaxed);
    if net.join().is_err() {
        tracing::error!("the network thread panicked");
    }
    if let Some(t) = trace.as_mut() {
        t.flush().context("flushing the trace")?;
    }
    let mut summary = result?;
    rest.context("the safe rest")?;
    summary.connections = shared.connections.load(Ordering::Relaxed);
    summary.means_by_datagram = shared.means_by_datagram.load(Ordering::Relaxed);
    summary.means_by_multicast = shared.means_by_multicast.load(Ordering::Relaxed);
    summary.means_by_zenoh = shared.means_by_zenoh.load(Ordering::Relaxed);
    summary.means_by_stream = shared.means_by_stream.load(Ordering::Relaxed);
    summary.halted_by = shared.halted_by.lock().unwrap_or_else(|e| e.into_inner()).clone();
    Ok(summary)
}

/// Sleeps until server time `t`.
fn sleep_until(t: f64, shared: &Shared) {
    loop {
        let left = t - shared.server_now();
        if left <= 0.0 || shared.stop.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep(Duration::from_secs_f64(left.min(0.05)));
    }
}

fn oscillator_loop(
    config: &RobotConfig,
    shared: &Shared,
    mut trace: Option<&mut TraceWriter>,
    music: Option<(&dyn MusicClock, &LeaderTiming)>,
    mut dancer: Option<&mut Dancer>,
    mut cues: Option<&mut crate::music::leader::CueFollower>,
) -> anyhow::Result<RunSummary> {
    // The server's clock first: a burst of pings answers within a few
    // round trips; a version-1 server never answers, and after a second the
    // agent runs on its own clock.
    let local_start = unix_now();
    while shared.clock().len() < PING_BURST && unix_now() < local_start + 1.0 && !shared.stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let started = shared.server_now();
    let deadline = config.duration_s.map(|d| started + d);
    let omega = std::f64::consts::TAU / config.period_s;
    let mut summary = RunSummary::default();

    // The paper's initialization: fetch the group's mean, predict the group
    // one second ahead, take that second to get there, then run.
    let mut start = (config.initial_phase, shared.server_now());
    if config.join && !config.leader {
        let wait_until = started + config.join_wait_s;
        let answer = loop {
            if let Some(a) = shared.link().answer {
                break Some(a);
            }
            if shared.server_now() >= wait_until || shared.stop.load(Ordering::Relaxed) {
                break None;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let now = shared.server_now();
        match answer.and_then(|a| join_target(&a, now, omega, 1.0, config.prediction)) {
            Some(target) => {
                tracing::info!(
                    target_phase = target,
                    "joining the group: one second to reach its predicted phase"
                );
                sleep_until(now + 1.0, shared);
                start = (target, now + 1.0);
                summary.joined_group = true;
            }
            None if answer.is_some() => tracing::info!("no group yet: starting alone"),
            None => tracing::warn!("no answer from the server in {} s: starting alone", config.join_wait_s),
        }
    }
    if let Some((clock, timing)) = music {
        if let Some(leader) = timing.current(config.period_s) {
            start = (leader.at(clock.reading(), start.1).phase, start.1);
        }
    }
    let mut core = AgentCore::new(config.period_s, start.0, start.1);
    core.leader = config.leader;
    core.integrator = config.integrator;
    core.prediction = config.prediction;
    core.stale_s = config.stale_s;
    shared.link().state = Some(core.state_msg());
    let mut cycles = CycleCounter::new(0);
    let mut clamped = [false; crate::choreo::nao::JOINT_COUNT];
    let mut too_fast = [false; crate::choreo::nao::JOINT_COUNT];
    let mut speed = SpeedLimiter::new();
    // Said once: a leader's speed this robot will not run at.
    let mut speed_refused = false;
    let mut last_show = None;
    let mut last_blink = None;
    if let Some(d) = dancer.as_deref_mut() {
        let phase = core.oscillator().state.phase();
        let k = shared
            .link()
            .group_cycle
            .and_then(|c| c.cycle_at(shared.server_now(), phase, config.period_s));
        cycles.set(k.unwrap_or(0));
        cycles.update(phase);
        let show = shared.link().show;
        let (mut first, _) = d
            .choreographer
            .command_in_show(shared.server_now(), phase, cycles.cycle(), show);
        // The start is a slow move to the first pose; the limits run from it.
        speed.limit(&mut first);
        // Stopped already (an emergency stop held when it joined, or
        // Ctrl-C): the robot is not stiffened or moved at all, only rested.
        if !shared.stop.load(Ordering::Relaxed) {
            d.sink.start(&first).context("starting the robot")?;
        }
    }

    report_clock(shared);
    let mut next_clock_report = shared.server_now() + CLOCK_REPORT_S;
    let loop_period = 1.0 / config.loop_rate_hz;
    let mut next = shared.server_now();
    while !shared.stop.load(Ordering::Relaxed) {
        let now = shared.server_now();
        if deadline.is_some_and(|d| now >= d) {
            break;
        }
        // The limits grow with the round trip the pings measure.
        let estimate = shared.clock_estimate();
        let round_trip = estimate.map(|e| e.round_trip_s);
        core.stale_s = stale_limit(config.stale_s, round_trip);
        core.loop_delay_s = estimate.map(|e| e.typical_round_trip_s);
        let (out, music_cycle, shared_omega) = match music {
            Some((clock, timing)) => {
                if let Some(c) = cues.as_deref_mut() {
                    let cue = shared.link().show;
                    c.follow(cue, now);
                }
                let leader = timing
                    .current(config.period_s)
                    .context("the leader's period must be positive")?;
                // The reading and its time stamp, taken back to back.
                let reading = clock.reading();
                let l = leader.at(reading, shared.server_now());
                (leader_outcome(l), Some(l.cycle), l.shared_omega)
            }
            None => {
                let (answer, group) = {
                    let link = shared.link();
                    (
                        link.fresh_answer(now, silence_limit(config.silence_s, round_trip)),
                        link.group_cycle,
                    )
                };
                // The leader's speed where it shares one (its tempo moves),
                // else our own: followers at their own ω would lag it by
                // Δω/(ωκ) while the music speeds up.
                let offered = group
                    .filter(|c| answer.is_some() && (now - c.time).abs() <= core.stale_s)
                    .and_then(|c| c.omega);
                let leader_omega = offered.filter(|w| (0.5 * omega..=2.0 * omega).contains(w));
                if offered.is_some() && leader_omega.is_none() && !speed_refused {
                    speed_refused = true;
                    tracing::warn!(
                        offered = offered.unwrap_or(0.0),
                        own = omega,
                        "the leader's speed is more than twice or under half this robot's: running at its own \
                         (is its --period the dance's?)"
                    );
                }
                core.set_omega(leader_omega.unwrap_or(omega));
                (core.step(now, answer.as_ref()), None, None)
            }
        };
        cycles.update(out.phase);
        match music_cycle {
            // The music's position says which cycle it is.
            Some(k) => cycles.set(k),
            // A coupled follower takes the group's cycle (design.md §1): a
            // robot that joins mid-show starts at the right place.
            None if out.coupled => {
                let group = shared.link().group_cycle;
                if let Some(k) = group
                    .filter(|c| (now - c.time).abs() <= core.stale_s)
                    .and_then(|c| c.cycle_at(now, out.phase, config.period_s))
                {
                    if k != cycles.cycle() {
                        tracing::info!(from = cycles.cycle(), to = k, "cycle index from the group");
                        cycles.set(k);
                    }
                }
            }
            None => {}
        }
        {
            let mut link = shared.link();
            link.state = Some(out.state);
            link.cycle = Some(CycleMsg {
                time: now,
                cycle: cycles.cycle(),
                // In [0, 2π) even where rem_euclid rounds up to 2π.
                phase: out.phase.rem_euclid(std::f64::consts::TAU).min(CycleMsg::MAX_PHASE),
                omega: shared_omega,
            });
        }
        summary.steps += 1;
        summary.coupled_steps += u64::from(out.coupled);
        if out.reinitialized {
            tracing::warn!("oscillator state was not finite: re-initialized");
        }
        if let Some(t) = trace.as_deref_mut() {
            t.write(&TraceRow::from_outcome(&out)).context("writing the trace")?;
        }
        if let Some(d) = dancer.as_deref_mut() {
            if summary.steps % 50 == 1 {
                let body = d.sink.telemetry();
                shared.link().telemetry = body;
            }
            let (show, blink) = {
                let link = shared.link();
                (link.show, link.blink_until)
            };
            if blink.is_some() && blink != last_blink {
                tracing::info!("the operator asks this robot to show itself: blinking");
                d.sink.identify();
            }
            last_blink = blink;
            if show != last_show {
                tracing::info!(?show, "the show's cue");
                last_show = show;
            }
            let (mut command, clamps) = d.choreographer.command_in_show(now, out.phase, cycles.cycle(), show);
            let slowed = speed.limit(&mut command);
            warn_once_per_joint(
                &mut too_fast,
                &slowed,
                "the dance is faster than the joint's motor: held to its speed",
            );
            warn_once_per_joint(&mut clamped, &clamps, "the dance leaves the joint's limits: clamped");
            d.sink.command(&command).context("sending the joint command")?;
            summary.commands += 1;
        }
        if shared.server_now() >= next_clock_report {
            report_clock(shared);
            next_clock_report += CLOCK_REPORT_S;
        }
        next += loop_period;
        let now = shared.server_now();
        if next < now {
            // Overran (the machine stalled): do not try to catch up in a burst.
            next = now;
        }
        sleep_until(next, shared);
    }
    summary.reinitializations = core.reinitializations();
    Ok(summary)
}

/// Logs each joint's first clamp of a kind: a dance that leaves a limit
/// does so every loop.
fn warn_once_per_joint(told: &mut [bool; crate::choreo::nao::JOINT_COUNT], clamps: &[Clamp], what: &str) {
    for c in clamps {
        if !std::mem::replace(&mut told[c.joint.index()], true) {
            tracing::warn!(joint = c.joint.name(), asked = c.asked, sent = c.sent, "{what}");
        }
    }
}

/// How often the clock estimate goes to the log.
const CLOCK_REPORT_S: f64 = 30.0;

/// Logs the clock against the server's.
fn report_clock(shared: &Shared) {
    // How the pings travel: `datagram` where the server's UDP port answers,
    // `stream` where UDP does not get through (a firewall, another source
    // address), which on a jittery network costs spread.
    let path = shared.clock().path;
    match shared.clock_estimate() {
        Some(e) => tracing::info!(
            offset_ms = format!("{:+.3}", e.offset_s * 1e3),
            uncertainty_ms = format!("{:.3}", e.uncertainty_s * 1e3),
            drift_ppm = format!("{:+.1}", e.drift_ppm),
            round_trip_ms = format!("{:.3}", e.round_trip_s * 1e3),
            pings = %path,
            "clock against the server's"
        ),
        None => tracing::info!("the server answers no ping (version 1): running on the local clock"),
    }
}

fn leader_outcome(l: LeaderState) -> StepOutcome {
    StepOutcome {
        state: l.state,
        phase: l.phase,
        coupled: false,
        n: 0,
        kappa: 0.0,
        reinitialized: false,
    }
}

fn network_thread(config: &RobotConfig, shared: &Arc<Shared>) {
    #[cfg(feature = "zenoh")]
    if let Some(z) = &config.zenoh {
        // Zenoh's runtime needs tokio's multi-thread scheduler.
        match tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
        {
            Ok(rt) => rt.block_on(zenoh_session(config, z, shared)),
            Err(e) => tracing::error!("cannot start the network runtime: {e}; running uncoupled"),
        }
        return;
    }
    let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            tracing::error!("cannot start the network runtime: {e}; running uncoupled");
            return;
        }
    };
    rt.block_on(async {
        let mut backoff = super::core::Backoff::new();
        while !shared.stop.load(Ordering::Relaxed) {
            match tokio::time::timeout(Duration::from_secs(1), TcpStream::connect(&config.server)).await {
                Ok(Ok(stream)) => {
                    shared.connections.fetch_add(1, Ordering::Relaxed);
                    tracing::info!(server = %config.server, "connected");
                    let ended = session(config, shared, stream).await;
                    // A server that turned this agent away (its name is in
                    // use) is tried again ever more slowly; one that went
                    // away, at once.
                    if !ended.turned_away {
                        backoff.reset();
                    }
                    // Without a server the robot runs at nominal speed, not
                    // pulled towards an old mean.
                    // Nor does it keep the old server's cycle: the next
                    // one's clock may read earlier.
                    {
                        let mut link = shared.link();
                        link.answer = None;
                        link.group_cycle = None;
                    }
                    if !shared.stop.load(Ordering::Relaxed) {
                        tracing::warn!(server = %config.server, "connection lost: {}", ended.reason);
                    }
                }
                Ok(Err(e)) => tracing::debug!(server = %config.server, "connect failed: {e}"),
                Err(_) => tracing::debug!(server = %config.server, "connect timed out"),
            }
            let until = tokio::time::Instant::now() + Duration::from_secs_f64(backoff.next_wait_s());
            while tokio::time::Instant::now() < until && !shared.stop.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
}

/// The show on Zenoh, until the run stops: the state put on the show's key
/// for this robot at the send rate, and each quorum node's mean taken as
/// it comes, the freshest kept (an older one only once nothing newer has
/// come for `REORDER_WINDOW_S`). There is no clock estimate here: the
/// show's hosts share one time (`quorum::zenoh`).
#[cfg(feature = "zenoh")]
async fn zenoh_session(config: &RobotConfig, z: &crate::quorum::zenoh::ZenohConfig, shared: &Shared) {
    let session = match z.open().await {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(show = %z.show, "{e}: running uncoupled");
            return;
        }
    };
    let publisher = match session.declare_publisher(z.state_key(&config.name)).await {
        Ok(p) => p,
        Err(e) => {
            tracing::error!(show = %z.show, "Zenoh: {e}: running uncoupled");
            return;
        }
    };
    let means = match session.declare_subscriber(z.means()).await {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(show = %z.show, "Zenoh: {e}: running uncoupled");
            return;
        }
    };
    shared.connections.fetch_add(1, Ordering::Relaxed);
    tracing::info!(show = %z.show, "on Zenoh");
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / config.send_rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_sent = f64::NEG_INFINITY;
    while !shared.stop.load(Ordering::Relaxed) {
        tokio::select! {
            _ = tick.tick() => {
                let state = shared.link().state;
                if let Some(s) = state.filter(|s| s.time > last_sent) {
                    last_sent = s.time;
                    if let Err(e) = publisher.put(Message::State(s).to_wire()).await {
                        tracing::debug!("Zenoh state: {e}");
                    }
                }
            }
            sample = means.recv_async() => {
                let Ok(sample) = sample else { break };
                match crate::quorum::zenoh::message_of(&sample) {
                    // Stamped outside the stale window of this robot's
                    // clock: a lie (or a clock apart), never the freshest.
                    Some(Message::Mean(m)) if !((m.time - shared.server_now()).abs() <= config.stale_s) => {
                        tracing::debug!(key = %sample.key_expr(), time = m.time, "a mean outside the stale window: not taken");
                    }
                    Some(Message::Mean(m)) => {
                        shared.means_by_zenoh.fetch_add(1, Ordering::Relaxed);
                        let got = Broadcasts { mean: Some(m), ..Broadcasts::default() };
                        if let Some(ended) = got.apply(shared) {
                            tracing::warn!("{}", ended.reason);
                            break;
                        }
                    }
                    _ => tracing::debug!(key = %sample.key_expr(), "a sample on the means' keys that is no mean"),
                }
            }
        }
    }
    if let Err(e) = session.close().await {
        tracing::debug!("closing the Zenoh session: {e}");
    }
}

/// How a session ended.
struct Ended {
    /// Why, for the log.
    reason: String,
    /// The server turned this agent away (its name is in use): it is tried
    /// again ever more slowly, where a server that went away is tried at
    /// once.
    turned_away: bool,
}

impl Ended {
    fn lost(reason: impl Into<String>) -> Self {
        Self {
            reason: reason.into(),
            turned_away: false,
        }
    }
}

/// A session's datagrams are given up on after this long without the mean
/// they should bring (s, monotonic): its states go back on the connection,
/// and with them its means.
pub const MEANS_WAIT_S: f64 = 1.0;

/// Given up on, the datagrams are tried again this long after (s,
/// monotonic) if the pings get through by then: a network that dropped
/// UDP for a while (a Wi-Fi access point's hiccup) does not keep the
/// states on the connection for the rest of the show.
pub const DATAGRAM_RETRY_S: f64 = 5.0;

/// How a connection's states travel.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StatesPath {
    /// On the connection (until datagram pings come back, and for good on a
    /// network that drops datagrams).
    Stream,
    /// `udp:TOKEN;` said, `ok:udp` not yet heard.
    Asked,
    /// By datagram, their means back so; the last came then (or the path
    /// opened).
    Datagram(tokio::time::Instant),
    /// Given up on then: the means stopped coming by datagram.
    GivenUp(tokio::time::Instant),
}

/// Whether a connection's means come by the server's multicast group
/// (`multicast;`, docs/protocol.md), once its states go by datagram.
enum GroupPath {
    /// Not asked on this connection.
    Unasked,
    /// `multicast;` said, not yet answered.
    Asked,
    /// The server has no group (`ok:unicast`), or this host could not join
    /// it: the means come to this agent's own address.
    Unavailable,
    /// Joined.
    Joined(Group),
}

/// A multicast group joined: its socket, the id its envelopes carry, and
/// whether the server sends this agent's means there (`listening`; else it
/// gave up on the group then, `since`, and the means come to its own
/// address), since when the last of its means came (monotonic).
struct Group {
    socket: tokio::net::UdpSocket,
    id: String,
    listening: bool,
    since: tokio::time::Instant,
}

impl Group {
    /// Joins `group` on the interface of `local` (the connection's own
    /// address), its port shared with the other agents of this host.
    fn join(group: std::net::SocketAddrV4, id: String, local: std::net::SocketAddr) -> std::io::Result<Self> {
        use socket2::{Domain, Protocol, Socket, Type};
        let std::net::SocketAddr::V4(local) = local else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                "the group is IPv4 and the connection IPv6",
            ));
        };
        let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
        socket.set_reuse_address(true)?;
        #[cfg(unix)]
        socket.set_reuse_port(true)?;
        socket.bind(&std::net::SocketAddrV4::new(std::net::Ipv4Addr::UNSPECIFIED, group.port()).into())?;
        socket.join_multicast_v4(group.ip(), local.ip())?;
        socket.set_nonblocking(true)?;
        let socket = tokio::net::UdpSocket::from_std(socket.into())?;
        Ok(Self {
            socket,
            id,
            listening: true,
            since: tokio::time::Instant::now(),
        })
    }
}

/// Datagrams to the server's UDP port of the same number
/// (`protocol::datagram`), for one connection: clock pings, and once the
/// server answers them, the states, with the means back the same way.
struct Datagrams {
    socket: tokio::net::UdpSocket,
    ledger: PingLedger,
    /// When the last pong that counted came (or the socket opened), on
    /// the monotonic clock: a wall clock stepped by NTP must not end it.
    last_answer: tokio::time::Instant,
    /// Whether any pong has come back on this connection.
    answered: bool,
    states: StatesPath,
    envelope: Vec<u8>,
    group: GroupPath,
    /// The server's address: the group's datagrams count only from it.
    server: std::net::SocketAddr,
    /// The connection's own address (the group is joined on its interface).
    local: std::net::SocketAddr,
}

impl Datagrams {
    /// A socket connected to the server's address, or `None` (logged) where
    /// there is none to be had: the pings then go on the connection.
    async fn open(stream: &TcpStream) -> Option<Self> {
        let (local, peer) = match (stream.local_addr(), stream.peer_addr()) {
            (Ok(l), Ok(p)) => (l, p),
            _ => return None,
        };
        let token = match crate::protocol::auth::fresh_nonce() {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!("no random token for datagram pings ({e}): pinging over the connection");
                return None;
            }
        };
        // The connection's own address (its IPv6 scope included), any port.
        let mut bind_to = local;
        bind_to.set_port(0);
        let socket = match tokio::net::UdpSocket::bind(bind_to).await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("no UDP socket for clock pings ({e}): pinging over the connection");
                return None;
            }
        };
        if let Err(e) = socket.connect(peer).await {
            tracing::warn!(%peer, "cannot address datagram pings ({e}): pinging over the connection");
            return None;
        }
        Some(Self {
            socket,
            ledger: PingLedger::new(token),
            last_answer: tokio::time::Instant::now(),
            answered: false,
            states: StatesPath::Stream,
            envelope: Vec::with_capacity(MAX_ENVELOPE_LEN),
            group: GroupPath::Unasked,
            server: peer,
            local,
        })
    }

    /// The next datagram from the server (never, without a socket).
    async fn recv(pings: &Option<Self>, buf: &mut [u8]) -> std::io::Result<usize> {
        match pings {
            Some(p) => p.socket.recv(buf).await,
            None => std::future::pending().await,
        }
    }

    /// The next datagram to the multicast group, and who sent it (never,
    /// without a group joined).
    async fn recv_group(pings: &Option<Self>, buf: &mut [u8]) -> std::io::Result<(usize, std::net::SocketAddr)> {
        match pings.as_ref().map(|p| &p.group) {
            Some(GroupPath::Joined(g)) => g.socket.recv_from(buf).await,
            _ => std::future::pending().await,
        }
    }
}

/// What the server's broadcasts said in one read, of the connection or of
/// a datagram.
#[derive(Debug, Default)]
struct Broadcasts {
    mean: Option<MeanMsg>,
    cycle: Option<CycleMsg>,
    halt: Option<String>,
    show: Option<ShowCue>,
    blink: Option<f64>,
}

impl Broadcasts {
    /// Keeps `m` where it is a broadcast (the latest of each), else gives
    /// it back; `name` is this agent's, for the blink.
    fn take(&mut self, m: Message, name: &str) -> Option<Message> {
        match m {
            Message::Mean(m) => self.mean = Some(m),
            Message::Cycle(c) => self.cycle = Some(c),
            Message::Halt { by, .. } => self.halt = Some(by),
            Message::Show(c) => self.show = Some(c),
            Message::Blink { name: n, until } if n == name => self.blink = Some(until),
            Message::Blink { .. } => {}
            other => return Some(other),
        }
        None
    }

    /// The broadcasts of an envelope's `body`, which came `how` (for the
    /// log: anything else in it is not taken, and said so).
    fn of_envelope(body: &[u8], name: &str, how: &str) -> Self {
        let mut got = Self::default();
        crate::protocol::datagram::each_message(body, MAX_SERVER_LINE_LEN, |m| match m {
            Ok(m) => {
                if let Some(other) = got.take(m, name) {
                    tracing::debug!("the server sent {other:?} {how}: not taken");
                }
            }
            Err(e) => tracing::warn!("bad message from the server {how}: {e}"),
        });
        got
    }

    /// Gives them to the oscillator's loop; an emergency stop ends the
    /// session.
    fn apply(self, shared: &Shared) -> Option<Ended> {
        if let Some(by) = self.halt {
            // The operator's emergency stop: the loop ends at its next step
            // and the sink takes the robot to its safe rest.
            tracing::warn!("emergency stop by {by}: to the safe rest");
            *shared.halted_by.lock().unwrap_or_else(|e| e.into_inner()) = Some(by);
            shared.stop.store(true, Ordering::Relaxed);
            return Some(Ended::lost("emergency stop"));
        }
        // Datagrams come out of order: an older mean or cycle than the one
        // held is not taken (`takes_over`; a new session starts with none).
        let now = shared.server_now();
        if let Some(m) = self.mean {
            let mut link = shared.link();
            if takes_over(m.time, link.answer.map(|a| a.time), link.answer_received, now) {
                link.answer = Some(m);
                link.answer_received = now;
            }
        }
        if let Some(c) = self.cycle {
            let mut link = shared.link();
            let held = link.group_cycle.map(|g| g.time);
            if held == Some(c.time) {
                // The same report relayed again: still the newest.
                link.group_cycle_received = now;
            } else if takes_over(c.time, held, link.group_cycle_received, now) {
                link.group_cycle = Some(c);
                link.group_cycle_received = now;
            }
        }
        if self.show.is_some() {
            shared.link().show = self.show;
        }
        if self.blink.is_some() {
            shared.link().blink_until = self.blink;
        }
        None
    }
}

/// One connection to the server, until it ends; returns why it ended.
async fn session(config: &RobotConfig, shared: &Shared, stream: TcpStream) -> Ended {
    let _ = stream.set_nodelay(true);
    // Clock pings as datagrams where the server answers them (each late on
    // its own, so the estimate reads the network's floor); on the
    // connection until the first comes back, and for good if none has
    // within PONG_WAIT_S (a server without the port, or a network that
    // drops UDP).
    let mut datagrams = Datagrams::open(&stream).await;
    if datagrams.is_none() {
        // No datagrams this time: the connection's pongs count at once,
        // whatever the last connection used.
        shared.clock().switch_path(PingPath::Stream);
    }
    let mut datagram_tick = tokio::time::interval(Duration::from_secs_f64(DATAGRAM_PING_INTERVAL_S));
    datagram_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut datagram_buf = vec![0u8; MAX_ENVELOPE_LEN + 1];
    let mut group_buf = vec![0u8; MAX_ENVELOPE_LEN + 1];
    let (mut reader, mut writer) = stream.into_split();
    let role = if config.leader { Role::Leader } else { Role::Robot };
    let hello = Message::Hello {
        name: config.name.clone(),
        role,
        drives: config.drives,
    };
    if let Err(e) = writer.write_all(hello.to_wire().as_bytes()).await {
        return Ended::lost(e.to_string());
    }
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / config.send_rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // A burst of pings, then a steady beat (sync::clock_offset).
    let mut ping_tick = tokio::time::interval(Duration::from_secs_f64(BURST_INTERVAL_S));
    ping_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let (mut pings, mut last_ping, mut last_report) = (0usize, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut framer = Framer::from_server();
    let mut buf = vec![0u8; 4096];
    let mut last_sent = f64::NEG_INFINITY;
    // Whether states may go: a server with a key opens with a challenge and
    // takes states once it has said `ok:auth`; one that opens with a mean
    // runs open. Without a key of its own the agent sends regardless (an
    // open server, or a keyed one that refuses it and says so).
    let mut admission = if config.key().is_some() {
        Admission::Unknown
    } else {
        Admission::Open
    };
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if shared.stop.load(Ordering::Relaxed) {
                    return Ended::lost("stopping");
                }
                let (state, cycle) = {
                    let link = shared.link();
                    (link.state, link.cycle)
                };
                if let Some(s) = state.filter(|s| s.time > last_sent && admission.sends()) {
                    last_sent = s.time;
                    let mut out = Message::State(s).to_wire();
                    if let Some(c) = cycle {
                        Message::Cycle(c).write_to(&mut out);
                    }
                    match datagrams.as_mut() {
                        Some(d) if matches!(d.states, StatesPath::Datagram(_)) => {
                            d.envelope.clear();
                            crate::protocol::datagram::seal(d.ledger.token(), out.as_bytes(), &mut d.envelope);
                            // Lost like any datagram: the next tick's state
                            // is newer anyway.
                            if let Err(e) = d.socket.send(&d.envelope).await {
                                tracing::trace!("datagram state: {e}");
                            }
                            out.clear();
                        }
                        Some(d) if d.answered && d.states == StatesPath::Stream => {
                            // The server answers datagrams: the states may
                            // go that way too (and their means come back so).
                            Message::Udp { token: d.ledger.token().to_string() }.write_to(&mut out);
                            d.states = StatesPath::Asked;
                        }
                        _ => {}
                    }
                    if !out.is_empty() {
                        if let Err(e) = writer.write_all(out.as_bytes()).await {
                            return Ended::lost(e.to_string());
                        }
                    }
                }
            }
            _ = ping_tick.tick() => {
                let local = unix_now();
                let mut out = String::new();
                let on_stream = !datagrams.as_ref().is_some_and(|d| d.answered);
                if on_stream && (pings < PING_BURST || local - last_ping >= PING_INTERVAL_S - 0.01) {
                    pings += 1;
                    last_ping = local;
                    Message::Ping { t: local }.write_to(&mut out);
                }
                // Once a second, what it knows of its clock, for the
                // operator (the server relays it to observers).
                if local - last_report >= 1.0 && admission.sends() {
                    last_report = local;
                    if let Some(e) = shared.clock_estimate() {
                        Message::Clock(ClockReport::from_estimate(&e)).write_to(&mut out);
                    }
                    // And what its body says (a real robot's), as often.
                    let body = shared.link().telemetry.clone();
                    if let Some(t) = body {
                        Message::Telemetry { id: None, body: Box::new(t) }.write_to(&mut out);
                    }
                }
                if !out.is_empty() {
                    if let Err(e) = writer.write_all(out.as_bytes()).await {
                        return Ended::lost(e.to_string());
                    }
                }
            }
            _ = datagram_tick.tick(), if datagrams.is_some() => {
                let local = unix_now();
                if let Some(d) = datagrams.as_mut() {
                    // The group first: given up on, the means come to this
                    // agent's own address, which gets the wait afresh.
                    if let GroupPath::Joined(g) = &mut d.group {
                        if g.listening && g.since.elapsed() > Duration::from_secs_f64(MEANS_WAIT_S) {
                            tracing::warn!("no mean by the multicast group in {MEANS_WAIT_S} s: back to this robot's own");
                            g.listening = false;
                            g.since = tokio::time::Instant::now();
                            if let StatesPath::Datagram(last) = &mut d.states {
                                *last = tokio::time::Instant::now();
                            }
                            if let Err(e) = writer.write_all(Message::LeaveGroup.to_wire().as_bytes()).await {
                                return Ended::lost(e.to_string());
                            }
                        }
                    }
                    if let StatesPath::Datagram(last_mean) = d.states {
                        if last_mean.elapsed() > Duration::from_secs_f64(MEANS_WAIT_S) {
                            tracing::warn!(
                                "no mean by datagram in {MEANS_WAIT_S} s: states and means back on the connection"
                            );
                            d.states = StatesPath::GivenUp(tokio::time::Instant::now());
                        }
                    }
                    if let StatesPath::GivenUp(since) = d.states {
                        let pongs_back = d.last_answer.elapsed() < Duration::from_secs_f64(0.5);
                        if since.elapsed() > Duration::from_secs_f64(DATAGRAM_RETRY_S) && pongs_back {
                            tracing::info!("datagrams get through again: asking for states and means by datagram");
                            d.states = StatesPath::Stream;
                        }
                    }
                    if d.last_answer.elapsed() > Duration::from_secs_f64(PONG_WAIT_S) {
                        tracing::info!(
                            "no datagram pong from the server in {PONG_WAIT_S} s: pinging over the connection"
                        );
                        datagrams = None;
                        shared.clock().switch_path(PingPath::Stream);
                        // A burst again, as on a new connection.
                        pings = 0;
                    } else {
                        let ping = d.ledger.ping(local);
                        // Refused (no UDP port there, as ICMP says) or
                        // dropped: the next tick tries again.
                        if let Err(e) = d.socket.send(ping.as_bytes()).await {
                            tracing::trace!("datagram ping: {e}");
                        }
                    }
                }
            }
            got = Datagrams::recv_group(&datagrams, &mut group_buf) => {
                let Some(d) = datagrams.as_mut() else { continue };
                let n = match got {
                    Ok((n, from)) if from == d.server => n,
                    Ok(_) => continue,
                    Err(e) => {
                        tracing::trace!("multicast group: {e}");
                        continue;
                    }
                };
                let GroupPath::Joined(g) = &mut d.group else { continue };
                let Some((id, body)) = crate::protocol::datagram::open(&group_buf[..n]) else { continue };
                if id != g.id {
                    continue;
                }
                let got = Broadcasts::of_envelope(body, &config.name, "to the group");
                if got.mean.is_none() {
                    continue;
                }
                if g.listening {
                    g.since = tokio::time::Instant::now();
                    shared.means_by_datagram.fetch_add(1, Ordering::Relaxed);
                    shared.means_by_multicast.fetch_add(1, Ordering::Relaxed);
                    if let StatesPath::Datagram(last) = &mut d.states {
                        *last = tokio::time::Instant::now();
                    }
                    if let Some(ended) = got.apply(shared) {
                        return ended;
                    }
                } else if g.since.elapsed() > Duration::from_secs_f64(DATAGRAM_RETRY_S)
                    && matches!(d.states, StatesPath::Datagram(_))
                {
                    // The group carries means again: ask for them there.
                    tracing::info!("the multicast group gets through again: means by the group");
                    g.listening = true;
                    g.since = tokio::time::Instant::now();
                    if let Err(e) = writer.write_all(Message::JoinGroup.to_wire().as_bytes()).await {
                        return Ended::lost(e.to_string());
                    }
                }
            }
            got = Datagrams::recv(&datagrams, &mut datagram_buf) => {
                let received = unix_now();
                match (got, datagrams.as_mut()) {
                    (Ok(n), Some(d)) => {
                        if let Some((token, body)) = crate::protocol::datagram::open(&datagram_buf[..n]) {
                            if token != d.ledger.token() {
                                continue;
                            }
                            let got = Broadcasts::of_envelope(body, &config.name, "by datagram");
                            if got.mean.is_some() {
                                shared.means_by_datagram.fetch_add(1, Ordering::Relaxed);
                                if let StatesPath::Datagram(last) = &mut d.states {
                                    *last = tokio::time::Instant::now();
                                }
                            }
                            if let Some(ended) = got.apply(shared) {
                                return ended;
                            }
                        } else if let Some(sample) = d.ledger.accept(&datagram_buf[..n], received) {
                            d.last_answer = tokio::time::Instant::now();
                            if !d.answered {
                                tracing::info!("the server answers datagram pings: the clock reads their floor");
                                shared.clock().switch_path(PingPath::Datagram);
                            }
                            d.answered = true;
                            shared.clock_add([sample]);
                        }
                    }
                    (Err(e), _) => tracing::trace!("datagram pong: {e}"),
                    (Ok(_), None) => {}
                }
            }
            read = reader.read(&mut buf) => {
                let n = match read {
                    Ok(0) => return Ended::lost("closed by the server"),
                    Ok(n) => n,
                    Err(e) => return Ended::lost(e.to_string()),
                };
                let received = unix_now();
                let mut got = Broadcasts::default();
                let mut pongs = Vec::new();
                let mut challenge = None;
                let mut name_taken = None;
                let mut udp_taken = false;
                let mut group_answer = None;
                framer.push(&buf[..n], |frame| match frame {
                    Frame::Message(m) => match got.take(m, &config.name) {
                        None => {}
                        Some(Message::Challenge { nonce }) => challenge = Some(nonce),
                        Some(Message::Ok { what }) if what == "auth" => {
                            tracing::info!("admitted to the show");
                            admission = Admission::Admitted;
                        }
                        Some(Message::Ok { what }) if what == "udp" => udp_taken = true,
                        Some(Message::Ok { what }) if what == "unicast" => group_answer = Some(None),
                        Some(Message::Group { group, id }) => group_answer = Some(Some((group, id))),
                        Some(Message::Pong { t, server_t }) => pongs.push(PingSample {
                            sent: t,
                            server: server_t,
                            received,
                        }),
                        Some(Message::Error { code: ErrorCode::NameInUse, text }) => name_taken = Some(text),
                        Some(Message::Error { code, text }) => {
                            tracing::warn!("server refused a message ({}): {text}", code.as_str());
                        }
                        Some(_) => {}
                    },
                    Frame::Invalid(e) => tracing::warn!("bad message from the server: {e}"),
                });
                if got.mean.is_some() {
                    shared.means_by_stream.fetch_add(1, Ordering::Relaxed);
                    if admission == Admission::Unknown {
                        admission = Admission::Open;
                    }
                }
                if udp_taken {
                    if let Some(d) = datagrams.as_mut().filter(|d| d.states == StatesPath::Asked) {
                        tracing::info!("states and means by datagram");
                        d.states = StatesPath::Datagram(tokio::time::Instant::now());
                        // And the means by the server's multicast group,
                        // where it has one.
                        if matches!(d.group, GroupPath::Unasked) {
                            d.group = GroupPath::Asked;
                            if let Err(e) = writer.write_all(Message::JoinGroup.to_wire().as_bytes()).await {
                                return Ended::lost(e.to_string());
                            }
                        }
                    }
                }
                if let Some(answer) = group_answer {
                    if let Some(d) = datagrams.as_mut().filter(|d| matches!(d.group, GroupPath::Asked)) {
                        d.group = match answer {
                            None => GroupPath::Unavailable,
                            Some((group, id)) => match Group::join(group, id, d.local) {
                                Ok(g) => {
                                    tracing::info!(%group, "means by the server's multicast group");
                                    // Their wait starts afresh on the new path.
                                    if let StatesPath::Datagram(last) = &mut d.states {
                                        *last = tokio::time::Instant::now();
                                    }
                                    GroupPath::Joined(g)
                                }
                                Err(e) => {
                                    tracing::warn!(%group, "cannot join the multicast group ({e}): means to this robot's own address");
                                    if let Err(e) = writer.write_all(Message::LeaveGroup.to_wire().as_bytes()).await {
                                        return Ended::lost(e.to_string());
                                    }
                                    GroupPath::Unavailable
                                }
                            },
                        };
                    }
                }
                if let Some(ended) = got.apply(shared) {
                    return ended;
                }
                if let Some(text) = name_taken {
                    // Its old connection may still be open: try again after
                    // the backoff, by when it has gone silent.
                    return Ended {
                        reason: text,
                        turned_away: true,
                    };
                }
                if let Some(nonce) = challenge {
                    match config.key() {
                        Some(key) => {
                            admission = Admission::Pending;
                            let auth = Message::Auth { proof: key.prove(&nonce, &config.name, role) };
                            if let Err(e) = writer.write_all(auth.to_wire().as_bytes()).await {
                                return Ended::lost(e.to_string());
                            }
                        }
                        // A server with a leader key alone lets robots in
                        // without one.
                        None => tracing::info!(
                            "the server sent a challenge and this agent has no key for its role (--show-key, --leader-key)"
                        ),
                    }
                }
                // The connection's pongs count until the datagrams' do (and
                // not while a connection that had them waits for its first).
                let on_stream = shared.clock().path == PingPath::Stream;
                if on_stream && !pongs.is_empty() {
                    shared.clock_add(pongs);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A late datagram's older mean does not replace a newer one; a newer
    /// one always does; and an older one does once nothing newer has come
    /// for `REORDER_WINDOW_S` (the server's clock went back), not only when
    /// the clock has caught up.
    #[test]
    fn an_older_mean_is_taken_only_once_the_newer_has_been_kept_too_long() {
        assert!(takes_over(10.0, None, 0.0, 100.0));
        assert!(takes_over(10.02, Some(10.0), 100.0, 100.01));
        assert!(!takes_over(9.98, Some(10.0), 100.0, 100.01));
        assert!(!takes_over(9.98, Some(10.0), 100.0, 100.0 + REORDER_WINDOW_S));
        // Stepped back an hour: taken after the window.
        assert!(takes_over(
            10.0 - 3600.0,
            Some(10.0),
            100.0,
            100.0 + REORDER_WINDOW_S + 0.01
        ));
    }
}
