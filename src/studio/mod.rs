//! The studio: the desktop app (eframe + egui + our wgpu view). It shows
//! the swarm in 3D, each robot posed by its own phase; a phase circle and a
//! list fed by the server's watch stream; and the operator's controls.
//!
//! The UI thread never waits on the network: the watcher and the operator
//! commands run on threads of their own (see [`crate::live`]).

pub mod author;
pub mod events;
pub mod files;
pub mod offscreen;
pub mod phase;
pub mod roles;
pub mod timeline;
pub mod transport;
pub mod view;

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::{mpsc, Arc};

use crate::choreo::{Choreography, Sampler};
use crate::live::{Conditions, EmbeddedServer, ImpairedLink, LeaderAgent, SimRobot, Snapshot, Watcher};
use crate::music::playback::{Pcm, PlaybackOptions};
use crate::protocol::auth::ShowKey;
use crate::protocol::Role;
use crate::quorum::ServerConfig;
use crate::render::{formation_capsules_on, OrbitCamera, RobotView};

pub use transport::{Beats, Music};
pub use view::{ViewCallback, ViewResources};

/// The demo dance, compiled in so the studio opens anywhere.
pub const DEMO_DANCE: &str = include_str!("../../choreographies/demo.ron");

/// The demo music (`assets/demo.wav`), compiled in with the dance.
pub const DEMO_MUSIC_WAV: &[u8] = include_bytes!("../../assets/demo.wav");

/// The demo music, decoded.
pub fn demo_music() -> Result<Pcm, String> {
    let (samples, rate) = crate::music::wav::decode(DEMO_MUSIC_WAV)?;
    Pcm::mono(rate, samples).ok_or_else(|| "the demo music is empty".to_string())
}

/// A clock: seconds on the shared (Unix) time line.
pub type Clock = Box<dyn Fn() -> f64 + Send>;

/// How the studio starts.
pub struct StudioConfig {
    /// An external server; `None` starts one embedded.
    pub server: Option<SocketAddr>,
    /// Where the embedded server listens (`None`: loopback, a port the
    /// system chooses).
    pub listen: Option<SocketAddr>,
    /// Simulated robots to start.
    pub robots: usize,
    /// Initial κ (embedded server).
    pub kappa: f64,
    /// The operator token (the embedded server is started with it).
    pub token: String,
    /// The dance.
    pub dance: Choreography,
    /// Its file (None: the compiled-in demo, saved with Save as).
    pub dance_path: Option<std::path::PathBuf>,
    /// Add the music's leader.
    pub leader: bool,
    /// The music and what to call it; `None`: a silent track as long as
    /// the dance, so the leader still keeps time.
    pub music: Option<(Pcm, String)>,
    /// How to play it.
    pub audio: PlaybackOptions,
    /// The show key: the embedded server is started with it, and every
    /// participant the studio starts (robots, leader, watcher, operator)
    /// proves it.
    pub show_key: Option<ShowKey>,
    /// The leader key, which the music's leader proves. An embedded server
    /// with a show key and none given gets a fresh one, known only to this
    /// process.
    pub leader_key: Option<ShowKey>,
}

/// Where the studio's picture of the quorum comes from. There is one per
/// app, so the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
enum Feed {
    /// A live quorum: watched, steered, with simulated robots.
    Live {
        server: SocketAddr,
        watcher: Watcher,
        /// The simulated robots reach the server through this.
        link: ImpairedLink,
        conditions: Conditions,
        robots: Vec<SimRobot>,
        next_robot: usize,
        knock: usize,
        show_key: Option<ShowKey>,
        leader: Option<LeaderAgent>,
        /// Whether the studio runs the music's leader, and the key it proves.
        runs_leader: bool,
        leader_key: Option<ShowKey>,
        // Dropped last: stops the embedded server after the robots.
        _embedded: Option<EmbeddedServer>,
    },
    /// A fixed picture (tests, snapshots).
    Fixed(Snapshot),
}

/// The studio application.
pub struct Studio {
    feed: Feed,
    clock: Clock,
    dance: Choreography,
    sampler: Sampler,
    camera: OrbitCamera,
    kappa: f64,
    token: String,
    operator: Option<mpsc::Sender<Command>>,
    replies: mpsc::Receiver<String>,
    status: String,
    spread: VecDeque<(f64, f64)>,
    /// Every participant seen lately, by name, with when its broadcast
    /// arrived: one that has gone stays, greying, for [`FORGET_S`].
    seen: BTreeMap<String, phase::Sighting>,
    gpu: bool,
    music: Option<Music>,
    /// How the music plays (a new music file opens the same way).
    audio: PlaybackOptions,
    /// Show (the live swarm) or Author (the dance's editor).
    pub mode: Mode,
    author: author::Author,
    roles: roles::Roles,
    /// The document revision `dance` and `sampler` were built from.
    synced_revision: u64,
    /// The point of the robot being posed by a Ctrl-drag in the 3D view.
    grip: Option<crate::render::pose_drag::Grip>,
    /// The show's health, followed over time.
    health: crate::sync::health::Monitor,
    /// The operator's alarms, followed over time.
    watchdog: crate::sync::alarms::Watchdog,
    /// The show's event log (and its file).
    pub events: events::EventLog,
    /// The status line last written to the log, the operator command and
    /// the emergency stop last seen on the server: what changed goes to the
    /// log.
    logged_status: String,
    seen_command: Option<(f64, String, String)>,
    seen_halt: Option<(f64, String)>,
    /// The event log's file was given ([`Studio::with_event_log`]).
    explicit_log: bool,
    /// An untitled show's log file, named once a session.
    untitled_log: Option<std::path::PathBuf>,
    /// The show's countdown, s.
    countdown_s: f64,
    /// The studio's music following the show's cues.
    cues: Option<crate::music::leader::CueFollower>,
    /// The cue last logged.
    seen_show: Option<crate::protocol::ShowCue>,
    /// The robot the Identify button asks for.
    identify: String,
    /// Simulated robots knocked down, and when (local clock): the view
    /// shows them fall and get up.
    knocked: BTreeMap<String, f64>,
    /// Frame every robot at the next frame (the first, F, the button).
    frame_pending: bool,
    /// Whether the last framing was of one robot.
    framed_solo: bool,
    /// The window's title as last sent.
    window_title: String,
    /// When the alarm last sounded (studio clock).
    chimed_at: f64,
}

/// The name the server gives a robot that said no hello.
fn is_anonymous(name: &str) -> bool {
    name.strip_prefix("anon-")
        .is_some_and(|id| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
}

/// A show clock's reading: `m:ss.s`.
fn show_clock(t: f64) -> String {
    let t = t.max(0.0);
    let m = (t / 60.0).floor();
    format!("{m:.0}:{:04.1}", t - 60.0 * m)
}

/// What the operator thread sends to the server.
#[derive(Debug, Clone, PartialEq)]
enum Command {
    Kappa(f64),
    EStop,
    Release,
    /// A show cue; a start `in` seconds on the server's clock.
    Cue(crate::protocol::Cue),
    StartIn(f64),
    /// Ask this robot to show itself.
    Identify(String),
}

/// The music's leader, named `music`, on `music`'s transport.
fn start_leader(server: SocketAddr, period: f64, music: &Music, key: Option<ShowKey>) -> std::io::Result<LeaderAgent> {
    LeaderAgent::start(server, "music", period, music.transport().clone(), key)
}

/// What the studio's window is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The live show: the swarm, its phases, the operator.
    Show,
    /// Authoring the dance: timeline, curves, poses.
    Author,
}

/// A participant that has left the server's stream is shown (stale) for this long.
pub const FORGET_S: f64 = 10.0;

impl Studio {
    /// Starts a live studio: the embedded server (unless given one), the
    /// simulated robots and the leader, and the watcher.
    pub fn live(mut config: StudioConfig, clock: Clock) -> std::io::Result<Self> {
        if config.server.is_none() && config.show_key.is_some() && config.leader_key.is_none() {
            config.leader_key = Some(ShowKey::generate().map_err(std::io::Error::other)?);
        }
        let embedded = match config.server {
            Some(_) => None,
            None => Some(EmbeddedServer::start_on(
                ServerConfig {
                    kappa: config.kappa,
                    operator_token: Some(config.token.clone()),
                    show_key: config.show_key.clone(),
                    leader_key: config.leader_key.clone(),
                    ..ServerConfig::default()
                },
                config.listen.unwrap_or(SocketAddr::from(([127, 0, 0, 1], 0))),
            )?),
        };
        let server = config
            .server
            .or(embedded.as_ref().map(|e| e.addr))
            .ok_or_else(|| std::io::Error::other("no server"))?;
        let period = config.dance.period_s();
        let (pcm, label) = match config.music {
            Some(m) => m,
            None => (Pcm::silence(config.dance.duration_s), "no music: a silent clock".into()),
        };
        let music = Music::open(pcm, label, config.dance.music.as_ref(), &config.audio);
        music.transport().play();
        let leader = if config.leader {
            Some(start_leader(server, period, &music, config.leader_key.clone())?)
        } else {
            None
        };
        let link = ImpairedLink::start(server)?;
        let mut robots = Vec::new();
        for i in 0..config.robots {
            // Scattered, so the studio opens on the group converging.
            robots.push(SimRobot::start(
                link.addr,
                &format!("sim{}", i + 1),
                period,
                false,
                Some(0.7 * i as f64),
                config.show_key.clone(),
            )?);
        }
        let watcher = Watcher::start(server, "studio", config.show_key.clone())?;
        let (reply_tx, replies) = mpsc::channel();
        let operator = Some(operator_thread(
            server,
            config.token.clone(),
            config.show_key.clone(),
            reply_tx,
        ));
        let mut s = Self::new(
            Feed::Live {
                server,
                watcher,
                link,
                conditions: Conditions::default(),
                robots,
                next_robot: config.robots + 1,
                knock: 0,
                show_key: config.show_key,
                leader,
                runs_leader: config.leader,
                leader_key: config.leader_key,
                _embedded: embedded,
            },
            config.dance,
            clock,
            replies,
        );
        s.kappa = config.kappa;
        s.token = config.token;
        s.music = Some(music);
        s.audio = config.audio.clone();
        let doc = crate::choreo::edit::Document::new(s.dance.clone(), config.dance_path);
        s = s.with_document(doc);
        s.operator = operator;
        s.status = format!("quorum server on {server}");
        Ok(s)
    }

    /// A studio showing a fixed picture (tests and snapshots).
    pub fn fixed(snapshot: Snapshot, dance: Choreography, clock: Clock) -> Self {
        let kappa = snapshot.mean.map_or(1.0, |m| m.kappa);
        let mut s = Self::new(Feed::Fixed(snapshot), dance, clock, mpsc::channel().1);
        s.kappa = kappa;
        s.status = "fixed picture".into();
        s
    }

    fn new(feed: Feed, dance: Choreography, clock: Clock, replies: mpsc::Receiver<String>) -> Self {
        let sampler = Sampler::new(&dance);
        let dance_for_author = dance.clone();
        Self {
            feed,
            clock,
            sampler,
            dance,
            camera: OrbitCamera::framing(8),
            kappa: 1.0,
            token: String::new(),
            operator: None,
            replies,
            status: String::new(),
            spread: VecDeque::new(),
            seen: BTreeMap::new(),
            gpu: false,
            music: None,
            audio: PlaybackOptions {
                silent: true,
                ..PlaybackOptions::default()
            },
            mode: Mode::Show,
            author: author::Author::new(crate::choreo::edit::Document::new(dance_for_author, None)),
            roles: roles::Roles::default(),
            synced_revision: 0,
            grip: None,
            health: crate::sync::health::Monitor::new(crate::sync::health::Thresholds::default()),
            watchdog: crate::sync::alarms::Watchdog::default(),
            events: events::EventLog::default(),
            logged_status: String::new(),
            seen_command: None,
            seen_halt: None,
            explicit_log: false,
            untitled_log: None,
            countdown_s: 5.0,
            cues: None,
            seen_show: None,
            identify: String::new(),
            knocked: BTreeMap::new(),
            frame_pending: true,
            framed_solo: false,
            window_title: String::new(),
            chimed_at: f64::NEG_INFINITY,
        }
    }

    /// Writes the event log to `path` (a test's folder) instead of beside
    /// the show.
    pub fn with_event_log(mut self, path: std::path::PathBuf) -> Self {
        self.events.move_to(path);
        self.explicit_log = true;
        self
    }

    /// The event log's file: beside the show's dance, or for an untitled
    /// one in the user's state folder, one a session.
    fn event_log_path(&mut self) -> std::path::PathBuf {
        if let Some(p) = self.author.doc.path() {
            return events::beside(p);
        }
        self.untitled_log
            .get_or_insert_with(|| {
                let dir = crate::choreo::edit::untitled_recovery_dir()
                    .parent()
                    .map_or_else(std::env::temp_dir, |p| p.join("logs"));
                dir.join(format!(
                    "studio-{}-{}.events.log",
                    events::utc(crate::clock::unix_now()).replace(':', ""),
                    std::process::id()
                ))
            })
            .clone()
    }

    /// What changed since the last frame, into the event log at `at` (the
    /// studio's clock, unix time): the status
    /// line (saves, imports, robots added), κ and the emergency stop as the
    /// server broadcasts them, and the alarms.
    fn log_events(&mut self, at: f64, snapshot: &Snapshot, alarms: Vec<crate::sync::alarms::Event>) {
        use crate::sync::alarms::Event;
        use events::Kind;
        // A live show's log follows its dance's file (a Save as moves it);
        // a fixed picture (tests, snapshots) keeps it in memory, and one
        // given its file keeps that.
        if matches!(self.feed, Feed::Live { .. }) && !self.explicit_log {
            let path = self.event_log_path();
            if self.events.path() != Some(path.as_path()) {
                self.events.move_to(path);
            }
        }
        if self.status != self.logged_status {
            self.logged_status = self.status.clone();
            self.events.push(at, Kind::Studio, self.status.clone());
        }
        // Who steered the show, as the server tells it (κ, stops, cues,
        // identify), whichever console sent it.
        if snapshot.last_command.is_some() && snapshot.last_command != self.seen_command {
            if let Some((t, by, what)) = &snapshot.last_command {
                let what = match what.split_once('=') {
                    Some(("kappa", k)) => format!("set κ = {k}"),
                    Some(("identify", n)) => format!("asked {n} to show itself"),
                    _ => match what.as_str() {
                        "estop" => "stopped the show (emergency stop)".to_string(),
                        "release" => "released the emergency stop".to_string(),
                        "cue-arm" => "armed the show".to_string(),
                        "cue-start" => "started the show".to_string(),
                        "cue-end" => "ended the show".to_string(),
                        other => other.to_string(),
                    },
                };
                self.events.push(
                    at,
                    Kind::Operator,
                    format!("{by} {what} (server {})", &events::utc(*t)[11..23]),
                );
            }
            self.seen_command = snapshot.last_command.clone();
        }
        if snapshot.halt != self.seen_halt {
            match &snapshot.halt {
                Some((t, by)) => self.events.push(
                    at,
                    Kind::Operator,
                    format!("EMERGENCY STOP by {by} at {}", events::utc(*t)),
                ),
                None => self.events.push(at, Kind::Operator, "emergency stop released"),
            }
            self.seen_halt = snapshot.halt.clone();
        }
        if snapshot.show != self.seen_show {
            use crate::protocol::ShowCue;
            if let Some(c) = snapshot.show {
                let text = match c {
                    ShowCue::Armed(t) => format!("show armed at {}", events::utc(t)),
                    ShowCue::Start { time, cycle } => {
                        format!("show starts at {} (the group's cycle {cycle})", events::utc(time))
                    }
                    ShowCue::Ended(t) => format!("show ended at {}", events::utc(t)),
                };
                self.events.push(at, Kind::Operator, text);
            }
            self.seen_show = snapshot.show;
        }
        // A raised alarm sounds where there is a device, at most every 2 s.
        if alarms.iter().any(|e| matches!(e, Event::Raised(_))) && at - self.chimed_at >= 2.0 {
            self.chimed_at = at;
            if let Some(m) = &self.music {
                m.chime();
            }
        }
        for e in alarms {
            let kind = match e {
                Event::Joined(_) => Kind::Joined,
                Event::Raised(_) => Kind::Alarm,
                Event::Cleared(_) => Kind::Cleared,
            };
            let text = self.watchdog.describe_event(&e);
            self.events.push(at, kind, text);
        }
    }

    /// The emergency stop seen to begin or end: the music pauses at the
    /// stop; at the release the simulated robots and the leader, which
    /// the stop ended as it ends every agent, start again.
    fn follow_halt(&mut self, snapshot: &Snapshot) {
        let (began, ended) = (
            snapshot.halt.is_some() && self.seen_halt.is_none(),
            snapshot.halt.is_none() && self.seen_halt.is_some(),
        );
        if began {
            if let Some(m) = &self.music {
                m.transport().pause();
            }
        }
        if !ended {
            return;
        }
        let period = self.dance.period_s();
        if let Feed::Live {
            link, robots, show_key, ..
        } = &mut self.feed
        {
            let names: Vec<String> = robots.drain(..).map(|r| r.name).collect();
            for name in names {
                match SimRobot::start(link.addr, &name, period, false, None, show_key.clone()) {
                    Ok(r) => robots.push(r),
                    Err(e) => self.status = format!("could not restart {name}: {e}"),
                }
            }
        }
        self.restart_leader();
    }

    /// The music's leader, when the studio runs it, starts again on the
    /// music now playing (at the dance's period).
    fn restart_leader(&mut self) {
        let period = self.dance.period_s();
        if let Feed::Live {
            server,
            leader,
            runs_leader: true,
            leader_key,
            ..
        } = &mut self.feed
        {
            if let Some(music) = &self.music {
                *leader = None;
                match start_leader(*server, period, music, leader_key.clone()) {
                    Ok(l) => *leader = Some(l),
                    Err(e) => self.status = format!("could not restart the music's leader: {e}"),
                }
            }
        }
    }

    /// Edits `path` (or the studio's dance when None) in the Author mode.
    pub fn with_document(mut self, doc: crate::choreo::edit::Document) -> Self {
        // A fixed studio (tests, snapshots) keeps an untitled dance's
        // recovery file in a folder of its own, never in the user's.
        let fixed = matches!(self.feed, Feed::Fixed(_))
            .then(|| std::env::temp_dir().join(format!("chorus-fixed-recovery-{}", std::process::id())));
        let doc = match &fixed {
            Some(dir) => doc.with_recovery_dir(dir),
            None => doc,
        };
        // The music the studio was given stays: only what the document
        // changes from here on opens another or finds its beats again.
        self.dance = doc.dance().clone();
        self.author = author::Author::new(doc);
        self.author.recovery_dir = fixed;
        self.sync_dance();
        self
    }

    /// The authoring state.
    pub fn author(&mut self) -> &mut author::Author {
        &mut self.author
    }

    /// After an edit: the show views use the edited dance.
    fn sync_dance(&mut self) {
        let revision = self.author.doc.revision();
        if revision != self.synced_revision {
            self.synced_revision = revision;
            let music_of = |d: &Choreography| {
                d.music
                    .as_ref()
                    .map(|m| (m.file.clone(), m.bpm, m.offset_s))
                    .unwrap_or_default()
            };
            let before = music_of(&self.dance);
            self.dance = self.author.doc.dance().clone();
            let now = music_of(&self.dance);
            // A new music file (the dance dialog, an undo): the editor
            // plays it, shows its outline and finds its beats; none: a
            // silent clock. A new tempo or offset: the beats again.
            if now.0 != before.0 {
                self.status = if now.0.is_empty() {
                    self.silence_music()
                } else {
                    self.open_music(&now.0)
                };
            } else if now != before {
                if let Some(m) = &mut self.music {
                    m.retempo(self.dance.music.as_ref());
                }
            }
            self.sampler = Sampler::new(&self.dance);
            self.roles.main_changed(&self.dance);
            if let Some(m) = &mut self.music {
                m.follow(self.dance.music.as_ref());
            }
        }
    }

    /// The music goes: a silent clock the dance's length keeps time.
    fn silence_music(&mut self) -> String {
        let pcm = Pcm::silence(self.dance.duration_s);
        self.replace_music(pcm, "no music: a silent clock".into());
        "no music: a silent clock".into()
    }

    /// `pcm` plays in place of the music, from where it was if it played;
    /// the music's leader, when the studio runs it, starts again on it.
    fn replace_music(&mut self, pcm: Pcm, label: String) {
        let was = self.music.as_ref().map(|m| {
            use crate::music::playback::MusicClock as _;
            m.transport().reading()
        });
        let music = Music::open(pcm, label, self.dance.music.as_ref(), &self.audio);
        if let Some(r) = was.filter(|r| r.playing) {
            music.transport().seek(r.position_s.max(0.0));
            music.transport().play();
        }
        self.music = Some(music);
        self.restart_leader();
    }

    /// Opens the music `file` (relative to the dance's file) in place of
    /// the music playing; a file that will not decode leaves the music as
    /// it was and says why. The music's leader, when the studio runs it,
    /// starts again on the new music.
    fn open_music(&mut self, file: &str) -> String {
        let dir = self
            .author
            .doc
            .path()
            .and_then(std::path::Path::parent)
            .map(std::path::Path::to_path_buf)
            .unwrap_or_default();
        let path = dir.join(file);
        let pcm = match crate::music::playback::decode_file(&path) {
            Ok(pcm) => pcm,
            Err(e) => return format!("music not opened: {e}"),
        };
        let seconds = pcm.duration_s();
        self.replace_music(pcm, path.display().to_string());
        format!("music: {} ({seconds:.1} s)", path.display())
    }

    /// The beats of the music with their bars and counts, in dance time.
    fn dance_marks(&mut self) -> Vec<crate::music::tempo::Mark> {
        let offset = self.music_offset();
        match &mut self.music {
            Some(m) => {
                let duration = m.transport().duration_s();
                let mut marks = m.beats().marks(duration);
                for mark in &mut marks {
                    mark.t -= offset;
                }
                marks
            }
            None => Vec::new(),
        }
    }

    /// The music time of the dance's time 0, s.
    fn music_offset(&self) -> f64 {
        self.dance.music.as_ref().map_or(0.0, |m| m.offset_s)
    }

    /// Gives a studio (a fixed one, for tests) its music.
    pub fn with_music(mut self, music: Music) -> Self {
        self.music = Some(music);
        self
    }

    /// The music, if any.
    pub fn music(&mut self) -> Option<&mut Music> {
        self.music.as_mut()
    }

    /// Sets up the viewport's GPU resources in egui-wgpu's renderer.
    pub fn with_gpu(mut self, render_state: Option<&egui_wgpu::RenderState>) -> Self {
        if let Some(rs) = render_state {
            let resources = ViewResources::new(&rs.device, rs.target_format);
            rs.renderer.write().callback_resources.insert(resources);
            self.gpu = true;
        }
        self
    }

    /// The server the studio talks to, if live.
    pub fn server(&self) -> Option<SocketAddr> {
        match &self.feed {
            Feed::Live { server, .. } => Some(*server),
            Feed::Fixed(_) => None,
        }
    }

    /// The current picture.
    pub fn snapshot(&self) -> Snapshot {
        match &self.feed {
            Feed::Live { watcher, .. } => watcher.snapshot(),
            Feed::Fixed(s) => s.clone(),
        }
    }

    /// The participants as of local time `now`: the latest broadcast's, and
    /// those seen in the last [`FORGET_S`] that have since gone (stale);
    /// with the reference phase and the fresh followers' mean vector. Their
    /// phases are read at `now` on the server's clock, as the watcher
    /// measures it.
    pub fn participants(&mut self, now: f64) -> (Vec<phase::Participant>, Option<f64>, (f64, f64)) {
        let snapshot = self.snapshot();
        let server_now = snapshot.server_time(now);
        for p in &snapshot.peers {
            let sighting = phase::Sighting {
                peer: p.clone(),
                received_at: snapshot.received_at,
                broadcast_time: snapshot.mean.map(|m| m.time),
            };
            self.seen.insert(p.name.clone(), sighting);
        }
        self.seen.retain(|_, s| now - s.received_at <= FORGET_S);
        let sightings: Vec<phase::Sighting> = self.seen.values().cloned().collect();
        let (mut list, reference, mean) = phase::participants(&sightings, now, server_now, self.omega());
        // Every robot at its place (by name, in the order people count for
        // those new to the show): a robot that joins never moves the others.
        for p in list
            .iter_mut()
            .filter(|p| p.role == Role::Robot && !is_anonymous(&p.name))
        {
            p.place = Some(self.roles.place_of(&p.name));
        }
        // A version-1 robot has no name of its own (`anon-ID`, a new one at
        // each connection): it stands after the named places and keeps
        // none, so that its reconnections do not fill the show's places.
        let named = self.roles.places().len();
        for (k, p) in list
            .iter_mut()
            .filter(|p| p.role == Role::Robot && is_anonymous(&p.name))
            .enumerate()
        {
            p.place = Some(named + k);
        }
        // What each real robot said of its body, by its connection.
        for p in list.iter_mut() {
            let id = snapshot.peers.iter().find(|q| q.name == p.name).map(|q| q.id);
            p.body = id.and_then(|id| {
                snapshot
                    .telemetry
                    .iter()
                    .find(|(i, _)| *i == id)
                    .map(|(_, t)| t.clone())
            });
        }
        (list, reference, mean)
    }

    /// How far the robot named `name` lies in the 3D view at local time
    /// `now` (0 standing, 1 lying; `None`: not in the formation).
    pub fn fall(&mut self, name: &str, now: f64) -> Option<f32> {
        let (list, ..) = self.participants(now);
        list.iter()
            .find(|p| p.name == name && p.role == Role::Robot)
            .map(|p| self.fall_of(p, now))
    }

    /// When the robot named `name` was last knocked down (studio clock).
    pub fn knocked_at(&self, name: &str) -> Option<f64> {
        self.knocked.get(name).copied()
    }

    /// The window's title: the dance's file name, and a mark when it has
    /// unsaved changes.
    pub fn window_title(&self) -> &str {
        &self.window_title
    }

    /// The 3D view's camera (framed on every robot at the first frame).
    pub fn camera(&self) -> OrbitCamera {
        self.camera
    }

    /// The show file of this formation (roles and places) at `show_path`,
    /// with its main dance at `dance_path`.
    pub fn show_file(&self, show_path: &std::path::Path, dance_path: &std::path::Path) -> crate::choreo::show::Show {
        self.roles.to_show(show_path, dance_path)
    }

    /// How far robot `p` lies in the view at local time `now`: a NAO that
    /// says it fell, lying; a simulated robot knocked down, falling (0.4 s),
    /// lying (1.2 s) and getting up (1 s).
    fn fall_of(&self, p: &phase::Participant, now: f64) -> f32 {
        if p.body
            .as_ref()
            .is_some_and(|b| b.posture == crate::protocol::Posture::Fallen)
        {
            return 1.0;
        }
        let Some(&at) = self.knocked.get(&p.name) else {
            return 0.0;
        };
        let t = now - at;
        let f = if t < 0.4 {
            t / 0.4
        } else if t < 1.6 {
            1.0
        } else {
            1.0 - (t - 1.6) / 1.0
        };
        f.clamp(0.0, 1.0) as f32
    }

    /// The formation's size in places: every place taken (so that nobody
    /// moves when one more robot joins), and at least eight.
    fn formation_places(&self) -> usize {
        self.roles.places().len().max(8)
    }

    fn omega(&self) -> f64 {
        std::f64::consts::TAU / self.dance.period_s()
    }

    /// One robot view per follower, at its place, posed by its own phase;
    /// local time `now` reads on the server's clock as `server_now`.
    fn robot_views(
        &self,
        list: &[phase::Participant],
        now: f64,
        server_now: f64,
        blink: Option<&(String, f64)>,
    ) -> Vec<RobotView> {
        let period = self.dance.period_s();
        // The robot asked to show itself flashes, four times a second.
        let flashing = |name: &str| {
            blink.is_some_and(|(n, until)| {
                n == name && server_now < *until && (server_now * 4.0).floor() as i64 % 2 == 0
            })
        };
        list.iter()
            .filter(|p| p.role == Role::Robot)
            .map(|p| {
                let i = p.place.unwrap_or(0);
                // The cycle index: the one this phase falls in on the
                // shared time line (the studio watches phases, not cycles).
                let s = p.phase.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
                let cycle = (server_now / period - s).round().max(0.0) as u64;
                let sampler = self.roles.sampler(i).unwrap_or(&self.sampler);
                RobotView {
                    pose: finite_pose(sampler.pose_at_phase(cycle, p.phase)),
                    place: i,
                    dim: p.stale || flashing(&p.name),
                    fall: self.fall_of(p, now),
                }
            })
            .collect()
    }

    /// Opens a show: its main dance for editing and its roles.
    fn open_show(&mut self, path: &std::path::Path) -> String {
        let show = match crate::choreo::show::Show::load(path) {
            Ok(s) => s,
            Err(e) => return format!("show not opened: {e}"),
        };
        let main = crate::choreo::show::Show::resolve(path, &show.dance);
        match crate::choreo::edit::Document::open(&main) {
            Ok(doc) => match roles::Roles::from_show(&show, path, doc.dance()) {
                Ok(r) => {
                    self.author = author::Author::new(doc);
                    self.sync_dance();
                    self.roles = r;
                    format!("show opened: {} ({} roles)", path.display(), show.roles.len())
                }
                Err(e) => format!("show not opened: {e}"),
            },
            Err(e) => format!("show not opened: {e}"),
        }
    }

    /// The event log, newest at the bottom, alarms in red.
    fn event_panel(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            ui.strong("Event log");
            match (&self.events.file_error, self.events.path()) {
                (Some(e), _) => {
                    ui.colored_label(ui.visuals().warn_fg_color, e);
                }
                (None, Some(p)) => {
                    ui.weak(format!("written to {}", p.display()));
                }
                (None, None) => {
                    ui.weak("kept in memory");
                }
            }
        });
        let red = egui::Color32::from_rgb(235, 85, 75);
        let rows = self.events.entries().len();
        egui::ScrollArea::vertical()
            .id_salt("event-log")
            .stick_to_bottom(true)
            .auto_shrink([false, false])
            .show_rows(
                ui,
                ui.text_style_height(&egui::TextStyle::Monospace),
                rows,
                |ui, range| {
                    for e in self.events.entries().skip(range.start).take(range.len()) {
                        let time = events::utc(e.at);
                        let line = format!("{} {:<8} {}", &time[11..23], e.kind.word(), e.text);
                        let text = egui::RichText::new(line).monospace();
                        if e.kind == events::Kind::Alarm {
                            ui.colored_label(red, text);
                        } else {
                            ui.label(text);
                        }
                    }
                },
            );
    }

    /// Which robot is which: the chosen one blinks (a NAO its eyes, through
    /// the server; every robot flashes in the 3D view).
    fn identify_ui(&mut self, ui: &mut egui::Ui) {
        let names = self.roles.places().to_vec();
        if names.is_empty() {
            return;
        }
        if !names.contains(&self.identify) {
            self.identify = names[0].clone();
        }
        let live = matches!(self.feed, Feed::Live { .. });
        ui.horizontal(|ui| {
            egui::ComboBox::new("identify-robot", "robot")
                .selected_text(self.identify.clone())
                .show_ui(ui, |ui| {
                    for n in &names {
                        ui.selectable_value(&mut self.identify, n.clone(), n.clone());
                    }
                });
            if ui
                .add_enabled(live, egui::Button::new("Identify"))
                .on_hover_text("The robot blinks for 3 s: a NAO its eyes, every robot in the 3D view")
                .clicked()
            {
                if let Some(op) = &self.operator {
                    let _ = op.send(Command::Identify(self.identify.clone()));
                }
            }
        });
    }

    /// Arm, start (after a countdown) and end the show for everyone, with
    /// the show clock: through the server, so every robot (and one that
    /// joins late) follows the same cue.
    fn show_control(&mut self, ui: &mut egui::Ui, snapshot: &Snapshot, now: f64) {
        use crate::protocol::{Cue, ShowCue};
        let live = matches!(self.feed, Feed::Live { .. }) && snapshot.halt.is_none();
        let server_now = snapshot.server_time(now);
        let clock = match snapshot.show {
            None => "show: free (no cue)".to_string(),
            Some(ShowCue::Armed(_)) => "show: ARMED, first pose".to_string(),
            Some(ShowCue::Start { time, .. }) if server_now < time => {
                format!("show starts in {:.1} s", time - server_now)
            }
            Some(ShowCue::Start { time, .. }) => format!("show clock {}", show_clock(server_now - time)),
            Some(ShowCue::Ended(_)) => "show: ended".to_string(),
        };
        ui.label(egui::RichText::new(clock).monospace().size(15.0));
        let armed = matches!(snapshot.show, Some(ShowCue::Armed(_)));
        ui.horizontal(|ui| {
            let send = |c: Command| {
                if let Some(op) = &self.operator {
                    let _ = op.send(c);
                }
            };
            if ui
                .add_enabled(live, egui::Button::new("Arm"))
                .on_hover_text("Every robot to the dance's first pose, and hold; the music back to its start")
                .clicked()
            {
                if let Some(m) = &self.music {
                    m.transport().pause();
                    m.transport().seek(0.0);
                }
                send(Command::Cue(Cue::Arm));
            }
            if ui
                .add_enabled(live && armed, egui::Button::new("Start"))
                .on_hover_text("Everyone starts the dance together after the countdown (the music with them)")
                .clicked()
            {
                send(Command::StartIn(self.countdown_s));
            }
            if ui
                .add_enabled(live && snapshot.show.is_some(), egui::Button::new("End"))
                .on_hover_text("The show is over: every robot back to the first pose")
                .clicked()
            {
                if let Some(m) = &self.music {
                    m.transport().pause();
                }
                send(Command::Cue(Cue::End));
            }
        });
        ui.add(egui::Slider::new(&mut self.countdown_s, 1.0..=30.0).text("countdown s"));
    }

    /// The studio's music follows the cues, from this console or any
    /// other: armed, back to its start and waiting; at the start (on the
    /// server's clock) it plays; ended, it stops.
    fn follow_cue(&mut self, snapshot: &Snapshot, now: f64) {
        let Some(music) = &self.music else { return };
        let follower = self
            .cues
            .get_or_insert_with(|| crate::music::leader::CueFollower::new(music.transport().clone()));
        follower.follow(snapshot.show, snapshot.server_time(now));
    }

    /// The emergency stop, always at the top of the operator panel: one
    /// click stops every robot (no confirmation: it must be quick); while
    /// it holds, who stopped the show and the release.
    fn emergency_stop(&mut self, ui: &mut egui::Ui, snapshot: &Snapshot) {
        let red = egui::Color32::from_rgb(200, 40, 40);
        let live = matches!(self.feed, Feed::Live { .. });
        match &snapshot.halt {
            None => {
                let button = egui::Button::new(
                    egui::RichText::new("EMERGENCY STOP")
                        .strong()
                        .size(18.0)
                        .color(egui::Color32::WHITE),
                )
                .fill(red)
                .min_size(egui::vec2(ui.available_width(), 36.0));
                let r = ui.add_enabled(live, button).on_hover_text(
                    "Every robot of the show to its safe rest at once (through the server, with the operator token); robots that join are stopped too until you release it",
                );
                if r.clicked() {
                    if let Some(op) = &self.operator {
                        let _ = op.send(Command::EStop);
                    }
                    self.status = "emergency stop sent".into();
                }
            }
            Some((t, by)) => {
                ui.colored_label(red, egui::RichText::new(format!("Stopped by {by}")).strong());
                ui.label(format!("since {}", events::utc(*t)));
                if ui
                    .add_enabled(live, egui::Button::new("Release the emergency stop"))
                    .on_hover_text(
                        "Robots may join and dance again; the studio's own simulated robots and leader start again",
                    )
                    .clicked()
                {
                    if let Some(op) = &self.operator {
                        let _ = op.send(Command::Release);
                    }
                }
            }
        }
    }

    fn operator_panel(
        &mut self,
        ui: &mut egui::Ui,
        snapshot: &Snapshot,
        spread_ms: Option<f64>,
        now: f64,
        health: &(crate::sync::health::Health, Vec<Vec<String>>),
    ) {
        ui.heading("Operator");
        self.emergency_stop(ui, snapshot);
        self.show_control(ui, snapshot, now);
        show_health(ui, health, &self.health.thresholds);
        let red = egui::Color32::from_rgb(235, 85, 75);
        for a in self.watchdog.active() {
            ui.colored_label(red, format!("ALARM {}", self.watchdog.describe(a)));
        }
        self.identify_ui(ui);
        let live = matches!(self.feed, Feed::Live { .. });
        let slider = ui.add_enabled(live, egui::Slider::new(&mut self.kappa, 0.0..=4.0).text("κ coupling"));
        if slider.changed() {
            if let Some(op) = &self.operator {
                let _ = op.send(Command::Kappa(self.kappa));
            }
        }
        let n = snapshot.mean.map_or(0, |m| m.n);
        ui.label(format!("N = {n} in the quorum"));
        ui.label(match snapshot.mean {
            Some(m) => format!("server κ = {}", m.kappa),
            None => "server κ: —".into(),
        });
        ui.label(match snapshot.interval_s {
            Some(i) if i > 0.0 => format!("broadcast {:.0} Hz", 1.0 / i),
            _ => "broadcast: —".into(),
        });
        match spread_ms {
            Some(s) => {
                let c = phase::error_colour(ui, s, &self.health.thresholds);
                ui.colored_label(c, format!("widest gap {s:.2} ms"));
            }
            None => {
                ui.label("widest gap: —");
            }
        }
        if live {
            // The studio reads every timestamp on the server's clock.
            let text = match snapshot.clock {
                Some(c) => format!(
                    "studio clock {:+.1} ms ± {:.1} ms to the server's",
                    c.offset_s * 1e3,
                    c.uncertainty_s * 1e3
                ),
                None => "studio clock: not measured yet".into(),
            };
            let r = ui.label(text);
            if let Some(c) = snapshot.clock {
                r.on_hover_text(format!(
                    "measured with ping/pong: shortest round trip {:.2} ms, drift {:+.1} ppm",
                    c.round_trip_s * 1e3,
                    c.drift_ppm
                ));
            }
        }
        // Connections whose states the server refuses: a robot with a bad
        // clock or a bug, or a stranger without the key.
        if !snapshot.refused.is_empty() {
            ui.colored_label(ui.visuals().warn_fg_color, "States refused by the server:");
            for r in &snapshot.refused {
                ui.colored_label(
                    ui.visuals().warn_fg_color,
                    format!("  {} (#{}): {} refused", r.name, r.id, r.count),
                );
            }
        }
        ui.separator();
        if let Feed::Live {
            link,
            conditions,
            robots,
            next_robot,
            knock,
            show_key,
            ..
        } = &mut self.feed
        {
            let period = self.dance.period_s();
            ui.label(format!("{} simulated robots", robots.len()));
            ui.horizontal(|ui| {
                if ui.button("Add robot").clicked() {
                    let name = format!("sim{next_robot}");
                    match SimRobot::start(link.addr, &name, period, false, None, show_key.clone()) {
                        Ok(r) => {
                            robots.push(r);
                            *next_robot += 1;
                            self.status = format!("{name} joins");
                        }
                        Err(e) => self.status = format!("could not start {name}: {e}"),
                    }
                }
                if ui
                    .add_enabled(!robots.is_empty(), egui::Button::new("Remove robot"))
                    .clicked()
                {
                    if let Some(r) = robots.pop() {
                        self.status = format!("{} leaves", r.name);
                    }
                }
            });
            if !robots.is_empty() {
                *knock = (*knock).min(robots.len() - 1);
                ui.horizontal(|ui| {
                    egui::ComboBox::from_id_salt("knock-robot")
                        .selected_text(robots[*knock].name.clone())
                        .show_ui(ui, |ui| {
                            for (i, r) in robots.iter().enumerate() {
                                ui.selectable_value(knock, i, r.name.clone());
                            }
                        });
                    let knock_down = ui.button("Knock down").on_hover_text(
                        "The robot falls: its oscillator is lost and it rejoins through the paper's initialization",
                    );
                    if knock_down.clicked() {
                        // A fall: the agent restarts with its oscillator lost,
                        // says hello again and joins through the initialization.
                        let name = robots[*knock].name.clone();
                        robots.remove(*knock);
                        match SimRobot::start(link.addr, &name, period, false, None, show_key.clone()) {
                            Ok(r) => {
                                robots.insert(*knock, r);
                                self.knocked.insert(name.clone(), now);
                                self.status = format!("{name} fell and is getting up");
                            }
                            Err(e) => self.status = format!("{name} could not get up: {e}"),
                        }
                    }
                });
            }
            ui.separator();
            ui.label("Simulated robots' network");
            let mut latency_ms = conditions.latency_s * 1000.0;
            let mut jitter_ms = conditions.jitter_s * 1000.0;
            let mut loss_pct = conditions.loss * 100.0;
            let a = ui.add(egui::Slider::new(&mut latency_ms, 0.0..=1000.0).text("latency ms"));
            let b = ui.add(egui::Slider::new(&mut jitter_ms, 0.0..=500.0).text("jitter ms"));
            let c = ui.add(egui::Slider::new(&mut loss_pct, 0.0..=100.0).text("loss %"));
            if a.changed() || b.changed() || c.changed() {
                *conditions = Conditions {
                    latency_s: latency_ms / 1000.0,
                    jitter_s: jitter_ms / 1000.0,
                    loss: loss_pct / 100.0,
                    ..*conditions
                };
                link.set(*conditions);
            }
        }
        ui.separator();
        ui.label("Widest gap, last minute (ms, log)");
        spread_plot(ui, &self.spread, now);
    }
}

/// A pose with the joints the dance leaves alone at zero.
fn finite_pose(mut pose: crate::choreo::Pose) -> crate::choreo::Pose {
    for v in pose.iter_mut() {
        if !v.is_finite() {
            *v = 0.0;
        }
    }
    pose
}

fn operator_thread(
    server: SocketAddr,
    token: String,
    key: Option<ShowKey>,
    replies: mpsc::Sender<String>,
) -> mpsc::Sender<Command> {
    let (tx, rx) = mpsc::channel::<Command>();
    let spawned = std::thread::Builder::new()
        .name("chorus-operator".into())
        .spawn(move || {
            while let Ok(first) = rx.recv() {
                let mut batch = vec![first];
                batch.extend(rx.try_iter());
                for (i, command) in batch.iter().enumerate() {
                    let command = command.clone();
                    // Only the newest κ matters while a slider moves; every
                    // stop and release goes, in order.
                    if matches!(command, Command::Kappa(_))
                        && batch[i + 1..].iter().any(|c| matches!(c, Command::Kappa(_)))
                    {
                        continue;
                    }
                    use crate::protocol::{Cue, Message};
                    let what = match &command {
                        Command::Kappa(kappa) => format!("κ = {kappa:.2}"),
                        Command::EStop => "emergency stop".to_string(),
                        Command::Release => "release".to_string(),
                        Command::Cue(Cue::Arm) => "arm".to_string(),
                        Command::Cue(Cue::Start(_)) => "start".to_string(),
                        Command::Cue(Cue::End) => "end".to_string(),
                        Command::StartIn(in_s) => format!("start in {in_s:.0} s"),
                        Command::Identify(name) => format!("identify {name}"),
                    };
                    // Made at the server's time, as its first mean tells it
                    // (what a start "in 5 s" is counted from).
                    let token = token.clone();
                    let make = move |server_now: f64| match &command {
                        Command::Kappa(kappa) => Message::SetKappa {
                            token: token.clone(),
                            kappa: *kappa,
                        },
                        Command::EStop => Message::EStop { token: token.clone() },
                        Command::Release => Message::Release { token: token.clone() },
                        Command::Cue(cue) => Message::Cue {
                            token: token.clone(),
                            cue: *cue,
                        },
                        Command::StartIn(in_s) => Message::Cue {
                            token: token.clone(),
                            cue: Cue::Start(server_now + in_s),
                        },
                        Command::Identify(name) => Message::Identify {
                            token: token.clone(),
                            name: name.clone(),
                        },
                    };
                    let text = match crate::live::operator_command_with(server, "studio-operator", &make, key.as_ref())
                    {
                        Ok(_) => format!("{what} sent"),
                        Err(e) => format!("{what} refused: {e}"),
                    };
                    if replies.send(text).is_err() {
                        return;
                    }
                }
            }
        });
    if let Err(e) = spawned {
        tracing::error!("operator thread: {e}");
    }
    tx
}

/// The show's state, large and coloured, with the figures it comes from
/// and, where the group split, its clusters by name.
fn show_health(
    ui: &mut egui::Ui,
    (h, clusters): &(crate::sync::health::Health, Vec<Vec<String>>),
    th: &crate::sync::health::Thresholds,
) {
    use crate::sync::health::ShowState;
    let colour = match h.state {
        ShowState::InSync => egui::Color32::from_rgb(110, 200, 120),
        ShowState::Converging | ShowState::Gathering => egui::Color32::from_rgb(120, 170, 230),
        ShowState::Degraded | ShowState::Stopped => egui::Color32::from_rgb(230, 170, 60),
        ShowState::Split | ShowState::Halted => egui::Color32::from_rgb(235, 85, 75),
    };
    ui.label(
        egui::RichText::new(h.state.word().to_uppercase())
            .size(24.0)
            .strong()
            .color(colour),
    )
    .on_hover_text(format!(
        "in sync: widest gap and every robot's error against the music within {} ms; converging: not yet, {} s after robots came; split: groups more than {} ms apart",
        th.in_sync_ms, th.converge_s, th.split_ms
    ));
    if let Some(e) = h.leader_error_ms {
        let c = phase::error_colour(ui, e, th);
        ui.colored_label(c, format!("furthest from the music {e:.1} ms"));
    }
    if h.state == ShowState::Split {
        let red = egui::Color32::from_rgb(235, 85, 75);
        for (k, names) in clusters.iter().filter(|c| c.len() >= 2).take(4).enumerate() {
            ui.colored_label(red, format!("group {}: {}", k + 1, names.join(", ")));
        }
        let alone: Vec<&str> = clusters
            .iter()
            .filter(|c| c.len() == 1)
            .map(|c| c[0].as_str())
            .collect();
        if !alone.is_empty() {
            ui.colored_label(red, format!("alone: {}", alone.join(", ")));
        }
    }
}

fn spread_plot(ui: &mut egui::Ui, history: &VecDeque<(f64, f64)>, now: f64) {
    let (rect, _) = ui.allocate_exact_size(egui::vec2(ui.available_width().max(120.0), 90.0), egui::Sense::hover());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, egui::Color32::from_gray(24));
    let (lo, hi) = (-3.0f64, 3.0f64); // 1 µs .. 1 s
    let y = |ms: f64| {
        let l = ms.max(1e-3).log10().clamp(lo, hi);
        rect.bottom() - ((l - lo) / (hi - lo)) as f32 * rect.height()
    };
    for decade in [-2.0, 0.0, 2.0] {
        let yy = y(10f64.powf(decade));
        painter.line_segment(
            [egui::pos2(rect.left(), yy), egui::pos2(rect.right(), yy)],
            egui::Stroke::new(0.5, egui::Color32::from_gray(50)),
        );
    }
    let points: Vec<egui::Pos2> = history
        .iter()
        .map(|&(t, ms)| egui::pos2(rect.right() - ((now - t) / 60.0) as f32 * rect.width(), y(ms)))
        .filter(|p| p.x >= rect.left())
        .collect();
    if points.len() > 1 {
        painter.add(egui::Shape::line(
            points,
            egui::Stroke::new(1.5, egui::Color32::from_rgb(120, 200, 255)),
        ));
    }
}

impl eframe::App for Studio {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

impl Studio {
    /// One frame of the whole studio in `ui` (the window's, or a test
    /// harness's).
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let now = (self.clock)();
        while let Ok(text) = self.replies.try_recv() {
            self.status = text;
        }
        let ctx = ui.ctx().clone();
        if ctx.input(|i| i.viewport().close_requested()) && !self.author.may_close() {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
        }
        if self.author.close_confirmed {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        // The window's title follows the dance's file (and its unsaved mark).
        let title = format!("{} — Chorus studio", self.author.title());
        if title != self.window_title {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.window_title = title;
        }
        // Unsaved work goes to the recovery file in either mode.
        if let Some(line) = self.author.autosave_if_due() {
            self.status = line;
        }
        if self.mode != Mode::Author && self.author.playing {
            // Leaving the editor stops its preview (and the music it played).
            let offset_s = self.music_offset();
            let music = self.music.as_ref().map(|m| author::MusicLink {
                transport: m.transport().as_ref(),
                offset_s,
            });
            self.author.stop_preview(music);
        }
        if self.mode == Mode::Author {
            let transport = self.music.as_ref().map(|m| m.transport().clone());
            let mut toggle = || {
                if let Some(t) = &transport {
                    t.toggle();
                }
            };
            if let Some(line) = self.author.shortcuts(&ctx, &mut toggle) {
                self.status = line;
            }
            let offset_s = self.music_offset();
            let music = transport
                .as_deref()
                .map(|transport| author::MusicLink { transport, offset_s });
            self.author.advance(now, music);
            if let Some(line) = self.author.dialogs(&ctx) {
                self.status = line;
            }
        }
        let snapshot = self.snapshot();
        let omega = self.omega();
        let (list, _reference, mean_vec) = self.participants(now);
        let fresh: Vec<f64> = list
            .iter()
            .filter(|p| p.role == Role::Robot && !p.stale)
            .map(|p| p.phase)
            .collect();
        let spread_ms = (!fresh.is_empty()).then(|| crate::sync::phase_spread(&fresh, omega).max_ms);
        let health = {
            use crate::sync::health::Dancer;
            let robots: Vec<&phase::Participant> = list.iter().filter(|p| p.role == Role::Robot).collect();
            let dancers: Vec<Dancer> = robots
                .iter()
                .map(|p| Dancer {
                    phase: p.phase,
                    fresh: !p.stale,
                })
                .collect();
            let leader = list
                .iter()
                .find(|p| p.role == Role::Leader && !p.stale)
                .map(|p| (p.phase, p.moving));
            let mut h = self.health.assess(now, &dancers, omega, leader);
            if snapshot.halt.is_some() {
                h.state = crate::sync::health::ShowState::Halted;
            }
            let names: Vec<Vec<String>> = h
                .clusters
                .iter()
                .map(|c| {
                    let mut names: Vec<String> = c.iter().map(|&i| robots[i].name.clone()).collect();
                    names.sort_by(|a, b| phase::natural_cmp(a, b));
                    names
                })
                .collect();
            (h, names)
        };
        let alarms = {
            let seen: Vec<crate::sync::alarms::Seen<'_>> = list
                .iter()
                .map(|p| crate::sync::alarms::Seen {
                    name: &p.name,
                    leader: p.role == Role::Leader,
                    fresh: !p.stale,
                    error_ms: p.error_ms,
                    clock: p.clock.map(|c| (c.offset_s, c.round_trip_s)),
                    body: p.body.as_ref(),
                })
                .collect();
            self.watchdog
                .update(now, &seen, health.0.state, snapshot.halt.is_some())
        };
        self.follow_halt(&snapshot);
        self.follow_cue(&snapshot, now);
        self.log_events(now, &snapshot, alarms);
        if let Some(s) = spread_ms {
            if self.spread.back().is_none_or(|(t, _)| now - t >= 0.1) {
                self.spread.push_back((now, s));
            }
            while self.spread.front().is_some_and(|(t, _)| now - t > 60.0) {
                self.spread.pop_front();
            }
        }

        egui::Panel::top("chorus-top").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.strong("Chorus studio");
                ui.separator();
                ui.selectable_value(&mut self.mode, Mode::Show, "Show")
                    .on_hover_text("The live swarm, its phases and the operator");
                ui.selectable_value(&mut self.mode, Mode::Author, "Author")
                    .on_hover_text("Edit the dance: timeline, curves, poses");
                ui.separator();
                ui.label(format!(
                    "{} — {:.0} s, {} cycles of {:.2} s",
                    self.dance.name,
                    self.dance.duration_s,
                    self.dance.cycles,
                    self.dance.period_s()
                ));
                ui.separator();
                ui.label(if snapshot.connected || matches!(self.feed, Feed::Fixed(_)) {
                    "connected"
                } else {
                    "not connected"
                });
                if let Some(server) = self.server() {
                    ui.separator();
                    ui.monospace(format!("server {server}"));
                    let command = format!("chorus robot --server {server}");
                    if ui
                        .small_button("copy robot command")
                        .on_hover_text(format!("Copies `{command}`: a robot started with it joins this show"))
                        .clicked()
                    {
                        ui.ctx().copy_text(command.clone());
                        self.status = format!("copied: {command}");
                    }
                }
                ui.separator();
                ui.label(&self.status);
            });
        });
        if let Some(music) = &mut self.music {
            let period = self.dance.period_s();
            egui::Panel::bottom("chorus-transport").show(ui, |ui| {
                let (line, edit) = music.ui(ui, period, self.mode == Mode::Author);
                if let Some(line) = line {
                    self.status = line;
                }
                // A grid correction is an edit of the dance: saved with it,
                // undone like any other.
                match edit {
                    Some(transport::GridEdit::Set(g, what)) => {
                        self.status = self.author.doc.set_grid(Some(g), &what);
                    }
                    Some(transport::GridEdit::Clear) => {
                        self.status = self.author.doc.set_grid(None, "the grid found in the music again");
                    }
                    None => {}
                }
            });
        }
        if self.mode == Mode::Author {
            egui::Panel::top("chorus-author-tools").show(ui, |ui| {
                if let Some(line) = self.author.toolbar(ui) {
                    self.status = line;
                }
            });
            let marks = self.dance_marks();
            let offset = self.music_offset();
            let outline = self.music.as_ref().map(|m| (m.outline(), offset));
            // The time line takes at most 40 % of the height at first, so
            // that the 3D view keeps room on a 720-line screen.
            let timeline_h = (ui.available_height() * 0.4).clamp(200.0, 360.0);
            egui::Panel::bottom("chorus-timeline")
                .resizable(true)
                .default_size(timeline_h)
                .show(ui, |ui| {
                    if let Some(line) = self.author.timelines(ui, &marks, outline) {
                        self.status = line;
                    }
                });
            egui::Panel::left("chorus-pose").default_size(300.0).show(ui, |ui| {
                egui::ScrollArea::vertical().id_salt("author-left").show(ui, |ui| {
                    ui.heading("Selected keys");
                    if let Some(line) = self.author.inspector(ui) {
                        self.status = line;
                    }
                    ui.separator();
                    ui.heading("Pose");
                    self.author.sliders(ui);
                });
            });
            // The validator and the roles beside the 3D view, always in sight.
            egui::Panel::right("chorus-author-checks")
                .default_size(280.0)
                .resizable(true)
                .show(ui, |ui| {
                    ui.vertical(|ui| {
                        egui::CollapsingHeader::new("Roles").default_open(false).show(ui, |ui| {
                            let robots = list
                                .iter()
                                .filter(|p| p.role == Role::Robot)
                                .count()
                                .max(self.roles.places().len())
                                .max(1);
                            let (line, open) = self.roles.ui(ui, &self.dance, self.author.doc.path(), robots);
                            if let Some(l) = line {
                                self.status = l;
                            }
                            if let Some(p) = open {
                                self.status = self.open_show(&p);
                            }
                        });
                        egui::CollapsingHeader::new("Formation")
                            .default_open(false)
                            .show(ui, |ui| {
                                let places = self.formation_places();
                                if let Some(l) = self.roles.formation_ui(ui, places) {
                                    self.status = l;
                                }
                                ui.weak("Saved with the show (Roles, Save show).");
                            });
                        ui.separator();
                        ui.heading("Validation");
                        self.author.findings(ui);
                    });
                });
            self.sync_dance();
        } else {
            egui::Panel::bottom("chorus-events")
                .resizable(true)
                .default_size(110.0)
                .show(ui, |ui| self.event_panel(ui));
            egui::Panel::left("chorus-operator").default_size(230.0).show(ui, |ui| {
                self.operator_panel(ui, &snapshot, spread_ms, now, &health);
            });
            egui::Panel::right("chorus-phase").default_size(330.0).show(ui, |ui| {
                ui.heading("Phases");
                phase::circle(ui, &list, mean_vec, 220.0);
                ui.label("dot: simulated   square: real robot   ring: leader   grey: stale");
                phase::table(ui, &list);
            });
        }
        egui::CentralPanel::default().show(ui, |ui| {
            let size = ui.available_size();
            let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
            response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "3D view"));
            // Author mode, by time: Ctrl-drag a head, an elbow, a hand, a
            // knee or a foot of robot 1 to pose it.
            let posing = self.mode == Mode::Author && self.author.preview == author::Preview::Time;
            let ctrl = ui.input(|i| i.modifiers.command);
            let solo = self.mode == Mode::Author && self.author.solo;
            // The formation's places: the same layout in both modes.
            let shown = if solo { 1 } else { self.formation_places() };
            // Where they stand: the show's floor, else the grid (one robot
            // alone stands in the middle).
            let formation = if solo {
                crate::render::Formation::grid(1)
            } else {
                self.roles.formation(shown)
            };
            // Frame every robot: at the start, on F, and with the button.
            let aspect = rect.width() / rect.height().max(1.0);
            let frame_key = ui.input(|i| i.key_pressed(egui::Key::F) && i.modifiers.is_none())
                && !ui.ctx().egui_wants_keyboard_input();
            // "One robot" on or off frames what is shown then.
            if self.frame_pending || frame_key || solo != self.framed_solo {
                self.camera.frame(&formation, aspect);
                self.frame_pending = false;
                self.framed_solo = solo;
            }
            let view_proj = self.camera.view_proj(rect.width() / rect.height().max(1.0));
            let screen = (rect.width(), rect.height());
            let grips = if posing {
                crate::render::pose_drag::grips(&self.author.pose(), formation.position(0))
            } else {
                Vec::new()
            };
            if posing && ctrl && response.drag_started() {
                if let Some(p) = ui.input(|i| i.pointer.press_origin()) {
                    let at = (p.x - rect.left(), p.y - rect.top());
                    self.grip = crate::render::pose_drag::pick(&grips, view_proj, screen, at, 24.0);
                    if let Some(g) = &self.grip {
                        self.status = format!("posing the {} (Store to keep it)", g.name);
                    }
                }
            }
            if response.drag_stopped() {
                self.grip = None;
            }
            if let (Some(g), true) = (self.grip, response.dragged()) {
                let d = response.drag_delta();
                let pose = self.author.pose();
                self.author.pose_override = Some(crate::render::pose_drag::drag(&pose, &g, d.x, d.y));
            } else if response.dragged_by(egui::PointerButton::Primary) {
                let d = response.drag_delta();
                self.camera.orbit(d.x, d.y);
            }
            if response.dragged_by(egui::PointerButton::Secondary) {
                let d = response.drag_delta();
                self.camera.pan(d.x, d.y);
            }
            if response.hovered() {
                let scroll = ui.input(|i| i.smooth_scroll_delta.y);
                if scroll != 0.0 {
                    // Gentle: about 6 % a wheel notch (40 points).
                    self.camera.zoom((scroll * 0.0015).exp());
                }
            }
            if self.gpu {
                let ppp = ui.ctx().pixels_per_point();
                let robots = if self.mode == Mode::Author && self.author.preview == author::Preview::Time {
                    // By time: the formation holds the pose at the playhead.
                    let n = list.iter().filter(|p| p.role == Role::Robot).count().max(1);
                    let pose = self.author.pose();
                    let t = self.author.playhead;
                    (0..n)
                        .map(|i| RobotView {
                            // A robot with a role of its own dances it.
                            pose: match self.roles.sampler(i) {
                                Some(s) => finite_pose(s.pose(t)),
                                None => pose,
                            },
                            place: i,
                            dim: false,
                            fall: 0.0,
                        })
                        .collect()
                } else {
                    self.robot_views(&list, now, snapshot.server_time(now), snapshot.blink.as_ref())
                };
                let robots: Vec<RobotView> = if solo {
                    robots.into_iter().take(1).collect()
                } else {
                    robots
                };
                let capsules = Arc::new(formation_capsules_on(&robots, &formation));
                let size_px = (
                    (rect.width() * ppp).round() as u32,
                    (rect.height() * ppp).round() as u32,
                );
                let camera = self.camera.uniform(rect.width() / rect.height().max(1.0));
                ui.painter().add(egui_wgpu::Callback::new_paint_callback(
                    rect,
                    ViewCallback {
                        capsules,
                        camera,
                        size_px,
                    },
                ));
                // Each robot's name over its head, in its colour.
                for r in &robots {
                    let Some(name) = self.roles.places().get(r.place) else {
                        continue;
                    };
                    let head = formation.position(r.place) + glam::Vec3::new(0.0, 0.0, 0.65);
                    if let Some((x, y)) = crate::render::pose_drag::project(view_proj, head, screen) {
                        let at = egui::pos2(rect.left() + x, rect.top() + y);
                        if rect.contains(at) {
                            ui.painter().text(
                                at,
                                egui::Align2::CENTER_BOTTOM,
                                name,
                                egui::FontId::proportional(13.0),
                                roles::place_colour(r.place, r.dim),
                            );
                        }
                    }
                }
                if posing && ctrl {
                    for g in &grips {
                        if let Some((x, y)) = crate::render::pose_drag::project(view_proj, g.world, screen) {
                            ui.painter().circle_stroke(
                                egui::pos2(rect.left() + x, rect.top() + y),
                                6.0,
                                egui::Stroke::new(1.5, egui::Color32::from_rgb(255, 200, 80)),
                            );
                        }
                    }
                }
            } else {
                ui.painter().text(
                    rect.center(),
                    egui::Align2::CENTER_CENTER,
                    "no GPU renderer: the 3D view is off",
                    egui::FontId::proportional(16.0),
                    egui::Color32::GRAY,
                );
            }
            // Over the view (drawn after it): takes effect at the next frame.
            let frame_button = ui
                .put(
                    egui::Rect::from_min_size(rect.left_top() + egui::vec2(8.0, 8.0), egui::vec2(96.0, 20.0)),
                    egui::Button::new("Frame all (F)").small(),
                )
                .on_hover_text("Frame every robot of the formation in the view");
            if frame_button.clicked() {
                self.frame_pending = true;
            }
        });
        if matches!(self.feed, Feed::Live { .. }) || self.author.playing {
            ui.ctx().request_repaint();
        }
    }
}
